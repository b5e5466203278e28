"""`fse export`: an output bag as tables for the analysis tools people use next (CSV, Parquet).

Three tables, each from the bag's own messages (``bagio.read_output``), SI units, ROS frames:

- ``states`` (FILE): one row per smoothed sample (the odometry): time, position (map ENU), attitude
  (ROS roll, pitch, yaw and the quaternion), inertial velocity (body FLU), bias-corrected rates, each
  with its standard deviation from the covariances, and latitude, longitude, altitude with their
  standard deviations where the bag has the geodetic trajectory (/fse/fix);
- ``wind`` (FILE_wind): one row per air-data sample: the wind (ENU) and, where the bag has them, the
  standard deviations;
- ``parameters`` (FILE_parameters): every parameter with value, standard errors, unit, free, truth.

``COLUMNS`` names every column with its unit; docs/usage.md lists them. CSV floats are written as the
shortest text that reads back to the same double; Parquet (pyarrow, the ``parquet`` extra) keeps each
column's unit in its field metadata. All files are staged beside the targets and renamed into place
when every one is complete.
"""

from __future__ import annotations

import csv
import datetime
import math
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import outputs as output_files
from .core.frames import ros_rpy_covariance
from .core.records import OutputSeries
from .errors import ConfigError, ReportError
from .files import replace_into

__all__ = ['COLUMNS', 'FORMATS', 'check_targets', 'export', 'export_targets', 'tables', 'units_markdown']

FORMATS = {'csv': '.csv', 'parquet': '.parquet'}
_EPOCH_LIKE = 1e9  # s: stamps past 2001 are taken as UTC (the utc column); smaller ones are not clock times

#: table -> column -> unit ('' for none). The order is the column order of the files.
COLUMNS: dict[str, dict[str, str]] = {
    'states': {
        't': 's', 'utc': 'ISO 8601',
        'x': 'm', 'y': 'm', 'z': 'm', 'sd_x': 'm', 'sd_y': 'm', 'sd_z': 'm',
        'roll': 'rad', 'pitch': 'rad', 'yaw': 'rad', 'sd_roll': 'rad', 'sd_pitch': 'rad', 'sd_yaw': 'rad',
        'qx': '', 'qy': '', 'qz': '', 'qw': '',
        'vx': 'm/s', 'vy': 'm/s', 'vz': 'm/s', 'sd_vx': 'm/s', 'sd_vy': 'm/s', 'sd_vz': 'm/s',
        'wx': 'rad/s', 'wy': 'rad/s', 'wz': 'rad/s', 'sd_wx': 'rad/s', 'sd_wy': 'rad/s', 'sd_wz': 'rad/s',
        'latitude': 'deg', 'longitude': 'deg', 'altitude': 'm', 'sd_east': 'm', 'sd_north': 'm', 'sd_up': 'm',
    },
    'wind': {'t': 's', 'utc': 'ISO 8601', 'east': 'm/s', 'north': 'm/s', 'up': 'm/s', 'sd_east': 'm/s',
             'sd_north': 'm/s', 'sd_up': 'm/s'},
    'parameters': {'name': '', 'value': 'unit', 'std_error': 'unit', 'std_error_cramer_rao': 'unit',
                   'std_error_coloured': 'unit', 'unit': '', 'free': '', 'true_value': 'unit'},
}


def export_targets(path: str | os.PathLike[str], fmt: str) -> dict[str, Path]:
    """table -> file: ``FILE`` for the states, ``FILE_wind`` and ``FILE_parameters`` beside it (same
    suffix). ConfigError for an unknown format or a FILE whose suffix is another format's."""
    if fmt not in FORMATS:
        raise ConfigError(f'--format {fmt}: use one of {", ".join(FORMATS)}')
    path = Path(os.path.abspath(path))
    suffix = FORMATS[fmt]
    if path.suffix.lower() in FORMATS.values() and path.suffix.lower() != suffix:
        raise ConfigError(f'{path}: a {fmt} export ends in {suffix}, not {path.suffix}; rename it or pass '
                          f'--format {next(f for f, s in FORMATS.items() if s == path.suffix.lower())}')
    stem = path.name[:-len(path.suffix)] if path.suffix.lower() == suffix else path.name
    return {'states': path.with_name(stem + suffix), 'wind': path.with_name(f'{stem}_wind{suffix}'),
            'parameters': path.with_name(f'{stem}_parameters{suffix}')}


def check_targets(targets: Mapping[str, Path], *, overwrite: bool = False,
                  inputs: Sequence[str] = ()) -> None:
    """Refuse, before reading the bag, files that cannot be written: on or inside an input (the bag
    exported), parent folder missing, existing files (without overwrite)."""
    tables_out = [output_files.target(output_files.TABLE, p) for p in targets.values()]
    output_files.check_relations(inputs, tables_out)
    parent = targets['states'].parent
    if not parent.is_dir():
        raise ReportError(f'{targets["states"]}: parent directory {parent} does not exist; create it first')
    existing = [str(p) for p in targets.values() if p.exists() or p.is_symlink()]
    if existing and not overwrite:
        raise ReportError(f'{", ".join(existing)}: exists already; choose another output or pass --overwrite')


def _sd(cov: np.ndarray) -> np.ndarray:
    return np.sqrt(np.maximum(np.diagonal(cov, axis1=-2, axis2=-1), 0.0))


def _utc(t: np.ndarray) -> list[str]:
    """ISO 8601 UTC of each stamp (microseconds), '' where the stamps are not clock times."""
    if not len(t) or float(np.min(t)) < _EPOCH_LIKE:
        return [''] * len(t)
    epoch = datetime.datetime(1970, 1, 1, tzinfo=datetime.timezone.utc)
    return [(epoch + datetime.timedelta(microseconds=round(float(s) * 1e6)))
            .isoformat(timespec='microseconds').replace('+00:00', 'Z') for s in t]


def _rpy(q: np.ndarray) -> np.ndarray:
    """ROS roll, pitch, yaw (intrinsic Z-Y-X, as tf2's getRPY) of (N, 4) xyzw quaternions."""
    x, y, z, w = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])


def tables(outputs: OutputSeries) -> dict[str, dict[str, Any]]:
    """The three tables as column name -> values (numpy arrays or lists), columns as ``COLUMNS``; the
    geodetic columns only when ``outputs.geodetic`` is set, the wind's sd only with its covariance."""
    o = outputs.odometry
    rpy = _rpy(o.orientation)
    sd_pose, sd_twist = _sd(o.pose_covariance), _sd(o.twist_covariance)
    sd_rpy = _sd(ros_rpy_covariance(rpy, o.pose_covariance[:, 3:6, 3:6]))
    states: dict[str, Any] = {'t': o.t, 'utc': _utc(o.t)}
    for j, axis in enumerate('xyz'):
        states[axis] = o.position[:, j]
    for j, axis in enumerate('xyz'):
        states[f'sd_{axis}'] = sd_pose[:, j]
    for j, angle in enumerate(('roll', 'pitch', 'yaw')):
        states[angle] = rpy[:, j]
    for j, angle in enumerate(('roll', 'pitch', 'yaw')):
        states[f'sd_{angle}'] = sd_rpy[:, j]
    for j, name in enumerate(('qx', 'qy', 'qz', 'qw')):
        states[name] = o.orientation[:, j]
    for prefix, values, offset in (('v', o.velocity, 0), ('w', o.angular_velocity, 3)):
        for j, axis in enumerate('xyz'):
            states[f'{prefix}{axis}'] = values[:, j]
        for j, axis in enumerate('xyz'):
            states[f'sd_{prefix}{axis}'] = sd_twist[:, offset + j]
    g = outputs.geodetic
    if g is not None:
        sd_geo = _sd(g.position_covariance)
        states.update(latitude=g.latitude, longitude=g.longitude, altitude=g.altitude, sd_east=sd_geo[:, 0],
                      sd_north=sd_geo[:, 1], sd_up=sd_geo[:, 2])
    wind: dict[str, Any] = {name: [] for name in ('t', 'utc', 'east', 'north', 'up')}
    if outputs.wind is not None:
        w = outputs.wind
        wind = {'t': w.t, 'utc': _utc(w.t), 'east': w.velocity[:, 0], 'north': w.velocity[:, 1],
                'up': w.velocity[:, 2]}
        if w.covariance is not None:
            sd = _sd(w.covariance)
            wind.update(sd_east=sd[:, 0], sd_north=sd[:, 1], sd_up=sd[:, 2])
    rows = outputs.parameters
    parameters = {'name': [r.name for r in rows], 'value': [float(r.value) for r in rows],
                  'std_error': [float(r.std_error) for r in rows],
                  'std_error_cramer_rao': [float(r.std_error_cramer_rao) for r in rows],
                  'std_error_coloured': [float(r.std_error_coloured) for r in rows],
                  'unit': [r.unit for r in rows], 'free': [bool(r.free) for r in rows],
                  'true_value': [None if r.true_value is None else float(r.true_value) for r in rows]}
    return {'states': states, 'wind': wind, 'parameters': parameters}


def _text(value: Any) -> str:
    if value is None:
        return ''
    if isinstance(value, (bool, np.bool_)):
        return 'true' if value else 'false'
    if isinstance(value, (float, np.floating)):
        return repr(float(value)) if math.isfinite(value) else ''
    return str(value)


def _write_csv(path: Path, table: Mapping[str, Any]) -> None:
    """One header row of column names, then the rows; floats as repr (exact round trip)."""
    columns = list(table)
    values = [table[c].tolist() if isinstance(table[c], np.ndarray) else list(table[c]) for c in columns]
    with path.open('w', newline='', encoding='utf-8') as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        writer.writerows([_text(v) for v in row] for row in zip(*values, strict=True))


def _write_parquet(path: Path, table: Mapping[str, Any], units: Mapping[str, str]) -> None:
    try:
        import pyarrow as pa  # the optional parquet extra, for this format only
        import pyarrow.parquet as pq
    except ImportError as err:
        raise ConfigError(f'--format parquet needs pyarrow ({err}): pip install '
                          '"flight_state_estimator[parquet]" (or pyarrow), or export --format csv') from err
    fields, arrays = [], []
    for name, values in table.items():
        array = pa.array(values if not isinstance(values, np.ndarray) else values)
        unit = units.get(name, '')
        fields.append(pa.field(name, array.type, metadata={'unit': unit} if unit else None))
        arrays.append(array)
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), str(path))


def export(outputs: OutputSeries, path: str | os.PathLike[str], fmt: str, *, overwrite: bool = False
           ) -> list[Path]:
    """Write the tables of ``outputs`` as ``fmt`` ('csv' or 'parquet') at ``export_targets(path)``;
    returns the files. Raises ConfigError (format, pyarrow missing) or ReportError (exit 4: existing
    files without overwrite, a write failure); nothing is left half-written."""
    targets = export_targets(path, fmt)
    check_targets(targets, overwrite=overwrite)
    data = tables(outputs)
    parent = targets['states'].parent
    try:
        staging = Path(tempfile.mkdtemp(prefix=f'.{targets["states"].name}.', suffix='.partial', dir=parent))
    except OSError as err:
        raise ReportError(f'Writing {targets["states"]}: cannot create a temporary directory: {err}') from err
    try:
        staged = []
        for name, target in targets.items():
            file = staging / target.name
            if fmt == 'csv':
                _write_csv(file, data[name])
            else:
                units = {c: COLUMNS[name].get(c, '') for c in data[name]}
                if name == 'parameters':  # the unit of those columns is each row's own
                    units = {c: ('see column unit' if u == 'unit' else u) for c, u in units.items()}
                _write_parquet(file, data[name], units)
            staged.append((file, target))
        for file, target in staged:
            replace_into(file, target, staging / f'.replaced-{target.name}')
    except OSError as err:
        raise ReportError(f'Writing {targets["states"]}: {" ".join(str(err).split())}') from err
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return list(targets.values())


def units_markdown(tables_: Sequence[str] = tuple(COLUMNS)) -> str:
    """The column tables of docs/usage.md (name, unit) for the given tables."""
    lines = []
    for name in tables_:
        lines.append(f'| {name} column | unit |\n| --- | --- |')
        lines += [f'| `{c}` | {u or "-"} |' for c, u in COLUMNS[name].items()]
    return '\n'.join(lines)
