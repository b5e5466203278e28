"""Bulk MCAP storage: rosbag2 ``.mcap`` files written and read with numpy, no Python object per message.

MCAP (https://mcap.dev/spec) is a sequence of records ``opcode u8, length u64, body``. A Message body is
``channel u16, sequence u32, log_time u64, publish_time u64, data``: 31 bytes of record header before the
CDR payload. Messages are grouped into Chunk records, each followed by one MessageIndex record per
channel ((log_time, offset in the chunk) per message); the summary section after the data lists the
Schemas, Channels, one ChunkIndex per chunk and the Statistics, and the Footer points at it.

Writing (``write_bag``): the stamps of all streams are merged by one stable argsort (ties keep the stream
order, as ``heapq.merge`` does); the chunk boundaries follow from the cumulative record sizes; each chunk
is one numpy buffer into which the message headers (a packed structured array) and the payload rows are
scattered through sliding-window views. The result is byte for byte what rosbags' Writer + McapWriter
write for the same messages (profile 'ros2', schema encoding 'ros2msg' with the message definition,
channel metadata ``offered_qos_profiles`` (each stream's QoS profiles, rosbag2 version 9 YAML), 1 MiB
chunks, uncompressed or zstd-compressed (``compression='zstd'``, rosbags' CompressionMode.STORAGE:
zstd's default level), CRCs 0 as rosbags leaves them, schemas and channels also in the first chunk, a
'rosbag2' Metadata record, metadata.yaml of rosbag2 version 9 next to the file), apart from the
library name in the Header: a test compares the files.

Reading (``read_summary``, ``read_messages``): the ChunkIndex records of the summary say which chunks
hold the wanted channels; each such chunk is read (and decompressed: none, zstd, lz4), its MessageIndex
records give the offsets of the wanted messages, whose record headers are checked against the index,
and the payloads are gathered into one buffer per channel group (``bulk.JoinedPayloads``), in the order
rosbags yields them (log time, then position in the file). Memory: one chunk at a time plus the wanted
payloads. Whatever this does not handle (no summary or no chunk index, a chunk without message indexes,
indexes that disagree with the statistics or the chunk, an unknown compression, a checksum mismatch, a
read error) makes it return None: the caller then reads the bag through rosbags, which reports any
damage the way it always has.

One module of ~850 lines on purpose: it holds one job, the MCAP record layout in numpy, and its writer
and reader share that layout (the record and message-header structs, the chunk and index formats, the
byte helpers) and are checked against each other and against rosbags byte for byte; split, each half
would import the other's private layout.
"""

from __future__ import annotations

import logging
import struct
import sys
import zlib
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from io import StringIO
from pathlib import Path
from typing import BinaryIO, NamedTuple, Protocol

import numpy as np
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from .bulk import JoinedPayloads

if sys.version_info >= (3, 14):  # as rosbags: zstd from the standard library, else its backport
    from compression import zstd
else:  # pragma: no cover - depends on the interpreter
    from backports import zstd

__all__ = ['CHUNK_BYTES', 'COMPRESSIONS', 'LIBRARY', 'MESSAGE_HEADER', 'Channel', 'FixedPayloads', 'Messages',
           'Stream', 'Summary', 'read_custom_data', 'read_messages', 'read_summary', 'structure_problem',
           'write_bag']

_log = logging.getLogger(__name__)

MAGIC = b'\x89MCAP0\r\n'
#: The Header's library field of the files written here.
LIBRARY = 'flight_state_estimator bagio.mcap_bulk'
#: A chunk is closed once its records exceed this many bytes (rosbags' McapWriter: 1 MiB).
CHUNK_BYTES = 2**20
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX, _CHUNK_INDEX = range(1, 9)
_STATISTICS, _METADATA, _METADATA_INDEX, _SUMMARY_OFFSET, _DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F
_FOOTER_BYTES = 1 + 8 + 20 + len(MAGIC)

#: Opcode, record length and Message body up to the payload: 31 bytes, packed.
MESSAGE_HEADER = np.dtype([('opcode', 'u1'), ('length', '<u8'), ('channel', '<u2'), ('sequence', '<u4'),
                           ('log_time', '<u8'), ('publish_time', '<u8')])
_INDEX_ENTRY = np.dtype([('log_time', '<u8'), ('offset', '<u8')])
_NO_TIME = 2**63 - 1  # rosbags' start time of an empty chunk / bag


def _lz4_decompress(data: bytes) -> bytes:
    """lz4 chunks (some recorders' choice): lz4 is imported only for them, an optional dependency."""
    from lz4.frame import decompress

    return decompress(data)


_DECOMPRESS: dict[str, Callable[[bytes], bytes]] = {
    '': lambda data: data,
    'zstd': zstd.decompress,
    'lz4': _lz4_decompress,
}
#: What a damaged or unusual file raises in the reading path below: reason to leave it to rosbags.
_READ_ERRORS = (OSError, EOFError, ValueError, IndexError, KeyError, OverflowError, struct.error, zlib.error,
                RuntimeError, zstd.ZstdError, ImportError)  # ImportError: lz4 chunks without lz4


# ------------------------------------------------------------------------------------------ records


def _u16(value: int) -> bytes:
    return value.to_bytes(2, 'little')


def _u32(value: int) -> bytes:
    return value.to_bytes(4, 'little')


def _u64(value: int) -> bytes:
    return value.to_bytes(8, 'little')


def _string(text: str) -> bytes:
    data = text.encode()
    return _u32(len(data)) + data


def _record(opcode: int, body: bytes) -> bytes:
    return bytes([opcode]) + _u64(len(body)) + body


def _window(buf: np.ndarray, width: int, *, writeable: bool = False) -> np.ndarray:
    """(len - width + 1, width) view of the 1-D uint8 buf: row i is buf[i:i + width] (gather / scatter
    rows by offset; ``sliding_window_view`` without its checks, which cost more than the copy here)."""
    if not 0 < width <= len(buf):
        raise ValueError(f'window of {width} bytes over {len(buf)}')
    return np.lib.stride_tricks.as_strided(buf, shape=(len(buf) - width + 1, width), strides=(1, 1),
                                           writeable=writeable)


# ------------------------------------------------------------------------------------------ writing


class FixedPayloads(Protocol):
    """Payloads of one size (``bulk.EncodedStream``): ``rows(begin, end)`` -> (count, itemsize) uint8."""

    @property
    def itemsize(self) -> int: ...

    def rows(self, begin: int, end: int) -> np.ndarray: ...


@dataclass(frozen=True)
class Stream:
    """One topic to write: its type, (N,) int64 stamps (non-decreasing, >= 0) and the N payloads.

    The stamp is the record (log and publish) time of each message. ``payloads``: fixed-size rows, or a
    sequence of bytes (the irregular messages, few per bag). ``offered_qos``: the QoS profiles the
    topic's publishers offered (what ``ros2 bag play`` offers again; none = its default).
    """

    topic: str
    msgtype: str
    stamps_ns: np.ndarray
    payloads: FixedPayloads | Sequence[bytes]
    offered_qos: Sequence[Qos] = ()


def _qos_text(offered: Sequence[Qos]) -> str:
    """The channel's offered_qos_profiles as rosbags writes them (version 9 YAML)."""
    return _yaml_text(dump_qos_v9(list(offered))).strip()


def _yaml_text(data: object) -> str:
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    out = StringIO()
    yaml.dump(data, out)
    return out.getvalue()


@dataclass(frozen=True)
class _Definitions:
    """Schema and Channel records (in the order rosbags adds them), channel ids and type hashes."""

    records: bytes  # schema / channel records interleaved: the start of the first chunk
    schemas: list[bytes]
    channels: list[bytes]
    digests: list[str]


def _definitions(streams: Sequence[Stream], typestore: Typestore) -> _Definitions:
    schema_ids: dict[str, int] = {}
    records, schemas, channels, digests = [], [], [], []
    for channel_id, s in enumerate(streams, start=1):
        metadata = _string('offered_qos_profiles') + _string(_qos_text(s.offered_qos))
        msgdef, _ = typestore.generate_msgdef(s.msgtype, ros_version=2)
        digests.append(typestore.hash_rihs01(s.msgtype))
        if s.msgtype not in schema_ids:
            schema_ids[s.msgtype] = len(schema_ids) + 1
            encoding = 'ros2idl' if msgdef.startswith('=' * 80 + '\nIDL: ') else 'ros2msg'
            schema = _record(_SCHEMA, _u16(schema_ids[s.msgtype]) + _string(s.msgtype) + _string(encoding)
                             + _string(msgdef))
            schemas.append(schema)
            records.append(schema)
        channel = _record(_CHANNEL, _u16(channel_id) + _u16(schema_ids[s.msgtype]) + _string(s.topic)
                          + _string('cdr') + _u32(len(metadata)) + metadata)
        channels.append(channel)
        records.append(channel)
    return _Definitions(b''.join(records), schemas, channels, digests)


@dataclass(frozen=True)
class _Merged:
    """All messages in record-time order (stable: ties keep the stream order)."""

    stamps: np.ndarray  # (N,) int64
    stream: np.ndarray  # (N,) stream index
    index: np.ndarray  # (N,) index of the message within its stream
    sizes: np.ndarray  # (N,) bytes of its Message record (31 + payload)


def _payload_sizes(s: Stream) -> np.ndarray:
    if isinstance(s.payloads, Sequence):
        return np.fromiter(map(len, s.payloads), dtype=np.int64, count=len(s.payloads))
    return np.full(len(s.stamps_ns), s.payloads.itemsize, dtype=np.int64)


def _merge(streams: Sequence[Stream]) -> _Merged:
    counts = np.array([len(s.stamps_ns) for s in streams], dtype=np.int64)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    none = [np.zeros(0, np.int64)]
    stamps = np.concatenate([np.asarray(s.stamps_ns, dtype=np.int64) for s in streams] + none)
    sizes = np.concatenate([_payload_sizes(s) for s in streams] + none)
    order = np.argsort(stamps, kind='stable')
    stream = np.repeat(np.arange(len(streams)), counts)[order]
    return _Merged(stamps[order], stream, order - first[stream], sizes[order] + MESSAGE_HEADER.itemsize)


def _chunk_bounds(record_end: np.ndarray, prefix: int) -> list[tuple[int, int]]:
    """(first, stop) message of each chunk: rosbags closes a chunk after the message that takes it past
    CHUNK_BYTES. record_end: cumulative Message record bytes; prefix: bytes before them in chunk 0."""
    n, bounds, start, base = len(record_end), [], 0, prefix
    while start < n:
        before = int(record_end[start - 1]) if start else 0
        stop = int(np.searchsorted(record_end, CHUNK_BYTES - base + before, side='right')) + 1
        stop = min(max(stop, start + 1), n)
        bounds.append((start, stop))
        start, base = stop, 0
    if not bounds and prefix:
        bounds.append((0, 0))  # no message: one chunk of the schema and channel records, as rosbags
    return bounds


class _Chunk(NamedTuple):
    data: np.ndarray  # the chunk's records, uint8
    start_time: int
    end_time: int
    indexes: list[tuple[int, bytes]]  # (channel id, MessageIndex record) in order of first message


def _scatter(buf: np.ndarray, offsets: np.ndarray, rows: np.ndarray) -> None:
    if len(offsets) and rows.shape[1]:
        _window(buf, rows.shape[1], writeable=True)[offsets] = rows


def _build_chunk(streams: Sequence[Stream], merged: _Merged, record_end: np.ndarray, prefix: bytes,
                 first: int, stop: int) -> _Chunk:
    """The records of messages first..stop-1 (after ``prefix``) as one buffer, and their indexes."""
    part = slice(first, stop)
    before = int(record_end[first - 1]) if first else 0
    offsets = len(prefix) + record_end[part] - merged.sizes[part] - before
    data = np.empty(len(prefix) + (int(record_end[stop - 1]) - before if stop > first else 0), dtype=np.uint8)
    data[:len(prefix)] = np.frombuffer(prefix, dtype=np.uint8)
    stamps, stream = merged.stamps[part], merged.stream[part]
    headers = np.zeros(stop - first, dtype=MESSAGE_HEADER)
    headers['opcode'] = _MESSAGE
    headers['length'] = merged.sizes[part] - 9
    headers['channel'] = stream + 1
    headers['log_time'] = stamps
    headers['publish_time'] = stamps
    _scatter(data, offsets, headers.view(np.uint8).reshape(-1, MESSAGE_HEADER.itemsize))
    present, first_seen = np.unique(stream, return_index=True)
    indexes = []
    for j in present[np.argsort(first_seen)]:
        mine = stream == j
        at, index = offsets[mine] + MESSAGE_HEADER.itemsize, merged.index[part][mine]
        begin, end = int(index[0]), int(index[-1]) + 1
        payloads = streams[j].payloads
        if isinstance(payloads, Sequence):
            for offset, payload in zip(at.tolist(), payloads[begin:end], strict=True):
                data[offset:offset + len(payload)] = np.frombuffer(payload, dtype=np.uint8)
        else:
            _scatter(data, at, payloads.rows(begin, end))
        entries = np.empty(len(at), dtype=_INDEX_ENTRY)
        entries['log_time'], entries['offset'] = stamps[mine], at - MESSAGE_HEADER.itemsize
        indexes.append((int(j) + 1, _record(_MESSAGE_INDEX, _u16(int(j) + 1) + _u32(entries.nbytes)
                                            + entries.tobytes())))
    if stop > first:
        return _Chunk(data, int(stamps.min()), int(stamps.max()), indexes)
    return _Chunk(data, _NO_TIME, 0, indexes)


class _Output:
    """A binary file that counts the bytes written (the offsets the indexes need)."""

    def __init__(self, fh: BinaryIO) -> None:
        self.fh, self.pos = fh, 0

    def write(self, *parts: bytes | np.ndarray) -> int:
        """Write parts in order; returns the offset of the first."""
        start = self.pos
        for part in parts:
            view = part.data if isinstance(part, np.ndarray) else memoryview(part)
            self.fh.write(view)
            self.pos += view.nbytes
        return start


#: Chunk compressions written: '' (none) or 'zstd' (zstd's default level, as rosbags' STORAGE mode).
COMPRESSIONS: dict[str, Callable[[bytes], bytes]] = {'': lambda data: data, 'zstd': zstd.compress}


def _write_chunks(out: _Output, streams: Sequence[Stream], merged: _Merged, prefix: bytes,
                  compression: str = '') -> list[bytes]:
    """Chunk + MessageIndex records of every message; returns the ChunkIndex record bodies."""
    record_end = np.cumsum(merged.sizes)
    compress = COMPRESSIONS[compression]
    chunk_indexes = []
    for number, (first, stop) in enumerate(_chunk_bounds(record_end, len(prefix))):
        chunk = _build_chunk(streams, merged, record_end, prefix if number == 0 else b'', first, stop)
        size = chunk.data.nbytes
        data = compress(chunk.data.tobytes()) if compression else chunk.data
        stored = len(data) if compression else size
        body_head = (_u64(chunk.start_time) + _u64(chunk.end_time) + _u64(size) + _u32(0)
                     + _string(compression) + _u64(stored))
        chunk_start = out.write(bytes([_CHUNK]) + _u64(len(body_head) + stored) + body_head, data)
        chunk_end = out.pos
        offsets = [(cid, out.write(record)) for cid, record in chunk.indexes]
        index_map = b''.join(_u16(cid) + _u64(offset) for cid, offset in offsets)
        chunk_indexes.append(_u64(chunk.start_time) + _u64(chunk.end_time) + _u64(chunk_start)
                             + _u64(chunk_end - chunk_start) + _u32(len(index_map)) + index_map
                             + _u64(out.pos - chunk_end) + _string(compression) + _u64(stored) + _u64(size))
    return chunk_indexes


def _metadata(streams: Sequence[Stream], digests: Sequence[str], counts: Sequence[int], start: int,
              duration: int, file_name: str, custom_data: Mapping[str, str] | None = None) -> dict:
    """metadata.yaml's content, exactly as rosbags' Writer (version 9, no compression) builds it."""
    total = sum(counts)
    return {'rosbag2_bagfile_information': {
        'version': 9,
        'storage_identifier': 'mcap',
        'relative_file_paths': [file_name],
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': total,
        'topics_with_message_count': [
            {'topic_metadata': {'name': s.topic, 'type': s.msgtype, 'serialization_format': 'cdr',
                                'offered_qos_profiles': dump_qos_v9(list(s.offered_qos)),
                                'type_description_hash': digest},
             'message_count': count}
            for s, digest, count in zip(streams, digests, counts, strict=True)
        ],
        'compression_format': '',
        'compression_mode': '',
        'files': [{'path': file_name, 'starting_time': {'nanoseconds_since_epoch': start},
                   'duration': {'nanoseconds': duration}, 'message_count': total}],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': 'rosbags',
    }}


def write_bag(directory: Path, streams: Sequence[Stream], typestore: Typestore, *,
              library: str | None = None, compression: str = '',
              custom_data: Mapping[str, str] | None = None) -> None:
    """Write a new rosbag2 bag directory (``<name>.mcap`` + metadata.yaml) holding ``streams``.

    One channel per stream (ids 1.., in order), message definitions and type hashes from ``typestore``.
    The directory must not exist; the caller makes the write atomic (and removes what is left on error).
    ``library``: the Header's library field (default LIBRARY; with rosbags' 'rosbags-<version>' the
    file is byte for byte rosbags' own). ``compression``: '' or 'zstd' chunks (``COMPRESSIONS``).
    ``custom_data``: the metadata's custom_data (rosbags' ``Writer.set_custom_data``). ValueError for
    stamps that decrease or are negative, or an unknown compression.
    """
    if compression not in COMPRESSIONS:
        raise ValueError(f'unknown chunk compression {compression!r}: use one of {sorted(COMPRESSIONS)}')
    for s in streams:
        if len(s.stamps_ns) and (s.stamps_ns[0] < 0 or np.any(np.diff(s.stamps_ns) < 0)):
            raise ValueError(f'{s.topic}: stamps must be non-negative and non-decreasing')
    directory.mkdir(mode=0o755, parents=True)
    definitions = _definitions(streams, typestore)
    merged = _merge(streams)
    counts = [int(c) for c in np.bincount(merged.stream, minlength=len(streams))]
    start = int(merged.stamps.min()) if len(merged.stamps) else _NO_TIME
    end = int(merged.stamps.max()) if len(merged.stamps) else 0
    file_name = f'{directory.name}.mcap'
    metadata = _metadata(streams, definitions.digests, counts, start, max(0, end - start), file_name,
                         custom_data)
    with (directory / file_name).open('xb') as fh:
        out = _Output(fh)
        out.write(MAGIC, _record(_HEADER, _string('ros2') + _string(library or LIBRARY)))
        chunk_indexes = _write_chunks(out, streams, merged, definitions.records, compression)
        _write_summary(out, definitions, chunk_indexes, counts, start, end,
                       _yaml_text(metadata['rosbag2_bagfile_information']).strip())
    staged = directory / 'metadata.yaml.tmp'
    staged.write_text(_yaml_text(metadata), 'utf8')
    staged.replace(directory / 'metadata.yaml')


def _write_summary(out: _Output, definitions: _Definitions, chunk_indexes: Sequence[bytes],
                   counts: Sequence[int], start: int, end: int, serialized_metadata: str) -> None:
    """Metadata, DataEnd, the summary section (as rosbags orders it) and the Footer."""
    entry = _string('serialized_metadata') + _string(serialized_metadata)
    metadata_start = out.write(_record(_METADATA, _string('rosbag2') + _u32(len(entry)) + entry))
    metadata_end = out.write(_record(_DATA_END, _u32(0)))
    schema_start = out.write(*definitions.schemas) if definitions.schemas else out.pos
    channel_start = out.write(*definitions.channels) if definitions.channels else out.pos
    chunk_start = out.pos
    for body in chunk_indexes:
        out.write(_record(_CHUNK_INDEX, body))
    metadata_index_start = out.write(_record(_METADATA_INDEX, _u64(metadata_start)
                                             + _u64(metadata_end - metadata_start) + _string('rosbag2')))
    per_channel = b''.join(_u16(cid) + _u64(count) for cid, count in enumerate(counts, start=1))
    statistics_start = out.write(_record(_STATISTICS, _u64(sum(counts)) + _u16(len(definitions.schemas))
                                         + _u32(len(counts)) + _u32(0) + _u32(1) + _u32(len(chunk_indexes))
                                         + _u64(start) + _u64(end) + _u32(len(per_channel)) + per_channel))
    offsets_start = out.pos
    groups = [(_SCHEMA, schema_start, channel_start), (_CHANNEL, channel_start, chunk_start),
              (_CHUNK_INDEX, chunk_start, metadata_index_start),
              (_METADATA_INDEX, metadata_index_start, statistics_start),
              (_STATISTICS, statistics_start, offsets_start)]
    for opcode, begin, stop in groups:
        if begin != stop or opcode in (_METADATA_INDEX, _STATISTICS):
            out.write(_record(_SUMMARY_OFFSET, bytes([opcode]) + _u64(begin) + _u64(stop - begin)))
    out.write(_record(_FOOTER, _u64(schema_start) + _u64(offsets_start) + _u32(0)), MAGIC)


# ------------------------------------------------------------------------------------------ reading


class Channel(NamedTuple):
    """A Channel record: id, topic, schema (message type) name, message encoding, metadata map bytes."""

    id: int
    topic: str
    schema: str
    encoding: str
    metadata: bytes


class _ChunkIndex(NamedTuple):
    start_time: int
    end_time: int
    offset: int  # of the Chunk record in the file
    length: int  # of the Chunk record, opcode and length included
    index_offsets: dict[int, int]  # channel id -> offset of its MessageIndex record in the file
    index_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int


@dataclass(frozen=True)
class Summary:
    """The summary section of an indexed .mcap: channels by id, chunk indexes, statistics' counts."""

    path: Path
    channels: dict[int, Channel]
    chunks: list[_ChunkIndex]
    message_counts: dict[int, int] | None  # Statistics' per-channel counts (None: no Statistics)


class _Body:
    """Cursor over one record body (little-endian fields, u32-prefixed strings)."""

    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def take(self, fmt: str) -> tuple:
        values = struct.unpack_from(fmt, self.data, self.pos)
        self.pos += struct.calcsize(fmt)
        return values

    def bytes(self) -> bytes:
        (size,) = self.take('<I')
        if self.pos + size > len(self.data):
            raise ValueError('field past the end of its record')
        self.pos += size
        return self.data[self.pos - size:self.pos]

    def string(self) -> str:
        return self.bytes().decode()


def _records(data: bytes) -> Iterator[tuple[int, bytes]]:
    pos = 0
    while pos < len(data):
        opcode, length = data[pos], int.from_bytes(data[pos + 1:pos + 9], 'little')
        if pos + 9 + length > len(data):
            raise ValueError('record past the end of the summary')
        yield opcode, data[pos + 9:pos + 9 + length]
        pos += 9 + length


def _chunk_index(body: _Body) -> _ChunkIndex:
    start_time, end_time, offset, length = body.take('<QQQQ')
    entries = body.bytes()
    index_offsets = dict(struct.iter_unpack('<HQ', entries))
    (index_length,) = body.take('<Q')
    compression = body.string()
    compressed_size, uncompressed_size = body.take('<QQ')
    return _ChunkIndex(start_time, end_time, offset, length, index_offsets, index_length, compression,
                       compressed_size, uncompressed_size)


def read_summary(path: Path) -> Summary | None:
    """The summary of an indexed rosbag2 .mcap file, or None (no summary / chunk index, unreadable)."""
    try:
        with path.open('rb') as fh:
            return _read_summary(path, fh)
    except _READ_ERRORS as err:
        _log.debug('%s: summary not usable for bulk reading (%s)', path, err)
        return None


def _read_summary(path: Path, fh: BinaryIO) -> Summary | None:
    size = fh.seek(0, 2)
    fh.seek(0)
    if size < 2 * len(MAGIC) + _FOOTER_BYTES or fh.read(len(MAGIC)) != MAGIC:
        return None
    fh.seek(size - _FOOTER_BYTES)
    footer = fh.read(_FOOTER_BYTES)
    if footer[:9] != bytes([_FOOTER]) + _u64(20) or footer[-len(MAGIC):] != MAGIC:
        return None
    summary_start, _, summary_crc = struct.unpack_from('<QQI', footer, 9)
    if not len(MAGIC) < summary_start <= size - _FOOTER_BYTES:
        return None
    fh.seek(summary_start)
    data = fh.read(size - _FOOTER_BYTES - summary_start)
    if summary_crc and zlib.crc32(footer[:-len(MAGIC) - 4], zlib.crc32(data)) != summary_crc:
        return None
    schemas: dict[int, str] = {}
    channels: dict[int, Channel] = {}
    chunks: list[_ChunkIndex] = []
    counts: dict[int, int] | None = None
    for opcode, record in _records(data):
        body = _Body(record)
        if opcode == _SCHEMA:
            (schema_id,) = body.take('<H')
            schemas[schema_id] = body.string()
        elif opcode == _CHANNEL:
            channel_id, schema_id = body.take('<HH')
            topic, encoding = body.string(), body.string()
            channels[channel_id] = Channel(channel_id, topic, schemas.get(schema_id, '__schemaless__'),
                                           encoding, body.bytes())
        elif opcode == _CHUNK_INDEX:
            chunks.append(_chunk_index(body))
        elif opcode == _STATISTICS:
            body.take('<QHIIIIQQ')
            counts = dict(struct.iter_unpack('<HQ', body.bytes()))
    if not chunks:
        return None
    return Summary(path, channels, sorted(chunks, key=lambda c: c.offset), counts)


#: The largest chunk a reader is asked to decompress (rosbag2 writes 768 KiB; ours 1 MiB).
MAX_CHUNK_BYTES = 2**28


def structure_problem(path: Path) -> str | None:
    """What, in an .mcap file with a footer, would make a reader read or allocate past the file: a record
    longer than what is left of its section, a chunk whose sizes exceed its record (or MAX_CHUNK_BYTES),
    a summary index pointing anywhere but at a record of its kind. None when the layout is sound.

    rosbags trusts every length it reads (a 9-byte change in a length field has it allocate terabytes);
    this reads only the 9-byte record headers (and each chunk's sizes), so it costs a few reads per chunk.
    """
    try:
        with path.open('rb') as fh:
            return _structure_problem(fh)
    except (OSError, struct.error, ValueError) as err:  # what a damaged summary gives the parsers here
        return f'its layout cannot be read ({err})'


def _structure_problem(fh: BinaryIO) -> str | None:
    size = fh.seek(0, 2)
    if size < 2 * len(MAGIC) + _FOOTER_BYTES:
        return None  # too short for anything: the reader says what it is
    fh.seek(size - _FOOTER_BYTES)
    footer = fh.read(_FOOTER_BYTES)
    if footer[:9] != bytes([_FOOTER]) + _u64(20) or footer[-len(MAGIC):] != MAGIC:
        return None  # no footer: read by a scan of a salvaged copy (``reader._salvage_mcap``)
    (summary_start,) = struct.unpack_from('<Q', footer, 9)
    data_end = summary_start if summary_start else size - _FOOTER_BYTES
    if summary_start and not len(MAGIC) < summary_start <= size - _FOOTER_BYTES:
        return f'the footer puts the summary at byte {summary_start}, outside the file ({size} bytes)'
    records, problem = _top_level_records(fh, len(MAGIC), data_end)
    if problem or not summary_start:
        return problem
    return _summary_problem(fh, summary_start, size - _FOOTER_BYTES, records)


def _top_level_records(fh: BinaryIO, start: int, end: int) -> tuple[dict[int, tuple[int, int]], str | None]:
    """Offset -> (opcode, length) of the records from ``start`` to ``end``, or the first that overruns."""
    records: dict[int, tuple[int, int]] = {}
    pos = start
    while pos + 9 <= end:
        fh.seek(pos)
        opcode, length = struct.unpack('<BQ', fh.read(9))
        if pos + 9 + length > end:
            return records, f'the record at byte {pos} claims {length} bytes, past the end of its ' \
                            f'section at byte {end}'
        if opcode == _CHUNK:
            problem = _chunk_problem(fh, pos, length)
            if problem:
                return records, problem
        records[pos] = (opcode, length)
        pos += 9 + length
        if opcode == _DATA_END:
            break
    return records, None


def _chunk_problem(fh: BinaryIO, pos: int, length: int) -> str | None:
    if length < 40:
        return f'the chunk at byte {pos} is {length} bytes, too short for its header'
    _, _, uncompressed, _, name_length = struct.unpack('<QQQII', fh.read(32))
    if name_length > length - 40:
        return f'the chunk at byte {pos} names a compression of {name_length} bytes'
    fh.seek(name_length, 1)
    (compressed,) = struct.unpack('<Q', fh.read(8))
    if compressed > length - 40 - name_length or uncompressed > MAX_CHUNK_BYTES:
        return (f'the chunk at byte {pos} claims {compressed} compressed / {uncompressed} uncompressed bytes '
                f'in a record of {length}')
    return None


def _summary_problem(fh: BinaryIO, start: int, end: int, records: dict[int, tuple[int, int]]) -> str | None:
    fh.seek(start)
    for opcode, body in _records(fh.read(end - start)):
        if opcode == _CHUNK_INDEX:
            chunk = _chunk_index(_Body(body))
            if records.get(chunk.offset) != (_CHUNK, chunk.length - 9):
                return (f'a chunk index points at byte {chunk.offset}, where no chunk of {chunk.length} '
                        'bytes starts')
            if chunk.compressed_size > chunk.length or chunk.uncompressed_size > MAX_CHUNK_BYTES:
                return f'the chunk index of byte {chunk.offset} claims sizes beyond its chunk'
            for offset in chunk.index_offsets.values():
                if records.get(offset, (None,))[0] != _MESSAGE_INDEX:
                    return f'a chunk index points at byte {offset}, where no message index starts'
        elif opcode == _METADATA_INDEX:
            offset, length = struct.unpack_from('<QQ', body)
            if records.get(offset) != (_METADATA, length - 9):
                return f'a metadata index points at byte {offset}, where no metadata of {length} bytes starts'
    return None


def read_custom_data(path: Path) -> dict[str, str] | None:
    """The custom_data of the rosbag2 metadata an indexed .mcap file carries (its 'rosbag2' Metadata
    record, found through the summary's MetadataIndex), or None (no summary, no such record, unreadable).
    """
    try:
        with path.open('rb') as fh:
            return _read_custom_data(fh)
    except _READ_ERRORS + (UnicodeDecodeError, YAMLError) as err:
        _log.debug('%s: no rosbag2 metadata (%s)', path, err)
        return None


def _read_custom_data(fh: BinaryIO) -> dict[str, str] | None:
    size = fh.seek(0, 2)
    if size < 2 * len(MAGIC) + _FOOTER_BYTES:
        return None
    fh.seek(size - _FOOTER_BYTES)
    footer = fh.read(_FOOTER_BYTES)
    if footer[:9] != bytes([_FOOTER]) + _u64(20) or footer[-len(MAGIC):] != MAGIC:
        return None
    (summary_start,) = struct.unpack_from('<Q', footer, 9)
    if not len(MAGIC) < summary_start <= size - _FOOTER_BYTES or size - summary_start > 2**26:
        return None
    fh.seek(summary_start)
    for opcode, record in _records(fh.read(size - _FOOTER_BYTES - summary_start)):
        if opcode != _METADATA_INDEX:
            continue
        body = _Body(record)
        offset, length = body.take('<QQ')
        if body.string() != 'rosbag2' or length > 2**24:
            continue
        fh.seek(offset)
        data = fh.read(length)
        if len(data) < 9 or data[0] != _METADATA:
            return None
        metadata = _Body(data[9:])
        metadata.string()  # the record's name
        entries = _Body(metadata.bytes())
        while entries.pos < len(entries.data):
            key, value = entries.string(), entries.string()
            if key == 'serialized_metadata':
                info = YAML(typ='safe').load(value)
                custom = info.get('custom_data') if isinstance(info, dict) else None
                return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}
    return None


def _chunk_data(fh: BinaryIO, chunk: _ChunkIndex) -> np.ndarray | None:
    """The decompressed records of one chunk, checked against its index and CRC; None if they differ."""
    fh.seek(chunk.offset)
    head = fh.read(9 + 28)
    opcode, length, _, _, uncompressed_size, crc = struct.unpack('<BQQQQI', head)
    if opcode != _CHUNK or 9 + length != chunk.length or uncompressed_size != chunk.uncompressed_size:
        return None
    (compression_length,) = struct.unpack('<I', fh.read(4))
    compression = fh.read(compression_length).decode()
    (compressed_size,) = struct.unpack('<Q', fh.read(8))
    if compression != chunk.compression or compressed_size != chunk.compressed_size:
        return None
    if compression not in _DECOMPRESS or 37 + 4 + compression_length + 8 + compressed_size > 9 + length:
        return None
    compressed = fh.read(compressed_size)
    if len(compressed) != compressed_size:
        return None
    raw = _DECOMPRESS[compression](compressed)
    if len(raw) != uncompressed_size or (crc and zlib.crc32(raw) != crc):
        return None
    return np.frombuffer(raw, dtype=np.uint8)


def _index_entries(region: bytes, region_start: int, offset: int, channel_id: int) -> np.ndarray | None:
    """The (log_time, offset) entries of one MessageIndex record; None if it is not that channel's."""
    at = offset - region_start
    if at < 0 or at + 15 > len(region):
        return None
    opcode, length, cid, size = struct.unpack_from('<BQHI', region, at)
    if opcode != _MESSAGE_INDEX or cid != channel_id or size % 16 or 6 + size > length \
            or at + 9 + length > len(region):
        return None
    return np.frombuffer(region, dtype=_INDEX_ENTRY, count=size // 16, offset=at + 15)


def _gather(buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """buf[starts[i]:starts[i] + lengths[i]] for every i, joined: one copy, no Python loop per slice."""
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, dtype=np.uint8)
    if np.all(lengths == lengths[0]):  # the usual case: one fixed layout
        return _window(buf, int(lengths[0]))[starts].reshape(-1)
    out_starts = np.cumsum(lengths) - lengths
    sizes = np.unique(lengths)
    if len(sizes) > 16:  # many sizes: index every byte
        return buf[np.repeat(starts - out_starts, lengths) + np.arange(total)]
    out = np.empty(total, dtype=np.uint8)
    for size in sizes[sizes > 0].tolist():
        mine = lengths == size
        _window(out, size, writeable=True)[out_starts[mine]] = _window(buf, size)[starts[mine]]
    return out


class _Part(NamedTuple):
    log_times: np.ndarray  # (n,) int64
    data: np.ndarray  # joined payloads
    lengths: np.ndarray  # (n,) int64


def _chunk_parts(data: np.ndarray, entries: dict[int, np.ndarray],
                 groups: Sequence[Collection[int]]) -> list[_Part] | None:
    """Each group's messages of one chunk in (log time, offset) order; None if a record disagrees."""
    heads: dict[int, np.ndarray] = {}
    for cid, entry in entries.items():
        offsets = entry['offset']
        if len(offsets) and int(offsets.max()) + MESSAGE_HEADER.itemsize > len(data):
            return None
        head = _window(data, MESSAGE_HEADER.itemsize)[offsets.astype(np.int64)].view(MESSAGE_HEADER)[:, 0]
        ends = offsets + 9 + head['length']  # uint64: no overflow below the checks' bounds
        if np.any(head['opcode'] != _MESSAGE) or np.any(head['channel'] != cid) \
                or np.any(head['log_time'] != entry['log_time']) or np.any(head['length'] < 22) \
                or np.any(head['length'] > len(data)) or np.any(ends > len(data)) \
                or np.any(entry['log_time'] > _NO_TIME):
            return None
        heads[cid] = head
    parts = []
    for group in groups:
        mine = [cid for cid in group if cid in entries]
        if not mine:
            parts.append(_Part(np.zeros(0, np.int64), np.zeros(0, np.uint8), np.zeros(0, np.int64)))
            continue
        offsets = np.concatenate([entries[cid]['offset'] for cid in mine]).astype(np.int64)
        log_times = np.concatenate([entries[cid]['log_time'] for cid in mine]).astype(np.int64)
        lengths = np.concatenate([heads[cid]['length'] for cid in mine]).astype(np.int64) - 22
        order = np.lexsort((offsets, log_times))  # rosbags: stable sort by log time of the chunk's records
        parts.append(_Part(log_times[order],
                           _gather(data, offsets[order] + MESSAGE_HEADER.itemsize, lengths[order]),
                           lengths[order]))
    return parts


Messages = tuple[np.ndarray, JoinedPayloads]  # (N,) int64 record times (ns), the N payloads


def read_messages(summary: Summary, groups: Sequence[Collection[int]],
                  progress: Callable[[int], None] | None = None) -> list[Messages] | None:
    """(record times (N,) int64 ns, payloads) of the messages of each group of channel ids, or None.

    Order within a group: by log time, then position in the file (what rosbags yields). ``progress(n)``
    is called after each chunk with the number of wanted messages in it. None: the file is not what the
    summary says, or is laid out in a way this does not read (see module docstring).
    """
    try:
        with summary.path.open('rb') as fh:
            return _read_messages(fh, summary, groups, progress)
    except _READ_ERRORS as err:
        _log.debug('%s: not read in bulk (%s)', summary.path, err)
        return None


def _read_messages(fh: BinaryIO, summary: Summary, groups: Sequence[Collection[int]],
                   progress: Callable[[int], None] | None) -> list[Messages] | None:
    wanted = set().union(*groups) if groups else set()
    found = dict.fromkeys(wanted, 0)
    parts: list[list[_Part]] = [[] for _ in groups]
    for chunk in summary.chunks:
        if chunk.uncompressed_size and not chunk.index_offsets:
            return None  # messages without an index: only a scan finds them
        here = sorted(wanted & chunk.index_offsets.keys())
        if not here:
            continue
        region_start = chunk.offset + chunk.length
        fh.seek(region_start)
        region = fh.read(chunk.index_length)
        listed = {cid: _index_entries(region, region_start, chunk.index_offsets[cid], cid) for cid in here}
        if any(e is None for e in listed.values()):
            return None
        entries = {cid: e for cid, e in listed.items() if e is not None and len(e)}
        if not entries:
            continue
        data = _chunk_data(fh, chunk)
        chunk_parts = None if data is None else _chunk_parts(data, entries, groups)
        if chunk_parts is None:
            return None
        for group_parts, part in zip(parts, chunk_parts, strict=True):
            group_parts.append(part)
        for cid, e in entries.items():
            found[cid] += len(e)
        if progress is not None:
            progress(sum(len(e) for e in entries.values()))
    if summary.message_counts is not None and any(
            summary.message_counts.get(cid, 0) != count for cid, count in found.items()):
        return None  # messages the indexes do not list (or the other way round)
    return [_joined_in_order(group_parts) for group_parts in parts]


def _joined_in_order(parts: Sequence[_Part]) -> Messages:
    """The chunks' parts (in file order) as one sequence by log time (stable: ties keep file order)."""
    log_times = np.concatenate([p.log_times for p in parts] + [np.zeros(0, np.int64)])
    lengths = np.concatenate([p.lengths for p in parts] + [np.zeros(0, np.int64)])
    data = np.concatenate([p.data for p in parts] + [np.zeros(0, np.uint8)])
    if np.any(np.diff(log_times) < 0):  # chunks overlapping in time: merge as rosbags' heapq.merge does
        order = np.argsort(log_times, kind='stable')
        starts = np.cumsum(lengths) - lengths
        data = _gather(data, starts[order], lengths[order])
        log_times, lengths = log_times[order], lengths[order]
    return log_times, JoinedPayloads(data, lengths)
