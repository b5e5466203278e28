"""Live intake without ROS: bounded ring buffers of the three input topics and the rules per sample.

The node feeds every received sample to ``LiveBuffers.add`` (stamp in int ns, the row of floats the bag
reader would take from the message); ``LiveBuffers.snapshot`` hands the latest ``live.window`` seconds of
IMU stamps out as a ``core.records.FlightRecord``.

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
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..bagio.stamps import ns_to_seconds
from ..core.problem import MIN_IMU_SAMPLES
from ..core.records import AirDataSeries, FlightRecord, ImuSeries, PoseSeries
from ..params import LiveSettings

__all__ = ['COUNTERS', 'DROPPED', 'TOPIC_KEYS', 'LiveBuffers', 'RingBuffer', 'Snapshot', 'sorted_unique']

TOPIC_KEYS = ('imu', 'pose', 'air_data')
WIDTHS = {'imu': 6, 'pose': 7, 'air_data': 3}  # (wx wy wz ax ay az), (x y z qx qy qz qw), (x y z)
COUNTERS = ('received', 'out_of_order', 'duplicate', 'late', 'invalid', 'jump', 'overrun')
DROPPED = ('duplicate', 'late', 'invalid')
_NS = 1_000_000_000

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
            if imu.size > 1 and imu.newest is not None:  # newest is set whenever a sample is held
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
    """Integer ns -> float s exactly as the bag reader converts (``bagio.stamps.ns_to_seconds``)."""
    out = ns_to_seconds(ns)
    return float(out) if np.ndim(out) == 0 else out


def _since(copy: tuple[np.ndarray, np.ndarray], t0_ns: int, make: Any) -> Any:
    stamps, rows = copy
    keep = stamps >= t0_ns
    return make(_seconds(stamps[keep]), rows[keep]) if keep.any() else None

