"""Bulk CDR codecs: fixed-layout messages <-> numpy structured arrays, every message of a topic at once.

The messages we read and write are fixed layouts of float64 fields behind a Header; only their
strings (``frame_id``, ``child_frame_id``) vary in length. A little-endian CDR payload (encapsulation
``00 01 00 00``) of such a message is, from byte 4 on (the CDR body, where alignment counts from):
``int32 sec, uint32 nanosec, uint32 length, length bytes (incl. NUL)``, then each further string as
``uint32 length + bytes`` (4-aligned), then the float64 fields, the first one 8-aligned. So all
payloads with the same string lengths share one layout: a numpy structured dtype, and the bytes of
those messages *are* an array of it (``np.frombuffer``), no Python object per message.

Decoding groups the payloads of a topic by their string lengths (read vectorised from the joined
bytes), views each group as its structured array and scatters the fields back into message order. It
returns None, and the caller takes the per-message rosbags path, for anything else: a big-endian
payload, a length that does not match the layout (trailing padding, truncation), a string length of
0 or past the end. Encoding is the reverse: one structured array per chunk of messages (constant
frame ids, so one layout), its bytes sliced into payloads; byte for byte what rosbags' serializer
writes (a test checks it).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import NamedTuple

import numpy as np

from flight_state_estimator.core.records import ImuSeries, OdometrySeries, PoseSeries

from . import messages as m
from .messages import Decoded, FrameNames

__all__ = ['ENCODE_CHUNK', 'SCHEMAS', 'decode_cdr', 'decode_imu', 'decode_odometry', 'decode_pose',
           'decode_vector3', 'encode_imu', 'encode_odometry', 'encode_pose', 'encode_tf', 'encode_vector3']

_NS = 1_000_000_000
_ENCAPSULATION_LE = np.array([0, 1, 0, 0], dtype=np.uint8)  # CDR, little endian, no options
ENCODE_CHUNK = 8192  # messages per structured array when encoding: vectorised, memory bounded


class Field(NamedTuple):
    """One field of a fixed layout: kind 'i4' | 'u4' | 'f8' | 'string', its name, float64 count."""

    kind: str
    name: str
    count: int = 1


_HEADER = (Field('i4', 'sec'), Field('u4', 'nanosec'), Field('string', 'frame_id'))

#: Field sequences of the fixed-layout message types (TFMessage: with exactly one transform).
SCHEMAS: dict[str, tuple[Field, ...]] = {
    m.IMU: (*_HEADER, Field('f8', 'orientation', 4), Field('f8', 'orientation_covariance', 9),
            Field('f8', 'angular_velocity', 3), Field('f8', 'angular_velocity_covariance', 9),
            Field('f8', 'linear_acceleration', 3), Field('f8', 'linear_acceleration_covariance', 9)),
    m.POSE_STAMPED: (*_HEADER, Field('f8', 'pose.position', 3), Field('f8', 'pose.orientation', 4)),
    m.VECTOR3_STAMPED: (*_HEADER, Field('f8', 'vector', 3)),
    m.ODOMETRY: (*_HEADER, Field('string', 'child_frame_id'), Field('f8', 'pose.pose.position', 3),
                 Field('f8', 'pose.pose.orientation', 4), Field('f8', 'pose.covariance', 36),
                 Field('f8', 'twist.twist.linear', 3), Field('f8', 'twist.twist.angular', 3),
                 Field('f8', 'twist.covariance', 36)),
    m.TF_MESSAGE: (Field('u4', 'transforms.length'), *_HEADER, Field('string', 'child_frame_id'),
                   Field('f8', 'transform.translation', 3), Field('f8', 'transform.rotation', 4)),
}

_SIZE = {'i4': 4, 'u4': 4, 'f8': 8}


def _align(offset: int, alignment: int) -> int:
    return (offset + alignment - 1) & ~(alignment - 1)


_DTYPES: dict[tuple[str, tuple[int, ...]], np.dtype] = {}


def _layout(msgtype: str, string_lengths: tuple[int, ...]) -> np.dtype:
    """The structured dtype of one payload of ``msgtype`` whose strings have these lengths (incl. NUL).

    Field ``encapsulation`` (4 bytes), every schema field by name (strings: ``<name>.length`` uint32
    and ``<name>`` bytes); padding is left out (zero when encoding). Offsets count from the payload's
    first byte; alignment from byte 4.
    """
    key = (msgtype, string_lengths)
    if key in _DTYPES:
        return _DTYPES[key]
    names, formats, offsets = ['encapsulation'], [('u1', 4)], [0]
    lengths = iter(string_lengths)
    body = 0
    for f in SCHEMAS[msgtype]:
        if f.kind == 'string':
            body = _align(body, 4)
            length = next(lengths)
            names += [f'{f.name}.length', f.name]
            formats += ['<u4', ('u1', (length,))]
            offsets += [4 + body, 8 + body]
            body += 4 + length
        else:
            body = _align(body, _SIZE[f.kind])
            names.append(f.name)
            formats.append((f'<{f.kind}', (f.count,)) if f.count > 1 else f'<{f.kind}')
            offsets.append(4 + body)
            body += _SIZE[f.kind] * f.count
    dtype = np.dtype({'names': names, 'formats': formats, 'offsets': offsets, 'itemsize': 4 + body})
    _DTYPES[key] = dtype
    return dtype


# ------------------------------------------------------------------------------------------ decoding


def _gather_u4(buf: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Little-endian uint32 at each byte position of buf, as int64."""
    return np.ascontiguousarray(buf[positions[:, None] + np.arange(4)]).view('<u4')[:, 0].astype(np.int64)


def _string_lengths(msgtype: str, buf: np.ndarray, starts: np.ndarray,
                    lengths: np.ndarray) -> np.ndarray | None:
    """(N, strings) lengths of every string of every payload, or None if a payload does not fit."""
    body = np.zeros(len(starts), dtype=np.int64)
    columns = []
    for f in SCHEMAS[msgtype]:
        if f.kind == 'string':
            body = (body + 3) & ~3
            if np.any(4 + body + 4 > lengths):
                return None
            length = _gather_u4(buf, starts + 4 + body)
            if np.any(length < 1) or np.any(4 + body + 4 + length > lengths):
                return None
            columns.append(length)
            body = body + 4 + length
        else:
            size = _SIZE[f.kind]
            body = ((body + size - 1) & ~(size - 1)) + size * f.count
    if np.any(4 + body != lengths):  # trailing bytes or too short: not this layout
        return None
    return np.column_stack(columns)


def decode_cdr(msgtype: str, payloads: Sequence[bytes | memoryview]) -> dict[str, np.ndarray] | None:
    """Every non-string field of ``msgtype`` payloads as arrays in message order, or None.

    Returns name -> (N,) or (N, count) arrays ('sec', 'nanosec', the float64 fields by schema name);
    None for no payloads, a big-endian one, or one whose bytes do not fit the layout.
    """
    n = len(payloads)
    if n == 0:
        return None
    lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=n)
    if np.any(lengths < 16):
        return None
    buf = np.frombuffer(b''.join(payloads), dtype=np.uint8)
    starts = np.zeros(n, dtype=np.int64)
    np.cumsum(lengths[:-1], out=starts[1:])
    if np.any(buf[starts] != 0) or np.any(buf[starts + 1] != 1):  # CDR_LE only (CDR_BE, XCDR2: no)
        return None
    strings = _string_lengths(msgtype, buf, starts, lengths)
    if strings is None:
        return None
    groups, inverse = np.unique(strings, axis=0, return_inverse=True)
    fields = [f for f in SCHEMAS[msgtype] if f.kind != 'string']
    if len(groups) == 1:  # all alike: the joined bytes are the array itself
        records = buf.view(_layout(msgtype, tuple(int(x) for x in groups[0])))
        return {f.name: np.array(records[f.name]) for f in fields}
    out = {f.name: np.empty((n, f.count) if f.count > 1 else n, dtype=f'<{f.kind}') for f in fields}
    inverse = inverse.reshape(-1)
    for g, key in enumerate(groups):
        dtype = _layout(msgtype, tuple(int(x) for x in key))
        index = np.flatnonzero(inverse == g)
        rows = buf[starts[index, None] + np.arange(dtype.itemsize)]
        records = np.ascontiguousarray(rows).view(dtype).reshape(len(index))
        for f in fields:
            out[f.name][index] = records[f.name]
    return out


def _stamps(f: Mapping[str, np.ndarray]) -> np.ndarray:
    return f['sec'].astype(np.int64) * _NS + f['nanosec'].astype(np.int64)


def decode_imu(payloads: Sequence[bytes | memoryview]) -> Decoded | None:
    """Bulk ``messages.decode_imu`` (the same fields and orientation rule) from CDR, or None."""
    f = decode_cdr(m.IMU, payloads)
    if f is None:
        return None
    fields = {'angular_velocity': f['angular_velocity'], 'linear_acceleration': f['linear_acceleration']}
    quaternion = f['orientation']
    if not np.any(f['orientation_covariance'][:, 0] == -1.0) and np.any(quaternion != 0.0):
        fields['orientation'] = quaternion
    return Decoded(_stamps(f), fields)


def decode_pose(payloads: Sequence[bytes | memoryview]) -> Decoded | None:
    """Bulk ``messages.decode_pose`` from CDR, or None."""
    f = decode_cdr(m.POSE_STAMPED, payloads)
    if f is None:
        return None
    fields = {'pose.position': f['pose.position'], 'pose.orientation': f['pose.orientation']}
    return Decoded(_stamps(f), fields)


def decode_vector3(payloads: Sequence[bytes | memoryview]) -> Decoded | None:
    """Bulk ``messages.decode_vector3`` from CDR, or None."""
    f = decode_cdr(m.VECTOR3_STAMPED, payloads)
    return None if f is None else Decoded(_stamps(f), {'vector': f['vector']})


def decode_odometry(payloads: Sequence[bytes | memoryview]) -> Decoded | None:
    """Bulk ``messages.decode_odometry`` from CDR (covariances (N, 6, 6)), or None."""
    f = decode_cdr(m.ODOMETRY, payloads)
    if f is None:
        return None
    names = ('pose.pose.position', 'pose.pose.orientation', 'twist.twist.linear', 'twist.twist.angular')
    fields = {name: f[name] for name in names}
    fields['pose.covariance'] = f['pose.covariance'].reshape(-1, 6, 6)
    fields['twist.covariance'] = f['twist.covariance'].reshape(-1, 6, 6)
    return Decoded(_stamps(f), fields)


# ------------------------------------------------------------------------------------------ encoding


def _encoded(msgtype: str, ns: np.ndarray, strings: Mapping[str, str], values: Mapping[str, np.ndarray],
             constants: Mapping[str, object] | None = None) -> Iterator[tuple[int, memoryview]]:
    """(stamp ns, CDR payload) of every message, built ENCODE_CHUNK messages at a time.

    ns: (N,) int64 header stamps; strings: the constant string of each string field; values: (N, count)
    per message; constants: the same value in every message. Fields in neither are 0.
    """
    encoded = {name: text.encode() + b'\0' for name, text in strings.items()}
    string_names = [f.name for f in SCHEMAS[msgtype] if f.kind == 'string']
    dtype = _layout(msgtype, tuple(len(encoded[name]) for name in string_names))
    n = len(ns)
    for begin in range(0, n, ENCODE_CHUNK):
        end = min(n, begin + ENCODE_CHUNK)
        records = np.zeros(end - begin, dtype=dtype)
        records['encapsulation'] = _ENCAPSULATION_LE
        chunk = ns[begin:end]
        records['sec'] = chunk // _NS
        records['nanosec'] = chunk % _NS
        for name in string_names:
            records[f'{name}.length'] = len(encoded[name])
            records[name] = np.frombuffer(encoded[name], dtype=np.uint8)
        for name, value in values.items():
            records[name] = value[begin:end]
        for name, constant in (constants or {}).items():
            records[name] = constant
        flat = memoryview(records).cast('B')
        size = dtype.itemsize
        yield from zip(chunk.tolist(), (flat[i:i + size] for i in range(0, len(flat), size)), strict=True)


def _f8(array: np.ndarray, width: int) -> np.ndarray:
    return np.asarray(array, dtype=np.float64).reshape(-1, width)


def encode_imu(imu: ImuSeries, frame_id: str) -> Iterator[tuple[int, memoryview]]:
    """Bulk ``messages.encode_imu``: the same bytes."""
    ns = m.seconds_to_ns(imu.t, name='imu.t')
    values = {'angular_velocity': _f8(imu.angular_velocity, 3),
              'linear_acceleration': _f8(imu.linear_acceleration, 3)}
    constants = {}
    if imu.orientation is not None:
        values['orientation'] = _f8(imu.orientation, 4)
    else:  # REP-145: no orientation (zero quaternion, covariance[0] = -1)
        constants['orientation_covariance'] = np.array([-1.0] + [0.0] * 8)
    return _encoded(m.IMU, ns, {'frame_id': frame_id}, values, constants)


def encode_pose(pose: PoseSeries, frame_id: str) -> Iterator[tuple[int, memoryview]]:
    """Bulk ``messages.encode_pose``: the same bytes."""
    ns = m.seconds_to_ns(pose.t, name='pose.t')
    return _encoded(m.POSE_STAMPED, ns, {'frame_id': frame_id},
                    {'pose.position': _f8(pose.position, 3), 'pose.orientation': _f8(pose.orientation, 4)})


def encode_vector3(t: np.ndarray, vectors: np.ndarray, frame_id: str, *,
                   name: str = 't') -> Iterator[tuple[int, memoryview]]:
    """Bulk ``messages.encode_vector3``: the same bytes."""
    ns = m.seconds_to_ns(t, name=name)
    return _encoded(m.VECTOR3_STAMPED, ns, {'frame_id': frame_id}, {'vector': _f8(vectors, 3)})


def encode_odometry(odom: OdometrySeries, frames: FrameNames) -> Iterator[tuple[int, memoryview]]:
    """Bulk ``messages.encode_odometry``: the same bytes."""
    ns = m.seconds_to_ns(odom.t, name='odometry.t')
    return _encoded(m.ODOMETRY, ns, {'frame_id': frames.map, 'child_frame_id': frames.base_link}, {
        'pose.pose.position': _f8(odom.position, 3), 'pose.pose.orientation': _f8(odom.orientation, 4),
        'pose.covariance': _f8(odom.pose_covariance, 36), 'twist.twist.linear': _f8(odom.velocity, 3),
        'twist.twist.angular': _f8(odom.angular_velocity, 3),
        'twist.covariance': _f8(odom.twist_covariance, 36),
    })


def encode_tf(odom: OdometrySeries, frames: FrameNames) -> Iterator[tuple[int, memoryview]]:
    """Bulk ``messages.encode_tf`` (one map -> base_link transform per message): the same bytes."""
    ns = m.seconds_to_ns(odom.t, name='odometry.t')
    return _encoded(m.TF_MESSAGE, ns, {'frame_id': frames.map, 'child_frame_id': frames.base_link}, {
        'transform.translation': _f8(odom.position, 3), 'transform.rotation': _f8(odom.orientation, 4),
    }, {'transforms.length': 1})
