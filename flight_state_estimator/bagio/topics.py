"""Collect the topics of an open bag as decoded arrays: select each topic's connections, read its payloads
(in bulk from an indexed .mcap, else through rosbags one message at a time), decode them.

Payloads of an indexed .mcap come from ``mcap_bulk.read_messages``: a topic in one buffer, no Python
object per message; anything else, or when that declines, goes through rosbags' ``AnyReader.messages``.
Decoding is in bulk with numpy over the CDR bytes (``bulk.decode_*``) where the bag is rosbag2, the
type's definition in the bag is Jazzy's and every payload fits the layout; else
``TopicKind.decode_messages`` per deserialized message.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any, cast

import numpy as np
import yaml
from rosbags.highlevel import AnyReader
from rosbags.interfaces import ConnectionExtRosbag2
from rosbags.rosbag2 import Reader as Reader2
from rosbags.rosbag2.storage_mcap import get_qos

from flight_state_estimator.core.repair import Repair
from flight_state_estimator.errors import InputError

from . import mcap_bulk
from . import messages as m
from .decoding import Decoded
from .opening import ROSBAGS_ERRORS, stored_messages

__all__ = ['ProgressHook', 'ReadCounter', 'TopicKind', 'bag_span', 'bulk_mcap', 'bulk_payloads',
           'connections_of', 'decode_payloads', 'empty_topic_text', 'read_raw', 'read_topics', 'select_topic',
           'topics_present']

_log = logging.getLogger(__name__)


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


def _same_type(reader: AnyReader, kind: TopicKind) -> str:
    """' did you mean X (of that type)?' for topics of the expected type, else ''."""
    names = sorted(name for name, info in reader.topics.items() if info.msgtype == kind.msgtype)
    if not names:
        return f' no topic of type {kind.msgtype} is present;'
    shown = ' or '.join(names[:3])
    return f' did you mean {shown} (of type {kind.msgtype}: topics.{kind.key}:={names[0]})?'


def topics_present(reader: AnyReader) -> str:
    items = [
        f'{name} [{info.msgtype or "mixed types"}, {info.msgcount} msgs]'
        for name, info in reader.topics.items()
    ]
    return ', '.join(items) if items else 'none'


def select_topic(reader: AnyReader, path: Path, topic: str, kind: TopicKind, *,
                 required: bool) -> list | None:
    """The connections of a topic after the presence and type checks; None when optional and unusable."""
    connections = [c for c in reader.connections if c.topic == topic]
    if not connections:
        if required:
            raise InputError(
                f'{path}: required topic {topic} ({kind.msgtype}) not in the bag;{_same_type(reader, kind)} '
                f'topics present: {topics_present(reader)}; remap it with the config key topics.{kind.key}'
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


def empty_topic_text(path: Path, topic: str, listed: int) -> str:
    if listed:
        return (
            f'{path}: topic {topic}: 0 messages read although the bag lists {listed}; rosbags could not read '
            'them (written by an unsupported tool, or truncated): re-record or convert the bag'
        )
    return f'{path}: topic {topic} is present but has 0 messages: nothing was recorded on it'


#: Signature of a reading progress hook: (messages read so far, messages the bag lists).
ProgressHook = Callable[[int, int], None]

_PROGRESS_EVERY = 2000  # messages between two progress calls


class ReadCounter:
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
        if self.hook is not None:
            self.hook(self.done, max(self.total, self.done))


def _same_definition(reader: AnyReader, msgtype: str) -> bool:
    """The bag defines msgtype (and every type in it) exactly as ROS 2 Jazzy: the bulk layout holds."""
    try:
        return reader.typestore.generate_msgdef(msgtype) == m.TYPESTORE.generate_msgdef(msgtype)
    except ROSBAGS_ERRORS + (KeyError,):
        return False


def decode_payloads(reader: AnyReader, kind: TopicKind, msgtype: str, payloads: Sequence[bytes],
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
        if cast(Reader2, reader.readers[0]).compression_mode:  # '' or None: none (reader.is2, above)
            return None
        info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        names = info['relative_file_paths']
        if info['storage_identifier'] != 'mcap' or len(names) != 1:
            return None
        return mcap_bulk.read_summary(path / PurePath(names[0]).name)
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError):
        return None


def bulk_payloads(summary: mcap_bulk.Summary, connections: Sequence[Any], groups: Sequence[Sequence[Any]],
                  counter: ReadCounter) -> list[mcap_bulk.Messages] | None:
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


def read_topics(reader: AnyReader, selected: dict[str, tuple[str, TopicKind, list]],
                progress: ProgressHook | None = None, *, bulk_ok: bool = True,
                record_ns: dict[str, Sequence[int] | np.ndarray] | None = None,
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
    times: dict[str, Sequence[int] | np.ndarray] = record_ns if record_ns is not None else {}
    found = None
    if summary is not None:
        found = bulk_payloads(summary, all_connections, [conns for _, _, conns in selected.values()],
                              counter := ReadCounter(listed, progress))
    if found is not None:
        for key, (stamps, payloads) in zip(selected, found, strict=True):
            raws[key], times[key] = payloads, stamps
        counter.finish()
    else:
        raws.update(_read_messages(reader, selected, all_connections, times, ReadCounter(listed, progress)))
    decoded: dict[str, Decoded] = {}
    for key, (_, kind, conns) in selected.items():
        if frame_ids is not None and len(raws[key]):
            frame_ids[key] = _frame_id(reader, conns[0].msgtype, raws[key][0])
        decoded[key] = decode_payloads(reader, kind, conns[0].msgtype, raws[key], bulk_ok)
        raws[key] = []  # free the payloads as soon as they are decoded
    return decoded


def _frame_id(reader: AnyReader, msgtype: str, raw: bytes | memoryview) -> str:
    """The header frame_id of one payload: read from the CDR bytes (encapsulation header, stamp, string
    length, characters) for rosbag2; deserialized for ROS 1. '' for a type without a header."""
    fields = reader.typestore.fielddefs.get(msgtype, ((), ()))[1]
    if not fields or fields[0][0] != 'header':
        return ''
    if not reader.is2:
        msg: Any = reader.deserialize(bytes(raw), msgtype)
        return str(msg.header.frame_id)
    data = bytes(raw[:4096])
    length = struct.unpack_from('<I' if data[1] else '>I', data, 12)[0]
    return data[16:16 + max(length - 1, 0)].decode('utf-8', 'replace')


def bag_span(reader: AnyReader) -> tuple[int, int] | None:
    """The record times (int ns) of the bag's first and last message as its metadata lists them."""
    if not reader.message_count:
        return None
    return int(reader.start_time), int(reader.end_time) - 1  # end_time: exclusive


def _read_messages(reader: AnyReader, selected: dict[str, tuple[str, TopicKind, list]],
                   connections: list[Any], times: dict[str, Sequence[int] | np.ndarray],
                   counter: ReadCounter) -> dict[str, list[bytes]]:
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


def connections_of(reader: AnyReader, topic: str, msgtype: str) -> list[Any]:
    return [c for c in reader.connections if c.topic == topic and c.msgtype == msgtype]


def read_raw(reader: AnyReader, wanted: Sequence[tuple[str, str]], counter: ReadCounter,
             summary: mcap_bulk.Summary | None = None) -> list[tuple[np.ndarray, Sequence[bytes]]]:
    """(record times int ns, payloads) of each (topic, msgtype) in ``wanted``, in record order, read in
    one pass. ``summary``: of the bag's indexed .mcap (``bulk_mcap``): read in bulk unless that declines."""
    if summary is not None:
        groups = [connections_of(reader, topic, msgtype) for topic, msgtype in wanted]
        found = bulk_payloads(summary, [c for group in groups for c in group], groups, counter)
        if found is not None:
            return [(np.asarray(stamps, dtype=np.int64), payloads) for stamps, payloads in found]
    slot = {c.id: i for i, (topic, msgtype) in enumerate(wanted)
            for c in connections_of(reader, topic, msgtype)}
    out: list[list[bytes]] = [[] for _ in wanted]
    times: list[list[int]] = [[] for _ in wanted]
    connections = [c for c in reader.connections if c.id in slot]
    if connections:
        for connection, ns, raw in stored_messages(reader, connections=connections):
            out[slot[connection.id]].append(raw)
            times[slot[connection.id]].append(ns)
            counter.tick()
    return [(np.asarray(t, dtype=np.int64), raws) for t, raws in zip(times, out, strict=True)]
