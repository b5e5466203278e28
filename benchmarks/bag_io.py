#!/usr/bin/env python3
"""Bag I/O throughput: bulk numpy codecs and mcap storage against the per-message rosbags path.

Simulates a long flight (``gnss_ahrs`` by default: 200 Hz IMU, 10 Hz pose, 20 Hz air data) and a
synthetic estimate of it (odometry with covariances and /tf at every IMU sample, wind at the air-data
times), then, per storage, measures messages per second of

* write input bag  (``write_input_bag``: Imu, PoseStamped, Vector3Stamped)
* read input bag   (``read_flight``)
* write output bag (``write_output``: Odometry, TFMessage, Vector3Stamped, TwistWithCovarianceStamped,
  + 6 single messages: biases, bias Imu, Path, parameters; zstd chunks, the default)
* read output bag  (``read_output``: Odometry, Vector3Stamped, ...; /tf and /fse/path are not read)

and of the codecs alone on payloads in memory (decode: CDR -> arrays; encode: arrays -> CDR), once
the bulk way (``bagio.bulk`` codecs; for mcap also ``bagio.mcap_bulk`` storage) and once per message
(``bulk=False``: rosbags' serializer, reader and writer), best of ``--repeat``.

A second table isolates the mcap storage layer, payloads already encoded: rosbags' Writer (one
``write`` per message after the heapq merge) against ``mcap_bulk.write_bag``, rosbags'
``AnyReader.messages`` against the bulk reader (every topic of the bag), in MB/s and messages/s, next
to plain file I/O of the same number of bytes in 1 MiB blocks (write to a new file, no fsync, as the
bag writers; read of the bag just written, from the page cache): what the disk path allows here; and
the same write with fsync, the device's own speed.

A third table: the output bag with zstd chunks (``output_compression``, the default) against plain
chunks, bulk path: size, write and read time. The bag I/O figures of docs/performance.md come from:

    python benchmarks/bag_io.py --scenario long_flight --duration 3600
    python benchmarks/bag_io.py --duration 600 --storage mcap   # the compression table of a 10-min flight
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flight_state_estimator.bagio import (  # noqa: E402
    bulk,
    mcap_bulk,  # noqa: E402
    read_flight,
    read_output,
    write_input_bag,
    write_output,
)
from flight_state_estimator.bagio import messages as m  # noqa: E402
from flight_state_estimator.bagio import reader as bag_reader  # noqa: E402
from flight_state_estimator.bagio import topics as bag_topics  # noqa: E402
from flight_state_estimator.bagio import writer as bag_writer  # noqa: E402
from flight_state_estimator.bagio.decoding import decode_imu, decode_pose, decode_vector3
from flight_state_estimator.core.records import (  # noqa: E402
    BiasEstimate,
    OdometrySeries,
    OutputSeries,
    ParameterRow,
    WindSeries,
)
from flight_state_estimator.params.names import DEFAULT_FRAMES  # noqa: E402
from flight_state_estimator.sim.flight import simulate  # noqa: E402


def synthetic_outputs(record) -> OutputSeries:
    """An estimate-shaped OutputSeries of the record: odometry at IMU times, wind at air-data times."""
    rng = np.random.default_rng(1)
    n = len(record.imu.t)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    cov = np.broadcast_to(np.diag(rng.uniform(0.1, 1.0, 6)), (n, 6, 6))
    odometry = OdometrySeries(t=record.imu.t, position=rng.normal(size=(n, 3)), orientation=q,
                              velocity=rng.normal(size=(n, 3)), angular_velocity=record.imu.angular_velocity,
                              pose_covariance=cov, twist_covariance=cov)
    k = len(record.air_data.t)
    wind = WindSeries(t=record.air_data.t, velocity=rng.normal(size=(k, 3)),
                      covariance=np.broadcast_to(np.diag(rng.uniform(0.01, 0.1, 3)), (k, 3, 3)))
    z = np.zeros(3)
    biases = BiasEstimate(t=float(record.imu.t[-1]), accel=z, accel_std=z, gyro=z, gyro_std=z, attitude=z,
                          attitude_std=z)
    rows = [ParameterRow(f'accel_bias_{c}', 0.0, 0.0, 'm/s^2') for c in 'xyz']
    return OutputSeries(odometry=odometry, wind=wind, biases=biases, parameters=rows,
                        summary={'converged': True, 'message': 'synthetic'})


def best_of(repeat: int, run: Callable[[], object], setup: Callable[[], object] | None = None) -> float:
    """Shortest wall time of ``repeat`` runs, s (``setup`` before each, not timed; dirty pages synced)."""
    times = []
    for _ in range(repeat):
        if setup is not None:
            setup()
        os.sync()  # so one run's write-back does not slow the next
        started = time.perf_counter()
        run()
        times.append(time.perf_counter() - started)
    return min(times)


def codec_rows(record, outputs, repeat: int) -> list[tuple[str, int, float, float]]:
    """(operation, messages, per-message s, bulk s) of the codecs alone, payloads in memory."""
    frames = DEFAULT_FRAMES
    imu = [bytes(raw) for _, raw in bulk.encode_imu(record.imu, 'base_link')]
    pose = [bytes(raw) for _, raw in bulk.encode_pose(record.pose, 'map')]
    air_data = record.air_data
    air = [bytes(raw) for _, raw in bulk.encode_vector3(air_data.t, air_data.velocity, 'base_link')]
    ts = m.TYPESTORE

    def decode_slow():
        decode_imu(ts.deserialize_cdr(r, m.IMU) for r in imu)
        decode_pose(ts.deserialize_cdr(r, m.POSE_STAMPED) for r in pose)
        decode_vector3(ts.deserialize_cdr(r, m.VECTOR3_STAMPED) for r in air)

    def decode_fast():
        bulk.decode_imu(imu), bulk.decode_pose(pose), bulk.decode_vector3(air)

    def encode(codec):
        o, w = outputs.odometry, outputs.wind
        for items in (codec.encode_odometry(o, frames), codec.encode_tf(o, frames),
                      codec.encode_vector3(w.t, w.velocity, frames.map)):
            for _ in items:
                pass

    n_in = len(imu) + len(pose) + len(air)
    n_out = 2 * len(outputs.odometry.t) + len(outputs.wind.t)
    return [
        ('decode input messages (codec only)', n_in, best_of(repeat, decode_slow),
         best_of(repeat, decode_fast)),
        ('encode output messages (codec only)', n_out, best_of(repeat, lambda: encode(m)),
         best_of(repeat, lambda: encode(bulk))),
    ]


def bag_rows(record, outputs, storage: str, repeat: int, root: Path) -> list[tuple[str, int, float, float]]:
    """(operation, messages, per-message s, bulk s) through real bags of ``storage``."""
    n_in = len(record.imu.t) + len(record.pose.t) + len(record.air_data.t)
    n_out = 2 * len(outputs.odometry.t) + 2 * len(outputs.wind.t) + 6
    n_out_read = n_out - len(outputs.odometry.t) - 1  # /tf and the path are not read back
    times: dict[tuple[str, bool], float] = {}
    for flag in (False, True):
        inp, out = root / f'in_{storage}_{flag}', root / f'out_{storage}_{flag}'
        times['write_in', flag] = best_of(repeat, partial(write_input_bag, inp, record, storage=storage,
                                                          overwrite=True, bulk=flag))
        times['read_in', flag] = best_of(repeat, partial(read_flight, inp, need_pose=True, need_air_data=True,
                                                         bulk=flag))
        times['write_out', flag] = best_of(repeat, partial(write_output, out, outputs, storage=storage,
                                                           overwrite=True, bulk=flag))
        times['read_out', flag] = best_of(repeat, partial(read_output, out, bulk=flag))
    return [
        (f'{storage}: write input bag', n_in, times['write_in', False], times['write_in', True]),
        (f'{storage}: read input bag', n_in, times['read_in', False], times['read_in', True]),
        (f'{storage}: write output bag', n_out, times['write_out', False], times['write_out', True]),
        (f'{storage}: read output bag (no /tf)', n_out_read, times['read_out', False],
         times['read_out', True]),
    ]


class _Rows:
    """Payloads already encoded, as the bulk writer takes them (``mcap_bulk.FixedPayloads``)."""

    def __init__(self, rows: np.ndarray) -> None:
        self.array, self.itemsize = rows, rows.shape[1]

    def rows(self, begin: int, end: int) -> np.ndarray:
        return self.array[begin:end]


def _encoded_streams(outputs) -> list[mcap_bulk.Stream]:
    """The output bag's streams, every payload encoded beforehand (storage alone is timed)."""
    out = []
    for s in (bag_writer._Stream(*stream) for stream in bag_writer.output_streams(outputs)):
        payloads = s.items.rows(0, len(s.items)) if hasattr(s.items, 'rows') else s.items.payloads
        out.append(mcap_bulk.Stream(s.topic, s.msgtype, s.items.stamps_ns,
                                    payloads if isinstance(payloads, list) else _Rows(payloads)))
    return out


def _rosbags_write(path: Path, streams: list[mcap_bulk.Stream]) -> None:
    """rosbags' Writer as ``writer._write_bag`` drives it: heapq merge, one ``write`` per message."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    items = [bag_writer._Stream(s.topic, s.msgtype, list(zip(s.stamps_ns.tolist(), _payload_list(s),
                                                             strict=True))) for s in streams]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = [writer.add_connection(s.topic, s.msgtype, typestore=m.TYPESTORE) for s in items]
        for ns, connection, data in bag_writer._merged(items, connections):
            writer.write(connection, ns, data)


def _payload_list(s: mcap_bulk.Stream) -> list:
    return s.payloads if isinstance(s.payloads, list) else list(s.payloads.array)


def _rosbags_read(path: Path) -> int:
    """Every payload of the bag through rosbags' ``AnyReader.messages``, one tuple per message."""
    with bag_reader.open_bag(path) as reader:
        payloads = [raw for _, _, raw in reader.messages()]
    return len(payloads)


def _bulk_read(path: Path) -> int:
    """Every payload of the bag through the bulk reader, one buffer per connection."""
    with bag_reader.open_bag(path) as reader:
        summary = bag_reader.bulk_mcap(reader, path, [])
        counter = bag_topics.ReadCounter(0, None)
        found = bag_topics.bulk_payloads(summary, reader.connections, [[c] for c in reader.connections],
                                         counter)
    return sum(len(payloads) for _, payloads in found)


def _plain_write(path: Path, size: int, *, fsync: bool = False) -> None:
    block = np.ones(2**20, dtype=np.uint8)
    with path.open('wb') as fh:
        for start in range(0, size, len(block)):
            fh.write(block[:min(len(block), size - start)])
        if fsync:  # to the device, not just the page cache
            fh.flush()
            os.fsync(fh.fileno())


def _plain_read(path: Path) -> None:
    with path.open('rb') as fh:
        while fh.read(2**20):
            pass


def storage_rows(record, outputs, repeat: int, root: Path) -> list[tuple[str, int, int, float, float, float]]:
    """(operation, messages, bytes, rosbags s, bulk s, plain file I/O s) of the mcap storage layer."""
    streams = _encoded_streams(outputs)
    n_out = sum(len(s.stamps_ns) for s in streams)

    def fresh(*paths):
        return lambda: [shutil.rmtree(p, ignore_errors=True) for p in paths]

    slow, fast = root / 'storage_rosbags', root / 'storage_bulk'
    write_slow = best_of(repeat, partial(_rosbags_write, slow, streams), fresh(slow))
    write_fast = best_of(repeat, partial(mcap_bulk.write_bag, fast, streams, m.TYPESTORE), fresh(fast))
    size_out = (fast / f'{fast.name}.mcap').stat().st_size
    plain = root / 'plain.bin'
    write_plain = best_of(repeat, partial(_plain_write, plain, size_out),
                          lambda: plain.unlink(missing_ok=True))
    rows = [('mcap: write output bag', n_out, size_out, write_slow, write_fast, write_plain)]
    synced = best_of(repeat, partial(_plain_write, plain, size_out, fsync=True),
                     lambda: plain.unlink(missing_ok=True))
    rows.append(('plain write of the same bytes + fsync (the device)', 0, size_out, 0.0, 0.0, synced))
    inp = root / 'storage_in'
    write_input_bag(inp, record, overwrite=True)
    for name, path in (('mcap: read input bag', inp), ('mcap: read output bag (every topic)', fast)):
        file = path / f'{path.name}.mcap'
        count = _bulk_read(path)
        assert count == _rosbags_read(path)
        rows.append((name, count, file.stat().st_size, best_of(repeat, partial(_rosbags_read, path)),
                     best_of(repeat, partial(_bulk_read, path)), best_of(repeat, partial(_plain_read, file))))
    return rows


def compression_rows(outputs, repeat: int, root: Path) -> list[tuple[str, int, int, float, float]]:
    """(compression, uncompressed bytes, file bytes, write s, read s) of the output bag, bulk path."""
    rows, plain_size = [], 0
    for compression in ('none', 'zstd'):
        path = root / f'compressed_{compression}.mcap'
        write = best_of(repeat, partial(write_output, path, outputs, compression=compression, overwrite=True))
        read = best_of(repeat, partial(read_output, path))
        size = path.stat().st_size
        plain_size = plain_size or size
        rows.append((compression, plain_size, size, write, read))
    return rows


def format_compression_table(rows: list[tuple[str, int, int, float, float]]) -> str:
    lines = ['| output bag chunks | file MB | smaller by | write s | write MB/s (of the data) | read s |',
             '| --- | ---: | ---: | ---: | ---: | ---: |']
    for name, data, size, write, read in rows:
        lines.append(f'| {name} | {size / 1e6:.1f} | {data / size:.2f}x | {write:.2f} | '
                     f'{data / 1e6 / write:,.0f} | {read:.2f} |')
    return '\n'.join(lines)


def format_storage_table(rows: list[tuple[str, int, int, float, float, float]]) -> str:
    lines = ['| storage only | messages | MB | rosbags MB/s | rosbags msg/s | bulk MB/s | bulk msg/s '
             '| speed-up | plain file I/O MB/s |',
             '| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |']
    for name, n, size, slow, fast, plain in rows:
        mb = size / 1e6
        if not n:
            lines.append(f'| {name} | | {mb:.0f} | | | | | | {mb / plain:,.0f} |')
            continue
        lines.append(f'| {name} | {n} | {mb:.0f} | {mb / slow:,.0f} | {n / slow:,.0f} | {mb / fast:,.0f} | '
                     f'{n / fast:,.0f} | {slow / fast:.1f}x | {mb / plain:,.0f} |')
    return '\n'.join(lines)


def format_table(rows: list[tuple[str, int, float, float]]) -> str:
    lines = ['| operation | messages | per message (msg/s) | bulk (msg/s) | speed-up |',
             '| --- | ---: | ---: | ---: | ---: |']
    for name, n, slow, fast in rows:
        lines.append(f'| {name} | {n} | {n / slow:,.0f} | {n / fast:,.0f} | {slow / fast:.1f}x |')
    return '\n'.join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', default='gnss_ahrs')
    parser.add_argument('--duration', type=float, default=600.0, help='flight length, s (default 600)')
    parser.add_argument('--storage', nargs='+', default=['mcap', 'sqlite3'], choices=['mcap', 'sqlite3'])
    parser.add_argument('--repeat', type=int, default=3, help='best of this many runs (default 3)')
    args = parser.parse_args()
    flight = simulate(args.scenario, 0, duration=args.duration)
    record, outputs = flight.record, synthetic_outputs(flight.record)
    print(f'{args.scenario}, {args.duration:g} s: {len(record.imu.t)} IMU, {len(record.pose.t)} pose, '
          f'{len(record.air_data.t)} air-data messages; best of {args.repeat}')
    rows = codec_rows(record, outputs, args.repeat)
    root = Path(tempfile.mkdtemp(prefix='fse_bag_io_'))
    try:
        for storage in args.storage:
            rows += bag_rows(record, outputs, storage, args.repeat, root)
        storage = storage_rows(record, outputs, args.repeat, root) if 'mcap' in args.storage else []
        compression = compression_rows(outputs, args.repeat, root) if 'mcap' in args.storage else []
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(format_table(rows))
    if storage:
        print()
        print(format_storage_table(storage))
    if compression:
        print()
        print(format_compression_table(compression))
    return 0


if __name__ == '__main__':
    sys.exit(main())
