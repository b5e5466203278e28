"""ArduPilot DataFlash messages into the contract.

Input: ``Messages`` = message name -> field -> (N,) array, one entry per instance for the modern
multi-instance messages (``IMU`` with ``I`` = 0 as ``IMU``, ``I`` = 1 as ``IMU[1]``; the 2015-era
``IMU2`` / ``IMU3`` stay as named). Times are ``TimeUS`` (microseconds since boot) or, in older logs,
``TimeMS`` (milliseconds; the old GPS message has its boot time in ``T``, its ``TimeMS`` is GPS time of
week); records get float seconds on the boot clock.

Every conversion between ArduPilot's conventions and ROS's is in the first section below and tested both
ways: body FRD <-> FLU, NED <-> ENU, Euler angles in degrees (roll, pitch, yaw: R = Rz Ry Rx, FRD -> NED)
<-> quaternions xyzw FLU -> ENU, milligauss <-> tesla, ground speed and course <-> NED velocity.

What is read (docs/logs.md has the full table): ``IMU`` (body frame: AHRS_ORIENTATION is applied before
logging), ``GPS`` fixes with ``Status`` >= 3 (3D) and their accuracy from ``GPA`` (HAcc, VAcc, SAcc) or
the 2015 ``UBX3`` (hAcc, vAcc, sAcc), else from HDop; ``BARO`` (Pa), ``MAG`` (mGauss, offsets applied
onboard), ``ARSP`` (airspeed, m/s); the references: the EKF's own estimate (``XKF1`` EKF3 core 0, else
``NKF1`` EKF2, else ``EKF1``: attitude, NED velocity, NED position about the EKF origin ``ORGN``) and, in
a SITL log, the simulator's truth (``SIM``: attitude; ``SIM2``: velocity).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..bagio.log_config import ConfigValue
from ..core.frames import (
    FLU_FROM_FRD,
    R_from_euler,
    R_nb_from_ros_quaternion,
    euler_from_R,
    ros_quaternion_from_R_nb,
)
from ..core.records import AirDataSeries, FlightRecord, ImuSeries, ReferenceSeries, SourceSeries
from ..errors import InputError
from ..geodesy import enu_from_geodetic
from .common import common_config, gnss_fix_series
from .flight import TOPICS, ImportedFlight

__all__ = [
    'MILLIGAUSS',
    'Messages',
    'euler_deg_from_ros_quaternion',
    'flight_from_messages',
    'milligauss_from_tesla',
    'ned_velocity',
    'ros_quaternion_from_euler_deg',
    'speed_course',
    'tesla_from_milligauss',
]

Fields = Mapping[str, np.ndarray]
Messages = Mapping[str, Fields]

# ------------------------------------------------------------------------------------- conversions

MILLIGAUSS = 1e-7  # T per mGauss
MIN_FIX = 3  # GPS Status: 0 no GPS, 1 no fix, 2 2D, 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed


def ros_quaternion_from_euler_deg(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 4) ROS xyzw FLU -> ENU of ArduPilot's Euler angles (deg; roll, pitch, yaw of FRD in NED,
    R = Rz(yaw) Ry(pitch) Rx(roll))."""
    R_nb = R_from_euler(np.deg2rad(pitch), np.deg2rad(roll), np.deg2rad(yaw))
    return ros_quaternion_from_R_nb(R_nb)


def euler_deg_from_ros_quaternion(q_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ArduPilot's (roll, pitch, yaw) deg, yaw in [0, 360), of ROS quaternions: the inverse of
    ``ros_quaternion_from_euler_deg``."""
    theta, phi, psi = np.moveaxis(np.rad2deg(euler_from_R(R_nb_from_ros_quaternion(q_xyzw))), -1, 0)
    return phi, theta, np.mod(psi, 360.0)


def tesla_from_milligauss(b: np.ndarray) -> np.ndarray:
    return np.asarray(b, dtype=np.float64) * MILLIGAUSS


def milligauss_from_tesla(b: np.ndarray) -> np.ndarray:
    return np.asarray(b, dtype=np.float64) / MILLIGAUSS


def ned_velocity(speed: np.ndarray, course_deg: np.ndarray, down: np.ndarray) -> np.ndarray:
    """(N, 3) NED velocity from ground speed (m/s), course over ground (deg clockwise from north) and
    the vertical speed (m/s, down positive: ArduPilot's GPS VZ)."""
    c = np.deg2rad(np.asarray(course_deg, dtype=np.float64))
    speed = np.asarray(speed, dtype=np.float64)
    return np.column_stack([speed * np.cos(c), speed * np.sin(c), np.asarray(down, dtype=np.float64)])


def speed_course(v_ned: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ground speed m/s, course deg in [0, 360), down m/s) of NED velocities: inverse of ``ned_velocity``."""
    v = np.asarray(v_ned, dtype=np.float64)
    return np.hypot(v[:, 0], v[:, 1]), np.mod(np.rad2deg(np.arctan2(v[:, 1], v[:, 0])), 360.0), v[:, 2]


def _flu(v_frd: np.ndarray) -> np.ndarray:
    return np.asarray(v_frd, dtype=np.float64) @ FLU_FROM_FRD.T


def _enu(v_ned: np.ndarray) -> np.ndarray:
    v = np.asarray(v_ned, dtype=np.float64)
    return np.column_stack([v[:, 1], v[:, 0], -v[:, 2]])


def boot_seconds(f: Fields, *, gps: bool = False) -> np.ndarray:
    """(N,) s since boot: TimeUS, else the old TimeMS (the old GPS message: T)."""
    if 'TimeUS' in f:
        return np.asarray(f['TimeUS'], dtype=np.float64) * 1e-6
    key = 'T' if gps and 'T' in f else 'TimeMS'
    return np.asarray(f[key], dtype=np.float64) * 1e-3


def _xyz(f: Fields, names: tuple[str, str, str]) -> np.ndarray:
    return np.column_stack([np.asarray(f[n], dtype=np.float64) for n in names])


# ------------------------------------------------------------------------------------- the mapping


def _message(messages: Messages, *names: str) -> Fields | None:
    for name in names:
        f = messages.get(name)
        if f is not None and len(next(iter(f.values()), ())) > 0:
            return f
    return None


def imu_series(messages: Messages, source: str) -> ImuSeries:
    f = _message(messages, 'IMU')
    if f is None or len(f['GyrX']) < 10:
        raise InputError(
            f'{source}: no IMU: the log has no IMU messages (10 or more); enable IMU logging '
            '(LOG_BITMASK) and fly again'
        )
    t = boot_seconds(f)
    keep = np.concatenate([[True], np.diff(t) > 0])  # repeated stamps of a log written twice
    gyro = _flu(_xyz(f, ('GyrX', 'GyrY', 'GyrZ'))[keep])
    accel = _flu(_xyz(f, ('AccX', 'AccY', 'AccZ'))[keep])
    return ImuSeries(t[keep], gyro, accel, frame_id='base_link')


def _accuracy(
    messages: Messages, t_gps: np.ndarray, hdop: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """(horizontal m, vertical m, speed m/s sigmas at the GPS stamps, where they came from)."""
    for name, keys in (('GPA', ('HAcc', 'VAcc', 'SAcc')), ('UBX3', ('hAcc', 'vAcc', 'sAcc'))):
        found = _message(messages, name)
        if found is not None:
            t = boot_seconds(found)
            h, v, speed = (np.interp(t_gps, t, found[key]) for key in keys)
            return h, v, speed, f'{name} {", ".join(keys)}'
    hdop = np.maximum(np.asarray(hdop, dtype=np.float64), 0.5)
    return 2.0 * hdop, 3.0 * hdop, np.full(hdop.shape, 0.5), 'HDop (2 m x HDop, 3 m x HDop; 0.5 m/s)'


def gnss_series(messages: Messages) -> tuple[SourceSeries | None, SourceSeries | None, dict[str, int], str]:
    """(fixes, velocities, counts, where the accuracy came from)."""
    f = _message(messages, 'GPS')
    if f is None:
        return None, None, {'samples': 0, 'fixed': 0}, ''
    t = boot_seconds(f, gps=True)
    h_acc, v_acc, s_acc, origin = _accuracy(messages, t, f.get('HDop', np.full(t.size, 1.0)))
    lat, lon, alt = (np.asarray(f[k], dtype=np.float64) for k in ('Lat', 'Lng', 'Alt'))
    fixed = (np.asarray(f['Status']) >= MIN_FIX) & (h_acc > 0) & (v_acc > 0) & np.isfinite(lat + lon + alt)
    fixed &= np.concatenate([[True], np.diff(t) > 0])
    counts = {'samples': int(t.size), 'fixed': int(fixed.sum())}
    if not fixed.any():
        return None, None, counts, origin
    fix = gnss_fix_series(t[fixed], lat[fixed], lon[fixed], alt[fixed], h_acc[fixed], v_acc[fixed])
    v_ned = ned_velocity(f['Spd'], f['GCrs'], f['VZ'])[fixed]
    velocity = SourceSeries(
        'gnss_velocity',
        'gnss_velocity',
        TOPICS['gnss_velocity'],
        t[fixed],
        {
            'velocity': _enu(v_ned),
            'velocity_covariance': np.eye(3) * (np.maximum(s_acc[fixed], 0.05) ** 2)[:, None, None],
        },
        frame_id='map',
    )
    return fix, velocity, counts, origin


def baro_series(messages: Messages) -> SourceSeries | None:
    f = _message(messages, 'BARO')
    if f is None or 'Press' not in f:
        return None
    p = np.asarray(f['Press'], dtype=np.float64)
    t = boot_seconds(f)
    ok = np.isfinite(p) & (p > 0) & np.concatenate([[True], np.diff(t) > 0])
    return SourceSeries(
        'baro', 'baro', TOPICS['baro'], t[ok], {'fluid_pressure': p[ok]}, frame_id='base_link'
    )


def magnetometer_series(messages: Messages) -> SourceSeries | None:
    f = _message(messages, 'MAG')
    if f is None:
        return None
    t = boot_seconds(f)
    ok = np.concatenate([[True], np.diff(t) > 0])
    field = tesla_from_milligauss(_flu(_xyz(f, ('MagX', 'MagY', 'MagZ'))[ok]))
    return SourceSeries(
        'mag', 'magnetometer', TOPICS['mag'], t[ok], {'magnetic_field': field}, frame_id='base_link'
    )


def airspeed_series(messages: Messages) -> AirDataSeries | None:
    f = _message(messages, 'ARSP')
    if f is None or 'Airspeed' not in f:
        return None
    v = np.asarray(f['Airspeed'], dtype=np.float64)
    t = boot_seconds(f)
    ok = np.isfinite(v) & (v >= 0) & np.concatenate([[True], np.diff(t) > 0])
    return AirDataSeries(t[ok], np.column_stack([v[ok], np.zeros((int(ok.sum()), 2))]), frame_id='base_link')


def reference_series(
    messages: Messages, origin: tuple[float, float, float] | None
) -> tuple[ReferenceSeries, ...]:
    """The EKF's estimate (attitude, velocity, position about ORGN in the map) and SITL's truth."""
    out = []
    ekf_name = next((n for n in ('XKF1', 'NKF1', 'EKF1') if _message(messages, n) is not None), None)
    if ekf_name is not None:
        f = messages[ekf_name]
        t = boot_seconds(f)
        keep = np.concatenate([[True], np.diff(t) > 0])
        data = {
            'orientation': ros_quaternion_from_euler_deg(f['Roll'], f['Pitch'], f['Yaw'])[keep],
            'velocity': _enu(_xyz(f, ('VN', 'VE', 'VD')))[keep],
        }
        ekf_origin = _message(messages, 'ORGN')
        if origin is not None and ekf_origin is not None:
            kind = np.asarray(ekf_origin.get('Type', np.zeros(1)))
            i = int(np.flatnonzero(kind == 0)[0]) if (kind == 0).any() else 0
            offset = enu_from_geodetic(
                np.array([ekf_origin['Lat'][i]]),
                np.array([ekf_origin['Lng'][i]]),
                np.array([ekf_origin['Alt'][i]]),
                origin,
            )[0]
            data['position'] = _enu(_xyz(f, ('PN', 'PE', 'PD')))[keep] + offset
        name = {'XKF1': 'EKF3 (XKF1 core 0)', 'NKF1': 'EKF2 (NKF1)', 'EKF1': 'EKF (EKF1)'}[ekf_name]
        out.append(
            ReferenceSeries('odometry', TOPICS['reference_odometry'], t[keep], data, f'ArduPilot {name}')
        )
    sim = _message(messages, 'SIM')
    if sim is not None:
        t = boot_seconds(sim)
        keep = np.concatenate([[True], np.diff(t) > 0])
        data = {'orientation': ros_quaternion_from_euler_deg(sim['Roll'], sim['Pitch'], sim['Yaw'])[keep]}
        sim2 = _message(messages, 'SIM2')
        if sim2 is not None:
            t2 = boot_seconds(sim2)
            v = _enu(_xyz(sim2, ('VN', 'VE', 'VD')))
            data['velocity'] = np.column_stack([np.interp(t[keep], t2, v[:, i]) for i in range(3)])
        out.append(
            ReferenceSeries('simulator', '/reference/simulator', t[keep], data, 'ArduPilot SITL (SIM, SIM2)')
        )
    return tuple(out)


def _parameter(parameters: Mapping[str, float], *names: str) -> tuple[str, float] | None:
    for name in names:
        if name in parameters and np.isfinite(parameters[name]):
            return name, float(parameters[name])
    return None


def config_values(
    parameters: Mapping[str, float], record: FlightRecord
) -> tuple[list[ConfigValue], list[str]]:
    """(config values from the log's parameters, notes)."""
    out: list[ConfigValue] = []
    notes: list[str] = []
    names = {s.name for s in record.sources}
    delay = _parameter(parameters, 'GPS_DELAY_MS', 'GPS1_DELAY_MS')
    gps_pos = [_parameter(parameters, f'GPS_POS1_{a}', f'GPS1_POS_{a}') for a in 'XYZ']
    ins_pos = [_parameter(parameters, f'INS_POS1_{a}') for a in 'XYZ']
    arm_frd = np.array(
        [(g[1] if g else 0.0) - (i[1] if i else 0.0) for g, i in zip(gps_pos, ins_pos, strict=True)]
    )
    for source in ('gnss', 'gnss_velocity'):
        if source not in names:
            continue
        if delay is not None and delay[1] > 0:
            out.append(
                ConfigValue(
                    f'sources.{source}.delay', round(delay[1] * 1e-3, 6), f'{delay[0]} {delay[1]:g} ms'
                )
            )
        if any(gps_pos):
            arm = [round(float(x), 6) for x in _flu(arm_frd[None])[0]]
            out.append(
                ConfigValue(
                    f'sources.{source}.lever_arm',
                    arm,
                    f'GPS_POS1_X/Y/Z - INS_POS1_X/Y/Z (FRD -> FLU) {arm_frd.tolist()} m',
                )
            )
    if 'gnss' in names and (delay is None or delay[1] <= 0):
        notes.append(
            'GPS_DELAY_MS is 0 or absent: the receiver lag is the driver default, not in the log; '
            'sources.gnss.estimate_delay: true can find it'
        )
    decl = _parameter(parameters, 'COMPASS_DEC')
    if 'mag' in names and decl is not None:
        out.append(ConfigValue('sources.mag.declination', round(decl[1], 6), f'COMPASS_DEC {decl[1]:g} rad'))
    return out, notes


def flight_from_messages(
    messages: Messages, parameters: Mapping[str, float], *, source: str, autopilot: str = ''
) -> ImportedFlight:
    """An ImportedFlight from DataFlash messages (module docstring); InputError without an IMU."""
    imu = imu_series(messages, source)
    notes: list[str] = []
    fix, velocity, counts, accuracy = gnss_series(messages)
    if counts['samples'] and counts['fixed'] < counts['samples']:
        notes.append(
            f'GNSS: {counts["samples"] - counts["fixed"]} of {counts["samples"]} GPS samples without a 3D '
            'fix (Status < 3) dropped'
        )
    if fix is not None and accuracy.startswith('HDop'):
        notes.append(f'GNSS accuracy not logged (no GPA / UBX3): sigma from {accuracy}')
    sources = tuple(
        s for s in (fix, velocity, baro_series(messages), magnetometer_series(messages)) if s is not None
    )
    origin = None
    if fix is not None:
        origin = (
            float(fix.data['latitude'][0]),
            float(fix.data['longitude'][0]),
            float(fix.data['altitude'][0]),
        )
    record = FlightRecord(
        imu=imu,
        air_data=airspeed_series(messages),
        source=source,
        sources=sources,
        map_origin=origin,
        references=reference_series(messages, origin),
    )
    if record.air_data is not None:
        notes.append(
            'ARSP Airspeed is the equivalent airspeed (EAS): the air-data scale factor absorbs EAS to TAS'
        )
    config, more = config_values(parameters, record)
    config += common_config(record)
    rate = (imu.t.size - 1) / (imu.t[-1] - imu.t[0])
    if rate < 100:
        notes.append(
            f'IMU logged at {rate:.0f} Hz: ArduPilot logs filtered snapshots, not averages over the '
            'interval, so fast motion between them is lost (log it faster: INS_RAW_LOG / LOG_BITMASK)'
        )
    status = 'absent' if counts['samples'] == 0 else 'fixed' if fix is not None else 'no_fix'
    return ImportedFlight(record, 'dataflash', autopilot, dict(parameters), config, notes + more, status)
