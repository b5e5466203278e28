"""Single messages straight from their CDR bytes, without deserializing: header stamps and frame ids, and
the Imu / PoseStamped / Vector3Stamped samples the live node buffers (body FLU, world ENU, as in
``core.records``). A whole topic at once: ``bulk``."""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from .stamps import NS_PER_SECOND

__all__ = ['cdr_header_frame_id', 'cdr_header_stamps_ns', 'imu_sample_from_cdr', 'pose_sample_from_cdr',
           'vector3_sample_from_cdr']


def cdr_header_stamps_ns(raws: Sequence[bytes | memoryview]) -> np.ndarray:
    """Header stamps (int64 ns) straight from CDR payloads of messages whose first field is a Header.

    The stamp is int32 sec + uint32 nanosec right after the 4-byte encapsulation header, in the byte
    order that header names. About 10x faster than deserializing; used by ``describe_bag``.
    """
    out = np.empty(len(raws), dtype=np.int64)
    little, big = struct.Struct('<iI'), struct.Struct('>iI')
    for i, raw in enumerate(raws):
        sec, nanosec = (little if raw[1] else big).unpack_from(raw, 4)
        out[i] = sec * NS_PER_SECOND + nanosec
    return out


def cdr_header_frame_id(raw: bytes | memoryview) -> str:
    """The header frame_id of one CDR payload whose first field is a Header ('' when it does not fit)."""
    if len(raw) < 16:
        return ''
    (size,) = struct.unpack_from('<I' if raw[1] else '>I', raw, 12)
    if not 0 < size <= len(raw) - 16:
        return ''
    return bytes(raw[16:16 + size - 1]).decode('utf-8', 'replace')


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
    return sec * NS_PER_SECOND + nanosec, _FLOATS[little, count].unpack_from(raw, 4 + offset)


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
