"""live.scheduler without ROS: numbered requests served one at a time, failures counted, the status."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any

import pytest

from flight_state_estimator.errors import InputError
from flight_state_estimator.live.buffers import COUNTERS, TOPIC_KEYS
from flight_state_estimator.live.scheduler import EstimateScheduler, LiveState, counts_line, status_values


@dataclass
class FakeResult:
    converged: bool = True
    warnings: tuple = ()

    def describe(self) -> str:
        return 'window 0.000-1.000 s: converged'


@dataclass
class FakeSnapshot:
    record: Any = 'record'


class FakeBuffers:
    def __init__(self, ready: bool = True) -> None:
        self.ready = ready
        self.min_windows: list[float] = []

    def snapshot(self, min_window: float) -> tuple[Any, str]:
        self.min_windows.append(min_window)
        return (FakeSnapshot(), '') if self.ready else (None, '3 IMU samples over 0.02 s buffered')

    def status(self) -> dict[str, Any]:
        counts = {key: dict.fromkeys(COUNTERS, 0) for key in TOPIC_KEYS}
        counts['imu'].update(received=10, duplicate=1, late=2)
        counts['pose'].update(received=4, invalid=3, jump=1)
        return {'window_fill': 0.5, 'buffered_s': 2.0, 'imu_samples': 9, 'pose_samples': 1,
                'air_data_samples': 0, 'counts': counts}


class FakeEstimator:
    def __init__(self) -> None:
        self.accepted: list[Any] = []

    def options_for(self, snapshot: Any) -> tuple[str, tuple[str, ...]]:
        return 'options', ()

    def accept(self, result: Any) -> None:
        self.accepted.append(result)


@dataclass
class FakeProcess:
    outcome: Any = field(default_factory=FakeResult)  # a result, or an exception to raise
    calls: int = 0
    restarts: int = 0
    gate: threading.Event | None = None  # when set: each estimate waits for it

    def estimate(self, record: Any, options: Any, warm: Any, encode: Any) -> tuple[Any, list]:
        self.calls += 1
        if self.gate is not None:
            self.gate.wait(10)
        if isinstance(self.outcome, BaseException):
            raise self.outcome
        return self.outcome, [('/fse/odometry', [(1, b'x')])]

    def restart(self) -> None:
        self.restarts += 1


class FakeLog:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, message: str) -> None:
        self.lines.append(('info', message))

    def warning(self, message: str) -> None:
        self.lines.append(('warning', message))

    def error(self, message: str) -> None:
        self.lines.append(('error', message))


def make(buffers: FakeBuffers | None = None, process: FakeProcess | None = None
         ) -> tuple[EstimateScheduler, FakeLog, list[list]]:
    published: list[list] = []
    log = FakeLog()
    scheduler = EstimateScheduler(buffers or FakeBuffers(), FakeEstimator(), process or FakeProcess(),
                                  ('topics', 'frames', frozenset()), lambda b: published.append(b) or 1,
                                  lambda: None, log, min_window=5.0)
    return scheduler, log, published


@contextlib.contextmanager
def serving(scheduler: EstimateScheduler) -> Iterator[threading.Thread]:
    """The scheduler's worker thread, stopped and joined at the end (also when an assertion fails)."""
    worker = threading.Thread(target=scheduler.run, daemon=True)
    worker.start()
    try:
        yield worker
    finally:
        scheduler.stop()
        worker.join(10)


def test_a_request_is_estimated_published_and_answered():
    scheduler, log, published = make()
    with serving(scheduler) as worker:
        number = scheduler.request(force=False)
        assert scheduler.wait_for(number, 10) == (True, 'window 0.000-1.000 s: converged')
        assert published == [[('/fse/odometry', [(1, b'x')])]]
        assert (scheduler.state.estimates, scheduler.state.failed, scheduler.state.ok) == (1, 0, True)
        assert scheduler.buffers.min_windows == [5.0]  # not forced: waits for live.min_window
        assert scheduler.estimator.accepted == [scheduler.state.last]
        assert log.lines == [('info', 'live: published or queued 1 messages; '
                                      'window 0.000-1.000 s: converged')]
    assert not worker.is_alive()


def test_requests_during_an_estimate_merge_into_the_next_one_and_force_carries_over():
    gate = threading.Event()
    process = FakeProcess(gate=gate)
    scheduler, _, _ = make(process=process)
    with serving(scheduler):
        first = scheduler.request(force=False)
        while process.calls == 0:  # the first estimate is running
            threading.Event().wait(0.001)
        second, third = scheduler.request(force=False), scheduler.request(force=True)
        gate.set()
        assert scheduler.wait_for(third, 10)[0]
        assert scheduler.wait_for(first, 1)[0] and scheduler.wait_for(second, 1)[0]
        assert process.calls == 2 and scheduler.buffers.min_windows == [5.0, 0.0]


def test_too_little_data_is_waiting_not_a_failure():
    scheduler, _, published = make(buffers=FakeBuffers(ready=False))
    with serving(scheduler):
        ok, message = scheduler.wait_for(scheduler.request(force=True), 10)
        assert not ok and message == 'waiting for data: 3 IMU samples over 0.02 s buffered'
        assert (scheduler.state.failed, scheduler.state.message, published) == (0, message, [])


def test_a_failed_estimate_is_counted_and_the_worker_goes_on():
    process = FakeProcess(outcome=InputError('/imu: stamp 3.5 s is not finite'))
    scheduler, log, _ = make(process=process)
    with serving(scheduler):
        failed = scheduler.wait_for(scheduler.request(force=True), 10)
        assert failed == (False, '/imu: stamp 3.5 s is not finite')
        process.outcome = RuntimeError('a bug')
        ok, message = scheduler.wait_for(scheduler.request(force=True), 10)
        assert not ok and message == 'internal error: RuntimeError: a bug'
        process.outcome = FakeResult()
        assert scheduler.wait_for(scheduler.request(force=True), 10)[0]  # still serving
        assert (scheduler.state.failed, scheduler.state.estimates) == (1, 1)
        assert [level for level, _ in log.lines] == ['warning', 'error', 'info']


def test_an_ended_estimating_process_is_restarted():
    process = FakeProcess(outcome=BrokenProcessPool('killed'))
    scheduler, log, _ = make(process=process)
    with serving(scheduler):
        ok, message = scheduler.wait_for(scheduler.request(force=True), 10)
        assert not ok and message == 'the estimating process ended; this estimate is lost'
        assert process.restarts == 1 and scheduler.state.failed == 1
        assert log.lines[0] == ('error', 'live: the estimating process ended (killed); starting a new one')


def test_waiting_requests_end_at_stop_or_timeout():
    scheduler, _, _ = make()  # no worker: nothing is ever served
    assert scheduler.wait_for(scheduler.request(force=True), 0.01) == (False, 'no estimate within 0.01 s')
    scheduler.stop()
    assert scheduler.stopping
    assert scheduler.wait_for(scheduler.request(force=True), 10) == (False, 'shutting down')
    scheduler.run()  # returns at once once stopped


def test_status_before_any_estimate():
    values = dict(status_values(FakeBuffers().status(), LiveState()))
    assert (values['window_fill'], values['buffered_s'], values['imu_samples']) == ('0.500', '2.000', '9')
    assert (values['busy'], values['estimates'], values['failed_estimates']) == ('false', '0', '0')
    assert values['last_converged'] == values['last_cost'] == values['last_window_start'] == ''
    assert (values['imu.duplicate'], values['pose.invalid'], values['pose.jump']) == ('1', '3', '1')
    assert values['dropped'] == '6'  # duplicate + late + invalid, not jumps


def test_counts_line():
    line = counts_line(FakeBuffers().status())
    assert line == ('received imu 10, pose 4, air_data 0; 1 duplicate, 2 late, 3 invalid, 0 out_of_order, '
                    '1 jump, 0 overrun')


@pytest.mark.parametrize('force', [False, True])
def test_request_numbers_count_up(force):
    scheduler, _, _ = make()
    assert [scheduler.request(force) for _ in range(3)] == [1, 2, 3]
