"""Live mode without ROS: bounded buffers of the input topics, the intake rules, the warm start.

The node (``node.py``) feeds every received sample to ``LiveBuffers.add`` (stamp in int ns, the row
of floats the bag reader would take from the message) and asks a worker thread to estimate now and
then. The estimate itself is the batch one of the paper (``core.estimator.estimate``) over the latest
``live.window`` seconds of IMU stamps, so a live estimate and a bag estimate of the same samples are
the same computation.

Memory is bounded: each topic is a ring buffer of numpy arrays holding ``live.window x live.max_rate``
samples (``LiveSettings.capacity``), overwritten oldest first. The intake rules, per sample:

- not finite, or a negative stamp: ``invalid``, dropped;
- a header stamp already buffered on that topic: ``duplicate``, dropped (the core needs unique stamps);
- more than ``live.jump_threshold`` behind the newest stamp of its topic, or (IMU only) that far ahead:
  a ``jump`` in time (a replay looped, a clock was reset, the IMU stopped): every buffer restarts from
  this sample, so no window ever spans the jump;
- (pose, air data) older than the start of the IMU window: ``late``, dropped, it cannot be used;
- behind the newest stamp of its topic otherwise: ``out_of_order``, kept (each window is sorted);
- a full buffer that must evict a sample still inside the window: ``overrun`` (input faster than
  ``live.max_rate``: the window gets shorter).

Warm start. Consecutive windows overlap, so the previous converged estimate already knows the state at
the new window's first IMU sample: its smoothed odometry there gives the initial conditions (x0 ... yaw0)
and its constant biases carry over unchanged. Both go in as ``initial_guess`` only, never as a prior:
the windows share data, and a prior would count those samples twice. Fixed parameters keep the value
of the config. Without a usable previous estimate (first window, a jump, a failed estimate) the guess
comes from the data, as in bag mode.

Pacing (``SeriesPacer``). Windows overlap, so publishing every estimate's whole trajectory would send
each sample many times, in bursts a subscriber's queue cannot hold, old and new estimates mixed. The
series topics (odometry, /tf, wind, NavSatFix) therefore carry each stamp once, in stamp order: an
estimate schedules only its samples newer than those already sent (the first one, or the first after
a jump, its last ``lead`` seconds), spread evenly over the next period, and a newer estimate replaces
what is still waiting, from the same point on. In steady state that is the recorded rate, one message
at a time, which a subscriber with the default depth of 10 keeps up with. The whole window goes out
at once as the latched nav_msgs/Path.
"""

from __future__ import annotations

import bisect
import logging
import math
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from . import outputs as output_files
from .core.frames import R_nb_from_ros_quaternion, euler_from_R, ros_rpy_from_paper_euler
from .core.options import EstimatorOptions
from .core.problem import MIN_IMU_SAMPLES
from .core.records import AirDataSeries, FlightRecord, ImuSeries, OutputSeries, PoseSeries
from .errors import ConfigError
from .params import LiveSettings, Settings, check_runnable

__all__ = ['COUNTERS', 'TOPIC_KEYS', 'LiveBuffers', 'LiveEstimator', 'LiveResult', 'RingBuffer',
           'SeriesPacer', 'Snapshot', 'check_settings', 'estimating_process_init', 'run_estimate',
           'sorted_unique', 'warm_start']

TOPIC_KEYS = ('imu', 'pose', 'air_data')
WIDTHS = {'imu': 6, 'pose': 7, 'air_data': 3}  # (wx wy wz ax ay az), (x y z qx qy qz qw), (x y z)
COUNTERS = ('received', 'out_of_order', 'duplicate', 'late', 'invalid', 'jump', 'overrun')
DROPPED = ('duplicate', 'late', 'invalid')
INITIAL_CONDITIONS = ('x0', 'y0', 'z0', 'vx0', 'vy0', 'vz0', 'roll0', 'pitch0', 'yaw0')
_NS = 1_000_000_000


def check_settings(settings: Settings) -> None:
    """Front-door checks of live mode (one-line errors naming the key): before subscribing to anything."""
    problems = [f"'{key}' selects part of a bag and does not apply live; the live window is "
                f"live.window ({settings.live.window:g} s): remove {key}"
                for key in ('window.start', 'window.end') if settings.values.get(key, 0.0) != 0.0]
    if problems:
        raise ConfigError('; '.join(problems))
    check_runnable(settings, need_input_bag=False)
    if settings.output_bag:  # the rules of every output (outputs.check_plan): checked before subscribing
        target = output_files.target(output_files.BAG, settings.output_bag)
        output_files.check_plan((), [target], overwrite=settings.overwrite)


# ---------------------------------------------------------------------------------------- buffers


class RingBuffer:
    """Samples of one topic in arrival order: (capacity,) int64 stamps and (capacity, width) float64."""

    def __init__(self, capacity: int, width: int) -> None:
        self.stamps = np.zeros(capacity, dtype=np.int64)
        self.rows = np.zeros((capacity, width), dtype=np.float64)
        self.size = 0
        self._next = 0
        self.newest: int | None = None  # largest stamp held

    @property
    def capacity(self) -> int:
        return self.stamps.size

    def append(self, ns: int, row: Sequence[float]) -> int | None:
        """Store one sample; returns the stamp it overwrote when the buffer was full, else None."""
        evicted = int(self.stamps[self._next]) if self.size == self.capacity else None
        self.stamps[self._next] = ns
        self.rows[self._next] = row
        self._next = (self._next + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        self.newest = ns if self.newest is None else max(self.newest, ns)
        return evicted

    def contains(self, ns: int) -> bool:
        """Whether a sample with this stamp is held (O(capacity): only asked for out-of-order stamps)."""
        return ns == self.newest or bool(np.any(self.stamps[:self.size] == ns))

    def clear(self) -> None:
        self.size, self._next, self.newest = 0, 0, None

    def copy(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the held stamps and rows, oldest arrival first."""
        if self.size < self.capacity:
            return self.stamps[:self.size].copy(), self.rows[:self.size].copy()
        return (np.concatenate([self.stamps[self._next:], self.stamps[:self._next]]),
                np.concatenate([self.rows[self._next:], self.rows[:self._next]]))


def sorted_unique(stamps: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Samples sorted by stamp (stable: the first arrival of a repeated stamp wins), stamps unique."""
    order = np.argsort(stamps, kind='stable')
    stamps, rows = stamps[order], rows[order]
    keep = np.concatenate([[True], np.diff(stamps) != 0]) if stamps.size else np.zeros(0, bool)
    return stamps[keep], rows[keep]


@dataclass
class Snapshot:
    """One window to estimate: the record (float s stamps) and the time its zero-weight windows count
    from (s, first IMU sample since the start or the last jump)."""

    record: FlightRecord
    origin: float


class LiveBuffers:
    """The three input ring buffers, the intake rules and their counts; thread-safe."""

    def __init__(self, live: LiveSettings) -> None:
        self.live = live
        self._window_ns = int(round(live.window * _NS))
        self._jump_ns = int(round(live.jump_threshold * _NS))
        self._buffers = {key: RingBuffer(live.capacity, WIDTHS[key]) for key in TOPIC_KEYS}
        self.counts = {key: dict.fromkeys(COUNTERS, 0) for key in TOPIC_KEYS}
        self._origin_ns: int | None = None
        self._lock = threading.Lock()
        self.events: list[str] = []  # jumps and first overruns, for the node to log (then cleared)

    def add(self, key: str, ns: int, row: Sequence[float]) -> str:
        """Apply the intake rules to one sample of topic ``key``; returns the outcome (a counter name or
        'accepted'). Cheap: a few comparisons and one row copy."""
        with self._lock:
            counts = self.counts[key]
            counts['received'] += 1
            outcome = self._classify(key, ns, row)
            if outcome in DROPPED:
                counts[outcome] += 1
                return outcome
            if outcome == 'jump':
                counts['jump'] += 1
                self._restart(key, ns)
            elif outcome == 'out_of_order':
                counts['out_of_order'] += 1
            self._store(key, ns, row)
            return outcome

    def _classify(self, key: str, ns: int, row: Sequence[float]) -> str:
        if ns < 0 or not all(map(math.isfinite, row)):
            return 'invalid'
        buffer = self._buffers[key]
        newest = buffer.newest
        if newest is not None:
            if ns <= newest and buffer.contains(ns):
                return 'duplicate'
            if ns < newest - self._jump_ns or (key == 'imu' and ns > newest + self._jump_ns):
                return 'jump'
        imu_newest = self._buffers['imu'].newest
        if key != 'imu' and imu_newest is not None and ns < imu_newest - self._window_ns:
            return 'late'
        return 'out_of_order' if newest is not None and ns < newest else 'accepted'

    def _restart(self, key: str, ns: int) -> None:
        for buffer in self._buffers.values():
            buffer.clear()
        self._origin_ns = None
        self.events.append(f'{key}: stamp {ns / _NS:.6f} s jumps from the buffered data by more than '
                           f'live.jump_threshold ({self.live.jump_threshold:g} s): buffers restarted')

    def _store(self, key: str, ns: int, row: Sequence[float]) -> None:
        if key == 'imu' and (self._origin_ns is None or ns < self._origin_ns):
            self._origin_ns = ns  # the earliest IMU stamp since the start or the last jump
        buffer = self._buffers[key]
        evicted = buffer.append(ns, row)
        if evicted is not None and evicted >= (buffer.newest or ns) - self._window_ns:
            counts = self.counts[key]
            if counts['overrun'] == 0:
                self.events.append(f'{key}: input faster than live.max_rate ({self.live.max_rate:g} Hz): '
                                   f'the buffer of {buffer.capacity} samples holds less than live.window')
            counts['overrun'] += 1

    def take_events(self) -> list[str]:
        """Messages about jumps and overruns since the last call."""
        with self._lock:
            events, self.events = self.events, []
        return events

    def status(self) -> dict[str, Any]:
        """Fill of the window and the number of samples held per topic."""
        with self._lock:
            imu = self._buffers['imu']
            span = 0.0
            if imu.size > 1:
                held = imu.stamps[:imu.size]
                span = (int(held.max()) - int(max(held.min(), imu.newest - self._window_ns))) / _NS
            out: dict[str, Any] = {'buffered_s': span, 'window_fill': min(1.0, span / self.live.window)}
            out.update({f'{k}_samples': b.size for k, b in self._buffers.items()})
            out['counts'] = {k: dict(v) for k, v in self.counts.items()}
        return out

    def snapshot(self, min_window: float = 0.0) -> tuple[Snapshot | None, str]:
        """The latest window as a FlightRecord, or (None, what is buffered and what is needed)."""
        with self._lock:  # copies only: sorting happens outside, so the callbacks wait microseconds
            raw = {key: b.copy() for key, b in self._buffers.items()}
            origin = self._origin_ns
        copies = {key: sorted_unique(*value) for key, value in raw.items()}
        t_imu, imu = copies['imu']
        if t_imu.size:
            keep = t_imu >= t_imu[-1] - self._window_ns
            t_imu, imu = t_imu[keep], imu[keep]
        span = (int(t_imu[-1]) - int(t_imu[0])) / _NS if t_imu.size else 0.0
        if t_imu.size < MIN_IMU_SAMPLES or span < min_window:
            need = f'{MIN_IMU_SAMPLES} IMU samples' + (f' spanning live.min_window ({min_window:g} s)'
                                                       if min_window else '')
            return None, f'{t_imu.size} IMU samples over {span:.2f} s buffered, need {need}'
        record = FlightRecord(imu=ImuSeries(t=_seconds(t_imu), angular_velocity=imu[:, 0:3].copy(),
                                            linear_acceleration=imu[:, 3:6].copy()), source='live')
        record.pose = _since(copies['pose'], t_imu[0], lambda t, v: PoseSeries(t, v[:, 0:3].copy(),
                                                                                v[:, 3:7].copy()))
        record.air_data = _since(copies['air_data'], t_imu[0], lambda t, v: AirDataSeries(t, v.copy()))
        return Snapshot(record, _seconds(origin if origin is not None else int(t_imu[0]))), ''


def _seconds(ns: np.ndarray | int) -> Any:
    """Integer ns -> float s exactly as the bag reader converts (``bagio.messages.ns_to_seconds``)."""
    from .bagio.stamps import ns_to_seconds

    out = ns_to_seconds(ns)
    return float(out) if np.ndim(out) == 0 else out


def _since(copy: tuple[np.ndarray, np.ndarray], t0_ns: int, make: Any) -> Any:
    stamps, rows = copy
    keep = stamps >= t0_ns
    return make(_seconds(stamps[keep]), rows[keep]) if keep.any() else None


# -------------------------------------------------------------------------------------- estimating


def warm_start(previous: OutputSeries, t0: float, free: Sequence[str]) -> dict[str, float]:
    """Initial guesses for a window starting at ``t0`` (s) from the previous estimate ``previous``.

    Every free bias keeps its previous value; when ``t0`` lies inside the previous window, the initial
    conditions are the previous smoothed state at the IMU sample nearest ``t0`` (position ENU, velocity
    body FLU, ROS roll, pitch, yaw). Only names in ``free`` are returned.
    """
    values = {row.name: row.value for row in previous.parameters}
    guess = {name: values[name] for name in free if name in values and name not in INITIAL_CONDITIONS}
    odom = previous.odometry
    if odom.t.size == 0 or not odom.t[0] <= t0 <= odom.t[-1]:
        return guess
    i = int(np.argmin(np.abs(odom.t - t0)))
    rpy = ros_rpy_from_paper_euler(euler_from_R(R_nb_from_ros_quaternion(odom.orientation[i])))
    state = np.concatenate([odom.position[i], odom.velocity[i], rpy])
    guess.update({name: float(v) for name, v in zip(INITIAL_CONDITIONS, state) if name in free})
    return guess


@dataclass
class LiveResult:
    """One live estimate: outputs (ROS frames) and what the status reports."""

    outputs: OutputSeries
    status: str  # core.solver.STATUSES
    message: str
    iterations: int
    cost: float
    seconds: float  # wall time of the estimate
    warm_started: tuple[str, ...]  # names given an initial guess from the previous estimate
    warnings: tuple[tuple[str, tuple], ...] = ()  # (template, args) the core logged meanwhile

    @property
    def converged(self) -> bool:
        """Converged, and the residuals fit the assumed noise (the fit-quality gate)."""
        return self.status == 'converged'

    def describe(self) -> str:
        """One line for logs and the service response."""
        s = self.outputs.summary
        warm = f', warm start ({len(self.warm_started)} parameters)' if self.warm_started else ''
        return (f"window {s['t_start']:.3f}-{s['t_end']:.3f} s ({s['imu_samples']} IMU samples): "
                f"{' '.join(self.message.split())}, cost {self.cost:.6g}, {self.seconds:.2f} s{warm}")


class LiveEstimator:
    """Runs the batch estimate on snapshots, warm-started from the previous converged one."""

    def __init__(self, options: EstimatorOptions, topics: Any = None) -> None:
        if options.sources:  # live mode buffers the contract's three input topics only
            names = ', '.join(s.name for s in options.sources)
            logging.getLogger('flight_state_estimator').warning(
                'live mode reads the IMU, pose and air data only: the additional sources (%s) are not '
                'subscribed and are left out of the live estimates; estimate the recorded bag for them',
                names)
            options = replace(options, sources=())
        self.options = options
        self.topics = topics  # bagio.TopicNames, for the names in repair messages
        self.previous: LiveResult | None = None

    def options_for(self, snapshot: Snapshot) -> tuple[EstimatorOptions, tuple[str, ...]]:
        """The estimator options of one window: zero-weight windows moved to its start, warm start."""
        o = self.options
        shift = float(snapshot.record.imu.t[0]) - snapshot.origin
        pose = replace(o.pose, zero_weight_windows=_shifted(o.pose.zero_weight_windows, shift))
        air = replace(o.air_data, zero_weight_windows=_shifted(o.air_data.zero_weight_windows, shift))
        warm: dict[str, float] = {}
        if self.previous is not None:
            free = [r.name for r in self.previous.outputs.parameters if r.free and r.name not in o.fixed]
            warm = warm_start(self.previous.outputs, float(snapshot.record.imu.t[0]), free)
        guess = {**o.initial_guess, **warm}
        return replace(o, pose=pose, air_data=air, initial_guess=guess, window=None), tuple(warm)

    def accept(self, result: LiveResult) -> None:
        """Remember a finished estimate: the next window warm-starts from it if it converged."""
        self.previous = result if result.status in ('converged', 'poor_fit') else None

    def estimate(self, snapshot: Snapshot) -> LiveResult:
        """Estimate one window here (the node's worker hands ``run_estimate`` to a process instead)."""
        options, warm = self.options_for(snapshot)
        result, _ = run_estimate(snapshot.record, options, warm, names=_names(self.topics))
        self.accept(result)
        return result


Batches = list[tuple[str, list[tuple[int, bytes]]]]  # (topic, (stamp ns, serialized message)) in order


def _names(topics: Any) -> dict[str, str] | None:
    return {key: getattr(topics, key) for key in TOPIC_KEYS} if topics is not None else None


def run_estimate(record: FlightRecord, options: EstimatorOptions, warm: tuple[str, ...],
                 encode: tuple[Any, Any, frozenset[str]] | None = None,
                 names: dict[str, str] | None = None) -> tuple[LiveResult, Batches]:
    """One window's batch estimate (paper Eq. 17 iterations, ``core.estimator.estimate``).

    With ``encode`` = (``bagio.TopicNames``, ``bagio.FrameNames``, topics wanted) the output messages of
    those topics come back serialized with their stamps, as the node publishes them; without, only the
    checks run. With ``options.map_origin`` the outputs also hold the geodetic trajectory.
    Raises FseError (InputError, EstimationError) as in bag mode; a non-finite output is an InputError,
    so nothing non-finite is ever published. The warnings the core logs come back in
    ``LiveResult.warnings`` (the node logs them once each). A plain function of picklable arguments,
    so it can run in another process.
    """
    from .bagio import output_streams
    from .core import estimator
    from .core.repair import repair_record
    from .geodesy import add_geodetic
    from .pipeline import check_finite_outputs

    catch = _WarningCatcher()
    logger = logging.getLogger('flight_state_estimator')
    logger.addHandler(catch)
    try:
        started = time.perf_counter()
        names = names or _names(encode[0] if encode else None)
        repaired = repair_record(record, options, names)  # the buffers hold sorted, unique, finite samples
        with np.errstate(all='ignore'):  # the estimator checks finiteness itself (see pipeline)
            # No coarse-to-fine retries: each estimate must keep within its period (docs/ros.md).
            est = estimator.estimate(repaired.record, repaired.options, refine=False)
            fit = replace(est.fit_summary(), repairs=[r.as_dict() for r in repaired.repairs],
                          diverged=bool(est.solution.diverged))
            outputs = est.outputs(summary=fit.with_geodetic_origin(options.map_origin))
        check_finite_outputs(outputs)
        add_geodetic(outputs, options.map_origin)
        topics, frames, wanted = encode or (None, None, frozenset())
        streams = output_streams(outputs, *(topics, frames) if encode else ())  # checks finiteness first
        batches = [(topic, [(int(ns), bytes(raw)) for ns, raw in items])
                   for topic, _, items in streams if topic in wanted]
        seconds = time.perf_counter() - started
    finally:
        logger.removeHandler(catch)
    summary = outputs.summary
    result = LiveResult(outputs, est.status, str(est.message), int(summary['iterations']),
                        float(summary['cost']), seconds, warm, tuple(catch.caught))
    return result, batches


class SeriesPacer:
    """Each stamp of the series topics once, in stamp order, spread over the time to the next estimate.

    ``schedule`` takes an estimate's series messages and queues, per topic, those newer than the last
    one sent (the first time, or after time went back, only the last ``lead`` seconds), evenly spaced
    over ``spread`` seconds from ``now``, replacing whatever was still queued; ``due(now)`` hands out the
    message whose time has come. A publisher that fell behind catches up at twice the planned rate,
    never in a burst: consecutive messages stay at least half a planned step apart (a burst would
    overflow a subscriber's queue of 10). Times are monotonic seconds; stamps int ns. Thread-safe.
    """

    def __init__(self, lead: float) -> None:
        self.lead_ns = int(round(lead * _NS))
        self.sent: dict[str, int] = {}  # topic -> stamp of the last message handed out
        self._start_ns: int | None = None  # where topics that never sent anything begin
        self._queue: deque[tuple[float, str, int, bytes]] = deque()
        self._gap = 0.0  # s: least time between two messages (half the planned step)
        self._last = -math.inf  # monotonic time the last message was handed out
        self._lock = threading.Lock()
        self._changed = threading.Event()

    def schedule(self, batches: Batches, now: float, spread: float) -> int:
        """Queue the new messages of ``batches`` over ``spread`` s from ``now``; returns how many."""
        ends = [items[-1][0] for _, items in batches if items]
        with self._lock:
            if not ends:
                self._queue.clear()
                return 0
            end = max(ends)
            if self.sent and end < max(self.sent.values()):  # time went back (a jump): start afresh
                self.sent, self._start_ns = {}, None
            if self._start_ns is None:
                self._start_ns = end - self.lead_ns
            new: list[tuple[int, int, str, bytes]] = []
            for order, (topic, items) in enumerate(batches):
                cursor = self.sent.get(topic, self._start_ns)
                stamps = [ns for ns, _ in items]
                new += [(ns, order, topic, raw) for ns, raw in items[bisect.bisect_right(stamps, cursor):]]
            new.sort(key=lambda item: item[:2])
            step = spread / len(new) if new else 0.0
            self._queue = deque((now + i * step, topic, ns, raw) for i, (ns, _, topic, raw) in enumerate(new))
            self._gap = step / 2.0
        self._changed.set()
        return len(new)

    def due(self, now: float) -> list[tuple[str, bytes]]:
        """The queued messages due at ``now`` (topic, payload), in order; marks them sent. With a
        planned step, at most one per half step."""
        out = []
        with self._lock:
            while self._queue and self._queue[0][0] <= now and now - self._last >= self._gap:
                _, topic, ns, raw = self._queue.popleft()
                self.sent[topic] = ns
                out.append((topic, raw))
                if self._gap > 0:
                    self._last = now
        return out

    def next_due(self) -> float | None:
        """Monotonic time of the next queued message, None when nothing waits."""
        with self._lock:
            return max(self._queue[0][0], self._last + self._gap) if self._queue else None

    def wait(self, timeout: float) -> None:
        """Sleep until the next message is due, a new schedule arrives, or ``timeout`` s pass."""
        due = self.next_due()
        left = timeout if due is None else min(timeout, due - time.monotonic())
        if left > 0:
            self._changed.wait(left)
        self._changed.clear()

    def drain(self, publish: Callable[[str, bytes], None], stop: Callable[[], bool] = lambda: False) -> int:
        """Publish every queued message at its time (sleeping in between) until the queue is empty or
        ``stop()``; returns how many were published."""
        count = 0
        while not stop():
            if self.next_due() is None:
                return count
            self.wait(0.05)
            for topic, raw in self.due(time.monotonic()):
                publish(topic, raw)
                count += 1
        return count


class _WarningCatcher(logging.Handler):
    """Collects (template, args) of the warnings logged during one estimate."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.caught: list[tuple[str, tuple]] = []

    def emit(self, record: logging.LogRecord) -> None:
        args = record.args if isinstance(record.args, tuple) else ()
        plain = tuple(a if isinstance(a, (int, float)) else str(a) for a in args)  # picklable
        self.caught.append((str(record.msg), plain))


def estimating_process_init() -> None:
    """Initializer of the node's estimating process: signals are for the node, which shuts it down;
    the warnings travel back with each result instead of going to stderr; and it ends by itself when
    the node is gone (killed: it would otherwise wait for work forever)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    logger = logging.getLogger('flight_state_estimator')
    logger.setLevel(logging.WARNING)
    logger.propagate = False
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()


def _exit_with_parent(parent: int, every: float = 0.5) -> None:
    while os.getppid() == parent:
        time.sleep(every)
    os._exit(0)


def _shifted(windows: tuple[tuple[float, float], ...], shift: float) -> tuple[tuple[float, float], ...]:
    """Zero-weight windows (s from the first IMU sample of the flight) relative to a later window start."""
    return tuple((a - shift, b - shift) for a, b in windows if b - shift > 0.0)

