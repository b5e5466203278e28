"""Tests of the simulator: exact kinematics, sensor models, scenario shapes, truth files.

The truth is checked independently of the simulator's own formulas: its IMU (true specific force and
body rates) is integrated by scipy's solve_ivp on a cubic-spline interpolant and must reproduce the
truth positions and attitudes; sensor outputs minus truth must show the stated bias (measured - true)
and noise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, Slerp

from flight_state_estimator.core.options import PARAMETER_NAMES
from flight_state_estimator.errors import BagError, ConfigError
from flight_state_estimator.sim import flight as sim
from flight_state_estimator.sim import jets
from flight_state_estimator.sim.kinematics import specific_force
from flight_state_estimator.sim.truth import (
    SimulatedFlight,
    Truth,
    load_truth,
    load_truth_parameters,
    save_truth,
    truth_path,
)

G = 9.80665
DEG = math.pi / 180.0
RATES = {  # scenario: (imu, pose, air data) Hz
    'xv5_transition': (100.0, 20.0, 20.0),
    'wake_vortex': (100.0, 50.0, 50.0),
    'gnss_ahrs': (200.0, 10.0, 20.0),
    'calibration': (200.0, 10.0, 20.0),
    'platform': (100.0, 20.0, 20.0),
    'long_flight': (100.0, 5.0, 50.0),
}


@pytest.fixture(scope='module')
def flights() -> dict[str, SimulatedFlight]:
    # long_flight: 2 min of it here (the IMU integration check below is second order at 100 Hz)
    return {name: sim.simulate(name, seed=0, duration=120.0 if name == 'long_flight' else None)
            for name in WITH_POSE}


PAPER_SCENARIOS = ('xv5_transition', 'wake_vortex', 'gnss_ahrs')  # with /pose
CALIBRATION_SCENARIOS = ('calibration', 'platform')  # with /pose, and sensor errors beyond biases
WITH_POSE = (*PAPER_SCENARIOS, *CALIBRATION_SCENARIOS, 'long_flight')  # checked by the same tests
PLAIN_SENSORS = (*PAPER_SCENARIOS, 'long_flight')  # biases and noise only: no scale factors, delays


def _tau(t: np.ndarray, truth: Truth) -> np.ndarray:
    return t - truth.t[0]


def _truth_at(truth: Truth, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, Rotation]:
    """Truth position, ENU velocity (linear interpolation) and attitude (slerp) at times t."""
    tau, tau_s = _tau(t, truth), _tau(truth.t, truth)
    position = np.column_stack([np.interp(tau, tau_s, truth.position[:, i]) for i in range(3)])
    velocity = np.column_stack([np.interp(tau, tau_s, truth.velocity_enu[:, i]) for i in range(3)])
    return position, velocity, Slerp(tau_s, Rotation.from_quat(truth.orientation))(tau)


def _rpy(q: np.ndarray | Rotation) -> np.ndarray:
    rotation = q if isinstance(q, Rotation) else Rotation.from_quat(q)
    return rotation.as_euler('ZYX')[:, ::-1]


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


# ---------------------------------------------------------------------------------------------- API

def test_scenarios() -> None:
    # multi_source: test_simulate_sources.py
    assert sim.SCENARIOS == (*PAPER_SCENARIOS, 'multi_source', *CALIBRATION_SCENARIOS, 'long_flight')


def test_unknown_scenario_names_the_choices() -> None:
    with pytest.raises(ConfigError, match='gnss_ahrs, multi_source, calibration, platform'):
        sim.simulate('learjet')


@pytest.mark.parametrize('seed', [-1, 1.5, True, '3'])
def test_bad_seed(seed: object) -> None:
    with pytest.raises(ConfigError, match='seed'):
        sim.simulate('xv5_transition', seed)  # type: ignore[arg-type]


@pytest.mark.parametrize('duration', [5.0, 0.0, -1.0, math.nan, math.inf, 1e6, 'long', True])
def test_bad_duration(duration: object) -> None:
    with pytest.raises(ConfigError, match='duration'):
        sim.simulate('wake_vortex', duration=duration)  # type: ignore[arg-type]


def test_record_shapes(flights: dict[str, SimulatedFlight]) -> None:
    for name, flight in flights.items():
        rec, truth = flight.record, flight.truth
        n = rec.imu.t.size
        assert flight.scenario == name and flight.seed == 0
        assert rec.imu.angular_velocity.shape == rec.imu.linear_acceleration.shape == (n, 3)
        assert rec.imu.orientation is None
        assert rec.pose.orientation.shape == (rec.pose.t.size, 4)
        assert rec.air_data.velocity.shape == (rec.air_data.t.size, 3)
        for array in (truth.position, truth.velocity, truth.velocity_enu, truth.angular_velocity,
                      truth.wind, truth.specific_force):
            assert array.shape == (n, 3)
        assert truth.orientation.shape == (n, 4)
        np.testing.assert_array_equal(truth.t, rec.imu.t)
        np.testing.assert_array_equal(truth.wind_t, rec.air_data.t)
        assert truth.wind_at_air_data.shape == (truth.wind_t.size, 3)
        assert set(truth.parameters) <= set(PARAMETER_NAMES)


def test_parameter_sets(flights: dict[str, SimulatedFlight]) -> None:
    off = ('xy', 'xz', 'yx', 'yz', 'zx', 'zy')
    accel = {*(f'accel_bias_{a}' for a in 'xyz'), *(f'accel_scale_{a}' for a in 'xyz'),
             *(f'accel_misalignment_{e}' for e in off)}
    gyro = {*(f'gyro_bias_{a}' for a in 'xyz'), *(f'gyro_scale_{a}' for a in 'xyz'),
            *(f'gyro_misalignment_{e}' for e in off)}
    base = {'x0', 'y0', 'z0', 'vx0', 'vy0', 'vz0', 'roll0', 'pitch0', 'yaw0', 'pose_delay', 'air_data_delay',
            *(f'wind_{a}' for a in 'xyz')} | accel
    common = base | gyro | {f'air_data_{k}_{a}' for k in ('bias', 'scale') for a in 'xyz'}
    position = {f'pose_position_bias_{a}' for a in 'xyz'}
    angles = {f'air_data_{c}_{k}' for c in ('airspeed', 'alpha', 'beta') for k in ('bias', 'scale')}
    expected = {
        'xv5_transition': common | position | {'pose_roll_bias', 'pose_pitch_bias'},
        'wake_vortex': common | {'pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias'},
        'gnss_ahrs': common | position | {f'pose_misalignment_{a}' for a in 'xyz'},
        'calibration': base | gyro | angles | position | {f'pose_misalignment_{a}' for a in 'xyz'},
        'platform': (base | position | {f'air_data_{k}_{a}' for k in ('bias', 'scale') for a in 'xyz'}
                     | {f'platform_drift_{a}' for a in 'xyz'}),
        'long_flight': common | position | {f'pose_misalignment_{a}' for a in 'xyz'},
    }
    for name, flight in flights.items():
        assert set(flight.truth.parameters) == expected[name], name
    assert flights['gnss_ahrs'].truth.attitude_model == 'misalignment'
    assert flights['xv5_transition'].truth.attitude_model == 'euler'


# ---------------------------------------------------------------------------------------------- kinematics

def test_jet_derivatives_match_closed_forms() -> None:
    t = np.linspace(0.1, 2.0, 7)
    tj = jets.time_jet(t)
    e = np.exp(t)
    product = jets.sin(tj) * jets.exp(tj)  # e^t sin t
    sin, cos = np.sin(t), np.cos(t)
    expected = [e * sin, e * (sin + cos), 2 * e * cos, 2 * e * (cos - sin)]
    np.testing.assert_allclose(product.c, expected, rtol=1e-13, atol=1e-13)
    angle = jets.atan2(3.0 * jets.sin(tj), 3.0 * jets.cos(tj))  # = t
    np.testing.assert_allclose(angle.c, [t, 1 + 0 * t, 0 * t, 0 * t], atol=1e-13)
    recip = 1.0 / jets.exp(tj)  # e^-t
    np.testing.assert_allclose(recip.c, [(-1) ** k / e for k in range(4)], rtol=1e-13)
    root = jets.sqrt(tj * tj + 1.0)
    s = np.sqrt(t * t + 1)
    np.testing.assert_allclose(root.c[:3], [s, t / s, s ** -3], rtol=1e-13)
    th = np.tanh(t)
    np.testing.assert_allclose(jets.logcosh(tj).c[:3], [np.log(np.cosh(t)), th, 1 - th ** 2], rtol=1e-13)
    np.testing.assert_allclose(jets.tanh(tj).c[2], -2 * th * (1 - th ** 2), rtol=1e-12)


def test_level_at_rest_specific_force_is_plus_g() -> None:
    at_rest = np.zeros((1, 3))
    np.testing.assert_allclose(specific_force(Rotation.identity(1), at_rest), [[0, 0, G]], atol=1e-12)
    rolled_right = Rotation.from_euler('ZYX', [[0.0, 0.0, 90 * DEG]])  # left wing up
    np.testing.assert_allclose(specific_force(rolled_right, at_rest), [[0, G, 0]], atol=1e-12)
    nose_down = Rotation.from_euler('ZYX', [[0.0, 90 * DEG, 0.0]])  # ROS pitch > 0 = nose down
    np.testing.assert_allclose(specific_force(nose_down, at_rest), [[-G, 0, 0]], atol=1e-12)
    hover = sim.simulate('xv5_transition', duration=60.0).truth  # 20 s of hover after the transition
    f_end = hover.specific_force[-1]
    assert np.linalg.norm(f_end) == pytest.approx(G, abs=1e-3)
    assert f_end[2] > 0.99 * G and abs(f_end[1]) < 0.05


def _integrate_imu(truth: Truth) -> tuple[np.ndarray, Rotation]:
    """Strapdown integration of the true IMU from the true initial state (solve_ivp, DOP853)."""
    tau = _tau(truth.t, truth)
    force, rate = CubicSpline(tau, truth.specific_force), CubicSpline(tau, truth.angular_velocity)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        qv, qw, w = y[6:9], y[9], rate(t)
        lever = 2.0 * np.cross(qv, force(t))
        accel = force(t) + qw * lever + np.cross(qv, lever) + [0.0, 0.0, -G]  # R f + g
        dq = 0.5 * np.concatenate([qw * w + np.cross(qv, w), [-qv @ w]])
        return np.concatenate([y[3:6], accel, dq])

    y0 = np.concatenate([truth.position[0], truth.velocity_enu[0], truth.orientation[0]])
    sol = solve_ivp(rhs, (0.0, tau[-1]), y0, method='DOP853', t_eval=tau, rtol=1e-11, atol=1e-10)
    assert sol.success
    return sol.y[:3].T, Rotation.from_quat(sol.y[6:].T)


@pytest.mark.parametrize('scenario', WITH_POSE)
def test_truth_is_kinematically_exact(flights: dict[str, SimulatedFlight], scenario: str) -> None:
    truth = flights[scenario].truth
    position, attitude = _integrate_imu(truth)
    position_error = np.linalg.norm(position - truth.position, axis=1).max()
    attitude_error = (Rotation.from_quat(truth.orientation).inv() * attitude).magnitude().max()
    assert position_error < 0.01  # m, over the whole flight (measured ~1e-5 .. 3e-4 m)
    assert attitude_error < 1e-3 * DEG  # (measured ~2e-6 .. 1e-5 deg)
    rotation = Rotation.from_quat(truth.orientation)
    np.testing.assert_allclose(rotation.apply(truth.velocity), truth.velocity_enu, atol=1e-9)


@pytest.mark.parametrize('scenario', WITH_POSE)
def test_initial_conditions_match_parameters(flights: dict[str, SimulatedFlight], scenario: str) -> None:
    truth = flights[scenario].truth
    p = truth.parameters
    roll, pitch, yaw = _rpy(truth.orientation[:1])[0]
    assert _wrap(np.array([roll - p['roll0'], pitch - p['pitch0'], yaw - p['yaw0']])) == pytest.approx(
        [0, 0, 0], abs=1e-12)
    assert [p['x0'], p['y0'], p['z0']] == pytest.approx(truth.position[0], abs=1e-9)
    assert [p['vx0'], p['vy0'], p['vz0']] == pytest.approx(truth.velocity[0], abs=1e-9)


# ---------------------------------------------------------------------------------------------- sensors

@pytest.mark.parametrize('scenario', WITH_POSE)
def test_stream_rates_and_asynchronous_stamps(flights: dict[str, SimulatedFlight], scenario: str) -> None:
    rec, truth = flights[scenario].record, flights[scenario].truth
    imu_rate, pose_rate, air_rate = RATES[scenario]
    assert 1.7e9 < rec.imu.t[0] < 1.7e9 + 60
    duration = {'xv5_transition': 40.0, 'wake_vortex': 30.0, 'gnss_ahrs': 120.0, 'calibration': 120.0,
                'platform': 40.0, 'long_flight': 120.0}[scenario]
    assert rec.imu.t.size == round(duration * imu_rate) + 1
    for t, rate in ((rec.imu.t, imu_rate), (rec.pose.t, pose_rate), (rec.air_data.t, air_rate)):
        np.testing.assert_allclose(np.diff(t), 1.0 / rate, atol=1e-6)
        assert t[-1] - truth.t[0] <= duration + 1e-9
        assert t.size >= math.floor(duration * rate)
    for t in (rec.pose.t, rec.air_data.t):
        phase = (_tau(t, truth) * imu_rate) % 1.0
        assert np.all(np.minimum(phase, 1.0 - phase) > 0.2)  # >= 1 ms off every IMU sample


@pytest.mark.parametrize('scenario', PLAIN_SENSORS)
def test_imu_bias_is_measured_minus_true(flights: dict[str, SimulatedFlight], scenario: str) -> None:
    rec, truth = flights[scenario].record, flights[scenario].truth
    p, noise = truth.parameters, truth.noise
    rate = RATES[scenario][0]
    for kind, measured, true in (('accel', rec.imu.linear_acceleration, truth.specific_force),
                                 ('gyro', rec.imu.angular_velocity, truth.angular_velocity)):
        residual = measured - true
        sigma = noise[f'{kind}_noise_density'] * math.sqrt(rate)
        bias = [p[f'{kind}_bias_{a}'] for a in 'xyz']
        np.testing.assert_allclose(residual.mean(axis=0), bias, atol=4 * sigma / math.sqrt(len(residual)))
        np.testing.assert_allclose(residual.std(axis=0), sigma, rtol=0.05)


def test_imu_biases_are_in_the_stated_ranges(flights: dict[str, SimulatedFlight]) -> None:
    for name, (accel, gyro) in {'xv5_transition': ((0.05, 0.15), (0.1, 0.3)),
                                'gnss_ahrs': ((0.05, 0.2), (0.2, 0.5))}.items():
        p = flights[name].truth.parameters
        a = np.array([p[f'accel_bias_{x}'] for x in 'xyz'])
        g = np.array([p[f'gyro_bias_{x}'] for x in 'xyz']) / DEG
        assert np.all((np.abs(a) > 0.6 * accel[0]) & (np.abs(a) < 1.4 * accel[1])), a
        assert np.all((np.abs(g) > 0.6 * gyro[0]) & (np.abs(g) < 1.4 * gyro[1])), g
        assert len(set(np.sign(a))) == 2 and len(set(np.sign(g))) == 2  # mixed signs


@pytest.mark.parametrize('scenario', ['xv5_transition', 'wake_vortex'])
def test_vertical_gyro_bias_is_measured_minus_true(flights: dict[str, SimulatedFlight],
                                                   scenario: str) -> None:
    rec, truth = flights[scenario].record, flights[scenario].truth
    p, noise = truth.parameters, truth.noise
    _, _, attitude = _truth_at(truth, rec.pose.t)
    residual = _wrap(_rpy(rec.pose.orientation) - _rpy(attitude))
    for i, name in enumerate(('roll', 'pitch', 'yaw')):
        sigma = noise[f'pose_attitude_sigma_{"xyz"[i]}']
        if sigma == 0.0:  # not measured: 0 in the quaternion
            assert f'pose_{name}_bias' not in p
            np.testing.assert_allclose(_rpy(rec.pose.orientation)[:, i], 0.0, atol=1e-12)
            continue
        tolerance = 4 * sigma / math.sqrt(len(residual))
        assert residual[:, i].mean() == pytest.approx(p[f'pose_{name}_bias'], abs=tolerance)
        assert residual[:, i].std() == pytest.approx(sigma, rel=0.1)
    assert p['pose_roll_bias'] > 0.3 * DEG and p['pose_pitch_bias'] < -0.2 * DEG


def test_pose_positions(flights: dict[str, SimulatedFlight]) -> None:
    np.testing.assert_array_equal(flights['wake_vortex'].record.pose.position, 0.0)
    for name, sigma in (('xv5_transition', (0.6, 0.6, 0.6)), ('gnss_ahrs', (1.5, 1.5, 2.5))):
        rec, truth = flights[name].record, flights[name].truth
        position, _, _ = _truth_at(truth, rec.pose.t)
        residual = rec.pose.position - position
        bias = [truth.parameters[f'pose_position_bias_{a}'] for a in 'xyz']
        tolerance = 4 * max(sigma) / math.sqrt(len(residual))
        np.testing.assert_allclose(residual.mean(axis=0), bias, atol=tolerance)
        np.testing.assert_allclose(residual.std(axis=0), sigma, rtol=0.12)
        assert [truth.noise[f'pose_position_sigma_{a}'] for a in 'xyz'] == list(sigma)


def test_ahrs_misalignment_is_body_rotation_vector(flights: dict[str, SimulatedFlight]) -> None:
    rec, truth = flights['gnss_ahrs'].record, flights['gnss_ahrs'].truth
    _, _, attitude = _truth_at(truth, rec.pose.t)
    # R_measured = R_true Exp(b) Exp(n): the body-frame rotation vector b + n
    residual = (attitude.inv() * Rotation.from_quat(rec.pose.orientation)).as_rotvec()
    bias = np.array([truth.parameters[f'pose_misalignment_{a}'] for a in 'xyz'])
    sigma = np.array([truth.noise[f'pose_attitude_sigma_{a}'] for a in 'xyz'])
    np.testing.assert_allclose(sigma, np.array([0.3, 0.3, 1.0]) * DEG)
    np.testing.assert_allclose(residual.mean(axis=0), bias, atol=4 * sigma.max() / math.sqrt(len(residual)))
    np.testing.assert_allclose(residual.std(axis=0), sigma, rtol=0.12)
    assert np.sign(bias).tolist() == [1.0, -1.0, 1.0]


@pytest.mark.parametrize('scenario', PLAIN_SENSORS)
def test_air_data_is_relative_velocity_in_body_axes(flights: dict[str, SimulatedFlight],
                                                    scenario: str) -> None:
    rec, truth = flights[scenario].record, flights[scenario].truth
    _, velocity, attitude = _truth_at(truth, rec.air_data.t)
    expected = attitude.inv().apply(velocity - truth.wind_at_air_data)
    residual = rec.air_data.velocity - expected
    sigma = [truth.noise[f'air_data_sigma_{a}'] for a in 'xyz']
    bias = [truth.parameters[f'air_data_bias_{a}'] for a in 'xyz']
    np.testing.assert_allclose(residual.mean(axis=0), bias, atol=4 * 0.3 / math.sqrt(len(residual)))
    np.testing.assert_allclose(residual.std(axis=0), sigma, rtol=0.12)
    assert np.all(rec.air_data.velocity[:, 0] > 3.0)  # flying forward through the air
    tau_air, tau_imu = _tau(truth.wind_t, truth), _tau(truth.t, truth)
    # wind at the IMU samples and at the air-data samples is one field (turbulence: rough but continuous)
    interpolated = np.column_stack([np.interp(tau_air, tau_imu, truth.wind[:, i]) for i in range(3)])
    difference = interpolated - truth.wind_at_air_data
    assert np.sqrt(np.mean(difference ** 2)) < 0.1 and np.abs(difference).max() < 0.5


# ---------------------------------------------------------------------------------------------- scenarios

def _assert_hover_at_3m(truth: Truth) -> None:
    assert truth.position[-1, 2] == pytest.approx(3.0, abs=1.0)
    assert np.linalg.norm(truth.velocity_enu[-1]) < 1.0


def test_xv5_transition_shape(flights: dict[str, SimulatedFlight]) -> None:
    truth = flights['xv5_transition'].truth
    rpy = _rpy(truth.orientation) / DEG
    assert np.linalg.norm(truth.velocity_enu[0, :2]) == pytest.approx(25.0, abs=1.5)
    assert truth.position[0, 2] == pytest.approx(55.0, abs=1.0)  # 180 ft
    _assert_hover_at_3m(truth)
    assert rpy[0, 2] == pytest.approx(30.0, abs=1.0)
    assert 2.0 < rpy[-1, 2] - rpy[0, 2] < 6.0  # slow heading change
    assert rpy[:, 1].min() < -6.0  # flare: nose up (ROS pitch < 0)
    assert 5.0 < np.abs(rpy[:, 0]).max() < 10.0  # crossrange corrections
    assert np.mean(truth.wind, axis=0) @ truth.velocity_enu[0] < -5.0 * 24.0  # ~6 m/s headwind
    assert 0.6 < np.std(truth.wind[:, :2], axis=0).mean() < 1.6  # gusty
    assert truth.wake_windows == []


@pytest.mark.parametrize('duration', [20.0, 65.0])
def test_xv5_other_durations_still_end_in_hover(duration: float) -> None:
    truth = sim.simulate('xv5_transition', 3, duration=duration).truth
    assert _tau(truth.t, truth)[-1] == pytest.approx(duration)
    _assert_hover_at_3m(truth)


def _wake_inside(truth: Truth, t: np.ndarray) -> np.ndarray:
    tau = _tau(t, truth)
    return np.any([(tau >= a) & (tau <= b) for a, b in truth.wake_windows], axis=0)


@pytest.mark.parametrize('duration', [None, 45.0])
def test_wake_crossing(flights: dict[str, SimulatedFlight], duration: float | None) -> None:
    truth = flights['wake_vortex'].truth if duration is None else sim.simulate(
        'wake_vortex', 2, duration=duration).truth
    (start, end), = truth.wake_windows
    middle = 0.5 * _tau(truth.t[-1:], truth)[0]
    assert start < middle - 5.0 and end > middle + 5.0 and end - start < 14.0  # ~12-18 s +/- 3 s
    inside = _wake_inside(truth, truth.wind_t)
    speed = np.linalg.norm(truth.wind_at_air_data, axis=1)
    assert 8.0 < speed[inside].max() < 13.0  # ~10 m/s peak swirl + the other vortex
    assert speed[~inside].max() < 0.4  # outside: below the air-data noise (0.3 m/s per axis)
    assert np.linalg.norm(truth.wind[~_wake_inside(truth, truth.t)], axis=1).max() < 1.0
    roll = _rpy(truth.orientation)[:, 0] / DEG
    assert 10.0 < np.abs(roll[_wake_inside(truth, truth.t)]).max() < 25.0  # vortex upset
    assert np.linalg.norm(truth.velocity_enu, axis=1) == pytest.approx(120.0, abs=3.0)
    assert truth.position[:, 2] == pytest.approx(3000.0, abs=10.0)


def test_gnss_ahrs_shape(flights: dict[str, SimulatedFlight]) -> None:
    truth = flights['gnss_ahrs'].truth
    rpy = _rpy(truth.orientation) / DEG
    assert 25.0 < np.abs(rpy[:, 0]).max() < 35.0  # banked turns
    assert np.all((truth.position[:, 2] > 50.0) & (truth.position[:, 2] < 100.0))
    assert np.ptp(truth.position[:, 2]) > 20.0  # climbs
    ground_speed = np.linalg.norm(truth.velocity_enu[:, :2], axis=1)
    assert 12.0 < ground_speed.mean() < 18.0
    np.testing.assert_allclose(truth.wind.mean(axis=0), [3.54, 3.54, 0.0], atol=0.5)  # 5 m/s from SW
    air = flights['gnss_ahrs'].record.air_data.velocity
    assert np.median(air[:, 0]) == pytest.approx(15.0, abs=0.5)


def test_deterministic_per_seed_and_varied_across_seeds() -> None:
    a, b = sim.simulate('gnss_ahrs', 7, duration=20.0), sim.simulate('gnss_ahrs', 7, duration=20.0)
    c = sim.simulate('gnss_ahrs', 8, duration=20.0)
    np.testing.assert_array_equal(a.record.imu.linear_acceleration, b.record.imu.linear_acceleration)
    np.testing.assert_array_equal(a.record.pose.orientation, b.record.pose.orientation)
    np.testing.assert_array_equal(a.truth.wind, b.truth.wind)
    assert a.truth.parameters == b.truth.parameters
    assert not np.allclose(a.record.air_data.velocity, c.record.air_data.velocity)
    for name in ('accel_bias_x', 'gyro_bias_y', 'pose_misalignment_z'):
        assert a.truth.parameters[name] != c.truth.parameters[name]
        assert a.truth.parameters[name] == pytest.approx(c.truth.parameters[name], rel=1.0)  # near nominal
    np.testing.assert_array_equal(a.truth.position, c.truth.position)  # same flight, other sensors


# ---------------------------------------------------------------------------------------------- files

def _assert_same_truth(loaded: Truth, truth: Truth) -> None:
    for name in ('t', 'position', 'orientation', 'velocity', 'velocity_enu', 'angular_velocity',
                 'specific_force', 'wind', 'wind_t', 'wind_at_air_data'):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(truth, name), err_msg=name)
    assert loaded.parameters == truth.parameters
    assert loaded.noise == truth.noise
    assert loaded.wake_windows == truth.wake_windows
    assert loaded.attitude_model == truth.attitude_model


def test_truth_round_trip(tmp_path, flights: dict[str, SimulatedFlight]) -> None:
    bag = tmp_path / 'flight'
    assert load_truth(bag) is None
    written = save_truth(bag, flights['wake_vortex'])
    assert written == tmp_path / 'flight.truth.npz' == truth_path(bag)
    _assert_same_truth(load_truth(bag), flights['wake_vortex'].truth)
    with pytest.raises(BagError, match='exists'):
        save_truth(bag, flights['gnss_ahrs'])
    save_truth(bag, flights['gnss_ahrs'], overwrite=True)
    _assert_same_truth(load_truth(str(bag)), flights['gnss_ahrs'].truth)
    assert load_truth_parameters(bag) == flights['gnss_ahrs'].truth.parameters
    assert sorted(p.name for p in tmp_path.iterdir()) == ['flight.truth.npz']  # no temporary left


def test_corrupt_truth_is_a_bag_error(tmp_path) -> None:
    truth_path(tmp_path / 'flight').write_bytes(b'not a zip file')
    with pytest.raises(BagError, match='flight.truth.npz'):
        load_truth(tmp_path / 'flight')
    with pytest.raises(BagError, match='flight.truth.npz'):
        load_truth_parameters(tmp_path / 'flight')
    assert load_truth_parameters(tmp_path / 'other') is None


def test_write_simulation_wiring(tmp_path, monkeypatch, flights: dict[str, SimulatedFlight]) -> None:
    calls = []
    monkeypatch.setattr(sim, 'write_input_bag', lambda path, record, **kw: calls.append((path, record, kw)))
    flight = flights['xv5_transition']
    bag = tmp_path / 'xv5'
    assert sim.write_simulation(bag, flight, storage='sqlite3') == truth_path(bag)
    staged = calls[0][2].pop('staged')  # written into a temporary, renamed into place with the truth
    assert staged.name == bag.name and staged.parent.parent == tmp_path and not staged.exists()
    assert calls == [(bag, flight.record, {'storage': 'sqlite3', 'overwrite': False})]
    _assert_same_truth(load_truth(bag), flight.truth)
    with pytest.raises(BagError, match='exists'):  # refused before the bag is touched
        sim.write_simulation(bag, flight)
    assert len(calls) == 1
    sim.write_simulation(bag, flight, overwrite=True)
    assert calls[-1][2]['storage'] == 'mcap' and calls[-1][2]['overwrite'] is True


def test_write_simulation_bag_round_trip(tmp_path) -> None:
    pytest.importorskip('rosbags')
    from flight_state_estimator.bagio import read_flight

    flight = sim.simulate('xv5_transition', duration=20.0)
    bag = tmp_path / 'xv5'
    sim.write_simulation(bag, flight)
    record = read_flight(bag, need_pose=True, need_air_data=True)
    for mine, theirs, fields in ((flight.record.imu, record.imu, ('angular_velocity', 'linear_acceleration')),
                                 (flight.record.pose, record.pose, ('position', 'orientation')),
                                 (flight.record.air_data, record.air_data, ('velocity',))):
        np.testing.assert_allclose(theirs.t, mine.t, atol=1e-6, rtol=0)
        for name in fields:
            np.testing.assert_allclose(getattr(theirs, name), getattr(mine, name), atol=1e-12, err_msg=name)
    _assert_same_truth(load_truth(bag), flight.truth)


# ---------------------------------------------------------------------------------------------- calibration

def test_calibration_imu_reads_scaled_true_inputs(flights: dict[str, SimulatedFlight]) -> None:
    rec, truth = flights['calibration'].record, flights['calibration'].truth
    p, noise = truth.parameters, truth.noise
    S = np.diag([p[f'gyro_scale_{a}'] for a in 'xyz'])
    pairs = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
    for (i, j), e in zip(pairs, ('xy', 'xz', 'yx', 'yz', 'zx', 'zy')):
        S[i, j] = p[f'gyro_misalignment_{e}']
    assert np.abs(np.diag(S)).min() > 0.005
    residual = rec.imu.angular_velocity - truth.angular_velocity @ (np.eye(3) + S).T
    sigma = noise['gyro_noise_density'] * math.sqrt(200.0)
    bias = [p[f'gyro_bias_{a}'] for a in 'xyz']
    np.testing.assert_allclose(residual.mean(axis=0), bias, atol=4 * sigma / math.sqrt(len(residual)))
    np.testing.assert_allclose(residual.std(axis=0), sigma, rtol=0.05)


def test_calibration_streams_are_late_and_air_data_are_airspeed_and_vane_angles(
        flights: dict[str, SimulatedFlight]) -> None:
    rec, truth = flights['calibration'].record, flights['calibration'].truth
    p = truth.parameters
    assert p['pose_delay'] == 0.1 and p['air_data_delay'] == 0.15
    late = rec.pose.t - p['pose_delay'] >= truth.t[0]
    position, _, _ = _truth_at(truth, rec.pose.t[late] - p['pose_delay'])
    residual = rec.pose.position[late] - position
    np.testing.assert_allclose(residual.mean(axis=0), 0.0, atol=4 * 0.8 / math.sqrt(len(residual)))
    np.testing.assert_allclose(residual.std(axis=0), [0.5, 0.5, 0.8], rtol=0.12)  # not 0.1 s x 15 m/s
    late = rec.air_data.t - p['air_data_delay'] >= truth.t[0]
    _, velocity, attitude = _truth_at(truth, rec.air_data.t[late] - p['air_data_delay'])
    flu = attitude.inv().apply(velocity - truth.wind_at_air_data[late])
    u, v, w = flu[:, 0], -flu[:, 1], -flu[:, 2]  # body FRD
    speed = np.linalg.norm(flu, axis=1)
    true = np.column_stack([speed, np.arctan2(w, u), np.arcsin(v / speed)])
    names = ('airspeed', 'alpha', 'beta')
    scale = np.array([p[f'air_data_{n}_scale'] for n in names])
    bias = np.array([p[f'air_data_{n}_bias'] for n in names])
    residual = rec.air_data.velocity[late] - ((1.0 + scale) * true + bias)
    sigma = np.array([truth.noise[f'air_data_sigma_{a}'] for a in 'xyz'])
    np.testing.assert_allclose(residual.mean(axis=0), 0.0, atol=4 * sigma.max() / math.sqrt(len(residual)))
    np.testing.assert_allclose(residual.std(axis=0), sigma, rtol=0.12)
    assert np.ptp(true[:, 1]) > 4 * DEG and np.ptp(true[:, 2]) > 2 * DEG  # the vanes are excited
    mean_wind = np.array([p['wind_x'], p['wind_y'], p['wind_z']])
    np.testing.assert_allclose(truth.wind_at_air_data - mean_wind, 0.0, atol=1e-12)


def test_platform_rates_are_not_measured_and_it_drifts(flights: dict[str, SimulatedFlight]) -> None:
    rec, truth = flights['platform'].record, flights['platform'].truth
    p = truth.parameters
    np.testing.assert_array_equal(rec.imu.angular_velocity, 0.0)
    drift = np.array([p[f'platform_drift_{a}'] for a in 'xyz'])
    np.testing.assert_allclose(truth.angular_velocity, np.broadcast_to(drift, truth.angular_velocity.shape))
    assert 'gyro_bias_x' not in p and np.abs(_rpy(truth.orientation)[:, :2]).max() < 2 * DEG  # near level


def test_long_flight_gyro_bias_drifts_as_a_random_walk_and_its_truth_is_the_mean(
        flights: dict[str, SimulatedFlight], tmp_path) -> None:
    flight = flights['long_flight']
    rec, truth = flight.record, flight.truth
    assert all(flights[name].truth.gyro_bias is None for name in PAPER_SCENARIOS)
    bias = truth.gyro_bias
    assert bias.shape == (len(rec.imu.t), 3)
    steps = np.diff(bias, axis=0) / np.sqrt(np.diff(rec.imu.t))[:, None]
    np.testing.assert_allclose(steps.std(axis=0), 2e-6, rtol=0.05)  # the stated random-walk density
    np.testing.assert_allclose([truth.parameters[f'gyro_bias_{a}'] for a in 'xyz'], bias.mean(axis=0))
    white = rec.imu.angular_velocity - truth.angular_velocity - bias  # only the white noise is left
    sigma = truth.noise['gyro_noise_density'] * 10.0
    np.testing.assert_allclose(white.mean(axis=0), 0.0, atol=4 * sigma / math.sqrt(len(white)))
    path = tmp_path / 'long'
    save_truth(path, flight)
    np.testing.assert_array_equal(load_truth(path).gyro_bias, bias)


def test_long_flight_runs_for_hours_other_scenarios_up_to_one() -> None:
    with pytest.raises(ConfigError, match=r'\[20, 14400\] for scenario long_flight'):
        sim.simulate('long_flight', duration=14401.0)
    with pytest.raises(ConfigError, match=r'\[20, 3600\] for scenario gnss_ahrs'):
        sim.simulate('gnss_ahrs', duration=3601.0)
