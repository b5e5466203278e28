"""PX4 topics (uORB messages, as a ULog or a px4_msgs bag holds them) into the contract.

Input: ``Topics`` = topic name -> its instances (multi_id order), each a mapping field -> (N,) array,
arrays flattened as ULog names them (``gyro_rad[0]``, ``q[3]``); the same field names as the px4_msgs
definitions, which are generated from the same uORB .msg files. Times are PX4's ``timestamp_sample``
where a topic has it (when the sensor sampled), else ``timestamp`` (when it was published), in
microseconds of the autopilot's clock; records get float seconds on that clock.

Every conversion between PX4's conventions and ROS's is in the first section below and tested both
ways: body FRD <-> FLU, world NED <-> ENU, quaternions (w, x, y, z) FRD -> NED <-> (x, y, z, w)
FLU -> ENU, gauss <-> tesla, microseconds <-> seconds, 1e-7 deg and mm of older GNSS messages.

What is read (see docs/logs.md for the full table):

* IMU: ``sensor_combined`` (body frame, calibrated, the board rotation applied); without it the raw
  ``sensor_gyro`` with ``sensor_accel`` interpolated onto its stamps (sensor frame, uncalibrated).
* GNSS: ``vehicle_gps_position`` (else ``sensor_gps``): fixes with ``fix_type`` >= 3 (3D) as
  ``navsatfix``, sigma from ``eph`` / ``epv`` (as EKF2 uses them: per axis); the velocity
  ``vel_n/e/d_m_s`` where ``vel_ned_valid`` as ``gnss_velocity``, sigma ``s_variance_m_s`` (a speed
  accuracy in m/s despite its name). Samples without a fix are dropped and counted.
* baro ``vehicle_air_data.baro_pressure_pa``; magnetometer ``vehicle_magnetometer`` (calibrated), else
  ``sensor_mag`` (raw: its hard-iron bias is estimated); airspeed ``airspeed_validated`` (else
  ``airspeed``) true airspeed.
* external vision: the observations EKF2 fused (``estimator_aid_src_ev_pos``, ``_ev_hgt``,
  ``_ev_yaw``; EKF2's local frame) as /pose: position and yaw.
* references (never measurements): ``vehicle_attitude``, ``vehicle_local_position`` (in the map frame:
  about the first GNSS fix when EKF2 had a global origin, else EKF2's own local frame),
  ``estimator_sensor_bias`` of the primary EKF2 instance (``estimator_selector_status``).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence

import numpy as np

from ..bagio.log_config import ConfigValue
from ..core.frames import (
    ENU_FROM_NED,
    FLU_FROM_FRD,
    R_from_quaternion,
    R_nb_from_ros_quaternion,
    quaternion_from_R,
    ros_quaternion_from_R_nb,
)
from ..core.records import AirDataSeries, FlightRecord, ImuSeries, PoseSeries, ReferenceSeries, SourceSeries
from ..errors import InputError
from ..geodesy import enu_from_geodetic
from .common import common_config, gnss_fix_series, rate
from .flight import TOPICS, ImportedFlight

__all__ = [
    'GAUSS',
    'Topics',
    'enu_from_ned',
    'flight_from_topics',
    'flu_from_frd',
    'frd_from_flu',
    'gauss_from_tesla',
    'ned_from_enu',
    'px4_quaternion',
    'ros_quaternion',
    'seconds',
    'tesla_from_gauss',
    'microseconds',
]

log = logging.getLogger('flight_state_estimator')

Fields = Mapping[str, np.ndarray]
Topics = Mapping[str, Sequence[Fields]]

# ------------------------------------------------------------------------------------- conversions

GAUSS = 1e-4  # T per gauss
RELATIVE_TIMESTAMP_INVALID = 2147483647  # sensor_combined: the accelerometer sample is invalid
MIN_RAW_RATE = 20.0  # Hz: the raw sensor_gyro / sensor_accel are usually logged at 1 Hz, a status only
MIN_FIX_TYPE = 3  # PX4 fix_type: 0-1 none, 2 2D, 3 3D, 4 DGNSS, 5 RTK float, 6 RTK fixed


def seconds(us: np.ndarray) -> np.ndarray:
    """PX4 microseconds -> float seconds (same clock)."""
    return np.asarray(us, dtype=np.float64) * 1e-6


def microseconds(t: np.ndarray) -> np.ndarray:
    """Float seconds -> PX4 microseconds (uint64), the inverse of ``seconds``."""
    return np.round(np.asarray(t, dtype=np.float64) * 1e6).astype(np.uint64)


def flu_from_frd(v: np.ndarray) -> np.ndarray:
    """(N, 3) body FRD -> FLU (PX4 body axes -> REP-103)."""
    return np.asarray(v, dtype=np.float64) @ FLU_FROM_FRD.T


def frd_from_flu(v: np.ndarray) -> np.ndarray:
    """(N, 3) body FLU -> FRD, the inverse of ``flu_from_frd``."""
    return np.asarray(v, dtype=np.float64) @ FLU_FROM_FRD.T


def enu_from_ned(v: np.ndarray) -> np.ndarray:
    """(N, 3) world NED -> ENU."""
    return np.asarray(v, dtype=np.float64) @ ENU_FROM_NED.T


def ned_from_enu(v: np.ndarray) -> np.ndarray:
    """(N, 3) world ENU -> NED, the inverse of ``enu_from_ned``."""
    return np.asarray(v, dtype=np.float64) @ ENU_FROM_NED.T


def ros_quaternion(q_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4) PX4 quaternions (w, x, y, z) rotating body FRD into NED -> ROS (x, y, z, w) FLU into ENU."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    return ros_quaternion_from_R_nb(R_from_quaternion(q[:, [1, 2, 3, 0]]))


def px4_quaternion(q_xyzw: np.ndarray) -> np.ndarray:
    """(N, 4) ROS (x, y, z, w) FLU -> ENU -> PX4 (w, x, y, z) FRD -> NED, the inverse of ``ros_quaternion``
    (w >= 0)."""
    return quaternion_from_R(R_nb_from_ros_quaternion(q_xyzw))[:, [3, 0, 1, 2]]


def tesla_from_gauss(b: np.ndarray) -> np.ndarray:
    return np.asarray(b, dtype=np.float64) * GAUSS


def gauss_from_tesla(b: np.ndarray) -> np.ndarray:
    return np.asarray(b, dtype=np.float64) / GAUSS


def _vector(f: Fields, name: str, n: int = 3) -> np.ndarray:
    """(N, n) of the array field ``name[0]`` .. ``name[n-1]``."""
    return np.column_stack([np.asarray(f[f'{name}[{i}]'], dtype=np.float64) for i in range(n)])


def _xyz(f: Fields, names: tuple[str, str, str]) -> np.ndarray:
    return np.column_stack([np.asarray(f[n], dtype=np.float64) for n in names])


def sample_times(f: Fields) -> np.ndarray:
    """(N,) s: ``timestamp_sample`` where the topic has it and it is set, else ``timestamp``."""
    stamp = np.asarray(f['timestamp'], dtype=np.float64)
    sample = np.asarray(f.get('timestamp_sample', np.zeros_like(stamp)), dtype=np.float64)
    return seconds(np.where(sample > 0, sample, stamp))


def _geodetic(f: Fields) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """latitude, longitude deg and ellipsoidal height m of a GNSS message (new float fields, or the
    older 1e-7 deg / mm integers; height above the ellipsoid where given, else above MSL)."""
    if 'latitude_deg' in f:
        lat, lon = np.asarray(f['latitude_deg'], float), np.asarray(f['longitude_deg'], float)
        h = np.asarray(f.get('altitude_ellipsoid_m', f.get('altitude_msl_m')), float)
        return lat, lon, h
    lat, lon = np.asarray(f['lat'], float) * 1e-7, np.asarray(f['lon'], float) * 1e-7
    h = np.asarray(f['alt_ellipsoid'] if 'alt_ellipsoid' in f else f['alt'], float) * 1e-3
    return lat, lon, h


# ------------------------------------------------------------------------------------- the mapping


def _first(topics: Topics, *names: str, instance: int = 0) -> Fields | None:
    """The given instance (else the first) of the first of ``names`` the log has with samples."""
    for name in names:
        found = [f for f in topics.get(name, ()) if len(f.get('timestamp', ())) > 0]
        if found:
            return found[instance] if instance < len(found) else found[0]
    return None


def imu_series(topics: Topics, source: str) -> tuple[ImuSeries, str]:
    """(the IMU in base_link FLU, which topic it came from); InputError when the log has none."""
    f = _first(topics, 'sensor_combined')
    if f is not None and len(f['timestamp']) >= 10:
        t = seconds(f['timestamp'])
        gyro = _vector(f, 'gyro_rad')
        accel = _vector(f, 'accelerometer_m_s2')
        relative = np.asarray(f.get('accelerometer_timestamp_relative', np.zeros(t.size)), dtype=np.float64)
        valid = relative != RELATIVE_TIMESTAMP_INVALID
        if np.any(relative[valid] != 0) or not valid.all():  # accelerometer sampled at another time
            t_accel = t[valid] + relative[valid] * 1e-6
            accel = np.column_stack([np.interp(t, t_accel, accel[valid, i]) for i in range(3)])
        return ImuSeries(t, flu_from_frd(gyro), flu_from_frd(accel), frame_id='base_link'), 'sensor_combined'
    gyro_f, accel_f = _first(topics, 'sensor_gyro'), _first(topics, 'sensor_accel')
    raw_rate = rate(sample_times(gyro_f)) if gyro_f is not None else 0.0
    if (
        gyro_f is not None
        and accel_f is not None
        and len(gyro_f['timestamp']) >= 10
        and raw_rate >= MIN_RAW_RATE
    ):
        t = sample_times(gyro_f)
        t_accel = sample_times(accel_f)
        accel = _xyz(accel_f, ('x', 'y', 'z'))
        accel = np.column_stack([np.interp(t, t_accel, accel[:, i]) for i in range(3)])
        inside = (t >= t_accel[0]) & (t <= t_accel[-1])
        imu = ImuSeries(
            t[inside],
            flu_from_frd(_xyz(gyro_f, ('x', 'y', 'z'))[inside]),
            flu_from_frd(accel[inside]),
            frame_id='base_link',
        )
        return imu, 'sensor_gyro + sensor_accel'
    raise InputError(
        f'{source}: no IMU: the log has neither sensor_combined nor sensor_gyro and sensor_accel at '
        f'{MIN_RAW_RATE:g} Hz or more; log sensor_combined (SDLOG_PROFILE default)'
    )


def gnss_series(topics: Topics) -> tuple[SourceSeries | None, SourceSeries | None, dict[str, int]]:
    """(fixes, velocities, counts: 'samples', 'fixed', 'velocity') from vehicle_gps_position or sensor_gps."""
    f = _first(topics, 'vehicle_gps_position', 'sensor_gps')
    if f is None:
        return None, None, {'samples': 0, 'fixed': 0, 'velocity': 0}
    t = sample_times(f)
    fixed = np.asarray(f['fix_type']) >= MIN_FIX_TYPE
    lat, lon, h = _geodetic(f)
    eph, epv = np.asarray(f['eph'], float), np.asarray(f['epv'], float)
    fixed &= np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h) & (eph > 0) & (epv > 0)
    counts = {'samples': int(t.size), 'fixed': int(fixed.sum()), 'velocity': 0}
    fix = None
    if fixed.any():
        fix = gnss_fix_series(t[fixed], lat[fixed], lon[fixed], h[fixed], eph[fixed], epv[fixed])
    velocity = None
    valid = fixed & (np.asarray(f.get('vel_ned_valid', np.ones(t.size)), dtype=bool))
    speed_sigma = np.asarray(f.get('s_variance_m_s', np.full(t.size, np.nan)), float)
    valid &= np.isfinite(speed_sigma) & (speed_sigma > 0)
    if valid.any():
        v_ned = _xyz(f, ('vel_n_m_s', 'vel_e_m_s', 'vel_d_m_s'))[valid]
        cov = np.eye(3) * (speed_sigma[valid] ** 2)[:, None, None]
        velocity = SourceSeries(
            'gnss_velocity',
            'gnss_velocity',
            TOPICS['gnss_velocity'],
            t[valid],
            {'velocity': enu_from_ned(v_ned), 'velocity_covariance': cov},
            frame_id='map',
        )
        counts['velocity'] = int(valid.sum())
    return fix, velocity, counts


def _geoid_separation(topics: Topics) -> float:
    """m, ellipsoidal minus mean-sea-level height of the first fix (0 when the message has only one)."""
    f = _first(topics, 'vehicle_gps_position', 'sensor_gps')
    assert f is not None, 'called only with a fix, which gnss_series read from this message'
    fixed = np.flatnonzero(np.asarray(f['fix_type']) >= MIN_FIX_TYPE)
    pairs = (('altitude_ellipsoid_m', 'altitude_msl_m', 1.0), ('alt_ellipsoid', 'alt', 1e-3))
    for ellipsoid, msl, unit in pairs:
        if ellipsoid in f and msl in f and fixed.size:
            return float(
                (np.asarray(f[ellipsoid], float)[fixed[0]] - np.asarray(f[msl], float)[fixed[0]]) * unit
            )
    return 0.0


def baro_series(topics: Topics) -> SourceSeries | None:
    f = _first(topics, 'vehicle_air_data')
    if f is None or 'baro_pressure_pa' not in f:
        return None
    p = np.asarray(f['baro_pressure_pa'], float)
    ok = np.isfinite(p) & (p > 0)
    return SourceSeries(
        'baro', 'baro', TOPICS['baro'], sample_times(f)[ok], {'fluid_pressure': p[ok]}, frame_id='base_link'
    )


def magnetometer_series(topics: Topics) -> tuple[SourceSeries | None, bool]:
    """(the magnetometer, T body FLU; whether it is calibrated: vehicle_magnetometer)."""
    f = _first(topics, 'vehicle_magnetometer')
    if f is not None:
        field, calibrated = _vector(f, 'magnetometer_ga'), True
    else:
        f, calibrated = _first(topics, 'sensor_mag'), False
        if f is None:
            return None, False
        field = _xyz(f, ('x', 'y', 'z'))
    ok = np.isfinite(field).all(axis=1)
    series = SourceSeries(
        'mag',
        'magnetometer',
        TOPICS['mag'],
        sample_times(f)[ok],
        {'magnetic_field': tesla_from_gauss(flu_from_frd(field[ok]))},
        frame_id='base_link',
    )
    return series, calibrated


def airspeed_series(topics: Topics) -> AirDataSeries | None:
    """True airspeed (m/s) as the air data's ``airspeed`` encoding (x; y, z zero)."""
    f = _first(topics, 'airspeed_validated', 'airspeed')
    if f is None or 'true_airspeed_m_s' not in f:
        return None
    tas = np.asarray(f['true_airspeed_m_s'], float)
    ok = np.isfinite(tas) & (tas >= 0)
    if not ok.any():
        return None
    return AirDataSeries(
        sample_times(f)[ok], np.column_stack([tas[ok], np.zeros((ok.sum(), 2))]), frame_id='base_link'
    )


def primary_instance(topics: Topics) -> int:
    """The EKF2 instance the autopilot used most (estimator_selector_status), 0 when unknown."""
    f = _first(topics, 'estimator_selector_status')
    if f is None or 'primary_instance' not in f or len(f['primary_instance']) == 0:
        return 0
    values, counts = np.unique(np.asarray(f['primary_instance'], dtype=int), return_counts=True)
    return int(values[np.argmax(counts)])


def vision_series(topics: Topics, primary: int) -> tuple[PoseSeries | None, tuple[float, float]]:
    """(external-vision position ENU (EKF2 local frame) and yaw as /pose, (position sigma m, yaw sigma
    rad)) from the observations EKF2 fused; None when the log has none."""
    pos = _first(topics, 'estimator_aid_src_ev_pos', instance=primary)
    if pos is None:
        return None, (0.0, 0.0)
    t = sample_times(pos)
    ne = _vector(pos, 'observation', 2)
    ok = np.isfinite(ne).all(axis=1)
    variance = _vector(pos, 'observation_variance', 2)[ok]
    down = np.zeros(t.size)
    hgt = _first(topics, 'estimator_aid_src_ev_hgt', instance=primary)
    if hgt is not None:
        down = np.interp(t, sample_times(hgt), np.asarray(hgt['observation'], float))
    yaw_sigma, psi = 0.0, np.zeros(t.size)
    yaw = _first(topics, 'estimator_aid_src_ev_yaw', instance=primary)
    if yaw is not None:
        psi = np.interp(t, sample_times(yaw), np.unwrap(np.asarray(yaw['observation'], float)))
        yaw_sigma = float(np.sqrt(np.median(np.asarray(yaw['observation_variance'], float))))
    t, ne, down, psi = t[ok], ne[ok], down[ok], psi[ok]
    position = enu_from_ned(np.column_stack([ne, down]))
    half = 0.5 * (np.pi / 2 - psi)  # ROS yaw = pi/2 - psi, roll and pitch not measured (0)
    orientation = np.column_stack([np.zeros((t.size, 2)), np.sin(half), np.cos(half)])
    return PoseSeries(t, position, orientation), (float(np.sqrt(np.median(variance))), yaw_sigma)


def reference_series(
    topics: Topics, primary: int, origin: tuple[float, float, float] | None, geoid: float = 0.0
) -> tuple[ReferenceSeries, ...]:
    """The autopilot's estimate: odometry (vehicle_attitude with vehicle_local_position in the map frame)
    and sensor_bias (estimator_sensor_bias of the primary instance)."""
    out = []
    att = _first(topics, 'vehicle_attitude')
    if att is not None:
        t = sample_times(att)
        data = {'orientation': ros_quaternion(_vector(att, 'q', 4))}
        local = _first(topics, 'vehicle_local_position')
        position = None if local is None else _local_position_in_map(local, origin, geoid)
        if position is not None:
            t_pos, p_enu, v_enu = position
            inside = (t >= t_pos[0]) & (t <= t_pos[-1])
            t, data = t[inside], {'orientation': data['orientation'][inside]}
            data['position'] = np.column_stack([np.interp(t, t_pos, p_enu[:, i]) for i in range(3)])
            data['velocity'] = np.column_stack([np.interp(t, t_pos, v_enu[:, i]) for i in range(3)])
        if t.size:
            out.append(
                ReferenceSeries(
                    'odometry',
                    TOPICS['reference_odometry'],
                    t,
                    data,
                    'PX4 EKF2 (vehicle_attitude, vehicle_local_position)',
                )
            )
    bias = _first(topics, 'estimator_sensor_bias', instance=primary)
    if bias is not None:
        out.append(
            ReferenceSeries(
                'sensor_bias',
                TOPICS['reference_accel_bias'],
                sample_times(bias),
                {
                    'accel_bias': flu_from_frd(_vector(bias, 'accel_bias')),
                    'gyro_bias': flu_from_frd(_vector(bias, 'gyro_bias')),
                },
                'PX4 EKF2 (estimator_sensor_bias)',
            )
        )
    return tuple(out)


def _local_position_in_map(f: Fields, origin: tuple[float, float, float] | None, geoid: float = 0.0):
    """(t, position ENU, velocity ENU) of vehicle_local_position in the map frame, or None.

    With a GNSS map origin (WGS-84, ellipsoidal height) and EKF2's global reference (ref_lat, ref_lon,
    ref_alt above mean sea level; ``geoid`` m = ellipsoidal minus MSL height of the GNSS) the local NED
    positions are shifted into ENU about the map origin; without a GNSS origin the map is EKF2's local
    frame itself (as for external vision); a GNSS origin but no global reference: None.
    """
    t = sample_times(f)
    p_enu = enu_from_ned(_xyz(f, ('x', 'y', 'z')))
    v_enu = enu_from_ned(_xyz(f, ('vx', 'vy', 'vz')))
    ok = np.isfinite(p_enu).all(axis=1) & np.isfinite(v_enu).all(axis=1)
    if not ok.any():
        return None
    t, p_enu, v_enu = t[ok], p_enu[ok], v_enu[ok]
    if origin is None:
        return t, p_enu, v_enu
    ref = [
        float(np.asarray(f[k], float)[ok][-1]) if k in f else np.nan
        for k in ('ref_lat', 'ref_lon', 'ref_alt')
    ]
    if not np.isfinite(ref).all():
        return None
    offset = enu_from_geodetic(np.array([ref[0]]), np.array([ref[1]]), np.array([ref[2] + geoid]), origin)[0]
    return t, p_enu + offset, v_enu


def _parameter(parameters: Mapping[str, float], name: str, default: float = 0.0) -> float:
    value = parameters.get(name, default)
    return float(value) if np.isfinite(value) else default


def config_values(
    parameters: Mapping[str, float], flight: FlightRecord, calibrated_mag: bool
) -> list[ConfigValue]:
    """Config values from the log's parameters (docs/logs.md: parameters)."""
    out: list[ConfigValue] = []
    imu_pos = np.array([_parameter(parameters, f'EKF2_IMU_POS_{a}') for a in 'XYZ'])
    gps_pos = np.array([_parameter(parameters, f'EKF2_GPS_POS_{a}') for a in 'XYZ'])
    arm = [round(float(x), 6) for x in flu_from_frd((gps_pos - imu_pos)[None])[0]]
    names = {s.name for s in flight.sources}
    for source in ('gnss', 'gnss_velocity'):
        if source not in names:
            continue
        if 'EKF2_GPS_DELAY' in parameters:
            delay = _parameter(parameters, 'EKF2_GPS_DELAY') * 1e-3
            out.append(
                ConfigValue(
                    f'sources.{source}.delay',
                    round(delay, 6),
                    f'EKF2_GPS_DELAY {parameters["EKF2_GPS_DELAY"]:g} ms',
                )
            )
        if any(f'EKF2_GPS_POS_{a}' in parameters for a in 'XYZ'):
            out.append(
                ConfigValue(
                    f'sources.{source}.lever_arm',
                    arm,
                    'EKF2_GPS_POS_X/Y/Z - EKF2_IMU_POS_X/Y/Z (FRD -> FLU) '
                    f'{_fmt3(gps_pos)} - {_fmt3(imu_pos)} m',
                )
            )
    if 'mag' in names and 'EKF2_MAG_DECL' in parameters:
        decl = _parameter(parameters, 'EKF2_MAG_DECL')
        out.append(
            ConfigValue(
                'sources.mag.declination', round(float(np.deg2rad(decl)), 6), f'EKF2_MAG_DECL {decl:g} deg'
            )
        )
    if 'mag' in names and not calibrated_mag:
        out.append(
            ConfigValue(
                'sources.mag.estimate_bias',
                [True, True, True],
                'sensor_mag is raw (no vehicle_magnetometer logged): its hard-iron bias is estimated',
            )
        )
    return out


def _clipping(topics: Topics, imu: ImuSeries, notes: list[str]) -> list[ConfigValue]:
    """A note on sensor_combined's clipping flags: a flagged sample averages raw samples of which one at
    least was clipped (by vibration, an impact), so it reads short of the true specific force; it is
    kept (the flagged averages stay far inside the measuring range, so imu.accel_range cannot tell them)
    and counts as noise of the fit."""
    f = _first(topics, 'sensor_combined')
    if f is None or 'accelerometer_clipping' not in f:
        return []
    t = seconds(f['timestamp']) - imu.t[0]
    clipped = (np.asarray(f['accelerometer_clipping']) > 0) | (
        np.asarray(f.get('gyro_clipping', np.zeros(t.size))) > 0
    )
    if clipped.any():
        notes.append(
            f'IMU clipping flagged in {int(clipped.sum())} sensor_combined samples between '
            f'{t[clipped][0]:.1f} and {t[clipped][-1]:.1f} s (vibration or impact): kept, they read short'
        )
    return []


def _fmt3(v: np.ndarray) -> str:
    return '(' + ', '.join(f'{x:g}' for x in v) + ')'


def flight_from_topics(
    topics: Topics, parameters: Mapping[str, float], *, source: str, log_format: str, autopilot: str = ''
) -> ImportedFlight:
    """An ImportedFlight from PX4 topics (see the module docstring); InputError without an IMU."""
    imu, imu_topic = imu_series(topics, source)
    notes: list[str] = []
    if imu_topic != 'sensor_combined':
        notes.append(f'IMU from the raw {imu_topic} (no sensor_combined): sensor frame and uncalibrated')
    fix, velocity, counts = gnss_series(topics)
    gnss_status = 'absent' if counts['samples'] == 0 else 'fixed' if fix is not None else 'no_fix'
    if counts['samples'] and counts['fixed'] < counts['samples']:
        f = _first(topics, 'vehicle_gps_position', 'sensor_gps')
        extra = ''
        if f is not None and 'jamming_indicator' in f:
            jam = np.asarray(f['jamming_indicator'], float)
            extra = f', jamming_indicator {jam.min():g}..{jam.max():g}'
        notes.append(
            f'GNSS: {counts["samples"] - counts["fixed"]} of {counts["samples"]} samples without a 3D '
            f'fix (fix_type < 3) dropped{extra}'
        )
    baro = baro_series(topics)
    mag, calibrated = magnetometer_series(topics)
    if mag is not None and rate(mag.t) < 5.0:
        topic = 'vehicle_magnetometer' if calibrated else 'sensor_mag'
        notes.append(f'magnetometer logged at {rate(mag.t):.1f} Hz only ({topic}): a weak heading source')
    primary = primary_instance(topics)
    pose, (pos_sigma, yaw_sigma) = vision_series(topics, primary)
    origin, geoid = None, 0.0
    if fix is not None:
        origin = (
            float(fix.data['latitude'][0]),
            float(fix.data['longitude'][0]),
            float(fix.data['altitude'][0]),
        )
        geoid = _geoid_separation(topics)
    sources = tuple(s for s in (fix, velocity, baro, mag) if s is not None)
    record = FlightRecord(
        imu=imu,
        pose=pose,
        air_data=airspeed_series(topics),
        source=source,
        sources=sources,
        map_origin=origin,
        references=reference_series(topics, primary, origin, geoid),
    )
    config = config_values(parameters, record, calibrated)
    config += _clipping(topics, imu, notes)
    if pose is not None:
        config.append(
            ConfigValue(
                'pose.position_sigma',
                [round(pos_sigma, 6)] * 3,
                'estimator_aid_src_ev_pos / _ev_hgt observation_variance (median)',
            )
        )
        if yaw_sigma > 0:
            config.append(
                ConfigValue(
                    'pose.attitude_sigma',
                    [0.0, 0.0, round(yaw_sigma, 6)],
                    'estimator_aid_src_ev_yaw observation_variance (median); roll and pitch '
                    'are not measured by it',
                )
            )
    config += common_config(record)
    return ImportedFlight(record, log_format, autopilot, dict(parameters), config, notes, gnss_status)
