"""Live output pacing without ROS: each stamp of the series topics once, in stamp order, at an even pace.

Windows overlap, so publishing every estimate's whole trajectory would send each sample many times, in
bursts a subscriber's queue cannot hold, old and new estimates mixed. The series topics (odometry, /tf,
wind, NavSatFix) therefore carry each stamp once, in stamp order: an estimate schedules only its samples
newer than those already sent (the first one, or the first after a jump, its last ``lead`` seconds),
spread evenly over the next period, and a newer estimate replaces what is still waiting, from the same
point on. In steady state that is the recorded rate, one message at a time, which a subscriber with the
default depth of 10 keeps up with. The whole window goes out at once as the latched nav_msgs/Path.
"""

from __future__ import annotations

import bisect
import math
import threading
import time
from collections import deque
from collections.abc import Callable

__all__ = ['Batches', 'SeriesPacer']

_NS = 1_000_000_000

Batches = list[tuple[str, list[tuple[int, bytes]]]]  # (topic, (stamp ns, serialized message)) in order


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
