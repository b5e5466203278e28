"""From a FlightRecord and the options to the estimation problem: data in the paper's axes, the
parameter layout, and the initial guess derived from the data.

Times inside the problem are seconds from the first IMU sample of the estimated window; every
user-facing time (window, zero-weight windows) is seconds from the first IMU sample of the record.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .frames import FLU_FROM_FRD, R_from_euler, euler_from_R, wrap_angle
from .measurements import (
    MAX_EULER_PITCH,
    AirDataMeasurement,
    Measurement,
    air_data_measurement,
    attitude_measurement,
    position_measurement,
    with_delay,
)
from .options import EstimatorOptions, Windows
from .parameters import ParameterLayout, ParameterValues, imu_calibration_block, platform_drift_block
from .records import FlightRecord, SourceSeries
from .sources import (
    ImuOrientationMeasurement,
    MagnetometerMeasurement,
    VelocityMeasurement,
    source_measurement,
)

__all__ = ['Problem', 'build_problem', 'initial_values']

log = logging.getLogger('flight_state_estimator')

MIN_IMU_SAMPLES = 10


@dataclass
class Problem:
    """Everything the iteration needs. t (N,) s from ``t_origin`` (absolute s of the first sample);
    gyro, accel (N, 3) measured, body FRD; measurements: the weighted sources; air_data: the air-data
    source also when it has no weight (it still gives the wind)."""

    t: np.ndarray
    t_origin: float
    gyro: np.ndarray
    accel: np.ndarray
    measurements: list[Measurement]
    air_data: AirDataMeasurement | None
    layout: ParameterLayout
    options: EstimatorOptions
    t_shift: float = 0.0  # s from the record's first IMU sample to this problem's first sample
    map_origin: tuple[float, float, float] | None = None  # WGS-84 of the map frame, when geodetic sources

    @property
    def imu_rate(self) -> float:
        """Mean IMU sample rate, Hz."""
        return (self.t.size - 1) / (self.t[-1] - self.t[0])


def _check_series(name: str, t: np.ndarray, arrays: dict[str, np.ndarray], t0: float) -> None:
    """Finite values and strictly increasing stamps, or an InputError naming the sample."""
    for field, a in {'stamp': t, **arrays}.items():
        bad = ~np.isfinite(a).reshape(a.shape[0], -1).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(f'{name}: non-finite {field} in sample {i} (t = {t[i] - t0:.6f} s from the '
                             'first IMU sample); remove or repair it in the bag')
    steps = np.diff(t)
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0)) + 1
        what = 'duplicate' if steps[i - 1] == 0 else 'backwards'
        raise InputError(f'{name}: {what} stamp at sample {i} (t = {t[i] - t0:.6f} s); stamps must increase')


def build_problem(record: FlightRecord, options: EstimatorOptions) -> Problem:
    """Validate the record against the options and convert it into the paper's axes."""
    imu = record.imu
    if imu is None or imu.t.size < MIN_IMU_SAMPLES:
        n = 0 if imu is None else imu.t.size
        raise InputError(f'imu: {n} samples; at least {MIN_IMU_SAMPLES} are needed')
    t_rec0 = float(imu.t[0])
    _check_series('imu', imu.t, {'angular_velocity': imu.angular_velocity,
                                 'linear_acceleration': imu.linear_acceleration}, t_rec0)
    keep = np.ones(imu.t.size, dtype=bool)
    if options.window is not None:
        start, end = options.window
        rel = imu.t - t_rec0
        keep = (rel >= start) & ((rel <= end) if end > start else True)
        if keep.sum() < MIN_IMU_SAMPLES:
            raise InputError(f'window [{start}, {end}] s holds {int(keep.sum())} IMU samples; the record '
                             f'spans 0 to {rel[-1]:.3f} s')
    t_abs = imu.t[keep]
    t_origin = float(t_abs[0])
    t = t_abs - t_origin
    shift = t_origin - t_rec0  # user times are from the first IMU sample of the record
    gyro = imu.angular_velocity[keep] @ FLU_FROM_FRD.T
    if options.imu.mode == 'platform':
        gyro = np.zeros_like(gyro)  # the paper's platform: rates not measured, only its drift
    accel = imu.linear_acceleration[keep] @ FLU_FROM_FRD.T

    def rel_windows(windows: Windows) -> Windows:
        return tuple((a - shift, b - shift) for a, b in windows)

    def inside(ts: np.ndarray) -> np.ndarray:
        return (ts >= t[0]) & (ts <= t[-1])

    po, ao = options.pose, options.air_data
    measurements: list[Measurement] = []
    wants_position = any(s > 0 for s in po.position_sigma)
    wants_attitude = any(s > 0 for s in po.attitude_sigma)
    if wants_position or wants_attitude:
        pose = record.pose
        if pose is None:
            raise InputError('the config measures pose components (pose.position_sigma / pose.attitude_sigma '
                             '> 0) but the record has no pose topic (topics.pose); set the sigmas to 0 or '
                             'remap the topic')
        _check_series('pose', pose.t, {'position': pose.position, 'orientation': pose.orientation}, t_rec0)
        sel = inside(pose.t - t_origin)
        if not sel.any():
            raise InputError(f'pose: no samples inside the estimated window ({t_origin - t_rec0:.3f} to '
                             f'{t_abs[-1] - t_rec0:.3f} s); check the window and the stamps')
        tp = pose.t[sel] - t_origin
        if wants_position:
            m = position_measurement(tp, pose.position[sel], po.position_sigma,
                                     rel_windows(po.zero_weight_windows), 'pose', po.estimate_position_bias)
            m.robust = po.robust_position
            measurements.append(m)
        if wants_attitude:
            m = attitude_measurement(tp, pose.orientation[sel], po.attitude_sigma, po.attitude_model,
                                     rel_windows(po.zero_weight_windows), 'pose', po.estimate_attitude_bias)
            if m.kind == 'euler':
                steep = int((np.abs(m.value[:, 0]) > MAX_EULER_PITCH).sum())
                if steep:
                    log.warning('pose: %d attitude samples beyond 85 deg pitch get no weight in the euler '
                                'model; use pose.attitude_model: misalignment for such flights', steep)
            m.robust = po.robust_attitude
            measurements.append(m)
        if po.estimate_delay:
            measurements = [with_delay(m, 'pose', t[-1]) for m in measurements]
    air = None
    if record.air_data is not None and record.air_data.t.size:
        ad = record.air_data
        _check_series('air_data', ad.t, {'velocity': ad.velocity}, t_rec0)
        sel = inside(ad.t - t_origin)
        if sel.any():
            air = air_data_measurement(ad.t[sel] - t_origin, ad.velocity[sel], ao.sigma,
                                       rel_windows(ao.zero_weight_windows), 'air_data', ao.estimate_bias,
                                       encoding=ao.encoding, estimate_scale=ao.estimate_scale,
                                       estimate_wind=ao.estimate_wind)
            if ao.estimate_delay:
                air = with_delay(air, 'air_data', t[-1])
    if any(s > 0 for s in ao.sigma):
        if air is None:
            raise InputError('the config measures air data (air_data.sigma > 0) but the record has no '
                             'air-data samples in the window (topics.air_data); set air_data.sigma to 0 or '
                             'remap the topic')
        if not air.weight.any():
            log.warning('air_data: every sample is inside a zero-weight window')
        air.robust = ao.robust
        measurements.append(air)
    measurements += _source_measurements(record, options, t_origin, t[-1], t_rec0, rel_windows)
    if not any(m.weight.any() for m in measurements):
        raise InputError('nothing is measured: every sigma is 0 (pose.position_sigma, pose.attitude_sigma, '
                         'air_data.sigma) and no source has weight; give at least one measured component')
    layout = _layout(options, measurements)
    return Problem(t=t, t_origin=t_origin, gyro=gyro, accel=accel, measurements=measurements,
                   air_data=air, layout=layout, options=options, t_shift=shift, map_origin=record.map_origin)


def _source_measurements(record: FlightRecord, options: EstimatorOptions, t_origin: float, t_end: float,
                         t_rec0: float, rel_windows: Callable[[Windows], Windows]) -> list[Measurement]:
    """One Measurement per configured additional source (``options.sources``), in config order."""
    out = []
    for so in options.sources:
        series = record.source_named(so.name)
        if series is None and so.kind == 'imu_orientation' and record.imu.orientation is not None:
            series = SourceSeries(so.name, so.kind, so.topic, record.imu.t,
                                  {'orientation': record.imu.orientation})
        if series is None or series.t.size == 0:
            raise InputError(f'source {so.name}: no samples in the record (topic {so.topic}); check '
                             f'sources.{so.name}.topic or remove {so.name} from sources.names')
        _check_series(f'source {so.name}', series.t, series.data, t_rec0)
        rel = series.t - so.delay - t_origin  # a known delay: when the samples were true
        sel = (rel >= 0.0) & (rel <= t_end)
        if not sel.any():
            raise InputError(f'source {so.name}: no samples inside the estimated window '
                             f'({t_origin - t_rec0:.3f} to {t_origin + t_end - t_rec0:.3f} s from the first '
                             'IMU sample); check the window and the stamps')
        m = source_measurement(series, so, rel[sel], sel, rel_windows(so.zero_weight_windows))
        if so.estimate_delay:
            m = with_delay(m, so.name, t_end)
        if not m.weight.any():
            log.warning('source %s: every sample is inside a zero-weight window', so.name)
        out.append(m)
    return out


def _layout(options: EstimatorOptions, measurements: list[Measurement]) -> ParameterLayout:
    """The kinematic blocks, the IMU calibration blocks asked for and every weighted source's own
    blocks; IMU biases fixed where asked."""
    io = options.imu
    fixed = set(options.fixed)
    gyro = 'platform_drift' if io.mode == 'platform' else 'gyro_bias'
    fixed |= {f'accel_bias_{a}' for a, e in zip('xyz', io.estimate_accel_bias) if not e}
    fixed |= {f'{gyro}_{a}' for a, e in zip('xyz', io.estimate_gyro_bias) if not e}
    kinematic = [imu_calibration_block(key, flags) for key, flags in io.calibration_flags().items()]
    if io.mode == 'platform':
        kinematic.insert(0, platform_drift_block())
    layout = ParameterLayout.build([b for m in measurements for b in m.blocks], fixed, tuple(kinematic))
    for name in set(options.prior) | set(options.initial_guess):
        if name not in layout.by_name:
            log.warning('parameter %s is not part of this estimate (its component is not measured or its '
                        'bias is not estimated); its prior / initial guess is ignored', name)
    return layout


def _line_fit(t: np.ndarray, y: np.ndarray, span: float) -> tuple[np.ndarray, np.ndarray]:
    """Value and slope at t = 0 of a straight line through the samples of the first ``span`` s."""
    sel = t <= t[0] + span
    if sel.sum() < 2:
        sel = np.arange(t.size) < 2
    ts, ys = t[sel], y[sel]
    if ts.size < 2 or np.ptp(ts) == 0:
        return ys[0], np.zeros(y.shape[1])
    A = np.column_stack([np.ones_like(ts), ts])
    coef, *_ = np.linalg.lstsq(A, ys, rcond=None)
    return coef[0], coef[1]


def first_position_track(problem: Problem) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(t, positions NED (M, 3), which axes are measured) of /pose, else of the first position or radar
    source (GNSS, tracker, radar fixes converted to positions), else None."""
    pose = next((m for m in problem.measurements if m.kind == 'position' and m.t.size), None)
    if pose is not None:
        return pose.t, pose.value, pose.weight[0] > 0
    for m in problem.measurements:
        if hasattr(m, 'approximate_positions') and m.t.size and m.weight.any():
            used = m.weight.any(axis=1)
            measured = np.ones(3, dtype=bool) if m.kind == 'radar' else m.weight[used][0] > 0
            return m.t[used], m.approximate_positions()[used], measured
    return None


def initial_values(problem: Problem) -> ParameterValues:
    """First guess from the data: first pose, attitude from the measurement or from levelled
    accelerometers, heading from the measurement, the magnetometer or the ground track, velocity from
    the position track or the air data; biases zero, the earth field as first measured; then the user's
    initial_guess entries on top."""
    po = problem.options.pose
    by_kind = {m.kind: m for m in problem.measurements if m.t.size}  # a segment may hold none of some
    f0 = problem.accel[problem.t <= 0.2].mean(axis=0)
    theta = np.arctan2(f0[0], np.hypot(f0[1], f0[2]))
    phi = np.arctan2(-f0[1], -f0[2])
    psi = 0.0
    att = by_kind.get('euler') or by_kind.get('misalignment')
    attitude_sigma = po.attitude_sigma
    if att is None:  # the IMU's own orientation (AHRS source), if any
        att = next((m for m in problem.measurements
                    if isinstance(m, ImuOrientationMeasurement) and m.t.size), None)
        attitude_sigma = tuple(att.sigma) if att is not None and att.sigma is not None else attitude_sigma
    if att is not None:
        e = euler_from_R(att.value[0]) if att.kind != 'euler' else att.value[0]
        sr, sp, sy = attitude_sigma
        theta = e[0] if sp > 0 else theta
        phi = e[1] if sr > 0 else phi
        psi = e[2] if sy > 0 else psi
    p0, u0 = np.zeros(3), np.zeros(3)
    track = first_position_track(problem)
    v_n = None
    if track is not None:
        t_pos, positions, measured = track
        p0, v_n = _line_fit(t_pos, positions, 1.0)
        p0 = np.where(measured, p0, 0.0)
        if (att is None or attitude_sigma[2] == 0) and np.hypot(v_n[0], v_n[1]) > 1.0:
            psi = np.arctan2(v_n[1], v_n[0])  # ground track: small sideslip assumed
    velocity = next((m for m in problem.measurements
                     if isinstance(m, VelocityMeasurement) and m.weight.any()), None)
    if velocity is not None:  # measured velocity over ground beats a line through the first fixes
        used = velocity.weight.any(axis=1)
        v_n = _line_fit(velocity.t[used], velocity.value[used], 1.0)[0]
    magnetometer = next((m for m in problem.measurements
                         if isinstance(m, MagnetometerMeasurement) and m.weight.any()), None)
    field = None
    if magnetometer is not None:
        field = magnetometer.levelled_field(phi, theta)
        if att is None or attitude_sigma[2] == 0:  # heading from the field, not from the ground track
            psi = magnetometer.declination - np.arctan2(field[1], field[0])
    R0 = R_from_euler(theta, phi, wrap_angle(psi))
    if v_n is not None:
        u0 = R0.T @ v_n
    elif problem.air_data is not None:
        air = problem.air_data
        theta = np.zeros(sum(b.size for b in air.blocks))
        u0 = air.air_velocity(None, theta)[0]  # calm air assumed for the first guess
    values = problem.layout.initial(p0, u0, R0)
    if magnetometer is not None and field is not None:  # the earth field as first measured (hard-iron bias 0)
        key = magnetometer.blocks[1].key
        if key in values.blocks:
            values.blocks[key][:] = (np.hypot(field[0], field[1]), field[2])
    return problem.layout.apply_public(values, problem.options.initial_guess)
