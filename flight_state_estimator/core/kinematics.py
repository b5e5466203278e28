"""The paper's 6-DOF kinematic equations (Eqs. 1-9) driven by the IMU, and their sensitivities.

The equations are integrated as a strapdown mechanisation in the navigation frame, which is the same
model as Eqs. 1-9 (body-axis velocities u, v, w are R_nb^T v_n; Euler angles are read off R_nb) but has
no singularity at theta = +/-90 deg:

    R_{k+1} = R_k Exp(omega_bar_k dt_k),     omega_bar_k = (omega_k + omega_{k+1}) / 2
    v_{k+1} = v_k + dt_k / 2 (R_k f_k + R_{k+1} f_{k+1}) + g_n dt_k
    p_{k+1} = p_k + dt_k / 2 (v_k + v_{k+1})

with omega = gyro - b_g and f = accel - b_a (bias = measured - true; the paper's m = m' + m_b with
m_b = -bias), g_n = (0, 0, g) in NED. The rotation recursion is a prefix product (vectorised scan); the
velocity and position recursions are cumulative sums, so nothing loops over samples in Python.

Sensitivities (the paper's influence functions, "an auxiliary set of equations linearised about the
estimated states") are the exact derivatives of this discrete map with respect to the 15 kinematic
parameters, in this column order:

    p0 (3, NED), u0 (3, body FRD velocity at t0), att0 (3, nav rotation vector), b_a (3), b_g (3)

Attitude perturbations are left nav-frame rotation vectors: R -> Exp(dphi) R. Because the attitude does
not depend on velocity or position, the linearised equations are cumulative sums too:

    dphi_k = dphi_0 - sum_{j<k} R_{j+1} Jr(theta_j) dt_j db_g
    dv_{k+1} = dv_k + dt_k / 2 (-[a_k]x dphi_k - R_k db_a - [a_{k+1}]x dphi_{k+1} - R_{k+1} db_a)
    dp_{k+1} = dp_k + dt_k / 2 (dv_k + dv_{k+1})

with a_k = R_k f_k. ``imu_noise_gradients`` is the adjoint of the same linear system driven by white
IMU noise; the estimator uses it for error bars that account for integrated IMU noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frames import (
    R_from_quaternion,
    cumulative_quaternion_product,
    exp_so3,
    quaternion_from_R,
    quaternion_from_rotvec,
    right_jacobian,
    skew,
)

__all__ = [
    'KIN_ACCEL_BIAS',
    'KIN_ATTITUDE0',
    'KIN_GYRO_BIAS',
    'KIN_POSITION0',
    'KIN_VELOCITY0',
    'N_KINEMATIC',
    'StatesAt',
    'Trajectory',
    'imu_noise_gradients',
    'noise_covariance',
    'propagate',
    'propagate_noise_inputs',
    'states_at',
]

KIN_POSITION0 = slice(0, 3)
KIN_VELOCITY0 = slice(3, 6)
KIN_ATTITUDE0 = slice(6, 9)
KIN_ACCEL_BIAS = slice(9, 12)
KIN_GYRO_BIAS = slice(12, 15)
N_KINEMATIC = 15


@dataclass
class Trajectory:
    """States at the IMU sample times, in the paper's axes, with their sensitivities.

    t (N,) s from the window start; R (N, 3, 3) body FRD -> NED; v (N, 3) m/s NED; p (N, 3) m NED;
    omega, f (N, 3) bias-corrected rates (rad/s) and specific force (m/s^2), body FRD; rotvec (N-1, 3)
    attitude increment per interval. dphi, dv, dp (N, 3, 15): d(state)/d(kinematic parameters), or None.
    """

    t: np.ndarray
    R: np.ndarray
    v: np.ndarray
    p: np.ndarray
    omega: np.ndarray
    f: np.ndarray
    rotvec: np.ndarray
    dphi: np.ndarray | None = None
    dv: np.ndarray | None = None
    dp: np.ndarray | None = None

    @property
    def velocity_body(self) -> np.ndarray:
        """(N, 3) inertial velocity in body FRD: the paper's u, v, w."""
        return np.einsum('nji,nj->ni', self.R, self.v)


def _cumsum0(increments: np.ndarray) -> np.ndarray:
    """Cumulative sum along axis 0 with a leading zero row: out[0] = 0, out[k] = sum of first k."""
    out = np.zeros((increments.shape[0] + 1,) + increments.shape[1:])
    np.cumsum(increments, axis=0, out=out[1:])
    return out


def propagate(
    t: np.ndarray,
    gyro: np.ndarray,
    accel: np.ndarray,
    *,
    p0: np.ndarray,
    u0: np.ndarray,
    R0: np.ndarray,
    accel_bias: np.ndarray,
    gyro_bias: np.ndarray,
    gravity: float,
    sensitivities: bool = True,
) -> Trajectory:
    """Integrate the kinematic equations from the initial state along the IMU samples.

    t (N,) s strictly increasing; gyro (N, 3) rad/s and accel (N, 3) m/s^2, measured, body FRD;
    p0 (3,) m NED; u0 (3,) m/s body FRD; R0 (3, 3) body FRD -> NED; biases (3,) FRD.
    """
    dt = np.diff(t)
    omega = gyro - gyro_bias
    f = accel - accel_bias
    rotvec = 0.5 * (omega[:-1] + omega[1:]) * dt[:, None]
    steps = np.concatenate([quaternion_from_R(R0)[None], quaternion_from_rotvec(rotvec)])
    R = R_from_quaternion(cumulative_quaternion_product(steps))
    a = np.einsum('nij,nj->ni', R, f)
    g_n = np.array([0.0, 0.0, gravity])
    v0 = R0 @ u0
    v = v0 + _cumsum0(0.5 * dt[:, None] * (a[:-1] + a[1:]) + g_n * dt[:, None])
    p = p0 + _cumsum0(0.5 * dt[:, None] * (v[:-1] + v[1:]))
    traj = Trajectory(t=t, R=R, v=v, p=p, omega=omega, f=f, rotvec=rotvec)
    if sensitivities:
        _add_sensitivities(traj, dt, a, R0, v0)
    return traj


def _add_sensitivities(traj: Trajectory, dt: np.ndarray, a: np.ndarray, R0: np.ndarray, v0: np.ndarray):
    n = traj.t.size
    R = traj.R
    half = 0.5 * dt[:, None, None]

    dphi = np.zeros((n, 3, N_KINEMATIC))
    dphi[:, :, KIN_ATTITUDE0] = np.eye(3)
    jr = right_jacobian(traj.rotvec)
    dphi[:, :, KIN_GYRO_BIAS] = -_cumsum0(R[1:] @ jr * dt[:, None, None])

    # d(R f)/d(gamma) = -[a]x dphi - R d(b_a)
    da = -skew(a) @ dphi
    da[:, :, KIN_ACCEL_BIAS] -= R
    dv = _cumsum0(half * (da[:-1] + da[1:]))
    dv[:, :, KIN_VELOCITY0] += R0
    dv[:, :, KIN_ATTITUDE0] += -skew(v0)
    dp = _cumsum0(half * (dv[:-1] + dv[1:]))
    dp[:, :, KIN_POSITION0] += np.eye(3)
    traj.dphi, traj.dv, traj.dp = dphi, dv, dp


@dataclass
class StatesAt:
    """States interpolated to measurement times (same meaning and frames as ``Trajectory``).

    index, alpha (M,): the interval k and fraction in [0, 1] of each time; d* (M, 3, 15) or None.
    """

    index: np.ndarray
    alpha: np.ndarray
    R: np.ndarray
    v: np.ndarray
    p: np.ndarray
    omega: np.ndarray  # (M, 3) bias-corrected body rates, FRD rad/s
    dphi: np.ndarray | None
    dv: np.ndarray | None
    dp: np.ndarray | None


def interval_of(t: np.ndarray, t_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Interval index k (t_k <= t_m <= t_k+1) and fraction alpha for times inside [t_0, t_N-1]."""
    k = np.clip(np.searchsorted(t, t_m, side='right') - 1, 0, t.size - 2)
    alpha = (t_m - t[k]) / (t[k + 1] - t[k])
    return k, alpha


def states_at(traj: Trajectory, t_m: np.ndarray) -> StatesAt:
    """States at times t_m (s, inside the IMU span): position and velocity linear in time, attitude
    R_k Exp(alpha rotvec_k); sensitivities are the exact derivatives of these interpolants."""
    k, alpha = interval_of(traj.t, t_m)
    w0, w1 = (1.0 - alpha)[:, None], alpha[:, None]
    R = traj.R[k] @ exp_so3(alpha[:, None] * traj.rotvec[k])
    v = w0 * traj.v[k] + w1 * traj.v[k + 1]
    p = w0 * traj.p[k] + w1 * traj.p[k + 1]
    omega = w0 * traj.omega[k] + w1 * traj.omega[k + 1]
    dphi = dv = dp = None
    if traj.dphi is not None:
        w0, w1 = w0[:, :, None], w1[:, :, None]
        dv = w0 * traj.dv[k] + w1 * traj.dv[k + 1]
        dp = w0 * traj.dp[k] + w1 * traj.dp[k + 1]
        dphi = traj.dphi[k].copy()
        dt = traj.t[k + 1] - traj.t[k]
        jr = right_jacobian(alpha[:, None] * traj.rotvec[k])
        dphi[:, :, KIN_GYRO_BIAS] -= (alpha * dt)[:, None, None] * (R @ jr)
    return StatesAt(index=k, alpha=alpha, R=R, v=v, p=p, omega=omega, dphi=dphi, dv=dv, dp=dp)


def _noise_maps(traj: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per interval k: G_gyro (N-1, 3, 3) = R_{k+1} Jr(rotvec_k), G_accel = (R_k + R_{k+1}) / 2, the
    half steps h (N-1,), and a = R f (N, 3): how white IMU noise enters the discrete equations."""
    dt = np.diff(traj.t)
    g_gyro = traj.R[1:] @ right_jacobian(traj.rotvec)
    g_accel = 0.5 * (traj.R[:-1] + traj.R[1:])
    a = np.einsum('nij,nj->ni', traj.R, traj.f)
    return g_gyro, g_accel, 0.5 * dt, a


def imu_noise_gradients(
    traj: Trajectory, lam_phi: np.ndarray, lam_v: np.ndarray, lam_p: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Adjoint of the linearised kinematics with respect to white IMU noise, per interval.

    lam_* (N, 3, C): C linear functionals L_c = sum_k lam_k . dx_k of state perturbations at the IMU
    samples (attitude as nav rotation vector, velocity, position; NED). Returns (g_gyro, g_accel), each
    (N-1, 3, C): dL_c / d(noise of interval k), for the gyro angle increment (rad, body FRD) and the
    accelerometer velocity increment (m/s, body FRD). Noise of interval k enters at sample k+1:

        dphi_{k+1} += R_{k+1} Jr_k n_gyro,   dv_{k+1} += (R_k + R_{k+1}) / 2 n_accel

    and then propagates through the same recursions as the sensitivities; the adjoint of those
    cumulative sums is three reverse cumulative sums.
    """
    g_gyro, g_accel, h, a = _noise_maps(traj)
    h_prev = np.concatenate([[0.0], h])[:, None, None]  # h_{k-1}, zero at k = 0
    h_next = np.concatenate([h, [0.0]])[:, None, None]  # h_k, zero at the last sample
    sum_lp = _rsum(lam_p)
    mu_v = lam_v + h_prev * sum_lp + h_next * _shift_up(sum_lp)
    sum_mv = _rsum(mu_v)
    nu = h_prev * sum_mv + h_next * _shift_up(sum_mv)
    mu_phi = lam_phi + np.cross(a[:, :, None], nu, axis=1)
    sum_mphi = _rsum(mu_phi)
    grad_gyro = np.einsum('nji,njc->nic', g_gyro, sum_mphi[1:])
    grad_accel = np.einsum('nji,njc->nic', g_accel, sum_mv[1:])
    return grad_gyro, grad_accel


def propagate_noise_inputs(traj: Trajectory, u_gyro: np.ndarray, u_accel: np.ndarray) -> np.ndarray:
    """Forward map of the same linear system: state perturbations (N, 9, C) over (phi, v, p), NED,
    caused by injections u_gyro, u_accel (N-1, 3, C) (rad, m/s, body FRD) of each interval."""
    g_gyro, g_accel, h, a = _noise_maps(traj)
    dphi = _cumsum0(g_gyro @ u_gyro)
    c = -skew(a) @ dphi
    dv = _cumsum0(g_accel @ u_accel + h[:, None, None] * (c[:-1] + c[1:]))
    dp = _cumsum0(h[:, None, None] * (dv[:-1] + dv[1:]))
    return np.concatenate([dphi, dv, dp], axis=1)


def noise_covariance(traj: Trajectory, gyro_psd: float, accel_psd: float) -> np.ndarray:
    """(N, 9, 9) covariance over (phi, v, p) NED of the state perturbation at every IMU sample caused
    by white IMU noise since the first sample (psd = noise density^2; per interval variance psd * dt).

    Composes the per-interval affine maps (F, Q) -> (F2 F1, F2 Q1 F2^T + Q2) with a vectorised scan.
    """
    g_gyro, g_accel, h, a = _noise_maps(traj)
    n = traj.t.size - 1
    sk0, sk1 = skew(a[:-1]), skew(a[1:])
    F = np.broadcast_to(np.eye(9), (n, 9, 9)).copy()
    F[:, 3:6, 0:3] = -h[:, None, None] * (sk0 + sk1)
    F[:, 6:9, 0:3] = h[:, None, None] * F[:, 3:6, 0:3]
    F[:, 6:9, 3:6] = 2.0 * h[:, None, None] * np.eye(3)
    G = np.zeros((n, 9, 6))
    G[:, 0:3, 0:3] = g_gyro
    G[:, 3:6, 0:3] = -h[:, None, None] * (sk1 @ g_gyro)
    G[:, 3:6, 3:6] = g_accel
    G[:, 6:9] = h[:, None, None] * G[:, 3:6]
    dt = 2.0 * h
    psd = np.concatenate([np.full(3, gyro_psd), np.full(3, accel_psd)])
    Q = np.einsum('nij,j,nkj->nik', G, psd, G) * dt[:, None, None]
    shift = 1
    while shift < n:
        F2, Q2 = F[shift:], Q[shift:]
        Q[shift:] = F2 @ Q[:-shift] @ np.swapaxes(F2, 1, 2) + Q2
        F[shift:] = F2 @ F[:-shift]
        shift *= 2
    return np.concatenate([np.zeros((1, 9, 9)), Q])


def _rsum(x: np.ndarray) -> np.ndarray:
    """Reverse cumulative sum along axis 0: out[k] = sum_{j >= k} x[j]."""
    return np.cumsum(x[::-1], axis=0)[::-1]


def _shift_up(x: np.ndarray) -> np.ndarray:
    """out[k] = x[k+1], zero at the end."""
    out = np.zeros_like(x)
    out[:-1] = x[1:]
    return out
