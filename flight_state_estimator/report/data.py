"""What the report shows, as arrays: estimates, measurements, residuals, wind, tables.

Built from an estimate's ``OutputSeries`` (from ``Estimate.outputs()`` or ``bagio.read_output``), the
recorded flight (``FlightRecord``, optional: without it there are no measured points nor residual time
histories) and a simulated flight's truth (optional). Everything stays in ROS frames and SI units
(ENU, body FLU, rad); the figures convert angles to degrees for display.

Residuals are recomputed here the way the core forms them (``core.measurements``), from the estimated
states interpolated to each measurement's time (position and ENU velocity linear in time, attitude by
slerp): eps = measured - estimated - bias, with ROS roll, pitch, yaw for the ``euler`` model and the
body rotation vector Log(Exp(-b) R^T R') for ``misalignment``. The rms table comes from the estimate's
own summary.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..core.frames import ros_rpy_covariance
from ..core.records import FlightRecord, OutputSeries, ParameterRow
from ..core.results import display_value, truth_error
from ..core.solver import POOR_FIT, status_of
from ..params import set_arguments

__all__ = ['Channel', 'ParameterLine', 'ReportData', 'Residual', 'collect']

DEG = 180.0 / math.pi
_TIME_TOLERANCE = 1e-6  # s: stamps read back from a bag against the summary's zero-weight spans

#: (key, label, display unit, SI -> display factor) per plotted component.
POSITIONS = (('pose.x', 'x (east)', 'm', 1.0), ('pose.y', 'y (north)', 'm', 1.0),
             ('pose.z', 'z (up)', 'm', 1.0))
ATTITUDE = (('pose.roll', 'roll', 'deg', DEG), ('pose.pitch', 'pitch', 'deg', DEG),
            ('pose.yaw', 'yaw', 'deg', DEG))
VELOCITIES = (('air_data.x', 'u (forward)', 'm/s', 1.0), ('air_data.y', 'v (left)', 'm/s', 1.0),
              ('air_data.z', 'w (up)', 'm/s', 1.0))
MISALIGNMENT = (('pose.rot_x', 'rotation x (body)', 'deg', DEG),
                ('pose.rot_y', 'rotation y (body)', 'deg', DEG),
                ('pose.rot_z', 'rotation z (body)', 'deg', DEG))
#: Fitted component of the misalignment model that measures each of roll, pitch, yaw.
_ATTITUDE_KEY = {'misalignment': {'pose.roll': 'pose.rot_x', 'pose.pitch': 'pose.rot_y',
                                  'pose.yaw': 'pose.rot_z'}}
HIGH_CORRELATION = 0.95


@dataclass
class Channel:
    """One component against time: the estimate at the IMU samples and, when recorded, the measurements.

    estimate (N,) SI at ``ReportData.t``; meas_t (M,) s and measured (M,) SI, None when not recorded;
    fitted: the estimate was fitted to it (sigma > 0); angles are unwrapped next to the estimate;
    sigma (N,) SI: the standard deviation of the estimate (from the odometry covariances), or None.
    """

    key: str
    label: str
    unit: str
    scale: float
    estimate: np.ndarray
    fitted: bool = False
    meas_t: np.ndarray | None = None
    measured: np.ndarray | None = None
    sigma: np.ndarray | None = None


@dataclass
class Residual:
    """eps = measured - estimated - bias of one fitted component: t (M,) s, value (M,) SI, sigma SI,
    weighted (M,) bool: the sample had weight in the fit (False inside zero-weight spans)."""

    key: str
    label: str
    unit: str
    scale: float
    t: np.ndarray
    value: np.ndarray
    sigma: float
    weighted: np.ndarray


@dataclass
class ParameterLine:
    """One row of the parameter table, as text, with its flags (empty when none)."""

    name: str
    value: str
    std_error: str
    cramer_rao: str
    unit: str
    true_value: str
    error_in_se: str
    flags: list[str] = field(default_factory=list)
    coloured: str = ''  # the Cramer-Rao bound corrected for coloured residuals ('' when not computed)


@dataclass
class ReportData:
    """Everything the figures and tables need (see the module docstring)."""

    t: np.ndarray  # (N,) s, IMU sample times of the estimate (header-stamp clock)
    t0: float  # s, start of the estimated window: figures use t - t0
    position: np.ndarray  # (N, 3) m ENU
    positions: list[Channel]
    attitude: list[Channel]
    velocities: list[Channel]
    residuals: list[Residual]
    wind_t: np.ndarray | None
    wind: np.ndarray | None  # (K, 3) m/s ENU
    true_wind_t: np.ndarray | None
    true_wind: np.ndarray | None
    zero_weight: dict[str, list[list[float]]]  # fitted component -> [start, end] spans, s
    parameters: list[ParameterLine]
    parameter_rows: list[ParameterRow]  # true_value filled in from the truth where known
    residual_table: list[dict[str, Any]]
    summary: Mapping[str, Any]
    has_input: bool
    has_truth: bool
    relative_position: bool  # x0, y0, z0 fixed: positions relative to the initial guess
    notes: list[str] = field(default_factory=list)
    wind_sigma: np.ndarray | None = None  # (K, 3) m/s ENU standard deviation of the wind, if recorded


def collect(outputs: OutputSeries, record: FlightRecord | None = None, truth: Any = None) -> ReportData:
    """ReportData of one estimate; ``truth`` is a ``sim.truth.Truth`` or None."""
    odo = outputs.odometry
    summary = outputs.summary or {}
    measured = _measured(summary)
    rows = {r.name: r for r in outputs.parameters}
    model = str(summary.get('attitude_model', 'misalignment' if 'pose_misalignment_x' in rows else 'euler'))
    est = _Interpolator(odo.t, odo.position, Rotation.from_quat(odo.orientation), odo.velocity)
    pose = record.pose if record is not None else None
    air = record.air_data if record is not None else None
    positions = _channels(POSITIONS, odo.position, measured, sigma=_sd(odo.pose_covariance[:, :3, :3]))
    attitude = _channels(ATTITUDE, est.rpy_unwrapped, measured, _ATTITUDE_KEY.get(model, {}),
                         sigma=_sd(ros_rpy_covariance(est.rpy_unwrapped, odo.pose_covariance[:, 3:6, 3:6])))
    velocities = _channels(VELOCITIES, odo.velocity, measured, sigma=_sd(odo.twist_covariance[:, :3, :3]))
    residuals: list[Residual] = []
    if pose is not None:
        sel = est.inside(pose.t)
        t, meas_rot = pose.t[sel], Rotation.from_quat(pose.orientation[sel])
        _attach(positions, t, pose.position[sel], fitted_only=True)
        _attach(attitude, t, _unwrap_near(meas_rot.as_euler('ZYX')[:, ::-1], est.rpy(t)), fitted_only=True)
        residuals += _position_residuals(est, t, pose.position[sel], rows, measured)
        residuals += _attitude_residuals(est, t, meas_rot, model, rows, measured)
    if air is not None:
        sel = est.inside(air.t)
        _attach(velocities, air.t[sel], air.velocity[sel], fitted_only=False)  # air data: also the wind
        residuals += _air_residuals(est, air.t[sel], air.velocity[sel], rows, measured)
    truth_params = dict(getattr(truth, 'parameters', {}) or {})
    wind = outputs.wind
    data = ReportData(
        t=odo.t, t0=float(odo.t[0]), position=odo.position, positions=positions, attitude=attitude,
        velocities=velocities, residuals=residuals,
        wind_t=None if wind is None else wind.t, wind=None if wind is None else wind.velocity,
        true_wind_t=getattr(truth, 'wind_t', None), true_wind=getattr(truth, 'wind_at_air_data', None),
        zero_weight={k: v.get('zero_weight', []) for k, v in measured.items()},
        parameters=parameter_lines(outputs.parameters, summary, truth_params),
        parameter_rows=[replace(r, true_value=truth_params.get(r.name)) if r.true_value is None else r
                        for r in outputs.parameters],
        residual_table=residual_table(summary), summary=summary,
        has_input=record is not None, has_truth=truth is not None,
        relative_position=all(not rows[n].free for n in ('x0', 'y0', 'z0') if n in rows),
        wind_sigma=None if wind is None or wind.covariance is None else _sd(wind.covariance),
    )
    data.notes = _notes(data, record)
    return data


# ------------------------------------------------------------------------------------------ channels


def _measured(summary: Mapping[str, Any]) -> dict[str, dict]:
    """Fitted components with sigma and zero-weight spans; older bags: from the residual statistics."""
    if 'measured' in summary:
        return {k: dict(v) for k, v in summary['measured'].items()}
    residuals = summary.get('residuals', {})
    return {k: {'sigma': v.get('sigma', 0.0), 'zero_weight': []} for k, v in residuals.items()}


def _channels(spec: Sequence[tuple[str, str, str, float]], values: np.ndarray, measured: Mapping[str, Any],
              fitted_as: Mapping[str, str] | None = None, sigma: np.ndarray | None = None) -> list[Channel]:
    fitted_as = fitted_as or {}
    return [Channel(key, label, unit, scale, values[:, j], fitted=fitted_as.get(key, key) in measured,
                    sigma=None if sigma is None else sigma[:, j])
            for j, (key, label, unit, scale) in enumerate(spec)]


def _sd(cov: np.ndarray) -> np.ndarray:
    """(N, k) standard deviations: the square roots of the diagonals of (N, k, k) covariances."""
    return np.sqrt(np.maximum(np.diagonal(cov, axis1=1, axis2=2), 0.0))


def _attach(channels: list[Channel], t: np.ndarray, values: np.ndarray, *, fitted_only: bool) -> None:
    """Measurements to the channels; ``fitted_only``: a component with sigma 0 was not measured (pose)."""
    for j, ch in enumerate(channels):
        if ch.fitted or not fitted_only:
            ch.meas_t, ch.measured = t, values[:, j]


def _unwrap_near(angles: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Angles shifted by multiples of 2 pi to lie within pi of the (unwrapped) reference."""
    return reference + _wrap(angles - reference)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


class _Interpolator:
    """Estimated states at any time inside the estimate, as the core interpolates them."""

    def __init__(self, t: np.ndarray, position: np.ndarray, rot: Rotation, velocity_flu: np.ndarray) -> None:
        self.t, self.position, self.rot = t, position, rot
        self.velocity_enu = rot.apply(velocity_flu)
        self.rpy_unwrapped = np.unwrap(rot.as_euler('ZYX')[:, ::-1], axis=0)
        self._slerp = Slerp(t, rot) if t.size > 1 else None

    def inside(self, t: np.ndarray) -> np.ndarray:
        return (t >= self.t[0]) & (t <= self.t[-1])

    def p(self, t: np.ndarray) -> np.ndarray:
        return _interp(self.t, self.position, t)

    def R(self, t: np.ndarray) -> Rotation:
        return self._slerp(t) if self._slerp is not None else self.rot[np.zeros(t.size, dtype=int)]

    def rpy(self, t: np.ndarray) -> np.ndarray:
        return _interp(self.t, self.rpy_unwrapped, t)

    def u(self, t: np.ndarray) -> np.ndarray:
        """Inertial velocity in body FLU: the ENU velocity interpolated, rotated into the body."""
        return self.R(t).inv().apply(_interp(self.t, self.velocity_enu, t))


def _interp(t: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(at, t, values[:, j]) for j in range(values.shape[1])])


# ------------------------------------------------------------------------------------------ residuals


def _bias(rows: Mapping[str, ParameterRow], names: Sequence[str]) -> np.ndarray:
    return np.array([rows[n].value if n in rows else 0.0 for n in names])


def _residuals(spec: Sequence[tuple[str, str, str, float]], t: np.ndarray, eps: np.ndarray,
               measured: Mapping[str, Any]) -> list[Residual]:
    out = []
    for j, (key, label, unit, scale) in enumerate(spec):
        if key not in measured:
            continue
        weighted = np.ones(t.size, dtype=bool)
        for start, end in measured[key].get('zero_weight', []):
            weighted &= ~((t >= start - _TIME_TOLERANCE) & (t <= end + _TIME_TOLERANCE))
        out.append(Residual(key, label, unit, scale, t, eps[:, j], float(measured[key]['sigma']), weighted))
    return out


_Rows = Mapping[str, ParameterRow]
_Measured = Mapping[str, Any]


def _position_residuals(est: _Interpolator, t: np.ndarray, position: np.ndarray, rows: _Rows,
                        measured: _Measured) -> list[Residual]:
    """eps = p' - p - b (ENU, m)."""
    bias = _bias(rows, ('pose_position_bias_x', 'pose_position_bias_y', 'pose_position_bias_z'))
    return _residuals(POSITIONS, t, position - est.p(t) - bias, measured)


def _attitude_residuals(est: _Interpolator, t: np.ndarray, meas_rot: Rotation, model: str, rows: _Rows,
                        measured: _Measured) -> list[Residual]:
    """euler: ROS (roll, pitch, yaw)' - (roll, pitch, yaw) - b, wrapped; misalignment: Log(Exp(-b) R^T R')."""
    if model == 'misalignment':
        b = _bias(rows, ('pose_misalignment_x', 'pose_misalignment_y', 'pose_misalignment_z'))
        eps = (Rotation.from_rotvec(-b) * est.R(t).inv() * meas_rot).as_rotvec()
        return _residuals(MISALIGNMENT, t, eps, measured)
    b = _bias(rows, ('pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias'))
    eps = _wrap(meas_rot.as_euler('ZYX')[:, ::-1] - est.R(t).as_euler('ZYX')[:, ::-1] - b)
    return _residuals(ATTITUDE, t, eps, measured)


def _air_residuals(est: _Interpolator, t: np.ndarray, velocity: np.ndarray, rows: _Rows,
                   measured: _Measured) -> list[Residual]:
    """eps = u' - u - b (body FLU, m/s), u the inertial velocity in body axes."""
    bias = _bias(rows, ('air_data_bias_x', 'air_data_bias_y', 'air_data_bias_z'))
    return _residuals(VELOCITIES, t, velocity - est.u(t) - bias, measured)


# ------------------------------------------------------------------------------------------ tables


def parameter_lines(rows: Sequence[ParameterRow], summary: Mapping[str, Any],
                    truth: Mapping[str, float] | None = None) -> list[ParameterLine]:
    """The parameter table: display units (deg, deg/s), truth and error / se where known, and flags.

    Flags: ``|corr| > 0.95: <names>`` (not separable from those in this flight), ``se > |value|``
    (not distinguished from zero), ``prior-dominated`` (the Cramer-Rao bound is above 1/sqrt(2) of the
    prior's sigma: the data carried less information than the prior).
    """
    partners = _correlated(summary)
    priors = summary.get('priors', {}) or {}
    truth = truth or {}
    lines = []
    for r in rows:
        value, unit = display_value(r.value, r.unit)
        tv = r.true_value if r.true_value is not None else truth.get(r.name)
        error = ''
        if tv is not None and r.free and r.std_error > 0:
            error = f'{truth_error(r, tv) / r.std_error:+.2f}'
        lines.append(ParameterLine(
            name=r.name, value=value, unit=unit,
            std_error=display_value(r.std_error, r.unit)[0] if r.free else 'fixed',
            cramer_rao=display_value(r.std_error_cramer_rao, r.unit)[0] if r.free else '',
            coloured=display_value(r.std_error_coloured, r.unit)[0] if r.free and r.std_error_coloured > 0
            else '',
            true_value='' if tv is None else display_value(tv, r.unit)[0], error_in_se=error,
            flags=_flags(r, partners.get(r.name, []), priors.get(r.name)),
        ))
    return lines


def _correlated(summary: Mapping[str, Any]) -> dict[str, list[tuple[str, float]]]:
    out: dict[str, list[tuple[str, float]]] = {}
    for a, b, c in summary.get('high_correlations', []) or []:
        if abs(c) > HIGH_CORRELATION:
            out.setdefault(a, []).append((b, float(c)))
            out.setdefault(b, []).append((a, float(c)))
    return {k: sorted(v, key=lambda p: -abs(p[1])) for k, v in out.items()}


def _flags(row: ParameterRow, partners: list[tuple[str, float]], prior: Sequence[float] | None) -> list[str]:
    if not row.free:
        return []
    flags = []
    if partners:
        flags.append('|corr| > 0.95: ' + ', '.join(f'{n} ({c:+.3f})' for n, c in partners))
    if row.std_error > abs(row.value):
        flags.append('se > |value|')
    if prior is not None and row.std_error_cramer_rao > float(prior[1]) / math.sqrt(2.0):
        flags.append('prior-dominated')
    return flags


def residual_table(summary: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Rows of the residual table from the summary: component, rms, mean, sigma, rms / sigma, samples,
    in display units (angles in deg)."""
    rows = []
    for key, stats in (summary.get('residuals', {}) or {}).items():
        scale, unit = (DEG, 'deg') if _is_angle(key) else (1.0, 'm/s' if key.startswith('air_data') else 'm')
        sigma = float(stats.get('sigma', 0.0))
        rms = float(stats.get('rms', 0.0))
        mean = float(stats.get('mean', 0.0))
        rows.append({'component': key, 'unit': unit, 'rms': rms * scale, 'mean': mean * scale,
                     'sigma': sigma * scale, 'ratio': rms / sigma if sigma > 0 else float('nan'),
                     'samples': int(stats.get('samples', 0)),
                     'down_weighted': stats.get('down_weighted'), 'rejected': stats.get('rejected')})
    order = [k for spec in (POSITIONS, ATTITUDE, MISALIGNMENT, VELOCITIES) for k, *_ in spec]
    return sorted(rows, key=lambda r: order.index(r['component']) if r['component'] in order else len(order))


def _is_angle(key: str) -> bool:
    return key.split('.', 1)[-1] in ('roll', 'pitch', 'yaw', 'rot_x', 'rot_y', 'rot_z')


def _notes(data: ReportData, record: FlightRecord | None) -> list[str]:
    notes = []
    if record is None:
        notes.append('No input bag given (--input): the figures show the estimates only, without the '
                     'measured points and residual time histories; the residual rms table comes from the '
                     'estimate.')
    if data.relative_position:
        notes.append('x0, y0, z0 were fixed (no position measured): positions are relative to the initial '
                     'guess, as in the paper\'s wake-vortex case.')
    quality = data.summary.get('fit_quality') or {}
    if status_of(data.summary) == POOR_FIT:
        notes.append('POOR FIT: the residuals do not fit the noise the estimate assumed, so its standard '
                     f"errors do not hold. {quality.get('message', '')}")
    elif not data.summary.get('converged', True):
        notes.append(f"The estimate did not converge: {data.summary.get('message', '')}")
    if quality.get('fix'):
        notes.append('Its first remedy as settings, to add and estimate again: '
                     f"{set_arguments(quality['fix'])}")
    return notes
