"""live.SeriesPacer: each stamp of the live series once, in stamp order, spread over the next period."""

from __future__ import annotations

import numpy as np

from flight_state_estimator.live.pacing import SeriesPacer

NS = 1_000_000_000


def series(topic: str, start_s: float, end_s: float, rate: float) -> tuple[str, list[tuple[int, bytes]]]:
    n = int(round((end_s - start_s) * rate)) + 1
    stamps = [int(round((start_s + i / rate) * NS)) for i in range(n)]
    return topic, [(ns, f'{topic}@{ns}'.encode()) for ns in stamps]


def stamps_of(messages: list, topic: str) -> list[int]:
    return [int(raw.decode().split('@')[1]) for _, t, raw in messages if t == topic]


def run(pacer: SeriesPacer, start: float, end: float, tick: float = 1e-3) -> list[tuple[float, str, bytes]]:
    """A publishing loop polling every ``tick`` s from ``start`` to ``end``: (time, topic, payload)."""
    out = []
    for now in np.arange(start, end + tick / 2, tick):
        out += [(float(now), topic, raw) for topic, raw in pacer.due(float(now))]
    return out


def test_the_first_estimate_sends_its_last_lead_seconds_evenly_spread():
    pacer = SeriesPacer(lead=5.0)
    count = pacer.schedule([series('/odom', 0.0, 30.0, 10.0)], now=100.0, spread=5.0)
    assert count == 50  # (25, 30] s at 10 Hz
    assert pacer.due(99.99) == [] and pacer.next_due() == 100.0
    sent = run(pacer, 100.0, 106.0)
    assert stamps_of(sent, '/odom') == [int(round((25.1 + 0.1 * i) * NS)) for i in range(50)]
    times = np.array([t for t, _, _ in sent])
    np.testing.assert_allclose(times, 100.0 + 0.1 * np.arange(50), atol=2e-3)  # evenly over 5 s
    assert pacer.next_due() is None


def test_an_overlapping_estimate_sends_only_newer_stamps_and_replaces_the_queue():
    pacer = SeriesPacer(lead=5.0)
    pacer.schedule([series('/odom', 0.0, 30.0, 10.0), series('/wind', 0.05, 30.0, 2.0)], 0.0, 5.0)
    sent = run(pacer, 0.0, 2.0)  # part of the first batch is out
    newer_wind = series('/wind', 5.05, 35.0, 2.0)
    pacer.schedule([series('/odom', 5.0, 35.0, 10.0), newer_wind], 2.0, 5.0)
    sent += run(pacer, 2.0, 8.0)
    odom = stamps_of(sent, '/odom')
    assert odom[0] == int(round(25.1 * NS)) and odom[-1] == 35 * NS
    assert np.all(np.diff(odom) == NS // 10)  # every stamp once, in order: no gap, no repeat
    wind = stamps_of(sent, '/wind')
    assert wind[-1] == newer_wind[1][-1][0] and np.all(np.diff(wind) == NS // 2)


def test_a_late_publisher_catches_up_without_a_burst():
    pacer = SeriesPacer(lead=1.0)
    pacer.schedule([series('/odom', 0.0, 1.0, 100.0)], 0.0, 1.0)  # 100 messages, one every 10 ms
    late = run(pacer, 0.5, 2.0, tick=1e-4)  # nothing was published for the first half second
    times = np.array([t for t, _, _ in late])
    assert len(late) == 100 and np.diff(times).min() >= 0.005 - 1e-9  # half a step apart, at least
    assert times[-1] < 1.05  # caught up at twice the rate


def test_time_going_back_starts_afresh_and_nothing_new_sends_nothing():
    pacer = SeriesPacer(lead=2.0)
    pacer.schedule([series('/odom', 0.0, 10.0, 10.0)], 0.0, 1.0)
    assert len(run(pacer, 0.0, 2.0)) == 20
    assert pacer.schedule([series('/odom', 0.0, 10.0, 10.0)], 5.0, 1.0) == 0  # same window: nothing new
    assert pacer.schedule([series('/odom', 0.0, 4.0, 10.0)], 6.0, 1.0) == 20  # a looped replay: last 2 s
    assert stamps_of(run(pacer, 6.0, 8.0), '/odom')[0] == int(round(2.1 * NS))


def test_drain_publishes_everything_in_order_ties_in_batch_order():
    pacer = SeriesPacer(lead=1.0)
    pacer.schedule([series('/a', 0.0, 1.0, 20.0), series('/b', 0.0, 1.0, 20.0)], 0.0, 0.05)
    out: list[tuple[str, bytes]] = []
    assert pacer.drain(lambda topic, raw: out.append((topic, raw))) == 40
    a, b = stamps_of([(0, *x) for x in out], '/a'), stamps_of([(0, *x) for x in out], '/b')
    assert a == b == sorted(a) and [t for t, _ in out[:2]] == ['/a', '/b']
