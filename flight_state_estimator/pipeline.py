"""One estimate end to end, shared by the CLI and the ROS node.

Data flow (one way): settings -> ``bagio.read_flight`` (bag -> ``FlightRecord`` arrays, ROS frames)
-> ``core.repair.repair_record`` (the one place that cleans recorded data: counted, logged repairs or
a one-line InputError) -> ``core.estimator.estimate`` (the paper's quasi-linearization) ->
``OutputSeries`` (checked finite: ``check_finite_outputs``) -> ``bagio.write_output`` (the output
bag) and, when ``report`` is set, ``report.stage_report``, committed together (``outputs``: paths
checked against the inputs first, locked for the run, both files or neither). Not converging is a
status of the result, not an error: the outputs are written and the caller reports it (exit code
``EXIT_NOT_CONVERGED``); so is a divergence, where the last good estimate is written (exit code
``EXIT_DIVERGED``). Progress (reading, iterations, figures) goes to an optional ``progress.Progress``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__, bagio, importers, params
from . import outputs as output_files
from .bagio import messages as m
from .core import estimator
from .core.reference import compare_with_reference, format_comparison
from .core.repair import repair_record
from .core.results import format_parameter_table
from .errors import BagError, EstimationError, FseError, InputError, ReportError
from .geodesy import add_geodetic, localize
from .params import Settings, check_runnable
from .params.names import FrameNames
from .progress import Progress
from .sensor_frames import to_base_link
from .sim.truth import load_truth as read_truth
from .sim.truth import load_truth_parameters, truth_path

__all__ = ['EXIT_CODES', 'EXIT_DIVERGED', 'EXIT_NOT_CONVERGED', 'EXIT_POOR_FIT', 'RunResult',
           'check_finite_outputs', 'compare_references', 'input_paths', 'load_truth', 'load_truth_flight',
           'output_targets', 'parameter_table', 'provenance', 'read_input', 'read_record', 'repair', 'run',
           'write_report']

#: Exit code of `fse estimate` / the node when the estimate did not converge (output still written).
EXIT_NOT_CONVERGED = 6
#: Exit code when the iteration diverged: the last good estimate is written, flagged (= EstimationError).
EXIT_DIVERGED = EstimationError.exit_code
#: Exit code when the fit converged but its residuals do not fit the noise it assumed (the fit-quality
#: gate, ``core.fit_quality``): the output is written, flagged ``status: poor_fit``.
EXIT_POOR_FIT = 7
#: The exit code of each status (``core.solver.STATUSES``).
EXIT_CODES = {'converged': 0, 'not_converged': EXIT_NOT_CONVERGED, 'diverged': EXIT_DIVERGED,
              'poor_fit': EXIT_POOR_FIT}

log = logging.getLogger('flight_state_estimator')


@dataclass
class RunResult:
    """What one run produced: outputs (``core.records.OutputSeries``) and the status of the estimate
    (``core.solver.STATUSES``)."""

    outputs: Any
    status: str
    message: str
    output_bag: str  # '' when none was written
    report: list[str] = field(default_factory=list)  # report files written
    frames: FrameNames | None = None  # written and to publish (tf.child resolved)

    @property
    def converged(self) -> bool:
        """Converged, and the residuals fit the assumed noise."""
        return self.status == 'converged'

    @property
    def diverged(self) -> bool:
        """The iteration diverged: the outputs are its last good estimate."""
        return self.status == 'diverged'

    @property
    def exit_code(self) -> int:
        """``EXIT_CODES`` of the status: 0, EXIT_NOT_CONVERGED, EXIT_DIVERGED or EXIT_POOR_FIT."""
        return EXIT_CODES[self.status]


def run(settings: Settings, progress: Progress | None = None, *, report_pdf: bool = False,
        claimed: bool = False) -> RunResult:
    """Estimate from ``settings.input_bag``; write ``settings.output_bag`` and ``settings.report`` if set.

    Front-door checks come first (input exists; ``outputs.check_plan``: no output on an input or on
    another output, existing ones only with overwrite and only our own), so a bad call fails in
    milliseconds, not after the estimate. The outputs are then claimed (``outputs.Claim``: a lock, what
    a killed run left removed) for the whole run, unless ``claimed`` (the caller holds the claim: a
    fleet), and bag and report are committed together (``outputs.Transaction``). ``report_pdf``: an
    HTML report gets its PDF too.
    """
    check_runnable(settings)
    targets = output_targets(settings, report_pdf)
    inputs = input_paths(settings.input_bag)
    _check_paths(settings, targets, inputs)
    with contextlib.nullcontext() if claimed else output_files.Claim(targets):
        output_files.check_plan(inputs, targets, overwrite=settings.overwrite)  # again, under the lock
        return _run(settings, progress if progress is not None else Progress('off'), report_pdf)



def _run(settings: Settings, progress: Progress, report_pdf: bool) -> RunResult:
    record = read_input(settings, progress)
    record, options = to_base_link(record, settings.estimator, settings.frames.base_link, settings.frames.map,
                                   tuple(settings.values.get('imu.rotation', (0.0, 0.0, 0.0))))
    settings = dataclasses.replace(settings, estimator=options)  # lever arms from the TF tree
    read = provenance(settings, record)
    repaired = repair(record, settings)  # the one place that cleans the recorded data
    record, options = localize(repaired.record, repaired.options)  # GNSS fixes, geodetic sites -> map ENU
    est = _estimate(record, settings, progress, options)
    fit = est.fit_summary()
    outputs = est.outputs(summary=fit)
    origin = record.map_origin or options.map_origin
    fit = dataclasses.replace(fit, repairs=[r.as_dict() for r in repaired.repairs],
                              diverged=bool(est.solution.diverged), provenance=read,
                              references=compare_references(outputs, record.references))
    outputs.summary = fit.with_geodetic_origin(origin).as_dict()  # the summary with the run's own fields
    check_finite_outputs(outputs)
    add_geodetic(outputs, origin)  # the trajectory also in WGS-84
    settings = params.with_tf_frames(settings, bagio.has_tf_tree(settings.input_bag))
    written = _write(settings, outputs, record, progress, report_pdf)
    return RunResult(outputs, est.status, str(est.message), settings.output_bag, written,
                     frames=settings.frames)


def provenance(settings: Settings, record: Any) -> dict[str, Any]:
    """Where an estimate came from, for the output bag's summary and the report: package version, the
    parameters files with their SHA-256, every setting that differs from its default, the input bag
    and the samples read per input topic."""
    files = []
    for path in settings.config_files:
        try:
            digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        except OSError:
            digest = ''
        files.append({'path': str(path), 'sha256': digest})
    defaults = {e.key: e.default for e in params.SCHEMA}
    changed = {key: params.to_text(value) for key, value in sorted(settings.values.items())
               if key != 'input_bag' and (key not in defaults or value != defaults[key])}
    topics = [(settings.topics.imu, m.IMU, record.imu)]
    topics += [(settings.topics.pose, m.POSE_STAMPED, record.pose),
               (settings.topics.air_data, m.VECTOR3_STAMPED, record.air_data)]
    topics += [(s.topic, m.SOURCE_WRITE_TYPES.get(s.kind, m.IMU), s) for s in record.sources]
    return {'package_version': __version__, 'config_files': files, 'non_default_settings': changed,
            'input_bag': str(settings.input_bag),
            'input_topics': [{'topic': topic, 'type': msgtype, 'messages': int(len(series.t))}
                             for topic, msgtype, series in topics if series is not None]}


def read_input(settings: Settings, progress: Progress) -> Any:
    """The record of ``settings.input_bag``: an autopilot log or a px4_msgs bag through ``importers``
    (in memory, the topics an imported bag would have), any other bag through ``bagio``; with the
    references it carries (the autopilot's estimate) and its sensors in base_link (``sensor_frames``)."""
    path = settings.input_bag
    if importers.is_log(path):
        return _imported(importers.read_log(path), settings)
    pose, air = settings.estimator.pose, settings.estimator.air_data
    try:  # with its references (the autopilot's estimate) and its TF tree
        return read_record(path, settings.topics, progress,
                           need_pose=any(pose.position_sigma) or any(pose.attitude_sigma),
                           need_air_data=any(air.sigma), sources=settings.estimator.sources,
                           settings=settings)
    except InputError:  # no sensor_msgs/Imu on topics.imu: a px4_msgs bag is read as its ULog would be
        flight = importers.read_px4_bag(path)
        if flight is None:
            raise
        return _imported(flight, settings)


def _imported(flight: Any, settings: Settings) -> Any:
    """The record a config asks of an imported flight, its notes logged."""
    log.info('%s: %s %s log', settings.input_bag, flight.autopilot, flight.log_format)
    for note in flight.notes:
        log.warning('%s', note)
    return importers.record_for(flight, settings.topics, settings.estimator.sources)


def compare_references(outputs: Any, references: Any) -> dict[str, Any] | None:
    """The estimate against each reference (``core.reference``), logged: the summary's ``references``
    (None when there is none to compare with)."""
    found = {}
    for ref in references:
        if 'orientation' not in ref.data:
            continue
        c = compare_with_reference(outputs.odometry, ref)
        if c is not None:
            found[ref.name] = c
            log.info('%s', format_comparison(c))
    return found or None


def _write(settings: Settings, outputs: Any, record: Any, progress: Progress, report_pdf: bool) -> list[str]:
    """The output bag and the report as one transaction (both or neither); returns the report files."""
    from . import report  # matplotlib: only a run that makes a report loads it

    with output_files.Transaction(overwrite=settings.overwrite) as tx:
        if settings.output_bag:
            bagio.write_output(
                settings.output_bag, outputs, topics=settings.topics, frames=settings.frames,
                storage=settings.output_storage, overwrite=settings.overwrite, references=record.references,
                compression=settings.output_compression,
                staged=tx.stage(output_files.target(output_files.BAG, settings.output_bag)),
            )
        if settings.report:
            sources = {'input bag': settings.input_bag, 'output bag': settings.output_bag or '(none written)'}
            truth = load_truth_flight(settings.input_bag)
            task = progress.task(f'report {settings.report}', 'figures')
            report.stage_report(tx, settings.report, outputs, record, truth, pdf=report_pdf, sources=sources,
                                progress=task.update)
            task.close('')
        committed = tx.commit()
    if settings.output_bag:
        storage = bagio.bag_layout(settings.output_bag, settings.output_storage)[0]
        parent, child = settings.frames.tf_frames
        log.info('wrote %s (%s, /tf %s -> %s)', settings.output_bag, storage, parent, child)
    written = [os.path.abspath(t.given) for t in committed if t.kind != output_files.BAG]
    if written:
        log.info('wrote the report %s', ', '.join(written))
    return written


def output_targets(settings: Settings, report_pdf: bool = False) -> list[Any]:
    """Every ``outputs.Target`` of a run: the output bag and the report's files (ConfigError for a report
    path that is neither .html nor .pdf)."""
    from . import report  # matplotlib: only a run that makes a report loads it

    targets = [output_files.target(output_files.BAG, settings.output_bag)] if settings.output_bag else []
    if settings.report:
        targets += report.report_targets(settings.report, pdf=report_pdf)
    return targets


def input_paths(input_bag: str | Path) -> list[str]:
    """What a run reads: the bag, and the truth file of a simulated flight beside it when there is one."""
    truth = truth_path(input_bag)
    return [str(input_bag)] + ([str(truth)] if truth.exists() else [])


def read_record(path: str, topics: Any, progress: Progress, *, need_pose: bool, need_air_data: bool,
                sources: Any = (), settings: Settings | None = None) -> Any:
    """``bagio.read_flight`` with its progress shown as the task 'reading <path>' (messages).

    With ``settings`` the input rules of the IMU, pose and air data are left to ``repair`` (call it
    next), and the record times are handled as ``input.use_record_times`` / ``input.stamp_offset_limit``
    say.
    """
    task = progress.task(f'reading {path}', 'messages')
    extra: dict[str, Any] = {}
    if settings is not None:
        extra = {'check': False, 'use_record_times': settings.use_record_times,
                 'stamp_offset_limit': settings.stamp_offset_limit,
                 'max_bad_fraction': settings.estimator.repair.max_bad_fraction}
    record = bagio.read_flight(path, topics, need_pose=need_pose, need_air_data=need_air_data,
                               sources=sources, progress=task.update, **extra)
    task.close()
    return record


def repair(record: Any, settings: Settings) -> Any:
    """``core.repair.repair_record`` with the topic and frame names of the settings (a ``Repaired``)."""
    names = {key: getattr(settings.topics, key) for key in ('imu', 'pose', 'air_data')}
    body, world = settings.frames.base_link, settings.frames.map
    frames = {'imu': body, 'pose': world, 'air_data': body}
    return repair_record(record, settings.estimator, names, frames)


def _estimate(record: Any, settings: Settings, progress: Progress, options: Any = None) -> Any:
    """The estimate, its iterations shown as a task (silent as plain lines: the core logs each).

    options: the estimator options after ``repair`` and ``geodesy.localize`` (default
    ``settings.estimator``)."""
    task = progress.task('iterating', 'iterations', plain=False)
    most = settings.estimator.solver.max_iterations

    def on_iteration(report: Any) -> None:
        task.update(report.iteration, most, f'cost {report.cost:.6g}, step {report.max_step_sigma:.3g} sigma')

    with np.errstate(all='ignore'):  # overflow in a rejected step: the estimator checks finiteness itself
        try:
            est = estimator.estimate(record, options or settings.estimator, progress=on_iteration)
        except np.linalg.LinAlgError as err:  # a singular block the estimator's own checks missed
            raise EstimationError(f'the estimate failed numerically ({err}): {_SINGULAR_HINT}') from err
    task.close()
    return est


def check_finite_outputs(outputs: Any) -> None:
    """EstimationError naming the first non-finite output (nothing is written or published then).

    The estimator rejects non-finite steps; what can still reach here is an information matrix so
    close to singular at the solution that its inverse (the error bars) overflows.
    """
    o = outputs.odometry
    names = ('position', 'orientation', 'velocity', 'angular_velocity', 'pose_covariance', 'twist_covariance')
    arrays = [(f'odometry.{name}', o.t, getattr(o, name)) for name in names]
    arrays.append(('odometry.t', o.t, o.t))
    if outputs.wind is not None:
        arrays += [('wind.velocity', outputs.wind.t, outputs.wind.velocity), ('wind.t', outputs.wind.t,
                                                                               outputs.wind.t)]
    for name, t, values in arrays:
        values = np.asarray(values, dtype=np.float64)
        bad = ~np.isfinite(values.reshape(values.shape[0], -1)).all(axis=1)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise EstimationError(f'the estimate has non-finite values in {name} at stamp '
                                  f'{float(t[i]):.6f} s (sample {i}): {_SINGULAR_HINT}')
    b = outputs.biases
    for name in ('accel', 'accel_std', 'gyro', 'gyro_std', 'attitude', 'attitude_std'):
        if not np.isfinite(np.asarray(getattr(b, name), dtype=np.float64)).all():
            raise EstimationError(f'the estimate has non-finite values in biases.{name}: {_SINGULAR_HINT}')
    for row in outputs.parameters:
        for attr in ('value', 'std_error', 'std_error_cramer_rao'):
            if not np.isfinite(float(getattr(row, attr))):
                raise EstimationError(f'the estimate of {row.name} has a non-finite {attr}: {_SINGULAR_HINT}')
    try:
        json.dumps(outputs.summary, default=lambda v: v.tolist() if hasattr(v, 'tolist') else str(v),
                   allow_nan=False)
    except ValueError as err:
        raise EstimationError(f'the estimate summary holds a non-finite number ({err}): '
                              f'{_SINGULAR_HINT}') from err


_SINGULAR_HINT = ('the information matrix is (nearly) singular at the solution; fix the parameters the data '
                  'cannot determine (parameters.fixed) or give priors (prior.<name>); nothing was written')


def write_report(path: str, outputs: Any, record: Any, truth: Any, progress: Progress | None = None, *,
                 pdf: bool = False, overwrite: bool = False, sources: dict[str, str] | None = None,
                 inputs: list[str] | tuple[str, ...] = ()) -> list[str]:
    """``report.write_report`` of outputs read back from a bag (`fse report`), its figures shown as the
    task 'report' (figures); ``inputs``: the bags it is made from (no report onto them). A summary the
    report cannot use is a ReportError naming the bag (``sources['output bag']``)."""
    from . import report  # matplotlib: only a run that makes a report loads it

    task = (progress or Progress('off')).task(f'report {path}', 'figures')
    try:
        paths = report.write_report(path, outputs, record, truth, pdf=pdf, overwrite=overwrite,
                                    sources=sources, progress=task.update, inputs=inputs)
    except (KeyError, TypeError, AttributeError, ValueError, IndexError) as err:
        # outputs read back from a bag are untrusted: a summary of another shape is a bad bag, not a bug here
        where = (sources or {}).get('output bag', 'the output bag')
        raise ReportError(f'{where}: its estimate cannot be reported ({type(err).__name__}: '
                          f'{" ".join(str(err).split())[:80]}); is it an output bag of this version of '
                          'flight_state_estimator?') from err
    task.close('')
    return [str(p) for p in paths]


def _check_paths(settings: Settings, targets: list[Any], inputs: list[str]) -> None:
    source = Path(settings.input_bag)
    if not source.exists():
        raise BagError(f'{source}: no such bag or log (give a rosbag2 folder, .mcap, .db3, ROS 1 .bag, PX4 '
                       '.ulg or ArduPilot .bin / .log)')
    output_files.check_plan(inputs, targets, overwrite=settings.overwrite)


def load_truth_flight(input_bag: str | Path) -> Any:
    """The ``sim.truth.Truth`` of a simulated flight (truth file next to the bag), else None."""
    try:
        return read_truth(input_bag)
    except FseError as err:
        log.warning('ignoring the truth file of %s: %s', input_bag, err)
        return None


def load_truth(input_bag: str | Path) -> dict[str, float] | None:
    """True parameter values of a simulated flight (truth file next to the bag), else None."""
    try:
        return load_truth_parameters(input_bag)
    except FseError as err:
        log.warning('ignoring the truth file of %s: %s', input_bag, err)
        return None


def parameter_table(result: RunResult, truth: dict[str, float] | None = None) -> str:
    """The parameter table (name, value, standard error, unit; true value beside when known); headed by
    the status when the estimate did not converge or fit poorly: its standard errors do not hold."""
    table = format_parameter_table(result.outputs.parameters, truth=truth)
    if result.status == 'poor_fit':
        return f'POOR FIT (status poor_fit): the standard errors below do not hold\n{table}'
    if result.status != 'converged':
        status = result.status.upper().replace('_', ' ')
        return f'{status} (status {result.status}): the last estimate\n{table}'
    return table
