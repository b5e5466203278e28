"""px4_msgs topics of a ROS 2 bag (PX4's uXRCE-DDS bridge, ``/fmu/out/*``) as PX4 topics for
``importers.px4``, and the bag's static transforms.

The message types come from the definitions the bag itself carries (an .mcap stores every schema; a
sqlite3 bag of rosbag2 Iron or later has them in its metadata), so no px4_msgs install is needed:
rosbags' ``AnyReader`` registers them. Every field becomes an array named as in a ULog (arrays
flattened: ``gyro_rad[0]``), so the mapping is the ULog's. Versioned topic names (``vehicle_status_v1``)
lose their suffix; ``/fmu/out/sensor_mag`` and ``/fmu/out/sensor_mag_1`` stay different instances. The
bag's static transforms come from ``bagio.tf``.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from flight_state_estimator.errors import InputError

from .opening import ROSBAGS_ERRORS, open_bag

__all__ = ['PX4_PREFIX', 'px4_topic_names', 'read_px4_topics']

PX4_PREFIX = 'px4_msgs/msg/'
_VERSION = re.compile(r'_v\d+$')
_INSTANCE = re.compile(r'^(.*)_(\d)$')


def px4_topic_names(path: str | Path) -> dict[str, str]:
    """Topic -> px4_msgs type of a bag's px4_msgs topics ({} for a bag without any)."""
    with open_bag(path) as reader:
        return {c.topic: c.msgtype for c in reader.connections if c.msgtype.startswith(PX4_PREFIX)}


def _uorb_name(topic: str) -> tuple[str, int]:
    """('sensor_combined', instance) of '/fmu/out/sensor_combined' (a trailing _<digit> is an instance)."""
    name = _VERSION.sub('', topic.rstrip('/').rsplit('/', 1)[-1])
    match = _INSTANCE.match(name)
    return (match.group(1), int(match.group(2))) if match else (name, 0)


def _columns(msgs: list[Any], msgtype: str, typestore: Any) -> dict[str, np.ndarray]:
    """field -> (N,) array; array fields as name[i]; nested messages and strings left out."""
    fields = typestore.fielddefs[msgtype][1]
    out: dict[str, np.ndarray] = {}
    for name, _ in fields:
        values = [getattr(msg, name) for msg in msgs]
        first = values[0] if values else None
        if isinstance(first, np.ndarray):
            stacked = np.asarray(np.stack(values), dtype=np.float64)
            for i in range(stacked.shape[1]):
                out[f'{name}[{i}]'] = stacked[:, i]
        elif isinstance(first, (bool, int, float, np.number)):
            out[name] = np.asarray(values, dtype=np.float64)
    return out


def read_px4_topics(path: str | Path) -> dict[str, list[dict[str, np.ndarray]]]:
    """PX4 topics (``importers.px4.Topics``) of a bag's px4_msgs topics. Raises BagError for an
    unreadable bag, InputError when a px4_msgs type has no definition in the bag."""
    path = Path(path)
    by_topic: dict[str, list] = {}
    with open_bag(path) as reader:
        connections = [c for c in reader.connections if c.msgtype.startswith(PX4_PREFIX)]
        missing = sorted({c.msgtype for c in connections if c.msgtype not in reader.typestore.fielddefs})
        if missing:
            raise InputError(
                f'{path}: the bag carries no message definition of {", ".join(missing)}; record '
                'with a rosbag2 that stores them (mcap, or sqlite3 from Iron on)'
            )
        for c, _, raw in reader.messages(connections=connections) if connections else ():
            try:
                by_topic.setdefault(c.topic, [c.msgtype]).append(reader.deserialize(raw, c.msgtype))
            except ROSBAGS_ERRORS as err:
                raise InputError(
                    f'{path}: topic {c.topic}: a {c.msgtype} message cannot be decoded with the '
                    f'definition the bag carries ({" ".join(str(err).split())})'
                ) from err
        typestore = reader.typestore
        topics: dict[str, dict[int, dict[str, np.ndarray]]] = {}
        for topic, (msgtype, *msgs) in by_topic.items():
            name, instance = _uorb_name(topic)
            topics.setdefault(name, {})[instance] = _columns(msgs, msgtype, typestore)
    return {name: [found[i] for i in sorted(found)] for name, found in topics.items()}
