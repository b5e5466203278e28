#!/usr/bin/env python3
"""Bag I/O throughput: bulk numpy CDR codecs against the per-message rosbags path, side by side.

Simulates a long flight (``gnss_ahrs`` by default: 200 Hz IMU, 10 Hz pose, 20 Hz air data) and a
synthetic estimate of it (odometry with covariances and /tf at every IMU sample, wind at the air-data
times), then, per storage, measures messages per second of

* write input bag  (``write_input_bag``: Imu, PoseStamped, Vector3Stamped)
* read input bag   (``read_flight``)
* write output bag (``write_output``: Odometry, TFMessage, Vector3Stamped, + 4 single messages)
* read output bag  (``read_output``: Odometry, Vector3Stamped, ...; /tf is not read)

and of the codecs alone on payloads in memory (decode: CDR -> arrays; encode: arrays -> CDR), once
with the bulk codecs (``bagio.bulk``) and once per message (``bulk=False``), best of ``--repeat``.
The README's bag I/O figures come from:

    python benchmarks/bag_io.py --duration 600
"""

from __future__ import annotations

import argparse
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
    read_flight,
    read_output,
    write_input_bag,
    write_output,
)
from flight_state_estimator.bagio import messages as m  # noqa: E402
from flight_state_estimator.core.records import (  # noqa: E402
    BiasEstimate,
    OdometrySeries,
    OutputSeries,
    ParameterRow,
    WindSeries,
)
from flight_state_estimator.simulate import simulate  # noqa: E402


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
    wind = WindSeries(t=record.air_data.t, velocity=rng.normal(size=(len(record.air_data.t), 3)))
    z = np.zeros(3)
    biases = BiasEstimate(t=float(record.imu.t[-1]), accel=z, accel_std=z, gyro=z, gyro_std=z, attitude=z,
                          attitude_std=z)
    rows = [ParameterRow(f'accel_bias_{c}', 0.0, 0.0, 'm/s^2') for c in 'xyz']
    return OutputSeries(odometry=odometry, wind=wind, biases=biases, parameters=rows,
                        summary={'converged': True, 'message': 'synthetic'})


def best_of(repeat: int, run: Callable[[], object]) -> float:
    """Shortest wall time of ``repeat`` runs, s."""
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        run()
        times.append(time.perf_counter() - started)
    return min(times)


def codec_rows(record, outputs, repeat: int) -> list[tuple[str, int, float, float]]:
    """(operation, messages, per-message s, bulk s) of the codecs alone, payloads in memory."""
    frames = m.DEFAULT_FRAMES
    imu = [bytes(raw) for _, raw in bulk.encode_imu(record.imu, 'base_link')]
    pose = [bytes(raw) for _, raw in bulk.encode_pose(record.pose, 'map')]
    air_data = record.air_data
    air = [bytes(raw) for _, raw in bulk.encode_vector3(air_data.t, air_data.velocity, 'base_link')]
    ts = m.TYPESTORE

    def decode_slow():
        m.decode_imu(ts.deserialize_cdr(r, m.IMU) for r in imu)
        m.decode_pose(ts.deserialize_cdr(r, m.POSE_STAMPED) for r in pose)
        m.decode_vector3(ts.deserialize_cdr(r, m.VECTOR3_STAMPED) for r in air)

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
    n_out = 2 * len(outputs.odometry.t) + len(outputs.wind.t) + 4
    n_out_read = n_out - len(outputs.odometry.t)  # /tf is not read back
    times: dict[tuple[str, bool], float] = {}
    for flag in (False, True):
        inp, out = root / f'in_{storage}_{flag}', root / f'out_{storage}_{flag}'
        times['write_in', flag] = best_of(repeat, partial(write_input_bag, inp, record, storage=storage,
                                                          overwrite=True, bulk=flag))
        times['read_in', flag] = best_of(repeat, partial(read_flight, inp, need_pose=True, need_air_data=True,
                                                         bulk=flag))
        times['write_out', flag] = best_of(repeat, partial(write_output, out, outputs, storage=storage,
                                                           overwrite=True, bulk=flag))
        reading = read_output if flag else _read_output_per_message
        times['read_out', flag] = best_of(repeat, partial(reading, out))
    return [
        (f'{storage}: write input bag', n_in, times['write_in', False], times['write_in', True]),
        (f'{storage}: read input bag', n_in, times['read_in', False], times['read_in', True]),
        (f'{storage}: write output bag', n_out, times['write_out', False], times['write_out', True]),
        (f'{storage}: read output bag (no /tf)', n_out_read, times['read_out', False],
         times['read_out', True]),
    ]


def _read_output_per_message(path: Path) -> None:
    """read_output with the bulk decoders switched off (the per-message fallback throughout)."""
    from flight_state_estimator.bagio import reader

    saved = reader._ODOMETRY_KIND, reader._WIND_KIND
    reader._ODOMETRY_KIND = reader.TopicKind('odometry', m.ODOMETRY, m.decode_odometry)
    reader._WIND_KIND = reader.TopicKind('wind', m.VECTOR3_STAMPED, m.decode_vector3)
    try:
        read_output(path)
    finally:
        reader._ODOMETRY_KIND, reader._WIND_KIND = saved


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
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(format_table(rows))
    return 0


if __name__ == '__main__':
    sys.exit(main())
