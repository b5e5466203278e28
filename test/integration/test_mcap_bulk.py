"""Bulk MCAP storage (bagio.mcap_bulk): rosbags' file byte for byte, validated by the independent `mcap`
reader, read back exactly as rosbags reads it, and the rosbags path wherever the bulk one does not apply."""

from __future__ import annotations

import shutil
from dataclasses import replace
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Chunk, MessageIndex
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapLibWriter
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from flight_state_estimator.bagio import (
    bulk,
    mcap_bulk,
    read_flight,
    read_output,
    write_input_bag,
    write_output,
)
from flight_state_estimator.bagio import messages as m
from flight_state_estimator.bagio import reader as bag_reader
from flight_state_estimator.bagio import topics as bag_topics
from flight_state_estimator.bagio import writer as bag_writer
from flight_state_estimator.bagio.encoding import encode_imu, encode_pose, encode_vector3
from flight_state_estimator.bagio.stamps import seconds_to_ns
from flight_state_estimator.core.records import FlightRecord, SourceSeries
from flight_state_estimator.errors import BagError

from .test_bagio import leftovers, make_outputs, make_record

ROSBAGS_LIBRARY = f'rosbags-{version("rosbags")}'


@pytest.fixture
def bulk_writes(monkeypatch):
    """Paths the bulk writer wrote (its Header names rosbags, so files can be compared byte for byte)."""
    monkeypatch.setattr(mcap_bulk, 'LIBRARY', ROSBAGS_LIBRARY)
    written = []
    real = mcap_bulk.write_bag

    def spy(directory, *args, **kwargs):
        written.append(directory.name)
        return real(directory, *args, **kwargs)

    monkeypatch.setattr(mcap_bulk, 'write_bag', spy)
    return written


def _per_message_writer(monkeypatch):
    """From now on every bag is written through rosbags' Writer (the reference)."""
    monkeypatch.setattr(bag_writer, '_bulk_streams', lambda streams: None)


def _files(bag: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(bag.iterdir())}


def _as_written_by(bag: Path, name: str) -> dict[str, bytes]:
    """The files of ``bag`` as they would be named in a bag directory called ``name``."""
    return {f.replace(bag.name, name): data.replace(f'{bag.name}.mcap'.encode(), f'{name}.mcap'.encode())
            for f, data in _files(bag).items()}


def _sources(t0: float, n: int) -> tuple[SourceSeries, ...]:
    t = t0 + 0.005 + np.arange(n) * 0.1  # ties and interleaving with the IMU stamps
    ramp = np.linspace(0.0, 1.0, n)
    cov = np.tile(np.diag([4.0, 4.0, 9.0]), (n, 1, 1))
    return (SourceSeries('gnss', 'navsatfix', '/gnss/fix', t,
                         {'latitude': 47.0 + 1e-5 * ramp, 'longitude': 8.0 + 1e-5 * ramp,
                          'altitude': 400 + ramp, 'status': np.zeros(n), 'position_covariance': cov,
                          'covariance_known': np.ones(n)}),
            SourceSeries('baro', 'baro', '/baro', t.copy(), {'fluid_pressure': 95000.0 + ramp}))


def _imu_record(n: int) -> FlightRecord:
    record = make_record(n=n, imu_orientation=True)
    return replace(record, sources=_sources(float(record.imu.t[0]), n // 10))


# ------------------------------------------------------------------------------- writing: rosbags' bytes


@pytest.mark.parametrize('kind', ['output', 'output without wind', 'output uncompressed',
                                  'input with sources', 'one message'])
def test_the_bulk_writer_writes_rosbags_file_byte_for_byte(tmp_path, monkeypatch, bulk_writes, kind):
    def write(path):
        if kind.startswith('output'):  # odometry + tf: ~3 MB, 3 chunks; zstd chunks unless uncompressed
            write_output(path, make_outputs(n=3000, wind=kind != 'output without wind'),
                         compression='none' if kind == 'output uncompressed' else 'zstd')
        elif kind == 'input with sources':
            write_input_bag(path, _imu_record(6000))
        else:
            write_input_bag(path, make_record(n=1, air=False, positions=False))

    write(tmp_path / 'fast')
    assert bulk_writes == ['fast']
    _per_message_writer(monkeypatch)
    write(tmp_path / 'slow')
    assert bulk_writes == ['fast']
    fast, slow = _as_written_by(tmp_path / 'fast', 'slow'), _files(tmp_path / 'slow')
    assert fast.keys() == slow.keys() == {'metadata.yaml', 'slow.mcap'}
    assert fast['metadata.yaml'] == slow['metadata.yaml']
    assert len(fast['slow.mcap']) == len(slow['slow.mcap']) and fast['slow.mcap'] == slow['slow.mcap']


def _listed_vector3(t: np.ndarray, frame_ids: list[str]):
    """Vector3Stamped payloads of varying length (frame ids), as the writer holds irregular messages."""
    msgs = encode_vector3(t, np.arange(3 * len(t), dtype=float).reshape(-1, 3), 'x')
    out = []
    for (ns, raw), frame in zip(msgs, frame_ids, strict=True):
        msg = m.TYPESTORE.deserialize_cdr(raw, m.VECTOR3_STAMPED)
        msg.header.frame_id = frame
        out.append((ns, bytes(m.TYPESTORE.serialize_cdr(msg, m.VECTOR3_STAMPED))))
    return bag_writer._Listed(out)


@pytest.mark.parametrize('case', ['irregular payloads over several chunks', 'an empty stream', 'no message'])
def test_byte_for_byte_also_for_irregular_empty_and_tied_streams(tmp_path, monkeypatch, bulk_writes, case):
    n = 5000
    t = 10.0 + np.arange(n) * 0.01
    record = make_record(n=n)

    def streams():
        imu = bulk.encode_imu(record.imu, 'base_link')
        if case == 'no message':
            return [bag_writer._Stream('/empty', m.VECTOR3_STAMPED, bag_writer._Listed([]))]
        if case == 'an empty stream':
            return [bag_writer._Stream('/empty', m.VECTOR3_STAMPED, bag_writer._Listed([])),
                    bag_writer._Stream('/imu', m.IMU, imu)]
        frames = ['f' * (i % 23) for i in range(n)]  # 23 payload sizes: the gather's general paths
        return [bag_writer._Stream('/v', m.VECTOR3_STAMPED, _listed_vector3(t, frames)),
                bag_writer._Stream('/imu', m.IMU, imu),  # the same stamps as /v: ties keep stream order
                bag_writer._Stream('/v2', m.VECTOR3_STAMPED, _listed_vector3(t[::7], frames[::7]))]

    bag_writer._write_bag(tmp_path / 'fast', streams(), storage='mcap', overwrite=False)
    _per_message_writer(monkeypatch)
    bag_writer._write_bag(tmp_path / 'slow', streams(), storage='mcap', overwrite=False)
    assert bulk_writes == ['fast']
    assert _as_written_by(tmp_path / 'fast', 'slow') == _files(tmp_path / 'slow')


def test_bulk_written_bag_reads_in_rosbags_like_the_rosbags_written_one(tmp_path, monkeypatch, bulk_writes):
    record = _imu_record(3000)
    write_input_bag(tmp_path / 'fast', record)
    _per_message_writer(monkeypatch)
    write_input_bag(tmp_path / 'slow', record)

    def content(path):
        with AnyReader([path], default_typestore=m.TYPESTORE) as reader:
            connections = [(c.id, c.topic, c.msgtype, c.msgdef, c.digest, c.msgcount, c.ext)
                           for c in reader.connections]
            messages = [(c.id, ns, bytes(raw)) for c, ns, raw in reader.messages()]
            return connections, messages, reader.start_time, reader.end_time

    fast, slow = content(tmp_path / 'fast'), content(tmp_path / 'slow')
    listed = sum(len(s.t) for s in (record.imu, record.pose, record.air_data, *record.sources))
    assert fast == slow and len(fast[1]) == listed == 4500


# ----------------------------------------------------------------------- the independent `mcap` library


def test_the_independent_mcap_reader_validates_the_bulk_written_file(tmp_path):
    outputs = make_outputs(n=4000)
    write_output(tmp_path / 'out', outputs, compression='none')  # the raw chunk layout is checked below
    path = tmp_path / 'out' / 'out.mcap'
    with AnyReader([tmp_path / 'out'], default_typestore=m.TYPESTORE) as reader:
        expected = [(c.topic, ns, bytes(raw)) for c, ns, raw in reader.messages()]
    with path.open('rb') as fh:
        seeking = SeekingReader(fh, validate_crcs=True)
        summary = seeking.get_summary()
        by_index = [(ch.topic, msg.log_time, bytes(msg.data))
                    for _, ch, msg in seeking.iter_messages(log_time_order=True)]
        header = seeking.get_header()
    assert header.profile == 'ros2' and header.library == mcap_bulk.LIBRARY
    assert by_index == expected and len(expected) == 2 * 4000 + 800 + 6
    with path.open('rb') as fh:
        scanned = [(ch.topic, msg.log_time, bytes(msg.data))
                   for _, ch, msg in NonSeekingReader(fh, validate_crcs=True).iter_messages()]
    assert scanned == expected  # written in record-time order
    stats = summary.statistics
    assert stats.message_count == len(expected) and stats.chunk_count == len(summary.chunk_indexes) > 3
    assert {summary.channels[c].topic: n for c, n in stats.channel_message_counts.items()} == {
        '/fse/odometry': 4000, '/tf': 4000, '/fse/wind': 800, '/fse/bias/accel': 1, '/fse/bias/gyro': 1,
        '/fse/bias/attitude': 1, '/fse/bias/imu': 1, '/fse/path': 1, '/fse/parameters': 1}
    schemas = {s.name: s for s in summary.schemas.values()}
    assert schemas[m.ODOMETRY].encoding == 'ros2msg'
    assert schemas[m.ODOMETRY].data.decode() == m.TYPESTORE.generate_msgdef(m.ODOMETRY, ros_version=2)[0]
    assert all(ch.message_encoding == 'cdr' for ch in summary.channels.values())
    durability = {ch.topic: yaml.safe_load(ch.metadata['offered_qos_profiles'])[0]['durability']
                  for ch in summary.channels.values()}
    assert {t for t, d in durability.items() if d == 'transient_local'} == {
        '/fse/bias/accel', '/fse/bias/gyro', '/fse/bias/attitude', '/fse/bias/imu', '/fse/path',
        '/fse/parameters'}
    _assert_message_indexes_point_at_their_messages(path, summary)


def _assert_message_indexes_point_at_their_messages(path: Path, summary) -> None:
    """Every MessageIndex entry names a Message record of its channel and log time in its chunk, and the
    summary's ChunkIndex records give each chunk's offset and its message index offsets."""
    chunk_at = {c.chunk_start_offset: c for c in summary.chunk_indexes}
    with path.open('rb') as fh:
        data = fh.read()
    chunk, listed = None, 0
    with path.open('rb') as fh:
        for record in StreamReader(fh, emit_chunks=True, validate_crcs=True).records:
            if isinstance(record, Chunk):
                chunk = record
            elif isinstance(record, MessageIndex):
                assert chunk is not None
                for log_time, offset in record.records:
                    assert chunk.data[offset] == 0x05
                    channel = int.from_bytes(chunk.data[offset + 9:offset + 11], 'little')
                    stamp = int.from_bytes(chunk.data[offset + 15:offset + 23], 'little')
                    assert (channel, stamp) == (record.channel_id, log_time)
                    listed += 1
    assert listed == summary.statistics.message_count
    for start, index in chunk_at.items():
        assert data[start] == 0x06 and index.compression == ''
        for channel, offset in index.message_index_offsets.items():
            assert data[offset] == 0x07 and int.from_bytes(data[offset + 9:offset + 11], 'little') == channel


# ------------------------------------------------------------------------------ reading: rosbags' result


QOS = Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE, QosTime(0, 0),
          QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)


def _messages(n: int, seed: int):
    """(topic, msgtype, record ns, payload): frame ids of 30 lengths, record times out of order and tied."""
    rng = np.random.default_rng(seed)
    record = make_record(n=n, imu_orientation=True)
    out = []
    for i, (ns, raw) in enumerate(encode_imu(record.imu, 'base_link')):
        msg = m.TYPESTORE.deserialize_cdr(raw, m.IMU)
        msg.header.frame_id = 'imu' + 'x' * (i % 30)
        out.append(('/imu', m.IMU, ns + int(rng.integers(-3, 3)) * 10_000_000, bytes(
            m.TYPESTORE.serialize_cdr(msg, m.IMU))))
    for ns, raw in encode_vector3(record.air_data.t, record.air_data.velocity, 'base_link'):
        out.append(('/air_data', m.VECTOR3_STAMPED, ns, bytes(raw)))
    for ns, raw in encode_pose(record.pose, 'map'):
        out.append(('/pose', m.POSE_STAMPED, ns, bytes(raw)))
    return out


def _rosbags_bag(path: Path, messages, *, zstd_chunks: bool = False) -> None:
    """Written by rosbags, in the given order; /imu on two connections (QoS differ) alternately."""
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if zstd_chunks:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        connections = {}
        for topic, msgtype, _, _ in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=m.TYPESTORE)
        second = writer.add_connection('/imu', m.IMU, typestore=m.TYPESTORE, offered_qos_profiles=[QOS])
        for i, (topic, _, ns, raw) in enumerate(messages):
            writer.write(second if topic == '/imu' and i % 3 == 0 else connections[topic], ns, raw)


def _library_mcap(path: Path, messages, *, compression, chunk_size: int = 64 * 1024,
                  index_types=IndexType.ALL, use_chunking: bool = True) -> None:
    """A bare .mcap written by the `mcap` library (chunk CRCs on)."""
    with path.open('wb') as fh:
        writer = McapLibWriter(fh, chunk_size=chunk_size, compression=compression, index_types=index_types,
                               use_chunking=use_chunking)
        writer.start(profile='ros2', library='test')
        channels = {}
        for topic, msgtype, _, _ in messages:
            if topic not in channels:
                msgdef = m.TYPESTORE.generate_msgdef(msgtype, ros_version=2)[0]
                schema = writer.register_schema(msgtype, 'ros2msg', msgdef.encode())
                channels[topic] = writer.register_channel(topic, 'cdr', schema, {'offered_qos_profiles': ''})
        for topic, _, ns, raw in messages:
            writer.add_message(channels[topic], ns, raw, ns)
        writer.finish()


BAGS = {
    'rosbags, uncompressed': lambda path, msgs: _rosbags_bag(path, msgs),
    'rosbags, zstd chunks': lambda path, msgs: _rosbags_bag(path, msgs, zstd_chunks=True),
    'mcap library, lz4, CRCs': lambda path, msgs: _library_mcap(path.with_suffix('.mcap'), msgs,
                                                                compression=CompressionType.LZ4),
    'mcap library, zstd, CRCs': lambda path, msgs: _library_mcap(path.with_suffix('.mcap'), msgs,
                                                                 compression=CompressionType.ZSTD),
}


def _bag_path(path: Path) -> Path:
    return path if path.is_dir() else path.with_suffix('.mcap')


def _rosbags_read(path: Path, groups):
    """Per group of (topic, msgtype, QoS-or-None) selections: record times and payloads, by rosbags."""
    with AnyReader([path], default_typestore=m.TYPESTORE) as reader:
        out = []
        for group in groups:
            connections = _pick(reader, group)
            items = list(reader.messages(connections=connections)) if connections else []
            out.append(([ns for _, ns, _ in items], [bytes(raw) for _, _, raw in items]))
        return out


def _pick(reader, group):
    return [c for c in reader.connections if any(
        c.topic == topic and (qos is None or c.ext.offered_qos_profiles == qos) for topic, qos in group)]


def _bulk_read(path: Path, groups):
    with AnyReader([path], default_typestore=m.TYPESTORE) as reader:
        summary = bag_reader.bulk_mcap(reader, path, [])
        assert summary is not None
        connections = [c for c in reader.connections]
        counter = bag_topics.ReadCounter(sum(c.msgcount for c in connections), None)
        found = bag_topics.bulk_payloads(summary, connections, [_pick(reader, g) for g in groups], counter)
    assert found is not None
    return [(stamps.tolist(), list(payloads)) for stamps, payloads in found]


@pytest.mark.parametrize('name', list(BAGS))
def test_the_bulk_reader_returns_what_rosbags_returns(tmp_path, name):
    messages = _messages(4000, seed=3)
    BAGS[name](tmp_path / 'bag', messages)
    path = _bag_path(tmp_path / 'bag')
    groups = [[('/imu', None)], [('/air_data', None)], [('/pose', None)], [('/imu', []), ('/pose', None)]]
    if name.startswith('rosbags'):
        groups.append([('/imu', [QOS])])  # the second /imu connection alone
    written = [ns for topic, _, ns, _ in messages if topic == '/imu']
    assert written != sorted(written)  # chunks hold them out of order, and overlap in time
    summary = mcap_bulk.read_summary(path if path.is_file() else path / 'bag.mcap')
    compression = {'uncompressed': '', 'zstd chunks': 'zstd'}.get(name.split(', ')[1], name.split(', ')[1])
    assert {c.compression for c in summary.chunks} == {compression} and len(summary.chunks) >= 2
    overlapping = [a.end_time >= b.start_time for a, b in zip(summary.chunks, summary.chunks[1:])]
    assert any(overlapping)  # so the chunks' messages must be merged, not just joined
    expected = _rosbags_read(path, groups)
    assert len(expected[0][0]) == 4000 and expected[0][0] == sorted(written)
    assert _bulk_read(path, groups) == expected


def test_read_flight_and_read_output_give_the_rosbags_arrays_and_record_times(tmp_path, monkeypatch):
    messages = _messages(3000, seed=5)
    _rosbags_bag(tmp_path / 'in', messages)
    write_output(tmp_path / 'out', make_outputs(n=2000))

    def read_all():
        flights = [read_flight(tmp_path / 'in', need_pose=True, need_air_data=True, use_record_times=flag,
                               check=False) for flag in (False, True)]  # the stamps go back in record order
        return flights, read_output(tmp_path / 'out')

    def rosbags_storage_refused(*args, **kwargs):
        raise AssertionError('read through rosbags, not in bulk')

    with monkeypatch.context() as patch:
        patch.setattr(AnyReader, 'messages', rosbags_storage_refused)
        fast = read_all()
    monkeypatch.setattr(bag_reader, 'bulk_mcap', lambda *args: None)
    slow = read_all()
    for a, b in zip(fast[0], slow[0], strict=True):
        for key in ('imu', 'pose', 'air_data'):
            for field, value in vars(getattr(a, key)).items():
                expected = getattr(getattr(b, key), field)
                assert (value is None and expected is None) or np.array_equal(value, expected), (key, field)
    assert not np.array_equal(fast[0][0].imu.t, fast[0][1].imu.t)  # the record times differ from the stamps
    for field, value in vars(fast[1].odometry).items():
        assert np.array_equal(value, getattr(slow[1].odometry, field)), field
    assert np.array_equal(fast[1].wind.velocity, slow[1].wind.velocity)
    assert fast[1].parameters == slow[1].parameters and fast[1].summary == slow[1].summary


# ------------------------------------------------------------------------------------------- fallbacks


def test_bags_the_bulk_reader_does_not_take_are_read_through_rosbags(tmp_path):
    record = make_record(n=500)
    write_input_bag(tmp_path / 'sqlite', record, storage='sqlite3')
    write_input_bag(tmp_path / 'mcap', record)
    two_files = tmp_path / 'two_files'
    shutil.copytree(tmp_path / 'mcap', two_files)
    shutil.copy(two_files / 'mcap.mcap', two_files / 'copy.mcap')
    meta = yaml.safe_load((two_files / 'metadata.yaml').read_text())
    meta['rosbag2_bagfile_information']['relative_file_paths'] = ['mcap.mcap', 'copy.mcap']
    (two_files / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    messages = _messages(500, seed=1)
    in_order = sorted(messages, key=lambda item: item[2])  # unindexed: rosbags wants them in order
    _library_mcap(tmp_path / 'unchunked.mcap', in_order, compression=CompressionType.NONE, use_chunking=False)
    _library_mcap(tmp_path / 'no_message_index.mcap', messages, compression=CompressionType.NONE,
                  index_types=IndexType.CHUNK)
    for name in ('sqlite', 'two_files', 'unchunked.mcap'):
        with bag_reader.open_bag(tmp_path / name) as reader:
            assert bag_reader.bulk_mcap(reader, tmp_path / name, []) is None, name
    summary = mcap_bulk.read_summary(tmp_path / 'no_message_index.mcap')
    assert summary is not None and mcap_bulk.read_messages(summary, [{1}]) is None
    flight = read_flight(tmp_path / 'sqlite', need_pose=True, need_air_data=True)
    assert np.array_equal(flight.imu.angular_velocity, record.imu.angular_velocity)
    unchunked = read_flight(tmp_path / 'unchunked.mcap', need_pose=True, need_air_data=True, check=False)
    assert len(unchunked.imu.t) == 500


def test_a_salvaged_mcap_is_read_through_rosbags(tmp_path, monkeypatch):
    write_input_bag(tmp_path / 'cut', make_record(n=8000))  # three chunks
    path = tmp_path / 'cut' / 'cut.mcap'
    data = path.read_bytes()
    path.write_bytes(data[:len(data) * 2 // 3])
    calls = []
    real = bag_reader.bulk_mcap
    monkeypatch.setattr(bag_reader, 'bulk_mcap', lambda *args: calls.append(args[2]) or real(*args))
    flight = read_flight(tmp_path / 'cut', need_pose=False, need_air_data=False, check=False)
    assert [r.kind for r in calls[0]] == ['mcap_salvaged'] and [r.kind for r in flight.repairs] == [
        'mcap_salvaged']
    assert 0 < len(flight.imu.t) < 8000


def test_a_corrupt_chunk_is_left_to_rosbags_which_names_it(tmp_path):
    messages = _messages(2000, seed=2)
    _library_mcap(tmp_path / 'bad.mcap', messages, compression=CompressionType.NONE)
    data = bytearray((tmp_path / 'bad.mcap').read_bytes())
    summary = mcap_bulk.read_summary(tmp_path / 'bad.mcap')
    chunk = summary.chunks[1]
    data[chunk.offset + chunk.length - 100] ^= 0xFF  # a payload byte: only the chunk CRC tells
    (tmp_path / 'bad.mcap').write_bytes(bytes(data))
    assert mcap_bulk.read_messages(summary, [set(summary.channels)]) is None
    with pytest.raises(BagError, match=r'bad\.mcap: Chunk checksum mismatch'):
        read_flight(tmp_path / 'bad.mcap', need_pose=True, need_air_data=True)


def test_streams_with_decreasing_stamps_take_rosbags_writer(tmp_path, bulk_writes):
    record = make_record(n=300)
    t = record.imu.t.copy()
    t[[10, 20]] = t[[20, 10]]
    write_input_bag(tmp_path / 'unordered', replace(record, imu=replace(record.imu, t=t)), validate=False)
    write_input_bag(tmp_path / 'sqlite', record, storage='sqlite3')
    write_output(tmp_path / 'slow', make_outputs(), bulk=False)
    assert bulk_writes == []
    back = read_flight(tmp_path / 'unordered', need_pose=True, need_air_data=True, check=False)
    assert np.array_equal(seconds_to_ns(back.imu.t), np.sort(seconds_to_ns(t)))  # record time = stamp


@pytest.mark.parametrize('error', [OSError('No space left on device'), KeyboardInterrupt()])
def test_a_failure_in_the_bulk_writer_leaves_no_target_and_no_temporary(tmp_path, monkeypatch, error):
    real = mcap_bulk._build_chunk
    built = []

    def failing(*args):
        built.append(1)
        if len(built) == 2:
            raise error
        return real(*args)

    monkeypatch.setattr(mcap_bulk, '_build_chunk', failing)
    expected = BagError if isinstance(error, OSError) else KeyboardInterrupt
    with pytest.raises(expected, match='No space left on device' if expected is BagError else None):
        write_output(tmp_path / 'out', make_outputs(n=3000))
    assert len(built) == 2 and list(tmp_path.iterdir()) == [] and leftovers(tmp_path) == []
