"""The benchmark's stopgap reader of autopilot logs (to be replaced by ``flight_state_estimator.importers``).

Until the importers of the issue "A drone's own log" land, ``real_holdout.py`` reads its logs here:
PX4 ULog (pyulog), ArduPilot DataFlash (pymavlink) and ROS 1 bags (the package's own ``bagio``), each
into a ``core.records.FlightRecord`` in the product's frames (body FLU, world ENU), plus what the
baselines need beside it (the GNSS fixes in map ENU, the receiver's velocity and accuracy).

Frames, as the logs record them:

* PX4 (a ULog, or the CSV files ``ulog2csv`` writes of one: the same fields) ``sensor_combined``: gyro
  rad/s and specific force m/s^2, body FRD: FLU = diag(1, -1, -1) FRD for both.
  ``vehicle_gps_position``: latitude / longitude deg (1e-7 deg integers in older logs), ellipsoidal
  altitude m (mm in older logs), ``eph`` / ``epv`` m, velocity NED m/s; ``timestamp_sample`` where
  present. ``vehicle_attitude.q``: body FRD -> NED, Hamilton, w first. ``airspeed_validated``: true
  airspeed m/s.
* ArduPilot ``IMU``: GyrX..Z rad/s and AccX..Z m/s^2, body FRD (as PX4). ``GPS``: Lat / Lng deg, Alt m
  above mean sea level (a constant offset from the ellipsoid here: only the map origin moves), Spd m/s,
  GCrs deg from north, VZ m/s down; Status >= 3 is a 3-D fix. ``ATT``: Roll, Pitch, Yaw deg, FRD/NED.
* The robot_localization Husky bag: ``/imu/data`` in ``imu_link``, mounted with its y axis up (gravity
  reads +9.8 on y); the bag has no /tf_static, so the mounting is stated here (``HUSKY_BODY_FROM_IMU``).

Times are float seconds of the log's own clock (boot time for autopilot logs, header stamps for bags).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from flight_state_estimator.core.frames import ENU_FROM_NED, FLU_FROM_FRD
from flight_state_estimator.core.records import AirDataSeries, FlightRecord, ImuSeries, SourceSeries
from flight_state_estimator.geodesy import enu_from_geodetic

__all__ = ['AHRS_SOURCE', 'GNSS_SOURCE', 'HUSKY_BODY_FROM_IMU', 'LoadedLog', 'attitude_series',
           'enu_quaternion_from_ned_frd', 'load_dataflash', 'load_husky_bag', 'load_ulog', 'load_ulog_csv',
           'navsatfix_series']

#: Husky bag: base_link FLU axes (rows) in imu_link axes. z up = imu y (gravity reads +9.8 on y). The
#: mounting yaw is not recorded; any yaw about the vertical only renames the body axes (no lever arm or
#: vehicle-frame constraint is used), so x = -imu x, the axis whose own AHRS heading is nearest the track.
HUSKY_BODY_FROM_IMU = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])

GNSS_SOURCE = 'gnss'
GNSS_TOPIC = '/gnss'
AHRS_SOURCE = 'ahrs'


@dataclass
class LoadedLog:
    """One log read for the benchmark.

    record: the IMU plus the GNSS fixes as the navsatfix source ``gnss``, ROS frames. gnss_t (M,) s;
    gnss_enu (M, 3) m ENU about ``origin``; gnss_velocity (M, 3) m/s ENU or None; gnss_accuracy (M, 3) m,
    the receiver's own sigma (eph, eph, epv) or the bag's covariance diagonal. origin: (lat deg, lon deg,
    height m) of the map. attitude: the autopilot's own attitude estimate at its own rate as the source
    ``ahrs`` (kind imu_orientation, body FLU -> ENU), or None. air_data: the true airspeed (x = TAS m/s;
    config ``air_data.encoding: airspeed``) where the log has it, else None; not in ``record``.
    """

    name: str
    record: FlightRecord
    gnss_t: np.ndarray
    gnss_enu: np.ndarray
    gnss_velocity: np.ndarray | None
    gnss_accuracy: np.ndarray
    origin: tuple[float, float, float]
    attitude: SourceSeries | None = None
    air_data: AirDataSeries | None = None

    def window(self, start: float, end: float) -> LoadedLog:
        """The part from start to end s after the first IMU sample (every stream cut to it)."""
        t0 = float(self.record.imu.t[0])
        lo, hi = t0 + start, t0 + end
        imu = self.record.imu
        keep = (imu.t >= lo) & (imu.t <= hi)
        record = replace(self.record, imu=ImuSeries(imu.t[keep], imu.angular_velocity[keep],
                                                    imu.linear_acceleration[keep]),
                         sources=tuple(_cut_source(s, lo, hi) for s in self.record.sources))
        g = (self.gnss_t >= lo) & (self.gnss_t <= hi)
        velocity = None if self.gnss_velocity is None else self.gnss_velocity[g]
        attitude = None if self.attitude is None else _cut_source(self.attitude, lo, hi)
        air = self.air_data
        if air is not None:
            a = (air.t >= lo) & (air.t <= hi)
            air = AirDataSeries(air.t[a], air.velocity[a])
        return replace(self, record=record, gnss_t=self.gnss_t[g], gnss_enu=self.gnss_enu[g],
                       gnss_velocity=velocity, gnss_accuracy=self.gnss_accuracy[g], attitude=attitude,
                       air_data=air)


def _cut_source(series: SourceSeries, lo: float, hi: float) -> SourceSeries:
    keep = (series.t >= lo) & (series.t <= hi)
    return replace(series, t=series.t[keep], data={k: v[keep] for k, v in series.data.items()})


def navsatfix_series(t: np.ndarray, lat: np.ndarray, lon: np.ndarray, height: np.ndarray,
                     accuracy: np.ndarray) -> SourceSeries:
    """A NavSatFix-like source: deg, deg, m ellipsoidal; accuracy (M, 3) m sigma ENU (covariance known)."""
    covariance = np.zeros((t.size, 3, 3))
    covariance[:, [0, 1, 2], [0, 1, 2]] = np.asarray(accuracy, dtype=float) ** 2
    data = {'latitude': np.asarray(lat, dtype=float), 'longitude': np.asarray(lon, dtype=float),
            'altitude': np.asarray(height, dtype=float), 'position_covariance': covariance,
            'covariance_known': np.ones(t.size)}
    return SourceSeries(GNSS_SOURCE, 'navsatfix', GNSS_TOPIC, np.asarray(t, dtype=float), data, 'gnss')


def enu_quaternion_from_ned_frd(q_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4) xyzw body FLU -> ENU from PX4 / ArduPilot quaternions (w, x, y, z) body FRD -> NED."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q_wxyz, dtype=float)
    R_ned_frd = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    R_enu_flu = ENU_FROM_NED @ R_ned_frd @ FLU_FROM_FRD.T
    return Rotation.from_matrix(R_enu_flu).as_quat()


def attitude_series(t: np.ndarray, q_xyzw: np.ndarray) -> SourceSeries:
    """The autopilot's attitude as an AHRS source (imu_orientation): (M, 4) xyzw body FLU -> ENU."""
    return SourceSeries(AHRS_SOURCE, 'imu_orientation', '/imu', np.asarray(t, dtype=float),
                        {'orientation': np.asarray(q_xyzw, dtype=float)}, 'base_link')


def _loaded(name: str, imu: ImuSeries, gnss_t: np.ndarray, lat: np.ndarray, lon: np.ndarray,
            height: np.ndarray, accuracy: np.ndarray, velocity: np.ndarray | None,
            source: str, attitude: SourceSeries | None = None) -> LoadedLog:
    origin = (float(lat[0]), float(lon[0]), float(height[0]))
    fix = navsatfix_series(gnss_t, lat, lon, height, accuracy)
    record = FlightRecord(imu=imu, source=source, sources=(fix,))
    return LoadedLog(name, record, gnss_t, enu_from_geodetic(lat, lon, height, origin), velocity,
                     np.asarray(accuracy, dtype=float), origin, attitude)


# ---------------------------------------------------------------------------------------------- PX4


PX4_TOPICS = ('sensor_combined', 'vehicle_gps_position', 'vehicle_attitude', 'airspeed_validated')


def load_ulog(path: str | Path, name: str = '') -> LoadedLog:
    """A PX4 ULog: ``sensor_combined`` (IMU), ``vehicle_gps_position`` (3-D fixes only),
    ``vehicle_attitude`` (the autopilot's own estimate) as the AHRS source and, where logged,
    ``airspeed_validated`` (true airspeed) as air data."""
    from pyulog import ULog

    ulog = ULog(str(path), list(PX4_TOPICS), disable_str_exceptions=True)
    topics = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    return _px4(name or Path(path).stem, topics, str(path))


def load_ulog_csv(directory: str | Path, name: str = '') -> LoadedLog:
    """A PX4 log as ``ulog2csv`` wrote it: ``<prefix>_<topic>_0.csv`` per topic, the same fields."""
    directory = Path(directory)
    topics = {}
    for topic in PX4_TOPICS:
        found = sorted(directory.glob(f'*_{topic}_0.csv'))
        if found:
            table = np.genfromtxt(found[0], delimiter=',', names=True, deletechars='', dtype=float)
            topics[topic] = {field: np.asarray(table[field]) for field in table.dtype.names}
    return _px4(name or directory.name, topics, str(directory))


def _px4(name: str, topics: dict, source: str) -> LoadedLog:
    sc = topics['sensor_combined']
    t = sc['timestamp'] * 1e-6
    gyro_frd = np.column_stack([sc[f'gyro_rad[{i}]'] for i in range(3)])
    accel_frd = np.column_stack([sc[f'accelerometer_m_s2[{i}]'] for i in range(3)])
    imu = ImuSeries(t, gyro_frd @ FLU_FROM_FRD.T, accel_frd @ FLU_FROM_FRD.T)
    g = topics['vehicle_gps_position']
    fix = g['fix_type'] >= 3
    t_gnss = _sample_times(g)[fix]
    if 'latitude_deg' in g:
        lat, lon, height = g['latitude_deg'], g['longitude_deg'], g['altitude_ellipsoid_m']
    else:  # older logs: 1e-7 deg and mm
        lat, lon, height = g['lat'] * 1e-7, g['lon'] * 1e-7, g['alt_ellipsoid'] * 1e-3
    accuracy = np.column_stack([g['eph'], g['eph'], g['epv']])[fix]
    velocity = np.column_stack([g['vel_n_m_s'], g['vel_e_m_s'], g['vel_d_m_s']])[fix] @ ENU_FROM_NED.T
    loaded = _loaded(name, imu, t_gnss, lat[fix], lon[fix], height[fix], accuracy, velocity, source,
                     _px4_attitude(topics.get('vehicle_attitude')))
    return replace(loaded, air_data=_px4_airspeed(topics.get('airspeed_validated')))


def _px4_attitude(att: dict | None) -> SourceSeries | None:
    if att is None:
        return None
    q = enu_quaternion_from_ned_frd(np.column_stack([att[f'q[{i}]'] for i in range(4)]))
    return attitude_series(_sample_times(att), q)


def _px4_airspeed(air: dict | None) -> AirDataSeries | None:
    """True airspeed as air data (encoding ``airspeed``: x = TAS m/s, y and z unused), valid samples."""
    if air is None:
        return None
    tas = np.asarray(air['true_airspeed_m_s'], dtype=float)
    valid = np.isfinite(tas)
    if 'airspeed_sensor_measurement_valid' in air:
        valid &= np.asarray(air['airspeed_sensor_measurement_valid']) > 0
    velocity = np.zeros((int(valid.sum()), 3))
    velocity[:, 0] = tas[valid]
    return AirDataSeries(_sample_times(air)[valid], velocity)


def _sample_times(data: dict) -> np.ndarray:
    """s: ``timestamp_sample`` where the log sets it (some drivers leave it 0), else ``timestamp``."""
    sampled = 'timestamp_sample' in data and np.all(data['timestamp_sample'] > 0)
    return (data['timestamp_sample'] if sampled else data['timestamp']) * 1e-6


# ---------------------------------------------------------------------------------------- ArduPilot


def load_dataflash(path: str | Path, name: str = '', imu: str = 'IMU') -> LoadedLog:
    """An ArduPilot DataFlash log: ``IMU`` (the first IMU), ``GPS`` (Status >= 3) and ``ATT`` (the
    autopilot's attitude) as the AHRS source. Times from TimeUS (or TimeMS in older logs)."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path))
    rows: dict[str, list] = {imu: [], 'GPS': [], 'ATT': []}
    while True:
        msg = log.recv_match(type=list(rows))
        if msg is None:
            break
        rows[msg.get_type()].append(msg.to_dict())
    stamp = _dataflash_seconds
    i = rows[imu]
    t = np.array([stamp(m) for m in i])
    gyro_frd = np.array([[m['GyrX'], m['GyrY'], m['GyrZ']] for m in i])
    accel_frd = np.array([[m['AccX'], m['AccY'], m['AccZ']] for m in i])
    keep = np.r_[True, np.diff(t) > 0]  # DataFlash repeats a stamp when a sample is logged twice
    attitude = _dataflash_attitude(rows['ATT'])
    series = ImuSeries(t[keep], gyro_frd[keep] @ FLU_FROM_FRD.T, accel_frd[keep] @ FLU_FROM_FRD.T)
    gps = [m for m in rows['GPS'] if m['Status'] >= 3]
    t_gnss = np.array([_gps_boot_seconds(m) for m in gps])
    lat, lon, alt = (np.array([m[k] for m in gps]) for k in ('Lat', 'Lng', 'Alt'))
    speed, course = np.array([m['Spd'] for m in gps]), np.radians([m['GCrs'] for m in gps])
    climb = -np.array([m['VZ'] for m in gps])
    velocity = np.column_stack([speed * np.sin(course), speed * np.cos(course), climb])
    hdop = np.array([m['HDop'] for m in gps])
    accuracy = np.column_stack([hdop, hdop, 1.5 * hdop])  # DataFlash of 2015 logs no accuracy: HDOP x 1 m
    return _loaded(name or Path(path).stem, series, t_gnss, lat, lon, alt, accuracy, velocity, str(path),
                   attitude)


def _dataflash_attitude(att: list[dict]) -> SourceSeries | None:
    if not att:
        return None
    from scipy.spatial.transform import Rotation

    rpy = np.radians([[m['Roll'], m['Pitch'], m['Yaw']] for m in att])
    q_ned_frd = Rotation.from_euler('ZYX', rpy[:, ::-1]).as_quat()[:, [3, 0, 1, 2]]
    t = np.array([_dataflash_seconds(m) for m in att])
    keep = np.r_[True, np.diff(t) > 0]
    return attitude_series(t[keep], enu_quaternion_from_ned_frd(q_ned_frd)[keep])


def _dataflash_seconds(msg: dict) -> float:
    return msg['TimeUS'] * 1e-6 if 'TimeUS' in msg else msg['TimeMS'] * 1e-3


def _gps_boot_seconds(msg: dict) -> float:
    # GPS.TimeMS of older logs is the GPS time of week; their boot time is T (ms)
    return msg['TimeUS'] * 1e-6 if 'TimeUS' in msg else msg['T'] * 1e-3


# ------------------------------------------------------------------------------------ ROS 1 bag


def load_husky_bag(path: str | Path, name: str = '') -> LoadedLog:
    """The robot_localization test bag (Husky): ``/imu/data`` rotated into base_link FLU, ``/fix``."""
    from flight_state_estimator import bagio
    from flight_state_estimator.params import build_settings, validate

    values = validate([('husky', {'topics.imu': '/imu/data', 'sources.names': [GNSS_SOURCE],
                                  f'sources.{GNSS_SOURCE}.type': 'navsatfix',
                                  f'sources.{GNSS_SOURCE}.topic': '/fix',
                                  f'sources.{GNSS_SOURCE}.sigma': [1.0, 1.0, 2.0]})])
    settings = build_settings(values)
    record = bagio.read_flight(path, settings.topics, need_pose=False, need_air_data=False,
                               sources=settings.estimator.sources)
    imu = record.imu
    body = ImuSeries(imu.t, imu.angular_velocity @ HUSKY_BODY_FROM_IMU.T,
                     imu.linear_acceleration @ HUSKY_BODY_FROM_IMU.T)
    fix = record.source_named(GNSS_SOURCE)
    d = fix.data
    accuracy = np.sqrt(np.stack([d['position_covariance'][:, i, i] for i in range(3)], axis=1))
    return _loaded(name or Path(path).stem, body, fix.t, d['latitude'], d['longitude'], d['altitude'],
                   accuracy, None, str(path))
