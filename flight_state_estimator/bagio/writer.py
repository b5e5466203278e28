"""Write rosbag2 bags (mcap or sqlite3) atomically: the estimate's output bag and simulated input bags.

A bag is written into a hidden temporary directory next to the target (``.<name>.fse-XXXX.partial``)
and renamed into place only after the rosbags writer closed cleanly; on any failure, including Ctrl-C
and SIGTERM, the temporary directory is removed and the target is untouched (``outputs``: the path
rules, the lock, the transaction). Every bag carries our marker, ``custom_data: {fse: ...}`` in its
metadata, by which ``--overwrite`` knows it may replace it. Everything is checked before the first
message is written: shapes, and no NaN / Inf (an output bag never carries a non-finite value).

Messages of all topics are interleaved in stamp order; record time = header stamp (ns). The fixed-layout
messages (Imu, PoseStamped, Vector3Stamped, Odometry, TFMessage) are encoded in bulk by numpy
(``bulk.encode_*``, the same bytes as rosbags' serializer), and an mcap bag whose streams are all arrays
(those, plus the few messages encoded one by one, held as a list) is written by ``mcap_bulk.write_bag``
(the same file as rosbags' writer, without a Python call per message). ``bulk=False`` takes the
per-message ``encoding.encode_*`` path and rosbags' writer instead (the reference, kept for comparison
and benchmarks); sqlite3 bags, and streams with decreasing stamps, always go through rosbags' writer.

Output bags carry the QoS profiles their topics are offered with (``offered_qos_profiles``, in
metadata.yaml and in each mcap channel, as rosbag2 records them): reliable everywhere; the topics with
one message per estimate (biases, parameters, path) transient_local, depth 1, so ``ros2 bag play``
latches them for late subscribers; the series volatile. mcap chunks are zstd-compressed by default
(``compression``; sqlite3 bags are not compressed). A path ending in ``.mcap`` (``.db3``) is written as
that single storage file, no bag directory around it: the file holds its own metadata (the mcap
'rosbag2' record and channel QoS; the sqlite3 metadata table), so ROS tools and the readers here open it.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import overload

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer, WriterError

from flight_state_estimator import outputs as output_files
from flight_state_estimator.core.records import FlightRecord, OutputSeries, ReferenceSeries
from flight_state_estimator.errors import BagError, InputError
from flight_state_estimator.params.names import (
    DEFAULT_FRAMES,
    DEFAULT_TOPICS,
    ONCE_PER_ESTIMATE,
    FrameNames,
    TopicNames,
)

from . import bulk as bulk_codec
from . import encoding, mcap_bulk
from . import messages as m
from .checks import check_series
from .encoding import encode_bias_imu, encode_parameters, encode_path, encode_source, encode_vector3
from .log_config import LOG_CONFIG_TOPIC, encode_log_config
from .references import reference_streams
from .stamps import seconds_to_ns

__all__ = ['COMPRESSIONS', 'LATCHED_QOS', 'SERIES_QOS', 'STORAGES', 'bag_layout', 'latched_topics',
           'output_streams', 'write_input_bag', 'write_output']

#: Storage formats we write (the ``storage`` argument).
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
#: Chunk compressions of mcap bags (the ``compression`` argument); sqlite3 bags are never compressed.
COMPRESSIONS = ('zstd', 'none')
#: Storage file suffixes: such an output path is one storage file of that format, not a bag directory.
_FILE_STORAGE = {'.mcap': 'mcap', '.db3': 'sqlite3'}

_INFINITE = QosTime(9223372036, 854775807)  # RMW_DURATION_INFINITE, as rosbag2 records a default profile


def _offer(durability: QosDurability, depth: int) -> Qos:
    return Qos(QosHistory.KEEP_LAST, depth, QosReliability.RELIABLE, durability, _INFINITE, _INFINITE,
               QosLiveliness.AUTOMATIC, _INFINITE, False)


#: Offered QoS of the once-per-estimate topics (ros2 bag play latches them) and of the series.
LATCHED_QOS = _offer(QosDurability.TRANSIENT_LOCAL, 1)
SERIES_QOS = _offer(QosDurability.VOLATILE, 10)


@dataclass
class _Stream:
    """One topic to write: its messages as (stamp ns, CDR payload), in stamp order, and the QoS
    profiles its publishers offered (recorded in the bag)."""

    topic: str
    msgtype: str
    items: Iterable[tuple[int, bytes | memoryview]]
    offered_qos: tuple[Qos, ...] = ()


def latched_topics(topics: TopicNames) -> frozenset[str]:
    """The output topics with one message per estimate (``params.names.ONCE_PER_ESTIMATE``)."""
    return frozenset(getattr(topics, key) for key in ONCE_PER_ESTIMATE)


def bag_layout(path: str | Path, storage: str) -> tuple[str, bool]:
    """(storage, single file) of an output path: ``x.mcap`` / ``x.db3`` are one file of that storage
    (the suffix decides, whatever ``storage`` says); any other path is a bag directory of ``storage``."""
    suffix = Path(path).suffix.lower()
    if suffix in _FILE_STORAGE:
        return _FILE_STORAGE[suffix], True
    return storage, False


class _Listed(Sequence[tuple[int, bytes]]):
    """Messages encoded one by one, held as (N,) int64 stamps and a list of payloads.

    A Sequence of (stamp ns, payload) like the encoders' iterators, and arrays for the bulk MCAP writer.
    For the few irregular messages of a bag (biases, parameters, additional sources).
    """

    def __init__(self, items: Iterable[tuple[int, bytes | memoryview]]) -> None:
        pairs = [(int(ns), bytes(raw)) for ns, raw in items]
        self.stamps_ns = np.array([ns for ns, _ in pairs], dtype=np.int64)
        self.payloads = [raw for _, raw in pairs]

    def __len__(self) -> int:
        return len(self.payloads)

    @overload
    def __getitem__(self, index: int) -> tuple[int, bytes]: ...

    @overload
    def __getitem__(self, index: slice) -> list[tuple[int, bytes]]: ...

    def __getitem__(self, index: int | slice) -> tuple[int, bytes] | list[tuple[int, bytes]]:
        if isinstance(index, slice):
            return list(zip(self.stamps_ns[index].tolist(), self.payloads[index], strict=True))
        return int(self.stamps_ns[index]), self.payloads[index]


def _bulk_streams(streams: Sequence[_Stream]) -> list[mcap_bulk.Stream] | None:
    """The streams as arrays for ``mcap_bulk.write_bag``, or None where rosbags' writer must write them.

    None for a stream given as a plain iterator, stamps that decrease or are negative (the per-message
    path keeps its own ordering and errors for those), or a topic given twice.
    """
    out = []
    for s in streams:
        if isinstance(s.items, bulk_codec.EncodedStream):
            payloads: mcap_bulk.FixedPayloads | list[bytes] = s.items
        elif isinstance(s.items, _Listed):
            payloads = s.items.payloads
        else:
            return None
        stamps = s.items.stamps_ns
        if len(stamps) and (stamps[0] < 0 or np.any(np.diff(stamps) < 0)):
            return None
        out.append(mcap_bulk.Stream(s.topic, s.msgtype, stamps, payloads, s.offered_qos))
    if len({(s.topic, s.msgtype) for s in out}) != len(out):
        return None
    return out


def _plugin(storage: str) -> StoragePlugin:
    try:
        return STORAGES[storage]
    except (KeyError, TypeError):
        raise BagError(f'Unknown bag storage {storage!r}: use one of {", ".join(STORAGES)}') from None


def _merged(streams: Sequence[_Stream], connections: Sequence[object]) -> Iterator[tuple[int, object, bytes]]:
    """All messages in stamp order (stable: ties keep the stream order)."""

    def tagged(stream: _Stream, connection: object) -> Iterator[tuple[int, object, bytes]]:
        for ns, data in stream.items:
            yield ns, connection, data

    return heapq.merge(*(tagged(s, c) for s, c in zip(streams, connections, strict=True)), key=lambda x: x[0])


def _write_bag(path: str | Path, streams: Sequence[_Stream], *, storage: str, overwrite: bool,
               compression: str = 'none', kind: str = 'output', staged: Path | None = None,
               custom_data: dict[str, str] | None = None) -> None:
    """Write streams to a new bag at path, atomically (see module docstring); ``staged``: write the bag
    right there instead, a path in the caller's ``outputs.Transaction``. ``kind`` goes into the marker,
    ``custom_data`` beside it into the metadata's custom_data."""
    storage, single_file = bag_layout(path, storage)
    plugin = _plugin(storage)
    if compression not in COMPRESSIONS:
        raise BagError(f'Unknown bag compression {compression!r}: use one of {", ".join(COMPRESSIONS)}')
    zstd_chunks = compression == 'zstd' and plugin == StoragePlugin.MCAP

    def write(at: Path) -> None:
        _write_new_bag(at, streams, plugin, kind, str(path), zstd_chunks=zstd_chunks, single_file=single_file,
                       custom_data=custom_data or {})

    if staged is not None:
        write(staged)
        return
    output_files.write_atomically(output_files.target(output_files.BAG, path), write, overwrite=overwrite)


def _write_new_bag(at: Path, streams: Sequence[_Stream], plugin: StoragePlugin, kind: str, name: str, *,
                   zstd_chunks: bool, single_file: bool, custom_data: dict[str, str]) -> None:
    """A new bag at ``at`` (which must not exist), marked as ours in its metadata: a rosbag2 folder, or
    with ``single_file`` its one storage file alone (the folder written beside it, then left behind)."""
    marker = {**custom_data, output_files.MARKER_KEY: output_files.marker_value(kind)}
    # the bag's own file is named after its folder: x.mcap is the file of the bag folder x
    folder = at.with_name(at.stem) if single_file else at
    try:
        arrays = _bulk_streams(streams) if plugin == StoragePlugin.MCAP else None
        if arrays is not None:
            mcap_bulk.write_bag(folder, arrays, m.TYPESTORE, compression='zstd' if zstd_chunks else '',
                                custom_data=marker)
        else:
            writer = Writer(folder, version=9, storage_plugin=plugin)
            if zstd_chunks:
                writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            with writer:
                for key, value in marker.items():
                    writer.set_custom_data(key, value)
                connections = [writer.add_connection(s.topic, s.msgtype, typestore=m.TYPESTORE,
                                                     offered_qos_profiles=s.offered_qos) for s in streams]
                for ns, connection, data in _merged(streams, connections):
                    writer.write(connection, ns, data)  # type: ignore[arg-type]
        if single_file:
            _storage_file(folder, at).rename(at)
    except (WriterError, OSError) as err:
        raise BagError(f'Writing {name}: {" ".join(str(err).split())}') from err


def _storage_file(directory: Path, target: Path) -> Path:
    """The one storage file of a freshly written bag directory, to become ``target`` on its own."""
    files = sorted(p for p in directory.iterdir() if p.suffix == target.suffix.lower())
    if len(files) != 1:
        raise BagError(f'Writing {target}: expected one {target.suffix} file in the staged bag, found '
                       f'{len(files)}; nothing was written')
    return files[0]


def status_metadata(summary: dict) -> dict[str, str]:
    """The estimate's status for the output bag's metadata custom_data (``fse_status``: converged,
    not_converged, diverged or poor_fit; ``fse_fit_quality``: the gate's worst component, or 'passed'),
    so that `ros2 bag info`-level tools see a flagged estimate without reading its messages."""
    out = {}
    if summary.get('status'):
        out['fse_status'] = str(summary['status'])
    gate = summary.get('fit_quality')
    if isinstance(gate, dict) and 'passed' in gate:
        out['fse_fit_quality'] = 'passed' if gate['passed'] else f'failed: {str(gate.get("worst", ""))[:80]}'
    return out


# --------------------------------------------------------------------------------------------- checks


def _array(name: str, value: object, shape: tuple[int, ...], *, finite: bool = True) -> np.ndarray:
    """value as float64 of exactly this shape, and finite; InputError naming the field otherwise."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f'{name} is not a numeric array: {err}') from err
    if a.shape != shape:
        raise InputError(f'{name} has shape {a.shape}, expected {shape}')
    if finite and not np.all(np.isfinite(a)):
        index = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
        label = name + (str(list(index)) if index else '')
        raise InputError(
            f'{label} is {float(a[index])}: no NaN or Inf is ever written to a bag; nothing was written'
        )
    return a


def _times(name: str, value: npt.ArrayLike, *, finite: bool = True) -> np.ndarray:
    """A (N,) float64 stamp array; InputError naming the field otherwise."""
    n = np.shape(value)[0] if np.ndim(value) == 1 else -1
    if n < 0:
        raise InputError(f'{name} has shape {np.shape(value)}, expected (N,)')
    return _array(name, value, (n,), finite=finite)


def _increasing(name: str, t: np.ndarray) -> None:
    """Stamps strictly increasing at ns resolution (as written), else InputError naming the sample."""
    steps = np.diff(seconds_to_ns(t, name=name))
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0)) + 1
        raise InputError(
            f'{name}[{i}] = {float(t[i])!r} s does not increase from {name}[{i - 1}] = {float(t[i - 1])!r} s '
            '(at ns resolution): stamps must be strictly increasing'
        )


def _check_outputs(outputs: OutputSeries) -> None:
    o = outputs.odometry
    t = _times('outputs.odometry.t', o.t)
    n = len(t)
    for name, shape in (
        ('position', (n, 3)),
        ('orientation', (n, 4)),
        ('velocity', (n, 3)),
        ('angular_velocity', (n, 3)),
        ('pose_covariance', (n, 6, 6)),
        ('twist_covariance', (n, 6, 6)),
    ):
        _array(f'outputs.odometry.{name}', getattr(o, name), shape)
    _increasing('outputs.odometry.t', t)
    if outputs.wind is not None:
        tw = _times('outputs.wind.t', outputs.wind.t)
        _array('outputs.wind.velocity', outputs.wind.velocity, (len(tw), 3))
        if outputs.wind.covariance is not None:
            _array('outputs.wind.covariance', outputs.wind.covariance, (len(tw), 3, 3))
        _increasing('outputs.wind.t', tw)
    b = outputs.biases
    seconds_to_ns(_array('outputs.biases.t', b.t, ()), name='outputs.biases.t')
    for name in ('accel', 'accel_std', 'gyro', 'gyro_std', 'attitude', 'attitude_std'):
        _array(f'outputs.biases.{name}', getattr(b, name), (3,))
    for name in ('accel_cov', 'gyro_cov', 'attitude_cov'):
        if getattr(b, name) is not None:
            _array(f'outputs.biases.{name}', getattr(b, name), (3, 3))
    g = outputs.geodetic
    if g is not None:
        _array('outputs.geodetic.t', g.t, (n,))
        for name in ('latitude', 'longitude', 'altitude'):
            _array(f'outputs.geodetic.{name}', getattr(g, name), (n,))
        _array('outputs.geodetic.position_covariance', g.position_covariance, (n, 3, 3))
    for i, row in enumerate(outputs.parameters):
        label = f'outputs.parameters[{i}] ({row.name})'
        if not isinstance(row.name, str) or not row.name:
            raise InputError(f'{label}: the name must be a non-empty string')
        for attr in ('value', 'std_error', 'std_error_cramer_rao'):
            _array(f'{label}.{attr}', getattr(row, attr), ())
        if row.true_value is not None:
            _array(f'{label}.true_value', row.true_value, ())


def _check_record(record: FlightRecord, topics: TopicNames, *, validate: bool) -> None:
    """Shapes always; with validate also the reader's rules (finite, strictly increasing stamps)."""
    parts = [
        ('imu', topics.imu, record.imu, {'angular_velocity': 3, 'linear_acceleration': 3, 'orientation': 4}),
        ('pose', topics.pose, record.pose, {'position': 3, 'orientation': 4}),
        ('air_data', topics.air_data, record.air_data, {'velocity': 3}),
    ]
    for key, topic, series, widths in parts:
        if series is None:
            continue
        t = _times(f'record.{key}.t', series.t, finite=validate)
        n = len(t)
        fields = {}
        for name, width in widths.items():
            if getattr(series, name) is not None:
                fields[f'{key}.{name}'] = _array(
                    f'record.{key}.{name}', getattr(series, name), (n, width), finite=False
                )
        if validate:
            check_series(topic, seconds_to_ns(t, name=f'record.{key}.t'), fields, source='record')
    for source in record.sources:
        t = _times(f'record.sources.{source.name}.t', source.t, finite=validate)
        for name, values in source.data.items():
            if np.shape(values)[:1] != (len(t),):
                raise InputError(f'record.sources.{source.name}.data[{name!r}] has shape {np.shape(values)}, '
                                 f'expected ({len(t)}, ...)')
        if validate:
            check_series(source.topic, seconds_to_ns(t, name=f'record.sources.{source.name}.t'),
                         source.data, source='record')


# ---------------------------------------------------------------------------------------------- API


def output_streams(
    outputs: OutputSeries, topics: TopicNames = DEFAULT_TOPICS, frames: FrameNames = DEFAULT_FRAMES, *,
    bulk: bool = True, references: Sequence[ReferenceSeries] = (),
) -> list[tuple[str, str, Iterable[tuple[int, bytes | memoryview]]]]:
    """(topic, message type name, (stamp ns, CDR bytes) in stamp order) of every output topic.

    The one place that lays out the outputs: the bag writer and the node (which publishes the same
    bytes) both use it. The contract's topics (odometry, tf, wind, the three bias vectors, parameters)
    and beside them the standard messages that carry the uncertainty: wind as
    TwistWithCovarianceStamped, the biases as one sensor_msgs/Imu with covariances, the trajectory as
    sensor_msgs/NavSatFix (when ``outputs.geodetic`` is set) and as one nav_msgs/Path; /fse/parameters
    last (it marks a complete batch). Checks the outputs first: InputError for a non-finite value.
    ``bulk``: the series encoded by numpy (else per message; the same bytes).
    ``references``: the autopilot's own estimate, on topics of their own (``bagio.references``).
    """
    _check_outputs(outputs)
    o, b, w = outputs.odometry, outputs.biases, outputs.wind
    codec = bulk_codec if bulk else encoding
    t_bias = np.array([b.t], dtype=np.float64)
    streams = [
        (topics.odometry, m.ODOMETRY, codec.encode_odometry(o, frames)),
        (topics.tf, m.TF_MESSAGE, codec.encode_tf(o, frames)),
    ]
    if outputs.geodetic is not None:
        streams.append((topics.fix, m.NAV_SAT_FIX, codec.encode_geodetic(outputs.geodetic, frames.base_link)))
    if w is not None:
        streams.append((topics.wind, m.VECTOR3_STAMPED, codec.encode_vector3(w.t, w.velocity, frames.map,
                                                                             name='wind.t')))
        if w.covariance is not None:
            streams.append((topics.wind_covariance, m.TWIST_WITH_COVARIANCE_STAMPED,
                            codec.encode_twist_covariance(w.t, w.velocity, w.covariance, frames.map,
                                                          name='wind.t')))
    for key in ('accel', 'gyro', 'attitude'):
        streams.append((getattr(topics, f'bias_{key}'), m.VECTOR3_STAMPED,
                        _Listed(encode_vector3(t_bias, getattr(b, key), frames.base_link,
                                               name='biases.t'))))
    model = str(outputs.summary.get('attitude_model', 'euler'))
    streams.append((topics.bias_imu, m.IMU, _Listed(encode_bias_imu(b, frames.base_link, model))))
    path = bulk_codec.encode_path(b.t, o, frames.map) if bulk else encode_path(b.t, o, frames.map)
    streams.append((topics.path, m.NAV_PATH, _Listed(path)))
    streams.append((topics.parameters, m.DIAGNOSTIC_ARRAY,
                    _Listed(encode_parameters(b.t, outputs.parameters, outputs.summary))))
    streams += [(topic, msgtype, _Listed(items))
                for topic, msgtype, items in _reference_streams(references, frames)]
    return streams


def _reference_streams(references: Sequence[ReferenceSeries], frames: FrameNames) -> list:
    for ref in references:
        for name, values in ref.data.items():
            _array(f'references.{ref.name}.{name}', values, (len(ref.t),) + np.shape(values)[1:])
        _increasing(f'references.{ref.name}.t', _times(f'references.{ref.name}.t', ref.t))
    return reference_streams(references, frames)


def write_output(
    path: str | Path,
    outputs: OutputSeries,
    *,
    topics: TopicNames = DEFAULT_TOPICS,
    frames: FrameNames = DEFAULT_FRAMES,
    storage: str = 'mcap',
    overwrite: bool = False,
    bulk: bool = True,
    compression: str = 'zstd',
    references: Sequence[ReferenceSeries] = (),
    staged: Path | None = None,
) -> None:
    """Write one estimate as the output bag (docs/frames-and-outputs.md; the topics of ``output_streams``).

    Topics: odometry (nav_msgs/Odometry per sample, frame map, child base_link, covariances row-major
    36), tf (one ``frames.tf_frames`` transform per sample), wind (Vector3Stamped ENU in map, and as
    TwistWithCovarianceStamped; skipped when outputs.wind is None), bias accel / gyro / attitude
    (Vector3Stamped body FLU in base_link, once at outputs.biases.t) and all three as one Imu with
    covariances, the trajectory as NavSatFix (with outputs.geodetic) and as one Path, and parameters
    (DiagnosticArray once at outputs.biases.t, see ``encoding.encode_parameters``), each with its
    offered QoS. storage: 'mcap' or 'sqlite3' (a path ending in .mcap / .db3: that single file, see
    ``bag_layout``); compression: 'zstd' or 'none' (mcap chunks). Raises InputError for a non-finite
    or misshaped value (nothing written), BagError for an existing target without overwrite or any
    write failure (target untouched). ``bulk=False``: per-message encoding (the same bytes, slower).
    The output's rules (``outputs.check_plan``: not onto an input, only our own replaced) apply;
    ``staged``: write it there instead, a path of the caller's ``outputs.Transaction``.
    """
    _plugin(bag_layout(path, storage)[0])
    latched = latched_topics(topics)

    def qos(topic: str, items: object) -> Qos:  # a one-message topic (an estimate's, a reference's) latches
        once = topic in latched or (hasattr(items, '__len__') and len(items) == 1)
        return LATCHED_QOS if once else SERIES_QOS

    streams = [_Stream(topic, msgtype, items, (qos(topic, items),))
               for topic, msgtype, items in output_streams(outputs, topics, frames, bulk=bulk,
                                                           references=references)]
    _write_bag(path, streams, storage=storage, overwrite=overwrite, compression=compression, kind='output',
               staged=staged, custom_data=status_metadata(outputs.summary))


def write_input_bag(
    path: str | Path,
    record: FlightRecord,
    *,
    topics: TopicNames = DEFAULT_TOPICS,
    frames: FrameNames = DEFAULT_FRAMES,
    storage: str = 'mcap',
    overwrite: bool = False,
    validate: bool = True,
    bulk: bool = True,
    log_config: tuple[dict, Sequence, Sequence[str]] | None = None,
    staged: Path | None = None,
) -> None:
    """Write a FlightRecord as an input bag: Imu (base_link), PoseStamped (map), Vector3Stamped (base_link).

    Imu.orientation comes from record.imu.orientation, or is absent per REP-145 (zero quaternion,
    orientation_covariance[0] = -1). Missing pose / air data are simply not written. Each additional
    source (record.sources) goes on its topic as ``messages.SOURCE_WRITE_TYPES`` (frame: its frame_id,
    else map for positions, else the source name). With validate
    (default) the record must pass the reader's input rules; validate=False writes it as given (NaN,
    repeated stamps; unordered stamps end up sorted, as record time = stamp), to make faulty bags for
    tests. Atomic like write_output (and ``staged`` as there). ``bulk=False``: per-message encoding (the
    same bytes, slower). record.references (the autopilot's estimate) go on their topics
    (``bagio.references``), and ``log_config`` (parameters, ``log_config.ConfigValue`` list, notes of an
    imported log) on /autopilot/parameters, so that the bag's generated config is the log's.
    """
    _plugin(bag_layout(path, storage)[0])
    _check_record(record, topics, validate=validate)
    codec = bulk_codec if bulk else encoding
    streams = [_Stream(topics.imu, m.IMU, codec.encode_imu(record.imu, frames.base_link))]
    if record.pose is not None:
        streams.append(_Stream(topics.pose, m.POSE_STAMPED, codec.encode_pose(record.pose, frames.map)))
    if record.air_data is not None:
        streams.append(
            _Stream(
                topics.air_data,
                m.VECTOR3_STAMPED,
                codec.encode_vector3(
                    record.air_data.t, record.air_data.velocity, frames.base_link, name='air_data.t'
                ),
            )
        )
    for series in record.sources:
        if series.kind == 'imu_orientation':
            continue  # the Imu messages carry it (record.imu.orientation)
        positions = series.kind in ('pose', 'pose_covariance', 'point')
        frame = series.frame_id or (frames.map if positions else series.name)
        msgtype = m.SOURCE_WRITE_TYPES[series.kind]
        items = encode_source(series, frame)
        streams.append(_Stream(series.topic, msgtype, _Listed(items) if bulk else items))
    streams += [_Stream(topic, msgtype, _Listed(items))
                for topic, msgtype, items in _reference_streams(record.references, frames)]
    if log_config is not None:
        streams.append(_Stream(LOG_CONFIG_TOPIC, m.DIAGNOSTIC_ARRAY,
                               _Listed(encode_log_config(float(record.imu.t[0]), *log_config))))
    _write_bag(path, streams, storage=storage, overwrite=overwrite, kind='input', staged=staged)
