"""Multiple shooting's plan: the segments of a record, their own problems, the stacked coordinates they
share, and the IMU noise their continuity defects are weighted with."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TypeVar

import numpy as np
import scipy.sparse as sp

from ...errors import EstimationError
from ..evaluation import Evaluation
from ..measurements import DELAY_GUARD, Measurement
from ..options import EstimatorOptions, ImuOptions
from ..parameters import KINEMATIC_BLOCKS, ParameterLayout, ParameterValues
from ..problem import Problem
from ..repair import find_imu_gaps

__all__ = ['BIAS', 'BIAS_NAMES', 'IC', 'IC_NAMES', 'N_IC', 'ImuNoise', 'Segment', 'SegmentPlan', 'Stacked',
           'build_segments', 'plan_segments']

N_IC = 9  # position0, velocity0, attitude0 coordinates
IC = slice(0, N_IC)
BIAS = slice(9, 15)
IC_NAMES = tuple(n for b in KINEMATIC_BLOCKS[:3] for n in b.names)
BIAS_NAMES = tuple(n for b in KINEMATIC_BLOCKS[3:] for n in b.names)


@dataclass(frozen=True)
class SegmentPlan:
    """IMU sample ranges of the segments: segment s spans samples start[s] .. stop[s] (inclusive);
    linked[s]: a continuity defect ties it to segment s-1 (False for the first, after a gap, and at the
    start of each manoeuvre)."""

    start: tuple[int, ...]
    stop: tuple[int, ...]
    linked: tuple[bool, ...]

    @property
    def count(self) -> int:
        return len(self.start)


def _runs_of(t: np.ndarray, keep: np.ndarray, gap_factor: float) -> list[tuple[int, int]]:
    """Index ranges [a, b] of consecutive kept samples without an IMU gap (``find_imu_gaps``) inside."""
    gap = np.zeros(max(t.size - 1, 0), dtype=bool)
    gap[[g.sample for g in find_imu_gaps(t, gap_factor)]] = True
    breaks = ~keep[1:] | ~keep[:-1] | gap  # the interval k, k+1 is not inside a run
    first = keep & np.concatenate([[True], breaks])
    last = keep & np.concatenate([breaks, [True]])
    return [(int(a), int(b)) for a, b in zip(np.flatnonzero(first), np.flatnonzero(last)) if b > a]


def plan_segments(t: np.ndarray, options: EstimatorOptions, t_shift: float = 0.0) -> SegmentPlan:
    """Split the IMU samples (t s from the window start) into segments of about ``segments.length`` s.

    Manoeuvre windows (s from the first IMU sample of the record: ``t_shift`` converts) and IMU gaps
    start unlinked groups; within a group the segments are linked. Length 0: one segment per group
    for groups up to ``AUTO_SINGLE`` s, otherwise segments of ``AUTO_LENGTH`` s.
    """
    so = options.segments
    keep = np.ones(t.size, dtype=bool)
    if so.windows:
        rel = t + t_shift
        keep = np.zeros(t.size, dtype=bool)
        for a, b in so.windows:
            keep |= (rel >= a) & (rel <= b)
    starts, stops, linked = [], [], []
    for a, b in _runs_of(t, keep, options.repair.gap_factor):
        span = t[b] - t[a]
        length = so.length if so.length > 0 else (span if span <= so.auto_single else so.auto_length)
        n = max(1, int(round(span / length)))
        edges = np.searchsorted(t, t[a] + span * np.arange(n + 1) / n)
        edges[0], edges[-1] = a, b
        edges = np.unique(edges)
        for j in range(edges.size - 1):
            starts.append(int(edges[j]))
            stops.append(int(edges[j + 1]))
            linked.append(j > 0)
    if not starts:
        raise EstimationError('no IMU samples inside segments.windows; check the manoeuvre windows (s from '
                              'the first IMU sample)')
    return SegmentPlan(tuple(starts), tuple(stops), tuple(linked))


_M = TypeVar('_M', bound=Measurement)


def _slice_measurement(m: _M, sel: np.ndarray, t0: float) -> _M:
    """The samples ``sel`` of a measurement (its ``per_sample`` fields), times from ``t0``."""
    cut = {name: getattr(m, name)[sel] for name in m.per_sample}
    cut['t'] = m.t[sel] - t0
    return replace(m, **cut)


@dataclass
class ImuNoise:
    """The IMU noise the continuity defects and the bias walk are weighted with, shared by all segments:
    white-noise PSDs (density^2) and bias random walks (unit/sqrt(s)); ``estimate_gyro`` /
    ``estimate_accel``: the PSD follows the fit (``core.noise_estimation``) instead of the config.
    ``version`` counts the updates (each segment refactors its defect weight when it changes)."""

    gyro_psd: float
    accel_psd: float
    gyro_walk: float
    accel_walk: float
    estimate_gyro: bool = False
    estimate_accel: bool = False
    version: int = 0
    # The samples' own white-noise PSDs (an upper bound: vibration adds to them) and the standard errors
    # of the PSDs the defects gave (inf: not estimated from them).
    gyro_psd_samples: float = 0.0
    accel_psd_samples: float = 0.0
    gyro_psd_se: float = float('inf')
    accel_psd_se: float = float('inf')
    gyro_psd_fitted: float = 0.0  # the defects' own estimate, before the samples' bound
    accel_psd_fitted: float = 0.0

    @classmethod
    def from_options(cls, imu: ImuOptions, estimate_gyro: bool = False,
                     estimate_accel: bool = False) -> ImuNoise:
        return cls(imu.gyro_noise_density ** 2, imu.accel_noise_density ** 2, imu.gyro_bias_random_walk,
                   imu.accel_bias_random_walk, estimate_gyro, estimate_accel)

    @property
    def active(self) -> bool:
        return self.estimate_gyro or self.estimate_accel

    def imu_options(self, imu: ImuOptions) -> ImuOptions:
        """``options.ImuOptions`` with these noise levels."""
        return replace(imu, gyro_noise_density=float(np.sqrt(self.gyro_psd)),
                       accel_noise_density=float(np.sqrt(self.accel_psd)),
                       gyro_bias_random_walk=self.gyro_walk, accel_bias_random_walk=self.accel_walk)


@dataclass
class Segment:
    """One segment's own problem (its data, times from its first sample) and where its coordinates go."""

    problem: Problem
    start: int
    stop: int
    linked: bool
    cols: np.ndarray  # (n_full,) index in the stacked coordinate vector, -1 where held fixed
    noise: ImuNoise | None = None
    # Covariances over (phi, v, p) of the IMU noise integrated over the previous segment, per unit gyro and
    # accelerometer PSD (fixed at the first trajectory, so the cost stays one function of the parameters)
    # and the Cholesky factor of the defect covariance at the noise's ``factor_version``.
    unit_gyro: np.ndarray | None = None
    unit_accel: np.ndarray | None = None
    defect_factor: np.ndarray | None = None
    factor_version: int = -1

    def factor(self) -> np.ndarray:
        assert self.noise is not None and self.unit_gyro is not None and self.unit_accel is not None
        cov = self.noise.gyro_psd * self.unit_gyro + self.noise.accel_psd * self.unit_accel
        if self.factor_version != self.noise.version or self.defect_factor is None:
            self.defect_factor = np.linalg.cholesky(cov + 1e-9 * np.trace(cov) * np.eye(9))
            self.factor_version = self.noise.version
        return self.defect_factor


def build_segments(problem: Problem, plan: SegmentPlan, shared_bias: bool,
              noise: ImuNoise | None = None) -> tuple[list[Segment], int]:
    """The per-segment problems and the stacked coordinate numbering.

    Coordinates: first the free coordinates of the problem's own layout (segment 0's initial conditions,
    the biases, every source parameter), then per later segment its 9 initial-condition coordinates and,
    for random-walk biases, its own free bias coordinates.
    """
    layout = problem.layout
    noise = noise or ImuNoise.from_options(problem.options.imu)
    base_free = {int(i): c for c, i in enumerate(layout.free)}
    n = layout.free.size
    out = []
    t = problem.t
    for s in range(plan.count):
        a, b = plan.start[s], plan.stop[s]
        last = s == plan.count - 1 or plan.start[s + 1] != b
        t_lo, t_hi = t[a], t[b]
        ms = []
        for m in problem.measurements:
            sel = (m.t >= t_lo) & ((m.t <= t_hi) if last else (m.t < t_hi))
            cut = _slice_measurement(m, sel, t_lo)
            if getattr(m, 'delay', False):  # a shifted sample must stay inside its own segment
                near = ((cut.t < DELAY_GUARD) & (s > 0)) | ((cut.t > t_hi - t_lo - DELAY_GUARD) & (not last))
                cut = replace(cut, weight=np.where(near[:, None], 0.0, cut.weight))
            ms.append(cut)
        air = None
        if problem.air_data is not None:
            sel = (problem.air_data.t >= t_lo) & (problem.air_data.t <= t_hi)
            air = _slice_measurement(problem.air_data, sel, t_lo)
        cols = np.full(layout.n_full, -1)
        for i, c in base_free.items():
            cols[i] = c
        if s > 0:
            fixed = {sp_.name for sp_ in layout.specs if sp_.name not in layout.free_names}
            fixed -= set(IC_NAMES)
            opts = replace(problem.options, prior={}, initial_guess={})
            seg_layout = ParameterLayout(layout.blocks, fixed)
            cols[IC] = np.arange(n, n + N_IC)
            n += N_IC
            if not shared_bias:
                for i in range(BIAS.start, BIAS.stop):
                    if i in base_free:
                        cols[i] = n
                        n += 1
        else:
            opts, seg_layout = problem.options, layout
        seg_problem = Problem(t=t[a:b + 1] - t_lo, t_origin=problem.t_origin + t_lo,
                              gyro=problem.gyro[a:b + 1], accel=problem.accel[a:b + 1], measurements=ms,
                              air_data=air, layout=seg_layout, options=opts, t_shift=problem.t_shift + t_lo)
        out.append(Segment(seg_problem, a, b, plan.linked[s], cols, noise))
    return out, n


@dataclass
class Stacked:
    """The whole problem evaluated: cost pieces, the sparse normal matrix and the gradient."""

    values: list[ParameterValues]
    evaluations: list[Evaluation]
    r_extra: np.ndarray  # whitened defect and bias random-walk residuals
    normal: sp.csc_matrix | None
    gradient: np.ndarray | None
    normal_without_defects: sp.csc_matrix | None = None
    defects: dict = field(default_factory=dict)  # s -> (d r / d x_end (9, 9), J (9, k), cols (k,))
    # per segment (its covariance grid, d(states)/d(its free coordinates) there): kept for the error bars
    grid_sensitivities: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    defect_residuals: list[np.ndarray] = field(default_factory=list)  # whitened (9,) per link, in order

    @property
    def cost(self) -> float:
        own = sum(float(ev.r @ ev.r) for ev in self.evaluations)
        return 0.5 * (own + float(self.r_extra @ self.r_extra))


