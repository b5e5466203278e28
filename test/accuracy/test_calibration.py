"""Issue 4's models against simulated truth: instrument calibration (IMU scale factors and
cross-coupling, air-data scale, vane offsets and upwash), a constant wind, time delays and the paper's
inertial-platform mode. Every estimated term must lie within 3 of its reported standard errors."""

from dataclasses import replace

import numpy as np
import pytest

from flight_state_estimator.core import estimate
from flight_state_estimator.params import load_settings
from flight_state_estimator.sim.flight import simulate
from flight_state_estimator.sim.sensors import SensorErrors

CALIBRATION_TERMS = ('gyro_scale_', 'wind_', 'air_data_', '_delay', 'platform_drift_', 'accel_bias_',
                     'gyro_bias_', 'pose_misalignment_', 'gyro_misalignment_', 'accel_misalignment_',
                     'accel_scale_')


def z_scores(flight, est):
    values, se = est.parameter_values(), est.standard_errors()
    return {n: (values[n] - flight.truth.parameters[n]) / se[n] for n in est.problem.layout.free_names
            if n.startswith(CALIBRATION_TERMS) or n.endswith('_delay')}


def assert_within_three_se(flight, est, expected):
    assert est.converged, est.message
    z = z_scores(flight, est)
    assert expected <= set(z), expected - set(z)
    assert all(abs(v) < 3.0 for v in z.values()), {k: round(v, 2) for k, v in z.items() if abs(v) >= 3.0}
    return z


@pytest.fixture(scope='module')
def calibration():
    flight = simulate('calibration', 0)
    return flight, estimate(flight.record, load_settings('calibration').estimator)


def test_calibration_flight_recovers_every_term(calibration):
    flight, est = calibration
    expected = {'gyro_scale_x', 'gyro_scale_y', 'gyro_scale_z', 'wind_x', 'wind_y', 'wind_z',
                'air_data_airspeed_scale', 'air_data_alpha_scale', 'air_data_alpha_bias',
                'air_data_beta_bias',
                'pose_delay', 'air_data_delay'}
    assert_within_three_se(flight, est, expected)
    se = est.standard_errors()
    assert se['pose_delay'] < 0.005 and se['air_data_delay'] < 0.02  # s: a 0.1-0.15 s lag is resolved
    assert se['wind_x'] < 0.1 and se['air_data_alpha_bias'] < np.radians(0.3)
    assert est.identifiability()['weak_parameters'] == []


def test_wind_output_is_the_constant_wind_where_the_air_data_fit(calibration):
    flight, est = calibration
    wind = est.outputs().wind
    truth = np.array([flight.truth.parameters[f'wind_{a}'] for a in 'xyz'])
    err = wind.velocity - truth
    # Per sample: the estimated constant wind plus the air-data residual (0.3 m/s airspeed, 0.3 deg vanes
    # at 15 m/s: ~0.1 m/s); no systematic error left.
    assert np.sqrt(np.mean(err**2, axis=0)).max() < 0.4
    assert np.abs(err.mean(axis=0)).max() < 0.05


@pytest.mark.parametrize('delay', [0.1, 0.2])
def test_radar_latency_of_the_xv5_flight_is_estimated(delay):
    flight = simulate('xv5_transition', 1, errors=SensorErrors(pose_delay=delay))
    settings = load_settings('xv5_transition', sets=['pose.estimate_delay=true'])
    est = estimate(flight.record, settings.estimator)
    assert_within_three_se(flight, est, {'pose_delay'})
    assert est.standard_errors()['pose_delay'] < 0.02


def test_airspeed_only_gives_the_wind_and_the_airspeed_scale():
    errors = replace(SensorErrors(), air_data_encoding='airspeed', air_data_scale=(0.04, 0.0, 0.0))
    flight = simulate('calibration', 2, errors=errors)
    settings = load_settings('calibration', sets=[
        'air_data.encoding=airspeed', 'air_data.sigma=[0.3,0.0,0.0]',
        'air_data.estimate_bias=[false,false,false]', 'air_data.estimate_scale=[true,false,false]',
        'air_data.estimate_delay=false', 'pose.estimate_delay=false',
        'imu.estimate_gyro_scale=[false,false,false]',
        # the airspeed hardly sees a vertical wind (it is one unknown with the airspeed scale here)
        'air_data.estimate_wind=[true,true,false]'])
    est = estimate(flight.record, settings.estimator)
    assert_within_three_se(flight, est, {'wind_x', 'wind_y', 'air_data_airspeed_scale'})


def test_platform_drift_rates_recovered():
    flight = simulate('platform', 0)
    est = estimate(flight.record, load_settings('platform').estimator)
    z = assert_within_three_se(flight, est, {'platform_drift_x', 'platform_drift_y', 'platform_drift_z'})
    se = est.standard_errors()
    assert se['platform_drift_x'] < np.radians(0.005) and se['platform_drift_y'] < np.radians(0.005)
    assert 'gyro_bias_x' not in est.parameter_values() and len(z) >= 4


def test_gyro_cross_coupling_recovered():
    from flight_state_estimator.sim.sensors import ERRORS

    misalignment = (0.003, -0.002, 0.004, 0.001, -0.003, 0.002)
    errors = replace(ERRORS['calibration'], gyro_misalignment=misalignment)
    flight = simulate('calibration', 0, errors=errors)
    flags = 'imu.estimate_gyro_misalignment=[true,true,true,true,true,true]'
    # Six weakly excited cross-coupling terms: the damped iteration needs about 33 iterations.
    settings = load_settings('calibration', sets=[flags, 'solver.max_iterations=60'])
    est = estimate(flight.record, settings.estimator)
    names = {f'gyro_misalignment_{e}' for e in ('xy', 'xz', 'yx', 'yz', 'zx', 'zy')}
    assert_within_three_se(flight, est, names | {'gyro_scale_x', 'gyro_scale_y', 'gyro_scale_z'})
