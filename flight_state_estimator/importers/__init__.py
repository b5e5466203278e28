"""Autopilot logs into the contract: PX4 ULog (pyulog), ArduPilot DataFlash (pymavlink), px4_msgs bags.

An adapter around the core, like ``bagio``: each format has one module that reads it into plain
arrays and one mapping module that turns those into the core's ``FlightRecord`` in ROS conventions
(body FLU, world ENU, SI units, quaternions xyzw), with every conversion of that format in one tested
place (``px4``: ULog and px4_msgs bags share it; ``ardupilot``). The result is an ``ImportedFlight``:
the record on the topics below (the same ones ``fse import`` writes into a bag, so a log and its
imported bag read alike), the autopilot's own estimate as references (never a measurement), the log's
parameters and the config values they give (``config``, with the parameter each came from).

Topics and source names of an imported flight:

========================== ======================================= ==================
topic                      what                                    config
========================== ======================================= ==================
``/imu``                   sensor_msgs/Imu, base_link FLU           topics.imu
``/gnss/fix``              NavSatFix, fixed samples only            sources.gnss
``/gnss/velocity``         TwistWithCovarianceStamped, ENU          sources.gnss_velocity
``/baro``                  FluidPressure, Pa                        sources.baro
``/mag``                   MagneticField, T, base_link FLU          sources.mag
``/air_data``              Vector3Stamped, x = true airspeed        air_data (airspeed)
``/pose``                  PoseStamped: external vision (PX4 EV)    pose
``/reference/odometry``    Odometry: the autopilot's estimate       (reference)
``/reference/bias/*``      Vector3Stamped: its IMU bias estimate    (reference)
========================== ======================================= ==================
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from .. import bagio
from ..bagio import px4 as px4_bag
from ..bagio.log_config import LOG_CONFIG_TOPIC, ConfigValue
from ..bagio.tf import read_static_transforms
from ..core.options import SOURCE_KINDS
from ..core.records import FlightRecord
from ..core.transform_tree import TransformTree
from ..errors import BagError, InputError
from .common import rate
from .dataflash import read_dataflash
from .flight import TOPICS, ImportedFlight
from .px4 import flight_from_topics
from .ulog import read_ulog

__all__ = [
    'LOG_SUFFIXES',
    'TOPICS',
    'ImportedFlight',
    'is_log',
    'open_flight',
    'read_log',
    'read_px4_bag',
    'record_for',
    'describe',
    'import_log',
]

#: File name endings read as autopilot logs (anything else is a bag).
LOG_SUFFIXES = ('.ulg', '.bin', '.log')


def is_log(path: str | Path) -> bool:
    """Whether ``path`` is an autopilot log (by its ending; a bag otherwise)."""
    path = Path(path)
    return path.is_file() and path.suffix.lower() in LOG_SUFFIXES


def read_log(path: str | Path) -> ImportedFlight:
    """Read a PX4 ULog (.ulg) or ArduPilot DataFlash log (.bin / .log) into an ImportedFlight.

    Raises BagError (exit 4) for a file that cannot be read, InputError (exit 3) for one without the
    IMU, each one line naming the file.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such log (give a PX4 .ulg or ArduPilot .bin / .log, or a bag)')
    if path.suffix.lower() == '.ulg':
        return read_ulog(path)
    return read_dataflash(path)


def record_for(flight: ImportedFlight, topics: Any, sources: Any = ()) -> FlightRecord:
    """The record a config asks of an imported flight: the IMU, /pose and air data on ``topics``
    (``params.names.TopicNames``) and every configured source (``core.options.SourceOptions``) by its topic,
    renamed to its config name, as reading the imported bag would give it.

    Raises InputError naming the topic when the log has no series there (or one of another type).
    """
    r = flight.record
    present = _present(flight)
    if topics.imu != TOPICS['imu']:
        raise InputError(
            f'{r.source}: an imported log has its IMU on {TOPICS["imu"]}, not {topics.imu}; '
            f'set topics.imu: {TOPICS["imu"]} (topics of the log: {present})'
        )
    chosen = []
    for so in sources:
        series = next((s for s in r.sources if s.topic == so.topic), None)
        if series is None and so.kind == 'imu_orientation':
            continue  # read from the IMU by the core, as for a bag
        if series is None:
            raise InputError(
                f'{r.source}: topic {so.topic} of source {so.name} ({so.kind}) is not in the log; '
                f'topics of the log: {present}; set sources.{so.name}.topic or remove {so.name} '
                'from sources.names'
            )
        if series.kind != so.kind:
            raise InputError(
                f'{r.source}: topic {so.topic} of source {so.name} is a {series.kind} '
                f'({" or ".join(SOURCE_KINDS[series.kind].msgtypes)}), but sources.{so.name}.type is '
                f'{so.kind}; fix sources.{so.name}.type'
            )
        chosen.append(dataclasses.replace(series, name=so.name))
    return dataclasses.replace(
        r,
        pose=r.pose if topics.pose == TOPICS['pose'] else None,
        air_data=r.air_data if topics.air_data == TOPICS['air_data'] else None,
        sources=tuple(chosen),
        map_origin=None,  # set by geodesy.localize from the config, as for a bag
    )


def _present(flight: ImportedFlight) -> str:
    r = flight.record
    items = [f'{TOPICS["imu"]} (imu)']
    items += [f'{TOPICS["pose"]} (pose)'] if r.pose is not None else []
    items += [f'{TOPICS["air_data"]} (air data)'] if r.air_data is not None else []
    items += [f'{s.topic} ({s.kind})' for s in r.sources]
    return ', '.join(items)


def read_px4_bag(path: str | Path) -> ImportedFlight | None:
    """A bag of px4_msgs topics (``bagio.px4``) as an ImportedFlight mapped like a ULog, or None when the
    bag has none or also has a sensor_msgs/Imu topic (then it is read as a ROS bag). The GNSS antenna
    offset comes from the bag's static TF: base_link to the first frame named like 'gps' / 'gnss'."""
    path = Path(path)
    if not path.exists() or is_log(path):
        return None
    names = px4_bag.px4_topic_names(path)
    if not any(t.endswith('sensor_combined') or t.endswith('sensor_gyro') for t in names):
        return None
    flight = flight_from_topics(
        px4_bag.read_px4_topics(path),
        {},
        source=str(path),
        log_format='px4_msgs',
        autopilot='PX4 (px4_msgs bag)',
    )
    _gnss_lever_arm_from_tf(flight, read_static_transforms(path))
    return flight


def _gnss_lever_arm_from_tf(flight: ImportedFlight, edges: list) -> None:
    if not edges:
        return
    tree = TransformTree(edges)
    antenna = next((f for f in tree.frames if any(k in f.lower() for k in ('gps', 'gnss'))), None)
    found = None if antenna is None else tree.pose_in('base_link', antenna)
    if found is None:
        return
    arm = [round(float(x), 6) for x in found[1]]
    for source in ('gnss', 'gnss_velocity'):
        if flight.source_named(source) is not None:
            flight.config.append(
                ConfigValue(f'sources.{source}.lever_arm', arm, f'/tf_static base_link -> {antenna}')
            )


def open_flight(path: str | Path) -> ImportedFlight | None:
    """An autopilot log or a px4_msgs bag as an ImportedFlight; None for any other bag."""
    if is_log(path):
        return read_log(path)
    return read_px4_bag(path)


def describe(flight: ImportedFlight) -> str:
    """A readable summary of an imported flight (for `fse info LOG`): what was found, on which topic."""
    r = flight.record
    imu = r.imu
    lines = [
        f'{r.source} ({flight.log_format}, {flight.autopilot or "unknown autopilot"}): '
        f'{imu.t[-1] - imu.t[0]:.1f} s, GNSS {flight.gnss_status.replace("_", " ")}',
        f'  {TOPICS["imu"]}: imu, {imu.t.size} samples, {rate(imu.t):.1f} Hz',
    ]
    if r.pose is not None:
        lines.append(
            f'  {TOPICS["pose"]}: pose (external vision), {r.pose.t.size} samples, {rate(r.pose.t):.1f} Hz'
        )
    if r.air_data is not None:
        lines.append(
            f'  {TOPICS["air_data"]}: air data (airspeed), {r.air_data.t.size} samples, '
            f'{rate(r.air_data.t):.1f} Hz'
        )
    for s in r.sources:
        lines.append(f'  {s.topic}: source {s.name} ({s.kind}), {s.t.size} samples, {rate(s.t):.1f} Hz')
    for ref in r.references:
        lines.append(
            f'  {ref.topic}: reference {ref.name} ({ref.description}), {ref.t.size} samples, '
            f'{", ".join(ref.data)}'
        )
    lines += [f'  note: {n}' for n in flight.notes]
    return '\n'.join(lines)


def import_log(
    path: str | Path, output: str | Path, *, storage: str = 'mcap', overwrite: bool = False
) -> str:
    """`fse import`: the log (or px4_msgs bag) as a rosbag2 bag on ``TOPICS``; returns what was written,
    one line. The bag's own generated config is the log's (the parameters go along)."""
    source, target = Path(path), Path(output)
    if not source.exists():
        raise BagError(f'{source}: no such log (give a PX4 .ulg, an ArduPilot .bin / .log or a px4_msgs bag)')
    if target.exists() and not overwrite:
        raise BagError(f'{target}: exists; allow replacing it with --overwrite')
    if target.resolve() == source.resolve():
        raise BagError(f'{target}: the bag would replace the log; choose another output')
    flight = open_flight(source)
    if flight is None:
        raise BagError(
            f'{source}: neither an autopilot log (.ulg, .bin, .log) nor a bag of px4_msgs topics; a ROS '
            'bag is read by fse estimate as it is'
        )
    bagio.write_input_bag(
        target,
        flight.record,
        storage=storage,
        overwrite=overwrite,
        log_config=(flight.parameters, flight.config, flight.notes),
    )
    r = flight.record
    topics = (
        [TOPICS['imu']]
        + ([TOPICS['pose']] if r.pose is not None else [])
        + ([TOPICS['air_data']] if r.air_data is not None else [])
        + [s.topic for s in r.sources]
        + [ref.topic for ref in r.references]
    )
    return f'{flight.log_format}, {flight.autopilot}: {", ".join(topics)}, {LOG_CONFIG_TOPIC}'

