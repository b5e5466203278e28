"""The ROS 2 node `estimator` (executable ``estimator``); with ``replay.py`` the only importer of rclpy.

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

Live mode (no ``input_bag``): raw subscriptions to the input topics feed ``live.LiveBuffers`` (bounded
ring buffers; the callbacks only decode a stamp and a few floats from the CDR bytes, see
``bagio.messages.imu_sample_from_cdr``). One SingleThreadedExecutor runs those callbacks and the
timers; a worker thread takes a snapshot of the buffers, has a spawned estimating process estimate it
(``live.run_estimate``: a GIL of its own, so the callbacks keep their pace) and publishes the result,
so no callback waits for an estimate. The std_srvs/Trigger service ``~/estimate`` waits for the
estimate it asked for (it lives on a hidden helper node with its own executor thread: rclpy's
executors stop taking messages while a coroutine callback is pending, and its MultiThreadedExecutor
loses messages at a few kHz).
SIGINT / SIGTERM end the spin; a final estimate over the buffer is published and written to
``output_bag`` (atomically); a second signal aborts (exit 130, nothing written).
"""

from __future__ import annotations

import array
import dataclasses
import logging
import signal
import struct
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import uninstall_signal_handlers

from . import params as config
from .core.options import PARAMETER_UNITS
from .errors import ConfigError, FseError, InputError, one_line
from .outputs import Terminated
from .params.names import OUTPUT_TYPES

__all__ = ['EstimatorNode', 'main']

#: rclpy's own parameters and QoS overrides: never reported as unknown keys.
_ROS_OWN_PREFIXES = ('qos_overrides.', 'use_sim_time', 'start_type_description_service')
_ACK_TIMEOUT = 10.0  # s: longest wait for matched reliable subscribers to acknowledge the batch


class EstimatorNode(Node):
    """Declares the schema parameters and publishes an estimate; the work is in ``pipeline``."""

    def __init__(self, params_files: Sequence[str] = (), **kwargs: Any) -> None:
        super().__init__(config.NODE_NAME, **kwargs)
        self.params_files = tuple(params_files)  # --params-file arguments: the report's provenance
        self._declared: list[str] = []
        self._publishers_by_topic: dict[str, Any] = {}
        self._declare_schema()

    # ------------------------------------------------------------------------------ parameters

    def _declare_schema(self) -> None:
        for entry in config.SCHEMA:
            if entry.ros_own:  # declared by rclpy itself (use_sim_time); read back in parameter_values
                continue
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
        flat.update({e.key: _plain(self.get_parameter(e.key).value) for e in config.SCHEMA if e.ros_own})
        for name in self._override_names():
            if name not in flat and not name.startswith(_ROS_OWN_PREFIXES):
                flat[name] = _plain(self._parameter_overrides[name].value)  # unknown: validate names it
        return flat

    def settings(self) -> config.Settings:
        """Validated settings from the parameters; ConfigError lists every bad key."""
        values = config.validate([('parameters', self.parameter_values())])
        return dataclasses.replace(config.build_settings(values), config_files=self.params_files)

    # ------------------------------------------------------------------------------ publishing

    def publish_outputs(self, outputs: Any, settings: config.Settings, frames: Any = None) -> int:
        """Publish one estimate on the output topics (latched); returns the number of messages.
        ``frames``: the frames written (``pipeline.RunResult.frames``; default ``settings.frames``)."""
        count = 0
        for topic, msg_type, messages in _output_streams(outputs, settings, frames):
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
    unit = entry.unit if entry.unit != 'parameter' else PARAMETER_UNITS.get(name.split('.', 1)[1], '')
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


def _output_streams(outputs: Any, settings: config.Settings,
                    frames: Any = None) -> Iterator[tuple[str, Any, Iterable]]:
    """(topic, rclpy message type or None, serialized messages) of one estimate, as the bag has them."""
    from .bagio import output_streams

    for topic, msgtype, items in output_streams(outputs, settings.topics, frames or settings.frames):
        yield topic, _message_type(msgtype), items


def _message_type(msgtype: str) -> Any:
    """The rclpy class of 'pkg/msg/Name', or None where that package is not installed (tf2_msgs is not
    on PyPI: present with a ROS install from apt)."""
    import importlib

    package, _, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError):
        return None


# ---------------------------------------------------------------------------------------- live mode

#: s of wall time between /diagnostics messages; also sent as each estimate starts and ends.
_DIAGNOSTICS_PERIOD = 1.0
_TRIGGER_TIMEOUT = 300.0  # s: longest a ~/estimate request waits for its estimate
_FINAL_ACK_TIMEOUT = 5.0  # s: longest wait at shutdown for subscribers to acknowledge the final estimate
_ON_REQUEST_SPREAD = 1.0  # s: with live.period 0, the series of an estimate are spread over this
_FINAL_SPREAD = 2.0  # s: at shutdown the final estimate's new series samples are spread over at most this
_PACE_SLICE = 0.05  # s: longest sleep of the pacing thread (a new schedule is picked up within it)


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


class _LivePublishers:
    """The output topics of live mode. Once-per-estimate topics (biases, path, parameters): reliable +
    transient_local depth 1, published as the estimate is done. Series (odometry, /tf, wind, NavSatFix):
    reliable + volatile, each stamp once, paced by ``live.SeriesPacer`` over the next period."""

    def __init__(self, node: Node, settings: config.Settings) -> None:
        from . import bagio, live

        # a live rig has a TF tree of its own: the automatic tf.child is base_link_smoothed
        self.settings = config.with_tf_frames(settings, True)
        t = settings.topics
        latched_topics = bagio.latched_topics(t)
        series = _series_qos(settings.live.capacity)
        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.publishers: dict[str, Any] = {}
        for key, msgtype in OUTPUT_TYPES.items():
            topic, kind = getattr(t, key), _message_type(msgtype)
            if kind is not None:  # tf2_msgs only with a ROS install from apt
                self.publishers[topic] = node.create_publisher(kind, topic,
                                                               latched if topic in latched_topics else series)
        self.latched = latched_topics & set(self.publishers)
        period = settings.live.period
        self.spread = period if period > 0 else _ON_REQUEST_SPREAD
        self.pacer = live.SeriesPacer(lead=self.spread)

    @property
    def encode(self) -> tuple[Any, Any, frozenset[str]]:
        """What ``live.run_estimate`` needs to serialize the messages of the topics published here."""
        return self.settings.topics, self.settings.frames, frozenset(self.publishers)

    def publish(self, outputs: Any, spread: float | None = None) -> int:
        """Encode every message of one estimate first (a failure publishes nothing), then publish."""
        from .bagio import output_streams

        streams = output_streams(outputs, self.settings.topics, self.settings.frames)
        return self.publish_batches([(topic, [(int(ns), bytes(raw)) for ns, raw in items])
                                     for topic, _, items in streams if topic in self.publishers], spread)

    def publish_batches(self, batches: list[tuple[str, list[tuple[int, bytes]]]],
                        spread: float | None = None) -> int:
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


def _series_qos(depth: int) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


class _LiveState:
    """What /diagnostics reports about the estimates (guarded by the session's condition)."""

    def __init__(self) -> None:
        self.estimates = 0
        self.failed = 0
        self.busy = False
        self.last: Any = None  # live.LiveResult of the last published estimate
        self.ok = False
        self.message = 'waiting for data'


class LiveSession:
    """Live mode wiring: subscriptions -> ``live.LiveBuffers``; timer / service -> worker -> publishers."""

    def __init__(self, node: EstimatorNode, settings: config.Settings) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        from . import live

        self.node, self.settings = node, settings
        self.log = node.get_logger()
        self.buffers = live.LiveBuffers(settings.live)
        self.estimator = live.LiveEstimator(settings.estimator, settings.topics)
        self.state = _LiveState()
        self._cond = threading.Condition()
        self._requested = self._started = self._done = 0
        self._force = self._stopping = False
        self._outcome: tuple[bool, str] = (False, 'no estimate yet')
        self.outputs = _LivePublishers(node, settings)
        self._pool = _estimating_process()
        self._diagnostics = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._subscribe()
        if settings.live.period > 0:
            node.create_timer(settings.live.period, lambda: self.request(force=False))  # node clock
        node.create_timer(_DIAGNOSTICS_PERIOD, self._on_status, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._threads = [threading.Thread(target=self._work, name='fse-estimate', daemon=True),
                         threading.Thread(target=self._serve, args=(self._service_executor(),),
                                          name='fse-service', daemon=True),
                         threading.Thread(target=self._pace, name='fse-pace', daemon=True)]

    # -------------------------------------------------------------------------- wiring
    def _subscribe(self) -> None:
        from geometry_msgs.msg import PoseStamped, Vector3Stamped
        from sensor_msgs.msg import Imu

        from .bagio import cdr as m

        live = self.settings.live
        specs = (('imu', Imu, m.imu_sample_from_cdr), ('pose', PoseStamped, m.pose_sample_from_cdr),
                 ('air_data', Vector3Stamped, m.vector3_sample_from_cdr))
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
        from std_srvs.srv import Trigger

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
        while not self._stopping and rclpy.ok(context=self.node.context):
            pacer.wait(_PACE_SLICE)
            self.outputs.publish_due()

    def _serve(self, executor: SingleThreadedExecutor) -> None:
        while not self._stopping and rclpy.ok(context=self.node.context):
            try:
                executor.spin_once(timeout_sec=0.1)
            except ExternalShutdownException:
                return

    # -------------------------------------------------------------------------- requests and worker
    def request(self, force: bool) -> int:
        """Ask for an estimate (``force``: also with less than live.min_window of data); its number."""
        with self._cond:
            self._requested += 1
            self._force = self._force or force
            self._cond.notify_all()
            return self._requested

    def _on_trigger(self, request: Any, response: Any) -> Any:
        number = self.request(force=True)
        with self._cond:
            done = self._cond.wait_for(lambda: self._done >= number or self._stopping, _TRIGGER_TIMEOUT)
            ok, message = self._outcome if done and self._done >= number else (
                False, 'shutting down' if self._stopping else f'no estimate within {_TRIGGER_TIMEOUT:g} s')
        response.success, response.message = ok, message
        return response

    def _work(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._requested > self._started or self._stopping)
                if self._stopping:
                    return
                number, force = self._requested, self._force
                self._started, self._force, self.state.busy = number, False, True
            self.publish_diagnostics()  # busy now, not at the next period: an estimate may take less
            try:
                outcome = self._estimate_and_publish(0.0 if force else self.settings.live.min_window)
            except Exception as err:  # a bug must not silently stop live estimation
                outcome = (False, f'internal error: {type(err).__name__}: {" ".join(str(err).split())}')
                self.log.error(f'live: {outcome[1]}')
            with self._cond:
                self._done, self._outcome, self.state.busy = number, outcome, False
                self._cond.notify_all()
            self.publish_diagnostics()

    def _estimate_and_publish(self, min_window: float) -> tuple[bool, str]:
        snapshot, reason = self.buffers.snapshot(min_window)
        if snapshot is None:
            reason = f'waiting for data: {reason}'
            with self._cond:
                self.state.ok, self.state.message = False, reason
            return False, reason
        try:
            result, batches = self._estimate_elsewhere(snapshot)
            count = self.outputs.publish_batches(batches)
        except FseError as err:
            message = ' '.join(str(err).split())
            self.log.warning(f'live: estimate failed: {message}')
            with self._cond:
                self.state.failed += 1
                self.state.ok, self.state.message = False, message
            return False, message
        package_log = logging.getLogger('flight_state_estimator')
        for template, args in result.warnings:
            package_log.warning(template, *args)  # once per kind (_OnceFilter)
        text = result.describe()
        (self.log.info if result.converged else self.log.warning)(
            f'live: published or queued {count} messages; {text}')
        with self._cond:
            self.state.estimates += 1
            self.state.last, self.state.ok, self.state.message = result, result.converged, text
        return result.converged, text

    def _estimate_elsewhere(self, snapshot: Any) -> tuple[Any, list[tuple[str, list[bytes]]]]:
        """The estimate and its serialized messages from the estimating process, which has a GIL of
        its own: the input callbacks keep their pace while it works."""
        from concurrent.futures.process import BrokenProcessPool

        from . import live

        options, warm = self.estimator.options_for(snapshot)
        try:
            future = self._pool.submit(live.run_estimate, snapshot.record, options, warm, self.outputs.encode)
            result, batches = future.result()
        except BrokenProcessPool as err:
            self.log.error(f'live: the estimating process ended ({err}); starting a new one')
            self._pool.shutdown(wait=False)
            self._pool = _estimating_process()
            raise InputError('the estimating process ended; this estimate is lost') from err
        self.estimator.accept(result)
        return result, batches

    # -------------------------------------------------------------------------- status
    def _on_status(self) -> None:
        for event in self.buffers.take_events():
            self.log.warning(f'live: {event}')
        self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        """One diagnostic_msgs/DiagnosticArray on /diagnostics: window, last estimate, input counts."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        with self._cond:
            values = _status_values(self.buffers.status(), self.state)
            level = DiagnosticStatus.OK if self.state.ok else DiagnosticStatus.WARN
            message = self.state.message
        status = DiagnosticStatus(level=level, name=f'{self.node.get_name()}: live estimate', message=message,
                                  hardware_id='flight_state_estimator',
                                  values=[KeyValue(key=k, value=v) for k, v in values])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self._diagnostics.publish(msg)

    def counts_line(self) -> str:
        """The intake counts in one line, for the log at shutdown."""
        counts = self.buffers.status()['counts']
        received = ', '.join(f'{k} {c["received"]}' for k, c in counts.items())
        other = ', '.join(f'{sum(c[name] for c in counts.values())} {name}'
                          for name in ('duplicate', 'late', 'invalid', 'out_of_order', 'jump', 'overrun'))
        return f'received {received}; {other}'

    # -------------------------------------------------------------------------- shutdown
    def stop(self) -> None:
        """Stop the worker (after the estimate it is running) and the service thread."""
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        for thread in self._threads:
            if thread.is_alive():
                thread.join()
        self._pool.shutdown(wait=True, cancel_futures=True)

    def finish(self) -> int:
        """The final estimate over the buffer: published, and written to output_bag if set; exit code."""
        from . import bagio, pipeline

        self.stop()
        s = self.settings
        self.log.info(f'live: shutting down; {self.counts_line()}')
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
        helper = getattr(self, '_helper', None)
        if helper is not None:
            helper.destroy_node()


def _estimating_process() -> Any:
    """A one-process pool for the estimates (spawned: no fork of a process with DDS threads), started
    now so the first estimate does not wait for its imports."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from . import live

    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context('spawn'),
                               initializer=live.estimating_process_init)
    pool.submit(int)
    return pool


def _status_values(status: dict[str, Any], state: _LiveState) -> list[tuple[str, str]]:
    """Key-value pairs of the live status: numbers as text, '' where there is no estimate yet."""
    last = state.last
    summary = last.outputs.summary if last is not None else {}
    values = [('window_fill', f'{status["window_fill"]:.3f}'), ('buffered_s', f'{status["buffered_s"]:.3f}'),
              ('imu_samples', str(status['imu_samples'])), ('pose_samples', str(status['pose_samples'])),
              ('air_data_samples', str(status['air_data_samples'])), ('busy', _flag(state.busy)),
              ('estimates', str(state.estimates)), ('failed_estimates', str(state.failed)),
              ('last_converged', _flag(last.converged) if last else ''),
              ('last_cost', repr(last.cost) if last else ''),
              ('last_iterations', str(last.iterations) if last else ''),
              ('last_estimate_s', f'{last.seconds:.3f}' if last else ''),
              ('last_warm_start', str(len(last.warm_started)) if last else ''),
              ('last_window_start', repr(summary['t_start']) if last else ''),
              ('last_window_end', repr(summary['t_end']) if last else ''),
              ('last_imu_samples', str(summary['imu_samples']) if last else '')]
    dropped = 0
    for key, counts in status['counts'].items():
        values += [(f'{key}.{name}', str(n)) for name, n in counts.items()]
        dropped += sum(counts[name] for name in ('duplicate', 'late', 'invalid'))
    values.append(('dropped', str(dropped)))
    return values


def _flag(value: bool) -> str:
    return 'true' if value else 'false'


def run_live_mode(node: EstimatorNode, settings: config.Settings) -> int:
    """Subscribe, buffer, estimate periodically and on request until SIGINT / SIGTERM; then the final
    estimate (published, and written to output_bag if set). Returns the exit code."""
    from . import live

    live.check_settings(settings)
    stop = _StopSignals()
    stop.install()
    _quiet_package_logging()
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


class _OnceFilter(logging.Filter):
    """Lets each warning template through once: live mode estimates every few seconds and would repeat
    the same data warnings (e.g. highly correlated parameters) every time."""

    def __init__(self) -> None:
        super().__init__()
        self._seen: set[str] = set()

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno >= logging.ERROR:
            return True
        if record.msg in self._seen:
            return False
        self._seen.add(str(record.msg))
        return True


def _quiet_package_logging() -> None:
    """Live mode: the per-iteration progress of every estimate is debug output; warnings once."""
    logger = logging.getLogger('flight_state_estimator')
    logger.setLevel(logging.WARNING)
    for handler in logger.handlers:
        handler.addFilter(_OnceFilter())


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


def run_bag_mode(node: EstimatorNode, settings: config.Settings) -> int:
    """Estimate from the bag, publish, then linger or keep alive; returns the exit code."""
    from . import outputs, pipeline

    with outputs.terminating():  # SIGTERM while estimating or writing: no temporary is left behind
        result = pipeline.run(settings)
    count = node.publish_outputs(result.outputs, settings, result.frames)
    node.get_logger().info(f'published {count} messages (transient_local) on the output topics')
    code = result.exit_code
    if result.diverged:
        node.get_logger().error(f'{" ".join(result.message.split())} (published: the last good estimate, '
                                'flagged diverged)')
    elif result.status == 'poor_fit':
        node.get_logger().warning(f'{" ".join(result.message.split())} (published, flagged poor_fit)')
    elif not result.converged:
        node.get_logger().warning(f'not converged: {" ".join(result.message.split())}')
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


def _params_files(args: Sequence[str]) -> tuple[str, ...]:
    """The files given as ``--params-file FILE`` after ``--ros-args``."""
    args = list(args)
    return tuple(args[i + 1] for i, arg in enumerate(args[:-1]) if arg == '--params-file')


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
        node = EstimatorNode(params_files=_params_files(sys.argv if args is None else args))
        _attach_logging(node)
        settings = node.settings()
        code = run_bag_mode(node, settings) if settings.input_bag else run_live_mode(node, settings)
    except FseError as err:
        if node is not None:
            node.get_logger().error(one_line(err))
        else:
            print(one_line(err, 'estimator: error: '), file=sys.stderr)
        code = err.exit_code
    except (KeyboardInterrupt, ExternalShutdownException) as err:
        # interrupted before the results were published (live: a second signal); SIGTERM: 143
        code = err.exit_code if isinstance(err, Terminated) else 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
