#!/usr/bin/env python3
"""Many flights on Dask: wall time, flights per minute, and the scheduler's overhead per flight.

Simulates ``--flights`` XV-5 flights (``--duration`` s each), then times, each in a fresh process:

* one by one, in one process: ``fleet.flight.run_flight`` in a loop (the same work as a Dask task,
  no scheduler), with one BLAS thread as a Dask worker has (distributed's nanny sets
  ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``, ``MKL_NUM_THREADS`` to 1): the reference; and the
  same loop with numpy's default BLAS threads;
* one by one, a `fse estimate IN -o OUT` process per flight (what a shell loop does);
* `fse estimate DIR/*.mcap -o OUTDIR --workers W` for each ``--workers`` (a LocalCluster of W processes).

From the batches' own table: the fixed cost (interpreter, cluster start, worker imports, teardown:
wall time minus the span of the flights) and the scheduler's overhead per flight (with one worker,
the mean gap between one flight's end and the next one's start on the worker: dispatch, result, the
worker's bookkeeping). The figures of docs/performance.md come from:

    python benchmarks/fleet.py --flights 24 --workers 1 2

Run it on a quiet machine (`uptime`): other processes compete for the same cores (2 on the
development machine); the script prints the load average before and after.
"""

from __future__ import annotations

import argparse
import datetime
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ONE_BY_ONE = """
import sys, time
from flight_state_estimator.fleet import flight, planning
started = time.perf_counter()
plan = planning.plan(sys.argv[2:], sys.argv[1], 'xv5_transition', [])
for job in plan.jobs:
    row = flight.run_flight(job, plan.batch, {})
    assert row['status'] == 'converged', row
print(time.perf_counter() - started)
"""


#: The BLAS threads of a Dask worker (distributed.nanny.pre-spawn-environ).
ONE_BLAS_THREAD = {'OMP_NUM_THREADS': '1', 'OPENBLAS_NUM_THREADS': '1', 'MKL_NUM_THREADS': '1'}


def env(**extra: str) -> dict[str, str]:
    out = dict(os.environ, **extra)
    out['PYTHONPATH'] = os.pathsep.join([str(ROOT), *filter(None, [out.get('PYTHONPATH')])])
    return out


def timed(command: list[str]) -> float:
    """Wall time of a command, s (it must succeed)."""
    started = time.perf_counter()
    subprocess.run(command, check=True, env=env(), capture_output=True, text=True)
    return time.perf_counter() - started


def one_by_one(out: Path, inputs: list[str], environ: dict[str, str]) -> tuple[float, float]:
    """(wall time with the interpreter, time of the flights alone), s, of the run_flight loop."""
    started = time.perf_counter()
    proc = subprocess.run([sys.executable, '-c', ONE_BY_ONE, str(out), *inputs], check=True, env=environ,
                          capture_output=True, text=True)
    return time.perf_counter() - started, float(proc.stdout.split()[-1])


def simulate(folder: Path, flights: int, duration: float) -> list[str]:
    from flight_state_estimator.sim import flight as sim

    folder.mkdir()
    paths = []
    for seed in range(flights):
        path = folder / f'flight{seed:03d}.mcap'
        sim.write_simulation(path, sim.simulate('xv5_transition', seed, duration=duration))
        paths.append(str(path))
    return paths


def batch_figures(out: Path, wall: float) -> dict[str, float]:
    """Fixed cost and per-flight gaps of a batch, from its flights.parquet (times: UTC, s)."""
    from flight_state_estimator.fleet import table

    rows = table.read_rows(out / 'flights.parquet')
    ends = [r['finished_at'].timestamp() for r in rows]
    starts = [e - r['runtime'] for e, r in zip(ends, rows)]
    span = max(ends) - min(starts)
    by_worker: dict[str, list[tuple[float, float]]] = {}
    for s, e, r in zip(starts, ends, rows):
        by_worker.setdefault(r['worker'], []).append((s, e))
    gaps = []
    for runs in by_worker.values():
        runs.sort()
        gaps += [b[0] - a[1] for a, b in zip(runs, runs[1:])]
    return {'fixed': wall - span, 'gap': sum(gaps) / len(gaps) if gaps else float('nan'),
            'runtime': sum(r['runtime'] for r in rows) / len(rows),
            'peak': max(r['peak_memory'] for r in rows)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--flights', type=int, default=24)
    parser.add_argument('--duration', type=float, default=20.0, help='s per simulated flight (default 20)')
    parser.add_argument('--workers', type=int, nargs='+', default=[1, 2])
    parser.add_argument('--no-cli-loop', action='store_true', help='skip the one-process-per-flight loop')
    args = parser.parse_args()
    print(f'load before: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} '
          f'({datetime.datetime.now():%Y-%m-%d %H:%M}, {os.cpu_count()} CPUs)')
    n = args.flights
    with tempfile.TemporaryDirectory(prefix='fse-fleet-bench-') as tmp:
        root = Path(tmp)
        inputs = simulate(root / 'logs', n, args.duration)
        rows = []
        seq_wall, seq_work = one_by_one(root / 'seq', inputs, env(**ONE_BLAS_THREAD))
        rows.append(('one by one, one process (run_flight loop), 1 BLAS thread', 1, seq_wall, '', ''))
        wall, work_threads = one_by_one(root / 'seq_threads', inputs, env())
        rows.append(('one by one, one process (run_flight loop), default BLAS threads', 1, wall, '', ''))
        if not args.no_cli_loop:
            (root / 'cli').mkdir()
            wall = sum(timed([sys.executable, '-m', 'flight_state_estimator', 'estimate', path, '-o',
                              str(root / 'cli' / Path(path).stem), '-c', 'xv5_transition', '-q'])
                       for path in inputs)
            rows.append(('one by one, `fse estimate IN -o OUT` per flight', 1, wall, '', ''))
        figures = {}
        for workers in args.workers:
            out = root / f'batch{workers}'
            wall = timed([sys.executable, '-m', 'flight_state_estimator', 'estimate', *inputs, '-o', str(out),
                          '-c', 'xv5_transition', '--workers', str(workers), '-q'])
            figures[workers] = f = batch_figures(out, wall)
            rows.append((f'`fse estimate IN... --workers {workers}`', workers, wall, f"{f['fixed']:.1f}",
                         f"{1000 * f['gap']:.0f}" if f['gap'] == f['gap'] else '-'))
    print(f'load after: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}')
    print(f'\n{n} simulated XV-5 flights of {args.duration:g} s; one by one in one process, 1 BLAS thread: '
          f'{seq_work:.1f} s of work ({seq_work / n:.2f} s per flight), {seq_wall:.1f} s with the '
          f'interpreter; default BLAS threads: {work_threads / n:.2f} s per flight\n')
    print('| run | workers | wall s | flights per min | s per flight | vs one by one, 1 BLAS thread | '
          'fixed s | scheduler gap ms per flight |')
    print('| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |')
    for name, workers, wall, fixed, gap in rows:
        extra = (wall - seq_wall) / n
        print(f'| {name} | {workers} | {wall:.1f} | {60 * n / wall:.1f} | {wall / n:.2f} | '
              f'{extra:+.2f} s per flight | {fixed or "-"} | {gap or "-"} |')
    for workers, f in figures.items():
        print(f'\n--workers {workers}: mean runtime per flight on a worker {f["runtime"]:.2f} s, '
              f'largest peak memory of a worker during a flight {f["peak"]:.0f} MiB')
    return 0


if __name__ == '__main__':
    sys.exit(main())
