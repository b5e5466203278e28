"""A bag's messages as stored, for replay: what it lists per topic (``bag_topics``) and its raw CDR payloads
in record order (``raw_messages``)."""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from flight_state_estimator.errors import BagError

from . import messages as m
from .checks import DEFAULT_MAX_BAD_FRACTION, compare_counts
from .opening import open_bag, stored_messages
from .topics import bag_span

__all__ = ['TF_TOPICS', 'BagTopics', 'RawMessage', 'bag_topics', 'has_tf_tree', 'raw_messages']

_log = logging.getLogger(__name__)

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
        topics: dict[str, tuple[str, int]] = {}
        for name, info in reader.topics.items():
            if not info.msgtype:  # None: several types
                raise BagError(f'Reading {path}: topic {name} is recorded with several message types')
            topics[name] = (info.msgtype, info.msgcount)
        offered = _offered_durability(reader.connections) if reader.is2 else {}
        if verify and reader.message_count:
            recorded: dict[str, list[int]] = {name: [] for name in topics}
            for connection, ns, _ in stored_messages(reader):
                recorded[connection.topic].append(ns)
            span = bag_span(reader)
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
