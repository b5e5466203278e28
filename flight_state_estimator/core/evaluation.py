"""One parameter point evaluated: the trajectory, every source's whitened residuals and influence
functions (paper Eq. 17's eps and A), the prior rows, delay columns and leverages.

The single-trajectory solve (``core.single``) and every segment of multiple shooting
(``core.segments``) evaluate through ``evaluate``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np

from .kinematics import KIN_ATTITUDE0, KIN_VELOCITY0, Trajectory, imu_calibration, propagate, states_at
from .measurements import Measurement
from .parameters import ParameterLayout, ParameterValues, heading_basis
from .problem import Problem
from .weighting import Reweighting

__all__ = ['Evaluation', 'MeasurementTerms', 'delay_column', 'evaluate', 'is_finite', 'kinematic_jacobian',
           'leverages', 'reweight', 'reweighting_for', 'trajectory', 'with_weights']

log = logging.getLogger('flight_state_estimator')


@dataclass
class MeasurementTerms:
    """Per-source pieces kept for the error bars: residual, weight, state Jacobian, free Jacobian."""

    r: np.ndarray  # (M, d)
    weight: np.ndarray  # (M, d)
    H: np.ndarray | None  # (M, d, 9); None in a whole record stacked from segments
    J: np.ndarray | None  # (M, d, n_free)
    index: np.ndarray
    alpha: np.ndarray


@dataclass
class Evaluation:
    """The problem evaluated at one parameter point: whitened residual vector and its Jacobian."""

    values: ParameterValues
    traj: Trajectory
    r: np.ndarray  # whitened residuals, measurement rows then prior rows
    J: np.ndarray | None  # (rows, n_free) d r / d(free coordinates)
    terms: list[MeasurementTerms]
    n_prior: int

    @property
    def cost(self) -> float:
        return 0.5 * float(self.r @ self.r)


def kinematic_jacobian(layout: ParameterLayout, values: ParameterValues, dphi: np.ndarray, dv: np.ndarray,
                       dp: np.ndarray) -> np.ndarray:
    """(M, 9, n_full) d(phi, v, p) / d(internal coordinates) from the kinematic sensitivities: every
    kinematic-side column (initial conditions, IMU biases, IMU calibration terms)."""
    S = np.concatenate([dphi, dv, dp], axis=1)
    S[:, :, KIN_ATTITUDE0] = S[:, :, KIN_ATTITUDE0] @ heading_basis(values.R0)
    if layout.world_velocity:  # the coordinates of ``ParameterLayout.stepped``: u0 = R0^T v_n
        S[:, :, KIN_ATTITUDE0] += S[:, :, KIN_VELOCITY0] @ layout.velocity_turn(values)
        S[:, :, KIN_VELOCITY0] = S[:, :, KIN_VELOCITY0] @ values.R0.T
    full = np.zeros(S.shape[:2] + (layout.n_full,))
    full[:, :, :layout.n_kinematic] = S
    return full


def trajectory(problem: Problem, values: ParameterValues, sensitivities: bool = True) -> Trajectory:
    """The kinematics integrated from ``values`` (initial conditions, IMU biases and calibration)."""
    return propagate(problem.t, problem.gyro, problem.accel, p0=values.p0, u0=values.u0, R0=values.R0,
                     accel_bias=values.accel_bias, gyro_bias=values.gyro_bias,
                     gravity=problem.options.gravity, sensitivities=sensitivities,
                     calibration=imu_calibration(values.blocks, problem.layout.imu_keys))


def evaluate(problem: Problem, values: ParameterValues, jacobian: bool = True,
             weights: list[np.ndarray] | None = None) -> Evaluation:
    """Propagate, then residuals (and Jacobians) of every weighted source and of the priors.

    weights: (M, d) per measurement replacing the configured ``m.weight`` (``core.weighting``).
    """
    traj = trajectory(problem, values, jacobian)
    layout = problem.layout
    terms = []
    for i, m in enumerate(problem.measurements):
        theta = layout.theta(values, m.block_keys)
        st = states_at(traj, np.clip(m.sample_times(theta), problem.t[0], problem.t[-1]))
        r, H, Hb = m.residuals(st, theta)
        J = None
        if jacobian:
            assert st.dphi is not None and st.dv is not None and st.dp is not None  # with sensitivities
            J_full = np.einsum('mij,mjk->mik', H, kinematic_jacobian(layout, values, st.dphi, st.dv, st.dp))
            k = 0
            for b in m.blocks:
                J_full[:, :, layout.span(b.key)] += Hb[:, :, k:k + b.size]
                k += b.size
            J = J_full[:, :, layout.free]
        weight = m.weight if weights is None else weights[i]
        terms.append(MeasurementTerms(r, weight, H, J, st.index, st.alpha))
    r_prior, J_prior = problem.layout.prior_residuals(values, problem.options.prior)
    return _assemble(values, traj, terms, r_prior, J_prior if jacobian else None)


def _assemble(values: ParameterValues, traj: Trajectory, terms: list[MeasurementTerms], r_prior: np.ndarray,
              J_prior: np.ndarray | None) -> Evaluation:
    """The whitened rows sqrt(w) r, sqrt(w) J of every weighted sample, then the prior rows."""
    rows_r, rows_J = [], []
    for term in terms:
        mask = term.weight > 0
        sw = np.sqrt(term.weight)
        rows_r.append((sw * term.r)[mask])
        if J_prior is not None:
            rows_J.append((sw[:, :, None] * term.J)[mask])
    r_all = np.concatenate(rows_r + [r_prior])
    J_all = np.concatenate(rows_J + [J_prior]) if J_prior is not None else None
    return Evaluation(values, traj, r_all, J_all, terms, r_prior.size)


def with_weights(ev: Evaluation, weights: list[np.ndarray]) -> Evaluation:
    """The same evaluation under other weights (M, d) per measurement, without propagating again."""
    terms = [replace(term, weight=w) for term, w in zip(ev.terms, weights)]
    n = ev.r.size - ev.n_prior
    J_prior = None if ev.J is None else ev.J[n:]
    return _assemble(ev.values, ev.traj, terms, ev.r[n:], J_prior)


def delay_column(m: Measurement, traj: Trajectory, layout: ParameterLayout,
                 values: ParameterValues) -> np.ndarray | None:
    """(M, d) -H x_dot of a measurement at its samples: what a time shift of its source would change
    (None when its delay is estimated: the fit has that column already)."""
    if m.delay:
        return None
    st = states_at(traj, np.clip(m.sample_times(np.zeros(0)), traj.t[0], traj.t[-1]))
    _, H, _ = m.residuals(st, layout.theta(values, m.block_keys))
    assert st.rates is not None  # states_at gives the rates
    return -np.einsum('mij,mj->mi', H, st.rates)


def leverages(term: MeasurementTerms, covariance: np.ndarray) -> np.ndarray:
    """(M, d) leverage of each weighted row sqrt(w) J of one measurement, for the posterior covariance
    (N^-1) over the term's own columns."""
    if term.J is None or term.J.size == 0:
        return np.zeros(term.r.shape)
    a = np.sqrt(term.weight)[:, :, None] * term.J
    return np.einsum('mdi,ij,mdj->md', a, covariance, a)


def is_finite(ev: Evaluation) -> bool:
    """Residuals and influence functions finite: a candidate that is not is rejected, never propagated."""
    return bool(np.isfinite(ev.r).all() and (ev.J is None or np.isfinite(ev.J).all()))


def reweighting_for(problem: Problem) -> Reweighting:
    """The weights that follow the residuals (``solver.robust``, ``solver.noise``) for ``problem``."""
    ms = problem.measurements
    return Reweighting.from_options([m.weight for m in ms], problem.options.solver, [m.robust for m in ms],
                                    [m.t for m in ms])


def reweight(reweighting: Reweighting, residuals: list[np.ndarray]) -> float:
    """Update the weights from the residuals (M, d) per source; returns the largest change (logged)."""
    change = reweighting.update(residuals)
    log.info('reweighted (robust %s, noise %s): largest weight change %.3g', reweighting.function,
             reweighting.noise, change)
    return change


