"""``fse info``: what is in a bag, per topic, and which of its topics can be sources.

``describe_bag`` makes one pass over every message: header stamps (read straight from the CDR bytes
for rosbag2; deserialized for ROS 1; record time for types without a header) give per topic count,
first / last stamp, mean rate and gaps (an interval > 5x the topic's median interval). The pose topic is
decoded too (``PoseSummary``: the ranges ``config_suggestion`` matches the shipped configs by).

Every topic that fits a source type of ``sources.<name>.type`` is listed as a ``SourceCandidate``
(by message type; a Vector3Stamped outside ``base_link`` as a radar, an Imu with an orientation as
an AHRS; an autopilot's fused outputs, MAVROS's and our /reference/* topics, as references), and
``autoconfig.for_bag`` writes the parameters file that reads them. The topics an estimate writes
(odometry, wind, biases, ...) are never sources: an output bag is said to be one (``is_output_bag``)
instead of being read as a flight with a radar on /fse/wind.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flight_state_estimator.core.atmosphere import pressure_altitude
from flight_state_estimator.core.repair import Repair
from flight_state_estimator.errors import BagError
from flight_state_estimator.params.names import DEFAULT_TOPICS, OUTPUT_TYPES, TopicNames

from . import messages as m
from .checks import DEFAULT_MAX_BAD_FRACTION, compare_counts
from .decoding import Decoded, decode_pose
from .opening import open_bag, stored_messages
from .stamps import header_stamp_ns, ns_to_seconds

__all__ = ['REFERENCE_TOPICS', 'BagInfo', 'PoseSummary', 'SourceCandidate', 'TopicSummary',
           'choose_imu_topic', 'describe_bag', 'format_bag_info', 'format_sources', 'is_output_bag',
           'output_topics']

GAP_FACTOR = 5.0  # an interval longer than this many median intervals is a gap
QUATERNION_TOLERANCE = 1e-2  # | |q| - 1 | above this = not an attitude (e.g. all-zero quaternion)


@dataclass(frozen=True)
class TopicSummary:
    """One topic. Stamps in s (header stamps, or record times when stamp_source is 'record').

    largest_gap: the longest interval between consecutive (sorted) stamps, s; gaps: how many intervals
    exceed GAP_FACTOR x the median one; non_increasing: steps back or repeats in recorded order (which
    ``read_flight`` refuses). Count < 2 gives zero duration, rate and gaps. listed: the count the bag
    lists, when it differs from what could be read.
    """

    name: str
    msgtype: str
    count: int
    first_stamp: float | None
    last_stamp: float | None
    duration: float
    mean_rate: float
    largest_gap: float
    gaps: int
    non_increasing: int
    stamp_source: str
    listed: int | None = None  # what the bag's metadata / mcap statistics list (None: not known)


@dataclass(frozen=True)
class PoseSummary:
    """The pose topic's content, for choosing a config (finite samples only).

    position_max_abs: m; position_range: largest peak-to-peak of x, y, z in m; orientation_valid: every
    quaternion has unit norm; yaw_range: peak-to-peak of the unwrapped ROS yaw, rad (0 when orientation
    is not valid); nonfinite: samples with a NaN / Inf.
    """

    count: int
    position_max_abs: float
    position_range: float
    orientation_valid: bool
    yaw_range: float
    nonfinite: int
    roll_range: float = 0.0  # rad peak-to-peak (0 when orientation is not valid)
    pitch_range: float = 0.0


@dataclass(frozen=True)
class SourceCandidate:
    """A topic that fits one of the source types of config ``sources.<name>.type``.

    name: a suggested source name; kind: the source type; frame_id of its first message; note: what to
    check (e.g. the radar encoding, or that an Imu gives its own orientation).
    """

    topic: str
    msgtype: str
    kind: str
    name: str
    count: int
    mean_rate: float
    frame_id: str
    note: str = ''
    reference: bool = False  # the autopilot's own estimate (MAVROS fused topics, /reference/*): not fitted
    covariance: bool = False  # its first message gives a covariance (NavSatFix type known, diagonal > 0)
    first_altitude: float = 0.0  # baro: ISA pressure altitude of its first sample, m


@dataclass(frozen=True)
class BagInfo:
    """A bag at a glance: storage ('mcap', 'sqlite3' or 'ros1'), time span in s, every topic; repairs and
    refused: what was read against what the bag lists (as ``read_flight`` compares them)."""

    path: str
    storage: str
    message_count: int
    start: float | None
    end: float | None
    topics: tuple[TopicSummary, ...]
    pose: PoseSummary | None
    air_data_count: int
    topic_names: TopicNames = field(default_factory=TopicNames)
    sources: tuple[SourceCandidate, ...] = ()
    repairs: tuple[Repair, ...] = ()  # topics read short of (or beyond) what the bag lists
    refused: tuple[str, ...] = ()  # topics read too short to use (``reader.compare_counts``): the errors

    @property
    def duration(self) -> float:
        """Span of all stamps, s."""
        return 0.0 if self.start is None or self.end is None else self.end - self.start

    def topic(self, name: str) -> TopicSummary | None:
        """The summary of one topic, or None."""
        return next((t for t in self.topics if t.name == name), None)


def _storage(path: Path) -> str:
    if path.suffix == '.bag':
        return 'ros1'
    files = [path] if path.is_file() else list(path.iterdir())
    suffixes = {s for f in files for s in f.suffixes}
    return 'mcap' if '.mcap' in suffixes else 'sqlite3' if '.db3' in suffixes else 'rosbag2'


def _topic_summary(name: str, msgtype: str, stamps: np.ndarray, source: str,
                   listed: int | None = None) -> TopicSummary:
    count = len(stamps)
    if count == 0:
        return TopicSummary(name, msgtype, 0, None, None, 0.0, 0.0, 0.0, 0, 0, source, listed)
    non_increasing = int(np.count_nonzero(np.diff(stamps) <= 0))
    ordered = np.sort(stamps)
    first, last = float(ns_to_seconds(ordered[0])), float(ns_to_seconds(ordered[-1]))
    duration = (int(ordered[-1]) - int(ordered[0])) * 1e-9
    intervals = np.diff(ordered) * 1e-9
    if count < 2:
        return TopicSummary(name, msgtype, count, first, last, 0.0, 0.0, 0.0, 0, 0, source, listed)
    median = float(np.median(intervals))
    gaps = int(np.count_nonzero(intervals > GAP_FACTOR * median)) if median > 0 else 0
    rate = (count - 1) / duration if duration > 0 else 0.0
    return TopicSummary(
        name,
        msgtype,
        count,
        first,
        last,
        duration,
        rate,
        float(intervals.max()),
        gaps,
        non_increasing,
        source,
        listed,
    )


def _ros_yaw(q: np.ndarray) -> np.ndarray:
    """ROS yaw (Z-Y-X, as tf2 getRPY) of (N, 4) xyzw quaternions, rad."""
    x, y, z, w = q.T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _pose_summary(decoded: Decoded) -> PoseSummary:
    p, q = decoded.fields['pose.position'], decoded.fields['pose.orientation']
    finite = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(q), axis=1)
    p, q = p[finite], q[finite]
    if len(p) == 0:
        return PoseSummary(len(finite), 0.0, 0.0, False, 0.0, int(np.count_nonzero(~finite)))
    valid = bool(np.all(np.abs(np.linalg.norm(q, axis=1) - 1.0) < QUATERNION_TOLERANCE))
    yaw_range = float(np.ptp(np.unwrap(_ros_yaw(q)))) if valid else 0.0
    roll_range = pitch_range = 0.0
    if valid:
        x, y, z, w = q.T
        roll_range = float(np.ptp(np.unwrap(np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)))))
        pitch_range = float(np.ptp(np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))))
    return PoseSummary(
        count=len(finite),
        position_max_abs=float(np.abs(p).max()),
        position_range=float(np.ptp(p, axis=0).max()),
        orientation_valid=valid,
        yaw_range=yaw_range,
        nonfinite=int(np.count_nonzero(~finite)),
        roll_range=roll_range,
        pitch_range=pitch_range,
    )


def describe_bag(path: str | Path, topics: TopicNames = DEFAULT_TOPICS,
                 max_bad_fraction: float = DEFAULT_MAX_BAD_FRACTION) -> BagInfo:
    """Summarise every topic of a bag (see TopicSummary); the pose and air-data topics are named by topics.

    Raises BagError when the bag cannot be read. A topic read short of what the bag lists is in
    ``repairs``, or, beyond ``max_bad_fraction``, in ``refused`` (the caller shows the rest first).
    """
    path = Path(path)
    with open_bag(path) as reader:
        stamps: dict[str, list[int]] = {name: [] for name in reader.topics}
        recorded: dict[str, list[int]] = {name: [] for name in reader.topics}
        sources: dict[str, set[str]] = {name: set() for name in reader.topics}
        mode: dict[int, str] = {}
        for c in reader.connections:
            fields = reader.typestore.fielddefs.get(c.msgtype, ([], []))[1]
            has_header = (
                bool(fields) and fields[0][0] == 'header' and fields[0][1][1] == 'std_msgs/msg/Header'
            )
            mode[c.id] = ('cdr' if reader.is2 else 'deserialize') if has_header else 'record'
            sources[c.topic].add('record' if mode[c.id] == 'record' else 'header')
        pose_msgs = []
        first: dict[str, tuple[str, bytes]] = {}  # topic -> (type, first payload), for the source scan
        little, big = struct.Struct('<iI'), struct.Struct('>iI')
        for c, record_ns, raw in stored_messages(reader):
            first.setdefault(c.topic, (c.msgtype, raw))
            how = mode[c.id]
            is_pose = c.topic == topics.pose and c.msgtype == m.POSE_STAMPED
            if is_pose or how == 'deserialize':
                msg: Any = reader.deserialize(raw, c.msgtype)  # rosbags: object
                if is_pose:
                    pose_msgs.append(msg)
            if how == 'cdr':
                sec, nanosec = (little if raw[1] else big).unpack_from(raw, 4)
                ns = sec * 1_000_000_000 + nanosec
            elif how == 'deserialize':
                ns = header_stamp_ns(msg.header)
            else:
                ns = record_ns
            stamps[c.topic].append(ns)
            recorded[c.topic].append(record_ns)
        type_of = {name: info.msgtype or 'mixed types' for name, info in reader.topics.items()}
        listed = {name: info.msgcount for name, info in reader.topics.items()}
        span = (int(reader.start_time), int(reader.end_time) - 1) if reader.message_count else None
        looks = {topic: _first_look(reader, msgtype, raw) for topic, (msgtype, raw) in first.items()
                  if msgtype in _SOURCE_TYPES or msgtype in (m.IMU, m.VECTOR3_STAMPED)}
    repairs, refused = [], []
    for name in sorted(stamps):
        try:
            repair = compare_counts(path, name, recorded[name], listed[name], span, max_bad_fraction)
        except BagError as err:
            refused.append(str(err))
            continue
        if repair is not None:
            repairs.append(repair)

    summaries = tuple(
        _topic_summary(
            name,
            type_of[name],
            np.asarray(stamps[name], dtype=np.int64),
            '+'.join(sorted(sources[name])) or 'header',
            listed[name] if listed[name] != len(stamps[name]) else None,
        )
        for name in sorted(stamps)
    )
    firsts = [s.first_stamp for s in summaries if s.first_stamp is not None]
    lasts = [s.last_stamp for s in summaries if s.last_stamp is not None]
    air = next((s for s in summaries if s.name == topics.air_data and s.msgtype == m.VECTOR3_STAMPED), None)
    return BagInfo(
        path=str(path),
        storage=_storage(path),
        message_count=sum(s.count for s in summaries),
        start=min(firsts) if firsts else None,
        end=max(lasts) if lasts else None,
        topics=summaries,
        pose=_pose_summary(decode_pose(pose_msgs)) if pose_msgs else None,
        air_data_count=air.count if air else 0,
        topic_names=topics,
        sources=_source_candidates(summaries, looks, topics),
        repairs=tuple(repairs),
        refused=tuple(refused),
    )


#: Message type -> the source type it is read as (Vector3Stamped and Imu are decided per topic).
_SOURCE_TYPES = {
    m.POSE_STAMPED: 'pose', m.POSE_WITH_COVARIANCE_STAMPED: 'pose_covariance', m.POINT_STAMPED: 'point',
    m.NAV_SAT_FIX: 'navsatfix', m.FLUID_PRESSURE: 'baro', m.RANGE: 'altitude',
    m.TWIST_WITH_COVARIANCE_STAMPED: 'gnss_velocity', m.TWIST_STAMPED: 'gnss_velocity',
    m.MAGNETIC_FIELD: 'magnetometer',
}
#: Topics that carry an autopilot's own estimate (MAVROS's fused outputs, our imported references): they
#: are compared with, never fitted.
REFERENCE_TOPICS = re.compile(r'^(/reference/.*|.*/mavros/(local_position|global_position/'
                              r'(global|local|rel_alt|compass_hdg|gp_vel)|imu/data$).*)$')


@dataclass(frozen=True)
class _FirstLook:
    frame_id: str = ''
    has_orientation: bool = False
    covariance: bool = False
    altitude: float = 0.0


def _first_look(reader: object, msgtype: str, raw: bytes) -> _FirstLook:
    """What a topic's first message says: header frame, whether an Imu gives an orientation, whether a
    covariance is given, a baro's ISA altitude."""
    msg = reader.deserialize(raw, msgtype)  # type: ignore[attr-defined]
    has_orientation = msgtype == m.IMU and float(msg.orientation_covariance[0]) != -1.0 and any(
        (msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w))
    covariance = False
    if msgtype == m.NAV_SAT_FIX:
        covariance = int(msg.position_covariance_type) > 0 and float(np.max(msg.position_covariance)) > 0
    elif msgtype == m.TWIST_WITH_COVARIANCE_STAMPED:
        covariance = float(np.max(np.asarray(msg.twist.covariance)[[0, 7, 14]])) > 0
    elif msgtype == m.POSE_WITH_COVARIANCE_STAMPED:
        covariance = float(np.max(np.asarray(msg.pose.covariance)[[0, 7, 14]])) > 0
    altitude = 0.0
    if msgtype == m.FLUID_PRESSURE and 0 < float(msg.fluid_pressure) < 2e5:
        altitude = float(pressure_altitude(np.array([float(msg.fluid_pressure)]))[0])
    return _FirstLook(str(msg.header.frame_id), bool(has_orientation), bool(covariance), altitude)


def _source_name(topic: str, kind: str, taken: set[str]) -> str:
    base = 'ahrs' if kind == 'imu_orientation' else re.sub(r'[^a-z0-9_]+', '_', topic.lower()).strip('_')
    base = base if base and base[0].isalpha() and base not in _RESERVED else f'{kind}_{base}'.strip('_')
    name, i = base, 2
    while name in taken:
        name, i = f'{base}_{i}', i + 1
    taken.add(name)
    return name


_RESERVED = ('names', 'map_origin', 'pose', 'air_data', 'imu', 'accel', 'gyro')


def output_topics(topics: TopicNames) -> frozenset[str]:
    """The topics this package writes and publishes (never a measurement source)."""
    return frozenset(getattr(topics, key) for key in OUTPUT_TYPES)


def is_output_bag(info: BagInfo) -> bool:
    """The bag holds an estimate of this package: odometry and parameters on their output topics."""
    odometry, parameters = info.topic(info.topic_names.odometry), info.topic(info.topic_names.parameters)
    return (odometry is not None and odometry.msgtype == m.ODOMETRY and parameters is not None
            and parameters.msgtype == m.DIAGNOSTIC_ARRAY)


def _source_candidates(summaries: tuple[TopicSummary, ...], firsts: dict[str, _FirstLook],
                       topics: TopicNames) -> tuple[SourceCandidate, ...]:
    """Every topic that fits a source type, besides the contract's /pose and /air_data and our outputs."""
    out: list[SourceCandidate] = []
    taken: set[str] = set()
    outputs = output_topics(topics)
    for t in summaries:
        if t.name in outputs:
            continue
        look = firsts.get(t.name, _FirstLook())
        frame, has_orientation = look.frame_id, look.has_orientation
        note = ''
        if t.msgtype in _SOURCE_TYPES and t.name != topics.pose:
            kind = _SOURCE_TYPES[t.msgtype]
            if kind == 'point':
                note = 'or type radar, if it carries x = range m, y = azimuth rad, z = elevation rad'
        elif t.msgtype == m.VECTOR3_STAMPED and t.name != topics.air_data and frame not in ('base_link', ''):
            kind, note = 'radar', 'a Vector3Stamped not in base_link: read as radar range, azimuth, elevation'
        elif t.msgtype == m.IMU and has_orientation:
            kind, note = 'imu_orientation', 'the Imu messages carry an orientation (AHRS)'
        else:
            continue
        reference = bool(REFERENCE_TOPICS.match(t.name))
        if reference:
            note = "the autopilot's own estimate: a reference, not fitted"
        out.append(SourceCandidate(t.name, t.msgtype, kind, _source_name(t.name, kind, taken), t.count,
                                   t.mean_rate, frame, note, reference, look.covariance, look.altitude))
    return tuple(out)


def choose_imu_topic(info: BagInfo) -> str | None:
    """The IMU topic of a bag: topics.imu when it is an Imu topic, else a raw IMU (MAVROS data_raw, or
    one without orientation), else the first Imu topic; None without any."""
    outputs = output_topics(info.topic_names)
    imus = [t for t in info.topics if t.msgtype == m.IMU and t.count and t.name not in outputs]
    if not imus:
        return None
    names = [t.name for t in imus]
    if info.topic_names.imu in names:
        return info.topic_names.imu
    raw = [n for n in names if n.endswith('data_raw')]
    if raw:
        return raw[0]
    plain = [n for n in names if not REFERENCE_TOPICS.match(n)]
    return (plain or names)[0]


def format_sources(info: BagInfo) -> str:
    """The source candidates as lines for ``fse info`` ('' when there are none)."""
    if not info.sources:
        return ''
    rows = [f'  {c.topic}: {c.kind} ({c.msgtype}, {c.count} messages, {c.mean_rate:.2f} Hz'
            + (f', frame {c.frame_id}' if c.frame_id else '') + ')' + (f': {c.note}' if c.note else '')
            for c in info.sources]
    return 'measurement sources (config sources.*):\n' + '\n'.join(rows)


def _fmt(value: float | None, spec: str) -> str:
    return '-' if value is None else format(value, spec)


def format_bag_info(info: BagInfo) -> str:
    """A readable multi-line table of a BagInfo (for ``fse info``; the config suggestion is the CLI's)."""
    head = (
        'topic',
        'type',
        'count',
        'first [s]',
        'last [s]',
        'duration [s]',
        'rate [Hz]',
        'max gap [s]',
        'gaps',
        'stamps',
    )
    rows = [head] + [
        (
            t.name,
            t.msgtype,
            str(t.count) + (f' of {t.listed} listed' if t.listed is not None else ''),
            _fmt(t.first_stamp, '.6f'),
            _fmt(t.last_stamp, '.6f'),
            f'{t.duration:.3f}',
            f'{t.mean_rate:.2f}',
            f'{t.largest_gap:.4f}',
            str(t.gaps),
            t.stamp_source + (f', {t.non_increasing} not increasing' if t.non_increasing else ''),
        )
        for t in info.topics
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    numeric = {2, 3, 4, 5, 6, 7, 8}

    def line(row: tuple[str, ...]) -> str:
        cells = zip(row, widths, strict=True)
        return '  '.join(c.rjust(w) if i in numeric else c.ljust(w) for i, (c, w) in enumerate(cells))

    title = (
        f'{info.path} ({info.storage}): {len(info.topics)} topics, {info.message_count} messages, '
        f'{_fmt(info.start, ".6f")} .. {_fmt(info.end, ".6f")} s ({info.duration:.3f} s)'
    )
    out = [title, line(head), '  '.join('-' * w for w in widths)]
    out += [line(r).rstrip() for r in rows[1:]]
    if info.pose is not None:
        p = info.pose
        out.append(
            f'pose {info.topic_names.pose}: position range {p.position_range:.3f} m, max |p| '
            f'{p.position_max_abs:.3f} m, orientation {"valid" if p.orientation_valid else "NOT unit"}, '
            f'yaw range {p.yaw_range:.4f} rad' + (f', {p.nonfinite} non-finite' if p.nonfinite else '')
        )
    return '\n'.join(out)
