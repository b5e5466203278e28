"""ROS messages -> arrays: one decoder per input type into ``Decoded`` (int64 ns header stamps + message
field path -> float64 array), then into the series of ``core.records`` (float seconds).

Each topic has exactly one per-message decoder here, so the bulk numpy CDR codec (``bulk``) can replace
it topic by topic with the same arrays. Quaternions are (x, y, z, w); frames and units are REP-103
(body FLU, world ENU, m, s, rad), exactly as in ``core.records``: nothing is converted between axis
conventions in this package."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Sequence
from typing import Any, NamedTuple

import numpy as np

from flight_state_estimator.core.records import (
    AirDataSeries,
    ImuSeries,
    OdometrySeries,
    ParameterRow,
    PoseSeries,
    SourceSeries,
)

from ..params.names import PARAMETERS_STATUS, SUMMARY_STATUS
from .stamps import header_stamp_ns, ns_to_seconds

__all__ = [
    'Decoded', 'air_data_series', 'decode_fluid_pressure', 'decode_imu', 'decode_magnetic_field',
    'decode_navsatfix', 'decode_odometry', 'decode_parameters', 'decode_point', 'decode_pose',
    'decode_pose_with_covariance', 'decode_range', 'decode_triple', 'decode_twist', 'decode_twist_covariance',
    'decode_vector3', 'imu_series', 'odometry_series', 'pose_series', 'source_series',
]


class Decoded(NamedTuple):
    """One topic as arrays: (N,) int64 header stamps and message field path -> (N, k) float64;
    frame_id: the header frame of the first message ('' for none)."""

    stamps_ns: np.ndarray
    fields: dict[str, np.ndarray]
    frame_id: str = ''


def _arrays(stamps: list[int], rows: Sequence[tuple[float, ...]],
            width: int) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(stamps, dtype=np.int64), np.asarray(rows, dtype=np.float64).reshape(len(rows), width)


def decode_imu(msgs: Iterable[Any]) -> Decoded:
    """sensor_msgs/Imu messages -> fields angular_velocity, linear_acceleration (and orientation).

    Orientation is kept only when every message gives one: REP-145 marks "no orientation" with
    orientation_covariance[0] == -1, and an all-zero quaternion everywhere is taken to mean the same.
    """
    stamps: list[int] = []
    rows: list[tuple[float, ...]] = []
    for m in msgs:
        o, w, a = m.orientation, m.angular_velocity, m.linear_acceleration
        stamps.append(header_stamp_ns(m.header))
        rows.append((o.x, o.y, o.z, o.w, float(m.orientation_covariance[0]), w.x, w.y, w.z, a.x, a.y, a.z))
    t, v = _arrays(stamps, rows, 11)
    fields = {'angular_velocity': v[:, 5:8], 'linear_acceleration': v[:, 8:11]}
    quaternion = v[:, 0:4]
    if len(t) and not np.any(v[:, 4] == -1.0) and np.any(quaternion != 0.0):
        fields['orientation'] = quaternion
    return Decoded(t, fields)


def decode_pose(msgs: Iterable[Any]) -> Decoded:
    """geometry_msgs/PoseStamped messages -> fields pose.position, pose.orientation."""
    stamps: list[int] = []
    rows: list[tuple[float, ...]] = []
    for m in msgs:
        p, o = m.pose.position, m.pose.orientation
        stamps.append(header_stamp_ns(m.header))
        rows.append((p.x, p.y, p.z, o.x, o.y, o.z, o.w))
    t, v = _arrays(stamps, rows, 7)
    return Decoded(t, {'pose.position': v[:, 0:3], 'pose.orientation': v[:, 3:7]})


def decode_vector3(msgs: Iterable[Any]) -> Decoded:
    """geometry_msgs/Vector3Stamped messages -> field vector."""
    stamps: list[int] = []
    rows: list[tuple[float, ...]] = []
    for m in msgs:
        v = m.vector
        stamps.append(header_stamp_ns(m.header))
        rows.append((v.x, v.y, v.z))
    t, v = _arrays(stamps, rows, 3)
    return Decoded(t, {'vector': v})


def _first_frame(msgs: list[Any]) -> str:
    return str(msgs[0].header.frame_id) if msgs else ''


def decode_pose_with_covariance(msgs: Iterable[Any]) -> Decoded:
    """PoseWithCovarianceStamped -> pose.position, pose.orientation, position_covariance (N, 3, 3) m^2."""
    msgs = list(msgs)
    stamps, rows, cov = [], [], []
    for m in msgs:
        p, o = m.pose.pose.position, m.pose.pose.orientation
        stamps.append(header_stamp_ns(m.header))
        rows.append((p.x, p.y, p.z, o.x, o.y, o.z, o.w))
        cov.append(np.asarray(m.pose.covariance, dtype=np.float64).reshape(6, 6)[:3, :3])
    t, v = _arrays(stamps, rows, 7)
    covariance = np.asarray(cov, dtype=np.float64).reshape(len(t), 3, 3)
    return Decoded(t, {'pose.position': v[:, 0:3], 'pose.orientation': v[:, 3:7],
                       'pose.covariance': covariance}, _first_frame(msgs))


def decode_point(msgs: Iterable[Any]) -> Decoded:
    """PointStamped -> field point (N, 3)."""
    msgs = list(msgs)
    stamps = [header_stamp_ns(m.header) for m in msgs]
    t, v = _arrays(stamps, [(m.point.x, m.point.y, m.point.z) for m in msgs], 3)
    return Decoded(t, {'point': v}, _first_frame(msgs))


def decode_triple(msgs: Iterable[Any]) -> Decoded:
    """Vector3Stamped or PointStamped -> field vector (N, 3) (a radar's range, azimuth, elevation)."""
    msgs = list(msgs)
    stamps = [header_stamp_ns(m.header) for m in msgs]
    xyz = [(m.vector if hasattr(m, 'vector') else m.point) for m in msgs]
    t, v = _arrays(stamps, [(a.x, a.y, a.z) for a in xyz], 3)
    return Decoded(t, {'vector': v}, _first_frame(msgs))


def decode_navsatfix(msgs: Iterable[Any]) -> Decoded:
    """NavSatFix -> latitude, longitude (deg), altitude (m), status.status, position_covariance (N, 3, 3)
    m^2 ENU, position_covariance_type."""
    msgs = list(msgs)
    stamps, rows, cov = [], [], []
    for m in msgs:
        stamps.append(header_stamp_ns(m.header))
        rows.append((m.latitude, m.longitude, m.altitude, m.status.status, m.position_covariance_type))
        cov.append(np.asarray(m.position_covariance, dtype=np.float64).reshape(3, 3))
    t, v = _arrays(stamps, rows, 5)
    return Decoded(t, {'latitude': v[:, 0], 'longitude': v[:, 1], 'altitude': v[:, 2],
                       'status.status': v[:, 3],
                       'position_covariance': np.asarray(cov, dtype=np.float64).reshape(len(t), 3, 3),
                       'position_covariance_type': v[:, 4]}, _first_frame(msgs))


def decode_twist_covariance(msgs: Iterable[Any]) -> Decoded:
    """TwistWithCovarianceStamped -> twist.twist.linear, twist.twist.angular (N, 3), twist.covariance
    (N, 6, 6)."""
    msgs = list(msgs)
    stamps = [header_stamp_ns(m.header) for m in msgs]
    rows = [(m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z, m.twist.twist.angular.x,
             m.twist.twist.angular.y, m.twist.twist.angular.z) for m in msgs]
    t, v = _arrays(stamps, rows, 6)
    cov = np.asarray([np.asarray(m.twist.covariance, dtype=np.float64) for m in msgs]).reshape(len(t), 6, 6)
    return Decoded(t, {'twist.twist.linear': v[:, :3], 'twist.twist.angular': v[:, 3:],
                       'twist.covariance': cov}, _first_frame(msgs))


def decode_fluid_pressure(msgs: Iterable[Any]) -> Decoded:
    """FluidPressure -> fluid_pressure (Pa), variance (Pa^2; 0 = unknown)."""
    msgs = list(msgs)
    stamps = [header_stamp_ns(m.header) for m in msgs]
    t, v = _arrays(stamps, [(m.fluid_pressure, m.variance) for m in msgs], 2)
    return Decoded(t, {'fluid_pressure': v[:, 0], 'variance': v[:, 1]}, _first_frame(msgs))


def decode_range(msgs: Iterable[Any]) -> Decoded:
    """Range -> range, min_range, max_range (m)."""
    msgs = list(msgs)
    stamps = [header_stamp_ns(m.header) for m in msgs]
    t, v = _arrays(stamps, [(m.range, m.min_range, m.max_range) for m in msgs], 3)
    return Decoded(t, {'range': v[:, 0], 'min_range': v[:, 1], 'max_range': v[:, 2]}, _first_frame(msgs))


def decode_twist(msgs: Iterable[Any]) -> Decoded:
    """TwistWithCovarianceStamped or TwistStamped -> twist.linear (N, 3) m/s and velocity_covariance
    (N, 3, 3) m^2/s^2 (the linear block; zero for TwistStamped: unknown)."""
    msgs = list(msgs)
    stamps, rows, cov = [], [], []
    for m in msgs:
        stamps.append(header_stamp_ns(m.header))
        covariance = hasattr(m.twist, 'covariance')
        linear = m.twist.twist.linear if covariance else m.twist.linear
        rows.append((linear.x, linear.y, linear.z))
        cov.append(np.asarray(m.twist.covariance, dtype=np.float64).reshape(6, 6)[:3, :3] if covariance
                   else np.zeros((3, 3)))
    t, v = _arrays(stamps, rows, 3)
    return Decoded(t, {'twist.linear': v, 'velocity_covariance': np.asarray(cov, dtype=np.float64).reshape(
        len(t), 3, 3)}, _first_frame(msgs))


def decode_magnetic_field(msgs: Iterable[Any]) -> Decoded:
    """MagneticField -> magnetic_field (N, 3) T and magnetic_field_covariance (N, 3, 3) T^2 (0 = unknown)."""
    msgs = list(msgs)
    stamps = [header_stamp_ns(m.header) for m in msgs]
    field = [(m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z) for m in msgs]
    t, v = _arrays(stamps, field, 3)
    cov = np.asarray([np.asarray(m.magnetic_field_covariance, dtype=np.float64) for m in msgs],
                     dtype=np.float64).reshape(len(t), 3, 3)
    return Decoded(t, {'magnetic_field': v, 'magnetic_field_covariance': cov}, _first_frame(msgs))


def decode_odometry(msgs: Iterable[Any]) -> Decoded:
    """nav_msgs/Odometry -> fields pose.pose.position/orientation, twist.twist.linear/angular, covariances."""
    stamps: list[int] = []
    rows: list[tuple[float, ...]] = []
    covariances: list[np.ndarray] = []
    for m in msgs:
        p, o = m.pose.pose.position, m.pose.pose.orientation
        v, w = m.twist.twist.linear, m.twist.twist.angular
        stamps.append(header_stamp_ns(m.header))
        rows.append((p.x, p.y, p.z, o.x, o.y, o.z, o.w, v.x, v.y, v.z, w.x, w.y, w.z))
        covariances.append(np.asarray(m.pose.covariance, dtype=np.float64))
        covariances.append(np.asarray(m.twist.covariance, dtype=np.float64))
    t, v = _arrays(stamps, rows, 13)
    cov = np.asarray(covariances, dtype=np.float64).reshape(len(t), 2, 6, 6)
    return Decoded(
        t,
        {
            'pose.pose.position': v[:, 0:3],
            'pose.pose.orientation': v[:, 3:7],
            'twist.twist.linear': v[:, 7:10],
            'twist.twist.angular': v[:, 10:13],
            'pose.covariance': cov[:, 0],
            'twist.covariance': cov[:, 1],
        },
    )


def imu_series(decoded: Decoded) -> ImuSeries:
    """Decoded Imu -> ImuSeries (float seconds)."""
    f = decoded.fields
    return ImuSeries(
        t=ns_to_seconds(decoded.stamps_ns),
        angular_velocity=np.ascontiguousarray(f['angular_velocity']),
        linear_acceleration=np.ascontiguousarray(f['linear_acceleration']),
        orientation=np.ascontiguousarray(f['orientation']) if 'orientation' in f else None,
    )


def pose_series(decoded: Decoded) -> PoseSeries:
    """Decoded PoseStamped -> PoseSeries (float seconds)."""
    f = decoded.fields
    return PoseSeries(
        t=ns_to_seconds(decoded.stamps_ns),
        position=np.ascontiguousarray(f['pose.position']),
        orientation=np.ascontiguousarray(f['pose.orientation']),
    )


def air_data_series(decoded: Decoded) -> AirDataSeries:
    """Decoded Vector3Stamped -> AirDataSeries (float seconds)."""
    return AirDataSeries(
        t=ns_to_seconds(decoded.stamps_ns), velocity=np.ascontiguousarray(decoded.fields['vector'])
    )


def source_series(name: str, kind: str, topic: str, decoded: Decoded) -> SourceSeries:
    """Decoded messages of one additional source -> SourceSeries (``core.records``; ROS frames)."""
    f = decoded.fields
    if kind in ('pose', 'pose_covariance'):
        data = {'position': f['pose.position'], 'orientation': f['pose.orientation']}
        if kind == 'pose_covariance':
            data['position_covariance'] = f['pose.covariance']
    elif kind == 'point':
        data = {'position': f['point']}
    elif kind == 'navsatfix':
        data = {'latitude': f['latitude'], 'longitude': f['longitude'], 'altitude': f['altitude'],
                'position_covariance': f['position_covariance'],
                'covariance_known': (f['position_covariance_type'] > 0).astype(np.float64)}
    elif kind == 'radar':
        v = f['vector']
        data = {'range': v[:, 0], 'azimuth': v[:, 1], 'elevation': v[:, 2]}
    elif kind == 'baro':
        data = {'fluid_pressure': f['fluid_pressure']}
    elif kind == 'altitude':
        data = {'range': f['range']}
    elif kind == 'imu_orientation':
        data = {'orientation': f['orientation']}
    elif kind == 'gnss_velocity':
        data = {'velocity': f['twist.linear'], 'velocity_covariance': f['velocity_covariance']}
    elif kind == 'magnetometer':
        data = {'magnetic_field': f['magnetic_field'],
                'magnetic_field_covariance': f['magnetic_field_covariance']}
    else:  # pragma: no cover - kinds come from the validated config
        raise ValueError(kind)
    return SourceSeries(name=name, kind=kind, topic=topic, t=ns_to_seconds(decoded.stamps_ns),
                        data={k: np.ascontiguousarray(v, dtype=np.float64) for k, v in data.items()},
                        frame_id=decoded.frame_id)


def odometry_series(decoded: Decoded) -> OdometrySeries:
    """Decoded Odometry -> OdometrySeries (float seconds)."""
    f = decoded.fields
    return OdometrySeries(
        t=ns_to_seconds(decoded.stamps_ns),
        position=np.ascontiguousarray(f['pose.pose.position']),
        orientation=np.ascontiguousarray(f['pose.pose.orientation']),
        velocity=np.ascontiguousarray(f['twist.twist.linear']),
        angular_velocity=np.ascontiguousarray(f['twist.twist.angular']),
        pose_covariance=np.ascontiguousarray(f['pose.covariance']),
        twist_covariance=np.ascontiguousarray(f['twist.covariance']),
    )


def _parse_bool(text: str) -> bool:
    return text.strip().lower() in ('true', '1', 'yes')


def _parse_optional_float(text: str) -> float | None:
    return None if text == '' else float(text)

_ROW_SUFFIXES: dict[str, tuple[str, Callable[[str], Any]]] = {
    'std_error': ('std_error', float),
    'unit': ('unit', str),
    'free': ('free', _parse_bool),
    'std_error_cramer_rao': ('std_error_cramer_rao', float),
    'std_error_coloured': ('std_error_coloured', float),
    'true_value': ('true_value', _parse_optional_float),
}


def decode_parameters(msg: Any) -> tuple[list[ParameterRow], dict]:
    """A /fse/parameters DiagnosticArray -> (parameter rows in written order, summary dict).

    Keys of the ``fse/parameters`` status: ``<name>`` (value) followed by ``<name>.<suffix>``; values of
    the ``fse/summary`` status are JSON. Unknown suffixes are ignored; missing ones keep their defaults.
    """
    rows: list[ParameterRow] = []
    summary: dict = {}
    for status in msg.status:
        if status.name == PARAMETERS_STATUS:
            current: dict | None = None
            for kv in status.values:
                name, _, suffix = kv.key.rpartition('.')
                if current is not None and name == current['name'] and suffix in _ROW_SUFFIXES:
                    attr, parse = _ROW_SUFFIXES[suffix]
                    current[attr] = parse(kv.value)
                    continue
                current = {'name': kv.key, 'value': float(kv.value), 'std_error': 0.0, 'unit': ''}
                rows.append(current)  # type: ignore[arg-type]  # converted below
        elif status.name == SUMMARY_STATUS:
            summary.update({kv.key: json.loads(kv.value) for kv in status.values})
    return [ParameterRow(**row) for row in rows], summary  # type: ignore[arg-type]
