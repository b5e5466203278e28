"""The hold-out check: windows that hold fixes, withholding that keeps the samples, the statistic on
z-scores of known scale, and on a simulated flight honest error bars passing and optimistic ones failing."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from flight_state_estimator.core import estimator
from flight_state_estimator.core.holdout import (
    WINDOWS,
    _judge,
    holdout_test,
    holdout_windows,
    withheld_problem,
)
from flight_state_estimator.core.problem import build_problem
from flight_state_estimator.params import load_settings
from flight_state_estimator.sim.flight import simulate


@functools.lru_cache(maxsize=None)
def _flight():
    return simulate('gnss_ahrs', 3, duration=40.0)


def _problem(*sets: str):
    return build_problem(_flight().record, load_settings('gnss_ahrs', list(sets)).estimator)


def _positions(problem):
    return [m for m in problem.measurements if m.kind == 'position']


def test_windows_hold_fixes_and_withholding_keeps_the_samples():
    problem = _problem()
    windows = holdout_windows(problem)
    assert len(windows) == WINDOWS
    (full,), (held,) = _positions(problem), _positions(withheld_problem(problem, windows))
    assert held.t.size == full.t.size  # withheld by weight: the refit still predicts them
    inside = np.any([(full.t >= a) & (full.t < b) for a, b in windows], axis=0)
    for a, b in windows:
        assert np.any((full.t >= a) & (full.t < b))
    assert not held.weight[inside].any()
    np.testing.assert_array_equal(held.weight[~inside], full.weight[~inside])
    others = [m for m in problem.measurements if m.kind != 'position']
    assert all(a is b for a, b in zip(others, [m for m in withheld_problem(problem, windows).measurements
                                               if m.kind != 'position']))


def test_no_windows_without_fixes():
    problem = _problem('pose.position_sigma=[0.0,0.0,0.0]')
    assert holdout_windows(problem) == ()


def _scores(scale: float, rng: np.random.Generator, windows):
    """z-scores that drift within each window (one draw per window and axis), times ``scale``."""
    t, z = [], []
    for a, b in windows:
        tw = np.linspace(a, b, 50, endpoint=False)
        t.append(tw)
        z.append(np.tile(rng.normal(size=3) * scale, (tw.size, 1)) + 0.1 * rng.normal(size=(tw.size, 3)))
    return [(np.concatenate(t), np.concatenate(z), 2.0 * np.concatenate(z))]  # errors of a 2-m sigma


@pytest.mark.parametrize('scale, side', [(1.0, None), (3.0, 'high'), (0.15, 'low')])
def test_the_statistic_judges_the_scale_of_the_z_scores(scale, side):
    windows = tuple((10.0 * k, 10.0 * k + 5.0) for k in range(8))
    result = _judge(_scores(scale, np.random.default_rng(7), windows), windows)
    assert result.dof == 24
    assert result.coverage_h == pytest.approx(scale, rel=0.5)
    assert result.error_rms == pytest.approx(2.0 * np.sqrt(3.0) * scale, rel=0.5)
    small = {'high': result.p_high, 'low': result.p_low}
    if side is None:
        assert min(small.values()) > 1e-3
    else:
        assert small[side] < 1e-4


def _check(record, options):
    est = estimator.estimate(record, options)

    def refit(p):
        return estimator._estimate_at(p, options.segments.length, estimator.first_imu_noise(p),
                                      estimator._good(est), None)

    return holdout_test(est.problem, refit)


def test_honest_error_bars_pass_and_optimistic_ones_fail_on_a_simulated_flight():
    options = load_settings('gnss_ahrs').estimator
    record = _flight().record
    test, result = _check(record, options)
    assert test.p_value > 1e-3, test.cause
    assert 0.6 < result.coverage_h < 1.6
    # An accelerometer error the model lacks (2 m/s^2 turning with an 8-s period): between the fixes the
    # trajectory wanders by metres more than its error bars say.
    imu = record.imu
    t = imu.t - imu.t[0]
    error = 2.0 * np.column_stack([np.sin(2 * np.pi * t / 8.0), np.cos(2 * np.pi * t / 8.0), 0.0 * t])
    imu = dataclasses.replace(imu, linear_acceleration=imu.linear_acceleration + error)
    wrong = dataclasses.replace(record, imu=imu)
    test, result = _check(wrong, options)
    assert test.p_value < 1e-6 and test.drift and 'error bars' in test.cause, test.cause
    assert result.coverage_h > 2.0


@pytest.mark.parametrize('mode, duration, wanted', [('auto', 40.0, True), ('auto', 3600.0, False),
                                                    ('on', 3600.0, True), ('off', 40.0, False)])
def test_solver_holdout_check_auto_runs_it_on_records_up_to_30_minutes(mode, duration, wanted):
    problem = _problem(f'solver.holdout_check={mode}')
    long_or_short = dataclasses.replace(problem, t=np.linspace(0.0, duration, 11))
    assert estimator._holdout_wanted(long_or_short) is wanted


class _Fit:
    """What the coarse-to-fine driver reads of an estimate: converged, passed by the gate, the IMU
    noise's origin, and the hold-out prediction error (m) its check will find."""

    def __init__(self, length, error, noise_from='continuity defects', passed=True):
        from types import SimpleNamespace

        self.length, self.error, self.holdout = length, error, None
        noise = {'gyro_noise_from': noise_from, 'accel_noise_from': 'config'}
        self.solution = SimpleNamespace(converged=True, status='converged', message='converged',
                                        imu_noise=noise)
        self.message = 'converged'
        self._quality = SimpleNamespace(passed=passed, drift=False, message=lambda: 'fit quality: passed')

    def fit_quality(self):
        return self._quality

    def identifiability(self):
        return {'weak_parameters': [], 'dependent_parameters': [], 'condition_number': 1.0}

    def high_correlations(self):
        return []


@pytest.mark.parametrize('noise_from, errors, chosen, tried', [
    ('continuity defects', {0.0: 4.7, 20.0: 3.7, 10.0: 3.6, 5.0: 1.0}, 20.0, [0.0, 20.0, 10.0]),  # not 10 %
    ('continuity defects', {0.0: 4.7, 20.0: 3.7, 10.0: 3.0, 5.0: 2.0}, 5.0, [0.0, 20.0, 10.0, 5.0]),
    ('continuity defects', {0.0: 2.0, 20.0: 2.1, 10.0: 1.0, 5.0: 1.0}, 0.0, [0.0, 20.0]),
    ('config', {0.0: 4.7, 20.0: 1.0, 10.0: 1.0, 5.0: 1.0}, 0.0, [0.0]),  # the gate tests configured noise
])
def test_noise_from_the_defects_lets_shorter_segments_win_by_their_predictions_between_fixes(
        monkeypatch, noise_from, errors, chosen, tried):
    """A fit whose IMU noise came from its own defects passes the gate at any segment length (the
    defects cannot test the noise fitted to them); the hold-out prediction error chooses the length."""
    from types import SimpleNamespace

    from flight_state_estimator.core.holdout import HoldoutResult

    fits = {length: _Fit(length, error, noise_from) for length, error in errors.items()}
    estimated = []

    def estimate_at(problem, length, noise, previous, progress):
        estimated.append(length)
        return fits[length]

    def check(problem, result, length, noise):
        result.holdout = (None, HoldoutResult((), 1.0, 1.0, 1.0, 3, 0.5, 0.5, result.error))

    problem = SimpleNamespace(options=SimpleNamespace(solver=SimpleNamespace(holdout_check='on')),
                              t=np.array([0.0, 60.0]))
    monkeypatch.setattr(estimator, 'build_problem', lambda record, options: problem)
    monkeypatch.setattr(estimator, 'first_imu_noise', lambda p: None)
    monkeypatch.setattr(estimator, '_segment_lengths', lambda p: list(errors))
    monkeypatch.setattr(estimator, '_estimate_at', estimate_at)
    monkeypatch.setattr(estimator, '_confirm_attitude_model', lambda *a: None)
    monkeypatch.setattr(estimator, '_check_between_fixes', check)
    problem.layout = SimpleNamespace(free=np.zeros(1), free_names=['x0'])
    problem.imu_rate = 100.0
    result = estimator.estimate(None, None)
    assert result.length == chosen and estimated == tried
