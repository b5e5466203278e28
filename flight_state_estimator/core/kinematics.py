"""The paper's 6-DOF kinematic equations (Eqs. 1-9) driven by the IMU, and their sensitivities.

The equations are integrated as a strapdown mechanisation in the navigation frame, which is the same
model as Eqs. 1-9 (body-axis velocities u, v, w are R_nb^T v_n; Euler angles are read off R_nb) but has
no singularity at theta = +/-90 deg:

    R_{k+1} = R_k Exp(omega_bar_k dt_k),     omega_bar_k = (omega_k + omega_{k+1}) / 2
    v_{k+1} = v_k + dt_k / 2 (R_k f_k + R_{k+1} f_{k+1}) + g_n dt_k
    p_{k+1} = p_k + dt_k / 2 (v_k + v_{k+1})

with the IMU error model measured = (I + S) true + bias per triad (bias = measured - true; the paper's
m = m' + m_b with m_b = -bias), inverted exactly:

    omega = C_g^-1 (gyro - b_g),   f = C_a^-1 (accel - b_a),   C = I + S

S = diag(scale factors) + off-diagonal cross-coupling (axis misalignment / non-orthogonality), zero
unless estimated (``ImuCalibration``); g_n = (0, 0, g) in NED. The rotation recursion is a prefix
product (vectorised scan); the velocity and position recursions are cumulative sums, so nothing loops
over samples in Python.

Sensitivities (the paper's influence functions, "an auxiliary set of equations linearised about the
estimated states") are the exact derivatives of this discrete map with respect to the 15 kinematic
parameters and then the IMU calibration terms, in this column order:

    p0 (3, NED), u0 (3, body FRD velocity at t0), att0 (3, nav rotation vector), b_a (3), b_g (3),
    then one column per ``ImuCalibration.terms`` entry (an element S[i, j] of one triad)

Every input error enters through per-sample input sensitivities G_k = d omega_k / d gamma and
F_k = d f_k / d gamma (biases: -C^-1; an element S[i, j]: -C^-1 e_i omega_j, resp. f_j), so biases,
scale factors and misalignments share one code path. Attitude perturbations are left nav-frame
rotation vectors: R -> Exp(dphi) R. Because the attitude does not depend on velocity or position, the
linearised equations are cumulative sums too:

    dphi_{k+1} = dphi_k + R_{k+1} Jr(theta_k) dt_k / 2 (G_k + G_{k+1})
    dv_{k+1} = dv_k + dt_k / 2 (-[a_k]x dphi_k + R_k F_k - [a_{k+1}]x dphi_{k+1} + R_{k+1} F_{k+1})
    dp_{k+1} = dp_k + dt_k / 2 (dv_k + dv_{k+1})

with a_k = R_k f_k. ``imu_noise_gradients`` is the adjoint of the same linear system driven by white
IMU noise; the estimator uses it for error bars that account for integrated IMU noise (the noise
enters through C^-1 = I - S + ...; with |S| of a few per cent that factor is left out).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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
    'DIAGONAL',
    'IMU_CALIBRATION_BLOCKS',
    'ImuCalibration',
    'KIN_ACCEL_BIAS',
    'KIN_ATTITUDE0',
    'KIN_GYRO_BIAS',
    'KIN_POSITION0',
    'KIN_VELOCITY0',
    'N_KINEMATIC',
    'StatesAt',
    'Trajectory',
    'imu_calibration',
    'imu_noise_gradients',
    'noise_covariance',
    'stride_samples',
    'OFF_DIAGONAL',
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

#: Elements (i, j) of a triad's error matrix S, in the order of the parameter blocks.
DIAGONAL = ((0, 0), (1, 1), (2, 2))
OFF_DIAGONAL = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
#: IMU calibration block key -> (triad, elements of S it holds), body FRD.
IMU_CALIBRATION_BLOCKS = {
    'accel_scale': ('accel', DIAGONAL),
    'gyro_scale': ('gyro', DIAGONAL),
    'accel_misalignment': ('accel', OFF_DIAGONAL),
    'gyro_misalignment': ('gyro', OFF_DIAGONAL),
}


@dataclass(frozen=True)
class ImuCalibration:
    """Scale-factor and cross-coupling errors of both triads: measured = (I + S) true + bias, body FRD.

    accel, gyro (3, 3): S_a, S_g (S[i, j]: the fraction of true axis j that measured axis i reads;
    the diagonal holds the scale factors). terms: one (triad, i, j) per extra sensitivity column.
    """

    accel: np.ndarray
    gyro: np.ndarray
    terms: tuple[tuple[str, int, int], ...] = ()

    @property
    def size(self) -> int:
        return len(self.terms)


def imu_calibration(blocks: dict[str, np.ndarray], keys: Sequence[str] = ()) -> ImuCalibration:
    """The calibration held by the blocks ``keys`` (``IMU_CALIBRATION_BLOCKS``), columns in that order."""
    S = {'accel': np.zeros((3, 3)), 'gyro': np.zeros((3, 3))}
    terms = []
    for key in keys:
        triad, elements = IMU_CALIBRATION_BLOCKS[key]
        for (i, j), value in zip(elements, blocks[key], strict=True):
            S[triad][i, j] += value
            terms.append((triad, i, j))
    return ImuCalibration(S['accel'], S['gyro'], tuple(terms))


NO_CALIBRATION = ImuCalibration(np.zeros((3, 3)), np.zeros((3, 3)))


@dataclass
class Trajectory:
    """States at the IMU sample times, in the paper's axes, with their sensitivities.

    t (N,) s from the window start; R (N, 3, 3) body FRD -> NED; v (N, 3) m/s NED; p (N, 3) m NED;
    omega, f (N, 3) corrected rates (rad/s) and specific force (m/s^2), body FRD; rotvec (N-1, 3)
    attitude increment per interval. dphi, dv, dp (N, 3, 15 + calibration terms): d(state)/d(kinematic
    parameters), or None. gyro_columns: the columns the rates depend on; drotvec (N-1, 3, len of them):
    d rotvec / d(those parameters), for the interpolation.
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
    gyro_columns: np.ndarray | None = None
    drotvec: np.ndarray | None = None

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
    calibration: ImuCalibration = NO_CALIBRATION,
) -> Trajectory:
    """Integrate the kinematic equations from the initial state along the IMU samples.

    t (N,) s strictly increasing; gyro (N, 3) rad/s and accel (N, 3) m/s^2, measured, body FRD;
    p0 (3,) m NED; u0 (3,) m/s body FRD; R0 (3, 3) body FRD -> NED; biases (3,) FRD; calibration:
    the scale-factor and cross-coupling terms (their sensitivity columns follow the 15).
    """
    dt = np.diff(t)
    cg_inv = np.linalg.inv(np.eye(3) + calibration.gyro)
    ca_inv = np.linalg.inv(np.eye(3) + calibration.accel)
    omega = (gyro - gyro_bias) @ cg_inv.T
    f = (accel - accel_bias) @ ca_inv.T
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
        _add_sensitivities(traj, dt, a, R0, v0, calibration, (cg_inv, ca_inv))
    return traj


def _input_sensitivities(triad: str, calibration: ImuCalibration, c_inv: np.ndarray, x: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Columns and (N, 3, k) d x / d(those parameters) of the corrected input x (omega or f) of a triad:
    the bias (-C^-1) and each element S[i, j] of that triad (-C^-1 e_i x_j)."""
    bias = KIN_GYRO_BIAS if triad == 'gyro' else KIN_ACCEL_BIAS
    terms = [(N_KINEMATIC + c, i, j) for c, (tr, i, j) in enumerate(calibration.terms) if tr == triad]
    columns = np.array(list(range(bias.start, bias.stop)) + [c for c, _, _ in terms], dtype=int)
    sens = np.empty((x.shape[0], 3, columns.size))
    sens[:, :, :3] = -c_inv
    for col, (_, i, j) in enumerate(terms, start=3):
        sens[:, :, col] = -c_inv[:, i] * x[:, j, None]
    return columns, sens


def _add_sensitivities(traj: Trajectory, dt: np.ndarray, a: np.ndarray, R0: np.ndarray, v0: np.ndarray,
                       calibration: ImuCalibration, c_inv: tuple[np.ndarray, np.ndarray]) -> None:
    """d(phi, v, p)/d(kinematic parameters) by the recursions of ``propagate``, differentiated.

    Only the columns that move the specific force in nav axes (initial attitude, gyro and accelerometer
    terms) are integrated; the initial position and velocity enter in closed form (I, R0 and t R0).
    """
    n = traj.t.size
    R = traj.R
    half = 0.5 * dt[:, None, None]
    n_cols = N_KINEMATIC + calibration.size
    gyro_cols, G = _input_sensitivities('gyro', calibration, c_inv[0], traj.omega)
    accel_cols, F = _input_sensitivities('accel', calibration, c_inv[1], traj.f)
    att = np.concatenate([np.arange(KIN_ATTITUDE0.start, KIN_ATTITUDE0.stop), gyro_cols])
    moving = np.sort(np.concatenate([att, accel_cols]))
    at_att, at_accel = np.searchsorted(moving, att), np.searchsorted(moving, accel_cols)
    # a slice where it can (no calibration: columns 6-14): numpy scatters along the last axis slowly
    cols = slice(moving[0], moving[-1] + 1) if moving[-1] - moving[0] + 1 == moving.size else moving
    drotvec = half * (G[:-1] + G[1:])

    dphi = np.zeros((n, 3, n_cols))
    dphi[:, :, KIN_ATTITUDE0] = np.eye(3)
    dphi[:, :, gyro_cols] = _cumsum0(R[1:] @ right_jacobian(traj.rotvec) @ drotvec)
    # d(R f)/d(gamma) = -[a]x dphi + R d(f), over the moving columns
    da = np.empty((n, 3, moving.size))
    da[:, :, at_att] = -skew(a) @ dphi[:, :, att]
    da[:, :, at_accel] = R @ F
    dv_moving = _cumsum0(half * (da[:-1] + da[1:]))
    dv_moving[:, :, at_att[:3]] += -skew(v0)  # the initial attitude turns the initial body velocity
    dv = np.zeros((n, 3, n_cols))
    dv[:, :, cols] = dv_moving
    dv[:, :, KIN_VELOCITY0] = R0
    dp = np.zeros((n, 3, n_cols))
    dp[:, :, cols] = _cumsum0(half * (dv_moving[:-1] + dv_moving[1:]))
    dp[:, :, KIN_VELOCITY0] = _cumsum0(dt)[:, None, None] * R0
    dp[:, :, KIN_POSITION0] = np.eye(3)
    traj.dphi, traj.dv, traj.dp = dphi, dv, dp
    traj.gyro_columns, traj.drotvec = gyro_cols, drotvec


@dataclass
class StatesAt:
    """States interpolated to measurement times (same meaning and frames as ``Trajectory``).

    index, alpha (M,): the interval k and fraction in [0, 1] of each time; d* (M, 3, columns) or None.
    rates (M, 9): time derivative of the interpolated (phi, v, p) (nav rotation rate R rotvec_k / dt_k,
    (v_k+1 - v_k) / dt_k, (p_k+1 - p_k) / dt_k): what a time shift of the measurement changes.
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
    rates: np.ndarray | None = None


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
    dt_k = (traj.t[k + 1] - traj.t[k])[:, None]
    rates = np.concatenate([np.einsum('mij,mj->mi', R, traj.rotvec[k]), traj.v[k + 1] - traj.v[k],
                            traj.p[k + 1] - traj.p[k]], axis=1) / dt_k
    dphi = dv = dp = None
    if (traj.dphi is not None and traj.dv is not None and traj.dp is not None
            and traj.drotvec is not None):  # all four are set together, by propagate
        w0, w1 = w0[:, :, None], w1[:, :, None]
        dv = w0 * traj.dv[k] + w1 * traj.dv[k + 1]
        dp = w0 * traj.dp[k] + w1 * traj.dp[k + 1]
        dphi = traj.dphi[k].copy()
        jr = right_jacobian(alpha[:, None] * traj.rotvec[k])
        dphi[:, :, traj.gyro_columns] += alpha[:, None, None] * (R @ jr @ traj.drotvec[k])
    return StatesAt(index=k, alpha=alpha, R=R, v=v, p=p, omega=omega, dphi=dphi, dv=dv, dp=dp, rates=rates)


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
    mu_phi = lam_phi + skew(a) @ nu  # a x nu
    sum_mphi = _rsum(mu_phi)
    grad_gyro = np.swapaxes(g_gyro, 1, 2) @ sum_mphi[1:]
    grad_accel = np.swapaxes(g_accel, 1, 2) @ sum_mv[1:]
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


def noise_covariance(traj: Trajectory, gyro_psd: float, accel_psd: float, stride: int = 1) -> np.ndarray:
    """Covariance (., 9, 9) over (phi, v, p) NED of the state perturbation caused by white IMU noise
    since the first sample (psd = noise density^2; per interval variance psd * dt): at every IMU sample,
    or with ``stride`` m > 1 at samples 0, m, 2m, ... and the last (``stride_samples``).

    The recursion P_k+1 = F_k P_k F_k^T + Q_k, run in blocks of about sqrt(N) intervals: within every
    block at once, then block to block, then each block's start carried into the samples asked for.
    That is ~5 N small products and O(sqrt N) numpy calls, where a log-depth scan costs 3 N log2 N.
    """
    F, Q = _noise_steps(traj, gyro_psd, accel_psd)
    n = F.shape[0]
    if n == 0:
        return np.zeros((1, 9, 9))
    m = max(1, math.isqrt(n))
    nb = -(-n // m)
    pad = nb * m - n
    if pad:  # identity steps without noise: they change nothing
        F = np.concatenate([F, np.broadcast_to(np.eye(9), (pad, 9, 9))])
        Q = np.concatenate([Q, np.zeros((pad, 9, 9))])
    F, Q = F.reshape(nb, m, 9, 9), Q.reshape(nb, m, 9, 9)
    A = np.empty_like(F)  # A[b, j] = F[b, j] ... F[b, 0]
    B = np.empty_like(Q)  # B[b, j]: the noise of block b's first j + 1 intervals, from zero
    A[:, 0], B[:, 0] = F[:, 0], Q[:, 0]
    for j in range(1, m):
        A[:, j] = F[:, j] @ A[:, j - 1]
        B[:, j] = F[:, j] @ B[:, j - 1] @ np.swapaxes(F[:, j], 1, 2) + Q[:, j]
    start = np.zeros((nb, 9, 9))  # P at the first sample of each block
    for b in range(1, nb):
        start[b] = A[b - 1, -1] @ start[b - 1] @ A[b - 1, -1].T + B[b - 1, -1]
    interval = stride_samples(n + 1, stride)[1:] - 1  # sample k ends interval k - 1
    A, B = A.reshape(-1, 9, 9)[interval], B.reshape(-1, 9, 9)[interval]
    P = A @ start[interval // m] @ np.swapaxes(A, 1, 2) + B
    return np.concatenate([np.zeros((1, 9, 9)), P])


def stride_samples(n: int, stride: int) -> np.ndarray:
    """The sample indices 0, m, 2m, ... and n - 1 of a record of n samples (``noise_covariance``)."""
    return np.unique(np.concatenate([np.arange(0, n, max(stride, 1)), [n - 1]]))


def _noise_steps(traj: Trajectory, gyro_psd: float, accel_psd: float) -> tuple[np.ndarray, np.ndarray]:
    """Per interval k the state transition F_k (9, 9) of a perturbation over (phi, v, p) NED and the
    covariance Q_k (9, 9) of the white IMU noise that enters in it."""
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
    psd = np.concatenate([np.full(3, gyro_psd), np.full(3, accel_psd)])
    Q = (G * psd * (2.0 * h)[:, None, None]) @ np.swapaxes(G, 1, 2)  # G diag(psd dt) G^T
    return F, Q


def _rsum(x: np.ndarray) -> np.ndarray:
    """Reverse cumulative sum along axis 0: out[k] = sum_{j >= k} x[j]."""
    return np.cumsum(x[::-1], axis=0)[::-1]


def _shift_up(x: np.ndarray) -> np.ndarray:
    """out[k] = x[k+1], zero at the end."""
    out = np.zeros_like(x)
    out[:-1] = x[1:]
    return out
