"""Live scheduling without ROS: estimates on request, one at a time on a worker thread, and their status.

The node's timer (every ``live.period``) and its ``~/estimate`` service call ``EstimateScheduler.request``;
the worker (``EstimateScheduler.run``, on a thread of the node's) takes a snapshot of the buffers, has
the estimating process estimate it and hands the serialized messages to ``publish``, so that no
callback waits for an estimate. Requests that arrive while an estimate runs merge into the next one.
``status_values`` is what /diagnostics reports. Everything is guarded by one condition variable.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Protocol

from ..errors import FseError, InputError
from .buffers import LiveBuffers
from .estimating import EstimatingProcess, LiveEstimator, LiveResult
from .pacing import Batches

__all__ = ['EstimateScheduler', 'LiveState', 'Log', 'counts_line', 'status_values']


class Log(Protocol):
    """Where the scheduler logs (the node's rclpy logger)."""

    def info(self, message: str) -> Any: ...

    def warning(self, message: str) -> Any: ...

    def error(self, message: str) -> Any: ...


@dataclass
class LiveState:
    """What /diagnostics reports about the estimates."""

    estimates: int = 0
    failed: int = 0
    busy: bool = False
    last: LiveResult | None = None  # the last published estimate
    ok: bool = False
    message: str = 'waiting for data'


class EstimateScheduler:
    """Numbered estimate requests served one at a time by ``run`` (a worker thread's target).

    ``publish`` takes the serialized messages of an estimate (``LivePublishers.publish_batches``) and
    returns how many it published or queued; ``on_change`` is called as each estimate starts and ends
    (the node publishes /diagnostics then); ``encode`` is what ``run_estimate`` serializes.
    """

    def __init__(self, buffers: LiveBuffers, estimator: LiveEstimator, process: EstimatingProcess,
                 encode: tuple[Any, Any, frozenset[str]], publish: Callable[[Batches], int],
                 on_change: Callable[[], None], log: Log, min_window: float) -> None:
        self.buffers, self.estimator, self.process = buffers, estimator, process
        self.encode, self.publish, self.on_change, self.log = encode, publish, on_change, log
        self.min_window = min_window  # s of IMU data an unforced request waits for
        self.state = LiveState()
        self._cond = threading.Condition()
        self._requested = self._started = self._done = 0
        self._force = self._stopping = False
        self._outcome: tuple[bool, str] = (False, 'no estimate yet')

    @property
    def stopping(self) -> bool:
        return self._stopping

    def request(self, force: bool) -> int:
        """Ask for an estimate (``force``: also with less than live.min_window of data); its number."""
        with self._cond:
            self._requested += 1
            self._force = self._force or force
            self._cond.notify_all()
            return self._requested

    def wait_for(self, number: int, timeout: float) -> tuple[bool, str]:
        """(converged, message) of the estimate that served request ``number``; waits up to ``timeout`` s."""
        with self._cond:
            done = self._cond.wait_for(lambda: self._done >= number or self._stopping, timeout)
            if done and self._done >= number:
                return self._outcome
            return False, 'shutting down' if self._stopping else f'no estimate within {timeout:g} s'

    def stop(self) -> None:
        """Let ``run`` return after the estimate it is running; waiting requests get 'shutting down'."""
        with self._cond:
            self._stopping = True
            self._cond.notify_all()

    def run(self) -> None:
        """Serve requests until ``stop``: the worker thread."""
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._requested > self._started or self._stopping)
                if self._stopping:
                    return
                number, force = self._requested, self._force
                self._started, self._force, self.state.busy = number, False, True
            self.on_change()  # busy now, not at the next period: an estimate may take less
            try:
                outcome = self._estimate_and_publish(0.0 if force else self.min_window)
            except Exception as err:  # a bug must not silently stop live estimation
                outcome = (False, f'internal error: {type(err).__name__}: {" ".join(str(err).split())}')
                self.log.error(f'live: {outcome[1]}')
            with self._cond:
                self._done, self._outcome, self.state.busy = number, outcome, False
                self._cond.notify_all()
            self.on_change()

    def _estimate_and_publish(self, min_window: float) -> tuple[bool, str]:
        snapshot, reason = self.buffers.snapshot(min_window)
        if snapshot is None:
            reason = f'waiting for data: {reason}'
            with self._cond:
                self.state.ok, self.state.message = False, reason
            return False, reason
        try:
            result, batches = self._estimate_elsewhere(snapshot)
            count = self.publish(batches)
        except FseError as err:
            message = ' '.join(str(err).split())
            self.log.warning(f'live: estimate failed: {message}')
            with self._cond:
                self.state.failed += 1
                self.state.ok, self.state.message = False, message
            return False, message
        package_log = logging.getLogger('flight_state_estimator')
        for template, args in result.warnings:
            package_log.warning(template, *args)  # once per kind (node.ros_logging.OnceFilter)
        text = result.describe()
        (self.log.info if result.converged else self.log.warning)(
            f'live: published or queued {count} messages; {text}')
        with self._cond:
            self.state.estimates += 1
            self.state.last, self.state.ok, self.state.message = result, result.converged, text
        return result.converged, text

    def _estimate_elsewhere(self, snapshot: Any) -> tuple[LiveResult, Batches]:
        """The estimate and its serialized messages from the estimating process, which has a GIL of
        its own: the input callbacks keep their pace while it works."""
        options, warm = self.estimator.options_for(snapshot)
        try:
            result, batches = self.process.estimate(snapshot.record, options, warm, self.encode)
        except BrokenProcessPool as err:
            self.log.error(f'live: the estimating process ended ({err}); starting a new one')
            self.process.restart()
            raise InputError('the estimating process ended; this estimate is lost') from err
        self.estimator.accept(result)
        return result, batches

    def status(self) -> tuple[list[tuple[str, str]], bool, str]:
        """(the /diagnostics key-value pairs, ok, message), read consistently."""
        with self._cond:
            return status_values(self.buffers.status(), self.state), self.state.ok, self.state.message


def status_values(status: dict[str, Any], state: LiveState) -> list[tuple[str, str]]:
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


def counts_line(status: dict[str, Any]) -> str:
    """The intake counts of ``LiveBuffers.status()`` in one line, for the log at shutdown."""
    counts = status['counts']
    received = ', '.join(f'{k} {c["received"]}' for k, c in counts.items())
    other = ', '.join(f'{sum(c[name] for c in counts.values())} {name}'
                      for name in ('duplicate', 'late', 'invalid', 'out_of_order', 'jump', 'overrun'))
    return f'received {received}; {other}'


def _flag(value: bool) -> str:
    return 'true' if value else 'false'
