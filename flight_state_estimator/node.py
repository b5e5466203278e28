"""The ROS 2 node `estimator` (executable ``estimator``): the only importer of rclpy.

Bag mode (parameter ``input_bag`` set): read the parameters, validate them with the one schema
(``config``), run the same pipeline as ``fse estimate``, write ``output_bag`` and the flight-test
``report`` (.html or .pdf) if set, and publish the results once on the output topics with reliable +
transient_local QoS (history depth = size of the batch), so that a subscriber that joins late still
receives the whole batch. Then exit 0 after ``linger`` seconds, or keep spinning until shutdown with
``keep_alive``.

Every schema key is declared as a read-only parameter with a descriptor (description, unit, rule)
and dynamic typing: the types are checked by ``config.validate``, which accepts ``-p gravity:=9`` (an
INTEGER) for a float key and reports every bad key at once. Overrides that match no key are reported
as unknown keys, not silently ignored. The messages published are the bytes written into the output
bag (``bagio.messages`` encoders), so topics and bag cannot disagree.

Live mode (subscribe, buffer a window, estimate) is a later feature: without ``input_bag`` the node
exits with a one-line error.
"""

from __future__ import annotations

import array
import logging
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from . import config
from .errors import ConfigError, FseError

__all__ = ['EstimatorNode', 'main']

#: rclpy's own parameters and QoS overrides: never reported as unknown keys.
_ROS_OWN_PREFIXES = ('qos_overrides.', 'use_sim_time', 'start_type_description_service')
_ACK_TIMEOUT = 10.0  # s: longest wait for matched reliable subscribers to acknowledge the batch


class EstimatorNode(Node):
    """Declares the schema parameters and publishes an estimate; the work is in ``pipeline``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(config.NODE_NAME, **kwargs)
        self._declared: list[str] = []
        self._publishers_by_topic: dict[str, Any] = {}
        self._declare_schema()

    # ------------------------------------------------------------------------------ parameters

    def _declare_schema(self) -> None:
        for entry in config.SCHEMA:
            self.declare_parameter(entry.key, _ros_default(entry.default), _descriptor(entry))
            self._declared.append(entry.key)
        for name in self._override_names():
            entry = config.entry_by_key(name)
            if isinstance(entry, config.DynamicEntry):
                self.declare_parameter(name, None, _dynamic_descriptor(name, entry))
                self._declared.append(name)

    def _override_names(self) -> list[str]:
        # rclpy keeps the --params-file / -p values of this node here; there is no public accessor,
        # and without it a misspelt key would be silently ignored (test_node checks this still works).
        return sorted(getattr(self, '_parameter_overrides', {}))

    def parameter_values(self) -> dict[str, Any]:
        """Flat key -> plain Python value of every schema/dynamic parameter and unknown override."""
        flat = {name: _plain(self.get_parameter(name).value) for name in self._declared}
        for name in self._override_names():
            if name not in flat and not name.startswith(_ROS_OWN_PREFIXES):
                flat[name] = _plain(self._parameter_overrides[name].value)  # unknown: validate names it
        return flat

    def settings(self) -> config.Settings:
        """Validated settings from the parameters; ConfigError lists every bad key."""
        values = config.validate([('parameters', self.parameter_values())])
        return config.build_settings(values)

    # ------------------------------------------------------------------------------ publishing

    def publish_outputs(self, outputs: Any, settings: config.Settings) -> int:
        """Publish one estimate on the output topics (latched); returns the number of messages."""
        count = 0
        for topic, msg_type, messages in _output_streams(outputs, settings):
            payloads = [bytes(raw) for _, raw in messages]
            if msg_type is None:
                self.get_logger().warning(f'{topic}: tf2_msgs is not installed, not published (the output '
                                          'bag has it)')
                continue
            publisher = self.create_publisher(msg_type, topic, _latched_qos(len(payloads)))
            self._publishers_by_topic[topic] = publisher
            for payload in payloads:
                publisher.publish(payload)
            count += len(payloads)
        return count

    def wait_delivered(self, timeout: float = _ACK_TIMEOUT) -> bool:
        """Wait until matched reliable subscribers acknowledged everything published (or timeout)."""
        deadline = Duration(seconds=timeout)
        return all(p.wait_for_all_acked(deadline) for p in self._publishers_by_topic.values())


def _ros_default(value: Any) -> Any:
    return list(value) if isinstance(value, (list, tuple)) else value


def _descriptor(entry: config.Entry) -> ParameterDescriptor:
    unit = f' [{entry.unit}]' if entry.unit else ''
    return ParameterDescriptor(
        name=entry.key, description=f'{entry.description}{unit}',
        additional_constraints=f'{entry.rule()}; default {config.to_text(entry.default)}',
        read_only=True, dynamic_typing=True,
    )


def _dynamic_descriptor(name: str, entry: config.DynamicEntry) -> ParameterDescriptor:
    unit = config.PARAMETER_UNITS.get(name.split('.', 1)[1], '')
    return ParameterDescriptor(name=name, description=f'{entry.description} [{unit}]',
                               additional_constraints=entry.rule(), read_only=True, dynamic_typing=True)


def _plain(value: Any) -> Any:
    """rclpy parameter value -> plain Python (arrays to lists; NOT_SET, from a YAML ``[]``, to [])."""
    if value is None:
        return []
    if isinstance(value, (array.array, tuple, list)) or type(value).__name__ == 'ndarray':
        return [v.item() if hasattr(v, 'item') else v for v in value]
    return value


def _latched_qos(depth: int) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(1, depth),
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _output_streams(outputs: Any, settings: config.Settings) -> Iterator[tuple[str, Any, Iterable]]:
    """(topic, rclpy message type or None, serialized messages) of one estimate, as the bag has them."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Odometry

    from .bagio import messages as m
    from .bagio import output_streams

    types = {m.ODOMETRY: Odometry, m.VECTOR3_STAMPED: Vector3Stamped, m.DIAGNOSTIC_ARRAY: DiagnosticArray,
             m.TF_MESSAGE: _tf_message_type()}
    for topic, msgtype, items in output_streams(outputs, settings.topics, settings.frames):
        yield topic, types[msgtype], items


def _tf_message_type() -> Any:
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:  # not on PyPI: present with a ROS install from apt
        return None
    return TFMessage


# ---------------------------------------------------------------------------------------------- main


class _RosLogHandler(logging.Handler):
    """Forwards the package's Python log records (e.g. per-iteration progress) to the node's logger."""

    def __init__(self, node: Node) -> None:
        super().__init__()
        self._logger = node.get_logger()

    def emit(self, record: logging.LogRecord) -> None:
        message = self.format(record)
        if record.levelno >= logging.ERROR:
            self._logger.error(message)
        elif record.levelno >= logging.WARNING:
            self._logger.warning(message)
        elif record.levelno >= logging.INFO:
            self._logger.info(message)
        else:
            self._logger.debug(message)


def _attach_logging(node: Node) -> None:
    logger = logging.getLogger('flight_state_estimator')
    logger.handlers[:] = [_RosLogHandler(node)]
    logger.setLevel(logging.INFO)
    logger.propagate = False


def run_bag_mode(node: EstimatorNode) -> int:
    """Estimate from the bag, publish, then linger or keep alive; returns the exit code."""
    from . import pipeline

    settings = node.settings()
    if not settings.input_bag:
        raise ConfigError("parameter 'input_bag' is required: live mode (estimating from the live topics) "
                          'is not implemented yet; give -p input_bag:=BAG')
    result = pipeline.run(settings)
    count = node.publish_outputs(result.outputs, settings)
    node.get_logger().info(f'published {count} messages (transient_local) on the output topics')
    code = 0
    if not result.converged:
        node.get_logger().warning(f'not converged: {" ".join(result.message.split())}')
        code = pipeline.EXIT_NOT_CONVERGED
    node.wait_delivered()
    try:
        if settings.keep_alive:
            rclpy.spin(node)
        else:
            _spin_for(node, settings.linger)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # the normal end of keep_alive: the results were published
    return code


def _spin_for(node: Node, seconds: float) -> None:
    end = time.monotonic() + seconds
    while rclpy.ok(context=node.context) and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=min(0.1, max(0.0, end - time.monotonic())))


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run flight_state_estimator estimator``; returns the exit code."""
    try:
        rclpy.init(args=args)
    except Exception as err:  # rclpy's RCLError: unparsable --ros-args or params file
        print(f'estimator: error: {" ".join(str(err).split())}', file=sys.stderr)
        return ConfigError.exit_code
    node = None
    code = 0
    try:
        node = EstimatorNode()
        _attach_logging(node)
        code = run_bag_mode(node)
    except FseError as err:
        message = ' '.join(str(err).split())
        if node is not None:
            node.get_logger().error(message)
        else:
            print(f'estimator: error: {message}', file=sys.stderr)
        code = err.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130  # interrupted before the results were published
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
