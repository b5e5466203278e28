"""The one iteration driver (core/solver.py) on a toy least-squares problem, and the rules it gives both
the one-trajectory and the multiple-shooting estimates."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flight_state_estimator.core import estimator, segments, single
from flight_state_estimator.core.options import SolverOptions
from flight_state_estimator.core.problem import build_problem, initial_values
from flight_state_estimator.core.segments import shooting
from flight_state_estimator.core.solver import CONVERGED, DIVERGED, NOT_CONVERGED, Point, iterate
from flight_state_estimator.sim.flight import simulate


class Exponential:
    """y = a exp(b t) + noise: a curved valley from a poor start."""

    trial_with_jacobian = False

    def __init__(self, poison_after: int | None = None):
        rng = np.random.default_rng(0)
        self.t = np.linspace(0.0, 2.0, 50)
        self.y = 2.0 * np.exp(-1.3 * self.t) + rng.normal(0.0, 0.01, self.t.size)
        self.full = 0
        self.poison_after = poison_after

    def evaluate(self, values, jacobian, weights):
        a, b = values
        r = (a * np.exp(b * self.t) - self.y) / 0.01
        if not jacobian:
            return Point(values, 0.5 * float(r @ r), r)
        self.full += 1
        J = np.column_stack([np.exp(b * self.t), a * self.t * np.exp(b * self.t)]) / 0.01
        if self.poison_after is not None and self.full > self.poison_after:
            J = np.full_like(J, np.nan)
        return Point(values, 0.5 * float(r @ r), (r, J), J.T @ J, J.T @ r)

    def finite(self, point):
        return bool(np.isfinite(point.state[1]).all())

    def solve(self, point, damping):
        N = point.normal
        return np.linalg.solve(N + damping * np.diag(np.diag(N)), -point.gradient)

    def stepped(self, values, step):
        return values + step

    def coordinate_name(self, index):
        return 'ab'[index]

    def reweighted(self, point, weights):
        return 0.0, weights, point


class LargeResidual(Exponential):
    """Dennis & Schnabel's r(x) = (x + 1, l x^2 + x - 1): minimal at x = 0 with residuals (1, -1) left,
    where J^T J = 2 overstates the true curvature 2 - 2 l, so the paper's step falls short by the factor
    1 - l every time: Gauss-Newton converges only linearly, at the rate l."""

    def __init__(self, curvature_gap: float):
        self.l = curvature_gap
        self.full = 0
        self.poison_after = None

    def evaluate(self, values, jacobian, weights):
        x = float(values[0])
        r = np.array([x + 1.0, self.l * x * x + x - 1.0])
        if not jacobian:
            return Point(values, 0.5 * float(r @ r), r)
        self.full += 1
        J = np.array([[1.0], [2.0 * self.l * x + 1.0]])
        return Point(values, 0.5 * float(r @ r), (r, J), J.T @ J, J.T @ r)

    def coordinate_name(self, index):
        return 'x'


def test_a_step_that_falls_short_is_lengthened_to_the_minimum_along_it():
    """At l = 0.9 the paper's iteration stops at the cost tolerance after 56 steps, still 2e-4 off; the
    step measured against the true curvature along it (its own decrease) takes 8."""
    problem = LargeResidual(0.9)
    out = iterate(problem, problem.evaluate(np.array([0.5]), True, None), SolverOptions(max_iterations=30))
    assert out.status == CONVERGED and len(out.history) <= 12
    assert out.point.values[0] == pytest.approx(0.0, abs=1e-4)


def test_the_driver_converges_from_a_poor_start():
    problem = Exponential()
    start = problem.evaluate(np.array([0.5, 1.0]), True, None)
    out = iterate(problem, start, SolverOptions())
    assert out.status == CONVERGED and out.converged
    assert out.point.values == pytest.approx([2.0, -1.3], abs=0.02)
    assert out.message.startswith('converged')


def test_the_iteration_limit_is_a_status():
    problem = Exponential()
    start = problem.evaluate(np.array([0.5, 1.0]), True, None)
    out = iterate(problem, start, SolverOptions(max_iterations=2))
    assert out.status == NOT_CONVERGED and len(out.history) == 2 and 'solver.max_iterations' in out.message
    # how far it still moved, so that the user can tell a creeping fit from a lost one
    assert f'moved {out.history[-1].largest_step} by' in out.message and 'lowered the cost by' in out.message
    assert out.message.endswith('raise solver.max_iterations') and 'first guess' in out.message  # far off
    creeping = iterate(LargeResidual(0.9), LargeResidual(0.9).evaluate(np.array([0.01]), True, None),
                       SolverOptions(max_iterations=3))
    assert creeping.status == NOT_CONVERGED and 'first guess' not in creeping.message


def test_a_non_finite_step_stops_at_the_last_good_point():
    problem = Exponential(poison_after=2)
    out = iterate(problem, problem.evaluate(np.array([0.5, 1.0]), True, None), SolverOptions())
    assert out.status == DIVERGED and out.diverged and np.isfinite(out.point.state[1]).all()
    assert len(out.history) == 1


def test_the_step_tolerance_is_read_by_both_solvers():
    """A huge step tolerance stops after the first iteration, for one trajectory and for multiple
    shooting alike (multiple shooting never read it before the one driver)."""
    flight = simulate('gnss_ahrs', 0, duration=60.0)
    from flight_state_estimator.params import load_settings

    options = load_settings('gnss_ahrs', ['solver.step_tolerance=1e12']).estimator
    problem = build_problem(flight.record, options)
    one = single.solve(problem, initial_values(problem))
    assert one.converged and len(one.history) == 1
    plan = segments.plan_segments(problem.t, dataclasses.replace(
        options, segments=dataclasses.replace(options.segments, length=20.0)))
    solution, _, _ = segments.solve_segmented(problem, plan)
    assert solution.converged and len(solution.history) == 1


def test_multiple_shooting_reports_a_divergence_as_diverged(monkeypatch):
    """Exit 5 (diverged), as one trajectory does; multiple shooting used to report exit 6."""
    flight = simulate('gnss_ahrs', 0, duration=60.0)
    from flight_state_estimator.params import load_settings

    options = load_settings('gnss_ahrs', ['segments.length=20.0']).estimator
    real = shooting._evaluate
    calls = {'n': 0}

    def poisoned(segs, n, values, jacobian, weights=None):
        st = real(segs, n, values, jacobian, weights)
        calls['n'] += jacobian
        if jacobian and calls['n'] >= 3:
            st.gradient = np.full_like(st.gradient, np.nan)
        return st

    monkeypatch.setattr(shooting, '_evaluate', poisoned)
    est = estimator.estimate(flight.record, options)
    assert est.status == DIVERGED and est.solution.diverged
    from flight_state_estimator.pipeline import EXIT_CODES

    assert EXIT_CODES[est.status] == 5
