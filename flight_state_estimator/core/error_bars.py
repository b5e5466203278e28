"""Error bars of one trajectory: the Cramer-Rao bound, the IMU-noise sandwich and the state covariances.

[Q + sum A^T W A]^-1 (the Cramer-Rao bound, reported as ``std_error_cramer_rao``) assumes the residuals
are white measurement noise. With a real IMU they are not: the white noise of the gyros and
accelerometers integrates into a random walk of the states that no constant parameter can follow, and a
40-s flight shows it as slowly wandering residuals. The default ``process_noise`` uncertainty models
that integrated noise exactly for the linearised problem: with M = Q + sum A^T W A and F the gradient of
the normal equations with respect to the IMU noise (an adjoint pass of the kinematics),

    Cov(gamma) = M^-1 + M^-1 F^T S_w F M^-1,      S_w = noise density^2 dt per interval,

the covariance of exactly this estimator under measurement plus IMU noise (a sandwich estimator).
State covariances for the odometry use the same decomposition, including the random walk itself and
its correlation with the parameter errors.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from ..errors import EstimationError
from .coloured import coloured_covariance
from .evaluation import Evaluation, MeasurementTerms, kinematic_jacobian
from .kinematics import imu_noise_gradients, noise_covariance, propagate_noise_inputs
from .linalg import clip_psd, noise_gram
from .problem import Problem
from .solution import Uncertainty

__all__ = ['measurement_adjoint', 'state_covariance', 'uncertainty']


def uncertainty(problem: Problem, ev: Evaluation) -> Uncertainty:
    """Error bars of the converged estimate (see the module docstring).

    solver.uncertainty: process_noise (M^-1 + IMU-noise sandwich), cramer_rao (M^-1), coloured
    (Morelli-Klein: M^-1 corrected for the residual autocorrelation) or process_noise_coloured (the
    sandwich with M^-1 so corrected). The coloured covariance is computed in every case.
    """
    assert ev.J is not None  # the converged point, evaluated with its Jacobian
    info = ev.J.T @ ev.J
    try:
        m_inv = np.linalg.inv(info)
    except np.linalg.LinAlgError as err:
        raise EstimationError(f'the information matrix is singular at the solution: {err}') from err
    m_inv = 0.5 * (m_inv + m_inv.T)
    J_prior = ev.J[ev.J.shape[0] - ev.n_prior:]
    lags: list = []
    coloured = coloured_covariance(ev.terms, m_inv, J_prior.T @ J_prior, lags)
    mode = problem.options.solver.uncertainty
    white = coloured if mode in ('coloured', 'process_noise_coloured') else m_inv
    io = problem.options.imu
    gyro_psd, accel_psd = io.gyro_noise_density ** 2, io.accel_noise_density ** 2
    if mode in ('cramer_rao', 'coloured') or (gyro_psd == 0 and accel_psd == 0):
        return Uncertainty(m_inv, white, None, None, coloured, lags)
    lam = measurement_adjoint(ev.terms, problem.t.size, m_inv.shape[0])
    g_gyro, g_accel = imu_noise_gradients(ev.traj, lam[:, 0:3], lam[:, 3:6], lam[:, 6:9])
    dt = np.diff(problem.t)
    extra = gyro_psd * noise_gram(dt, g_gyro) + accel_psd * noise_gram(dt, g_accel)
    cov = white + m_inv @ extra @ m_inv
    cross = propagate_noise_inputs(ev.traj, gyro_psd * dt[:, None, None] * g_gyro,
                                   accel_psd * dt[:, None, None] * g_accel)
    states = noise_covariance(ev.traj, gyro_psd, accel_psd)
    return Uncertainty(m_inv, 0.5 * (cov + cov.T), cross, states, coloured, lags)


def measurement_adjoint(terms: Sequence[MeasurementTerms], n: int, columns: int,
                        where: np.ndarray | None = None) -> np.ndarray:
    """(n, 9, columns): sum over the measurements of H^T W J spread onto the n IMU samples with the
    interpolation weights of ``states_at``: the gradient of J^T W r (over the columns) with respect to
    a state perturbation (phi, v, p) at each sample. J's own columns go to ``where`` (default 0, 1, ...)."""
    lam = np.zeros((n, 9, columns))
    for term in terms:
        if term.J is None or term.J.size == 0:
            continue
        assert term.H is not None  # a measurement's own terms (a segment's or the record's)
        wj = term.weight[:, :, None] * term.J
        if where is not None:
            wj, own = np.zeros(term.J.shape[:2] + (columns,)), wj
            wj[:, :, where] = own
        lam_m = np.einsum('mji,mjc->mic', term.H, wj).reshape(term.J.shape[0], -1)
        lam += (_spread(term.index, term.alpha, n) @ lam_m).reshape(lam.shape)
    return lam


def _spread(index: np.ndarray, alpha: np.ndarray, n: int) -> sp.csr_matrix:
    """(n, M) sparse: sample m's share 1 - alpha to IMU sample index[m] and alpha to the next one (the
    transpose of the interpolation ``states_at``); a product with it replaces two slow ``np.add.at``."""
    m = np.arange(index.size)
    ij = (np.concatenate([index, index + 1]), np.concatenate([m, m]))
    return sp.csr_matrix((np.concatenate([1.0 - alpha, alpha]), ij), shape=(n, index.size))


def state_covariance(problem: Problem, ev: Evaluation, unc: Uncertainty) -> np.ndarray:
    """(N, 9, 9) covariance of the smoothed state error over (phi, v, p), NED, at the IMU samples.

    e_k = S_k (gamma_hat - gamma) - dx_k with dx the integrated IMU noise; gamma_hat - gamma depends on
    dx through the normal equations, hence the cross term.
    """
    traj = ev.traj
    layout = problem.layout
    assert traj.dphi is not None and traj.dv is not None and traj.dp is not None  # with sensitivities
    S = kinematic_jacobian(layout, ev.values, traj.dphi, traj.dv, traj.dp)[:, :, layout.free]
    P = S @ unc.covariance @ np.swapaxes(S, 1, 2)
    if unc.noise_cross is not None:
        cross = S @ unc.cramer_rao @ np.swapaxes(unc.noise_cross, 1, 2)
        P = P + unc.noise_states - cross - np.swapaxes(cross, 1, 2)
    return clip_psd(P)


