"""The rclpy side of live mode: subscriptions, publishers, timers, the ~/estimate service, its threads.

Live mode (no ``input_bag``): raw subscriptions to the input topics feed ``live.buffers.LiveBuffers``
(bounded ring buffers; the callbacks only decode a stamp and a few floats from the CDR bytes, see
``bagio.cdr.imu_sample_from_cdr``). One SingleThreadedExecutor runs those callbacks and the timers;
a worker thread (``live.scheduler.EstimateScheduler.run``) takes a snapshot of the buffers, has a
spawned estimating process estimate it (``live.estimating.EstimatingProcess``: a GIL of its own, so the
callbacks keep their pace) and publishes the result, so no callback waits for an estimate. The
std_srvs/Trigger service ``~/estimate`` waits for the estimate it asked for (it lives on a hidden helper
node with its own executor thread: rclpy's executors stop taking messages while a coroutine callback is
pending, and its MultiThreadedExecutor loses messages at a few kHz). SIGINT / SIGTERM end the spin; a
final estimate over the buffer is published and written to ``output_bag`` (atomically); a second signal
aborts (exit 130, nothing written). Everything that touches no rclpy object is in ``live``.
"""

from __future__ import annotations

import signal
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import uninstall_signal_handlers
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

from .. import bagio, params, pipeline
from ..bagio import cdr
from ..errors import InputError
from ..live.buffers import LiveBuffers
from ..live.estimating import EstimatingProcess, LiveEstimator, check_settings
from ..live.pacing import Batches, SeriesPacer
from ..live.scheduler import EstimateScheduler, counts_line
from ..params.names import OUTPUT_TYPES
from .estimator_node import EstimatorNode, message_type
from .ros_logging import quiet_package_logging

__all__ = ['LivePublishers', 'LiveSession', 'run_live_mode']

#: s of wall time between /diagnostics messages; also sent as each estimate starts and ends.
_DIAGNOSTICS_PERIOD = 1.0
_TRIGGER_TIMEOUT = 300.0  # s: longest a ~/estimate request waits for its estimate
_FINAL_ACK_TIMEOUT = 5.0  # s: longest wait at shutdown for subscribers to acknowledge the final estimate
_ON_REQUEST_SPREAD = 1.0  # s: with live.period 0, the series of an estimate are spread over this
_FINAL_SPREAD = 2.0  # s: at shutdown the final estimate's new series samples are spread over at most this
_PACE_SLICE = 0.05  # s: longest sleep of the pacing thread (a new schedule is picked up within it)


def run_live_mode(node: EstimatorNode, settings: params.Settings) -> int:
    """Subscribe, buffer, estimate periodically and on request until SIGINT / SIGTERM; then the final
    estimate (published, and written to output_bag if set). Returns the exit code."""
    check_settings(settings)
    stop = _StopSignals()
    stop.install()
    quiet_package_logging()
    session = LiveSession(node, settings)
    try:
        session.start()
        executor = SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
        while not stop.event.is_set() and rclpy.ok(context=node.context):
            try:
                executor.spin_once(timeout_sec=0.1)
            except ExternalShutdownException:
                break
        return session.finish()
    finally:
        session.stop()
        session.destroy()


class _StopSignals:
    """SIGINT / SIGTERM: the first one sets ``event`` (clean shutdown), a second raises KeyboardInterrupt.

    rclpy's own handlers would shut the context down at once, and the final estimate could no longer be
    published; they are replaced for live mode only.
    """

    def __init__(self) -> None:
        self.event = threading.Event()

    def install(self) -> None:
        uninstall_signal_handlers()
        signal.signal(signal.SIGINT, self._handle)
        signal.signal(signal.SIGTERM, self._handle)

    def _handle(self, signum: int, frame: Any) -> None:
        if self.event.is_set():
            raise KeyboardInterrupt
        self.event.set()


def _input_qos(kind: str, depth: int) -> QoSProfile:
    """'sensor_data' (best effort, volatile) or 'reliable' (volatile), keep last ``depth``."""
    reliability = ReliabilityPolicy.BEST_EFFORT if kind == 'sensor_data' else ReliabilityPolicy.RELIABLE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=DurabilityPolicy.VOLATILE)


def _series_qos(depth: int) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


class LivePublishers:
    """The output topics of live mode. Once-per-estimate topics (biases, path, parameters): reliable +
    transient_local depth 1, published as the estimate is done. Series (odometry, /tf, wind, NavSatFix):
    reliable + volatile, each stamp once, paced by ``live.pacing.SeriesPacer`` over the next period."""

    def __init__(self, node: Node, settings: params.Settings) -> None:
        # a live rig has a TF tree of its own: the automatic tf.child is base_link_smoothed
        self.settings = params.with_tf_frames(settings, True)
        t = settings.topics
        latched_topics = bagio.latched_topics(t)
        series = _series_qos(settings.live.capacity)
        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.publishers: dict[str, Any] = {}
        for key, msgtype in OUTPUT_TYPES.items():
            topic, kind = getattr(t, key), message_type(msgtype)
            if kind is not None:  # tf2_msgs only with a ROS install from apt
                self.publishers[topic] = node.create_publisher(kind, topic,
                                                               latched if topic in latched_topics else series)
        self.latched = latched_topics & set(self.publishers)
        period = settings.live.period
        self.spread = period if period > 0 else _ON_REQUEST_SPREAD
        self.pacer = SeriesPacer(lead=self.spread)

    @property
    def encode(self) -> tuple[Any, Any, frozenset[str]]:
        """What ``live.estimating.run_estimate`` needs to serialize the messages published here."""
        return self.settings.topics, self.settings.frames, frozenset(self.publishers)

    def publish(self, outputs: Any, spread: float | None = None) -> int:
        """Encode every message of one estimate first (a failure publishes nothing), then publish."""
        streams = bagio.output_streams(outputs, self.settings.topics, self.settings.frames)
        return self.publish_batches([(topic, [(int(ns), bytes(raw)) for ns, raw in items])
                                     for topic, _, items in streams if topic in self.publishers], spread)

    def publish_batches(self, batches: Batches, spread: float | None = None) -> int:
        """Publish the once-per-estimate messages now (/fse/parameters last), and hand the series to
        the pacer (over ``spread`` s, default one period); returns the messages published or queued."""
        series = [(topic, items) for topic, items in batches if topic not in self.latched]
        queued = self.pacer.schedule(series, time.monotonic(), self.spread if spread is None else spread)
        once = [(topic, items) for topic, items in batches if topic in self.latched]
        for topic, items in once:
            for _, payload in items:
                self.publishers[topic].publish(payload)
        return queued + sum(len(items) for _, items in once)

    def publish_due(self) -> int:
        """Publish the paced series messages whose time has come."""
        due = self.pacer.due(time.monotonic())
        for topic, payload in due:
            self.publishers[topic].publish(payload)
        return len(due)

    def wait_delivered(self, timeout: float) -> bool:
        deadline = Duration(seconds=timeout)
        return all(p.wait_for_all_acked(deadline) for p in self.publishers.values())


class LiveSession:
    """Live mode wiring: subscriptions -> ``LiveBuffers``; timer / service -> scheduler -> publishers."""

    def __init__(self, node: EstimatorNode, settings: params.Settings) -> None:
        self.node, self.settings = node, settings
        self.log = node.get_logger()
        self.buffers = LiveBuffers(settings.live)
        self.estimator = LiveEstimator(settings.estimator, settings.topics)
        self.outputs = LivePublishers(node, settings)
        self._process = EstimatingProcess()
        self.scheduler = EstimateScheduler(self.buffers, self.estimator, self._process, self.outputs.encode,
                                           self.outputs.publish_batches, self.publish_diagnostics, self.log,
                                           settings.live.min_window)
        self._diagnostics = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._helper: Node | None = None
        self._subscribe()
        if settings.live.period > 0:
            node.create_timer(settings.live.period, lambda: self.scheduler.request(force=False))  # node clock
        node.create_timer(_DIAGNOSTICS_PERIOD, self._on_status, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._threads = [threading.Thread(target=self.scheduler.run, name='fse-estimate', daemon=True),
                         threading.Thread(target=self._serve, args=(self._service_executor(),),
                                          name='fse-service', daemon=True),
                         threading.Thread(target=self._pace, name='fse-pace', daemon=True)]

    # -------------------------------------------------------------------------- wiring
    def _subscribe(self) -> None:
        live = self.settings.live
        specs = (('imu', Imu, cdr.imu_sample_from_cdr), ('pose', PoseStamped, cdr.pose_sample_from_cdr),
                 ('air_data', Vector3Stamped, cdr.vector3_sample_from_cdr))
        for key, msg_type, decode in specs:
            topic = getattr(self.settings.topics, key)
            qos = _input_qos(live.qos[key], live.queue_depth)
            self.node.create_subscription(msg_type, topic, self._on_message(key, decode), qos, raw=True)
            self.log.info(f'live: subscribed to {topic} ({live.qos[key]}, depth {live.queue_depth})')

    def _on_message(self, key: str, decode: Callable[[bytes], tuple[int, tuple[float, ...]]]
                    ) -> Callable[[bytes], None]:
        add = self.buffers.add

        def on_message(raw: bytes) -> None:
            try:
                ns, row = decode(raw)
            except (struct.error, IndexError):
                ns, row = -1, ()  # counted as invalid
            add(key, ns, row)

        return on_message

    def _service_executor(self) -> SingleThreadedExecutor:
        name = self.node.resolve_service_name('~/estimate')
        helper = Node(f'_{self.node.get_name()}_service', namespace=self.node.get_namespace(),
                      context=self.node.context, use_global_arguments=False, start_parameter_services=False)
        helper.create_service(Trigger, name, self._on_trigger)
        executor = SingleThreadedExecutor(context=self.node.context)
        executor.add_node(helper)
        self._helper = helper
        self.log.info(f'live: estimate on request: service {name} (std_srvs/srv/Trigger)')
        return executor

    def start(self) -> None:
        for thread in self._threads:
            thread.start()
        live = self.settings.live
        every = f'every {live.period:g} s' if live.period > 0 else 'on request only'
        self.log.info(f'live: window {live.window:g} s, estimate {every} (from {live.min_window:g} s of data)'
                      f', buffers of {live.capacity} samples per topic')

    def _pace(self) -> None:
        """Publish the paced series messages at their times, one or a few at a time."""
        pacer = self.outputs.pacer
        while not self.scheduler.stopping and rclpy.ok(context=self.node.context):
            pacer.wait(_PACE_SLICE)
            self.outputs.publish_due()

    def _serve(self, executor: SingleThreadedExecutor) -> None:
        while not self.scheduler.stopping and rclpy.ok(context=self.node.context):
            try:
                executor.spin_once(timeout_sec=0.1)
            except ExternalShutdownException:
                return

    def _on_trigger(self, request: Any, response: Any) -> Any:
        number = self.scheduler.request(force=True)
        response.success, response.message = self.scheduler.wait_for(number, _TRIGGER_TIMEOUT)
        return response

    # -------------------------------------------------------------------------- status
    def _on_status(self) -> None:
        for event in self.buffers.take_events():
            self.log.warning(f'live: {event}')
        self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        """One diagnostic_msgs/DiagnosticArray on /diagnostics: window, last estimate, input counts."""
        values, ok, message = self.scheduler.status()
        level = DiagnosticStatus.OK if ok else DiagnosticStatus.WARN
        status = DiagnosticStatus(level=level, name=f'{self.node.get_name()}: live estimate', message=message,
                                  hardware_id='flight_state_estimator',
                                  values=[KeyValue(key=k, value=v) for k, v in values])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self._diagnostics.publish(msg)

    # -------------------------------------------------------------------------- shutdown
    def stop(self) -> None:
        """Stop the worker (after the estimate it is running) and the service thread."""
        self.scheduler.stop()
        for thread in self._threads:
            if thread.is_alive():
                thread.join()
        self._process.shutdown()

    def finish(self) -> int:
        """The final estimate over the buffer: published, and written to output_bag if set; exit code."""
        self.stop()
        s = self.settings
        self.log.info(f'live: shutting down; {counts_line(self.buffers.status())}')
        snapshot, reason = self.buffers.snapshot(0.0)
        if snapshot is None:
            if s.output_bag:
                raise InputError(f'live: too little data for the final estimate ({reason}); nothing '
                                 f'written to {s.output_bag}')
            self.log.warning(f'live: no final estimate: {reason}')
            return 0
        result = self.estimator.estimate(snapshot)
        if rclpy.ok(context=self.node.context):
            spread = min(self.outputs.spread, _FINAL_SPREAD)
            count = self.outputs.publish(result.outputs, spread)
            self.outputs.pacer.drain(lambda topic, raw: self.outputs.publishers[topic].publish(raw),
                                     lambda: not rclpy.ok(context=self.node.context))
            self.outputs.wait_delivered(_FINAL_ACK_TIMEOUT)
            self.log.info(f'live: final estimate published ({count} messages)')
        self.log.info(f'live: final estimate: {result.describe()}')
        if s.output_bag:
            bagio.write_output(s.output_bag, result.outputs, topics=s.topics,
                               frames=self.outputs.settings.frames, storage=s.output_storage,
                               overwrite=s.overwrite, compression=s.output_compression)
            self.log.info(f'live: wrote {s.output_bag} ({s.output_storage})')
        return pipeline.EXIT_CODES[result.status]

    def destroy(self) -> None:
        if self._helper is not None:
            self._helper.destroy_node()
