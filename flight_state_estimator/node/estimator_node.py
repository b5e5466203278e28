"""The node ``estimator``: the schema's parameters, settings from them, and one estimate's latched topics.

The messages published are the bytes written into the output bag (``bagio.output_streams``), so topics
and bag cannot disagree. Bag mode publishes the whole batch with reliable + transient_local QoS (history
depth = size of the batch), so that a subscriber that joins late still receives all of it.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .. import params
from ..bagio import output_streams
from .parameters import declare_schema, parameter_values

__all__ = ['EstimatorNode', 'latched_qos', 'message_type']

_ACK_TIMEOUT = 10.0  # s: longest wait for matched reliable subscribers to acknowledge the batch


class EstimatorNode(Node):
    """Declares the schema parameters and publishes an estimate; the work is in ``pipeline``."""

    def __init__(self, params_files: Sequence[str] = (), **kwargs: Any) -> None:
        super().__init__(params.NODE_NAME, **kwargs)
        self.params_files = tuple(params_files)  # --params-file arguments: the report's provenance
        self._publishers_by_topic: dict[str, Any] = {}
        self._declared = declare_schema(self)

    def parameter_values(self) -> dict[str, Any]:
        """Flat key -> plain Python value of every schema/dynamic parameter and unknown override."""
        return parameter_values(self, self._declared)

    def settings(self) -> params.Settings:
        """Validated settings from the parameters; ConfigError lists every bad key."""
        values = params.validate([('parameters', self.parameter_values())])
        return dataclasses.replace(params.build_settings(values), config_files=self.params_files)

    def publish_outputs(self, outputs: Any, settings: params.Settings, frames: Any = None) -> int:
        """Publish one estimate on the output topics (latched); returns the number of messages.
        ``frames``: the frames written (``pipeline.RunResult.frames``; default ``settings.frames``)."""
        count = 0
        for topic, msg_type, messages in _output_streams(outputs, settings, frames):
            payloads = [bytes(raw) for _, raw in messages]
            if msg_type is None:
                self.get_logger().warning(f'{topic}: tf2_msgs is not installed, not published (the output '
                                          'bag has it)')
                continue
            publisher = self.create_publisher(msg_type, topic, latched_qos(len(payloads)))
            self._publishers_by_topic[topic] = publisher
            for payload in payloads:
                publisher.publish(payload)
            count += len(payloads)
        return count

    def wait_delivered(self, timeout: float = _ACK_TIMEOUT) -> bool:
        """Wait until matched reliable subscribers acknowledged everything published (or timeout)."""
        deadline = Duration(seconds=timeout)
        return all(p.wait_for_all_acked(deadline) for p in self._publishers_by_topic.values())


def latched_qos(depth: int) -> QoSProfile:
    """Reliable + transient_local, keep last ``depth``: late subscribers still get the messages."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(1, depth),
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def message_type(msgtype: str) -> Any:
    """The rclpy class of 'pkg/msg/Name', or None where that package is not installed (tf2_msgs is not
    on PyPI: present with a ROS install from apt)."""
    package, _, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError):
        return None


def _output_streams(outputs: Any, settings: params.Settings,
                    frames: Any = None) -> Iterator[tuple[str, Any, Iterable[Any]]]:
    """(topic, rclpy message type or None, serialized messages) of one estimate, as the bag has them."""
    for topic, msgtype, items in output_streams(outputs, settings.topics, frames or settings.frames):
        yield topic, message_type(msgtype), items
