"""Multiple shooting's evaluation and solve: every segment evaluated, the continuity defects and bias
walk, the sparse normal equations iterated by ``solver.iterate``, the whole record's solution.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from ...errors import EstimationError
from ..evaluation import (
    Evaluation,
    MeasurementTerms,
    delay_column,
    evaluate,
    kinematic_jacobian,
    leverages,
    reweight,
)
from ..frames import log_so3, right_jacobian_inv, skew
from ..kinematics import Trajectory, imu_noise_gradients, states_at
from ..linalg import SparseAssembler, damped_sparse_solve, noise_gram
from ..noise_estimation import defect_moments
from ..parameters import ParameterValues, heading_basis
from ..problem import Problem, first_position_track, initial_values
from ..single import search_heading
from ..solution import Solution
from ..solver import IterationReport, Point, iterate
from ..weighting import Reweighting, split_sources
from .plan import (
    BIAS,
    BIAS_NAMES,
    IC,
    IC_NAMES,
    N_IC,
    ImuNoise,
    Segment,
    SegmentPlan,
    Stacked,
    build_segments,
)
from .uncertainty import SandwichBlocks, SegmentedUncertainty, grid_sensitivities, segmented_uncertainty

__all__ = ['NOISE_TOLERANCE', 'TRACK_SPEED', 'Start', 'end_noise_covariance', 'solve_segmented']

log = logging.getLogger('flight_state_estimator')


def end_noise_covariance(traj: Trajectory, gyro_psd: float, accel_psd: float) -> np.ndarray:
    """(9, 9) covariance over (phi, v, p) NED of the integrated IMU noise at the last sample of ``traj``
    (psd = noise density^2), by one adjoint pass: O(N), where the full ``noise_covariance`` scan is
    O(N log N) 9 x 9 products."""
    n = traj.t.size
    lam = np.zeros((3, n, 3, 9))
    for block in range(3):
        lam[block, -1, :, 3 * block:3 * block + 3] = np.eye(3)
    g_gyro, g_accel = imu_noise_gradients(traj, lam[0], lam[1], lam[2])
    dt = np.diff(traj.t)
    cov = gyro_psd * noise_gram(dt, g_gyro) + accel_psd * noise_gram(dt, g_accel)
    return 0.5 * (cov + cov.T)


def _defect(prev: Evaluation, prev_seg: Segment, seg: Segment, values: ParameterValues, jacobian: bool
            ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """Whitened continuity defect between two segments, and its Jacobian over their stacked columns."""
    traj = prev.traj
    v0 = values.R0 @ values.u0
    e_phi = log_so3(traj.R[-1] @ values.R0.T)
    d = np.concatenate([e_phi, traj.v[-1] - v0, traj.p[-1] - values.p0])
    if seg.unit_gyro is None:  # at the first trajectory, so the cost stays one function of the parameters
        seg.unit_gyro = end_noise_covariance(traj, 1.0, 0.0)
        seg.unit_accel = end_noise_covariance(traj, 0.0, 1.0)
    L = seg.factor()
    r = np.linalg.solve(L, d)
    if not jacobian:
        return r, None, None, None
    layout = prev_seg.problem.layout
    assert traj.dphi is not None and traj.dv is not None and traj.dp is not None  # not freed yet
    K = kinematic_jacobian(layout, prev.values, traj.dphi[-1:], traj.dv[-1:], traj.dp[-1:])[0]
    D_prev = K.copy()
    D_prev[0:3] = right_jacobian_inv(-e_phi) @ K[0:3]  # Log(Exp(a) R_end R0^T) ~ e + Jl^-1(e) a
    B = heading_basis(values.R0)
    D_next = np.zeros((9, N_IC))
    D_next[0:3, 6:9] = -right_jacobian_inv(e_phi) @ B  # R0 -> Exp(B c) R0
    if seg.problem.layout.world_velocity:  # the velocity over ground is the coordinate (``stepped``)
        D_next[3:6, 3:6] = -np.eye(3)
    else:
        D_next[3:6, 3:6] = -values.R0
        D_next[3:6, 6:9] = skew(v0) @ B
    D_next[6:9, 0:3] = -np.eye(3)
    used = prev_seg.cols >= 0
    cols = np.concatenate([prev_seg.cols[used], seg.cols[IC]])
    J = np.linalg.solve(L, np.hstack([D_prev[:, used], D_next]))
    M = np.eye(9)
    M[0:3, 0:3] = right_jacobian_inv(-e_phi)
    return r, J, cols, np.linalg.solve(L, M)


def _bias_walk(seg_prev: Segment, seg: Segment, vp: ParameterValues, v: ParameterValues
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Whitened random-walk prior rows (b_s - b_{s-1}) / (q sqrt(T)) on the free bias coordinates."""
    T = max(seg.problem.t_origin - seg_prev.problem.t_origin, 1e-9)
    assert seg.noise is not None  # set by _Shooting for every segment
    q = np.concatenate([np.full(3, seg.noise.accel_walk), np.full(3, seg.noise.gyro_walk)])
    idx = [i for i in range(6) if seg.cols[BIAS.start + i] >= 0 and seg_prev.cols[BIAS.start + i] >= 0
           and seg.cols[BIAS.start + i] != seg_prev.cols[BIAS.start + i]]
    if not idx:
        return np.zeros(0), np.zeros((0, 0)), np.zeros(0, dtype=int)
    b_prev = np.concatenate([vp.accel_bias, vp.gyro_bias])
    b = np.concatenate([v.accel_bias, v.gyro_bias])
    sig = q[idx] * np.sqrt(T)
    r = (b[idx] - b_prev[idx]) / sig
    k = len(idx)
    J = np.hstack([np.diag(1.0 / sig), np.diag(-1.0 / sig)])
    cols = np.concatenate([seg.cols[BIAS.start + np.array(idx)], seg_prev.cols[BIAS.start + np.array(idx)]])
    return r, J.reshape(k, 2 * k), cols


def _evaluate(segs: list[Segment], n: int, values: list[ParameterValues], jacobian: bool,
              weights: list[list[np.ndarray]] | None = None) -> Stacked:
    """weights: [segment][measurement] (M, d) replacing the configured ones (``core.weighting``)."""
    evaluations, extra, defects, grids, links = [], [], {}, [], []
    asm, asm_defects = SparseAssembler(n), SparseAssembler(n)  # used with the Jacobians only
    for s, seg in enumerate(segs):
        ev = evaluate(seg.problem, values[s], jacobian, None if weights is None else weights[s])
        evaluations.append(ev)
        if jacobian:
            assert ev.J is not None
            asm.add(ev.J, ev.r, seg.cols[seg.problem.layout.free])
            grids.append(grid_sensitivities(seg, ev))
        if s > 0 and seg.linked:
            r, J, cols, H_end = _defect(evaluations[s - 1], segs[s - 1], seg, values[s], jacobian)
            extra.append(r)
            links.append(r)
            if jacobian:
                assert J is not None and cols is not None and H_end is not None
                asm_defects.add(J, r, cols)
                defects[s] = (H_end, J, cols)
        if s > 0:
            r, J, cols = _bias_walk(segs[s - 1], seg, values[s - 1], values[s])
            extra.append(r)
            if jacobian:
                asm.add(J, r, cols)
            _drop_sensitivities(evaluations[s - 1])  # its defect is done: bounded memory over hours
    if evaluations:
        _drop_sensitivities(evaluations[-1])
    r_extra = np.concatenate(extra) if extra else np.zeros(0)
    if not jacobian:
        return Stacked(values, evaluations, r_extra, None, None, defect_residuals=links)
    own = asm.matrix()
    return Stacked(values, evaluations, r_extra, own + asm_defects.matrix(),
                    asm.gradient + asm_defects.gradient, own, defects, grids, links)


def _drop_sensitivities(ev: Evaluation) -> None:
    """Free a segment's state sensitivities (N, 9, 15) once its rows are assembled; the error bars
    recompute them one segment at a time."""
    ev.traj.dphi = ev.traj.dv = ev.traj.dp = None
    ev.J = None


def _stepped(segs: list[Segment], values: list[ParameterValues], step: np.ndarray) -> list[ParameterValues]:
    """Each segment's values with its part of the stacked step added (shared coordinates in all)."""
    out = []
    for seg, v in zip(segs, values):
        layout = seg.problem.layout
        out.append(layout.stepped(v, step[seg.cols[layout.free]]))
    return out


def _solve_normal(N: sp.csc_matrix, g: np.ndarray, damping: float) -> np.ndarray:
    """The damped step of the stacked normal equations (``linalg.damped_sparse_solve``)."""
    try:
        return damped_sparse_solve(N, g, damping)
    except RuntimeError as err:  # exactly singular
        raise EstimationError(f'the multiple-shooting normal matrix is singular ({err}); a segment has '
                              'nothing that determines its initial conditions: lengthen segments.length or '
                              'measure position/attitude in every segment') from err


@dataclass
class Start:
    """A previous estimate of the same window to start from (the continuation to shorter segments):
    its trajectory over the window's IMU samples and its parameter values per segment, each from the
    IMU sample index in ``starts``."""

    traj: Trajectory
    values: list[ParameterValues]
    starts: tuple[int, ...]

    def values_at(self, index: int) -> ParameterValues:
        """The previous segment's values holding sample ``index``, with its state there as the initial
        conditions."""
        k = max(int(np.searchsorted(self.starts, index, side='right')) - 1, 0)
        v = self.values[k].copy()
        v.R0, v.p0 = self.traj.R[index].copy(), self.traj.p[index].copy()
        v.u0 = v.R0.T @ self.traj.v[index]
        return v


def _initial(segs: list[Segment], start: Start | None = None) -> list[ParameterValues]:
    """First guesses. From ``start`` (a coarser estimate of the same window): each segment's state at its
    first sample and the biases there. Otherwise from the data: the start of each manoeuvre with the
    heading search; a linked segment continues the previous guess's trajectory, with position, velocity
    and attitude replaced by its own data where it measures them."""
    if start is not None:
        return [_own_blocks(seg, start.values_at(seg.start)) for seg in segs]
    values: list[ParameterValues] = []
    for s, seg in enumerate(segs):
        guess = initial_values(seg.problem)
        if not seg.linked:
            start_v = search_heading(seg.problem, guess)
            if values:  # a later manoeuvre: shared parameters as found so far
                v = values[-1].copy()
                v.p0, v.u0, v.R0 = start_v.p0, start_v.u0, start_v.R0
                start_v = v
            values.append(start_v)
            continue
        v = values[-1].copy()
        tr = evaluate(segs[s - 1].problem, values[-1], jacobian=False).traj
        v.R0, v.p0, v_n = tr.R[-1], tr.p[-1], tr.v[-1]
        track = first_position_track(seg.problem)
        if track is not None:
            measured = np.asarray(track[2], dtype=bool)
            v.p0 = np.where(measured, guess.p0, v.p0)
            v_n = np.where(measured, guess.R0 @ guess.u0, v_n)
        attitude = [m for m in seg.problem.measurements
                    if m.kind in ('euler', 'misalignment', 'imu_orientation') and m.weight.size]
        if attitude and (attitude[0].weight[0] > 0).all():
            v.R0 = guess.R0
        v.u0 = v.R0.T @ v_n
        values.append(v)
    return values


def _own_blocks(seg: Segment, v: ParameterValues) -> ParameterValues:
    """``v`` with exactly the blocks of this segment's layout (a coarser estimate may have had others)."""
    guess = seg.problem.layout.initial(v.p0, v.u0, v.R0)
    for key in guess.blocks:
        if key in v.blocks and v.blocks[key].shape == guess.blocks[key].shape:
            guess.blocks[key] = v.blocks[key].copy()
    return guess


def _reweighting(problem: Problem, segs: list[Segment]) -> tuple[Reweighting, list[list[int]]]:
    """The weights that follow the residuals over every segment's samples of each measurement, and
    how many of them each segment holds ([measurement][segment])."""
    parts = [[seg.problem.measurements[j] for seg in segs] for j in range(len(problem.measurements))]
    t_lo = [seg.problem.t_origin - problem.t_origin for seg in segs]
    bases = [np.concatenate([m.weight for m in ms]) for ms in parts]
    times = [np.concatenate([m.t + t for m, t in zip(ms, t_lo)]) for ms in parts]
    robust = [m.robust for m in problem.measurements]
    rw = Reweighting.from_options(bases, problem.options.solver, robust, times)
    return rw, [[m.t.size for m in ms] for ms in parts]


def _reweighted(rw: Reweighting, counts: list[list[int]],
                st: Stacked) -> tuple[float, list[list[np.ndarray]]]:
    """Update the weights from the residuals of every segment; returns (largest change, weights)."""
    residuals = [np.concatenate([ev.terms[j].r for ev in st.evaluations]) for j in range(len(counts))]
    change = reweight(rw, residuals)
    return change, split_sources(rw.weights(), counts)


class _Shooting:
    """Multiple shooting for ``solver.iterate``: the stacked coordinates of every segment, a sparse normal
    matrix (block-banded in the segments' initial conditions plus the dense global columns). The IMU
    noise of the defects and the bias walk may follow the fit (``noise.active``), like the measurement
    weights of ``core.weighting``."""

    trial_with_jacobian = True  # a step is nearly always taken, and then this pass is the next one's

    def __init__(self, problem: Problem, segs: list[Segment], n: int, noise: ImuNoise):
        self.problem, self.segs, self.n, self.noise = problem, segs, n, noise
        for seg in segs:
            seg.noise = noise
        self.reweighting, self.counts = _reweighting(problem, segs)
        self.n_global = problem.layout.free.size
        self.local = [np.unique(s_.cols[s_.cols >= self.n_global]) for s_ in segs[1:]]
        self.noise_settled = False

    def evaluate(self, values: list[ParameterValues], jacobian: bool,
                 weights: list[list[np.ndarray]] | None) -> Point:
        st = _evaluate(self.segs, self.n, values, jacobian, weights)
        return Point(values, st.cost, st, st.normal, st.gradient)

    def finite(self, point: Point) -> bool:
        gradient = point.gradient
        return bool(np.isfinite(point.cost) and gradient is not None and np.isfinite(gradient).all())

    def solve(self, point: Point, damping: float) -> np.ndarray:
        assert point.gradient is not None  # solver.iterate solves only at linearised points
        return _solve_normal(point.normal, point.gradient, damping)

    def stepped(self, values: list[ParameterValues], step: np.ndarray) -> list[ParameterValues]:
        return _stepped(self.segs, values, step)

    def coordinate_name(self, index: int) -> str:
        return _coord_name(self.segs, self.n, index)

    def reweighted(self, point: Point, weights: list[list[np.ndarray]] | None
                   ) -> tuple[float, list[list[np.ndarray]] | None, Point]:
        if not (self.reweighting.active or self.noise.active):
            return 0.0, weights, point
        change = 0.0
        if self.reweighting.active:
            change, weights = _reweighted(self.reweighting, self.counts, point.state)
        if self.noise.active and not self.noise_settled:
            noise_change = self._update_noise(point.state)
            # The moments scatter by far more than solver.weight_tolerance: settled within 1 %.
            self.noise_settled = noise_change < NOISE_TOLERANCE
            change = max(change, noise_change)
        elif not self.reweighting.active:
            return 0.0, weights, point
        return change, weights, self.evaluate(point.values, True, weights)

    def _update_noise(self, st: Stacked) -> float:
        """New white-noise PSDs of the IMU from the continuity defects of ``st`` (``noise_estimation``);
        returns the largest relative change."""
        noise = self.noise
        blocks = SandwichBlocks(st.normal, None, self.n_global, self.local)
        old = np.array([noise.gyro_psd, noise.accel_psd])
        if st.defects:
            parts = [_defect_rows(self.segs[s], r, J, blocks.n_inv(cols, cols))
                     for s, r, (_, J, cols) in zip(sorted(st.defects), st.defect_residuals,
                                                   (st.defects[k] for k in sorted(st.defects)))]
            d, h, g, a = (np.concatenate(x) for x in zip(*parts))
            gyro, accel, gyro_se, accel_se = defect_moments(d, h, g, a, (noise.gyro_psd, noise.accel_psd))
            # White noise on the integration cannot exceed what the samples themselves show: a defect
            # estimate beyond that is either poorly determined or a sign of errors that are no white
            # noise, which the gate judges on the unclamped estimate (``fitted``).
            if noise.estimate_gyro:
                noise.gyro_psd_fitted, noise.gyro_psd_se = gyro, gyro_se
                noise.gyro_psd = min(gyro, noise.gyro_psd_samples or gyro)
            if noise.estimate_accel:
                noise.accel_psd_fitted, noise.accel_psd_se = accel, accel_se
                noise.accel_psd = min(accel, noise.accel_psd_samples or accel)
        new = np.array([noise.gyro_psd, noise.accel_psd])
        noise.version += 1
        log.info('IMU noise from the continuity defects: gyro %.3g rad/s/sqrt(Hz), accel %.3g m/s^2/sqrt(Hz)',
                 *np.sqrt(new))
        return float(np.max(np.abs(new / np.maximum(old, 1e-300) - 1.0)))


#: Relative change of the IMU noise variances below which their estimate has settled.
NOISE_TOLERANCE = 0.01


def _defect_rows(seg: Segment, r: np.ndarray, J: np.ndarray, C: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One link's whitened defect r (9,), the leverages of its rows (J C J^T) and each row's variance
    per unit gyro and accelerometer PSD under the current whitening."""
    L_inv = np.linalg.inv(seg.factor())
    assert seg.unit_gyro is not None and seg.unit_accel is not None  # set with the factor
    g = np.einsum('ij,jk,ik->i', L_inv, seg.unit_gyro, L_inv)
    a = np.einsum('ij,jk,ik->i', L_inv, seg.unit_accel, L_inv)
    return r, np.einsum('ri,ij,rj->r', J, C, J), g, a


def solve_segmented(problem: Problem, plan: SegmentPlan,
                    progress: Callable[[IterationReport], None] | None = None,
                    noise: ImuNoise | None = None, start: Start | None = None
                    ) -> tuple[Solution, SegmentedUncertainty, Problem]:
    """Multiple-shooting estimate: returns (Solution over the whole record, Uncertainty, the problem with
    the IMU noise the fit ended with in its options). ``noise``: the IMU noise to start from and whether
    it follows the fit (default: the options', fixed); ``start``: a coarser estimate to start from."""
    shared = problem.options.segments.bias_model == 'shared'
    io = problem.options.imu
    noise = noise or ImuNoise.from_options(io)
    if (noise.gyro_psd <= 0 and io.mode != 'platform') or noise.accel_psd <= 0:
        raise EstimationError('multiple shooting weights its continuity defects by the integrated IMU noise, '
                              'and the IMU shows none: give imu.gyro_noise_density and '
                              'imu.accel_noise_density '
                              '(> 0), or use one segment (segments.length larger than the record)')
    if not shared and (noise.gyro_walk <= 0 or noise.accel_walk <= 0):
        raise EstimationError("segments.bias_model 'random_walk' needs imu.accel_bias_random_walk and "
                              'imu.gyro_bias_random_walk (> 0)')
    segs, n = build_segments(problem, plan, shared, noise)
    shooting = _Shooting(problem, segs, n, noise)
    values = _initial(segs, start)
    first = shooting.evaluate(values, True, None)
    if not shooting.finite(first):
        raise EstimationError('the first guess gives non-finite residuals in some segment; check the data '
                              'for extreme values and the initial_guess entries')
    outcome = iterate(shooting, first, problem.options.solver, progress)
    against = _against_track(segs, outcome.point.state)
    if against:  # repair: those segments start again from their own data, the others where they are
        log.warning('segments %s fly against their own position track; starting them again from their '
                    'data (heading from the track)', ', '.join(str(k) for k in against))
        values = list(outcome.point.values)
        for k in against:
            guess = initial_values(segs[k].problem)
            v = values[k].copy()
            v.p0, v.u0, v.R0 = guess.p0, guess.u0, guess.R0
            values[k] = v
        retry = iterate(shooting, shooting.evaluate(values, True, None), problem.options.solver, progress)
        if retry.point.cost < outcome.point.cost and not _against_track(segs, retry.point.state):
            outcome = retry
        else:
            log.warning('the restarted segments did not fit better; the first estimate stands')
    rw = shooting.reweighting
    problem = replace(problem, options=replace(problem.options, imu=shooting.noise.imu_options(io)))
    solution, unc = _finish(problem, segs, n, outcome.point.state, outcome.status, outcome.message,
                            outcome.history, rw if rw.active else None)
    return solution, unc, problem


#: m/s: a segment whose position track moves at least this fast is checked against it.
TRACK_SPEED = 2.0


def _against_track(segs: list[Segment], st: Stacked) -> list[int]:
    """The segments whose estimated horizontal velocity opposes the velocity of their own position track
    (mean cosine below 0, over a track faster than ``TRACK_SPEED``): a heading a half-turn off that the
    positions of one segment cannot tell (issue 13: segments flying backwards along their GNSS track)."""
    out = []
    for k, (seg, ev) in enumerate(zip(segs, st.evaluations)):
        track = first_position_track(seg.problem)
        if track is None or track[0].size < 4 or not np.asarray(track[2])[:2].all():
            continue
        t, pos, _ = track
        v_track = np.gradient(pos[:, :2], t, axis=0)
        fast = np.hypot(v_track[:, 0], v_track[:, 1]) > TRACK_SPEED
        if fast.sum() < 3:
            continue
        v_est = states_at(ev.traj, np.clip(t[fast], ev.traj.t[0], ev.traj.t[-1])).v[:, :2]
        cosine = np.sum(v_est * v_track[fast], axis=1) / np.maximum(
            np.hypot(*v_est.T) * np.hypot(*v_track[fast].T), 1e-9)
        if float(np.mean(cosine)) < 0.0:
            out.append(k)
    return out


def _leverages(problem: Problem, segs: list[Segment],
               st: Stacked) -> tuple[list[np.ndarray], np.ndarray | None]:
    """Leverages of every measurement row (per measurement, over the segments in order) and of every
    defect row (links, 9), from selected blocks of the posterior N^-1 (``evaluation.leverages``)."""
    n_global = problem.layout.free.size
    local = [np.unique(s_.cols[s_.cols >= n_global]) for s_ in segs[1:]]
    blocks = SandwichBlocks(st.normal, None, n_global, local)
    per_segment = []
    for seg, ev in zip(segs, st.evaluations):
        cols = seg.cols[seg.problem.layout.free]
        C = blocks.n_inv(cols, cols)
        per_segment.append([leverages(term, C) for term in ev.terms])
    rows = [np.concatenate([p[j] for p in per_segment]) for j in range(len(problem.measurements))]
    defect_rows = []
    for s in sorted(st.defects):
        _, J, cols = st.defects[s]
        defect_rows.append(np.einsum('ri,ij,rj->r', J, blocks.n_inv(cols, cols), J))
    return rows, (np.array(defect_rows) if defect_rows else None)


def _fitted_rows(problem: Problem, segs: list[Segment], st: Stacked
                 ) -> tuple[list[np.ndarray], list[np.ndarray | None]]:
    """Per measurement, over the segments in order (the rows of the whole solution's terms): the sample
    times from the window start and the delay columns (``evaluation.delay_column``; None when estimated)."""
    times: list[np.ndarray] = []
    columns: list[np.ndarray | None] = []
    for j, m in enumerate(problem.measurements):
        parts = [seg.problem.measurements[j] for seg in segs]
        times.append(np.concatenate([mp.t + seg.problem.t_origin - problem.t_origin
                                     for mp, seg in zip(parts, segs)]))
        if m.delay:
            columns.append(None)
            continue
        columns.append(np.concatenate([delay_column(mp, ev.traj, seg.problem.layout, ev.values)
                                       for mp, seg, ev in zip(parts, segs, st.evaluations)]))
    return times, columns


def _coord_name(segs: list[Segment], n: int, c: int) -> str:
    """The public name of stacked coordinate c, with its segment for the later ones."""
    for s, seg in enumerate(segs):
        layout = seg.problem.layout
        hit = np.flatnonzero(seg.cols[layout.free] == c)
        if hit.size:
            name = layout.free_names[int(hit[0])]
            return name if s == 0 or name not in IC_NAMES + BIAS_NAMES else f'{name}@segment{s}'
    return f'coordinate {c}'


def _concatenate(segs: list[Segment], evs: list[Evaluation],
                 problem: Problem) -> tuple[Trajectory, list[np.ndarray]]:
    """The whole-record trajectory (each IMU sample from the segment that starts at or before it) and
    the IMU sample indices each segment contributes."""
    keep = [np.arange(seg.start, seg.stop) if s + 1 < len(segs) and segs[s + 1].start == seg.stop
            else np.arange(seg.start, seg.stop + 1) for s, seg in enumerate(segs)]
    parts = [(ev.traj, k - seg.start) for seg, ev, k in zip(segs, evs, keep)]
    idx = np.concatenate(keep)

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(tr, name)[i] for tr, i in parts])

    rotvec = np.concatenate([tr.rotvec[np.minimum(i, tr.rotvec.shape[0] - 1)] for tr, i in parts])[:-1]
    return Trajectory(t=problem.t[idx], R=cat('R'), v=cat('v'), p=cat('p'), omega=cat('omega'), f=cat('f'),
                      rotvec=rotvec), keep


def _finish(problem: Problem, segs: list[Segment], n: int, st: Stacked, status: str, message: str,
            history: list[IterationReport], reweighting: Reweighting | None = None
            ) -> tuple[Solution, SegmentedUncertainty]:
    traj, keep = _concatenate(segs, st.evaluations, problem)
    terms = []
    for j in range(len(problem.measurements)):
        parts = [ev.terms[j] for ev in st.evaluations]
        index = np.concatenate([p.index + seg.start for p, seg in zip(parts, segs)])
        terms.append(MeasurementTerms(np.concatenate([p.r for p in parts]),
                                      np.concatenate([p.weight for p in parts]), None, None, index,
                                      np.concatenate([p.alpha for p in parts])))
    r = np.concatenate([ev.r for ev in st.evaluations] + [st.r_extra])
    whole = Evaluation(st.values[0], traj, r, None, terms, sum(ev.n_prior for ev in st.evaluations))
    times, columns = _fitted_rows(problem, segs, st)
    defects = np.array(st.defect_residuals) if st.defect_residuals else None
    rows, defect_rows = _leverages(problem, segs, st)
    solution = Solution(whole, status, message, history, reweighting, times, columns, defects=defects,
                        leverages=rows, defect_leverages=defect_rows, segment_values=st.values,
                        segment_starts=tuple(seg.start for seg in segs))
    unc = segmented_uncertainty(problem, segs, st, keep, traj.t.size)
    return solution, unc


