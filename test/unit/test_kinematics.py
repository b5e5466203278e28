"""Kinematics: the vectorised strapdown against a sequential reference, sensitivities against central
finite differences (relative error < 1e-6), and the noise adjoint against its forward map."""

import numpy as np
import pytest

from flight_state_estimator.core import kinematics as K
from flight_state_estimator.core.frames import R_from_euler, exp_so3, log_so3

G = 9.80665


def imu_series(n=400, rate=100.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate + rng.uniform(0, 0.002, n).cumsum() * 0.01
    s = np.linspace(0, 1, n)[:, None]
    gyro = 0.3 * np.sin(2 * np.pi * s * np.array([1.3, 0.7, 0.4]) + np.array([0.1, 1.0, 2.0]))
    accel = np.array([1.0, 0.2, -G]) + 2.0 * np.cos(2 * np.pi * s * np.array([0.5, 1.1, 0.9]))
    return t, gyro, accel


PARAMS = dict(p0=np.array([10.0, -5.0, -50.0]), u0=np.array([25.0, 1.0, -2.0]),
              R0=R_from_euler(0.1, -0.2, 0.8), accel_bias=np.array([0.05, -0.1, 0.08]),
              gyro_bias=np.array([0.003, -0.002, 0.004]))


def run(params, **kw):
    t, gyro, accel = imu_series()
    return K.propagate(t, gyro, accel, gravity=G, **{**params, **kw})


def perturbed(col, h):
    p = {k: np.array(v, copy=True) for k, v in PARAMS.items()}
    block, j = divmod(col, 3)
    if block == 2:
        p['R0'] = exp_so3(h * np.eye(3)[j]) @ p['R0']
    else:
        key = {0: 'p0', 1: 'u0', 3: 'accel_bias', 4: 'gyro_bias'}[block]
        p[key][j] += h
    return p


def test_vectorised_propagation_matches_sequential_integration():
    t, gyro, accel = imu_series()
    traj = run(PARAMS, sensitivities=False)
    R, v, p = PARAMS['R0'], PARAMS['R0'] @ PARAMS['u0'], PARAMS['p0'].copy()
    om = gyro - PARAMS['gyro_bias']
    f = accel - PARAMS['accel_bias']
    g = np.array([0, 0, G])
    for k in range(t.size - 1):
        dt = t[k + 1] - t[k]
        R1 = R @ exp_so3(0.5 * (om[k] + om[k + 1]) * dt)
        v1 = v + 0.5 * dt * (R @ f[k] + R1 @ f[k + 1]) + g * dt
        p = p + 0.5 * dt * (v + v1)
        R, v = R1, v1
    assert np.abs(traj.R[-1] - R).max() < 1e-12
    assert np.abs(traj.v[-1] - v).max() < 1e-9
    assert np.abs(traj.p[-1] - p).max() < 1e-8


def test_level_rest_stays_at_rest():
    t = np.arange(200) / 100.0
    traj = K.propagate(t, np.zeros((200, 3)), np.tile([0, 0, -G], (200, 1)), p0=np.zeros(3),
                       u0=np.zeros(3), R0=np.eye(3), accel_bias=np.zeros(3), gyro_bias=np.zeros(3),
                       gravity=G, sensitivities=False)
    assert np.abs(traj.v).max() < 1e-12 and np.abs(traj.p).max() < 1e-12


@pytest.mark.parametrize('col', range(15))
def test_sensitivities_match_central_differences(col):
    traj = run(PARAMS)
    h = 1e-5 if col < 6 else 1e-6
    plus, minus = run(perturbed(col, h), sensitivities=False), run(perturbed(col, -h), sensitivities=False)
    fd_phi = log_so3(plus.R @ np.swapaxes(minus.R, 1, 2)) / (2 * h)
    fd_v = (plus.v - minus.v) / (2 * h)
    fd_p = (plus.p - minus.p) / (2 * h)
    for fd, an in ((fd_phi, traj.dphi[:, :, col]), (fd_v, traj.dv[:, :, col]), (fd_p, traj.dp[:, :, col])):
        scale = max(np.abs(fd).max(), 1e-12)
        assert np.abs(fd - an).max() / scale < 1e-6


@pytest.mark.parametrize('col', [6, 8, 12, 14])
def test_interpolated_sensitivities_match_central_differences(col):
    t, _, _ = imu_series()
    tm = np.linspace(t[0], t[-1], 57)[1:-1] + 0.0031
    traj = run(PARAMS)
    st = K.states_at(traj, tm)
    h = 1e-6
    sp = K.states_at(run(perturbed(col, h), sensitivities=False), tm)
    sm = K.states_at(run(perturbed(col, -h), sensitivities=False), tm)
    fd = log_so3(sp.R @ np.swapaxes(sm.R, 1, 2)) / (2 * h)
    assert np.abs(fd - st.dphi[:, :, col]).max() / np.abs(fd).max() < 1e-6
    fdv = (sp.v - sm.v) / (2 * h)
    assert np.abs(fdv - st.dv[:, :, col]).max() / np.abs(fdv).max() < 1e-6


def test_noise_adjoint_is_the_transpose_of_its_forward_map():
    traj = run(PARAMS)
    rng = np.random.default_rng(3)
    n = traj.t.size
    u_g, u_a = rng.normal(size=(n - 1, 3, 2)), rng.normal(size=(n - 1, 3, 2))
    lam = rng.normal(size=(n, 9, 2))
    x = K.propagate_noise_inputs(traj, u_g, u_a)
    g_g, g_a = K.imu_noise_gradients(traj, lam[:, 0:3], lam[:, 3:6], lam[:, 6:9])
    lhs = np.einsum('nic,nic->c', lam, x)
    rhs = np.einsum('nic,nic->c', g_g, u_g) + np.einsum('nic,nic->c', g_a, u_a)
    assert np.allclose(lhs, rhs, rtol=1e-10)


def test_noise_covariance_matches_its_forward_map():
    traj = run(PARAMS)
    n = traj.t.size
    psd_g, psd_a = 1e-6, 4e-4
    P = K.noise_covariance(traj, psd_g, psd_a)
    # Covariance of the state at the last sample = sum over intervals of (map of unit noise)^2.
    dt = np.diff(traj.t)
    eye_inputs = np.zeros((n - 1, 3, 6 * (n - 1)))
    cols = np.arange(6 * (n - 1)).reshape(n - 1, 6)
    ug = np.zeros((n - 1, 3, 6 * (n - 1)))
    for k in range(n - 1):
        for i in range(3):
            ug[k, i, cols[k, i]] = np.sqrt(psd_g * dt[k])
            eye_inputs[k, i, cols[k, 3 + i]] = np.sqrt(psd_a * dt[k])
    x = K.propagate_noise_inputs(traj, ug, eye_inputs)
    for k in (1, n // 2, n - 1):
        ref = x[k] @ x[k].T
        assert np.allclose(P[k], ref, rtol=1e-9, atol=1e-15 * np.abs(ref).max())


def test_noise_covariance_in_blocks_and_on_a_stride_equals_the_plain_recursion():
    traj = run(PARAMS)
    psd_g, psd_a = 1e-6, 4e-4
    F, Q = K._noise_steps(traj, psd_g, psd_a)
    P = [np.zeros((9, 9))]
    for k in range(F.shape[0]):
        P.append(F[k] @ P[-1] @ F[k].T + Q[k])
    P = np.array(P)
    scale = np.abs(P).max()
    assert np.allclose(K.noise_covariance(traj, psd_g, psd_a), P, rtol=1e-10, atol=1e-14 * scale)
    n = traj.t.size
    for stride in (2, 7, n - 1, n + 5):
        at = K.stride_samples(n, stride)
        assert at[0] == 0 and at[-1] == n - 1
        assert np.allclose(K.noise_covariance(traj, psd_g, psd_a, stride), P[at], rtol=1e-10,
                           atol=1e-14 * scale)


CAL_KEYS = ('accel_scale', 'gyro_scale', 'accel_misalignment', 'gyro_misalignment')
CAL_VALUES = {'accel_scale': np.array([0.01, -0.02, 0.015]), 'gyro_scale': np.array([-0.01, 0.02, 0.03]),
              'accel_misalignment': np.array([0.002, -0.003, 0.004, 0.001, -0.002, 0.003]),
              'gyro_misalignment': np.array([-0.004, 0.002, 0.003, -0.001, 0.005, -0.002])}


def calibrated(values):
    return K.imu_calibration(values, CAL_KEYS)


def test_calibration_inverts_the_sensor_error_model():
    # measured = (I + S) true + b: the corrected inputs are the true ones.
    t, gyro, accel = imu_series()
    cal = calibrated(CAL_VALUES)
    meas_gyro = gyro @ (np.eye(3) + cal.gyro).T + PARAMS['gyro_bias']
    meas_accel = accel @ (np.eye(3) + cal.accel).T + PARAMS['accel_bias']
    traj = K.propagate(t, meas_gyro, meas_accel, gravity=G, calibration=cal, sensitivities=False,
                       **{k: v for k, v in PARAMS.items()})
    assert np.allclose(traj.omega, gyro, atol=1e-12) and np.allclose(traj.f, accel, atol=1e-12)


@pytest.mark.parametrize('col', list(range(9, 15)) + list(range(15, 15 + 18)))
def test_calibration_sensitivities_match_central_differences(col):
    # Bias columns with calibration present (they are -C^-1 then) and every calibration column.
    def run_cal(values, params, sens=True):
        t, gyro, accel = imu_series()
        return K.propagate(t, gyro, accel, gravity=G, calibration=calibrated(values), sensitivities=sens,
                           **params)

    def shifted(h):
        values = {k: v.copy() for k, v in CAL_VALUES.items()}
        if col < 15:
            return values, perturbed(col, h)
        c = col - 15
        for key in CAL_KEYS:
            if c < values[key].size:
                values[key][c] += h
                break
            c -= values[key].size
        return values, PARAMS

    traj = run_cal(CAL_VALUES, PARAMS)
    assert traj.dphi.shape[2] == 33
    h = 1e-6
    plus, minus = run_cal(*shifted(h), sens=False), run_cal(*shifted(-h), sens=False)
    fd_phi = log_so3(plus.R @ np.swapaxes(minus.R, 1, 2)) / (2 * h)
    for fd, an in ((fd_phi, traj.dphi[:, :, col]), ((plus.v - minus.v) / (2 * h), traj.dv[:, :, col]),
                   ((plus.p - minus.p) / (2 * h), traj.dp[:, :, col])):
        scale = max(np.abs(fd).max(), 1e-12)
        assert np.abs(fd - an).max() / scale < 1e-6
    # ... and between the samples.
    tm = np.linspace(traj.t[0], traj.t[-1], 41)[1:-1] + 0.0037
    st = K.states_at(traj, tm)
    sp, sm = K.states_at(plus, tm), K.states_at(minus, tm)
    fd = log_so3(sp.R @ np.swapaxes(sm.R, 1, 2)) / (2 * h)
    assert np.abs(fd - st.dphi[:, :, col]).max() <= 1e-6 * max(np.abs(fd).max(), 1e-12)


def test_state_rates_are_the_time_derivatives_of_the_interpolants():
    traj = run(PARAMS)
    tm = np.linspace(traj.t[0], traj.t[-1], 31)[1:-1] + 0.0021
    h = 1e-6
    st, sp, sm = K.states_at(traj, tm), K.states_at(traj, tm + h), K.states_at(traj, tm - h)
    fd = np.concatenate([log_so3(sp.R @ np.swapaxes(sm.R, 1, 2)), sp.v - sm.v, sp.p - sm.p], axis=1) / (2 * h)
    assert np.abs(fd - st.rates).max() <= 1e-6 * np.abs(fd).max()
