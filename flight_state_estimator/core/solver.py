"""The one iteration driver of every estimate: the paper's Eq. 17 with prior information, damped when needed.

    gamma_new = gamma_old + [Q + sum A^T W A + lambda D]^-1 [Q (gamma_0 - gamma_old) + sum A^T W eps]

One trajectory (``estimator``: a dense normal matrix) and multiple shooting (``segments``: a sparse one,
block-banded in the segments' initial conditions) differ only in how they evaluate, solve and step; both
implement ``Linearized`` and hand it to ``iterate``, so they share one set of rules:

- The paper's step (lambda = 0) first. When it does not lower the cost it is shortened along its
  direction (1/2, 1/4, 1/8: far from the solution the full step overshoots along curved valleys, e.g.
  heading against yaw-gyro bias), then damped (Levenberg-Marquardt, D = diag of the normal matrix,
  Nielsen's update of lambda), so a poor first guess converges while a good one converges like the paper.
- Where the paper's steps creep (each lowers the cost by under 1 %: large residuals on a curved problem,
  where J^T W J misstates the curvature of the weakest directions and the convergence is only linear),
  a step in the plane of it and the previous one, at the minimum of the curvatures both measured, is
  tried and kept if lower (``_accelerated``).
- Converged: the largest step is below ``solver.step_tolerance`` of its standard error, or the relative
  cost decrease is below ``solver.cost_tolerance``, or no step lowers the cost any more. The standard
  error here is 1 / sqrt(N_ii), the error the coordinate would have if all others were known: never
  larger than the true standard error, so the rule is conservative, and free for a sparse N.
- Weights that follow the residuals (``core.weighting``: robust, estimated noise): the configured weights
  until the fit converges, then recomputed after every step (damping reset) until both the step and the
  weights have converged (``solver.weight_tolerance``).
- Diverged: no damped step lowers the cost, or an accepted step gives non-finite influence functions; the
  last good point is returned. Not converged: ``solver.max_iterations`` reached.

The status is one of ``STATUSES``; ``poor_fit`` is given later, by the fit-quality gate
(``core.fit_quality``), to a converged estimate whose residuals do not fit the noise it assumed.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator, Mapping
from contextvars import ContextVar
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from .options import SolverOptions

__all__ = ['CONVERGED', 'CREEPING_FALL', 'DIVERGED', 'Ended', 'NOT_CONVERGED', 'POOR_FIT', 'PROGRESS_RECORD',
           'STATUSES', 'IterationReport', 'Linearized', 'Point', 'Outcome', 'iterate', 'recent_fall',
           'relaxed_damping', 'status_of']

log = logging.getLogger('flight_state_estimator')

CONVERGED, NOT_CONVERGED, DIVERGED, POOR_FIT = 'converged', 'not_converged', 'diverged', 'poor_fit'
#: Every status an estimate can end with (JSON, /fse/parameters, the report, the output bag).
STATUSES = (CONVERGED, NOT_CONVERGED, DIVERGED, POOR_FIT)

#: LogRecord attribute marking a progress line (per iteration): a front end that shows the same
#: progress as a bar may leave these records out (``flight_state_estimator.progress``).
PROGRESS_RECORD = 'fse_progress'
#: Whether the iterations are a check's refit (``core.holdout``), logged at debug level, not progress.
_CHECKING: ContextVar[bool] = ContextVar('fse_checking', default=False)


@contextlib.contextmanager
def checking() -> Iterator[None]:
    """Within it, the iterations of a refit made to check an estimate are not progress lines."""
    token = _CHECKING.set(True)
    try:
        yield
    finally:
        _CHECKING.reset(token)


def say(message: str, *args: object) -> None:
    """An info line of the estimate, or a debug line within ``checking``."""
    (log.debug if _CHECKING.get() else log.info)(message, *args)

_DAMPING_LIMIT = 1e10  # damping beyond this: no step lowers the cost, the iteration diverged
_SHORTENED = (1.0, 0.5, 0.25, 0.125)
_LONGEST = 8.0  # the longest accelerated step, in full Gauss-Newton steps (and previous steps)
_LINE_TRIALS = 3  # evaluations along an accelerated step at most
#: Undamped steps that lower the cost by less than this fraction of it are accelerated: where the
#: iteration creeps, not far from the solution, where the quadratic models mean little.
_CREEPING = 0.01


@dataclass
class IterationReport:
    """Progress of one iteration: cost = 1/2 sum eps^T W eps (+ prior and defect terms)."""

    iteration: int
    cost: float
    max_step_sigma: float  # largest |step| / standard error over the coordinates
    largest_step: str  # the coordinate that moved most (in standard errors)
    damping: float
    weight_change: float = 0.0  # largest change of a weight after the step (solver.robust / noise)


@dataclass
class Point:
    """The problem evaluated at one parameter point. normal (J^T J) and gradient (J^T r) are None
    until the point is linearised; ``state`` is the adapter's own evaluation."""

    values: Any
    cost: float
    state: Any
    normal: Any = None
    gradient: np.ndarray | None = None

    @property
    def linearized(self) -> bool:
        return self.gradient is not None


class Linearized(Protocol):
    """What ``iterate`` needs of a least-squares problem (one trajectory or multiple shooting)."""

    #: Whether a trial point is evaluated with its influence functions: worth it where a step is nearly
    #: always taken and a second pass would cost as much (multiple shooting over long records).
    trial_with_jacobian: bool

    def evaluate(self, values: Any, jacobian: bool, weights: Any) -> Point: ...

    def finite(self, point: Point) -> bool: ...

    def solve(self, point: Point, damping: float) -> np.ndarray: ...

    def stepped(self, values: Any, step: np.ndarray) -> Any: ...

    def coordinate_name(self, index: int) -> str: ...

    def reweighted(self, point: Point, weights: Any) -> tuple[float, Any, Point]:
        """(largest relative weight change, the weights to use from now on, the point under them) after
        recomputing the weights that follow the residuals; (0, weights, point) when none does."""
        ...


class Ended:
    """How an iteration ended, for whatever carries its ``status`` (``Outcome``, ``solution.Solution``)."""

    status: str

    @property
    def converged(self) -> bool:
        return self.status == CONVERGED

    @property
    def diverged(self) -> bool:
        """Stopped at the last good estimate: no step could be taken from it."""
        return self.status == DIVERGED


@dataclass
class Outcome(Ended):
    """Where the iteration ended: the last (good) point, the status, a one-line message, the history and
    the weights in use (None: the configured ones)."""

    point: Point
    status: str
    message: str
    history: list[IterationReport] = field(default_factory=list)
    weights: Any = None


def status_of(summary: Mapping[str, Any]) -> str:
    """The status recorded in an estimate's summary; summaries written before there was one have only
    'converged' (and 'diverged')."""
    if 'status' in summary:
        return str(summary['status'])
    if summary.get('diverged'):
        return DIVERGED
    return CONVERGED if summary.get('converged', False) else NOT_CONVERGED


def relaxed_damping(damping: float, actual: float, predicted: float, floor: float) -> float:
    """After an accepted step: relax the damping by how well the linear model predicted the decrease
    (Nielsen), back to the paper's undamped step once it predicts well (below ``floor``: 0)."""
    damping *= max(1.0 / 3.0, 1.0 - (2.0 * actual / predicted - 1.0) ** 3)
    return 0.0 if damping < floor else damping


def _diagonal(normal: Any) -> np.ndarray:
    """The diagonal of a dense or sparse normal matrix."""
    return normal.diagonal() if hasattr(normal, 'diagonal') else np.diag(normal)


def _predicted(point: Point, step: np.ndarray) -> float:
    """The decrease of the cost the linear model predicts for ``step``."""
    return float(-(point.gradient @ step) - 0.5 * step @ (point.normal @ step))


def _trial(problem: Linearized, point: Point, damping: float,
           weights: Any) -> tuple[np.ndarray, Point, float, float]:
    """The (damped) Gauss-Newton step, shortened along its direction while the cost rises.

    Returns (step, candidate, predicted decrease, actual decrease); accepted when both are positive.
    """
    full = problem.solve(point, damping)
    for scale in _SHORTENED:
        step = scale * full
        jacobian = problem.trial_with_jacobian and scale == 1.0
        candidate = problem.evaluate(problem.stepped(point.values, step), jacobian, weights)
        predicted = _predicted(point, step)
        actual = point.cost - candidate.cost if np.isfinite(candidate.cost) else -np.inf
        if actual >= 0.0 and predicted > 0.0:
            break
    return step, candidate, predicted, actual


@dataclass
class _Secant:
    """The last accepted undamped step and the gradient before it: what the true curvature along it
    was (y = g_new - g_old = H p), for ``_accelerated``."""

    step: np.ndarray
    gradient: np.ndarray


def _accelerated(problem: Linearized, point: Point, step: np.ndarray, candidate: Point, predicted: float,
                 actual: float, weights: Any, previous: _Secant | None
                 ) -> tuple[np.ndarray, Point, float, float]:
    """The full Gauss-Newton step, or a better one in the plane of it and the previous step.

    Where the residuals stay large on a curved problem, J^T W J misstates the curvature of the cost along
    its weakest directions (on a real fixed wing 4.4x too large along roll against a lateral accelerometer
    bias): the paper's step then falls short by the same factor every time and the iteration converges
    only linearly (0.77 a step, 40 iterations where 30 are allowed). The true curvature is measured for
    free: along the step by the decrease the full step gave (cost(a) = cost - a d + a^2 k / 2), along the
    previous step by how the gradient changed over it (the secant y = H p). The quadratic model in that
    plane is minimised and its point tried, then (where the cost rose there: a valley wall the model does
    not know) points halfway back; the first lower than the full step's is kept.
    """
    assert point.gradient is not None  # only linearised points are stepped from
    directions = [step] if previous is None else [step, previous.step]
    lengths = _model_lengths(point.gradient, directions, actual, previous)
    if abs(lengths[0] - 1.0) < 0.25 and np.all(np.abs(lengths[1:]) < 0.25):
        return step, candidate, predicted, actual
    better = sum(a * d for a, d in zip(lengths, directions))
    slope = float(-(point.gradient @ better))
    if slope <= 0.0:  # no descent along it
        return step, candidate, predicted, actual
    scale = 1.0
    for _ in range(_LINE_TRIALS):
        trial = problem.evaluate(problem.stepped(point.values, scale * better), problem.trial_with_jacobian,
                                 weights)
        gained = point.cost - trial.cost if np.isfinite(trial.cost) else -np.inf
        if gained > actual:
            rise = slope * scale - gained  # of the parabola through cost(0), its slope and this point
            return scale * better, trial, max(scale * slope - 0.5 * rise, gained), gained
        scale *= 0.5  # a valley wall the model does not know: halfway back
        if scale * np.abs(lengths).max() <= 1.25:
            break
    return step, candidate, predicted, actual


def _model_lengths(gradient: np.ndarray, directions: list[np.ndarray], actual: float,
                   previous: _Secant | None) -> np.ndarray:
    """Where the quadratic model of the cost in the span of ``directions`` (the full step, the previous
    step) is least: its coefficients, each within +-``_LONGEST``."""
    slopes = np.array([-(gradient @ d) for d in directions])
    curvature = np.empty((len(directions),) * 2)
    curvature[0, 0] = 2.0 * (slopes[0] - actual)
    if previous is not None:
        change = gradient - previous.gradient
        curvature[0, 1] = curvature[1, 0] = directions[0] @ change
        curvature[1, 1] = directions[1] @ change
    lengths = np.zeros(len(directions))
    try:
        np.linalg.cholesky(curvature)
        lengths = np.linalg.solve(curvature, slopes)
    except np.linalg.LinAlgError:  # not convex in the plane: along the step alone
        lengths[0] = slopes[0] / curvature[0, 0] if curvature[0, 0] > 0.0 else _LONGEST
    lengths = np.clip(lengths, -_LONGEST, _LONGEST)
    lengths[0] = max(lengths[0], 0.0)
    return lengths


def iterate(problem: Linearized, start: Point, options: SolverOptions,
            progress: Callable[[IterationReport], None] | None = None) -> Outcome:
    """Iterate Eq. 17 from the linearised point ``start`` (configured weights) to one of the statuses
    (module docstring)."""
    point = start
    weights = None  # the configured weights until the fit with them converges
    damping, growth = 0.0, 2.0
    secant: _Secant | None = None  # the last undamped step, for ``_accelerated``
    history: list[IterationReport] = []

    def end(status: str, message: str) -> Outcome:
        return Outcome(point, status, message, history, weights)

    def reweight() -> float:
        nonlocal point, weights, damping, growth, secant
        change, weights, reweighted = problem.reweighted(point, weights)
        if reweighted is not point:  # another cost function: the damping and the secant start again
            point, damping, growth, secant = reweighted, 0.0, 2.0, None
        return change

    for iteration in range(1, options.max_iterations + 1):
        se = 1.0 / np.sqrt(np.maximum(_diagonal(point.normal), 1e-300))
        stalled = False
        while True:
            step, candidate, predicted, actual = _trial(problem, point, damping, weights)
            if actual >= 0.0 and predicted > 0.0:
                if damping == 0.0 and actual < _CREEPING * point.cost:
                    step, candidate, predicted, actual = _accelerated(
                        problem, point, step, candidate, predicted, actual, weights, secant)
                break
            if predicted <= options.cost_tolerance * max(point.cost, 1e-300):
                stalled = True
                break
            damping = max(growth * damping, options.initial_damping)  # Nielsen: towards steepest descent
            growth *= 2.0
            if damping > _DAMPING_LIMIT:
                return end(DIVERGED, f'diverged: no damped step lowers the cost {point.cost:.6g} at '
                                     f'iteration {iteration}; stopped at the last good estimate')
        if stalled:  # converged at these weights
            if reweight() < options.weight_tolerance:
                return end(CONVERGED, f'converged: no step lowers the cost (iteration {iteration})')
            continue
        accepted = candidate if candidate.linearized else problem.evaluate(candidate.values, True, weights)
        if not problem.finite(accepted):
            return end(DIVERGED, f'diverged: the step of iteration {iteration} gives non-finite influence '
                                 f'functions; stopped at the last good estimate (cost {point.cost:.6g})')
        secant = _Secant(step, point.gradient) if damping == 0.0 and point.gradient is not None else None
        old_cost, used_damping, point = point.cost, damping, accepted
        sigma_steps = np.abs(step) / se
        worst = int(np.argmax(sigma_steps))
        report = IterationReport(iteration, point.cost, float(sigma_steps[worst]),
                                 problem.coordinate_name(worst), used_damping)
        history.append(report)
        if _CHECKING.get():
            log.debug('check refit, iteration %d: cost %.6g', iteration, point.cost)
        else:
            log.info('iteration %d: cost %.6g, largest step %.3g sigma (%s), damping %.1e', iteration,
                     point.cost, report.max_step_sigma, report.largest_step, used_damping,
                     extra={PROGRESS_RECORD: 'iteration'})
        if progress is not None:
            progress(report)
        damping, growth = relaxed_damping(damping, actual, predicted, options.initial_damping), 2.0
        relative = (old_cost - point.cost) / max(old_cost, 1e-300)
        converged = report.max_step_sigma < options.step_tolerance or relative < options.cost_tolerance
        if weights is not None or converged:  # reweight after every step once converged at the configured
            report.weight_change = reweight()
            converged = converged and report.weight_change < options.weight_tolerance
        if converged:
            return end(CONVERGED, f'converged after {iteration} iterations')
    return end(NOT_CONVERGED, _not_converged(options.max_iterations, history))


def _not_converged(limit: int, history: list[IterationReport]) -> str:
    """What an iteration that reached ``solver.max_iterations`` says: how far it still moved, and the
    remedy (a real log's fit may creep for 30-45 iterations to its minimum)."""
    text = f'not converged after {limit} iterations (solver.max_iterations); the last estimate is reported'
    if len(history) < 2:
        return text
    last = history[-1]
    fall, span = recent_fall(history)
    remedy = ('raise solver.max_iterations' if fall < CREEPING_FALL else
              'still far from the minimum: check the first guess (initial_guess.*), or raise '
              'solver.max_iterations')
    return (f'{text}: the last step still moved {last.largest_step} by {last.max_step_sigma:.3g} standard '
            f'errors, and the last {span} lowered the cost by {fall:.3g} %; {remedy}')


#: %: an iteration whose last 5 steps lowered the cost by less creeps to its minimum (more iterations get
#: there); one that still falls faster is far from it.
CREEPING_FALL = 10.0


def recent_fall(history: list[IterationReport], steps: int = 5) -> tuple[float, int]:
    """(% the cost fell over the last ``steps`` iterations of ``history``, how many there were)."""
    first = max(len(history) - 1 - steps, 0)
    before, last = history[first], history[-1]
    return 100.0 * (before.cost - last.cost) / max(before.cost, 1e-300), len(history) - 1 - first
