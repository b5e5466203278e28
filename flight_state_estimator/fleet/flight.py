"""One flight of a batch, on the worker that runs it: input in, output bag and row out, nothing partial.

``run_flight`` is the task the scheduler sends to a worker (and what runs the flights one by one in
the benchmark). It works in the flight's staging folder ``OUTDIR/.fse-fleet/staging/<flight>/``,
which it first empties (a previous attempt may have died in it): the input is hashed (a URL copied
there), an estimate already in OUTDIR with the same input digest and settings is a skip, else the
same pipeline as `fse estimate IN -o OUT` writes ``OUTDIR/<flight>_estimate`` by the rules of
``outputs`` (checked again here; staged in a temporary beside it and renamed into place), under the
claim the batch's client holds (``outputs.Claim`` of every output: the worker takes no lock). Then
the row goes into the journal (``OUTDIR/.fse-fleet/rows/<flight>.json``) and the staging folder is
removed, in that order: a worker killed at any point leaves its staging folder (and perhaps the
bag's temporary, which the client removes when the batch ends) and never a partial output; the
scheduler reruns the flight on another worker, which starts by removing the staging folder, and may
replace the bag the killed one renamed into place (the staging folder says it is this flight's own).

Any error becomes the flight's row (status ``failed``, exit code, one-line message): a flight never
raises into the scheduler. Warnings are caught into the row (``warnings``) rather than printed on
the worker; the client shows them with the flight's name.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import logging
import math
import os
import resource
import shutil
import socket
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__, autoconfig, params, pipeline
from ..core.records import WindSeries
from ..errors import FseError
from ..pipeline import EXIT_CODES
from ..progress import Progress
from .identity import fetch_input, log_facts, utc_from_stamp
from .layout import journal_dir, staging_dir
from .planning import ESTIMATED, Batch, FlightJob

__all__ = ['SKIPPED', 'fit_columns', 'flight_status', 'run_flight', 'wind_columns']

#: Key set in the row of a flight that was skipped (already done): the output that holds it.
SKIPPED = '_skipped'
LINES = '_lines'  # (level, text) of the flight's log lines, for the client to show; not a column

_log = logging.getLogger('flight_state_estimator')


def run_flight(job: FlightJob, batch: Batch, done: Mapping[str, str]) -> dict[str, Any]:
    """Estimate ``job`` with the batch's settings; returns its row (``table``), or a skip.

    done: input sha256 -> output bag of the flights OUTDIR holds estimated with these settings.
    """
    started = time.perf_counter()
    exact_peak = _reset_peak_memory()
    staging = staging_dir(batch.out_dir, job.flight)
    row: dict[str, Any] = {
        'flight': job.flight, 'input': job.input, 'vehicle': job.vehicle, 'output': None,
        'settings_sha256': batch.settings_sha256, 'config': batch.config, 'batch': batch.batch,
        'fse_version': __version__, 'worker': _worker_name()}
    try:
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir(parents=True)
        with _captured_log(batch.verbosity) as lines:
            written = _estimate(job, batch, done, staging, row)
        row[LINES] = lines
        row['warnings'] = '\n'.join(text for level, text in lines if level >= logging.WARNING)
        if row.get(SKIPPED):
            return row
        row.update(runtime=time.perf_counter() - started, peak_memory=_peak_memory_mib(exact_peak),
                   finished_at=_now())
        _journal(row, written, job, batch, staging)
        return row
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _estimate(job: FlightJob, batch: Batch, done: Mapping[str, str], staging: Path,
              row: dict[str, Any]) -> bool:
    """Fill ``row`` with the estimate (or the error); whether the output bag was written."""
    try:
        local, digest, size = fetch_input(job.input, staging)
        row.update(input_sha256=digest, input_bytes=size)
        facts = log_facts(local)
        row['vehicle'] = job.vehicle or facts.vehicle
        row['start_time'] = _iso(facts.start_time)
        earlier = done.get(digest)
        if earlier and os.path.exists(earlier):
            row[SKIPPED] = earlier
            return False
        # overwrite: the client checked that OUTDIR's bag may be replaced (ours, this flight's) and
        # holds its lock; pipeline.run checks again that it is ours
        result = pipeline.run(_settings(batch, local, job.output), Progress('off'), claimed=True)
    except FseError as err:
        row.update(status='failed', exit_code=err.exit_code, message=_one_line(err))
        return False
    except Exception as err:  # a bug in one flight must not take the batch down: its row says so
        row.update(status='failed', exit_code=1, message=f'internal error: {type(err).__name__}: '
                                                         f'{_one_line(err)}')
        return False
    row.update(_result_columns(result, facts.start_time))
    return True


def _settings(batch: Batch, local: Path, output: str) -> Any:
    """The flight's settings: the batch's values, or the config generated from its input (no -c)."""
    io = {'input_bag': str(local), 'output_bag': output, 'overwrite': True, 'report': ''}
    if not batch.generated:
        return params.build_settings(dict(batch.values, **io))
    if batch.storage:
        io['output_storage'] = batch.storage
    generated = autoconfig.for_input(local)
    settings = params.load_settings(None, batch.sets, io, base=('generated config', generated.values()))
    autoconfig.check_generated(settings, generated)
    return settings


def _journal(row: dict[str, Any], written: bool, job: FlightJob, batch: Batch, staging: Path) -> None:
    """The row into the journal, after its bag is in place (a rename: never half-written)."""
    journal = journal_dir(batch.out_dir)
    journal.mkdir(parents=True, exist_ok=True)
    if written:
        row['output'] = job.output
    staged_row = staging / 'row.json'
    kept = {k: v for k, v in row.items() if k not in (LINES, SKIPPED)}
    staged_row.write_text(json.dumps(kept, allow_nan=False, default=str))
    os.replace(staged_row, journal / f'{job.flight}.json')


def _result_columns(result: Any, log_start: datetime.datetime | None) -> dict[str, Any]:
    """Status, fit, parameters and wind of an estimate (``pipeline.RunResult``) as table columns."""
    outputs = result.outputs
    summary = outputs.summary or {}
    status = flight_status(summary, result.converged, result.diverged)
    start = utc_from_stamp(summary.get('t_start'))
    cols: dict[str, Any] = {
        'status': status, 'exit_code': EXIT_CODES[status], 'message': _one_line(result.message),
        'iterations': summary.get('iterations'), 'cost': _finite(summary.get('cost')),
        'condition_number': _finite(summary.get('condition_number')),
        'imu_samples': summary.get('imu_samples'), 'duration': _duration(summary),
        'start_time': _iso(start or log_start)}
    cols.update(fit_columns(summary))
    units = {}
    for p in outputs.parameters:
        cols[f'param.{p.name}'], cols[f'param.{p.name}.se'] = float(p.value), float(p.std_error)
        units[f'param.{p.name}'] = units[f'param.{p.name}.se'] = p.unit
    cols['_units'] = units
    cols.update(wind_columns(outputs.wind))
    return cols


def flight_status(summary: Mapping[str, Any], converged: bool, diverged: bool = False) -> str:
    """converged | not_converged | diverged | poor_fit: the summary's ``status``, else (a summary from
    before the status, e.g. an older worker's) from the flags."""
    status = summary.get('status')
    if status in ESTIMATED:
        return str(status)
    if diverged or summary.get('diverged'):
        return 'diverged'
    return 'converged' if converged else 'not_converged'


def fit_columns(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The fit-quality columns: the gate's verdict (``summary['fit_quality']``) and per component
    ``fit.<component>.<figure>`` (and ``fit.defects.<block>.<figure>`` of multiple shooting); without a
    gate, rms/sigma and mean/sigma from the residuals. ``fit_worst``: the gate's worst subject when it
    failed, else the component of largest rms/sigma."""
    cols: dict[str, Any] = {}
    gate = summary.get('fit_quality')
    if isinstance(gate, Mapping):
        cols.update(fit_passed=bool(gate.get('passed')), fit_worst=str(gate.get('worst') or '') or None,
                    fit_causes='; '.join(map(str, gate.get('causes') or [])) or None,
                    fit_remedy=str(gate.get('remedy') or '') or None,
                    fit_chi2_per_dof=_finite(gate.get('chi2_per_dof')))
        for prefix, group in (('fit.', gate.get('components')), ('fit.defects.', gate.get('defects'))):
            for label, figures in (group or {}).items():
                for key, value in (figures if isinstance(figures, Mapping) else {}).items():
                    if _finite(value) is not None:
                        cols[f'{prefix}{label}.{key}'] = float(value)
    for label, r in (summary.get('residuals') or {}).items():
        sigma = r.get('sigma') or 0.0
        if sigma > 0:
            cols.setdefault(f'fit.{label}.rms_sigma', _finite(r.get('rms', math.nan) / sigma))
            cols.setdefault(f'fit.{label}.mean_sigma', _finite(r.get('mean', math.nan) / sigma))
    if not cols.get('fit_worst'):
        ratios = {k[4:-len('.rms_sigma')]: v for k, v in cols.items() if k.startswith('fit.')
                  and not k.startswith('fit.defects.') and k.endswith('.rms_sigma') and v is not None}
        cols['fit_worst'] = max(ratios, key=ratios.__getitem__) if ratios else None
    return cols


def wind_columns(wind: WindSeries | None) -> dict[str, float]:
    """``table.WIND_COLUMNS`` of a ``WindSeries`` (air-data samples, ENU); {} without air data."""
    if wind is None or len(wind.t) == 0:
        return {}
    v = np.asarray(wind.velocity, dtype=np.float64)
    east, north, up = (float(x) for x in v.mean(axis=0))
    spread = float(np.sqrt(np.mean(np.sum((v[:, :2] - [east, north]) ** 2, axis=1))))
    return {'wind.east': east, 'wind.north': north, 'wind.up': up, 'wind.speed': math.hypot(east, north),
            'wind.from': math.degrees(math.atan2(-east, -north)) % 360.0, 'wind.std': spread}


@contextlib.contextmanager
def _captured_log(verbosity: int) -> Iterator[list[tuple[int, str]]]:
    """The package's log lines during the flight, caught rather than printed by the worker."""
    lines: list[tuple[int, str]] = []

    class _Catch(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            lines.append((record.levelno, record.getMessage()))

    saved = (list(_log.handlers), _log.level, _log.propagate)
    _log.handlers[:] = [_Catch()]
    _log.setLevel(logging.INFO if verbosity > 0 else logging.WARNING)
    _log.propagate = False
    try:
        yield lines
    finally:
        _log.handlers[:], level, _log.propagate = saved[0], saved[1], saved[2]
        _log.setLevel(level)


def _reset_peak_memory() -> bool:
    """Reset this process's peak resident memory (Linux: clear_refs 5); False where it cannot."""
    try:
        with open('/proc/self/clear_refs', 'w') as f:
            f.write('5')
        return True
    except OSError:
        return False


def _peak_memory_mib(exact: bool) -> float:
    """Peak resident memory since the reset (MiB); without a reset, the process's peak so far."""
    if exact:
        with contextlib.suppress(OSError, ValueError, StopIteration):
            with open('/proc/self/status') as f:
                line = next(line for line in f if line.startswith('VmHWM:'))
            return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _worker_name() -> str:
    """The Dask worker's address, or the host name outside a worker."""
    with contextlib.suppress(ImportError, ValueError):
        from distributed import get_worker  # the optional fleet extra; a flight also runs without it

        return str(get_worker().address)
    return socket.gethostname()


def _duration(summary: Mapping[str, Any]) -> float | None:
    start, end = summary.get('t_start'), summary.get('t_end')
    if start is not None and end is not None:
        return _finite(float(end) - float(start))
    return _finite(summary.get('duration'))


def _finite(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if math.isfinite(value) else None


def _iso(when: datetime.datetime | None) -> str | None:
    return when.isoformat() if when is not None else None


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat()


def _one_line(message: object) -> str:
    return ' '.join(str(message).split())
