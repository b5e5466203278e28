"""The batch on Dask distributed: a running cluster (``--scheduler``) or a LocalCluster, one task a flight.

The client submits ``flight.run_flight`` once per flight and only ever receives rows: each worker
reads its flight's input and writes its output (paths the cluster shares). Without ``--scheduler`` a
``LocalCluster`` of ``workers`` processes (one thread each) runs on this machine: the same code path
as a cluster. A worker lost mid-flight (killed, out of memory) makes the scheduler rerun its flight on
another worker (``distributed.scheduler.allowed-failures``, 3 by default, then the flight is a failed
row); the flight's staging folder makes the rerun start clean. Progress (done / failed / running,
time left) goes to a ``progress.Progress`` task; every finished flight gets a status line.

The client claims every output of the batch (``outputs.Claim``: a lock beside each flight's bag and
the table, for the whole batch; two batches cannot write one flight or one table) and checks the
output rules again under it; the workers write under that claim. When the batch ends, also on Ctrl-C
or SIGTERM, the table is rebuilt: OUTDIR's table and every row in the journal
(``layout.journal_dir``), this batch's flights in input order after the flights it did not touch;
then, the cluster closed, taking the claim once more removes the temporaries of workers that died.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import logging
import os
import resource
import time
import uuid
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import __version__
from .. import outputs as output_files
from ..errors import BagError, FseError
from ..progress import Progress
from . import planning, table
from .extras import require
from .flight import LINES, SKIPPED, run_flight
from .planning import FleetPlan, FlightJob

__all__ = ['BatchResult', 'open_client', 'run']

_WORKER_WAIT = 60.0  # s to wait for a first worker on a scheduler that has none
_POLL = 0.2  # s between two looks at the futures
_RUNNING_EVERY = 1.0  # s between two questions to the scheduler: how many flights run

_log = logging.getLogger('flight_state_estimator')


@dataclass
class BatchResult:
    """This batch's rows in input order (a skipped flight: its earlier row, ``skipped`` set), the table."""

    rows: list[dict[str, Any]]
    table: list[str]
    table_rows: int


@contextlib.contextmanager
def open_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A Dask client: of the scheduler at ``scheduler``, else of a LocalCluster of ``workers`` processes."""
    require('dask')
    distributed = require('distributed')
    cluster = None
    if scheduler:
        try:
            client = distributed.Client(scheduler, timeout='10s')
        except (OSError, TimeoutError, ValueError) as err:
            raise FseError(f'--scheduler {scheduler}: cannot reach the Dask scheduler ({_one_line(err)}); '
                           'start it (dask scheduler; dask worker ADDRESS on each machine) or leave out '
                           '--scheduler for a local cluster') from err
    else:
        with _without_malloc_trim():
            cluster = distributed.LocalCluster(n_workers=max(1, workers or 1), threads_per_worker=1,
                                               processes=True, dashboard_address=':0',
                                               silence_logs=logging.ERROR)
        client = distributed.Client(cluster)
    try:
        _check_workers(client, scheduler)
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


@contextlib.contextmanager
def _without_malloc_trim() -> Iterator[None]:
    """Nannies that start their workers without ``MALLOC_TRIM_THRESHOLD_`` (distributed sets 65536 by
    default: fixed, it also turns off glibc's adaptive mmap threshold, so every large numpy array is
    mapped and unmapped again; a flight took about 1.5 times as long here, benchmarks/fleet.py).
    The BLAS thread limits stay; a value in this process's environment is the user's, and kept."""
    import dask  # the optional fleet extra (run() has required it): never imported at module level

    key = 'distributed.nanny.pre-spawn-environ'
    environ = {k: v for k, v in dask.config.get(key, {}).items() if k != 'MALLOC_TRIM_THRESHOLD_'}
    with dask.config.set({key: environ}):
        yield


def _check_workers(client: Any, scheduler: str | None) -> None:
    """At least one worker, each able to import this package (and the same version, or a warning)."""
    if scheduler and not client.scheduler_info().get('workers'):
        _log.info('waiting up to %.0f s for a worker to join %s', _WORKER_WAIT, scheduler)
        try:
            client.wait_for_workers(1, timeout=_WORKER_WAIT)
        except TimeoutError:
            raise FseError(f'--scheduler {scheduler}: no worker joined in {_WORKER_WAIT:.0f} s; start '
                           f'workers (dask worker {scheduler})') from None
    try:
        versions = client.run(_package_version)
    except Exception as err:  # the workers cannot unpickle our function: the package is missing there
        raise FseError(f'a Dask worker cannot run flight_state_estimator ({type(err).__name__}: '
                       f'{_one_line(err)}); install the same version ({__version__}) on every worker'
                       ) from err
    other = sorted({v for v in versions.values() if v != __version__})
    if other:
        _log.warning('workers run flight_state_estimator %s, this client %s: the table records each '
                     "flight's version", ', '.join(other), __version__)
    _log.info('%d Dask workers; dashboard: %s', len(versions), _dashboard(client))


def _package_version() -> str:
    return __version__


def _dashboard(client: Any) -> str:
    """The dashboard address, or why there is none (it needs bokeh)."""
    link = getattr(client, 'dashboard_link', None)
    if not link:
        return 'none'
    if importlib.util.find_spec('bokeh') is None and client.cluster is not None:
        return 'none (pip install "bokeh>=3.1" for one)'
    return str(link)


def run(fleet: FleetPlan, *, scheduler: str | None = None, workers: int | None = None,
        progress: Progress | None = None) -> BatchResult:
    """Estimate every flight of the plan on Dask; the table is written when the batch ends (also on error).

    Raises FseError when the cluster cannot be used; a flight's own trouble is its row.
    """
    require('pyarrow')
    progress = progress or Progress('off')
    out_dir = fleet.batch.out_dir
    new: dict[str, dict[str, Any]] = {}
    targets = planning.targets(fleet.jobs, out_dir)
    _allow_open_files(len(targets))
    try:
        with output_files.Claim(targets):
            _check_again(fleet)
            try:
                with open_client(scheduler, workers) as client:
                    _run_batch(client, fleet, new, progress)
            except KeyboardInterrupt:
                _log.warning('interrupted after %d of %d flights: they are in %s; the same command resumes '
                             'the batch', len(new), len(fleet.jobs), out_dir)
                raise
            finally:
                written, count = _write_table(fleet, new)
    finally:
        _remove_leftovers(targets)
    rows = [new[j.flight] for j in fleet.jobs if j.flight in new]
    return BatchResult(rows, [str(p) for p in written], count)


def _check_again(fleet: FleetPlan) -> None:
    """The output rules under the claim: another batch may have written OUTDIR since the plan."""
    fleet.previous = table.previous_rows(fleet.batch.out_dir)
    planning.check_outputs(fleet.jobs, Path(fleet.batch.out_dir), fleet.previous,
                           fleet.batch.settings_sha256, overwrite=fleet.overwrite, inputs=fleet.inputs)


def _remove_leftovers(targets: Sequence[output_files.Target]) -> None:
    """The temporaries of workers killed while writing (the claim's holder never saw them finish):
    taking the claim again removes them (and puts back an old output caught half-way); another run
    holding it by now removes them itself."""
    with contextlib.suppress(BagError), output_files.Claim(targets):
        pass


def _allow_open_files(locks: int) -> None:
    """Room for one lock file per output (a season is thousands of flights): the soft open-file limit
    raised towards the hard one; BagError when even that is too small."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    need = locks + 512  # Dask's own sockets and files besides
    if need <= soft:
        return
    if hard != resource.RLIM_INFINITY and need > hard:
        raise BagError(f'{locks} outputs to lock and {hard} open files allowed (ulimit -Hn): split the '
                       'batch (the next one appends to the table)')
    resource.setrlimit(resource.RLIMIT_NOFILE, (need, hard))


def _run_batch(client: Any, fleet: FleetPlan, new: dict[str, dict[str, Any]], progress: Progress) -> None:
    """Submit the flights, collect rows into ``new`` as they end, show the progress."""
    distributed = require('distributed')
    jobs = fleet.jobs
    batch_future, done_future = client.scatter([fleet.batch, fleet.done()], broadcast=True, hash=False)
    futures = {client.submit(run_flight, job, batch_future, done_future, pure=False,
                             key=f'fse-flight-{job.flight}-{uuid.uuid4().hex[:8]}'): job for job in jobs}
    keys = {f.key for f in futures}
    _log.info('estimating %d flights on %d workers', len(jobs), len(client.scheduler_info()['workers']))
    task = progress.task('flights', 'flights')
    started, running, asked = time.monotonic(), 0, 0.0
    pending = distributed.as_completed(list(futures))
    try:
        while len(new) < len(jobs):
            for future in pending.next_batch(block=False):
                job = futures[future]
                new[job.flight] = row = _row_of(future, job, fleet)
                _show(row, len(new), len(jobs))
            now = time.monotonic()
            if now - asked >= _RUNNING_EVERY:
                asked = now
                running = sum(key in keys for ks in client.processing().values() for key in ks)
            task.update(len(new), len(jobs), _note(new.values(), running, len(jobs), now - started))
            if len(new) < len(jobs):
                time.sleep(_POLL)
    except BaseException:
        client.cancel(list(futures))
        raise
    finally:
        task.close(_note(new.values(), 0, len(jobs), time.monotonic() - started, final=True))


def _row_of(future: Any, job: FlightJob, fleet: FleetPlan) -> dict[str, Any]:
    """The flight's row, or a failed row when no worker could finish it."""
    try:
        row = future.result()
    except Exception as err:  # the task never returned: its workers died, or the worker itself failed
        if type(err).__name__ == 'KilledWorker':
            message = ('every worker that ran it died (out of memory? see the workers\' logs); the scheduler '
                       'gave up after distributed.scheduler.allowed-failures attempts')
        else:
            message = f'the worker failed: {type(err).__name__}: {_one_line(err)}'
        return {'flight': job.flight, 'input': job.input, 'vehicle': job.vehicle, 'output': None,
                'status': 'failed', 'exit_code': 1, 'message': message,
                'settings_sha256': fleet.batch.settings_sha256, 'config': fleet.batch.config,
                'batch': fleet.batch.batch, 'fse_version': __version__}
    if row.get(SKIPPED):
        earlier = next((r for r in fleet.previous.values() if r.get('output') == row[SKIPPED]), {})
        same_as = earlier.get('flight') if earlier.get('flight') != job.flight else None
        return {**earlier, **{k: row[k] for k in (LINES, SKIPPED)}, 'skipped': True, 'same_as': same_as,
                'flight': job.flight, 'input': job.input}
    if row.get('output') and not os.path.exists(row['output']):
        _log.warning('%s: the worker wrote %s, which this machine does not see: OUTDIR must be a folder '
                     'that the workers and this machine share', job.flight, row['output'])
    return row


def _show(row: Mapping[str, Any], k: int, n: int) -> None:
    """The flight's caught log lines, then its status line."""
    name = row['flight']
    for level, text in row.get(LINES) or ():
        _log.log(level, '%s: %s', name, text)
    where = f" -> {row['output']}" if row.get('output') else ''
    took = f" in {row['runtime']:.1f} s" if row.get('runtime') is not None else ''
    status = row.get('status') or ''
    if row.get('skipped'):
        same = f" (the same input as {row['same_as']})" if row.get('same_as') else ''
        _log.info('[%d/%d] %s: skipped%s, estimated before with these settings (%s)%s', k, n, name, same,
                  status, where)
    elif status == 'failed':
        _log.error('[%d/%d] %s: failed (exit %s)%s: %s', k, n, name, row.get('exit_code'), took,
                   row.get('message'))
    elif status == 'converged':
        _log.info('[%d/%d] %s: converged after %s iterations%s%s', k, n, name, row.get('iterations'), took,
                  where)
    else:
        _log.warning('[%d/%d] %s: %s%s: %s%s', k, n, name, status.replace('_', ' '), took, row.get('message'),
                     where)


def _note(rows: Iterable[Mapping[str, Any]], running: int, total: int, elapsed: float,
          final: bool = False) -> str:
    """'2 failed, 2 running, about 1 min 5 s left' (the rate of the flights estimated so far)."""
    rows = list(rows)
    failed = sum(r.get('status') == 'failed' for r in rows)
    skipped = sum(bool(r.get('skipped')) for r in rows)
    parts = [f'{failed} failed'] + ([f'{skipped} skipped'] if skipped else [])
    if final:
        return f'{len(rows)} of {total} flights in {elapsed:.1f} s: ' + ', '.join(parts)
    parts.append(f'{running} running')
    worked = len(rows) - skipped
    if worked:
        parts.append(f'about {_duration((total - len(rows)) * elapsed / worked)} left')
    return ', '.join(parts)


def _duration(seconds: float) -> str:
    minutes, s = divmod(int(round(seconds)), 60)
    hours, m = divmod(minutes, 60)
    return f'{hours} h {m} min' if hours else f'{m} min {s} s' if m else f'{s} s'


def _write_table(fleet: FleetPlan, new: Mapping[str, Mapping[str, Any]]) -> tuple[list[Any], int]:
    """OUTDIR's rows with this batch's: the untouched flights first, this batch's in input order."""
    out_dir = fleet.batch.out_dir
    stored = table.previous_rows(out_dir)  # the table as it was, and every row the workers journalled
    ran = {f for f, r in new.items() if not r.get('skipped')}
    order = [f for f in fleet.previous if f not in ran] + [j.flight for j in fleet.jobs if j.flight in ran]
    order += [f for f in stored if f not in set(order)]  # journalled by a batch that ended without us
    rows = []
    for flight in order:
        row = new[flight] if flight in ran else stored.get(flight) or fleet.previous[flight]
        if flight in new and new[flight].get('skipped') and not new[flight].get('same_as'):
            row = dict(row, input=new[flight]['input'])  # the same flight, its log moved
        rows.append({k: v for k, v in row.items() if k not in (LINES, SKIPPED, 'skipped', 'same_as')})
    if not rows:
        return [], 0
    written = table.write_table(out_dir, rows)
    table.clear_journal(out_dir, [r['flight'] for r in rows])
    return written, len(rows)


def exit_code(rows: Sequence[Mapping[str, Any]]) -> int:
    """0 when every flight converged; the failures' exit code (1 when they differ); else the code of the
    worst status: diverged (5) before not converged (6) before poor fit (7)."""
    failures = {int(r.get('exit_code') or 1) for r in rows if r.get('status') == 'failed'}
    if failures:
        return failures.pop() if len(failures) == 1 else 1
    for status, code in (('diverged', 5), ('not_converged', 6), ('poor_fit', 7)):
        if any(r.get('status') == status for r in rows):
            return code
    return 0


def _one_line(message: object) -> str:
    return ' '.join(str(message).split())
