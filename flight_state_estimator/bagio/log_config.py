"""A log's config values in a bag: ``ConfigValue`` and the /autopilot/parameters message that carries them.

`fse import` writes the log's parameters, the config values ``importers`` derived from them and its notes
once as a diagnostic_msgs/DiagnosticArray on ``LOG_CONFIG_TOPIC`` (status ``autopilot/parameters``: name
-> value; ``fse/log_config``: config key -> JSON {"value", "origin"}; ``fse/log_notes``), and
`fse estimate` / `fse info` read them back. ``ConfigValue`` lives here, on the bag side, so that
``importers`` (which builds them) imports bag I/O and never the reverse.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import messages as m
from .opening import open_bag
from .stamps import seconds_to_ns

__all__ = ['LOG_CONFIG_TOPIC', 'ConfigValue', 'encode_log_config', 'read_log_config']

LOG_CONFIG_TOPIC = '/autopilot/parameters'
_T = m.TYPESTORE.types


@dataclass(frozen=True)
class ConfigValue:
    """One config value a log gives: key, value, and where it came from (a parameter name and value)."""

    key: str
    value: Any
    origin: str


def encode_log_config(
    t: float, parameters: dict[str, float], config: Sequence[ConfigValue], notes: Sequence[str]
) -> Iterator[tuple[int, memoryview]]:
    """The log's parameters, derived config values and notes, once at t (s)."""
    KeyValue = _T['diagnostic_msgs/msg/KeyValue']
    Status: Any = _T['diagnostic_msgs/msg/DiagnosticStatus']  # a generated class: its constants are untyped
    Header, Time = _T['std_msgs/msg/Header'], _T['builtin_interfaces/msg/Time']
    ns = int(seconds_to_ns(np.array([t]), name='log_config.t')[0])
    statuses = [
        Status(
            level=Status.OK,
            name='autopilot/parameters',
            message='',
            hardware_id='',
            values=[KeyValue(key=k, value=repr(float(v))) for k, v in parameters.items()],
        ),
        Status(
            level=Status.OK,
            name='fse/log_config',
            message='',
            hardware_id='',
            values=[
                KeyValue(key=c.key, value=json.dumps({'value': c.value, 'origin': c.origin})) for c in config
            ],
        ),
        Status(
            level=Status.OK,
            name='fse/log_notes',
            message='',
            hardware_id='',
            values=[KeyValue(key=str(i), value=n) for i, n in enumerate(notes)],
        ),
    ]
    msg = _T[m.DIAGNOSTIC_ARRAY](
        header=Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=''),
        status=statuses,
    )
    yield ns, m.TYPESTORE.serialize_cdr(msg, m.DIAGNOSTIC_ARRAY)


def read_log_config(path: str | Path) -> tuple[dict[str, float], list[ConfigValue], list[str]] | None:
    """(parameters, config values, notes) of a bag `fse import` wrote, else None."""
    with open_bag(path) as reader:
        connections = [
            c for c in reader.connections if c.topic == LOG_CONFIG_TOPIC and c.msgtype == m.DIAGNOSTIC_ARRAY
        ]
        if not connections:
            return None
        msg: Any = None
        for c, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, c.msgtype)
    if msg is None:
        return None
    parameters: dict[str, float] = {}
    config: list[ConfigValue] = []
    notes: list[str] = []
    for status in msg.status:
        if status.name == 'autopilot/parameters':
            parameters = {kv.key: float(kv.value) for kv in status.values}
        elif status.name == 'fse/log_config':
            for kv in status.values:
                item = json.loads(kv.value)
                config.append(ConfigValue(kv.key, item['value'], item['origin']))
        elif status.name == 'fse/log_notes':
            notes = [kv.value for kv in status.values]
    return parameters, config, notes
