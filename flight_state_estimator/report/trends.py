"""`fse fleet report flights.parquet -o trends.html`: what a season of flights says about its instruments.

From the table of `fse estimate IN... -o OUTDIR` (``fleet.table``): every instrument parameter (IMU
biases, scale factors and misalignments, the biases, calibration and delays of the other sources)
against the flight's date with its standard error as error bar, one colour per vehicle; the fit
quality of every flight (residual rms in sigmas per component, the worst marked, the gate's verdict
when the estimate has one); the mean wind of every flight and its spread. Plain matplotlib (Agg) in
the flight report's style; one self-contained HTML page and its PNGs in ``trends_files/``, written
as the flight report is (``outputs``: not onto the table, only our own replaced, locked, both files
or neither). A table without start times (boot-time clocks) is drawn against
the flights' order in the table instead of the date.
"""

from __future__ import annotations

import base64
import datetime
import functools
import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from html import escape
from pathlib import Path
from typing import Any

import matplotlib
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .. import outputs as output_files
from ..errors import ConfigError, ReportError
from ..fleet.table import read_rows
from ..progress import Progress
from .figures import STYLE, WIDTH
from .html import _CSS, _table
from .writer import HTML_SUFFIXES, _png, figure_dir

__all__ = ['GROUPS', 'TrendData', 'collect', 'write_trends']

DEG = 180.0 / math.pi
ESTIMATED = ('converged', 'not_converged', 'diverged', 'poor_fit')
#: Figures of instrument parameters: (name, title, pattern of the parameter names), in report order.
GROUPS = (
    ('gyro_bias', 'Gyro biases', r'gyro_bias_[xyz]'),
    ('accel_bias', 'Accelerometer biases', r'accel_bias_[xyz]'),
    ('gyro_scale', 'Gyro scale factors', r'gyro_scale_[xyz]'),
    ('accel_scale', 'Accelerometer scale factors', r'accel_scale_[xyz]'),
    ('gyro_misalignment', 'Gyro misalignments', r'gyro_misalignment_\w+'),
    ('accel_misalignment', 'Accelerometer misalignments', r'accel_misalignment_\w+'),
    ('attitude_bias', 'Attitude source biases and misalignment',
     r'pose_(roll|pitch|yaw)_bias|pose_misalignment_[xyz]'),
    ('position_bias', 'Position source biases', r'pose_position_bias_[xyz]'),
    ('air_data', 'Air-data calibration', r'air_data_(?!delay)\w+'),
    ('platform_drift', 'Platform drift', r'platform_drift_[xyz]'),
    ('delays', 'Time delays', r'\w*delay'),
)
#: Parameters that describe the flight, not an instrument: initial conditions and the constant wind.
_NOT_INSTRUMENTS = re.compile(r'(x|y|z|vx|vy|vz|roll|pitch|yaw)0|wind_[xyz]')
_NAMED_TICKS = 30  # at most this many flights drawn in table order get their names on the axis
_STATUS_COLOURS = {'converged': 'C0', 'poor_fit': 'C1', 'not_converged': 'C3', 'diverged': 'C3'}


@dataclass
class TrendData:
    """The table prepared for drawing: estimated flights with their x value (date or order)."""

    rows: list[dict[str, Any]]
    estimated: list[dict[str, Any]]
    x: list[Any]  # per estimated row: its start (datetime, UTC) or its position in the table
    by_date: bool
    vehicles: list[str]
    groups: list[tuple[str, str, list[str]]]  # (name, title, parameter names with a free estimate)
    units: dict[str, str]
    notes: list[str] = field(default_factory=list)


def collect(rows: Sequence[Mapping[str, Any]]) -> TrendData:
    """Sort the flights by date (or keep the table order), find the instrument parameters estimated."""
    flights = [dict(r) for r in rows]
    estimated = [r for r in flights if r.get('status') in ESTIMATED]
    starts = [r.get('start_time') for r in estimated]
    by_date = bool(estimated) and None not in starts and len(set(starts)) == len(starts)
    if by_date:
        estimated.sort(key=lambda r: r['start_time'])
        x = [r['start_time'] for r in estimated]
    else:
        x = [i + 1 for i, _ in enumerate(estimated)]
    units = dict((rows[0].get('_units') or {}) if rows else {})
    free = [name[len('param.'):-len('.se')] for name in _columns(rows)
            if name.startswith('param.') and name.endswith('.se')
            and any((r.get(name) or 0.0) > 0.0 for r in estimated)]
    groups, placed = [], set()
    for key, title, pattern in GROUPS:
        names = [n for n in free if re.fullmatch(pattern, n) and n not in placed]
        placed.update(names)
        if names:
            groups.append((key, title, names))
    rest = [n for n in free if n not in placed and not _NOT_INSTRUMENTS.fullmatch(n)]
    for i in range(0, len(rest), 6):
        groups.append((f'other_{i // 6 + 1}', 'Other instrument parameters', rest[i:i + 6]))
    vehicles = sorted({_vehicle(r) for r in estimated})
    data = TrendData(flights, estimated, x, by_date, vehicles, groups, units)
    data.notes = _notes(data)
    return data


def _notes(data: TrendData) -> list[str]:
    notes = []
    failed = [r for r in data.rows if r.get('status') not in ESTIMATED]
    if failed:
        notes.append(f'{len(failed)} of {len(data.rows)} flights have no estimate (failed); the table below '
                     'lists them with their error.')
    settings = {r.get('settings_sha256') for r in data.estimated}
    if len(settings) > 1:
        notes.append(f'The flights were estimated with {len(settings)} different settings (settings_sha256): '
                     'compare like with like.')
    if data.estimated and not data.by_date:
        notes.append('Some flights have no start time (their clock counts from boot) or share one: the '
                     'figures show the flights in table order instead of by date.')
    return notes


def _columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    seen: dict[str, None] = {}
    for r in rows:
        seen.update((k, None) for k in r)
    return list(seen)


def _vehicle(row: Mapping[str, Any]) -> str:
    return str(row.get('vehicle') or '(vehicle unknown)')


def _display(unit: str) -> tuple[float, str]:
    """Scale and unit to draw a value in: angles in deg, rates in deg/s, as the flight report."""
    if unit == 'rad':
        return DEG, 'deg'
    if unit == 'rad/s':
        return DEG, 'deg/s'
    return 1.0, '' if unit in ('', '-') else unit


# --------------------------------------------------------------------------------------------- figures


@dataclass(frozen=True)
class TrendFigure:
    """One figure of the page: file name (without .png), title, caption, and the figure itself."""

    name: str
    title: str
    caption: str


def build(data: TrendData,
          progress: Callable[[int, int], None] | None = None) -> list[tuple[TrendFigure, Figure]]:
    """Every figure, in page order."""
    makers: list[tuple[str, Callable[[TrendData], tuple[TrendFigure, Figure] | None]]] = [
        (key, functools.partial(_parameters, key=key, title=title, names=names))
        for key, title, names in data.groups]
    makers += [('fit', _fit), ('wind', _wind)]
    out = []
    with matplotlib.rc_context(STYLE):
        for i, (_, make) in enumerate(makers):
            made = make(data)
            if made is not None:
                out.append(made)
            if progress is not None:
                progress(i + 1, len(makers))
    return out


def _figure(rows: int, height: float = 1.7) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=(WIDTH, 1.25 + height * rows))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    fig.subplots_adjust(left=0.1, right=0.8, top=1 - 0.3 / fig.get_figheight(),
                        bottom=0.95 / fig.get_figheight(), hspace=0.45)
    return fig, list(axes)


def _x_axis(data: TrendData, ax: Axes) -> None:
    if data.by_date:
        ax.set_xlabel('flight start, UTC')
        for label in ax.get_xticklabels():
            label.set_rotation(20)
            label.set_horizontalalignment('right')
    else:
        ax.set_xlabel('flight (order in the table)')
        if len(data.x) <= _NAMED_TICKS:
            ax.set_xticks(data.x, [str(r.get('flight')) for r in data.estimated], rotation=30, ha='right')


def _per_vehicle(data: TrendData) -> list[tuple[str, list[int]]]:
    """(vehicle, indices into data.estimated), in vehicle order."""
    return [(v, [i for i, r in enumerate(data.estimated) if _vehicle(r) == v]) for v in data.vehicles]


def _legend(ax: Axes) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles[:12], labels[:12], loc='upper left', bbox_to_anchor=(1.01, 1.0), frameon=False)


def _parameters(data: TrendData, key: str, title: str, names: list[str]) -> tuple[TrendFigure, Figure]:
    """One axis per parameter: value +/- standard error per flight, a line per vehicle."""
    fig, axes = _figure(len(names))
    for ax, name in zip(axes, names):
        scale, unit = _display(data.units.get(f'param.{name}', ''))
        for j, (vehicle, idx) in enumerate(_per_vehicle(data)):
            rows = [(data.x[i], data.estimated[i]) for i in idx]
            pts = [(x, r[f'param.{name}'] * scale, (r.get(f'param.{name}.se') or 0.0) * scale,
                    r.get('status') == 'converged') for x, r in rows if r.get(f'param.{name}') is not None]
            if not pts:
                continue
            colour = f'C{j % 10}'
            xs, vs, ses, good = zip(*pts)
            ax.errorbar(xs, vs, yerr=ses, fmt='-', lw=0.8, capsize=2.5, color=colour, label=vehicle)
            for trusted, face in ((True, colour), (False, 'white')):
                chosen = [(x, v) for x, v, g in zip(xs, vs, good) if g is trusted]
                if chosen:
                    ax.plot(*zip(*chosen), 'o', ms=3.6, mec=colour, mfc=face, zorder=3)
        ax.set_title(name, loc='left')
        ax.set_ylabel(unit or '-')
    _legend(axes[0])
    _x_axis(data, axes[-1])
    caption = ('Each point is one flight\'s estimate with its standard error (+/- 1 se); one colour and '
               'line per vehicle; an open marker: the flight did not converge or its fit was poor, so its '
               'error bar does not hold. A drift shows as a trend along a line; a jump larger than the '
               'error bars as a change of the instrument.')
    return TrendFigure(key, title, caption), fig


def _fit(data: TrendData) -> tuple[TrendFigure, Figure] | None:
    """Residual rms in sigmas per component and flight; the worst marked by status."""
    components = sorted({k[len('fit.'):-len('.rms_sigma')] for r in data.estimated for k in r
                         if _component_rms(k) and r.get(k) is not None})
    if not components:
        return None
    fig, (ax,) = _figure(1, height=2.6)
    for c in components:
        pts = [(x, r.get(f'fit.{c}.rms_sigma')) for x, r in zip(data.x, data.estimated)]
        pts = [(x, v) for x, v in pts if v is not None]
        ax.plot(*zip(*pts), '.', ms=3, color='0.65')
    for status in ESTIMATED:
        marks = [(x, _worst(r), r.get('fit_passed')) for x, r in zip(data.x, data.estimated)
                 if r.get('status') == status and _worst(r) is not None]
        if not marks:
            continue
        colour = _STATUS_COLOURS[status]
        for passed, face in ((True, colour), (None, colour), (False, 'none')):
            chosen = [(x, v) for x, v, p in marks if p is passed]
            if chosen:
                gate = {True: ', gate passed', False: ', gate failed', None: ''}[passed]
                label = status.replace('_', ' ') + gate
                ax.plot(*zip(*chosen), 'o', ms=5, mec=colour, mfc=face, label=label)
    ax.plot([], [], '.', ms=3, color='0.65', label='each component')
    ax.axhline(1.0, color='k', lw=0.8, ls='--', label='rms = sigma')
    ax.set_ylabel('residual rms / sigma')
    ax.set_title('fit quality per flight', loc='left')
    _legend(ax)
    _x_axis(data, ax)
    caption = ('Residual rms divided by the configured sigma, per fitted component (grey) and for the worst '
               'component of each flight (coloured by status; open: the fit-quality gate failed). Near 1: '
               'the measurements fit as well as their noise says; well above: a wrong sigma or a model '
               'error.')
    return TrendFigure('fit', 'Fit quality', caption), fig


def _component_rms(column: str) -> bool:
    """A ``fit.<component>.rms_sigma`` column (not one of the continuity defects)."""
    return (column.startswith('fit.') and column.endswith('.rms_sigma')
            and not column.startswith('fit.defects.'))


def _worst(row: Mapping[str, Any]) -> float | None:
    values = [v for k, v in row.items() if _component_rms(k) and v is not None]
    return max(values) if values else None


def _wind(data: TrendData) -> tuple[TrendFigure, Figure] | None:
    """Mean wind speed (spread as error bar) and direction per flight."""
    if not any(r.get('wind.speed') is not None for r in data.estimated):
        return None
    fig, (speed, direction) = _figure(2)
    for j, (vehicle, idx) in enumerate(_per_vehicle(data)):
        rows = [(data.x[i], data.estimated[i]) for i in idx
                if data.estimated[i].get('wind.speed') is not None]
        if not rows:
            continue
        xs = [x for x, _ in rows]
        spread = [r.get('wind.std') or 0.0 for _, r in rows]
        speed.errorbar(xs, [r['wind.speed'] for _, r in rows], yerr=spread, fmt='o', ms=3.5, capsize=2.5,
                       color=f'C{j % 10}', label=vehicle)
        direction.plot(xs, [r['wind.from'] for _, r in rows], 'o', ms=3.5, color=f'C{j % 10}')
    speed.set_ylabel('m/s')
    speed.set_title('mean horizontal wind speed (error bar: rms spread about the mean over the flight)',
                    loc='left')
    direction.set_ylabel('deg')
    direction.set_ylim(0.0, 360.0)
    direction.set_yticks([0, 90, 180, 270, 360])
    direction.set_title('direction the mean wind blows from (clockwise from north)', loc='left')
    _legend(speed)
    _x_axis(data, direction)
    caption = ('The air-mass velocity over ground (air data minus the inertial velocity, ENU) averaged over '
               'each flight. The error bar is the wind\'s spread over the flight (gusts, turbulence), not '
               'an uncertainty; a constant wind estimated as parameters (wind_x/y/z) is in the table.')
    return TrendFigure('wind', 'Wind per flight', caption), fig


# --------------------------------------------------------------------------------------------- page


def write_trends(table: str | Path, output: str | Path, *, overwrite: bool = False,
                 progress: Progress | None = None) -> list[Path]:
    """Read ``table`` (flights.parquet), write the HTML page ``output`` and its PNGs; returns the paths."""
    if Path(output).suffix.lower() not in HTML_SUFFIXES:
        raise ConfigError(f'{output}: the fleet report is an HTML page: give a path ending in .html')
    targets = [output_files.target(output_files.REPORT, output),
               output_files.target(output_files.FIGURES, figure_dir(output))]
    output_files.check_plan([table], targets, overwrite=overwrite)
    if not Path(table).is_file():
        raise ReportError(f'{table}: no such table (give OUTDIR/flights.parquet of `fse estimate IN... -o '
                          'OUTDIR`)')
    rows = read_rows(table)
    if not rows:
        raise ReportError(f'{table}: the table has no flights')
    try:
        data = collect(rows)
        task = progress.task(f'report {output}', 'figures') if progress is not None else None
        figures = build(data, task.update if task is not None else None)
    except ImportError as err:
        raise ReportError(f'the report needs matplotlib ({err}); install it: pip install "matplotlib>=3.8,<4"'
                          ) from err
    pngs = [(spec, _png(fig)) for spec, fig in figures]
    if task is not None:
        task.close('')
    page = render_html(data, pngs, {'table': str(table), 'generated': _now()})
    with output_files.Claim(targets), output_files.Transaction(overwrite=overwrite) as tx:
        output_files.check_plan([table], targets, overwrite=overwrite)  # again, under the lock
        try:
            tx.stage(targets[0]).write_text(page, encoding='utf-8')
            folder = tx.stage(targets[1])
            folder.mkdir()
            for spec, png in pngs:
                (folder / f'{spec.name}.png').write_bytes(png)
            (folder / output_files.FIGURES_MARKER).write_text('report figures by flight_state_estimator\n')
        except OSError as err:
            raise ReportError(f'Writing {output}: {" ".join(str(err).split())}') from err
        written = tx.commit()
    return [Path(os.path.abspath(t.given)) for t in written]


def render_html(data: TrendData, figures: Sequence[tuple[TrendFigure, bytes]],
                info: Mapping[str, str]) -> str:
    """The page: header, notes, figures, the table of flights."""
    meta = ' &middot; '.join(f'{escape(k)}: <code>{escape(v)}</code>' for k, v in info.items())
    counts = ', '.join(f'{sum(r.get("status") == s for r in data.rows)} {s.replace("_", " ")}'
                       for s in (*ESTIMATED, 'failed'))
    notes = ''.join(f'<p class="note">{escape(n)}</p>' for n in data.notes)
    figs = []
    for i, (spec, png) in enumerate(figures, 1):
        b64 = base64.b64encode(png).decode('ascii')
        title = escape(spec.title)
        figs.append(f'<figure id="{spec.name}"><img src="data:image/png;base64,{b64}" alt="{title}">'
                    f'<figcaption><b>Fig. {i}. {title}.</b> {escape(spec.caption)}</figcaption></figure>')
    head = ['flight', 'vehicle', 'start (UTC)', 'duration s', 'status', 'worst fit', 'rms / sigma',
            'wind m/s', 'from deg', 'message']
    body = [[r.get('flight', ''), r.get('vehicle') or '', _when(r.get('start_time')),
             _num(r.get('duration'), '.1f'), r.get('status', ''), r.get('fit_worst') or '',
             _num(_worst(r), '.2f'), _num(r.get('wind.speed'), '.2f'), _num(r.get('wind.from'), '.0f'),
             r.get('message') or ''] for r in data.rows]
    flights = _table(head, body, ['name', 'text', 'text', '', 'text', 'text', '', '', '', 'text'])
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="generator" content="flight_state_estimator">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>Fleet trends: {escape(info.get('table', ''))}</title><style>{_CSS}</style></head>
<body>
<h1>Fleet trends</h1>
<p class="meta">{meta}</p>
<p>{len(data.rows)} flights ({escape(counts)}); vehicles: {escape(', '.join(data.vehicles) or 'none')}.</p>
{notes}
<h2 id="figures">Figures</h2>
{''.join(figs)}
<h2 id="flights">Flights</h2>
{flights}
</body></html>
"""


def _when(value: Any) -> str:
    return value.strftime('%Y-%m-%d %H:%M:%S') if isinstance(value, datetime.datetime) else ''


def _num(value: Any, spec: str) -> str:
    return format(value, spec) if isinstance(value, (int, float)) and math.isfinite(value) else ''


def _now() -> str:
    return datetime.datetime.now().astimezone().strftime('%Y-%m-%d %H:%M %Z')
