"""Read recorded flights (and our own output bags) into ``core.records`` arrays.

Any bag ``rosbags.highlevel.AnyReader`` opens: a rosbag2 directory (sqlite3 or mcap), a bare ``.mcap`` /
``.db3`` file, or a ROS 1 ``.bag``. Message definitions come from the bag; bags without any use the
ROS 2 Jazzy typestore. Time is the header stamp, never the record time.

Each input topic is read in three steps: select its connections (presence, type and count checks),
collect its raw payloads (from an indexed .mcap by ``mcap_bulk.read_messages``: the payloads of a topic
in one buffer, no Python object per message; from anything else, or when that declines, through
rosbags' ``AnyReader.messages``, one message at a time), decode them (in bulk with numpy over the CDR
bytes, ``bulk.decode_*``, where the bag is rosbag2, the type's definition in the bag is Jazzy's and
every payload fits the layout; else ``TopicKind.decode_messages`` per deserialized message), then
``checks.check_series`` applies the input rules.
Every failure is a one-line ``BagError`` (the file) or ``InputError`` (its content).
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePath
from typing import Any, NamedTuple

import numpy as np
import yaml
from rosbags.highlevel import AnyReader
from rosbags.interfaces import ConnectionExtRosbag2
from rosbags.rosbag2.storage_mcap import get_qos

from flight_state_estimator.core.options import SOURCE_KINDS, SourceOptions
from flight_state_estimator.core.records import (
    BiasEstimate,
    FlightRecord,
    GeodeticSeries,
    OutputSeries,
    SourceSeries,
    WindSeries,
)
from flight_state_estimator.core.repair import Repair, stamp_offset_repair
from flight_state_estimator.errors import BagError, InputError

from . import bulk as bulk_codec
from . import mcap_bulk
from . import messages as m
from .checks import check_series, source_fields, usable_samples
from .decoding import (
    Decoded,
    air_data_series,
    decode_fluid_pressure,
    decode_imu,
    decode_magnetic_field,
    decode_navsatfix,
    decode_odometry,
    decode_parameters,
    decode_point,
    decode_pose,
    decode_pose_with_covariance,
    decode_range,
    decode_triple,
    decode_twist,
    decode_twist_covariance,
    decode_vector3,
    imu_series,
    odometry_series,
    pose_series,
    source_series,
)
from .messages import DEFAULT_TOPICS, TopicNames
from .opening import ROSBAGS_ERRORS, one_line, open_bag, stored_messages
from .references import references_of
from .stamps import format_stamp, header_stamp_ns, ns_to_seconds
from .tf import static_transforms

__all__ = ['DEFAULT_MAX_BAD_FRACTION', 'TF_TOPICS', 'BagTopics', 'ProgressHook', 'RawMessage', 'TopicKind',
           'bag_topics', 'compare_counts', 'has_tf_tree', 'raw_messages', 'read_flight', 'read_output']

_log = logging.getLogger(__name__)

#: ``input.max_bad_fraction``'s default: most of a topic that may be lost before it is refused.
DEFAULT_MAX_BAD_FRACTION = 0.01


@dataclass(frozen=True)
class TopicKind:
    """How one input topic is decoded.

    key: the TopicNames field, also the config key ``topics.<key>`` that remaps it. decode_messages:
    deserialized messages -> Decoded (works for every bag format). decode_cdr: optional bulk decoder of
    raw CDR payloads (rosbag2 only) returning Decoded, or None when the payloads do not fit its layout.
    """

    key: str
    msgtype: str
    decode_messages: Callable[[Iterable[Any]], Decoded]
    decode_cdr: Callable[[Sequence[bytes]], Decoded | None] | None = None


IMU_KIND = TopicKind('imu', m.IMU, decode_imu, bulk_codec.decode_imu)
POSE_KIND = TopicKind('pose', m.POSE_STAMPED, decode_pose, bulk_codec.decode_pose)
AIR_DATA_KIND = TopicKind('air_data', m.VECTOR3_STAMPED, decode_vector3, bulk_codec.decode_vector3)


def _same_type(reader: AnyReader, kind: TopicKind) -> str:
    """' did you mean X (of that type)?' for topics of the expected type, else ''."""
    names = sorted(name for name, info in reader.topics.items() if info.msgtype == kind.msgtype)
    if not names:
        return f' no topic of type {kind.msgtype} is present;'
    shown = ' or '.join(names[:3])
    return f' did you mean {shown} (of type {kind.msgtype}: topics.{kind.key}:={names[0]})?'


def _topics_present(reader: AnyReader) -> str:
    items = [
        f'{name} [{info.msgtype or "mixed types"}, {info.msgcount} msgs]'
        for name, info in reader.topics.items()
    ]
    return ', '.join(items) if items else 'none'


def _select(reader: AnyReader, path: Path, topic: str, kind: TopicKind, *, required: bool) -> list | None:
    """The connections of a topic after the presence and type checks; None when optional and unusable."""
    connections = [c for c in reader.connections if c.topic == topic]
    if not connections:
        if required:
            raise InputError(
                f'{path}: required topic {topic} ({kind.msgtype}) not in the bag;{_same_type(reader, kind)} '
                f'topics present: {_topics_present(reader)}; remap it with the config key topics.{kind.key}'
            )
        return None
    wrong = sorted({c.msgtype for c in connections if c.msgtype != kind.msgtype})
    if wrong:
        text = (
            f'{path}: topic {topic} has type {", ".join(wrong)}, expected {kind.msgtype}; point '
            f'topics.{kind.key} at a {kind.msgtype} topic'
        )
        if required:
            raise InputError(text)
        _log.warning('%s (not needed: ignored)', text)
        return None
    return connections


def _empty_text(path: Path, topic: str, listed: int) -> str:
    if listed:
        return (
            f'{path}: topic {topic}: 0 messages read although the bag lists {listed}; rosbags could not read '
            'them (written by an unsupported tool, or truncated): re-record or convert the bag'
        )
    return f'{path}: topic {topic} is present but has 0 messages: nothing was recorded on it'


#: Signature of a reading progress hook: (messages read so far, messages the bag lists).
ProgressHook = Callable[[int, int], None]

_PROGRESS_EVERY = 2000  # messages between two progress calls


class _Counter:
    """Counts messages read and calls the hook every ``_PROGRESS_EVERY`` messages and at the end."""

    def __init__(self, total: int, hook: ProgressHook | None) -> None:
        self.total, self.done, self.reported, self.hook = total, 0, 0, hook
        if hook is not None:
            hook(0, total)

    def tick(self) -> None:
        self.done += 1
        if self.hook is not None and self.done % _PROGRESS_EVERY == 0:
            self._report()

    def advance(self, count: int) -> None:
        """``count`` messages read at once (a chunk of the bulk reader)."""
        self.done += count
        if self.hook is not None and self.done - self.reported >= _PROGRESS_EVERY:
            self._report()

    def finish(self) -> None:
        if self.hook is not None and self.reported != self.done:
            self._report()

    def _report(self) -> None:
        self.reported = self.done
        self.hook(self.done, max(self.total, self.done))


def _same_definition(reader: AnyReader, msgtype: str) -> bool:
    """The bag defines msgtype (and every type in it) exactly as ROS 2 Jazzy: the bulk layout holds."""
    try:
        return reader.typestore.generate_msgdef(msgtype) == m.TYPESTORE.generate_msgdef(msgtype)
    except ROSBAGS_ERRORS + (KeyError,):
        return False


def _decode(reader: AnyReader, kind: TopicKind, msgtype: str, payloads: Sequence[bytes],
            bulk_ok: bool = True) -> Decoded:
    """One topic's payloads decoded: in bulk where it applies, else per message (see module docstring)."""
    if bulk_ok and kind.decode_cdr is not None and reader.is2 and _same_definition(reader, msgtype):
        result = kind.decode_cdr(payloads)
        if result is not None:
            return result
        _log.debug('%s: payloads do not fit the fixed %s layout: decoding per message', kind.key, msgtype)
    return kind.decode_messages(reader.deserialize(raw, msgtype) for raw in payloads)


def bulk_mcap(reader: AnyReader, path: Path, repairs: Sequence[Repair]) -> mcap_bulk.Summary | None:
    """The summary of the one indexed .mcap file rosbags reads for ``path``, if the bulk reader may read it.

    None (read through rosbags) for anything else: a repaired bag (salvaged .mcap, no metadata.yaml),
    sqlite3, several storage files, compression by file or message, an .mcap without summary or chunk
    index, ROS 1.
    """
    if repairs or not reader.is2 or len(reader.readers) != 1:
        return None
    if path.is_file():
        return mcap_bulk.read_summary(path) if path.suffix == '.mcap' else None
    try:
        if reader.readers[0].compression_mode:  # '' or None: none
            return None
        info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        names = info['relative_file_paths']
        if info['storage_identifier'] != 'mcap' or len(names) != 1:
            return None
        return mcap_bulk.read_summary(path / PurePath(names[0]).name)
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError):
        return None


def _bulk_payloads(summary: mcap_bulk.Summary, connections: Sequence[Any], groups: Sequence[Sequence[Any]],
                   counter: _Counter) -> list[mcap_bulk.Messages] | None:
    """(record times, payloads) of the messages of each group of ``connections``, or None (use rosbags).

    A channel of the file belongs to the first connection with its topic, type, serialization format
    and QoS profiles, the rule by which rosbags maps a bag's storage channels to the connections asked.
    """
    try:
        exts = {cid: ConnectionExtRosbag2(ch.encoding, get_qos(ch.metadata))
                for cid, ch in summary.channels.items()}
    except ROSBAGS_ERRORS:
        return None
    owner: dict[int, int] = {}  # channel id -> id() of its connection
    for cid, ch in summary.channels.items():
        match = next((c for c in connections
                      if c.topic == ch.topic and c.msgtype == ch.schema and c.ext == exts[cid]), None)
        if match is not None:
            owner[cid] = id(match)
    members = [{id(c) for c in group} for group in groups]
    channel_groups = [{cid for cid, conn in owner.items() if conn in ids} for ids in members]
    return mcap_bulk.read_messages(summary, channel_groups, counter.advance)


def _read_topics(reader: AnyReader, selected: dict[str, tuple[str, TopicKind, list]],
                 progress: ProgressHook | None = None, *, bulk_ok: bool = True,
                 record_ns: dict[str, Sequence[int]] | None = None,
                 summary: mcap_bulk.Summary | None = None,
                 frame_ids: dict[str, str] | None = None) -> dict[str, Decoded]:
    """Read the raw payloads of every selected topic in one pass, then decode each topic.

    Several keys may select the same topic (two sources on one topic): each gets the payloads.
    ``record_ns``, when given, receives the record (log) time of every message per topic key;
    ``frame_ids`` the header frame_id of each key's first message.
    ``summary``: of the bag's indexed .mcap (``bulk_mcap``): its payloads are read in bulk."""
    unique = {(id(c.owner), c.id): c for _, _, conns in selected.values() for c in conns}
    all_connections = list(unique.values())
    listed = sum(c.msgcount for c in all_connections)
    raws: dict[str, Sequence[bytes]] = {}
    times: dict[str, Sequence[int]] = record_ns if record_ns is not None else {}
    found = None
    if summary is not None:
        found = _bulk_payloads(summary, all_connections, [conns for _, _, conns in selected.values()],
                               counter := _Counter(listed, progress))
    if found is not None:
        for key, (stamps, payloads) in zip(selected, found, strict=True):
            raws[key], times[key] = payloads, stamps
        counter.finish()
    else:
        raws.update(_read_messages(reader, selected, all_connections, times, _Counter(listed, progress)))
    decoded: dict[str, Decoded] = {}
    for key, (_, kind, conns) in selected.items():
        if frame_ids is not None and len(raws[key]):
            frame_ids[key] = _frame_id(reader, conns[0].msgtype, raws[key][0])
        decoded[key] = _decode(reader, kind, conns[0].msgtype, raws[key], bulk_ok)
        raws[key] = []  # free the payloads as soon as they are decoded
    return decoded


def _frame_id(reader: AnyReader, msgtype: str, raw: bytes | memoryview) -> str:
    """The header frame_id of one payload: read from the CDR bytes (encapsulation header, stamp, string
    length, characters) for rosbag2; deserialized for ROS 1. '' for a type without a header."""
    fields = reader.typestore.fielddefs.get(msgtype, ((), ()))[1]
    if not fields or fields[0][0] != 'header':
        return ''
    if not reader.is2:
        return str(reader.deserialize(raw, msgtype).header.frame_id)
    data = bytes(raw[:4096])
    length = struct.unpack_from('<I' if data[1] else '>I', data, 12)[0]
    return data[16:16 + max(length - 1, 0)].decode('utf-8', 'replace')


def _bag_span(reader: AnyReader) -> tuple[int, int] | None:
    """The record times (int ns) of the bag's first and last message as its metadata lists them."""
    if not reader.message_count:
        return None
    return int(reader.start_time), int(reader.end_time) - 1  # end_time: exclusive


def _read_messages(reader: AnyReader, selected: dict[str, tuple[str, TopicKind, list]],
                   connections: list[Any], times: dict[str, Sequence[int]],
                   counter: _Counter) -> dict[str, list[bytes]]:
    """The payloads (and, into ``times``, record times) of each key, one message at a time by rosbags."""
    raws: dict[str, list[bytes]] = {key: [] for key in selected}
    stamps: dict[str, list[int]] = {key: [] for key in selected}
    keys_of: dict[tuple[int, int], list[str]] = {}  # (storage, id): unique also over several files
    for key, (_, _, conns) in selected.items():
        for c in conns:
            keys_of.setdefault((id(c.owner), c.id), []).append(key)
    for connection, ns, raw in stored_messages(reader, connections=connections):
        for key in keys_of[id(connection.owner), connection.id]:
            raws[key].append(raw)
            stamps[key].append(ns)
        counter.tick()
    counter.finish()
    times.update(stamps)
    return raws


#: Decoder per additional source type (``core.options.SOURCE_KINDS``; imu_orientation reads an Imu).
_SOURCE_DECODERS: dict[str, Callable[[Iterable[Any]], Decoded]] = {
    'pose': decode_pose,
    'pose_covariance': decode_pose_with_covariance,
    'point': decode_point,
    'navsatfix': decode_navsatfix,
    'radar': decode_triple,
    'baro': decode_fluid_pressure,
    'altitude': decode_range,
    'imu_orientation': decode_imu,
    'gnss_velocity': decode_twist,
    'magnetometer': decode_magnetic_field,
}
#: Bulk decoders of the additional sources whose type has a fixed layout (``bulk.SCHEMAS``).
_SOURCE_BULK: dict[tuple[str, str], Callable[[Sequence[bytes]], Decoded | None]] = {
    ('pose', m.POSE_STAMPED): bulk_codec.decode_pose,
    ('imu_orientation', m.IMU): bulk_codec.decode_imu,
}


def _select_source(reader: AnyReader, path: Path, source: SourceOptions) -> list:
    """The connections of a configured source's topic, after the presence and type checks."""
    spec = SOURCE_KINDS[source.kind]
    key = f'sources.{source.name}'
    connections = [c for c in reader.connections if c.topic == source.topic]
    if not connections:
        raise InputError(
            f'{path}: topic {source.topic} of source {source.name} ({" or ".join(spec.msgtypes)}) not in the '
            f'bag; topics present: {_topics_present(reader)}; set {key}.topic or remove {source.name} from '
            'sources.names'
        )
    wrong = sorted({c.msgtype for c in connections if c.msgtype not in spec.msgtypes})
    if wrong:
        raise InputError(
            f'{path}: topic {source.topic} of source {source.name} has type {", ".join(wrong)}, but '
            f'{key}.type {source.kind} reads {" or ".join(spec.msgtypes)}; fix {key}.type or {key}.topic'
        )
    return connections


def _source_series(path: Path, source: SourceOptions, decoded: Decoded, listed: int,
                   check: bool = True) -> SourceSeries:
    """Apply the source's validity rules (dropped samples are counted) and, with ``check``, the input
    rules (else ``core.repair`` repairs what it can)."""
    if source.kind == 'imu_orientation' and 'orientation' not in decoded.fields and len(decoded.stamps_ns):
        raise InputError(
            f'{path}: source {source.name}: the Imu messages on {source.topic} carry no orientation '
            '(orientation_covariance[0] = -1, or zero quaternions); remove the source or record the AHRS '
            'orientation in the Imu messages'
        )
    decoded, dropped, why = usable_samples(source.kind, decoded)
    if dropped:
        _log.warning('%s: source %s (%s): %d of %d samples %s dropped', path, source.name, source.topic,
                     dropped, dropped + len(decoded.stamps_ns), why)
    if len(decoded.stamps_ns) == 0:
        if dropped:
            raise InputError(f'{path}: source {source.name} ({source.topic}): every sample is {why}')
        raise InputError(_empty_text(path, source.topic, listed))
    if check:
        check_series(source.topic, decoded.stamps_ns, source_fields(source.kind, decoded),
                       source=str(path))
    return source_series(source.name, source.kind, source.topic, decoded)


def compare_counts(path: Path, topic: str, record_ns: Sequence[int] | np.ndarray, listed: int,
                   bag_span_ns: tuple[int, int] | None = None,
                   max_bad_fraction: float = DEFAULT_MAX_BAD_FRACTION) -> Repair | None:
    """What was read of ``topic`` (its record times, int ns) against the ``listed`` count of the bag's
    metadata.yaml / mcap statistics: None when they agree; a counted Repair naming the time span lost
    when fewer messages than listed could be read, up to ``max_bad_fraction`` of them (or when the
    bag lists fewer than it holds); above it a BagError. Logged as a warning."""
    read = len(record_ns)
    if read == listed:
        return None
    times = np.sort(np.asarray(record_ns, dtype=np.int64))
    if read > listed:
        repair = Repair(topic, 'unlisted', read - listed, None,
                        f'{path}: topic {topic}: {read} messages read, but the bag lists {listed} (its '
                        'metadata is out of date): all of them are used')
    else:
        lost = listed - read
        first, where = _lost_span(times, bag_span_ns)
        if lost > max_bad_fraction * listed:
            raise BagError(f'{path}: topic {topic}: only {read} of the {listed} messages the bag lists could '
                           f'be read ({100.0 * lost / listed:.3g}% lost{where}), more than '
                           f'input.max_bad_fraction ({100.0 * max_bad_fraction:g}%): the file is damaged; '
                           're-copy it from the recorder')
        repair = Repair(topic, 'unread', lost, first,
                        f'{path}: topic {topic}: {lost} of the {listed} messages the bag lists could not be '
                        f'read (the file is damaged{where}); using the {read} read')
    _log.warning('%s', repair.detail)
    return repair


def _lost_span(times: np.ndarray, bag_span_ns: tuple[int, int] | None) -> tuple[float | None, str]:
    """(start of the lost span in s or None, where it is in words) from the sorted record times read."""
    if times.size == 0:
        return None, ': none could be read: written by a tool rosbags cannot read, or truncated'
    steps = np.diff(times)
    typical = float(np.median(steps)) if steps.size else 0.0
    spans = []  # (length ns, start ns, end ns)
    if steps.size:
        i = int(np.argmax(steps))
        spans.append((int(steps[i]), int(times[i]), int(times[i + 1])))
    if bag_span_ns is not None:
        spans += [(int(times[0]) - bag_span_ns[0], bag_span_ns[0], int(times[0])),
                  (bag_span_ns[1] - int(times[-1]), int(times[-1]), bag_span_ns[1])]
    length, start, end = max(spans) if spans else (0, 0, 0)
    if length <= 1.5 * typical or length <= 0:
        return None, ''
    return float(ns_to_seconds(start)), (f'; the largest stretch without it: record times '
                                            f'{format_stamp(start)} to {format_stamp(end)}')


def read_flight(
    path: str | Path,
    topics: TopicNames = DEFAULT_TOPICS,
    *,
    need_pose: bool,
    need_air_data: bool,
    sources: Sequence[SourceOptions] = (),
    progress: ProgressHook | None = None,
    bulk: bool = True,
    check: bool = True,
    use_record_times: bool = False,
    stamp_offset_limit: float | None = None,
    max_bad_fraction: float = DEFAULT_MAX_BAD_FRACTION,
) -> FlightRecord:
    """Read the input topics of a recorded flight into a FlightRecord (float seconds of header stamps).

    The IMU topic is always required; pose / air data only when asked for. A topic that is not needed
    is still read when present; if it is unusable (wrong type, empty, failing the checks) it is left
    None and a warning is logged. Raises BagError (unreadable file) or InputError (missing topic, wrong
    type, 0 messages, non-finite value, stamps going back or repeated), each one line naming the topic.
    ``sources``: the additional measurement sources (config ``sources.*``), each required, read into
    ``FlightRecord.sources`` (samples their message marks invalid are dropped and counted in a warning).
    ``progress(read, listed)`` is called as messages are read (first with 0, last with all of them).
    ``bulk=False`` reads and decodes every message through rosbags (the fallback path; the same
    arrays); with ``bulk`` an indexed .mcap is read by ``mcap_bulk`` (see ``bulk_mcap``).

    ``check=False`` leaves the input rules (finite values, increasing stamps) of the IMU, pose and air
    data to ``core.repair``, which repairs what it can. ``use_record_times``: the bag's record times
    replace their header stamps. ``stamp_offset_limit`` (s): header stamps that far from the record
    times are a warning. Those and the bag-level repairs of ``open_bag`` go into ``FlightRecord.repairs``,
    and so does every topic read short of what the bag lists (``compare_counts``; more than
    ``max_bad_fraction`` of a topic missing: BagError).
    """
    path = Path(path)
    wanted = [
        (IMU_KIND, topics.imu, True),
        (POSE_KIND, topics.pose, need_pose),
        (AIR_DATA_KIND, topics.air_data, need_air_data),
    ]
    repairs: list[Repair] = []
    record_ns: dict[str, Sequence[int]] = {}
    with open_bag(path, repairs) as reader:
        selected: dict[str, tuple[str, TopicKind, list]] = {}
        for kind, topic, required in wanted:
            connections = _select(reader, path, topic, kind, required=required)
            if connections is not None:
                selected[kind.key] = (topic, kind, connections)
        for source in sources:
            connections = _select_source(reader, path, source)
            msgtype = connections[0].msgtype
            kind = TopicKind(f'sources.{source.name}', msgtype, _SOURCE_DECODERS[source.kind],
                             _SOURCE_BULK.get((source.kind, msgtype)))
            selected[kind.key] = (source.topic, kind, connections)
        listed = {key: sum(c.msgcount for c in conns) for key, (_, _, conns) in selected.items()}
        summary = bulk_mcap(reader, path, repairs) if bulk else None
        frame_ids: dict[str, str] = {}
        decoded = _read_topics(reader, selected, progress, bulk_ok=bulk, record_ns=record_ns, summary=summary,
                               frame_ids=frame_ids)
        transforms, references = tuple(static_transforms(reader)), references_of(reader)
        span = _bag_span(reader)
    for key, (topic, _, _) in selected.items():
        repair = compare_counts(path, topic, record_ns[key], listed[key], span, max_bad_fraction)
        if repair is not None:
            repairs.append(repair)
    extra = tuple(_source_series(path, s, decoded[f'sources.{s.name}'], listed[f'sources.{s.name}'], check)
                  for s in sources)
    contract = {k.key: t for k, t, _ in wanted if k.key in decoded}
    decoded.update(_stamps_against_record_times({k: decoded[k] for k in contract}, record_ns, contract,
                                                use_record_times, stamp_offset_limit, repairs))

    series: dict[str, Any] = {}
    for kind, topic, required in wanted:
        if kind.key not in decoded:
            continue
        d = decoded[kind.key]
        try:
            if len(d.stamps_ns) == 0:
                raise InputError(_empty_text(path, topic, listed[kind.key]))
            if check:
                check_series(topic, d.stamps_ns, d.fields, source=str(path))
        except InputError as err:
            if required:
                raise
            _log.warning('%s (topic not needed: ignored)', err)
            continue
        series[kind.key] = d
    imu = imu_series(series['imu'])
    imu.frame_id = frame_ids.get('imu', '')
    air_data = air_data_series(series['air_data']) if 'air_data' in series else None
    if air_data is not None:
        air_data.frame_id = frame_ids.get('air_data', '')
    return FlightRecord(
        imu=imu,
        pose=pose_series(series['pose']) if 'pose' in series else None,
        air_data=air_data,
        source=str(path),
        sources=extra,
        repairs=repairs,
        transforms=transforms,
        references=references,
        frame_ids={key: frame_ids[key] for key in series if key in frame_ids},
    )


def _stamps_against_record_times(decoded: dict[str, Decoded], record_ns: dict[str, Sequence[int]],
                                 topics: dict[str, str], use_record_times: bool, limit: float | None,
                                 repairs: list[Repair]) -> dict[str, Decoded]:
    """Header stamps checked against (or, with ``use_record_times``, replaced by) the record times."""
    if limit is None and not use_record_times:
        return decoded
    out = {}
    for key, d in decoded.items():
        recorded = np.asarray(record_ns[key], dtype=np.int64)
        with np.errstate(invalid='ignore'):
            repair = stamp_offset_repair(topics[key], ns_to_seconds(d.stamps_ns), ns_to_seconds(recorded),
                                         limit if limit is not None else float('inf'), use_record_times)
        if repair is not None:
            _log.warning('%s: %s: %s', repair.topic, repair.kind, repair.detail)
            repairs.append(repair)
        out[key] = Decoded(recorded, d.fields) if use_record_times else d
    return out


def _connections(reader: AnyReader, topic: str, msgtype: str) -> list[Any]:
    return [c for c in reader.connections if c.topic == topic and c.msgtype == msgtype]


def _read_raw(reader: AnyReader, wanted: Sequence[tuple[str, str]], counter: _Counter,
              summary: mcap_bulk.Summary | None = None) -> list[tuple[np.ndarray, Sequence[bytes]]]:
    """(record times int ns, payloads) of each (topic, msgtype) in ``wanted``, in record order, read in
    one pass. ``summary``: of the bag's indexed .mcap (``bulk_mcap``): read in bulk unless that declines."""
    if summary is not None:
        groups = [_connections(reader, topic, msgtype) for topic, msgtype in wanted]
        found = _bulk_payloads(summary, [c for group in groups for c in group], groups, counter)
        if found is not None:
            return [(np.asarray(stamps, dtype=np.int64), payloads) for stamps, payloads in found]
    slot = {c.id: i for i, (topic, msgtype) in enumerate(wanted)
            for c in _connections(reader, topic, msgtype)}
    out: list[list[bytes]] = [[] for _ in wanted]
    times: list[list[int]] = [[] for _ in wanted]
    connections = [c for c in reader.connections if c.id in slot]
    if connections:
        for connection, ns, raw in stored_messages(reader, connections=connections):
            out[slot[connection.id]].append(raw)
            times[slot[connection.id]].append(ns)
            counter.tick()
    return [(np.asarray(t, dtype=np.int64), raws) for t, raws in zip(times, out, strict=True)]


_ODOMETRY_KIND = TopicKind('odometry', m.ODOMETRY, decode_odometry, bulk_codec.decode_odometry)
_WIND_KIND = TopicKind('wind', m.VECTOR3_STAMPED, decode_vector3, bulk_codec.decode_vector3)
_WIND_COVARIANCE_KIND = TopicKind('wind_covariance', m.TWIST_WITH_COVARIANCE_STAMPED,
                                  decode_twist_covariance, bulk_codec.decode_twist_covariance)
_FIX_KIND = TopicKind('fix', m.NAV_SAT_FIX, decode_navsatfix, bulk_codec.decode_navsatfix)


def _vector(msg: Any) -> np.ndarray:
    return np.array([msg.vector.x, msg.vector.y, msg.vector.z])


def read_output(path: str | Path, topics: TopicNames = DEFAULT_TOPICS,
                progress: ProgressHook | None = None, *, bulk: bool = True,
                max_bad_fraction: float = DEFAULT_MAX_BAD_FRACTION) -> OutputSeries:
    """Read one of our output bags (``write_output``) back into an OutputSeries.

    Odometry arrays incl. (N, 6, 6) covariances; wind (None when the bag has none); biases from the
    three bias topics with standard errors taken from the matching parameter rows (``accel_bias_x``,
    ``gyro_bias_x``, ``pose_roll_bias`` or ``pose_misalignment_x``, ...; 0 when absent) and their full
    covariances from the bias Imu where the bag has it; the wind covariance (TwistWithCovarianceStamped)
    and the geodetic trajectory (NavSatFix) where the bag has them; parameter rows
    and summary from /fse/parameters. Raises BagError when the odometry or parameters are missing.
    ``progress(read, listed)`` as in ``read_flight`` (the /tf topic is not read). ``bulk=False`` reads
    and decodes every message through rosbags (the fallback path; the same arrays). Every topic is
    compared with what the bag lists (``compare_counts``), and what is read is checked: an odometry
    message and a parameters message at least, finite values, a summary that is a mapping
    (``_check_output``); BagError otherwise.
    """
    path = Path(path)
    repairs: list[Repair] = []
    with open_bag(path, repairs) as reader:
        present = {c.topic for c in reader.connections}
        for topic in (topics.odometry, topics.parameters):
            if topic not in present:
                raise BagError(
                    f'Reading {path}: topic {topic} missing; topics present: {_topics_present(reader)}; '
                    'is this an output bag of flight_state_estimator?'
                )
        bias_topics = {key: getattr(topics, f'bias_{key}') for key in ('accel', 'gyro', 'attitude')}
        wanted = [(topics.odometry, m.ODOMETRY), (topics.wind, m.VECTOR3_STAMPED),
                  *((topic, m.VECTOR3_STAMPED) for topic in bias_topics.values()),
                  (topics.parameters, m.DIAGNOSTIC_ARRAY),
                  (topics.wind_covariance, m.TWIST_WITH_COVARIANCE_STAMPED), (topics.fix, m.NAV_SAT_FIX),
                  (topics.bias_imu, m.IMU)]
        listed = sum(c.msgcount for topic, msgtype in wanted for c in _connections(reader, topic, msgtype))
        counter = _Counter(listed, progress)
        summary = bulk_mcap(reader, path, repairs) if bulk else None
        read = _read_raw(reader, wanted, counter, summary)
        counter.finish()
        span = _bag_span(reader)
        for (topic, msgtype), (times, _) in zip(wanted, read, strict=True):
            listed_here = sum(c.msgcount for c in _connections(reader, topic, msgtype))
            compare_counts(path, topic, times, listed_here, span, max_bad_fraction)
        (odometry_raw, wind_raw, *bias_raw, parameter_raw, wind_cov_raw, fix_raw,
         bias_imu_raw) = (payloads for _, payloads in read)
        odometry = _decode(reader, _ODOMETRY_KIND, m.ODOMETRY, odometry_raw, bulk)
        wind_decoded = _decode(reader, _WIND_KIND, m.VECTOR3_STAMPED, wind_raw, bulk) if wind_raw else None
        wind_cov = (_decode(reader, _WIND_COVARIANCE_KIND, m.TWIST_WITH_COVARIANCE_STAMPED, wind_cov_raw,
                            bulk) if wind_cov_raw else None)
        fix = _decode(reader, _FIX_KIND, m.NAV_SAT_FIX, fix_raw, bulk) if fix_raw else None
        bias_msgs = {key: [reader.deserialize(raw, m.VECTOR3_STAMPED) for raw in raws]
                     for key, raws in zip(bias_topics, bias_raw, strict=True)}
        bias_imu = reader.deserialize(bias_imu_raw[-1], m.IMU) if bias_imu_raw else None
        parameter_msgs = [reader.deserialize(raw, m.DIAGNOSTIC_ARRAY) for raw in parameter_raw]
    odometry_stamps = odometry.stamps_ns
    odometry = odometry_series(odometry)
    if not len(odometry.t):
        raise BagError(f'Reading {path}: topic {topics.odometry} has no message: not the output of a '
                       'finished estimate')
    if not parameter_msgs:
        raise BagError(f'Reading {path}: topic {topics.parameters} has no {m.DIAGNOSTIC_ARRAY} message')
    try:
        rows, summary = decode_parameters(parameter_msgs[-1])
    except (ValueError, TypeError) as err:
        raise BagError(f'Reading {path}: topic {topics.parameters}: unparsable value '
                       f'({one_line(err)[:80]})') from err

    wind = None
    if wind_decoded is not None:
        covariance = None
        if wind_cov is not None and np.array_equal(wind_cov.stamps_ns, wind_decoded.stamps_ns):
            covariance = np.ascontiguousarray(wind_cov.fields['twist.covariance'][:, :3, :3])
        wind = WindSeries(t=ns_to_seconds(wind_decoded.stamps_ns), velocity=wind_decoded.fields['vector'],
                          covariance=covariance)
    geodetic = None
    if fix is not None and np.array_equal(fix.stamps_ns, odometry_stamps):
        f = fix.fields
        geodetic = GeodeticSeries(t=ns_to_seconds(fix.stamps_ns), latitude=f['latitude'],
                                  longitude=f['longitude'], altitude=f['altitude'],
                                  position_covariance=np.ascontiguousarray(f['position_covariance']))

    std = {row.name: row.std_error for row in rows}

    def std_of(*names: str) -> np.ndarray:
        return np.array([std.get(name, 0.0) for name in names])

    attitude_names = (
        ('pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias')
        if any(name in std for name in ('pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias'))
        else ('pose_misalignment_x', 'pose_misalignment_y', 'pose_misalignment_z')
    )
    stamps = [header_stamp_ns(msgs[-1].header) for msgs in bias_msgs.values() if msgs]
    t_bias = (
        float(ns_to_seconds(max(stamps))) if stamps else float(odometry.t[-1]) if len(odometry.t) else 0.0
    )
    biases = BiasEstimate(
        t=t_bias,
        accel=_vector(bias_msgs['accel'][-1]) if bias_msgs['accel'] else np.zeros(3),
        accel_std=std_of('accel_bias_x', 'accel_bias_y', 'accel_bias_z'),
        gyro=_vector(bias_msgs['gyro'][-1]) if bias_msgs['gyro'] else np.zeros(3),
        gyro_std=std_of('gyro_bias_x', 'gyro_bias_y', 'gyro_bias_z'),
        attitude=_vector(bias_msgs['attitude'][-1]) if bias_msgs['attitude'] else np.zeros(3),
        attitude_std=std_of(*attitude_names),
        **_bias_covariances(bias_imu),
    )
    outputs = OutputSeries(odometry=odometry, wind=wind, biases=biases, parameters=rows, summary=summary,
                           geodetic=geodetic)
    _check_output(path, outputs, topics)
    return outputs


def _bias_covariances(msg: Any) -> dict[str, np.ndarray]:
    """accel_cov, gyro_cov, attitude_cov from the bias Imu (``encoding.encode_bias_imu``); none where the
    message is absent or says 'no estimate' (element 0 = -1)."""
    if msg is None:
        return {}
    out = {}
    fields = (('accel', 'linear_acceleration_covariance'), ('gyro', 'angular_velocity_covariance'),
              ('attitude', 'orientation_covariance'))
    for key, field_name in fields:
        cov = np.asarray(getattr(msg, field_name), dtype=np.float64)
        if cov[0] != -1.0:
            out[f'{key}_cov'] = cov.reshape(3, 3)
    return out


#: Types of the summary entries the report and the CLI use (others are passed on unchecked).
_SUMMARY_TYPES: dict[str, type | tuple[type, ...]] = {
    'converged': bool, 'diverged': bool, 'message': str, 'iterations': int, 'cost': (int, float),
    'attitude_model': str, 'measured': dict, 'residuals': dict, 'priors': dict, 'high_correlations': list,
    'repairs': list, 'correlation': dict, 'segments': list, 'weak_parameters': list, 'status': str,
    'fit_quality': dict,
}


def _check_output(path: Path, outputs: OutputSeries, topics: TopicNames) -> None:
    """What an output bag of ours always holds: finite series and parameters, a summary of known types;
    BagError naming the topic, stamp, parameter or key otherwise (a foreign or damaged bag)."""
    o = outputs.odometry
    names = ('position', 'orientation', 'velocity', 'angular_velocity', 'pose_covariance', 'twist_covariance')
    series = [(topics.odometry, name, o.t, getattr(o, name)) for name in names]
    if outputs.wind is not None:
        series.append((topics.wind, 'vector', outputs.wind.t, outputs.wind.velocity))
    for topic, name, t, values in series:
        bad = ~np.isfinite(np.asarray(values, dtype=np.float64).reshape(len(t), -1)).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise BagError(f'Reading {path}: topic {topic}: {name} is not finite at stamp {float(t[i]):.6f} '
                           's: not an output bag of flight_state_estimator (it never writes NaN)')
    for row in outputs.parameters:
        for attr in ('value', 'std_error'):
            if not np.isfinite(float(getattr(row, attr))):
                raise BagError(f'Reading {path}: topic {topics.parameters}: parameter {row.name[:60]} has '
                               f'{attr} {getattr(row, attr)}: not an output bag of flight_state_estimator '
                               '(it never writes NaN)')
    for key, kind in _SUMMARY_TYPES.items():
        value = outputs.summary.get(key)
        if value is not None and (not isinstance(value, kind) or (kind is int and isinstance(value, bool))):
            raise BagError(f'Reading {path}: topic {topics.parameters}: summary entry {key!r} is a '
                           f'{type(value).__name__}, not a {getattr(kind, "__name__", "number")}: not an '
                           'output bag of this version of flight_state_estimator')


# ------------------------------------------------------------------------------- raw messages (replay)


class RawMessage(NamedTuple):
    """One recorded message as stored: topic, type name, record time (int ns), CDR payload."""

    topic: str
    msgtype: str
    ns: int
    data: bytes | memoryview


@dataclass(frozen=True)
class BagTopics:
    """Record times of the first and last message (int ns) and topic -> (type name, count) of a bag.

    offered: topic -> durability of the QoS profiles recorded for it ('transient_local', 'volatile',
    or 'mixed' when its publishers differed); topics recorded without profiles are not listed.
    """

    path: str
    start_ns: int
    end_ns: int
    topics: dict[str, tuple[str, int]]
    offered: dict[str, str] = field(default_factory=dict)


def _offered_durability(connections: Sequence[Any]) -> dict[str, str]:
    """topic -> the durability its recorded QoS profiles offer (as ``ros2 bag play`` adapts them)."""
    found: dict[str, set[str]] = {}
    for c in connections:
        for qos in getattr(c.ext, 'offered_qos_profiles', None) or ():
            found.setdefault(c.topic, set()).add(qos.durability.name.lower())
    return {topic: kinds.pop() if len(kinds) == 1 else 'mixed' for topic, kinds in found.items()}


#: Topics of a recorded TF tree.
TF_TOPICS = ('/tf', '/tf_static')


def has_tf_tree(path: str | Path) -> bool:
    """Whether the bag records a TF tree (messages on /tf or /tf_static), which the output's own /tf must
    not collide with (``config.with_tf_frames``). False for a bag that cannot be read."""
    try:
        with open_bag(Path(path)) as reader:
            return any(info.msgcount for name, info in reader.topics.items() if name in TF_TOPICS)
    except BagError:
        return False


def bag_topics(path: str | Path, *, verify: bool = False,
               max_bad_fraction: float = DEFAULT_MAX_BAD_FRACTION) -> BagTopics:
    """What ``raw_messages`` will yield: every topic with its type and count, and the time span.

    ``verify``: read every message once and compare each topic with what the bag lists
    (``compare_counts``: a warning, or beyond ``max_bad_fraction`` a BagError); the counts are then the
    ones read. Raises BagError for an unreadable bag, or a topic recorded with several types.
    """
    path = Path(path)
    with open_bag(path) as reader:
        mixed = [name for name, info in reader.topics.items() if not info.msgtype]
        if mixed:
            raise BagError(f'Reading {path}: topic {mixed[0]} is recorded with several message types')
        topics = {name: (info.msgtype, info.msgcount) for name, info in reader.topics.items()}
        offered = _offered_durability(reader.connections) if reader.is2 else {}
        if verify and reader.message_count:
            recorded: dict[str, list[int]] = {name: [] for name in topics}
            for connection, ns, _ in stored_messages(reader):
                recorded[connection.topic].append(ns)
            span = _bag_span(reader)
            for name, (msgtype, listed) in topics.items():
                compare_counts(path, name, recorded[name], listed, span, max_bad_fraction)
                topics[name] = (msgtype, len(recorded[name]))
        if not reader.message_count:
            return BagTopics(str(path), 0, 0, topics, offered)
        return BagTopics(str(path), reader.start_time, reader.end_time - 1, topics, offered)  # end: exclusive


def raw_messages(path: str | Path, topics: Iterable[str] | None = None, *,
                 start_ns: int | None = None) -> Iterator[RawMessage]:
    """The messages of ``topics`` (default all) in record-time order, from record time ``start_ns`` on.

    Payloads are CDR (ROS 2) whatever the bag: a ROS 1 bag's messages are converted to the ROS 2 Jazzy
    definitions (its topics of types unknown there are skipped, with a warning). Reads lazily, so memory
    stays bounded for any bag size; BagError for an unreadable bag.
    """
    path = Path(path)
    wanted = None if topics is None else set(topics)
    with open_bag(path) as reader:
        connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not reader.is2:
            unknown = sorted({c.topic for c in connections if c.msgtype not in m.TYPESTORE.fielddefs})
            if unknown:
                _log.warning('%s: topics %s have types unknown to ROS 2 Jazzy: skipped', path,
                             ', '.join(unknown))
            connections = [c for c in connections if c.topic not in unknown]
        if not connections:
            return
        for connection, ns, raw in stored_messages(reader, connections=connections, start=start_ns):
            data = raw if reader.is2 else m.TYPESTORE.ros1_to_cdr(raw, connection.msgtype)
            yield RawMessage(connection.topic, connection.msgtype, ns, data)
