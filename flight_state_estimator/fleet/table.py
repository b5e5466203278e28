"""The table of a fleet: one row per flight, ``OUTDIR/flights.parquet`` and the same as ``flights.csv``.

A row is a flat dict (JSON-able: the workers write it to the journal as it is). Fixed columns
(``COLUMNS``: name, pyarrow type, unit) come first, then the columns that depend on the config, all
float64: ``fit.<component>.<figure>`` (e.g. ``fit.pose.x.rms_sigma``), ``param.<name>`` and
``param.<name>.se`` (every parameter and its standard error, SI units and ROS frames as in the
output bag; 0 for a fixed one), ``wind.*``. A column that a row lacks is null in it. Each column's
unit is in the parquet schema (field metadata ``unit``), and the schema's ``fse`` entry says which
version wrote it. Both files are written in one ``outputs.Transaction`` (beside their targets, renamed
into place together), so a reader sees the old table or the new one, never half of one; a
flights.parquet without the fixed columns is not ours and never replaced.
"""

from __future__ import annotations

import contextlib
import datetime
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

from .. import __version__
from .. import outputs as output_files
from ..errors import BagError
from .extras import require
from .layout import CSV_NAME, TABLE_NAME, journal_dir

__all__ = ['COLUMNS', 'WIND_COLUMNS', 'clear_journal', 'journal_rows', 'previous_rows', 'read_rows',
           'read_table', 'to_arrow', 'write_table']

#: The fixed columns: (name, type, unit). Types: str, int, float, bool, time (UTC, microseconds).
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ('flight', 'str', ''),  # the key: the input's stem, also the name of OUTDIR/<flight>_estimate
    ('input', 'str', ''),
    ('input_sha256', 'str', ''),
    ('input_bytes', 'int', 'B'),
    ('vehicle', 'str', ''),
    ('start_time', 'time', 'UTC'),
    ('duration', 'float', 's'),
    ('imu_samples', 'int', ''),
    ('status', 'str', ''),
    ('exit_code', 'int', ''),
    ('message', 'str', ''),
    ('iterations', 'int', ''),
    ('cost', 'float', ''),
    ('condition_number', 'float', ''),
    ('fit_passed', 'bool', ''),
    ('fit_chi2_per_dof', 'float', ''),
    ('fit_worst', 'str', ''),
    ('fit_causes', 'str', ''),
    ('fit_remedy', 'str', ''),
    ('warnings', 'str', ''),
    ('output', 'str', ''),
    ('settings_sha256', 'str', ''),
    ('config', 'str', ''),
    ('batch', 'str', 'UTC'),
    ('fse_version', 'str', ''),
    ('worker', 'str', ''),
    ('runtime', 'float', 's'),
    ('peak_memory', 'float', 'MiB'),
    ('finished_at', 'time', 'UTC'),
)
#: The wind columns (air-mass velocity over ground over the air-data samples, ENU): name -> unit.
WIND_COLUMNS = {
    'wind.east': 'm/s',  # mean
    'wind.north': 'm/s',
    'wind.up': 'm/s',
    'wind.speed': 'm/s',  # horizontal speed of the mean wind
    'wind.from': 'deg',  # direction the mean wind blows from, clockwise from north
    'wind.std': 'm/s',  # rms of the horizontal wind about its mean (gusts, turbulence, a vortex)
}
_FIXED = {name: (kind, unit) for name, kind, unit in COLUMNS}


def _pa() -> ModuleType:
    return require('pyarrow')


def to_arrow(rows: Sequence[Mapping[str, Any]], units: Mapping[str, str] | None = None) -> Any:
    """The rows as a pyarrow Table: fixed columns, then fit.*, param.*, wind.* in order of appearance.

    units: unit per dynamic column (``param.<name>``), kept in the field metadata.
    """
    pa = _pa()
    types = {'str': pa.string(), 'int': pa.int64(), 'float': pa.float64(), 'bool': pa.bool_(),
             'time': pa.timestamp('us', tz='UTC')}
    names = [name for name, _, _ in COLUMNS]
    extra: dict[str, None] = {}
    for prefix in ('fit.', 'param.', 'wind.'):
        for row in rows:
            extra.update((k, None) for k in row if k.startswith(prefix) and k not in _FIXED)
    fields, arrays = [], []
    for name in names + list(extra):
        kind, unit = _FIXED.get(name, ('float', (units or {}).get(name, WIND_COLUMNS.get(name, ''))))
        fields.append(pa.field(name, types[kind], metadata={'unit': unit}))
        arrays.append(pa.array([_cell(row.get(name), kind) for row in rows], type=types[kind]))
    marker = {output_files.MARKER_KEY: f'flights table written by flight_state_estimator {__version__}'}
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=marker))


def _cell(value: Any, kind: str) -> Any:
    if value is None:
        return None
    if kind == 'time':
        return value if isinstance(value, datetime.datetime) else datetime.datetime.fromisoformat(value)
    if kind == 'float':
        return float(value)
    if kind == 'int':
        return int(value)
    return value


def write_table(out_dir: str | Path, rows: Sequence[Mapping[str, Any]]) -> list[Path]:
    """Write ``flights.parquet`` and ``flights.csv`` into OUTDIR, both or neither; returns both paths.

    The caller holds the batch's ``outputs.Claim`` (``cluster.run``), or OUTDIR is its own (tests).
    """
    pa = _pa()
    import pyarrow.csv
    import pyarrow.parquet

    units: dict[str, str] = {}
    for row in rows:
        units.update(row.get('_units') or {})
    table = to_arrow(rows, units)
    root = Path(out_dir)
    files = [(output_files.target(output_files.TABLE, root / TABLE_NAME), pyarrow.parquet.write_table),
             (output_files.target(output_files.TABLE, root / CSV_NAME), pyarrow.csv.write_csv)]
    with output_files.Transaction(overwrite=True) as tx:
        try:
            for target, write in files:
                write(table, tx.stage(target))
        except (OSError, pa.ArrowException) as err:
            raise BagError(f'Writing {root / TABLE_NAME}: {" ".join(str(err).split())}') from err
        tx.commit()
    return [target.path for target, _ in files]


def read_table(path: str | Path) -> Any:
    """A flights.parquet as a pyarrow Table; BagError naming it when it cannot be read."""
    _pa()
    import pyarrow.parquet

    try:
        return pyarrow.parquet.read_table(path)
    except (OSError, ValueError) as err:  # ArrowInvalid is a ValueError
        raise BagError(f'{path}: cannot read the flights table: {" ".join(str(err).split())}') from err


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a flights.parquet, units of the dynamic columns under ``_units``; BagError for a
    Parquet file that is not a flights table (a fixed column missing)."""
    table = read_table(path)
    missing = [name for name in _FIXED if name not in table.column_names]
    if missing:
        raise BagError(f'{path}: not a flights table of fse (no column {missing[0]!r}); remove it yourself '
                       'or give another table or OUTDIR')
    units = {f.name: (f.metadata or {}).get(b'unit', b'').decode() for f in table.schema
             if f.name not in _FIXED}
    rows = table.to_pylist()
    for row in rows:
        row['_units'] = units
    return rows


def previous_rows(out_dir: str | Path) -> dict[str, dict[str, Any]]:
    """The rows OUTDIR holds, by flight: its table, updated with the journal of a batch that stopped."""
    root = Path(out_dir)
    rows: dict[str, dict[str, Any]] = {}
    if (root / TABLE_NAME).is_file():
        rows.update((r['flight'], r) for r in read_rows(root / TABLE_NAME))
    for row in journal_rows(root):
        rows.pop(row['flight'], None)
        rows[row['flight']] = row
    return rows


def journal_rows(out_dir: str | Path) -> Iterable[dict[str, Any]]:
    """The rows in OUTDIR's journal (finished, not yet in the table), oldest first."""
    folder = journal_dir(out_dir)
    if not folder.is_dir():
        return []
    files = sorted(folder.glob('*.json'), key=lambda p: p.stat().st_mtime_ns)
    rows = []
    for path in files:
        try:
            rows.append(json.loads(path.read_text()))
        except (OSError, ValueError):  # a row is renamed into place whole; anything else is not ours
            continue
    return rows


def clear_journal(out_dir: str | Path, flights: Iterable[str]) -> None:
    """Remove the journal rows of ``flights`` (they are in the table now), and empty state folders."""
    folder = journal_dir(out_dir)
    for flight in flights:
        with contextlib.suppress(FileNotFoundError):
            (folder / f'{flight}.json').unlink()
    for empty in (folder, folder.parent / 'staging', folder.parent):
        with contextlib.suppress(OSError):  # not empty (a flight still being written) or absent
            empty.rmdir()
