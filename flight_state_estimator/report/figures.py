"""The report's figures, after the paper's Figs. 2-6: matplotlib, Agg canvas, no pyplot.

Each builder takes ``data.ReportData`` and returns a ``Figure`` or None when it has nothing to show.
Conventions as in the paper: estimated states are solid lines, measurements small open circles, and a
state that was not measured is drawn as estimated only; every estimated time history carries its
+/- 1 sigma band (from the output covariances). Time is seconds from the start of the estimated
window, with that start as bag time (and UTC, with a UTC clock along the top, when the stamps are clock
times); angles are in degrees; frames are ROS ones (ENU, body FLU). Each caption is written from what
the flight had (``FigureSpec.caption`` may be a function of the data; ``build`` resolves it).

One of the three modules that import matplotlib (with ``pdf`` and ``trends``); ``report.writer`` imports
them when a report is written, ``cli`` imports ``trends`` for `fse fleet report`.
"""

from __future__ import annotations

import datetime
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, cast

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

from ..core.solver import status_of
from .data import DEG, Channel, ReportData

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType  # matplotlib >= 3.9; only mypy reads it

__all__ = ['FIGURES', 'FigureSpec', 'STYLE', 'build']

STYLE: dict[RcKeyType, Any] = {
    'font.size': 8.5, 'axes.titlesize': 9, 'axes.labelsize': 8.5, 'legend.fontsize': 7.5,
    'axes.grid': True, 'grid.alpha': 0.3, 'lines.linewidth': 1.1, 'savefig.dpi': 100,
    'figure.dpi': 100, 'axes.spines.top': False, 'axes.spines.right': False,
    'axes.titley': 1.0, 'axes.titlepad': 4.0,  # fixed: placing titles automatically re-measures the axes
}
WIDTH = 8.0  # in
_MARKERS = 400  # most measured points drawn per component (every k-th beyond, as the legend says)
_LINE_POINTS = 20000  # most points of an estimated line
# artist keyword sets (matplotlib types each keyword separately; a dict of them is Any to it)
_EST: dict[str, Any] = dict(color='C0', lw=1.2, label='estimated')
_MEAS: dict[str, Any] = dict(ls='none', marker='o', ms=2.6, mfc='none', mec='k', mew=0.55, label='measured')
_SHADE: dict[str, Any] = dict(color='0.85', alpha=0.6, lw=0)
_BAND: dict[str, Any] = dict(color='C0', alpha=0.22, lw=0, label='+/- 1 sigma')
_EPOCH_LIKE = 1e9  # s: stamps past 2001 are clock times (UTC); smaller ones a simulation's or a rig's


@dataclass(frozen=True)
class FigureSpec:
    """One figure of the report: file name (without .png), title, caption (text, or a function of the
    ``ReportData`` that writes it from what the flight had), builder."""

    name: str
    title: str
    caption: str | Callable[[ReportData], str]
    build: Callable[[ReportData], Figure | None]

    def caption_for(self, data: ReportData) -> str:
        return self.caption(data) if callable(self.caption) else self.caption


def _new_figure(height: float) -> Figure:
    """An Agg figure ``height`` in tall (fixed margins: constrained layout would double the drawing time)."""
    fig = Figure(figsize=(WIDTH, height))
    FigureCanvasAgg(fig)
    return fig


def _margins(fig: Figure, *, left: float = 0.8, top: float = 0.3, bottom: float = 0.5, gap: float = 0.55,
             rows: int = 1) -> None:
    """Margins and the gap between rows in inches (titles sit in the gap above each axis)."""
    height = fig.get_figheight()
    axes_height = (height - top - bottom - gap * (rows - 1)) / rows
    fig.subplots_adjust(left=left / WIDTH, right=1.0 - 0.15 / WIDTH, top=1.0 - top / height,
                        bottom=bottom / height, hspace=gap / axes_height)


def _figure(rows: int, height: float = 1.9) -> tuple[Figure, list[Axes]]:
    """``rows`` axes of ``height`` in each, one above the other, sharing the time axis."""
    fig = _new_figure(0.8 + height * rows)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    _margins(fig, rows=rows)
    return fig, list(axes)


def _thin(n: int, limit: int) -> slice:
    return slice(None, None, max(1, math.ceil(n / limit)))


def _every(k: slice) -> str:
    return f', 1 in {k.step} shown' if k.step and k.step > 1 else ''


def _shade(ax: Axes, spans: Sequence[Sequence[float]], t0: float, label: str | None = None) -> None:
    for i, (start, end) in enumerate(spans):
        ax.axvspan(start - t0, end - t0, label=label if i == 0 else None, **_SHADE)


def utc_text(t: float) -> str:
    """A stamp as UTC date and time, to the millisecond ('' when the stamps are not clock times)."""
    if t < _EPOCH_LIKE:
        return ''
    moment = datetime.datetime.fromtimestamp(t, tz=datetime.timezone.utc)
    return moment.strftime('%Y-%m-%d %H:%M:%S.%f')[:-3] + ' UTC'


def _time_axis(axes: Sequence[Axes], data: ReportData) -> None:
    """Seconds from the start of the estimate at the bottom, that start as bag time (and UTC) in the
    label; with clock stamps also the UTC time of day along the top of the first axis."""
    utc = utc_text(data.t0)
    start = f'bag time {data.t0:.3f} s' + (f' = {utc}' if utc else '')
    axes[-1].set_xlabel(f'time from the start of the estimate, s (start: {start})')
    if utc:
        top = axes[0].secondary_xaxis('top')
        top.xaxis.set_major_formatter(FuncFormatter(lambda x, _: datetime.datetime.fromtimestamp(
            data.t0 + x, tz=datetime.timezone.utc).strftime('%H:%M:%S')))
        top.tick_params(labelsize=6.5, pad=1)
        top.set_xlabel('UTC', fontsize=6.5, labelpad=1, loc='right')
        fig = cast(Figure, axes[0].figure)  # Figure | SubFigure to matplotlib; the report has no subfigures
        _room_on_top(fig, _UTC_ROOM)
        above = 1.0 + _UTC_ROOM / (axes[0].get_position().height * fig.get_figheight())
        first = axes[0]
        for title in (first.title, getattr(first, '_left_title', None), getattr(first, '_right_title', None)):
            if title is not None:  # the left and right titles have no public accessor
                title.set_y(above)


_UTC_ROOM = 0.22  # in: the UTC tick labels above the first axis, between it and its title


def _room_on_top(fig: Figure, room: float) -> None:
    """``room`` in more above the axes: the figure grows, the axes keep their size."""
    height = fig.get_figheight()
    top, bottom = fig.subplotpars.top * height, fig.subplotpars.bottom * height
    fig.set_figheight(height + room)
    fig.subplots_adjust(top=top / (height + room), bottom=bottom / (height + room))


def _band(ax: Axes, t: np.ndarray, centre: np.ndarray, sigma: np.ndarray | None, scale: float) -> str:
    """The +/- 1 sigma band around ``centre``; returns a title note on its size ('' without sigma)."""
    if sigma is None or not sigma.size:
        return ''
    ax.fill_between(t, (centre - sigma) * scale, (centre + sigma) * scale, **_BAND, zorder=2)
    low, high = float(np.min(sigma)) * scale, float(np.max(sigma)) * scale
    return f'; sigma {low:.2g}' + (f'-{high:.2g}' if high > 1.05 * low else '')


def _channel_axes(data: ReportData, channels: list[Channel], what: str, shade: dict | None = None) -> Figure:
    """One axis per component: estimate (line, +/- 1 sigma band) and measurements (circles)."""
    fig, axes = _figure(len(channels))
    t = data.t - data.t0
    line = _thin(t.size, _LINE_POINTS)
    for ax, ch in zip(axes, channels):
        spans = (shade or {}).get(ch.key, [])
        _shade(ax, spans, data.t0, 'not fitted (zero weight)')
        ax.plot(t[line], ch.estimate[line] * ch.scale, **_EST, zorder=3)
        size = _band(ax, t[line], ch.estimate[line], None if ch.sigma is None else ch.sigma[line], ch.scale)
        status = 'estimated only (not measured)'
        if ch.measured is not None and ch.meas_t is not None:
            k = _thin(ch.meas_t.size, _MARKERS)
            label = ('measured' if ch.fitted else f'{what} (not fitted)') + _every(k)
            ax.plot(ch.meas_t[k] - data.t0, ch.measured[k] * ch.scale, **{**_MEAS, 'label': label})
            status = 'measured and fitted' if ch.fitted else f'{what}, not fitted'
        elif ch.fitted:
            status = 'fitted (measurements: give --input)'
        ax.set_ylabel(f'{ch.label}, {ch.unit}')
        ax.set_title(f'{ch.label}: {status}{size and f"{size} {ch.unit}"}', loc='left')
        ax.legend(loc='best', frameon=False)
    _time_axis(axes, data)
    return fig


def positions(data: ReportData) -> Figure:
    return _channel_axes(data, data.positions, 'position')


def attitude(data: ReportData) -> Figure:
    return _channel_axes(data, data.attitude, 'attitude')


def velocities(data: ReportData) -> Figure:
    return _channel_axes(data, data.velocities, 'air data', shade=data.zero_weight)


def residuals(data: ReportData) -> Figure | None:
    """Residuals eps = measured - estimated - bias per fitted component with the +/- sigma band."""
    if not data.residuals:
        return None
    fig, axes = _figure(len(data.residuals), height=1.35)
    for ax, r in zip(axes, data.residuals):
        t, v = r.t - data.t0, r.value * r.scale
        ax.axhspan(-r.sigma * r.scale, r.sigma * r.scale, color='C2', alpha=0.18, lw=0, label='+/- sigma')
        k = _thin(t.size, 4 * _MARKERS)
        w = r.weighted[k]
        ax.plot(t[k][w], v[k][w], '.', ms=2.5, color='C0', label='residual')
        if (~w).any():
            ax.plot(t[k][~w], v[k][~w], '.', ms=2.5, color='0.6', label='zero weight (not fitted)')
        fitted = r.value[r.weighted]
        rms = float(np.sqrt(np.mean(fitted ** 2))) * r.scale if fitted.size else float('nan')
        ax.set_title(f'{r.key}: rms {rms:.3g} {r.unit}, sigma {r.sigma * r.scale:.3g} {r.unit}', loc='left')
        ax.set_ylabel(r.unit)
        if r.weighted.any():
            lim = max(4.0 * r.sigma, 1.3 * float(np.max(np.abs(r.value[r.weighted])))) * r.scale
            ax.set_ylim(-lim, lim)
    axes[0].legend(loc='upper right', frameon=False, ncol=3)
    _time_axis(axes, data)
    return fig


def wind(data: ReportData) -> Figure | None:
    """Wind / turbulence (air-mass velocity over ground, ENU) against time (paper Figs. 4-6)."""
    if data.wind is None or data.wind_t is None:
        return None
    fig, axes = _figure(3, height=1.6)
    spans = _air_data_spans(data)
    t = data.wind_t - data.t0
    for j, (ax, name) in enumerate(zip(axes, ('east', 'north', 'up'))):
        _shade(ax, spans, data.t0, 'air data not fitted (zero weight)')
        ax.plot(t, data.wind[:, j], color='C0', lw=0.8, label='estimated', zorder=3)
        sigma = None if data.wind_sigma is None else data.wind_sigma[:, j]
        size = _band(ax, t, data.wind[:, j], sigma, 1.0)
        if data.true_wind is not None and data.true_wind_t is not None:
            ax.plot(data.true_wind_t - data.t0, data.true_wind[:, j], color='k', lw=0.9, ls='--',
                    label='true (simulation)', zorder=4)
        ax.set_ylabel(f'{name}, m/s')
        ax.set_title(f'{name}{size and f"{size} m/s"}', loc='right', fontsize=7.5)
        ax.legend(loc='best', frameon=False)
    axes[0].set_title('wind = inertial velocity - attitude x air data (air-mass velocity over ground, ENU)',
                      loc='left')
    _time_axis(axes, data)
    return fig


def _air_data_spans(data: ReportData) -> list[list[float]]:
    """Zero-weight spans of the air data (any fitted component's)."""
    return next((v for k, v in data.zero_weight.items() if k.startswith('air_data.') and v), [])


def track(data: ReportData) -> Figure:
    """Ground track and altitude profile; above them the wind against the estimated position (Fig. 6)."""
    p = data.position
    along = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1])))])
    wind = (data.wind_t, data.wind) if data.wind is not None and data.wind_t is not None else None
    heights = ([1.5] if wind is not None else []) + [2.6, 1.5]
    fig = _new_figure(0.3 + 0.5 + sum(heights) + 0.85 * (len(heights) - 1))
    axes = list(fig.subplots(len(heights), 1, gridspec_kw={'height_ratios': heights}))
    _margins(fig, rows=len(heights), gap=0.85)
    line = _thin(p.shape[0], _LINE_POINTS)
    pos = {ch.key: ch for ch in data.positions}
    rel = ' (relative to the initial guess)' if data.relative_position else ''
    if wind is not None:
        wind_t, wind_v = wind
        ax = axes.pop(0)
        s_wind = np.interp(wind_t, data.t, along)
        for j, name in enumerate(('east', 'north', 'up')):
            ax.plot(s_wind, wind_v[:, j], lw=0.9, label=name)
        ax.set_title('wind against the estimated position along the track', loc='left')
        ax.set_ylabel('wind, m/s')
        ax.set_xlabel('distance along the estimated ground track, m')
        ax.legend(loc='best', frameon=False, ncol=3)
    ax = axes[0]
    ax.plot(p[line, 0], p[line, 1], **_EST, zorder=3)
    ax.plot(p[0, 0], p[0, 1], 'o', color='C0', ms=5, label='start')
    x, y = pos['pose.x'], pos['pose.y']
    if x.measured is not None and y.measured is not None and x.meas_t is not None:
        k = _thin(x.meas_t.size, _MARKERS)
        ax.plot(x.measured[k], y.measured[k], **{**_MEAS, 'label': 'measured' + _every(k)})
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x (east), m')
    ax.set_ylabel('y (north), m')
    ax.set_title(f'ground track{rel}', loc='left')
    ax.legend(loc='best', frameon=False)
    ax = axes[1]
    ax.plot(along[line], p[line, 2], **_EST, zorder=3)
    z = pos['pose.z']
    if z.measured is not None and z.meas_t is not None:
        k = _thin(z.meas_t.size, _MARKERS)
        s_z = np.interp(z.meas_t, data.t, along)
        ax.plot(s_z[k], z.measured[k], **{**_MEAS, 'label': 'measured' + _every(k)})
    ax.set_xlabel('distance along the estimated ground track, m')
    ax.set_ylabel('z (up), m')
    ax.set_title(f'altitude profile{rel}', loc='left')
    ax.legend(loc='best', frameon=False)
    return fig


_BIAS_GROUPS = (
    ('accelerometer bias, m/s^2', ('accel_bias_x', 'accel_bias_y', 'accel_bias_z'), 1.0),
    ('rate-gyro bias, deg/s', ('gyro_bias_x', 'gyro_bias_y', 'gyro_bias_z'), DEG),
    ('attitude bias, deg', ('pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias', 'pose_misalignment_x',
                            'pose_misalignment_y', 'pose_misalignment_z'), DEG),
    ('position bias, m', ('pose_position_bias_x', 'pose_position_bias_y', 'pose_position_bias_z'), 1.0),
    ('air-data bias, m/s', ('air_data_bias_x', 'air_data_bias_y', 'air_data_bias_z'), 1.0),
)


def biases(data: ReportData) -> Figure | None:
    """Instrument biases with their error bars: honest standard error and the Cramer-Rao bound."""
    rows = {r.name: r for r in data.parameter_rows}
    groups = [(title, [rows[n] for n in names if n in rows and rows[n].free], scale)
              for title, names, scale in _BIAS_GROUPS]
    groups = [g for g in groups if g[1]]
    if not groups:
        return None
    heights = [0.35 + 0.32 * len(g[1]) for g in groups]
    fig = _new_figure(0.3 + 0.4 + sum(heights) + 0.65 * (len(groups) - 1))
    axes = fig.subplots(len(groups), 1, squeeze=False, gridspec_kw={'height_ratios': heights})[:, 0]
    _margins(fig, left=1.45, bottom=0.4, gap=0.65, rows=len(groups))
    for ax, (title, group, scale) in zip(axes, groups):
        y = np.arange(len(group))[::-1]
        values = np.array([r.value for r in group]) * scale
        ax.errorbar(values, y, xerr=np.array([r.std_error for r in group]) * scale, fmt='o', color='C0', ms=4,
                    capsize=3, lw=1.6, label='estimate +/- standard error')
        cramer_rao = np.array([r.std_error_cramer_rao for r in group]) * scale
        ax.errorbar(values, y + 0.18, xerr=cramer_rao, fmt='none', ecolor='C1', capsize=2, lw=0.9,
                    label='+/- Cramer-Rao bound')
        truth = [(i, r.true_value) for i, r in zip(y, group) if r.true_value is not None]
        if truth:
            ax.plot([v * scale for _, v in truth], [i for i, _ in truth], 'x', color='C3', ms=6, label='true')
        ax.axvline(0.0, color='0.5', lw=0.6)
        ax.set_yticks(y, [r.name for r in group])
        ax.set_ylim(-0.6, len(group) - 0.4)
        ax.set_title(title, loc='left')
    axes[0].legend(loc='best', frameon=False, fontsize=7)
    return fig


def convergence(data: ReportData) -> Figure | None:
    """Cost J = 1/2 sum eps^T W eps (+ prior term) after each iteration (paper Eq. 17)."""
    history = [float(c) for c in data.summary.get('cost_history', []) or []]
    if not history:
        return None
    fig = _new_figure(2.6)
    ax = fig.subplots()
    _margins(fig)
    iterations = np.arange(1, len(history) + 1)
    ax.semilogy(iterations, history, 'o-', color='C0')
    ax.set_xticks(iterations)
    ax.set_xlabel('iteration')
    ax.set_ylabel('cost')
    state = status_of(data.summary)
    ax.set_title(f'cost per iteration: {state}, final cost {history[-1]:.6g}', loc='left')
    return fig


def _names(items: Sequence[str]) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ', '.join(items[:-1]) + ' and ' + items[-1]


def _measured_text(channels: Sequence[Channel], data: ReportData, source: str) -> str:
    """Which components were measured (circles) and which are estimated only, in words."""
    fitted = [ch.label for ch in channels if ch.fitted]
    alone = [ch.label for ch in channels if not ch.fitted]
    if not fitted:
        return f'none was measured by {source}: estimated only.'
    shown = 'circles' if data.has_input else 'circles with --input'
    text = f'{_names(fitted)} measured by {source} ({shown})'
    return text + (f'; {_names(alone)} never measured: estimated only.' if alone else '.')


def _other_sources(data: ReportData) -> list[str]:
    """The additional measurement sources fitted (radars, GNSS, altimeters ...), by name."""
    names = {key.split('.', 1)[0] for key in (data.summary.get('measured') or {})}
    return sorted(names - {'pose', 'air_data'})


_BAND_TEXT = 'The band is +/- 1 standard deviation of the estimate.'


def _positions_caption(data: ReportData) -> str:
    others = _other_sources(data)
    text = (f'Estimated positions (line), map ENU (paper Fig. 2): '
            f'{_measured_text(data.positions, data, "/pose")} '
            + (f'Also fitted: {_names(others)} (not drawn). ' if others else ''))
    if data.relative_position:
        text += 'No position fitted: relative to the initial guess, as in the wake-vortex case. '
    return text + _BAND_TEXT


def _attitude_caption(data: ReportData) -> str:
    rows = {r.name: r for r in data.parameter_rows}
    biased = [n for n in ('pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias', 'pose_misalignment_x',
                          'pose_misalignment_y', 'pose_misalignment_z') if n in rows and rows[n].free]
    text = f'Estimated roll, pitch and yaw (line): {_measured_text(data.attitude, data, "/pose")} '
    if any(not ch.fitted for ch in data.attitude) and any(ch.fitted for ch in data.attitude):
        text += 'An unmeasured angle follows from the kinematics, like psi in the paper\'s Fig. 3. '
    if biased:
        text += 'A constant offset between measured and estimated angles is the estimated attitude bias. '
    return text + _BAND_TEXT


def _velocities_caption(data: ReportData) -> str:
    text = 'Estimated inertial velocity in body axes (line)'
    if not data.has_input:
        text += '; the air data are drawn with --input.'
    elif any(ch.measured is not None for ch in data.velocities):
        fitted = [ch.label for ch in data.velocities if ch.fitted]
        text += (' and the air data (circles): their difference is the wind (paper Figs. 4 and 5); '
                 + (f'{_names(fitted)} fitted.' if fitted else 'the air data were not fitted.'))
    else:
        text += '; no air data recorded.'
    if _air_data_spans(data):
        text += ' Shaded: zero-weight windows, air data not fitted there.'
    return f'{text} {_BAND_TEXT}'


def _residuals_caption(data: ReportData) -> str:
    text = ('Residuals measured - estimated - bias of every fitted component, with the +/- sigma band of '
            'the sensor noise')
    if any((~r.weighted).any() for r in data.residuals):
        text += '; grey points had zero weight'
    return text + '.'


def _wind_caption(data: ReportData) -> str:
    text = 'Air-mass velocity over ground (ENU) at the air-data times'
    if data.wind_sigma is not None:
        fitted = any(ch.fitted for ch in data.velocities)
        part = ('smoothed-state error and the configured air-data noise' if fitted else
                'the inertial part only: the air data were not fitted, their noise is unknown')
        text += f' with +/- 1 standard deviation ({part})'
    text += '.'
    if _air_data_spans(data):
        text += ' Shaded: zero-weight windows (air data not fitted), e.g. inside a wake.'
    if data.true_wind is not None:
        text += ' Dashed: the true wind of the simulation.'
    return text


def _track_caption(data: ReportData) -> str:
    measured = data.positions[0].measured is not None
    text = 'Estimated ground track and altitude profile' + (' with the measured positions (circles)'
                                                            if measured else '')
    return text + (', and the wind against the estimated position along the track (paper Fig. 6).'
                   if data.wind is not None else ' (paper Fig. 6).')


def _biases_caption(data: ReportData) -> str:
    return ('Bias estimates with the honest standard error (thick) and the paper\'s Cramer-Rao bound (thin)'
            + ('; x = true value of the simulated flight.' if data.has_truth else '.'))


FIGURES: tuple[FigureSpec, ...] = (
    FigureSpec('positions', 'Positions', _positions_caption, positions),
    FigureSpec('attitude', 'Attitude angles', _attitude_caption, attitude),
    FigureSpec('velocities', 'Velocities', _velocities_caption, velocities),
    FigureSpec('residuals', 'Residuals', _residuals_caption, residuals),
    FigureSpec('wind', 'Wind and turbulence', _wind_caption, wind),
    FigureSpec('track', 'Ground track and altitude', _track_caption, track),
    FigureSpec('biases', 'Instrument biases', _biases_caption, biases),
    FigureSpec('convergence', 'Convergence', 'Cost after each quasi-linearization (Gauss-Newton) iteration.',
               convergence),
)


def build(data: ReportData,
          progress: Callable[[int, int], None] | None = None) -> list[tuple[FigureSpec, Figure]]:
    """Every figure that has something to show, in report order (style: ``STYLE``), its caption written
    for this flight."""
    out = []
    if progress is not None:
        progress(0, len(FIGURES))
    with matplotlib.rc_context(STYLE):
        for i, spec in enumerate(FIGURES):
            fig = spec.build(data)
            if fig is not None:
                out.append((replace(spec, caption=spec.caption_for(data)), fig))
            if progress is not None:
                progress(i + 1, len(FIGURES))
    return out
