"""Many flights at once on Dask: `fse estimate IN... -o OUTDIR [--workers N | --scheduler ADDRESS]`.

A batch of logs (paths, globs, a list file; fsspec URLs as inputs) is estimated flight by flight, one
Dask task each, on a running cluster or on a LocalCluster on this machine (one code path); the
workers read the inputs and write the outputs, the client only gathers one row per flight into
``OUTDIR/flights.parquet`` (+ ``flights.csv``). Flights already in the table with the same input
digest and settings are skipped (a stopped batch resumes, a new batch appends); a failed flight is a
row with its error and never stops the others; a worker lost mid-flight is rerun elsewhere and leaves
no partial output. `fse fleet report flights.parquet -o trends.html` draws the trends.

Layout, in the order the data flows: ``planning`` (client: inputs, output paths, what OUTDIR holds) ->
``cluster`` (client: Dask, progress) -> ``flight`` (worker: one flight, with ``identity``: digests,
what a log says of itself) -> ``table`` (client: the Parquet / CSV table). Dask, distributed and
pyarrow are an optional extra (``pip install .[fleet]``), imported only when a batch runs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from .cluster import exit_code, run
from .planning import FleetPlan, FlightJob, check_outputs, expand_inputs, output_for, plan, stem

__all__ = ['FleetPlan', 'FlightJob', 'check_outputs', 'exit_code', 'expand_inputs', 'format_summary',
           'output_for', 'plan', 'run', 'stem']


def format_summary(rows: Sequence[Mapping[str, Any]]) -> str:
    """The summary for the terminal: one line per flight (flight, status, exit code, iterations, time,
    output), then the counts."""
    header = ('flight', 'status', 'exit', 'iterations', 'time (s)', 'output')
    lines = []
    for r in rows:
        status = str(r.get('status') or '-') + (' (skipped)' if r.get('skipped') else '')
        took = '-' if r.get('runtime') is None or r.get('skipped') else f"{r['runtime']:.1f}"
        iterations = '-' if r.get('iterations') is None else str(r['iterations'])
        lines.append((str(r['flight']), status, str(r.get('exit_code', '-')), iterations, took,
                      r.get('output') or '-'))
    widths = [max([len(h)] + [len(line[i]) for line in lines]) for i, h in enumerate(header)]
    text = ['  '.join(cell.ljust(w) for cell, w in zip(line, widths, strict=True)).rstrip()
            for line in (header, *lines)]
    counts = {s: sum(r.get('status') == s for r in rows)
              for s in ('converged', 'poor_fit', 'not_converged', 'diverged', 'failed')}
    skipped = sum(bool(r.get('skipped')) for r in rows)
    text.append(f'{len(rows)} flights: ' + ', '.join(f'{n} {s.replace("_", " ")}' for s, n in counts.items())
                + (f'; {skipped} of them skipped (estimated before with these settings)' if skipped else ''))
    return '\n'.join(text)
