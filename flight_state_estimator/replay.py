"""`replay` (``ros2 run flight_state_estimator replay``, also `fse replay`): bags back onto topics.

Publishes the messages of an output bag (smoothed odometry, wind, biases, parameters, and /tf where
tf2_msgs is installed) and optionally of an input bag (``--input``: the raw IMU, pose and air data), merged
in record-time order, at the recorded timing scaled by ``--rate``, with rosgraph_msgs/Clock on /clock
before every new record time, so nodes with ``use_sim_time`` follow the bag. The payloads are the
recorded CDR bytes, published as they are (a ROS 1 bag's are converted by ``bagio``), so every stamp
and value arrives exactly as recorded. With ``rclpy`` this module is the second (and last) importer of
rclpy; bags are read through ``bagio`` only.

QoS, as ``ros2 bag play`` adapts it: a topic whose recorded publishers all offered transient_local (the
biases, path and parameters of an output bag) is latched (reliable, transient_local, depth 1), so a
subscriber that joins later still gets it; in a bag without recorded QoS profiles, a topic with a single
message is latched. Every other topic is reliable and volatile with a deep history; /clock is reliable
(rclpy's and rclcpp's best-effort clock subscriptions receive it too). Ctrl-C (or SIGTERM) ends the
replay, exit 0.
"""

from __future__ import annotations

import argparse
import heapq
import importlib
import math
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from . import bagio
from .errors import BagError, ConfigError, FseError
from .replay_args import replay_parser, split_ros_args

__all__ = ['ReplayPlan', 'main', 'plan_replay', 'run', 'schedule']

_NS = 1_000_000_000
_SERIES_DEPTH = 1000  # history of a replayed series topic (reliable: room while a subscriber catches up)
_ACK_TIMEOUT = 5.0  # s: at the end, longest wait for reliable subscribers to acknowledge everything
_SLEEP_SLICE = 0.1  # s: longest single sleep, so Ctrl-C is noticed quickly


@dataclass(frozen=True)
class ReplayPlan:
    """What to replay: bags, topic -> (type name, latched), first and last record time (int ns), options;
    wait_for: topics that need a matched subscriber before the replay starts."""

    bags: tuple[str, ...]
    topics: dict[str, tuple[str, bool]]
    start_ns: int
    end_ns: int
    rate: float
    loop: bool
    delay: float
    clock: bool
    wait_for: tuple[str, ...] = ()


def plan_replay(args: argparse.Namespace) -> ReplayPlan:
    """Check the arguments and read the bags' topics; ConfigError / BagError in one line."""
    problems = []
    if not (math.isfinite(args.rate) and args.rate > 0):
        problems.append(f'--rate must be a finite number > 0, got {args.rate:g}')
    for name in ('start', 'delay'):
        value = getattr(args, name)
        if not (math.isfinite(value) and value >= 0):
            problems.append(f'--{name} must be a finite number >= 0, got {value:g}')
    bags = tuple(str(b) for b in (args.output, args.input) if b)
    if not bags:
        problems.append('give an output bag to replay, --input BAG, or both')
    if problems:
        raise ConfigError('; '.join(problems))
    infos = [bagio.bag_topics(bag, verify=True) for bag in bags]  # read short: a warning, or refused
    topics: dict[str, tuple[str, bool]] = {}
    for info in infos:
        for topic, (msgtype, count) in info.topics.items():
            if topic in topics and topics[topic][0] != msgtype:
                raise BagError(f'{info.path}: topic {topic} has type {msgtype}, but {topics[topic][0]} in '
                               f'{bags[0]}; replay bags that agree on their topic types')
            topics[topic] = (msgtype, _latched(info, topic, count) and topic not in topics)
    if not any(count for info in infos for _, count in info.topics.values()):
        raise BagError(f'{", ".join(bags)}: no messages to replay')
    known = set(topics) | ({'/clock'} if args.clock else set())
    unknown = [topic for topic in args.wait_for if topic not in known]
    if unknown:
        raise ConfigError(f'--wait-for {unknown[0]}: not a replayed topic (replayed: '
                          f'{", ".join(sorted(known))})')
    start = min(info.start_ns for info in infos) + int(round(args.start * _NS))
    end = max(info.end_ns for info in infos)
    if start > end:
        raise ConfigError(f'--start {args.start:g} s is past the end of the bags '
                          f'({(end - min(i.start_ns for i in infos)) / _NS:.3f} s long)')
    return ReplayPlan(bags, topics, start, end, args.rate, args.loop, args.delay, args.clock,
                      tuple(args.wait_for))


def _latched(info: Any, topic: str, count: int) -> bool:
    """Replay ``topic`` latched: its recorded publishers offered transient_local; without recorded
    profiles, it has a single message (an estimate's biases and parameters in an older bag)."""
    offered = info.offered.get(topic)
    return offered == 'transient_local' if offered is not None else count == 1


def schedule(plan: ReplayPlan) -> Iterator[Any]:
    """One pass over the bags: ``bagio.RawMessage`` in record-time order from ``plan.start_ns`` on."""
    streams = [bagio.raw_messages(bag, start_ns=plan.start_ns) for bag in plan.bags]
    return heapq.merge(*streams, key=lambda message: message.ns)


def _message_class(msgtype: str) -> Any:
    """The rclpy message class of 'pkg/msg/Name', or None when that package is not installed."""
    package, _, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError):
        return None


def _qos(latched: bool) -> QoSProfile:
    if latched:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=_SERIES_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


class Player:
    """Publishers for every replayed topic (and /clock), and the timed loop."""

    def __init__(self, node: Node, plan: ReplayPlan) -> None:
        self.node, self.plan = node, plan
        self.log = node.get_logger()
        self.publishers: dict[str, Any] = {}
        for topic, (msgtype, latched) in plan.topics.items():
            cls = _message_class(msgtype)
            if cls is None:
                self.log.warning(f'{topic}: {msgtype} is not installed here; not replayed')
                continue
            self.publishers[topic] = node.create_publisher(cls, topic, _qos(latched))
        self.clock = None
        if plan.clock:
            self._clock_msg = Clock()
            self.clock = node.create_publisher(Clock, '/clock', _qos(False))
        self.published = 0

    def ok(self) -> bool:
        return rclpy.ok(context=self.node.context)

    def _sleep_until(self, due: float) -> bool:
        """Sleep until the monotonic time ``due``; False when shut down meanwhile."""
        while self.ok():
            left = due - time.monotonic()
            if left <= 0:
                return True
            time.sleep(min(left, _SLEEP_SLICE))
        return False

    def _tick(self, ns: int) -> None:
        self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(ns, _NS)
        if self.clock is not None:
            self.clock.publish(self._clock_msg)

    def play_once(self) -> bool:
        """One pass at the recorded timing; False when interrupted."""
        plan = self.plan
        wall0 = time.monotonic()
        last_clock = -1
        for message in schedule(plan):
            publisher = self.publishers.get(message.topic)
            if publisher is None:
                continue
            if not self._sleep_until(wall0 + (message.ns - plan.start_ns) / _NS / plan.rate):
                return False
            if self.clock is not None and message.ns > last_clock:
                self._tick(message.ns)
                last_clock = message.ns
            publisher.publish(bytes(message.data))
            self.published += 1
        return self.ok()

    def _wait_for_subscribers(self) -> bool:
        """Until every ``--wait-for`` topic has a matched subscription; False when shut down meanwhile."""
        found = {**self.publishers, '/clock': self.clock}
        waiting = [found[topic] for topic in self.plan.wait_for if found.get(topic) is not None]
        if waiting:
            self.log.info(f'waiting for subscribers on {", ".join(self.plan.wait_for)}')
        while self.ok() and any(p.get_subscription_count() == 0 for p in waiting):
            time.sleep(0.05)
        return self.ok()

    def play(self) -> int:
        """Every pass (``--loop``: until interrupted); returns the number of passes completed."""
        if not (self._wait_for_subscribers() and self._sleep_until(time.monotonic() + self.plan.delay)):
            return 0
        passes = 0
        while self.play_once():
            passes += 1
            if not self.plan.loop:
                break
        return passes

    def wait_delivered(self) -> None:
        deadline = Duration(seconds=_ACK_TIMEOUT)
        for publisher in [*self.publishers.values(), *([self.clock] if self.clock else [])]:
            publisher.wait_for_all_acked(deadline)


def run(args: argparse.Namespace, ros_args: Sequence[str] = ()) -> int:
    """Replay as ``args`` say (the `fse replay` / `replay` arguments); returns the exit code.

    Raises FseError for bad arguments or unreadable bags (the callers print it in one line).
    """
    plan = plan_replay(args)
    try:
        rclpy.init(args=['replay', *ros_args])
    except Exception as err:  # rclpy's RCLError: unparsable --ros-args
        raise ConfigError(f'--ros-args: {" ".join(str(err).split())}') from err
    node = None
    try:
        node = rclpy.create_node('replay')
        player = Player(node, plan)
        span = (plan.end_ns - plan.start_ns) / _NS
        node.get_logger().info(f'replaying {", ".join(plan.bags)}: {len(player.publishers)} topics, '
                               f'{span:.3f} s at rate {plan.rate:g}{", looping" if plan.loop else ""}')
        started = time.monotonic()
        passes = player.play()
        if player.ok():
            player.wait_delivered()
        node.get_logger().info(f'published {player.published} messages in {passes} pass(es), '
                               f'{time.monotonic() - started:.2f} s')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # Ctrl-C is how a looping replay ends
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run flight_state_estimator replay``; returns the exit code."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = replay_parser().parse_args(own)
    try:
        return run(args, ros_args)
    except FseError as err:
        print(f'replay: error: {" ".join(str(err).split())}', file=sys.stderr)
        return err.exit_code


if __name__ == '__main__':
    sys.exit(main())
