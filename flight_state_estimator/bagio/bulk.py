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
writes (a test checks it). An encoder returns an ``EncodedStream``: iterated it yields (stamp, payload)
per message as the per-message encoders do; the bulk MCAP writer takes its rows in blocks instead.
Payloads read by the bulk MCAP reader come as ``JoinedPayloads`` (one buffer, start and length of each),
which the decoders take as is: no bytes object per message on either side.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from flight_state_estimator.core.records import GeodeticSeries, ImuSeries, OdometrySeries, PoseSeries
from flight_state_estimator.params.names import FrameNames

from . import messages as m
from .decoding import Decoded
from .encoding import NAVSAT_COVARIANCE_KNOWN, NAVSAT_SERVICE_NONE, NAVSAT_STATUS_FIX
from .stamps import seconds_to_ns

__all__ = ['ENCODE_CHUNK', 'SCHEMAS', 'EncodedStream', 'JoinedPayloads', 'decode_cdr', 'decode_imu',
           'decode_navsatfix', 'decode_odometry', 'decode_pose', 'decode_twist_covariance', 'decode_vector3',
           'encode_geodetic', 'encode_imu', 'encode_odometry', 'encode_path', 'encode_pose', 'encode_tf',
           'encode_twist_covariance', 'encode_vector3']

_NS = 1_000_000_000
_ENCAPSULATION_LE = np.array([0, 1, 0, 0], dtype=np.uint8)  # CDR, little endian, no options
ENCODE_CHUNK = 8192  # messages per structured array when encoding: vectorised, memory bounded


class Field(NamedTuple):
    """One field of a fixed layout: kind 'i1' | 'u1' | 'u2' | 'i4' | 'u4' | 'f8' | 'string', its name,
    element count."""

    kind: str
    name: str
    elements: int = 1  # not ``count``: that would shadow tuple.count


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
    m.TWIST_WITH_COVARIANCE_STAMPED: (*_HEADER, Field('f8', 'twist.twist.linear', 3),
                                      Field('f8', 'twist.twist.angular', 3),
                                      Field('f8', 'twist.covariance', 36)),
    m.NAV_SAT_FIX: (*_HEADER, Field('i1', 'status.status'), Field('u2', 'status.service'),
                    Field('f8', 'latitude'), Field('f8', 'longitude'), Field('f8', 'altitude'),
                    Field('f8', 'position_covariance', 9), Field('u1', 'position_covariance_type')),
}

_SIZE = {'i1': 1, 'u1': 1, 'u2': 2, 'i4': 4, 'u4': 4, 'f8': 8}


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
    names, offsets = ['encapsulation'], [0]
    formats: list[npt.DTypeLike] = [('u1', 4)]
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
            kind = f.kind if f.kind in ('i1', 'u1') else f'<{f.kind}'
            formats.append((kind, (f.elements,)) if f.elements > 1 else kind)
            offsets.append(4 + body)
            body += _SIZE[f.kind] * f.elements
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
            body = ((body + size - 1) & ~(size - 1)) + size * f.elements
    if np.any(4 + body != lengths):  # trailing bytes or too short: not this layout
        return None
    return np.column_stack(columns)


class JoinedPayloads(Sequence[bytes]):
    """Payloads as one uint8 buffer and the (N,) int64 start and length of each, in message order.

    Contiguous (each starts where the previous ends), as the bulk MCAP reader gathers them. A Sequence
    of bytes for the per-message fallback (each item a copy); the bulk decoders use the buffer itself.
    """

    def __init__(self, data: np.ndarray, lengths: np.ndarray) -> None:
        self.data = np.asarray(data, dtype=np.uint8).reshape(-1)
        self.lengths = np.asarray(lengths, dtype=np.int64).reshape(-1)
        self.starts = np.zeros(len(self.lengths), dtype=np.int64)
        np.cumsum(self.lengths[:-1], out=self.starts[1:])
        if int(self.lengths.sum()) != len(self.data):
            raise ValueError(f'{len(self.data)} bytes for payloads of {int(self.lengths.sum())} bytes')

    def __len__(self) -> int:
        return len(self.lengths)

    def __getitem__(self, index: int) -> bytes:  # type: ignore[override]  # no slices: not needed
        start = int(self.starts[index])
        return self.data[start:start + int(self.lengths[index])].tobytes()

    def __iter__(self) -> Iterator[bytes]:
        data = self.data
        for start, length in zip(self.starts.tolist(), self.lengths.tolist(), strict=True):
            yield data[start:start + length].tobytes()


def _joined(payloads: Sequence[bytes | memoryview]) -> JoinedPayloads:
    if isinstance(payloads, JoinedPayloads):
        return payloads
    lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))
    return JoinedPayloads(np.frombuffer(b''.join(payloads), dtype=np.uint8), lengths)


def decode_cdr(msgtype: str, payloads: Sequence[bytes | memoryview]) -> dict[str, np.ndarray] | None:
    """Every non-string field of ``msgtype`` payloads as arrays in message order, or None.

    ``payloads``: a sequence of bytes, or ``JoinedPayloads`` (used without a copy). Returns name -> (N,)
    or (N, count) arrays ('sec', 'nanosec', the float64 fields by schema name); None for no payloads, a
    big-endian one, or one whose bytes do not fit the layout.
    """
    n = len(payloads)
    if n == 0:
        return None
    joined = _joined(payloads)
    buf, starts, lengths = joined.data, joined.starts, joined.lengths
    if np.any(lengths < 16):
        return None
    if np.any(buf[starts] != 0) or np.any(buf[starts + 1] != 1):  # CDR_LE only (CDR_BE, XCDR2: no)
        return None
    strings = _string_lengths(msgtype, buf, starts, lengths)
    if strings is None:
        return None
    fields = [f for f in SCHEMAS[msgtype] if f.kind != 'string']
    if np.all(strings == strings[0]):  # all alike (the usual case): the joined bytes are the array itself
        records = buf.view(_layout(msgtype, tuple(int(x) for x in strings[0])))
        return {f.name: np.array(records[f.name]) for f in fields}
    groups, inverse = np.unique(strings, axis=0, return_inverse=True)
    out = {f.name: np.empty((n, f.elements) if f.elements > 1 else n,
                            dtype=np.dtype(f.kind).newbyteorder('<'))
           for f in fields}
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
    """Bulk ``decoding.decode_imu`` (the same fields and orientation rule) from CDR, or None."""
    f = decode_cdr(m.IMU, payloads)
    if f is None:
        return None
    fields = {'angular_velocity': f['angular_velocity'], 'linear_acceleration': f['linear_acceleration']}
    quaternion = f['orientation']
    if not np.any(f['orientation_covariance'][:, 0] == -1.0) and np.any(quaternion != 0.0):
        fields['orientation'] = quaternion
    return Decoded(_stamps(f), fields)


def decode_pose(payloads: Sequence[bytes | memoryview]) -> Decoded | None:
    """Bulk ``decoding.decode_pose`` from CDR, or None."""
    f = decode_cdr(m.POSE_STAMPED, payloads)
    if f is None:
        return None
    fields = {'pose.position': f['pose.position'], 'pose.orientation': f['pose.orientation']}
    return Decoded(_stamps(f), fields)


def decode_vector3(payloads: Sequence[bytes | memoryview]) -> Decoded | None:
    """Bulk ``decoding.decode_vector3`` from CDR, or None."""
    f = decode_cdr(m.VECTOR3_STAMPED, payloads)
    return None if f is None else Decoded(_stamps(f), {'vector': f['vector']})


def decode_odometry(payloads: Sequence[bytes | memoryview]) -> Decoded | None:
    """Bulk ``decoding.decode_odometry`` from CDR (covariances (N, 6, 6)), or None."""
    f = decode_cdr(m.ODOMETRY, payloads)
    if f is None:
        return None
    names = ('pose.pose.position', 'pose.pose.orientation', 'twist.twist.linear', 'twist.twist.angular')
    fields = {name: f[name] for name in names}
    fields['pose.covariance'] = f['pose.covariance'].reshape(-1, 6, 6)
    fields['twist.covariance'] = f['twist.covariance'].reshape(-1, 6, 6)
    return Decoded(_stamps(f), fields)


def decode_twist_covariance(payloads: Sequence[bytes | memoryview]) -> Decoded | None:
    """Bulk ``decoding.decode_twist_covariance`` from CDR, or None."""
    f = decode_cdr(m.TWIST_WITH_COVARIANCE_STAMPED, payloads)
    if f is None:
        return None
    return Decoded(_stamps(f), {'twist.twist.linear': f['twist.twist.linear'],
                                'twist.twist.angular': f['twist.twist.angular'],
                                'twist.covariance': f['twist.covariance'].reshape(-1, 6, 6)})


def decode_navsatfix(payloads: Sequence[bytes | memoryview]) -> Decoded | None:
    """Bulk ``decoding.decode_navsatfix`` from CDR (the same fields, as float64), or None."""
    f = decode_cdr(m.NAV_SAT_FIX, payloads)
    if f is None:
        return None
    return Decoded(_stamps(f), {
        'latitude': f['latitude'], 'longitude': f['longitude'], 'altitude': f['altitude'],
        'status.status': f['status.status'].astype(np.float64),
        'position_covariance': f['position_covariance'].reshape(-1, 3, 3),
        'position_covariance_type': f['position_covariance_type'].astype(np.float64)})


# ------------------------------------------------------------------------------------------ encoding


class EncodedStream:
    """The CDR payloads of N messages of one fixed layout, built on demand from the field arrays.

    Iterated: (stamp ns, payload) per message, built ENCODE_CHUNK messages at a time (memory bounded),
    as the per-message encoders yield them. ``rows(begin, end)``: the payloads of messages begin..end-1
    as a (count, itemsize) uint8 array, for writers that take them in bulk. ``stamps_ns``: (N,) int64.
    """

    def __init__(self, msgtype: str, ns: np.ndarray, strings: Mapping[str, str],
                 values: Mapping[str, np.ndarray], constants: Mapping[str, object] | None = None) -> None:
        """ns: (N,) int64 header stamps; strings: the constant string of each string field; values:
        (N, count) per message; constants: the same value in every message. Fields in neither are 0."""
        self.msgtype = msgtype
        self.stamps_ns = np.asarray(ns, dtype=np.int64)
        self._strings = {name: text.encode() + b'\0' for name, text in strings.items()}
        self._string_names = [f.name for f in SCHEMAS[msgtype] if f.kind == 'string']
        self.dtype = _layout(msgtype, tuple(len(self._strings[name]) for name in self._string_names))
        self._values, self._constants = values, dict(constants or {})

    @property
    def itemsize(self) -> int:
        """Bytes of every payload."""
        return self.dtype.itemsize

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def records(self, begin: int, end: int) -> np.ndarray:
        """Messages begin..end-1 as a structured array of ``self.dtype``."""
        records = np.zeros(end - begin, dtype=self.dtype)
        records['encapsulation'] = _ENCAPSULATION_LE
        chunk = self.stamps_ns[begin:end]
        records['sec'] = chunk // _NS
        records['nanosec'] = chunk % _NS
        for name in self._string_names:
            records[f'{name}.length'] = len(self._strings[name])
            records[name] = np.frombuffer(self._strings[name], dtype=np.uint8)
        for name, value in self._values.items():
            records[name] = value[begin:end]
        for name, constant in self._constants.items():
            records[name] = constant
        return records

    def rows(self, begin: int, end: int) -> np.ndarray:
        """Payloads of messages begin..end-1: (end - begin, itemsize) uint8."""
        return self.records(begin, end).view(np.uint8).reshape(end - begin, self.itemsize)

    def __iter__(self) -> Iterator[tuple[int, memoryview]]:
        n, size = len(self), self.itemsize
        for begin in range(0, n, ENCODE_CHUNK):
            end = min(n, begin + ENCODE_CHUNK)
            flat = self.records(begin, end).data.cast('B')
            stamps = self.stamps_ns[begin:end].tolist()
            yield from zip(stamps, (flat[i:i + size] for i in range(0, len(flat), size)), strict=True)



def _f8(array: np.ndarray, width: int) -> np.ndarray:
    return np.asarray(array, dtype=np.float64).reshape(-1, width)


def encode_imu(imu: ImuSeries, frame_id: str) -> EncodedStream:
    """Bulk ``encoding.encode_imu``: the same bytes."""
    ns = seconds_to_ns(imu.t, name='imu.t')
    values = {'angular_velocity': _f8(imu.angular_velocity, 3),
              'linear_acceleration': _f8(imu.linear_acceleration, 3)}
    constants = {}
    if imu.orientation is not None:
        values['orientation'] = _f8(imu.orientation, 4)
    else:  # REP-145: no orientation (zero quaternion, covariance[0] = -1)
        constants['orientation_covariance'] = np.array([-1.0] + [0.0] * 8)
    return EncodedStream(m.IMU, ns, {'frame_id': frame_id}, values, constants)


def encode_pose(pose: PoseSeries, frame_id: str) -> EncodedStream:
    """Bulk ``encoding.encode_pose``: the same bytes."""
    ns = seconds_to_ns(pose.t, name='pose.t')
    return EncodedStream(m.POSE_STAMPED, ns, {'frame_id': frame_id},
                    {'pose.position': _f8(pose.position, 3), 'pose.orientation': _f8(pose.orientation, 4)})


def encode_vector3(t: np.ndarray, vectors: np.ndarray, frame_id: str, *,
                   name: str = 't') -> EncodedStream:
    """Bulk ``encoding.encode_vector3``: the same bytes."""
    ns = seconds_to_ns(t, name=name)
    return EncodedStream(m.VECTOR3_STAMPED, ns, {'frame_id': frame_id}, {'vector': _f8(vectors, 3)})


def encode_odometry(odom: OdometrySeries, frames: FrameNames) -> EncodedStream:
    """Bulk ``encoding.encode_odometry``: the same bytes."""
    ns = seconds_to_ns(odom.t, name='odometry.t')
    return EncodedStream(m.ODOMETRY, ns, {'frame_id': frames.map, 'child_frame_id': frames.base_link}, {
        'pose.pose.position': _f8(odom.position, 3), 'pose.pose.orientation': _f8(odom.orientation, 4),
        'pose.covariance': _f8(odom.pose_covariance, 36), 'twist.twist.linear': _f8(odom.velocity, 3),
        'twist.twist.angular': _f8(odom.angular_velocity, 3),
        'twist.covariance': _f8(odom.twist_covariance, 36),
    })


def encode_tf(odom: OdometrySeries, frames: FrameNames) -> EncodedStream:
    """Bulk ``encoding.encode_tf`` (one ``frames.tf_frames`` transform per message): the same bytes."""
    ns = seconds_to_ns(odom.t, name='odometry.t')
    parent, child = frames.tf_frames
    return EncodedStream(m.TF_MESSAGE, ns, {'frame_id': parent, 'child_frame_id': child}, {
        'transform.translation': _f8(odom.position, 3), 'transform.rotation': _f8(odom.orientation, 4),
    }, {'transforms.length': 1})


def encode_twist_covariance(t: np.ndarray, linear: np.ndarray, covariance: np.ndarray, frame_id: str, *,
                            name: str = 't') -> EncodedStream:
    """Bulk ``encoding.encode_twist_covariance``: the same bytes."""
    ns = seconds_to_ns(t, name=name)
    full = np.zeros((len(ns), 6, 6))
    full[:, :3, :3] = np.asarray(covariance, dtype=np.float64).reshape(-1, 3, 3)
    return EncodedStream(m.TWIST_WITH_COVARIANCE_STAMPED, ns, {'frame_id': frame_id}, {
        'twist.twist.linear': _f8(linear, 3), 'twist.covariance': full.reshape(-1, 36)})


def encode_geodetic(track: GeodeticSeries, frame_id: str) -> EncodedStream:
    """Bulk ``encoding.encode_geodetic``: the same bytes."""
    ns = seconds_to_ns(track.t, name='geodetic.t')
    return EncodedStream(m.NAV_SAT_FIX, ns, {'frame_id': frame_id}, {
        'latitude': np.asarray(track.latitude, dtype=np.float64),
        'longitude': np.asarray(track.longitude, dtype=np.float64),
        'altitude': np.asarray(track.altitude, dtype=np.float64),
        'position_covariance': _f8(track.position_covariance, 9),
    }, {'status.status': NAVSAT_STATUS_FIX, 'status.service': NAVSAT_SERVICE_NONE,
        'position_covariance_type': NAVSAT_COVARIANCE_KNOWN})


def _pose_stamped_layout(frame_length: int, start: int) -> np.dtype:
    """A PoseStamped inside a sequence, its first byte at CDR body offset ``start`` (4-aligned): sec,
    nanosec, frame id, then the 7 float64 8-aligned counted from the body start."""
    floats = _align(start + 12 + frame_length, 8) - start
    return np.dtype({'names': ['sec', 'nanosec', 'frame_id.length', 'frame_id', 'pose'],
                     'formats': ['<i4', '<u4', '<u4', ('u1', (frame_length,)), ('<f8', (7,))],
                     'offsets': [0, 4, 8, 12, floats], 'itemsize': floats + 56})


def encode_path(t_stamp: float, odom: OdometrySeries, frame_id: str) -> list[tuple[int, bytes]]:
    """Bulk ``encoding.encode_path``: the same bytes, as a one-message list of (stamp ns, payload).

    After the first pose every PoseStamped starts 8-aligned and has one size, so poses 2..N are one
    structured array; the first one, 4- or 8-aligned after the Path header, gets its own layout.
    """
    ns = int(seconds_to_ns(t_stamp, name='path.t'))
    stamps = seconds_to_ns(odom.t, name='odometry.t')
    frame = frame_id.encode() + b'\0'
    head = np.zeros(1, dtype=_layout(m.VECTOR3_STAMPED, (len(frame),)))  # header fields in place
    head['encapsulation'], head['sec'], head['nanosec'] = _ENCAPSULATION_LE, ns // _NS, ns % _NS
    head['frame_id.length'], head['frame_id'] = len(frame), np.frombuffer(frame, dtype=np.uint8)
    body = 12 + len(frame)
    count_at = _align(body, 4)
    parts = [head.view(np.uint8)[:4 + body].tobytes(), bytes(count_at - body),
             np.uint32(len(stamps)).astype('<u4').tobytes()]
    pose = np.column_stack([_f8(odom.position, 3), _f8(odom.orientation, 4)])
    start = count_at + 4
    for index in (slice(0, 1), slice(1, None)):
        layout = _pose_stamped_layout(len(frame), start)
        rows = np.zeros(len(stamps[index]), dtype=layout)
        rows['sec'], rows['nanosec'] = stamps[index] // _NS, stamps[index] % _NS
        rows['frame_id.length'], rows['frame_id'] = len(frame), np.frombuffer(frame, dtype=np.uint8)
        rows['pose'] = pose[index]
        parts.append(rows.tobytes())
        start += layout.itemsize
        if not len(stamps):
            break
    return [(ns, b''.join(parts))]
