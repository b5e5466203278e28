"""Divergence and singular problems: the iteration stops at the last good estimate with a diagnostic
naming the cause and a non-zero exit code, non-finite candidate steps are rejected, and no output ever
holds a NaN."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from flight_state_estimator import bagio, pipeline
from flight_state_estimator import params as config
from flight_state_estimator.core import estimate, estimator, evaluation, single
from flight_state_estimator.core.segments import shooting
from flight_state_estimator.errors import EstimationError
from flight_state_estimator.sim import flight as simulate


@pytest.fixture(scope='module')
def flight():
    return simulate.simulate('xv5_transition', 0, duration=20.0)


@pytest.fixture(scope='module')
def bag(flight, tmp_path_factory):
    path = tmp_path_factory.mktemp('div') / 'in'
    bagio.write_input_bag(path, flight.record)
    return path


def settings(*sets: str, **overrides):
    """The XV-5 config with one fixed segment: what the iteration itself does, without the automatic
    segmenting's retry with shorter segments (``test_a_diverged_trajectory_is_retried_with_segments``)."""
    return config.load_settings('xv5_transition', sets=('segments.length=100', *sets), overrides=overrides)


def all_finite(outputs) -> bool:
    o = outputs.odometry
    arrays = [o.position, o.orientation, o.velocity, o.angular_velocity, o.pose_covariance,
              o.twist_covariance]
    arrays += [[r.value, r.std_error, r.std_error_cramer_rao] for r in outputs.parameters]
    json.dumps(outputs.summary, allow_nan=False, default=str)
    return all(np.isfinite(np.asarray(a, dtype=float)).all() for a in arrays)


@pytest.fixture
def poisoned_step(monkeypatch):
    """From the 3rd full evaluation on (the one after the 2nd accepted step), the influence functions
    come back non-finite, as an overflowing step would give them."""
    real = evaluation.evaluate
    calls = {'full': 0}

    def evaluate(problem, values, jacobian=True, weights=None):
        ev = real(problem, values, jacobian, weights)
        if jacobian:
            calls['full'] += 1
            if calls['full'] >= 3:
                ev = dataclasses.replace(ev, J=np.full_like(ev.J, np.nan))
        return ev

    for module in (single, shooting):  # each binds evaluation.evaluate
        monkeypatch.setattr(module, 'evaluate', evaluate)
    for module in (estimator, shooting):  # each binds single.search_heading
        monkeypatch.setattr(module, 'search_heading', lambda problem, values: values)
    return calls


def test_a_non_finite_step_stops_at_the_last_good_estimate(flight, poisoned_step):
    est = estimate(flight.record, settings().estimator)
    assert not est.converged and est.solution.diverged
    assert est.message.startswith('diverged: the step of iteration 2 gives non-finite influence functions; '
                                  'stopped at the last good estimate')
    assert len(est.solution.history) == 1  # the first step was good and is what is reported
    assert est.solution.evaluation.cost == pytest.approx(est.solution.history[0].cost)
    assert all_finite(est.outputs())


def test_a_diverged_run_writes_the_last_good_estimate_flagged_and_exits_5(bag, poisoned_step, tmp_path):
    out = tmp_path / 'out'
    result = pipeline.run(settings(input_bag=str(bag), output_bag=str(out)))
    assert result.diverged and result.exit_code == 5 == pipeline.EXIT_DIVERGED
    written = bagio.read_output(out)
    assert written.summary['diverged'] is True and written.summary['converged'] is False
    assert all_finite(written)


def test_non_finite_candidates_are_rejected_not_propagated(flight, monkeypatch):
    """Every other trial step evaluates to NaN: the iteration shortens or damps instead and converges
    to the same estimate."""
    reference = estimate(flight.record, settings().estimator).parameter_values()
    real = evaluation.evaluate
    trials = {'n': 0}

    def evaluate(problem, values, jacobian=True, weights=None):
        ev = real(problem, values, jacobian, weights)
        if not jacobian:
            trials['n'] += 1
            if trials['n'] % 2:
                ev = dataclasses.replace(ev, r=np.full_like(ev.r, np.nan))
        return ev

    monkeypatch.setattr(single, 'evaluate', evaluate)
    est = estimate(flight.record, settings().estimator)
    assert est.converged and all_finite(est.outputs())
    se = est.standard_errors()
    for name, value in est.parameter_values().items():
        assert abs(value - reference[name]) <= 0.01 * se[name] + 1e-12, name


def test_an_absurd_initial_guess_is_one_error_line_and_no_output(bag, run_fse, tmp_path):
    out = tmp_path / 'out'
    proc = run_fse(['estimate', bag, '-o', out, '-c', 'xv5_transition',
                    '--set', 'initial_guess.accel_bias_z=1e200'])
    assert proc.returncode == 5, proc.stderr
    assert proc.stderr.splitlines()[-1].startswith('fse: error: the information matrix is not finite; check '
                                                   'initial_guess.<name>')
    assert 'Warning' not in proc.stderr and 'Traceback' not in proc.stderr, proc.stderr
    assert not out.exists()


def test_a_singular_setup_names_the_parameters(bag, run_fse, tmp_path):
    out = tmp_path / 'out'
    proc = run_fse(['estimate', bag, '-o', out, '-c', 'xv5_transition',
                    '--set', 'pose.position_sigma=[0.0,0.0,0.0]'])
    assert proc.returncode == 5, proc.stderr
    (line,) = [x for x in proc.stderr.splitlines() if x.startswith('fse: error: ')]
    assert 'x0' in line and 'parameters.fixed' in line and not out.exists()


def test_one_iteration_is_not_converged_but_finite_exit_6(bag, run_fse, tmp_path):
    out = tmp_path / 'out'
    proc = run_fse(['estimate', bag, '-o', out, '-c', 'xv5_transition', '--set', 'solver.max_iterations=1'])
    assert proc.returncode == 6, proc.stderr
    assert 'fse: warning: not converged: not converged after 1 iterations' in proc.stderr
    assert all_finite(bagio.read_output(out))


def test_absurd_guesses_end_finite_or_in_a_documented_error(flight):
    """Far-off guesses converge, stop unconverged, diverge or are refused; never a NaN."""
    for guess in ({'gyro_bias_x': 1.0}, {'x0': 1e15}, {'vx0': 1e8}, {'yaw0': 3.0, 'gyro_bias_y': 0.5}):
        sets = [f'initial_guess.{k}={v}' for k, v in guess.items()] + ['solver.max_iterations=8']
        try:
            with np.errstate(all='ignore'):
                est = estimate(flight.record, settings(*sets).estimator)
        except EstimationError:
            continue
        outputs = est.outputs()
        pipeline.check_finite_outputs(outputs)
        assert all_finite(outputs), guess


def test_non_finite_outputs_are_refused_naming_the_field(flight):
    outputs = estimate(flight.record, settings().estimator).outputs()
    outputs.odometry.pose_covariance[17, 2, 2] = np.inf
    with pytest.raises(EstimationError, match=r'non-finite values in odometry\.pose_covariance at stamp '
                                              r'1700000004\.170000 s \(sample 17\).*nothing was written'):
        pipeline.check_finite_outputs(outputs)


def test_a_diverged_trajectory_is_retried_with_segments(flight, poisoned_step, monkeypatch, caplog):
    """With automatic segments a diverged one-trajectory fit is not the end: shorter segments, started
    from the data, are tried before giving up (issue 13: a retry before giving up). Here every later
    evaluation is poisoned too, so each retry fails in its turn and the diverged estimate, the last good
    one, is what is reported."""
    assert shooting.evaluate is single.evaluate  # the segments' binding is poisoned as well
    options = config.load_settings('xv5_transition').estimator
    with caplog.at_level('INFO'):
        est = estimate(flight.record, options)
    assert 'diverged' in caplog.text and 'trying shorter segments' in caplog.text
    assert 'segments of 2.5 s' in caplog.text  # down to segments.min_length
    assert est.status == 'diverged' and all_finite(est.outputs())
