"""ROS messages <-> the plain arrays of ``core.records``: the ROS side of the boundary.

Reading goes message objects -> ``Decoded`` (integer ns stamps + named field arrays) -> ``check_series``
(the input rules: finite values, strictly increasing stamps) -> a records series. Writing goes records
series -> serialized CDR payloads, one iterator per topic. Each topic has exactly one decoder and one
encoder here, so a bulk numpy CDR codec can replace the per-message one topic by topic.

Conventions: stamps are integer nanoseconds here and in bags, float seconds in records (the core);
quaternions are (x, y, z, w); frames and units are REP-103 (body FLU, world ENU, m, s, rad), exactly as
in ``core.records``. Nothing is converted between axis conventions in this package.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from rosbags.typesys import Stores, get_typestore

from flight_state_estimator.core.records import (
    AirDataSeries,
    BiasEstimate,
    GeodeticSeries,
    ImuSeries,
    OdometrySeries,
    ParameterRow,
    PoseSeries,
    SourceSeries,
)
from flight_state_estimator.errors import InputError
from flight_state_estimator.params.names import PARAMETERS_STATUS, SUMMARY_STATUS, FrameNames

__all__ = [
    'DIAGNOSTIC_ARRAY',
    'FLUID_PRESSURE',
    'IMU',
    'MAGNETIC_FIELD',
    'NAV_SAT_FIX',
    'NAV_PATH',
    'ODOMETRY',
    'POINT_STAMPED',
    'POSE_WITH_COVARIANCE_STAMPED',
    'RANGE',
    'POSE_STAMPED',
    'TF_MESSAGE',
    'TWIST_STAMPED',
    'TWIST_WITH_COVARIANCE_STAMPED',
    'TYPESTORE',
    'VECTOR3_STAMPED',
    'Decoded',
    'cdr_header_stamps_ns',
    'check_series',
    'format_stamp',
    'header_stamp_ns',
    'imu_sample_from_cdr',
    'pose_sample_from_cdr',
    'vector3_sample_from_cdr',
    'ns_to_seconds',
    'seconds_to_ns',
]

#: The ROS 2 Jazzy message definitions; used to write, and to read bags that carry no definitions.
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

IMU = 'sensor_msgs/msg/Imu'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
VECTOR3_STAMPED = 'geometry_msgs/msg/Vector3Stamped'
POSE_WITH_COVARIANCE_STAMPED = 'geometry_msgs/msg/PoseWithCovarianceStamped'
POINT_STAMPED = 'geometry_msgs/msg/PointStamped'
NAV_SAT_FIX = 'sensor_msgs/msg/NavSatFix'
FLUID_PRESSURE = 'sensor_msgs/msg/FluidPressure'
RANGE = 'sensor_msgs/msg/Range'
TWIST_WITH_COVARIANCE_STAMPED = 'geometry_msgs/msg/TwistWithCovarianceStamped'
TWIST_STAMPED = 'geometry_msgs/msg/TwistStamped'
MAGNETIC_FIELD = 'sensor_msgs/msg/MagneticField'
ODOMETRY = 'nav_msgs/msg/Odometry'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
TF_MESSAGE = 'tf2_msgs/msg/TFMessage'
NAV_PATH = 'nav_msgs/msg/Path'

_NS = 1_000_000_000
_INT32_MAX = 2**31 - 1


# ---------------------------------------------------------------------------------------------- time


def seconds_to_ns(t: np.ndarray | float, *, name: str = 't') -> np.ndarray:
    """Float seconds -> int64 nanoseconds, rounded to the nearest ns (never truncated).

    Same as ``round(t * 1e9)`` wherever ``t * 1e9`` is exact in float64 (t < ~100 days); for epoch-sized
    stamps it splits off whole seconds first, so the result is within 0.5 ns (+1e-7 ns) of the exact
    value of ``t`` where ``round(t * 1e9)`` can be off by 100 ns. Raises InputError (naming ``name``)
    for non-finite or negative stamps or ones past 2038 (int32 sec).
    """
    t = np.asarray(t, dtype=np.float64)
    bad = ~np.isfinite(t) | (t < 0) | (t > _INT32_MAX)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        label = name + (str(list(index)) if index else '')
        value = float(t[index])
        if not np.isfinite(value):
            raise InputError(f'{label} is {value}: stamps must be finite')
        raise InputError(
            f'{label} = {value!r} s is outside 0 .. {_INT32_MAX} s: ROS stamps and bag record times are '
            'unsigned seconds since the epoch; shift the time axis'
        )
    sec = np.floor(t)
    return sec.astype(np.int64) * _NS + np.rint((t - sec) * 1e9).astype(np.int64)


def ns_to_seconds(ns: np.ndarray | int) -> np.ndarray:
    """Integer nanoseconds -> float seconds: sec + nanosec / 1e9 (the nearest float when sec == 0)."""
    ns = np.asarray(ns, dtype=np.int64)
    return (ns // _NS).astype(np.float64) + (ns % _NS) / 1e9


def format_stamp(ns: int) -> str:
    """A stamp as exact decimal seconds for messages: ``12.000000001 s``."""
    ns = int(ns)
    return f'{ns // _NS}.{ns % _NS:09d} s'


def cdr_header_stamps_ns(raws: Sequence[bytes | memoryview]) -> np.ndarray:
    """Header stamps (int64 ns) straight from CDR payloads of messages whose first field is a Header.

    The stamp is int32 sec + uint32 nanosec right after the 4-byte encapsulation header, in the byte
    order that header names. About 10x faster than deserializing; used by ``describe_bag``.
    """
    out = np.empty(len(raws), dtype=np.int64)
    little, big = struct.Struct('<iI'), struct.Struct('>iI')
    for i, raw in enumerate(raws):
        sec, nanosec = (little if raw[1] else big).unpack_from(raw, 4)
        out[i] = sec * _NS + nanosec
    return out


def cdr_header_frame_id(raw: bytes | memoryview) -> str:
    """The header frame_id of one CDR payload whose first field is a Header ('' when it does not fit)."""
    if len(raw) < 16:
        return ''
    (size,) = struct.unpack_from('<I' if raw[1] else '>I', raw, 12)
    if not 0 < size <= len(raw) - 16:
        return ''
    return bytes(raw[16:16 + size - 1]).decode('utf-8', 'replace')


# ------------------------------------------------------------------- one live message, straight from CDR
#
# The live node receives serialized messages (rclpy raw subscriptions) and takes only what it buffers:
# the header stamp and the leading float64 fields. Layout after the 4-byte encapsulation header (byte 1
# = 1: little endian): int32 sec, uint32 nanosec, uint32 frame_id length + bytes (incl. NUL), padding to
# 8 (counted from byte 4), then the float64 fields in definition order. About 10x faster than building
# rclpy message objects, which is what bounds a Python subscriber's rate.

_STAMP_AND_LENGTH = {True: struct.Struct('<iII'), False: struct.Struct('>iII')}
_IMU_DOUBLES = 28  # orientation 4, covariance 9, angular_velocity 3, covariance 9, linear_acceleration 3
_FLOATS = {(little, n): struct.Struct(f'{"<" if little else ">"}{n}d')
           for little in (True, False) for n in (_IMU_DOUBLES, 7, 3)}


def _header_doubles(raw: bytes | memoryview, count: int) -> tuple[int, tuple[float, ...]]:
    """(header stamp ns, the first ``count`` float64 after the Header) of one CDR payload.

    Raises struct.error for a payload too short for the layout.
    """
    little = bool(raw[1])
    sec, nanosec, length = _STAMP_AND_LENGTH[little].unpack_from(raw, 4)
    offset = (12 + length + 7) & ~7
    return sec * _NS + nanosec, _FLOATS[little, count].unpack_from(raw, 4 + offset)


def imu_sample_from_cdr(raw: bytes | memoryview) -> tuple[int, tuple[float, ...]]:
    """sensor_msgs/Imu CDR -> (stamp ns, (wx, wy, wz, ax, ay, az)): rad/s and m/s^2, body FLU."""
    ns, d = _header_doubles(raw, _IMU_DOUBLES)
    return ns, d[13:16] + d[25:28]


def pose_sample_from_cdr(raw: bytes | memoryview) -> tuple[int, tuple[float, ...]]:
    """geometry_msgs/PoseStamped CDR -> (stamp ns, (x, y, z, qx, qy, qz, qw))."""
    return _header_doubles(raw, 7)


def vector3_sample_from_cdr(raw: bytes | memoryview) -> tuple[int, tuple[float, ...]]:
    """geometry_msgs/Vector3Stamped CDR -> (stamp ns, (x, y, z))."""
    return _header_doubles(raw, 3)


# ------------------------------------------------------------------------------------------- checks


def check_series(
    topic: str, stamps_ns: np.ndarray, fields: Mapping[str, np.ndarray], *, source: str = ''
) -> None:
    """Apply the input rules to one decoded topic; raise a one-line InputError at the first violation.

    stamps_ns: (N,) int header stamps. fields: message field path -> (N, ...) float array of every
    value that is used. Rules: all values finite; stamps strictly increasing (no step back, no
    duplicate). The message names source, topic, stamp, index and field, and says what to do.
    """
    where = f'{source}: ' if source else ''
    stamps_ns = np.asarray(stamps_ns)
    for name, values in fields.items():
        values = np.asarray(values, dtype=np.float64)
        bad = ~np.isfinite(values)
        if bad.any():
            index = np.argwhere(bad)[0]
            i = int(index[0])
            component = _component_name(values.shape, index[1:])
            raise InputError(
                f'{where}topic {topic}: {name}{component} is {values[tuple(index)]} at stamp '
                f'{format_stamp(stamps_ns[i])} (index {i}); every used field must be finite: '
                'repair or drop those samples (or cut the bag) and re-run'
            )
    if stamps_ns.size < 2:
        return
    steps = np.diff(stamps_ns)
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0)) + 1
        if steps[i - 1] == 0:
            raise InputError(
                f'{where}topic {topic}: duplicate header stamp {format_stamp(stamps_ns[i])} at index {i} '
                f'(same as index {i - 1}); stamps must be unique: drop the duplicated samples'
            )
        raise InputError(
            f'{where}topic {topic}: header stamp {format_stamp(stamps_ns[i])} at index {i} goes back '
            f'from {format_stamp(stamps_ns[i - 1])}; stamps must increase: sort the topic by header stamp '
            'or fix the recorder clock'
        )


def _component_name(shape: tuple[int, ...], index: np.ndarray) -> str:
    """'.x' for vectors and quaternions, '[i, j]' for anything else."""
    if len(shape) == 2 and shape[1] in (3, 4):
        return '.' + 'xyzw'[int(index[0])]
    return ''.join(f'[{int(i)}]' for i in index)


# -------------------------------------------------------------------------------------------- read


class Decoded(NamedTuple):
    """One topic as arrays: (N,) int64 header stamps and message field path -> (N, k) float64;
    frame_id: the header frame of the first message ('' for none)."""

    stamps_ns: np.ndarray
    fields: dict[str, np.ndarray]
    frame_id: str = ''


def header_stamp_ns(header: Any) -> int:
    """std_msgs/Header -> int ns."""
    return header.stamp.sec * _NS + header.stamp.nanosec


def _arrays(stamps: list[int], rows: list[tuple[float, ...]], width: int) -> tuple[np.ndarray, np.ndarray]:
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


def _select_rows(decoded: Decoded, keep: np.ndarray) -> Decoded:
    return Decoded(decoded.stamps_ns[keep], {k: v[keep] for k, v in decoded.fields.items()}, decoded.frame_id)


def usable_samples(kind: str, decoded: Decoded) -> tuple[Decoded, int, str]:
    """Drop the samples a source's message marks as invalid: (kept, how many dropped, why).

    NavSatFix with status < 0 (STATUS_NO_FIX); Range outside [min_range, max_range] or non-finite
    (REP-117: -Inf / +Inf for too close / too far). Everything else is kept (and checked later).
    """
    f = decoded.fields
    if kind == 'navsatfix':
        keep, why = f['status.status'] >= 0, 'without a fix (status < 0)'
    elif kind == 'altitude':
        r = f['range']
        with np.errstate(invalid='ignore'):
            keep = np.isfinite(r) & (r >= f['min_range']) & (r <= f['max_range'])
        why = 'out of range (outside [min_range, max_range] or not finite)'
    else:
        return decoded, 0, ''
    dropped = int(np.count_nonzero(~keep))
    return (_select_rows(decoded, keep) if dropped else decoded), dropped, why


def source_fields(kind: str, decoded: Decoded) -> dict[str, np.ndarray]:
    """The fields of a source kind that must be finite (``check_series``), by message field path."""
    f = decoded.fields
    return {
        'pose': {'pose.position': f.get('pose.position')},
        'pose_covariance': {'pose.pose.position': f.get('pose.position'),
                            'pose.covariance': f.get('pose.covariance')},
        'point': {'point': f.get('point')},
        'navsatfix': {'latitude': f.get('latitude'), 'longitude': f.get('longitude'),
                      'altitude': f.get('altitude')},
        'radar': {'vector': f.get('vector')},
        'baro': {'fluid_pressure': f.get('fluid_pressure')},
        'altitude': {'range': f.get('range')},
        'imu_orientation': {'orientation': f.get('orientation')},
        'gnss_velocity': {'twist.linear': f.get('twist.linear')},
        'magnetometer': {'magnetic_field': f.get('magnetic_field')},
    }[kind]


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


_ROW_SUFFIXES = {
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


# ------------------------------------------------------------------------------------------- write
#
# Encoders yield (stamp ns, CDR payload) in stamp order. Arrays go through .tolist() once: building
# message objects from Python floats is much faster than from numpy scalars.

_T = TYPESTORE.types
_Time = _T['builtin_interfaces/msg/Time']
_Header = _T['std_msgs/msg/Header']
_Vector3 = _T['geometry_msgs/msg/Vector3']
_Point = _T['geometry_msgs/msg/Point']
_Quaternion = _T['geometry_msgs/msg/Quaternion']
_Pose = _T['geometry_msgs/msg/Pose']
_Twist = _T['geometry_msgs/msg/Twist']
_Transform = _T['geometry_msgs/msg/Transform']
_KeyValue = _T['diagnostic_msgs/msg/KeyValue']
_DiagnosticStatus = _T['diagnostic_msgs/msg/DiagnosticStatus']
_ZERO9 = np.zeros(9)
_NO_ORIENTATION = np.array([-1.0] + [0.0] * 8)


def _header(ns: int, frame_id: str) -> Any:
    return _Header(stamp=_Time(sec=ns // _NS, nanosec=ns % _NS), frame_id=frame_id)


def _serialize(msg: Any, msgtype: str) -> memoryview:
    return TYPESTORE.serialize_cdr(msg, msgtype)


def encode_imu(imu: ImuSeries, frame_id: str) -> Iterator[tuple[int, memoryview]]:
    """ImuSeries -> sensor_msgs/Imu; without orientation: zero quaternion, orientation_covariance[0] = -1."""
    Imu = _T[IMU]
    stamps = seconds_to_ns(imu.t, name='imu.t').tolist()
    omega, accel = imu.angular_velocity.tolist(), imu.linear_acceleration.tolist()
    if imu.orientation is not None:
        quats, qcov = imu.orientation.tolist(), _ZERO9
    else:
        quats, qcov = [(0.0, 0.0, 0.0, 0.0)] * len(stamps), _NO_ORIENTATION
    for ns, q, w, a in zip(stamps, quats, omega, accel, strict=True):
        msg = Imu(
            header=_header(ns, frame_id),
            orientation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            orientation_covariance=qcov,
            angular_velocity=_Vector3(x=w[0], y=w[1], z=w[2]),
            angular_velocity_covariance=_ZERO9,
            linear_acceleration=_Vector3(x=a[0], y=a[1], z=a[2]),
            linear_acceleration_covariance=_ZERO9,
        )
        yield ns, _serialize(msg, IMU)


def encode_pose(pose: PoseSeries, frame_id: str) -> Iterator[tuple[int, memoryview]]:
    """PoseSeries -> geometry_msgs/PoseStamped in frame_id (map)."""
    PoseStamped = _T[POSE_STAMPED]
    stamps = seconds_to_ns(pose.t, name='pose.t').tolist()
    for ns, p, q in zip(stamps, pose.position.tolist(), pose.orientation.tolist(), strict=True):
        msg = PoseStamped(
            header=_header(ns, frame_id),
            pose=_Pose(
                position=_Point(x=p[0], y=p[1], z=p[2]),
                orientation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
        )
        yield ns, _serialize(msg, POSE_STAMPED)


def encode_vector3(
    t: np.ndarray, vectors: np.ndarray, frame_id: str, *, name: str = 't'
) -> Iterator[tuple[int, memoryview]]:
    """(N,) s and (N, 3) -> geometry_msgs/Vector3Stamped in frame_id."""
    Vector3Stamped = _T[VECTOR3_STAMPED]
    stamps = seconds_to_ns(t, name=name).tolist()
    for ns, v in zip(stamps, np.asarray(vectors, dtype=np.float64).reshape(-1, 3).tolist(), strict=True):
        yield (
            ns,
            _serialize(
                Vector3Stamped(header=_header(ns, frame_id), vector=_Vector3(x=v[0], y=v[1], z=v[2])),
                VECTOR3_STAMPED,
            ),
        )


def encode_odometry(odom: OdometrySeries, frames: FrameNames, *,
                    name: str = 'odometry.t') -> Iterator[tuple[int, memoryview]]:
    """OdometrySeries -> nav_msgs/Odometry (frame map, child base_link; covariances row-major 36);
    ``name``: of the stamps, in the message of a stamp out of range."""
    Odometry = _T[ODOMETRY]
    PoseWithCovariance = _T['geometry_msgs/msg/PoseWithCovariance']
    TwistWithCovariance = _T['geometry_msgs/msg/TwistWithCovariance']
    stamps = seconds_to_ns(odom.t, name=name).tolist()
    pose_cov = np.ascontiguousarray(odom.pose_covariance, dtype=np.float64).reshape(-1, 36)
    twist_cov = np.ascontiguousarray(odom.twist_covariance, dtype=np.float64).reshape(-1, 36)
    rows = zip(
        stamps,
        odom.position.tolist(),
        odom.orientation.tolist(),
        odom.velocity.tolist(),
        odom.angular_velocity.tolist(),
        pose_cov,
        twist_cov,
        strict=True,
    )
    for ns, p, q, v, w, pc, tc in rows:
        msg = Odometry(
            header=_header(ns, frames.map),
            child_frame_id=frames.base_link,
            pose=PoseWithCovariance(
                pose=_Pose(
                    position=_Point(x=p[0], y=p[1], z=p[2]),
                    orientation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
                covariance=pc,
            ),
            twist=TwistWithCovariance(
                twist=_Twist(
                    linear=_Vector3(x=v[0], y=v[1], z=v[2]), angular=_Vector3(x=w[0], y=w[1], z=w[2])
                ),
                covariance=tc,
            ),
        )
        yield ns, _serialize(msg, ODOMETRY)


def encode_tf(odom: OdometrySeries, frames: FrameNames) -> Iterator[tuple[int, memoryview]]:
    """OdometrySeries -> tf2_msgs/TFMessage, one ``frames.tf_frames`` TransformStamped per sample."""
    TFMessage = _T[TF_MESSAGE]
    TransformStamped = _T['geometry_msgs/msg/TransformStamped']
    parent, child = frames.tf_frames
    stamps = seconds_to_ns(odom.t, name='odometry.t').tolist()
    for ns, p, q in zip(stamps, odom.position.tolist(), odom.orientation.tolist(), strict=True):
        transform = TransformStamped(
            header=_header(ns, parent),
            child_frame_id=child,
            transform=_Transform(
                translation=_Vector3(x=p[0], y=p[1], z=p[2]),
                rotation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
        )
        yield ns, _serialize(TFMessage(transforms=[transform]), TF_MESSAGE)


def encode_twist_covariance(t: np.ndarray, linear: np.ndarray, covariance: np.ndarray, frame_id: str, *,
                            name: str = 't') -> Iterator[tuple[int, memoryview]]:
    """(N,) s, (N, 3) linear velocity and its (N, 3, 3) covariance -> TwistWithCovarianceStamped.

    angular = 0; the covariance is row-major 6x6 over (linear x, y, z, angular x, y, z) with the
    linear block given and the rest 0 (the angular part carries nothing)."""
    Stamped = _T[TWIST_WITH_COVARIANCE_STAMPED]
    TwistWithCovariance = _T['geometry_msgs/msg/TwistWithCovariance']
    stamps = seconds_to_ns(t, name=name).tolist()
    full = np.zeros((len(stamps), 6, 6))
    full[:, :3, :3] = np.asarray(covariance, dtype=np.float64).reshape(-1, 3, 3)
    for ns, v, c in zip(stamps, np.asarray(linear, dtype=np.float64).reshape(-1, 3).tolist(),
                        full.reshape(-1, 36), strict=True):
        twist = _Twist(linear=_Vector3(x=v[0], y=v[1], z=v[2]), angular=_Vector3(x=0.0, y=0.0, z=0.0))
        msg = Stamped(header=_header(ns, frame_id), twist=TwistWithCovariance(twist=twist, covariance=c))
        yield ns, _serialize(msg, TWIST_WITH_COVARIANCE_STAMPED)


def _covariance_or_absent(cov: np.ndarray, estimated: bool) -> np.ndarray:
    """Row-major 9 of a 3x3 covariance; REP-145's 'no estimate' (element 0 = -1) when not estimated."""
    return np.asarray(cov, dtype=np.float64).reshape(9) if estimated else _NO_ORIENTATION


def quaternion_from_bias(attitude: np.ndarray, model: str) -> tuple[float, float, float, float]:
    """(x, y, z, w) of an attitude bias: ROS roll, pitch, yaw (tf2's setRPY) for the euler model, a
    rotation vector for misalignment."""
    a = np.asarray(attitude, dtype=np.float64)
    if model == 'misalignment':
        angle = float(np.linalg.norm(a))
        axis = a / angle if angle > 0 else np.zeros(3)
        s = math.sin(angle / 2.0)
        return float(axis[0] * s), float(axis[1] * s), float(axis[2] * s), math.cos(angle / 2.0)
    cr, sr = math.cos(a[0] / 2), math.sin(a[0] / 2)
    cp, sp = math.cos(a[1] / 2), math.sin(a[1] / 2)
    cy, sy = math.cos(a[2] / 2), math.sin(a[2] / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def encode_bias_imu(biases: BiasEstimate, frame_id: str,
                    model: str = 'euler') -> Iterator[tuple[int, memoryview]]:
    """The instrument biases as one sensor_msgs/Imu (body FLU), stamped at biases.t, with covariances.

    linear_acceleration = accelerometer bias (m/s^2), angular_velocity = rate-gyro bias (rad/s),
    orientation = the attitude bias as a quaternion (``quaternion_from_bias``); each *_covariance is the
    3x3 covariance of that bias from the estimate (cross terms included), or REP-145's element 0 = -1
    where none of its components was estimated.
    """
    ns = int(seconds_to_ns(biases.t, name='biases.t'))
    estimated = {key: bool(np.any(np.asarray(getattr(biases, f'{key}_std')) > 0))
                 for key in ('accel', 'gyro', 'attitude')}
    q = quaternion_from_bias(biases.attitude, model) if estimated['attitude'] else (0.0, 0.0, 0.0, 1.0)
    a, w = np.asarray(biases.accel, dtype=float), np.asarray(biases.gyro, dtype=float)
    msg = _T[IMU](
        header=_header(ns, frame_id),
        orientation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
        orientation_covariance=_covariance_or_absent(biases.covariance('attitude'), estimated['attitude']),
        angular_velocity=_Vector3(x=float(w[0]), y=float(w[1]), z=float(w[2])),
        angular_velocity_covariance=_covariance_or_absent(biases.covariance('gyro'), estimated['gyro']),
        linear_acceleration=_Vector3(x=float(a[0]), y=float(a[1]), z=float(a[2])),
        linear_acceleration_covariance=_covariance_or_absent(biases.covariance('accel'), estimated['accel']),
    )
    yield ns, _serialize(msg, IMU)


#: NavSatFix of the smoothed trajectory: status STATUS_FIX, no GNSS service claimed, covariance known.
NAVSAT_STATUS_FIX, NAVSAT_SERVICE_NONE, NAVSAT_COVARIANCE_KNOWN = 0, 0, 3


def encode_geodetic(track: GeodeticSeries, frame_id: str) -> Iterator[tuple[int, memoryview]]:
    """GeodeticSeries -> sensor_msgs/NavSatFix (status fix, covariance type known, ENU at the point)."""
    NavSatFix, Status = _T[NAV_SAT_FIX], _T['sensor_msgs/msg/NavSatStatus']
    stamps = seconds_to_ns(track.t, name='geodetic.t').tolist()
    rows = zip(stamps, track.latitude.tolist(), track.longitude.tolist(), track.altitude.tolist(),
               np.asarray(track.position_covariance, dtype=np.float64).reshape(-1, 9), strict=True)
    for ns, lat, lon, alt, cov in rows:
        msg = NavSatFix(header=_header(ns, frame_id),
                        status=Status(status=NAVSAT_STATUS_FIX, service=NAVSAT_SERVICE_NONE),
                        latitude=lat, longitude=lon, altitude=alt, position_covariance=cov,
                        position_covariance_type=NAVSAT_COVARIANCE_KNOWN)
        yield ns, _serialize(msg, NAV_SAT_FIX)


def encode_path(t_stamp: float, odom: OdometrySeries, frame_id: str) -> Iterator[tuple[int, memoryview]]:
    """The whole smoothed trajectory as one nav_msgs/Path (frame map), stamped at ``t_stamp``: one
    PoseStamped per odometry sample, with its own stamp."""
    Path, PoseStamped = _T[NAV_PATH], _T[POSE_STAMPED]
    ns = int(seconds_to_ns(t_stamp, name='path.t'))
    stamps = seconds_to_ns(odom.t, name='odometry.t').tolist()
    poses = [PoseStamped(header=_header(n, frame_id),
                         pose=_Pose(position=_Point(x=p[0], y=p[1], z=p[2]),
                                    orientation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])))
             for n, p, q in zip(stamps, odom.position.tolist(), odom.orientation.tolist(), strict=True)]
    yield ns, _serialize(Path(header=_header(ns, frame_id), poses=poses), NAV_PATH)


def _json_default(value: object) -> object:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def encode_parameters(
    t: float, rows: Sequence[ParameterRow], summary: Mapping[str, object]
) -> Iterator[tuple[int, memoryview]]:
    """Parameter rows + summary -> one diagnostic_msgs/DiagnosticArray.

    Status ``fse/parameters``: level OK if summary['converged'] else WARN, message summary['message'];
    per row keys ``<name>`` = value, ``<name>.std_error``, ``<name>.unit``, ``<name>.free`` (true/false),
    ``<name>.std_error_cramer_rao``, ``<name>.std_error_coloured`` (Cramer-Rao corrected for coloured
    residuals) and, for simulated flights, ``<name>.true_value``. Floats are
    written as repr (shortest exact round trip). Status ``fse/summary``: every summary item as JSON.
    """
    ns = int(seconds_to_ns(t, name='biases.t'))
    values = []
    for row in rows:
        values += [
            _KeyValue(key=row.name, value=repr(float(row.value))),
            _KeyValue(key=f'{row.name}.std_error', value=repr(float(row.std_error))),
            _KeyValue(key=f'{row.name}.unit', value=str(row.unit)),
            _KeyValue(key=f'{row.name}.free', value='true' if row.free else 'false'),
            _KeyValue(key=f'{row.name}.std_error_cramer_rao', value=repr(float(row.std_error_cramer_rao))),
            _KeyValue(key=f'{row.name}.std_error_coloured', value=repr(float(row.std_error_coloured))),
        ]
        if row.true_value is not None:
            values.append(_KeyValue(key=f'{row.name}.true_value', value=repr(float(row.true_value))))
    level = _DiagnosticStatus.OK if summary.get('converged') else _DiagnosticStatus.WARN
    parameters = _DiagnosticStatus(
        level=level,
        name=PARAMETERS_STATUS,
        message=str(summary.get('message', '')),
        hardware_id='',
        values=values,
    )
    summary_values = []
    for key, value in summary.items():
        try:
            text = json.dumps(value, default=_json_default, allow_nan=False)
        except ValueError as err:
            raise InputError(
                f'outputs.summary[{key!r}] holds a non-finite number ({err}): no NaN is written'
            ) from err
        summary_values.append(_KeyValue(key=str(key), value=text))
    summary_status = _DiagnosticStatus(
        level=level,
        name=SUMMARY_STATUS,
        message='',
        hardware_id='',
        values=summary_values,
    )
    msg = _T[DIAGNOSTIC_ARRAY](header=_header(ns, ''), status=[parameters, summary_status])
    yield ns, _serialize(msg, DIAGNOSTIC_ARRAY)


#: The message type each additional source type is written as (radar: Vector3Stamped; docs/configuration.md).
SOURCE_WRITE_TYPES = {
    'pose': POSE_STAMPED, 'pose_covariance': POSE_WITH_COVARIANCE_STAMPED, 'point': POINT_STAMPED,
    'navsatfix': NAV_SAT_FIX, 'radar': VECTOR3_STAMPED, 'baro': FLUID_PRESSURE, 'altitude': RANGE,
    'gnss_velocity': TWIST_WITH_COVARIANCE_STAMPED, 'magnetometer': MAGNETIC_FIELD,
}


def encode_source(series: SourceSeries, frame_id: str) -> Iterator[tuple[int, memoryview]]:
    """SourceSeries -> its message type (``SOURCE_WRITE_TYPES``), header frame ``frame_id``.

    Optional data: navsatfix ``status`` (default 0, STATUS_FIX); altitude ``min_range``, ``max_range``
    (default 0 and 10 km); pose kinds ``orientation`` (default identity).
    """
    kind, d = series.kind, series.data
    msgtype = SOURCE_WRITE_TYPES[kind]
    stamps = seconds_to_ns(series.t, name=f'sources.{series.name}.t').tolist()
    n = len(stamps)
    cls = _T[msgtype]

    def column(name: str, default: float) -> list:
        return np.broadcast_to(np.asarray(d.get(name, default), dtype=np.float64), (n,)).tolist()

    if kind in ('pose', 'pose_covariance', 'point'):
        positions = d['position'].tolist()
        quats = d.get('orientation', np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))).tolist()
        covs = d.get('position_covariance', np.zeros((n, 3, 3)))
        for ns, p, q, c in zip(stamps, positions, quats, covs, strict=True):
            header = _header(ns, frame_id)
            point = _Point(x=p[0], y=p[1], z=p[2])
            if kind == 'point':
                msg = cls(header=header, point=point)
            else:
                pose = _Pose(position=point, orientation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
                if kind == 'pose':
                    msg = cls(header=header, pose=pose)
                else:
                    full = np.zeros((6, 6))
                    full[:3, :3] = c
                    msg = cls(header=header, pose=_T['geometry_msgs/msg/PoseWithCovariance'](
                        pose=pose, covariance=full.reshape(36)))
            yield ns, _serialize(msg, msgtype)
    elif kind == 'navsatfix':
        Status = _T['sensor_msgs/msg/NavSatStatus']
        covs = d.get('position_covariance', np.zeros((n, 3, 3))).reshape(n, 9)
        known = column('covariance_known', 0.0)
        rows = zip(stamps, d['latitude'].tolist(), d['longitude'].tolist(), d['altitude'].tolist(),
                   column('status', 0.0), covs, known, strict=True)
        for ns, lat, lon, alt, status, cov, k in rows:
            msg = cls(header=_header(ns, frame_id), status=Status(status=int(status), service=1),
                      latitude=lat, longitude=lon, altitude=alt, position_covariance=np.asarray(cov),
                      position_covariance_type=2 if k else 0)
            yield ns, _serialize(msg, msgtype)
    elif kind == 'radar':
        triples = np.column_stack([d['range'], d['azimuth'], d['elevation']])
        yield from encode_vector3(series.t, triples, frame_id, name=f'sources.{series.name}.t')
    elif kind == 'baro':
        for ns, p in zip(stamps, d['fluid_pressure'].tolist(), strict=True):
            yield ns, _serialize(cls(header=_header(ns, frame_id), fluid_pressure=p, variance=0.0), msgtype)
    elif kind == 'gnss_velocity':
        covs = d.get('velocity_covariance', np.zeros((n, 3, 3)))
        Twist, Vector3 = _T['geometry_msgs/msg/Twist'], _T['geometry_msgs/msg/Vector3']
        TwistCov = _T['geometry_msgs/msg/TwistWithCovariance']
        for ns, v, c in zip(stamps, d['velocity'].tolist(), covs, strict=True):
            full = np.zeros((6, 6))
            full[:3, :3] = c
            twist = Twist(linear=Vector3(x=v[0], y=v[1], z=v[2]), angular=Vector3(x=0.0, y=0.0, z=0.0))
            msg = cls(header=_header(ns, frame_id), twist=TwistCov(twist=twist, covariance=full.reshape(36)))
            yield ns, _serialize(msg, msgtype)
    elif kind == 'magnetometer':
        covs = d.get('magnetic_field_covariance', np.zeros((n, 3, 3))).reshape(n, 9)
        Vector3 = _T['geometry_msgs/msg/Vector3']
        for ns, b, c in zip(stamps, d['magnetic_field'].tolist(), covs, strict=True):
            msg = cls(header=_header(ns, frame_id), magnetic_field=Vector3(x=b[0], y=b[1], z=b[2]),
                      magnetic_field_covariance=np.asarray(c, dtype=np.float64))
            yield ns, _serialize(msg, msgtype)
    elif kind == 'altitude':
        rows = zip(stamps, d['range'].tolist(), column('min_range', 0.0), column('max_range', 1e4),
                   strict=True)
        for ns, r, lo, hi in rows:
            msg = cls(header=_header(ns, frame_id), radiation_type=0, field_of_view=0.5, min_range=lo,
                      max_range=hi, range=r, variance=0.0)
            yield ns, _serialize(msg, msgtype)
    else:
        raise ValueError(f'source {series.name}: type {kind} is not written as a topic of its own')
