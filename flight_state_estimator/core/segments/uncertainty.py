"""Error bars of multiple shooting: selected blocks of N^-1 and of the sandwich N^-1 K N^-1, and the
state covariances per segment, linear in the record's length.

K is the information the IMU noise inside every segment really leaves; only the blocks of N^-1 and of
the sandwich near each segment are formed, as selected blocks of one sparse inverse
(``linalg.selected_inverse``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..coloured import component_kernel, correlated_gram
from ..error_bars import measurement_adjoint
from ..evaluation import Evaluation, MeasurementTerms, kinematic_jacobian
from ..kinematics import imu_noise_gradients, noise_covariance, propagate_noise_inputs, stride_samples
from ..linalg import SparseAssembler, clip_psd, noise_gram, selected_inverse, symmetrised
from ..problem import Problem
from ..solution import Uncertainty
from .plan import Segment, Stacked

__all__ = ['STATE_COVARIANCE_INTERVAL', 'SandwichBlocks', 'SegmentedUncertainty', 'grid_sensitivities',
           'segmented_uncertainty']


@dataclass
class SegmentedUncertainty(Uncertainty):
    """Adds the state covariances computed per segment from selected blocks of the inverse."""

    states: np.ndarray | None = None
    segment_rows: list[dict] = field(default_factory=list)



class SandwichBlocks:
    """Blocks of N^-1 and of the sandwich N^-1 K N^-1 near each segment, without a dense inverse.

    Both are selected blocks of one inverse: [[-K, N], [N, 0]]^-1 = [[0, N^-1], [N^-1, N^-1 K N^-1]],
    an arrow matrix of the same pattern as N when each block holds a segment's coordinates twice
    (``selected_inverse``, indefinite). Jacobi-scaled first: the coordinates' information spans ten
    orders of magnitude. K None: the posterior only (both are N^-1).
    """

    def __init__(self, N: sp.spmatrix, K: sp.spmatrix | None, n_global: int, local: list[np.ndarray]):
        n = N.shape[0]
        self.n, self.n_global, self.local = n, n_global, local
        self.d = 1.0 / np.sqrt(np.maximum(N.diagonal(), 1e-300))
        Dm = sp.diags(self.d)
        Ns = Dm @ N @ Dm
        self.twice = K is not None
        g = np.arange(n_global)
        if self.twice:
            Ks = Dm @ K @ Dm
            M = sp.bmat([[-Ks, Ns], [Ns, None]]).tocsr()
            self.inv = selected_inverse(M, np.concatenate([g, n + g]), [np.concatenate([ix, n + ix])
                                                                         for ix in local], spd=False)
        else:
            self.inv = selected_inverse(Ns, g, local)
        self.block_of = np.full(n, -1)  # local block of each coordinate, -1 for the globals
        for j, ix in enumerate(local):
            self.block_of[ix] = j

    def _part(self, c: np.ndarray, second: bool) -> tuple[np.ndarray, np.ndarray]:
        """Block id and position inside its block of each coordinate (second: of its sandwich copy)."""
        b = self.block_of[c]
        pos = np.empty(c.size, dtype=int)
        for j in np.unique(b):
            sel = b == j
            ix = np.arange(self.n_global) if j < 0 else self.local[j]
            pos[sel] = np.searchsorted(ix, c[sel]) + (ix.size if second else 0)
        return b, pos

    def _get(self, a: np.ndarray, b: np.ndarray, second_a: bool, second_b: bool) -> np.ndarray:
        ba, pa = self._part(a, second_a and self.twice)
        bb, pb = self._part(b, second_b and self.twice)
        out = np.empty((a.size, b.size))
        for x in np.unique(ba):
            for y in np.unique(bb):
                rows, cols = np.flatnonzero(ba == x), np.flatnonzero(bb == y)
                block = self.inv.block(None if x < 0 else int(x), None if y < 0 else int(y))
                out[np.ix_(rows, cols)] = block[np.ix_(pa[rows], pb[cols])]
        return out * np.outer(self.d[a], self.d[b])

    def n_inv(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """N^-1 over coordinates a x b (each pair inside the selected pattern)."""
        return self._get(a, b, False, True)

    def sandwich(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """N^-1 K N^-1 over coordinates a x b."""
        return self._get(a, b, True, True)


#: State covariances are computed exactly every this many seconds of IMU samples (and at every
#: segment's ends) and interpolated linearly between: valid covariances (convex combinations), within
#: 0.1 % of the exact ones (a test checks), ten times less work at 100 Hz.
STATE_COVARIANCE_INTERVAL = 0.1


def _noise_inputs(seg: Segment, ev: Evaluation, defect: tuple[np.ndarray, np.ndarray, np.ndarray] | None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The adjoint of one segment's IMU noise: (union columns u, g_gyro, g_accel) with g (n-1, 3, |u|)
    the gradient of the normal equations' right-hand side J^T r over the columns u with respect to the
    noise of each interval, through this segment's measurements and the defect at its end."""
    layout = seg.problem.layout
    own = seg.cols[layout.free]
    u = np.unique(np.concatenate([own] + ([defect[2]] if defect is not None else [])))
    lam = measurement_adjoint(ev.terms, ev.traj.t.size, u.size, np.searchsorted(u, own))
    if defect is not None:
        H_end, J, cols = defect
        Ju = np.zeros((9, u.size))
        Ju[:, np.searchsorted(u, cols)] = J
        lam[-1] += H_end.T @ Ju
    g_gyro, g_accel = imu_noise_gradients(ev.traj, lam[:, 0:3], lam[:, 3:6], lam[:, 6:9])
    return u, g_gyro, g_accel


def segmented_uncertainty(problem: Problem, segs: list[Segment], st: Stacked, keep: list[np.ndarray],
                 n_samples: int) -> SegmentedUncertainty:
    """Error bars of the stacked estimate, as ``error_bars.uncertainty`` for one segment.

    The estimate's error is -N^-1 J^T e with e the measurement noise plus the effect of the IMU noise on
    every residual, the continuity defects included (they are that noise), so its covariance is
    N^-1 K N^-1 with K = J_own^T J_own + F^T S_w F (J_own: measurement, prior and bias-walk rows; F: the
    adjoint of each segment's noise). The states add the noise integrated since their segment's start
    and its correlation with the estimate. Only selected blocks of N^-1 and of the sandwich are formed
    (``SandwichBlocks``): linear in the record's length. ``solver.uncertainty``: ``cramer_rao`` the
    posterior N^-1, without the IMU noise inside the segments (optimistic unless they are short);
    ``coloured`` and ``process_noise_coloured`` replace the measurement rows' J^T J by its coloured form
    (``_coloured_measurement_information``) in the posterior and in the sandwich. The coloured
    covariance is computed in every case (``std_error_coloured``).
    """
    io = problem.options.imu
    psd_g, psd_a = io.gyro_noise_density ** 2, io.accel_noise_density ** 2
    n_global = problem.layout.free.size
    mode = problem.options.solver.uncertainty
    with_noise = mode in ('process_noise', 'process_noise_coloured')
    local = [np.unique(s_.cols[s_.cols >= n_global]) for s_ in segs[1:]]
    assert st.normal is not None and st.normal_without_defects is not None  # evaluated with Jacobians
    noise_info = SparseAssembler(st.normal.shape[0])  # F^T S_w F: the IMU noise inside each segment
    parts = []
    for s, seg in enumerate(segs):
        ev = st.evaluations[s]
        grid, S = st.grid_sensitivities[s]
        noise = None
        if with_noise:
            u, g_gyro, g_accel = _noise_inputs(seg, ev, st.defects.get(s + 1))
            dt = np.diff(ev.traj.t)
            noise_info.add_block(psd_g * noise_gram(dt, g_gyro) + psd_a * noise_gram(dt, g_accel), u)
            cross = propagate_noise_inputs(ev.traj, psd_g * dt[:, None, None] * g_gyro,
                                           psd_a * dt[:, None, None] * g_accel)[grid]
            noise = (u, cross, noise_covariance(ev.traj, psd_g, psd_a, _covariance_stride(ev.traj.t)))
        parts.append((grid, S, noise))
    white, coloured_info, lags = _coloured_measurement_information(segs, st)
    # The posterior with the measurement rows coloured (the defects stand for the IMU noise), and the
    # process-noise sandwich with them coloured.
    coloured = SandwichBlocks(st.normal, st.normal - white + coloured_info, n_global, local)
    if mode == 'coloured':
        blocks = coloured
    elif mode == 'cramer_rao':
        blocks = SandwichBlocks(st.normal, None, n_global, local)
    else:
        measured = st.normal_without_defects - white + coloured_info if mode == 'process_noise_coloured' \
            else st.normal_without_defects
        blocks = SandwichBlocks(st.normal, measured + noise_info.matrix(), n_global, local)
    g = np.arange(n_global)
    states = _state_covariances(segs, st, parts, blocks, keep, n_samples)
    rows = [{'t': float(seg.problem.t_origin), 'values': seg.problem.layout.public_values(v)}
            for seg, v in zip(segs, st.values)]
    return SegmentedUncertainty(symmetrised(blocks.n_inv(g, g)), symmetrised(blocks.sandwich(g, g)),
                                None, None, symmetrised(coloured.sandwich(g, g)), lags,
                                states=states, segment_rows=rows)


def _state_covariances(segs: list[Segment], st: Stacked, parts: list, blocks: SandwichBlocks,
                       keep: list[np.ndarray], n_samples: int) -> np.ndarray:
    """(n_samples, 9, 9) over (phi, v, p) NED at the IMU samples each segment contributes: per segment
    S C S^T on its covariance grid, plus the integrated IMU noise Q minus its cross terms with the
    estimate (``parts``: (grid, S, (u, noise cross, Q) or None)), interpolated to the samples."""
    states = np.empty((n_samples, 9, 9))
    pos = 0
    for s, (seg, (grid, S, noise)) in enumerate(zip(segs, parts)):
        cols = seg.cols[seg.problem.layout.free]
        P = S @ blocks.sandwich(cols, cols) @ np.swapaxes(S, 1, 2)
        if noise is not None:
            u, noise_cross, Q = noise
            cross = S @ blocks.n_inv(cols, u) @ np.swapaxes(noise_cross, 1, 2)
            P = P + Q - cross - np.swapaxes(cross, 1, 2)
        t = st.evaluations[s].traj.t
        k = keep[s] - seg.start
        states[pos:pos + k.size] = _interpolated(t[grid], clip_psd(P), t[k])
        pos += k.size
    return states


def _coloured_measurement_information(segs: list[Segment], st: Stacked
                                      ) -> tuple[sp.csc_matrix, sp.csc_matrix, list[tuple[int, int, int]]]:
    """The measurement rows' part of K twice, over the stacked coordinates: white, sum_i a_i a_i^T, and
    coloured, sum_ij a_i R_e(i - j) a_j^T (``core.coloured``: R_e per source component from the whole
    record's whitened residuals, the pairs across a linked segment boundary included); and the
    truncation lags (measurement, component, lag)."""
    assert st.normal is not None  # evaluated with Jacobians
    n = st.normal.shape[0]
    white, coloured, lags = SparseAssembler(n), SparseAssembler(n), []
    cols = [seg.cols[seg.problem.layout.free] for seg in segs]
    for k, first in enumerate(st.evaluations[0].terms):
        for j in range(first.r.shape[1]):
            parts = [_component_rows(ev.terms[k], j) for ev in st.evaluations]
            mask = np.concatenate([p[2] for p in parts])
            if not mask.any():
                continue
            kernel, lag = component_kernel(np.concatenate([p[0] for p in parts]), mask)
            lags.append((k, j, lag))
            for s, (_, rows, _) in enumerate(parts):
                white.add_block(rows.T @ rows, cols[s])
                coloured.add_block(correlated_gram(rows, kernel), cols[s])
                if lag and s + 1 < len(segs) and segs[s + 1].linked:
                    _add_boundary_pairs(coloured, (rows, cols[s]), (parts[s + 1][1], cols[s + 1]), kernel)
    return white.matrix(), coloured.matrix(), lags


def _component_rows(term: MeasurementTerms, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Whitened residuals (M,), rows (M, n) and valid mask (M,) of component j of one segment's source."""
    assert term.J is not None  # a segment's terms, evaluated with Jacobians
    sw = np.sqrt(term.weight[:, j])
    return sw * term.r[:, j], sw[:, None] * term.J[:, j], term.weight[:, j] > 0


def _add_boundary_pairs(asm: SparseAssembler, before: tuple[np.ndarray, np.ndarray],
                        after: tuple[np.ndarray, np.ndarray], kernel: np.ndarray) -> None:
    """The pairs a_i K(i - j) a_j^T with a_i near the end of one segment and a_j at the start of the
    next (their coordinates differ): the gram of both joined, minus each alone."""
    reach = kernel.size // 2
    (rows_a, cols_a), (rows_b, cols_b) = before, after
    tail, head = rows_a[-reach:], rows_b[:reach]
    u = np.unique(np.concatenate([cols_a, cols_b]))
    joined = np.zeros((tail.shape[0] + head.shape[0], u.size))
    alone_a, alone_b = joined.copy(), joined.copy()
    joined[:tail.shape[0], np.searchsorted(u, cols_a)] = tail
    joined[tail.shape[0]:, np.searchsorted(u, cols_b)] = head
    alone_a[:tail.shape[0]] = joined[:tail.shape[0]]
    alone_b[tail.shape[0]:] = joined[tail.shape[0]:]
    asm.add_block(correlated_gram(joined, kernel) - correlated_gram(alone_a, kernel)
                  - correlated_gram(alone_b, kernel), u)


def _interpolated(t_grid: np.ndarray, P: np.ndarray, t: np.ndarray) -> np.ndarray:
    """P (G, 9, 9) at the grid times, linearly interpolated to the times t (inside the grid)."""
    if t_grid.size == 1:
        return np.broadcast_to(P, (t.size,) + P.shape[1:]).copy()
    i = np.clip(np.searchsorted(t_grid, t, side='right') - 1, 0, t_grid.size - 2)
    w = ((t - t_grid[i]) / (t_grid[i + 1] - t_grid[i]))[:, None, None]
    return (1.0 - w) * P[i] + w * P[i + 1]


def _covariance_stride(t: np.ndarray) -> int:
    """IMU samples between the exact state covariances: ``STATE_COVARIANCE_INTERVAL`` at this rate."""
    return max(1, round(STATE_COVARIANCE_INTERVAL / max(float(np.median(np.diff(t))), 1e-12)))


def grid_sensitivities(seg: Segment, ev: Evaluation) -> tuple[np.ndarray, np.ndarray]:
    """The segment's covariance grid (``stride_samples``) and d(states)/d(its free coordinates)
    (G, 9, n) there, taken before its sensitivities are freed."""
    tr, layout = ev.traj, seg.problem.layout
    assert tr.dphi is not None and tr.dv is not None and tr.dp is not None  # before they are freed
    grid = stride_samples(tr.t.size, _covariance_stride(tr.t))
    S = kinematic_jacobian(layout, ev.values, tr.dphi[grid], tr.dv[grid], tr.dp[grid])[:, :, layout.free]
    return grid, S


