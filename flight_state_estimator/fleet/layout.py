"""Where a batch keeps its files in OUTDIR: the table's two files, the staging and journal folders.

``flights.parquet`` / ``flights.csv`` (the table), and, while a batch runs or after one stopped,
``.fse-fleet/`` with ``staging/<flight>/`` (a flight being worked on; left behind only when its worker
died) and ``rows/<flight>.json`` (rows finished but not yet in the table). Standard library only: the
planner, the workers and the table all use these names, and none of them imports another for them.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ['CSV_NAME', 'STATE_DIR', 'TABLE_NAME', 'journal_dir', 'staging_dir']

TABLE_NAME = 'flights.parquet'
CSV_NAME = 'flights.csv'
STATE_DIR = '.fse-fleet'


def staging_dir(out_dir: str | Path, flight: str) -> Path:
    """Where the worker writes flight ``flight`` before renaming it into place."""
    return Path(out_dir) / STATE_DIR / 'staging' / flight


def journal_dir(out_dir: str | Path) -> Path:
    """Where finished rows wait (one JSON file per flight) until the table is written."""
    return Path(out_dir) / STATE_DIR / 'rows'
