"""The hold-out check of the fit-quality gate: fixes withheld in windows, the fit repeated without them,
and its predictions there judged against the error bars it reports.

The residual tests of ``fit_quality`` see only where the fixes are; the error bars a user leans on are
those between fixes (a GNSS outage, the time between two pose updates). A fit whose IMU model does not
hold there (biases that drift faster than the model lets them, noise densities fitted to too few
continuity defects) passes them and still reports error bars that are several times too small in the
gaps. This check measures that directly, the way ``benchmarks/real_holdout.py`` does: the position
fixes in ``WINDOWS`` windows spread over the fixes are withheld, the estimate is refitted from the first
one without them, and each withheld fix is compared with the refit's prediction, in units of its
predicted standard deviation (state covariance plus the fix's own sigma).

The statistic: per window and axis, the mean square of those z-scores; their sum against chi-square
with one degree of freedom per window and axis. Within a window the errors are a drift, close to fully
correlated; where they are not, each mean square scatters less than chi-square(1) and the test is
conservative on both sides, so that it adds no false alarms to the gate's budget.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np
from scipy import special

from .fit_quality import Test
from .kinematics import Trajectory
from .measurements import Measurement
from .problem import Problem
from .remedies import WALK_FIX
from .solution import Solution

__all__ = ['POSITION_KINDS', 'WINDOWS', 'Fit', 'HoldoutResult', 'holdout_test', 'holdout_windows',
           'prediction_scores', 'withheld_problem']

#: Measurement kinds whose fixes are withheld: where the vehicle is.
POSITION_KINDS = ('position', 'source_position')
#: Windows withheld, and each one's length as a share of the record (within the bounds below, s).
WINDOWS = 5
WINDOW_SHARE = 0.08
MIN_WINDOW = 5.0
MAX_WINDOW = 20.0
#: Fewest fixes with a weight for the check to run (fewer: their gaps are the whole flight).
MIN_FIXES = 20


class Fit(Protocol):
    """What the check reads of a refit (a ``results.Estimate``, which imports this module)."""

    solution: Solution
    trajectory: Trajectory

    def state_covariance(self) -> np.ndarray: ...


@dataclass(frozen=True)
class HoldoutResult:
    """What the check found: windows (s from the window start), the rms of the z-scores horizontally
    and vertically (1: honest error bars), the statistic per degree of freedom, its degrees of freedom,
    the p-values of error bars too small (``p_high``) and too large (``p_low``), and the rms of the
    withheld fixes' prediction errors (m, 3-D, the fixes' own noise included: what the estimate predicts
    between fixes, for comparing estimates of one record)."""

    windows: tuple[tuple[float, float], ...]
    coverage_h: float
    coverage_v: float
    statistic: float
    dof: int
    p_high: float
    p_low: float
    error_rms: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        return {'windows': [list(w) for w in self.windows], 'coverage_h': self.coverage_h,
                'coverage_v': self.coverage_v, 'statistic': self.statistic, 'dof': self.dof,
                'p_high': self.p_high, 'p_low': self.p_low, 'error_rms': self.error_rms}


def _fixes(m: Measurement) -> bool:
    return m.kind in POSITION_KINDS and bool(np.any(m.weight > 0))


def holdout_windows(problem: Problem) -> tuple[tuple[float, float], ...]:
    """``WINDOWS`` windows (s from the window start) centred on quantiles of the fix times, so that each
    holds fixes even where the record already has gaps; () when there are too few fixes to withhold."""
    times = [m.t[np.any(m.weight > 0, axis=1)] for m in problem.measurements if _fixes(m)]
    if not times:
        return ()
    t = np.sort(np.concatenate(times))
    if t.size < MIN_FIXES:
        return ()
    width = float(np.clip(WINDOW_SHARE * (problem.t[-1] - problem.t[0]), MIN_WINDOW, MAX_WINDOW))
    centres = np.quantile(t, (np.arange(WINDOWS) + 1.0) / (WINDOWS + 1.0))
    return tuple((float(c - width / 2), float(c + width / 2)) for c in centres)


def _inside(t: np.ndarray, windows: tuple[tuple[float, float], ...]) -> np.ndarray:
    return np.any([(t >= a) & (t < b) for a, b in windows], axis=0)


def withheld_problem(problem: Problem, windows: tuple[tuple[float, float], ...]) -> Problem:
    """The problem with the position fixes inside ``windows`` weighted 0 (kept as samples, so that the
    refit's residuals there are its prediction errors)."""
    measurements = [replace(m, weight=m.weight * ~_inside(m.t, windows)[:, None]) if _fixes(m) else m
                    for m in problem.measurements]
    return replace(problem, measurements=measurements)


def prediction_scores(problem: Problem, refit: Fit, windows: tuple[tuple[float, float], ...]
                      ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per position measurement: (times (Q,) s, z-scores (Q, 3), NaN where the fix had no weight, the
    residuals (Q, 3) m) of the withheld fixes: the z-score is the refit's residual over the square root of
    its position variance there plus the fix's own. ``refit``: the ``results.Estimate`` of
    ``withheld_problem(problem, windows)``."""
    sol = refit.solution
    times = sol.sample_times or [m.t for m in problem.measurements]
    P = refit.state_covariance()  # (N, 9, 9) over (phi, v, p) NED at the IMU samples
    t_grid = refit.trajectory.t
    out = []
    for j, m in enumerate(problem.measurements):
        if not _fixes(m):
            continue
        t = np.asarray(times[j])
        held = _inside(t, windows)
        if not held.any():
            continue
        rows = np.clip(np.searchsorted(m.t, t[held]), 0, m.t.size - 1)  # the same samples in the full one
        weight = m.weight[rows]
        variance = np.column_stack([np.interp(t[held], t_grid, P[:, 6 + a, 6 + a]) for a in range(3)])
        sigma2 = np.where(weight > 0, 1.0 / np.where(weight > 0, weight, 1.0), np.nan)
        r = sol.evaluation.terms[j].r[held]  # NED: the 3-D error is the same in any axes
        z = r / np.sqrt(np.maximum(variance, 0.0) + sigma2)
        out.append((t[held], z, np.where(weight > 0, r, np.nan)))
    return out


def _judge(scores: list[tuple[np.ndarray, np.ndarray, np.ndarray]], windows: tuple[tuple[float, float], ...]
           ) -> HoldoutResult | None:
    total, dof = 0.0, 0
    horizontal, vertical, errors = [], [], []
    for t, z, r in scores:
        errors.append(np.sum(r * r, axis=1)[np.all(np.isfinite(r), axis=1)])
        for a, b in windows:
            rows = (t >= a) & (t < b)
            for axis in range(3):
                v = z[rows, axis]
                v = v[np.isfinite(v)]
                if v.size:
                    total += float(np.mean(v * v))
                    dof += 1
        finite = np.isfinite(z)
        horizontal.append(z[:, :2][finite[:, :2]])
        vertical.append(z[:, 2][finite[:, 2]])
    if dof == 0:
        return None
    h, v, e = np.concatenate(horizontal), np.concatenate(vertical), np.concatenate(errors)
    return HoldoutResult(windows, float(np.sqrt(np.mean(h * h))) if h.size else math.nan,
                         float(np.sqrt(np.mean(v * v))) if v.size else math.nan, total / dof, dof,
                         float(special.chdtrc(dof, total)), float(special.chdtr(dof, total)),
                         float(np.sqrt(np.mean(e))) if e.size else math.nan)


def holdout_test(problem: Problem, refit: Callable[[Problem], Fit | None]
                 ) -> tuple[Test, HoldoutResult] | None:
    """The check as a test of the gate (and its figures), or None where it cannot run (too few fixes,
    or the refit without them fails). ``refit(problem)`` fits a problem the way the estimate was fitted
    and returns its ``results.Estimate``."""
    windows = holdout_windows(problem)
    if not windows:
        return None
    estimate = refit(withheld_problem(problem, windows))
    if estimate is None:
        return None
    result = _judge(prediction_scores(problem, estimate, windows), windows)
    if result is None:
        return None
    where = (f'{len(windows)} windows of {windows[0][1] - windows[0][0]:.3g} s (coverage horizontal '
             f'{result.coverage_h:.2f}, vertical {result.coverage_v:.2f})')
    rms = math.sqrt(result.statistic)
    if result.p_high <= result.p_low:
        return Test('holdout', 'holdout.position', rms, result.p_high,
                    f'with the fixes withheld in {where} the positions predicted there are off by {rms:.3g} '
                    'times the error bars the estimate reports',
                    'the IMU model does not hold between fixes: shorter segments (segments.length), '
                    'random-walk biases (segments.bias_model: random_walk) with larger densities, or the '
                    "IMU's noise densities from its datasheet (imu.*_noise_density)", drift=True,
                    fix=dict(WALK_FIX)), result
    return Test('holdout', 'holdout.position', rms, result.p_low,
                f'with the fixes withheld in {where} the positions predicted there are off by only '
                f'{rms:.3g} of the error bars the estimate reports',
                'pessimistic error bars between fixes: the IMU noise densities (imu.*_noise_density) or '
                'the random-walk densities are too large'), result
