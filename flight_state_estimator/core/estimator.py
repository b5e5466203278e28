"""The estimate of one flight: the coarse-to-fine driver over single shooting (``core.single``) and
multiple shooting (``core.segments``), with the IMU noise to start from and the attitude-model check.

The estimate starts from one trajectory (or ``segments.auto_length`` segments) and goes to shorter
segments while the fit-quality gate says the trajectory cannot follow the IMU drift
(``_segment_lengths``); its error bars come from ``core.error_bars`` (one trajectory) or
``core.segments.uncertainty``, its outputs from ``core.results.Estimate``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import EstimationError, InputError
from .error_bars import uncertainty
from .fit_quality import attitude_f_test
from .holdout import holdout_test
from .noise_estimation import imu_white_noise
from .options import AUTO_WALK_LINKS, EstimatorOptions
from .problem import Problem, build_problem, initial_values
from .records import FlightRecord
from .results import Estimate
from .segments import ImuNoise, SegmentPlan, Start, plan_segments, solve_segmented
from .single import check_identifiable, search_heading, solve, warm_start
from .solution import Uncertainty
from .solver import CONVERGED, IterationReport, checking, say

__all__ = ['estimate', 'first_imu_noise']

log = logging.getLogger('flight_state_estimator')


def _warn_weak(ident: dict) -> None:
    """One warning per weakly identified term, naming it and the paper's remedy."""
    for w in ident['weak_parameters']:
        log.warning('%s is weakly identified: %s', w['name'], w['reason'])
    if ident['dependent_parameters']:
        log.warning('nearly dependent parameters (scaled condition number %.1e): %s; a prior on one of each '
                    'group (prior.<name>: [value, sigma]) or fixing it (parameters.fixed) settles them',
                    ident['condition_number'], '; '.join(ident['dependent_parameters']))


def first_imu_noise(problem: Problem) -> ImuNoise:
    """The IMU noise to start from: the configured densities, and those left at 0 from the samples'
    second differences (``core.noise_estimation``), to be followed by the fit. The platform mode's gyro
    measures nothing and has none."""
    io = problem.options.imu
    samples = imu_white_noise(problem.t, problem.gyro, problem.accel)
    gyro, accel = samples
    estimate_gyro = io.gyro_noise_density <= 0 and io.mode != 'platform'
    estimate_accel = io.accel_noise_density <= 0
    gyro = gyro if estimate_gyro else io.gyro_noise_density
    accel = accel if estimate_accel else io.accel_noise_density
    noise = ImuNoise(gyro ** 2, accel ** 2, io.gyro_bias_random_walk, io.accel_bias_random_walk,
                     estimate_gyro, estimate_accel, gyro_psd_samples=samples[0] ** 2,
                     accel_psd_samples=samples[1] ** 2)
    if noise.active:
        log.info('IMU noise first guess from the samples: gyro %.3g rad/s/sqrt(Hz), accel %.3g m/s^2/sqrt(Hz)'
                 ' (imu.*_noise_density 0: estimated)', np.sqrt(noise.gyro_psd), np.sqrt(noise.accel_psd))
    return noise


def _segment_lengths(problem: Problem) -> list[float]:
    """The segment lengths to try, coarse to fine: the configured one; or automatic (0: one segment up to
    ``auto_single`` s, else ``auto_length``), then ``auto_length`` halved down to ``min_length``."""
    so = problem.options.segments
    if so.length > 0:
        return [so.length]
    lengths, length = [0.0], so.auto_length
    duration = float(problem.t[-1])
    if duration > so.auto_single:
        length /= 2.0
    while length >= so.min_length:
        if length < duration:
            lengths.append(length)
        length /= 2.0
    return lengths


def _estimate_at(problem: Problem, length: float, noise: ImuNoise, previous: Estimate | None,
                 progress: Callable[[IterationReport], None] | None) -> Estimate:
    """One estimate with segments of ``length`` s (0: automatic), from ``previous`` (a coarser estimate)
    or from the data; returns the ``results.Estimate``."""
    so = replace(problem.options.segments, length=length)
    problem = replace(problem, options=replace(problem.options, segments=so))
    plan = plan_segments(problem.t, problem.options, problem.t_shift)
    noise = replace(noise)
    unc: Uncertainty
    if plan.count > 1:
        model = so.bias_model
        if model == 'auto':  # a walk only where its densities are given: the data do not resolve it
            walk = noise.gyro_walk > 0 and noise.accel_walk > 0
            model = 'random_walk' if walk and sum(plan.linked) >= AUTO_WALK_LINKS else 'shared'
        problem = replace(problem, options=replace(problem.options, segments=replace(so, bias_model=model)))
        say('multiple shooting: %d segments (%d linked) of about %.3g s, biases %s', plan.count,
                 sum(plan.linked), float(problem.t[plan.stop[0]] - problem.t[plan.start[0]]), model)
        start = None if previous is None else _start_from(previous)
        solution, unc, problem = solve_segmented(problem, plan, progress, noise, start)
        say(solution.message)
        fitted = {}
        if noise.estimate_gyro and np.isfinite(noise.gyro_psd_se):
            fitted['gyro'] = (noise.gyro_psd_fitted, noise.gyro_psd_se, noise.gyro_psd_samples)
        if noise.estimate_accel and np.isfinite(noise.accel_psd_se):
            fitted['accel'] = (noise.accel_psd_fitted, noise.accel_psd_se, noise.accel_psd_samples)
        solution.imu_noise_fit = fitted
    else:
        imu = noise.imu_options(problem.options.imu)
        problem = replace(problem, options=replace(problem.options, imu=imu))
        if previous is not None and not previous.solution.segment_values:  # one trajectory again (a check)
            values = previous.values
        else:
            values = warm_start(problem, search_heading(problem, initial_values(problem)), progress)
        solution = solve(problem, values, progress)
        say(solution.message)
        # A weak term can drift where the data no longer determine it (an unexcited scale factor grows
        # until it cancels the gyro noise): refuse that solution the same way as a singular start.
        J = solution.evaluation.J
        assert J is not None  # one trajectory keeps its Jacobian
        check_identifiable(problem, J.T @ J)
        unc = uncertainty(problem, solution.evaluation)
    solution.imu_noise = _noise_summary(problem, (noise.estimate_gyro, noise.estimate_accel), plan,
                                        solution.imu_noise_fit)
    return Estimate(problem, solution, unc)


def _confirm_attitude_model(record: FlightRecord, problem: Problem, length: float, noise: ImuNoise,
                            result: Estimate) -> None:
    """A failing attitude-model test of /pose is checked by refitting with the other attitude model: a
    drifting trajectory also leaves attitude residuals that follow the attitude, and only if the other
    model fits the attitude significantly better (F test of the mean squares, effective sample sizes)
    is the model named; otherwise the test counts as drift (shorter segments may follow it)."""
    quality = result.fit_quality()
    test = next((t for t in quality.failed if t.name == 'attitude_model' and t.subject == 'pose.attitude'),
                None)
    pose = problem.options.pose
    if test is None or pose.attitude_model not in ('euler', 'misalignment'):
        return
    other = 'misalignment' if pose.attitude_model == 'euler' else 'euler'
    options = replace(problem.options, pose=replace(pose, attitude_model=other))
    try:
        alternative = _estimate_at(build_problem(record, options), length, noise, None, None)
    except (EstimationError, InputError) as err:
        log.info('attitude model %s could not be fitted for comparison: %s', other, err)
        return
    p_value, now, then = attitude_f_test(result, alternative)
    if p_value < quality.threshold:
        test.cause += f' (pose.attitude_model {other} fits it {now / then:.3g}x better, p = {p_value:.1e})'
    else:
        quality.reassign(test, f'{test.subject} residuals follow the attitude over time, and the {other} '
                               'model fits no better: the trajectory drifts', drift=True)


#: s: ``solver.holdout_check: auto`` checks records up to this long (beyond, its extra fit costs too much).
HOLDOUT_AUTO_DURATION = 1800.0


def _holdout_wanted(problem: Problem) -> bool:
    """Whether ``solver.holdout_check`` asks for the hold-out check of this record."""
    mode = problem.options.solver.holdout_check
    return mode == 'on' or (mode == 'auto' and float(problem.t[-1] - problem.t[0]) <= HOLDOUT_AUTO_DURATION)


def _check_between_fixes(problem: Problem, result: Estimate, length: float, noise: ImuNoise) -> None:
    """The hold-out check (``core.holdout``) of an estimate the gate passed: refitted from it, at the same
    segment length, without the fixes of the withheld windows; its verdict joins the gate's."""

    def refit(withheld: Problem) -> Estimate | None:
        try:
            with checking():
                return _estimate_at(withheld, length, noise, result, None)
        except (EstimationError, InputError) as err:
            log.info('hold-out check skipped: the fit without the withheld fixes failed: %s', err)
            return None

    result.set_holdout(holdout_test(problem, refit))
    if result.holdout:
        test = result.holdout[0]
        log.info('hold-out check: %s (p = %.2g)', test.cause, test.p_value)


#: A finer estimate replaces a coarser one the gate passed with IMU noise from its defects if it
#: predicts the withheld fixes with at most this share of the coarser one's rms error.
FINER_GAIN = 0.9


def _noise_from_defects(result: Estimate) -> bool:
    """Whether an IMU noise density of this estimate came from its own continuity defects: fitted to
    them, the defects cannot test it, and a long segment's defects read its drift as white noise (a fit
    consistent with its error bars, but looser between fixes than shorter segments)."""
    noise = result.solution.imu_noise
    return 'continuity defects' in (noise.get('gyro_noise_from'), noise.get('accel_noise_from'))


def _predicts_better(problem: Problem, candidate: Estimate, passed: Estimate, length: float,
                     noise: ImuNoise) -> bool:
    """Whether ``candidate`` (shorter segments) beats ``passed`` between fixes: converged, passed by the
    gate and its hold-out check, and at most ``FINER_GAIN`` times ``passed``'s hold-out prediction error
    (the same windows: a paired comparison, cross-validation of the segment length)."""
    if not (_good(candidate) and candidate.fit_quality().passed):
        return False
    _check_between_fixes(problem, candidate, length, noise)
    if not (candidate.fit_quality().passed and candidate.holdout and passed.holdout):
        return False
    now, before = candidate.holdout[1].error_rms, passed.holdout[1].error_rms
    log.info('hold-out prediction error %.3g m with segments of %.3g s against %.3g m', now, length, before)
    return bool(now <= FINER_GAIN * before)


def _good(result: Estimate | None) -> Estimate | None:
    """The estimate if it converged (whatever its fit quality), else None: what a finer one starts from."""
    return result if result is not None and result.solution.converged else None


def _start_from(previous: Estimate) -> Start:
    """A coarser estimate of the same window as the start of a finer one (``segments.Start``)."""
    sol = previous.solution
    return Start(previous.trajectory, sol.segment_values or [sol.evaluation.values], sol.segment_starts)


def _noise_summary(problem: Problem, estimated: tuple[bool, bool], plan: SegmentPlan,
                   fitted: dict[str, tuple[float, float, float]]) -> dict[str, Any]:
    """What the summary says of the IMU noise used and where it came from; ``estimated``: whether the
    gyro and accelerometer densities were estimated; ``fitted``: the defects' estimates, triad ->
    (PSD, its standard error, the samples' PSD); the densities used are at most the samples'."""
    io = problem.options.imu
    walking = plan.count > 1 and problem.options.segments.bias_model == 'random_walk'

    def source(estimated: bool) -> str:
        return ('continuity defects' if plan.count > 1 else 'second differences') if estimated else 'config'

    out: dict[str, Any] = {'gyro_noise_density': io.gyro_noise_density,
                           'accel_noise_density': io.accel_noise_density}
    for triad, (psd, se, _) in fitted.items():  # density = sqrt(psd): its error se / (2 sqrt(psd))
        out[f'{triad}_noise_density_from_defects'] = float(np.sqrt(psd))
        out[f'{triad}_noise_density_se'] = float(se / (2.0 * np.sqrt(max(psd, 1e-300))))
    out.update({
           'gyro_noise_from': source(estimated[0]), 'accel_noise_from': source(estimated[1]),
           'bias_model': problem.options.segments.bias_model if plan.count > 1 else 'shared',
           'segments': plan.count})
    if walking:
        out.update(gyro_bias_random_walk=io.gyro_bias_random_walk,
                   accel_bias_random_walk=io.accel_bias_random_walk)
    return out


def estimate(record: FlightRecord, options: EstimatorOptions,
             progress: Callable[[IterationReport], None] | None = None, *, refine: bool = True) -> Estimate:
    """Estimate states, biases and wind from one recorded flight.

    Returns an ``results.Estimate``. Raises InputError for unusable data and EstimationError for
    unidentifiable parameters; non-convergence and a poor fit are its status (``status``, ``message``).
    With automatic segments the estimate goes from coarse to fine: one trajectory (or ``auto_length``
    segments), then shorter segments started from the coarser estimate (or from the data while none has
    converged), for as long as the fit-quality gate says that the trajectory cannot follow the IMU drift
    or the iteration did not converge (``segments.min_length`` at the least). The last converged estimate
    stands. ``refine`` False: the first plan only (live mode: an estimate must keep within its period).
    """
    problem = build_problem(record, options)
    log.info('estimating %d free parameters from %d IMU samples (%.1f s at %.0f Hz): %s',
             problem.layout.free.size, problem.t.size, problem.t[-1], problem.imu_rate,
             ', '.join(problem.layout.free_names))
    noise = first_imu_noise(problem)
    result: Estimate | None = None
    passed: Estimate | None = None  # one the gate passed with noise from its own defects: to beat
    for length in _segment_lengths(problem)[:None if refine else 1]:
        try:
            candidate = _estimate_at(problem, length, noise, _good(result), progress)
        except EstimationError as err:
            if result is None:
                raise
            log.warning('segments of %.3g s: %s', length, err)
            if passed is not None:
                break
            continue
        if _good(candidate):
            _confirm_attitude_model(record, problem, length, noise, candidate)
        if passed is not None:
            if not _predicts_better(problem, candidate, passed, length, noise):
                result = passed
                break
            passed = result = candidate
            if not _noise_from_defects(candidate):
                break
            continue
        if result is None or _good(candidate) or not _good(result):
            result = candidate
        if _good(result) and not result.fit_quality().drift:
            if refine and _holdout_wanted(problem) and result.holdout is None and result.fit_quality().passed:
                _check_between_fixes(problem, result, length, noise)
            if not result.fit_quality().drift:
                if result.fit_quality().passed and result.holdout and _noise_from_defects(result):
                    passed = result  # the gate cannot tell whether shorter segments predict better
                    log.info('%s, with IMU noise from its own defects: trying shorter segments against '
                             'it between fixes', result.message)
                    continue
                break
        log.info('%s: trying shorter segments', result.message)
    assert result is not None  # the first length either gives one or raises
    solution = result.solution
    quality = result.fit_quality()
    if solution.status == CONVERGED:
        (log.info if quality.passed else log.warning)(quality.message())
    _warn_weak(result.identifiability())
    pairs = sorted(result.high_correlations(), key=lambda p: -abs(p[2]))
    if pairs:
        shown = ', '.join(f'{a}~{b} ({r:+.3f})' for a, b, r in pairs[:4])
        more = f' and {len(pairs) - 4} more' if len(pairs) > 4 else ''
        log.warning('%d parameter pairs correlate beyond 0.95, weakly separable in this flight: %s%s; '
                    'their standard errors say how well each is known (a prior would tighten them)',
                    len(pairs), shown, more)
    return result
