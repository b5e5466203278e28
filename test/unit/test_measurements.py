"""Residual Jacobians of every measurement model and of the priors against central differences of the
residuals, through the whole evaluate() chain (kinematics, interpolation, parameter coordinates)."""

import numpy as np
import pytest

from flight_state_estimator.core import kinematics as K
from flight_state_estimator.core.evaluation import evaluate
from flight_state_estimator.core.frames import (
    ENU_FROM_NED,
    FLU_FROM_FRD,
    R_from_euler,
    exp_so3,
    ros_quaternion_from_R_nb,
)
from flight_state_estimator.core.options import AirDataOptions, EstimatorOptions, ImuOptions, PoseOptions
from flight_state_estimator.core.problem import build_problem, initial_values
from flight_state_estimator.core.records import AirDataSeries, FlightRecord, ImuSeries, PoseSeries

G = 9.80665


def synthetic_record(pitch=0.1, seed=0, n=300):
    rng = np.random.default_rng(seed)
    t = 1.7e9 + np.arange(n) / 100.0
    s = np.linspace(0, 1, n)[:, None]
    gyro = 0.2 * np.sin(2 * np.pi * s * np.array([1.3, 0.7, 0.4]))
    accel = np.array([0.5, 0.1, -G]) + np.cos(2 * np.pi * s * np.array([0.5, 1.1, 0.9]))
    traj = K.propagate(t - t[0], gyro, accel, p0=np.array([5.0, 3.0, -60.0]), u0=np.array([20.0, 0.5, 1.0]),
                       R0=R_from_euler(pitch, 0.2, 0.5), accel_bias=np.zeros(3), gyro_bias=np.zeros(3),
                       gravity=G, sensitivities=False)
    tp = t[3::7] + 0.0013
    st = K.states_at(traj, tp - t[0])
    Rm = st.R @ exp_so3(np.array([0.01, -0.02, 0.015]))
    position = st.p @ ENU_FROM_NED.T + rng.normal(0, 0.5, (tp.size, 3))
    pose = PoseSeries(tp, position, ros_quaternion_from_R_nb(Rm))
    ta = t[1::4] + 0.0007
    sa = K.states_at(traj, ta - t[0])
    va = np.einsum('mji,mj->mi', sa.R, sa.v) @ FLU_FROM_FRD.T + rng.normal(0, 0.3, (ta.size, 3))
    imu = ImuSeries(t, gyro @ FLU_FROM_FRD.T, accel @ FLU_FROM_FRD.T)
    return FlightRecord(imu=imu, pose=pose, air_data=AirDataSeries(ta, va))


def options(model, prior=None):
    return EstimatorOptions(
        imu=ImuOptions(),
        pose=PoseOptions(position_sigma=(0.5, 0.6, 0.7), estimate_position_bias=(True, False, True),
                         attitude_sigma=(0.01, 0.012, 0.02), attitude_model=model),
        air_data=AirDataOptions(sigma=(0.3, 0.3, 0.4), estimate_bias=(True, True, True)),
        prior=prior or {},
    )


@pytest.mark.parametrize('model,pitch', [('euler', 0.1), ('misalignment', 0.1), ('misalignment', 1.5)])
def test_evaluate_jacobian_matches_central_differences(model, pitch):
    prior = {'yaw0': (0.3, 0.1), 'gyro_bias_x': (0.0, 0.01), 'x0': (1.0, 2.0), 'vy0': (0.5, 1.0)}
    problem = build_problem(synthetic_record(pitch), options(model, prior))
    values = initial_values(problem)
    values.pose_attitude_bias[:] = [0.004, -0.003, 0.006]
    values.accel_bias[:] = [0.02, -0.01, 0.03]
    ev = evaluate(problem, values)
    free = problem.layout.free
    for c in range(free.size):
        h = 1e-6
        e = np.zeros(free.size)
        e[c] = h
        rp = evaluate(problem, problem.layout.stepped(values, e), jacobian=False).r
        rm = evaluate(problem, problem.layout.stepped(values, -e), jacobian=False).r
        fd = (rp - rm) / (2 * h)
        scale = np.abs(fd).max()
        assert np.abs(fd - ev.J[:, c]).max() <= 1e-6 * scale + 1e-9, problem.layout.free_names[c]


def test_an_attitude_step_keeps_the_velocity_over_ground():
    """The velocity coordinates are the velocity over ground (NED): turning the body turns u0 with it."""
    problem = build_problem(synthetic_record(), options('euler'))
    layout, values = problem.layout, initial_values(problem)
    assert layout.world_velocity and np.linalg.norm(values.u0) > 10.0
    step = np.zeros(layout.free.size)
    step[layout.free_names.index('yaw0')] = 0.4
    turned = layout.stepped(values, step)
    assert not np.allclose(turned.u0, values.u0)
    assert turned.R0 @ turned.u0 == pytest.approx(values.R0 @ values.u0, abs=1e-12)
    step[:] = 0.0
    step[layout.free_names.index('vx0')] = 1.5
    moved = layout.stepped(values, step)
    assert moved.R0 @ moved.u0 == pytest.approx(values.R0 @ values.u0 + [1.5, 0, 0], abs=1e-12)


def test_the_public_covariance_does_not_depend_on_the_internal_velocity_coordinates():
    """The same information in body or over-ground velocity coordinates gives the same public error bars
    (``public_jacobian`` follows the coordinates)."""
    # the priors (public rows) separate the position from the pose's position bias
    problem = build_problem(synthetic_record(), options('misalignment', {'x0': (0.0, 1.0), 'z0': (0.0, 1.0)}))
    layout, values = problem.layout, initial_values(problem)

    def public_covariance():
        J = evaluate(problem, values).J
        T = layout.public_jacobian(values)[:, layout.free]
        return T @ np.linalg.inv(J.T @ J) @ T.T

    over_ground = public_covariance()
    layout.world_velocity = False
    try:
        body = public_covariance()
    finally:
        layout.world_velocity = True
    scale = np.sqrt(np.outer(np.diag(body), np.diag(body)))
    assert np.abs(over_ground - body).max() / scale.max() < 1e-8
    assert np.abs((over_ground - body) / scale).max() < 1e-6


def test_parameter_count_and_names_follow_the_config():
    problem = build_problem(synthetic_record(), options('euler'))
    names = problem.layout.free_names
    assert names[:9] == ['x0', 'y0', 'z0', 'vx0', 'vy0', 'vz0', 'roll0', 'pitch0', 'yaw0']
    assert 'pose_position_bias_x' in names and 'pose_position_bias_y' not in names
    assert {'pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias'} <= set(names)
    assert len(names) == 15 + 2 + 3 + 3


def fd_check(problem, values, tol=1e-6):
    """Every free column of evaluate()'s Jacobian against central differences of the residuals."""
    ev = evaluate(problem, values)
    free = problem.layout.free
    for c in range(free.size):
        h = 1e-6
        e = np.zeros(free.size)
        e[c] = h
        rp = evaluate(problem, problem.layout.stepped(values, e), jacobian=False).r
        rm = evaluate(problem, problem.layout.stepped(values, -e), jacobian=False).r
        fd = (rp - rm) / (2 * h)
        scale = np.abs(fd).max()
        assert np.abs(fd - ev.J[:, c]).max() <= tol * scale + 1e-9, problem.layout.free_names[c]
    return ev


def test_imu_calibration_columns_through_evaluate():
    imu = ImuOptions(estimate_accel_scale=(True, True, True), estimate_gyro_scale=(True, False, True),
                     estimate_accel_misalignment=(True, True, True),
                     estimate_gyro_misalignment=(True,) * 6)
    opts = options('misalignment')
    opts = EstimatorOptions(imu=imu, pose=opts.pose, air_data=opts.air_data)
    problem = build_problem(synthetic_record(), opts)
    names = problem.layout.free_names
    assert problem.layout.imu_keys == ('accel_scale', 'accel_misalignment', 'gyro_scale', 'gyro_misalignment')
    assert 'gyro_scale_y' not in names and {'accel_misalignment_yx', 'gyro_misalignment_xz'} <= set(names)
    assert 'accel_misalignment_xy' not in names  # 3 flags: the lower triangle only
    values = initial_values(problem)
    values.gyro_scale[:] = [0.01, 0.0, -0.02]
    values.accel_misalignment[:] = [0.0, 0.0, 0.003, 0.0, -0.002, 0.004]
    values.gyro_misalignment[:] = [0.002, -0.001, 0.003, 0.001, -0.002, 0.004]
    fd_check(problem, values)


def test_imu_calibration_public_signs_follow_flu():
    # A public FLU cross-coupling term S_flu[i, j] is the FRD element times the signs of axes i and j.
    from flight_state_estimator.core.kinematics import OFF_DIAGONAL, imu_calibration
    from flight_state_estimator.core.parameters import ParameterLayout, imu_calibration_block

    layout = ParameterLayout.build([], set(), (imu_calibration_block('gyro_misalignment'),))
    values = layout.initial(np.zeros(3), np.zeros(3), np.eye(3))
    values.gyro_misalignment[:] = np.arange(1.0, 7.0)
    S_frd = imu_calibration(values.blocks, layout.imu_keys).gyro
    S_flu = FLU_FROM_FRD @ S_frd @ FLU_FROM_FRD.T
    public = layout.public_values(values)
    for i, j in OFF_DIAGONAL:
        assert public[f'gyro_misalignment_{"xyz"[i]}{"xyz"[j]}'] == pytest.approx(S_flu[i, j])


def test_delay_columns_through_evaluate():
    opts = options('euler')
    opts = EstimatorOptions(imu=opts.imu, pose=PoseOptions(**{**opts.pose.__dict__, 'estimate_delay': True}),
                            air_data=AirDataOptions(**{**opts.air_data.__dict__, 'estimate_delay': True}))
    problem = build_problem(synthetic_record(), opts)
    names = problem.layout.free_names
    assert names.count('pose_delay') == 1 and 'air_data_delay' in names
    values = initial_values(problem)
    values.pose_delay[:] = 0.03
    values.air_data_delay[:] = -0.02
    fd_check(problem, values, tol=2e-6)


def angles_from_flu(v_flu):
    """(V, alpha, beta) of body FLU air-relative velocities: alpha = atan2(w, u), beta = asin(v / V), FRD."""
    u, v, w = v_flu[:, 0], -v_flu[:, 1], -v_flu[:, 2]
    V = np.linalg.norm(v_flu, axis=1)
    return np.column_stack([V, np.arctan2(w, u), np.arcsin(v / V)])


@pytest.mark.parametrize('encoding', ['velocity', 'airspeed_angles', 'airspeed'])
def test_air_data_models_through_evaluate(encoding):
    rec = synthetic_record()
    if encoding != 'velocity':
        rec.air_data = AirDataSeries(rec.air_data.t, angles_from_flu(rec.air_data.velocity))
    sigma = {'velocity': (0.3, 0.3, 0.4), 'airspeed_angles': (0.3, 0.01, 0.01), 'airspeed': (0.3, 0.0, 0.0)}
    air = AirDataOptions(sigma=sigma[encoding], encoding=encoding, estimate_bias=(True, True, True),
                         estimate_scale=(True, True, True), estimate_wind=(True, True, True),
                         estimate_delay=True)
    opts = EstimatorOptions(pose=options('euler').pose, air_data=air)
    problem = build_problem(rec, opts)
    names = problem.layout.free_names
    assert {'wind_x', 'wind_y', 'wind_z', 'air_data_delay'} <= set(names)
    if encoding == 'airspeed_angles':
        assert {'air_data_alpha_bias', 'air_data_beta_scale', 'air_data_airspeed_scale'} <= set(names)
    if encoding == 'airspeed':
        assert 'air_data_alpha_bias' not in names and 'air_data_airspeed_bias' in names
    values = initial_values(problem)
    values.wind[:] = [2.0, -3.0, 0.5]
    values.air_data_scale[:] = 0.02
    values.air_data_bias[:] = 0.01
    values.air_data_delay[:] = 0.05
    fd_check(problem, values, tol=2e-6)


def test_airspeed_angles_convention_and_wind_output():
    # Air data in the angles encoding built from the truth with a known wind: the model reproduces
    # them exactly, and the wind output is that wind.
    from flight_state_estimator.core.results import Estimate

    rec = synthetic_record()
    air = AirDataOptions(sigma=(0.3, 0.01, 0.01), encoding='airspeed_angles',
                         estimate_wind=(True, True, True))
    problem = build_problem(rec, EstimatorOptions(pose=options('euler').pose, air_data=air))
    values = initial_values(problem)
    wind_ned = np.array([3.0, -4.0, 0.5])
    st = K.states_at(evaluate(problem, values).traj, problem.air_data.t)
    u = np.einsum('mji,mj->mi', st.R, st.v - wind_ned)
    V = np.linalg.norm(u, axis=1)
    problem.air_data.value[:] = np.column_stack([V, np.arctan2(u[:, 2], u[:, 0]), np.arcsin(u[:, 1] / V)])
    values.wind[:] = wind_ned
    ev = evaluate(problem, values)
    air_term = ev.terms[[m.kind for m in problem.measurements].index('airspeed_angles')]
    assert np.abs(air_term.r).max() < 1e-9
    assert np.allclose(problem.air_data.air_velocity(st, problem.layout.theta(values, ('air_data_bias',
                       'air_data_scale', 'wind'))), u)
    est = Estimate.__new__(Estimate)
    est.problem, est.values, est.trajectory = problem, values, ev.traj
    est.uncertainty, est._state_covariance = None, np.zeros((problem.t.size, 9, 9))
    assert np.allclose(est.wind().velocity, wind_ned @ ENU_FROM_NED.T, atol=1e-9)
    assert np.allclose(problem.layout.public_values(values)['wind_x'], wind_ned[1])  # east


def test_wind_covariance_is_the_state_jacobian_plus_the_air_data_noise():
    """w = v - R u_air: dw/d(phi, v) against central differences (R' = Exp(dphi) R, fixed axes), and
    the air-data noise R diag(sigma^2 / (1 + k)^2) R^T for the velocity encoding."""
    from flight_state_estimator.core import results
    from flight_state_estimator.core.frames import exp_so3

    rng = np.random.default_rng(5)
    R = exp_so3(rng.normal(size=(4, 3)))
    v, u = rng.normal(size=(4, 3)) * 10, rng.normal(size=(4, 3)) * 20
    Ru = np.einsum('mij,mj->mi', R, u)

    def wind(x: np.ndarray) -> np.ndarray:  # x = (dphi, dv), (4, 6)
        return v + x[:, 3:] - np.einsum('mij,mj->mi', exp_so3(x[:, :3]) @ R, u)

    J = np.empty((4, 3, 6))
    for k in range(6):
        step = np.zeros((4, 6))
        step[:, k] = 1e-6
        J[:, :, k] = (wind(step) - wind(-step)) / 2e-6
    A = rng.normal(size=(4, 9, 9))
    P = A @ np.swapaxes(A, 1, 2)
    t = np.arange(4.0)
    got = results._wind_covariance(P, t, t + 0.1, Ru, R, np.zeros((4, 3, 3)))
    np.testing.assert_allclose(got, J @ P[:, :6, :6] @ np.swapaxes(J, 1, 2), rtol=1e-6)

    from flight_state_estimator.core.measurements import air_data_measurement

    air = air_data_measurement(t, rng.normal(size=(4, 3)) * 20, (0.3, 0.2, 0.1), (), '/air_data',
                               estimate_scale=(True, True, True))
    theta = np.concatenate([np.zeros(3), [0.1, -0.05, 0.02]])
    noise = results._air_velocity_noise(air, theta, air.air_velocity(None, theta))
    expected = np.diag((np.array([0.3, 0.2, 0.1]) / (1 + theta[3:])) ** 2)  # FRD: only signs flip from FLU
    np.testing.assert_allclose(noise, np.broadcast_to(expected, (4, 3, 3)), rtol=1e-8, atol=1e-14)
    got = results._wind_covariance(np.zeros((4, 9, 9)), t, t, Ru, R, noise)
    np.testing.assert_allclose(got, R @ expected @ np.swapaxes(R, 1, 2), rtol=1e-8, atol=1e-14)
