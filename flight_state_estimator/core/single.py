"""Single shooting, the paper's method: one trajectory from one initial condition iterated by Eq. 17
(``solver.iterate``), with the identifiability check, the heading search and the warm start.

Each iteration integrates the kinematic equations from the current parameters, forms the weighted
residuals eps = s' - s - s_b of every measured component at its own time and the influence functions
A = d(s + s_b)/d(gamma), and takes the step

    gamma_new = gamma_old + [Q + sum A^T W A + lambda D]^-1 [Q (gamma_0 - gamma_old) + sum A^T W eps]

The paper's step is lambda = 0. A Levenberg-Marquardt damping lambda D (D the diagonal of the normal
matrix) is added only when a full step would not lower the cost, so a poor first guess still converges
while a good one converges like the paper's method. Stops when a step changes no parameter by more than
``step_tolerance`` of its standard error, or the cost no longer decreases (``cost_tolerance``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from ..errors import EstimationError
from .evaluation import (
    Evaluation,
    delay_column,
    evaluate,
    is_finite,
    leverages,
    reweight,
    reweighting_for,
    with_weights,
)
from .frames import exp_so3
from .linalg import conditioning, damped_solve
from .parameters import ParameterLayout, ParameterValues
from .problem import Problem
from .solution import Solution
from .solver import IterationReport, Point, iterate

__all__ = ['check_identifiable', 'search_heading', 'solve', 'warm_start']

log = logging.getLogger('flight_state_estimator')


def check_identifiable(problem: Problem, info: np.ndarray) -> None:
    """Raise EstimationError naming the free parameters the information matrix cannot determine."""
    names = problem.layout.free_names
    d = np.diag(info)
    if not np.isfinite(info).all():
        raise EstimationError('the information matrix is not finite; check initial_guess.<name> and the '
                              'data for extreme values')
    zero = [names[i] for i in np.flatnonzero(d <= 0.0)]
    if zero:
        raise EstimationError(f'no measurement depends on {", ".join(zero)}: fix them (parameters.fixed) or '
                              'give a prior (prior.<name>: [value, sigma])')
    cond, groups = conditioning(info, names, problem.options.solver.condition_limit)
    if groups:
        raise EstimationError(
            f'parameters cannot be identified from this data (condition number {cond:.1e});'
            f' linearly dependent: {"; ".join(groups)}. Fix one of each group (parameters.fixed) or give a '
            'prior (prior.<name>: [value, sigma]) - e.g. initial position with no position measured')


class _OneTrajectory:
    """One trajectory from one initial condition (the paper's method) for ``solver.iterate``: a dense
    normal matrix J^T J over the free coordinates."""

    trial_with_jacobian = False

    def __init__(self, problem: Problem):
        self.problem = problem
        self.reweighting = reweighting_for(problem)

    def point(self, ev: Evaluation) -> Point:
        if ev.J is None:
            return Point(ev.values, ev.cost, ev)
        return Point(ev.values, ev.cost, ev, ev.J.T @ ev.J, ev.J.T @ ev.r)

    def evaluate(self, values: ParameterValues, jacobian: bool, weights: list[np.ndarray] | None) -> Point:
        return self.point(evaluate(self.problem, values, jacobian, weights))

    def finite(self, point: Point) -> bool:
        return is_finite(point.state)

    def solve(self, point: Point, damping: float) -> np.ndarray:
        assert point.gradient is not None  # solver.iterate solves only at linearised points
        return damped_solve(point.normal, point.gradient, damping)

    def stepped(self, values: ParameterValues, step: np.ndarray) -> ParameterValues:
        return self.problem.layout.stepped(values, step)

    def coordinate_name(self, index: int) -> str:
        return self.problem.layout.free_names[index]

    def reweighted(self, point: Point, weights: list[np.ndarray] | None
                   ) -> tuple[float, list[np.ndarray] | None, Point]:
        if not self.reweighting.active:
            return 0.0, weights, point
        change = reweight(self.reweighting, [term.r for term in point.state.terms])
        weights = self.reweighting.weights()
        return change, weights, self.point(with_weights(point.state, weights))


def solve(problem: Problem, values: ParameterValues,
          progress: Callable[[IterationReport], None] | None = None) -> Solution:
    """Iterate Eq. 17 from ``values`` to convergence (``solver.iterate``: the one driver)."""
    ev = evaluate(problem, values)
    if not is_finite(ev):
        raise EstimationError('the initial guess gives non-finite residuals or influence functions: check '
                              'initial_guess.<name> and the data for extreme values')
    assert ev.J is not None  # evaluated with its Jacobian
    check_identifiable(problem, ev.J.T @ ev.J)
    one = _OneTrajectory(problem)
    outcome = iterate(one, one.point(ev), problem.options.solver, progress)
    message = outcome.message
    if outcome.diverged:
        message += ': improve the initial guess (initial_guess.<name>) or check the sigmas and the data'
    ev = outcome.point.state
    columns = [delay_column(m, ev.traj, problem.layout, ev.values) for m in problem.measurements]
    posterior = np.linalg.pinv(outcome.point.normal)
    return Solution(ev, outcome.status, message, outcome.history,
                    one.reweighting if one.reweighting.active else None,
                    [m.t for m in problem.measurements], columns,
                    leverages=[leverages(term, posterior) for term in ev.terms])


def search_heading(problem: Problem, values: ParameterValues) -> ParameterValues:
    """Where heading is unmeasured and free and the user gave no guess, try headings 30 deg apart
    (keeping the nav-frame initial velocity) and start from the one whose linearised problem fits best
    (the cost left after one Gauss-Newton step): the ground-track guess fails when the flight starts in
    a hover, and the raw cost before any step is dominated by the untouched biases."""
    opts = problem.options
    magnetometer = any(m.kind == 'magnetometer' and m.weight.any() for m in problem.measurements)
    if (opts.pose.attitude_sigma[2] > 0 or 'yaw0' in opts.initial_guess or magnetometer
            or 'yaw0' not in problem.layout.free_names):
        return values  # measured (a magnetometer: the first guess took the heading from it), given or fixed
    v_n = values.R0 @ values.u0
    best, best_cost = values, np.inf
    for turn in np.radians(np.arange(0.0, 360.0, 30.0)):
        cand = values.copy()
        cand.R0 = exp_so3(np.array([0.0, 0.0, turn])) @ values.R0
        cand.u0 = cand.R0.T @ v_n
        ev = evaluate(problem, cand)
        assert ev.J is not None  # evaluated with its Jacobian
        if not (np.isfinite(ev.r).all() and np.isfinite(ev.J).all()):
            continue
        step = np.linalg.lstsq(ev.J, -ev.r, rcond=None)[0]
        cost = 0.5 * float(np.sum((ev.r + ev.J @ step) ** 2))
        if cost < best_cost:
            best, best_cost = cand, cost
    return best


#: Blocks held at their initial guess for a first, short solve (``warm_start``).
_CALIBRATION_BLOCKS = ('accel_scale', 'gyro_scale', 'accel_misalignment', 'gyro_misalignment',
                       'air_data_scale')
_WARM_START_ITERATIONS = 10


def warm_start(problem: Problem, values: ParameterValues,
                progress: Callable[[IterationReport], None] | None) -> ParameterValues:
    """With scale factors or cross-coupling free, first solve for the rest with them held: from a poor
    start the full Gauss-Newton step lets these weakly determined terms absorb the initial errors of
    attitude and heading and walk off (measured on the calibration flight with 6 gyro cross-coupling
    terms: no convergence in 30 iterations from the data-derived guess, 9 iterations after this)."""
    layout = problem.layout
    held = {s.name for s in layout.free_specs if s.block in _CALIBRATION_BLOCKS}
    if not held:
        return values
    fixed = {s.name for s in layout.specs} - set(layout.free_names) | held
    reduced = ParameterLayout(layout.blocks, fixed)
    short = replace(problem.options.solver, max_iterations=_WARM_START_ITERATIONS)
    opts = replace(problem.options, solver=short)
    try:
        first = solve(replace(problem, layout=reduced, options=opts), values, progress)
    except EstimationError:
        return values  # the reduced problem is not identifiable on its own: start from the guess
    log.info('warm start with %s held: %s', ', '.join(sorted(held)), first.message)
    return first.evaluation.values


