"""Live mode without ROS: ring buffers, intake rules and counts, windows, warm start (``live``)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flight_state_estimator import params as config
from flight_state_estimator.bagio import stamps as m
from flight_state_estimator.errors import BagError, ConfigError
from flight_state_estimator.live import buffers as intake
from flight_state_estimator.live.estimating import (
    LiveEstimator,
    LiveResult,
    check_settings,
    estimating_process_init,
    run_estimate,
)
from flight_state_estimator.params.names import FrameNames, TopicNames
from flight_state_estimator.sim import flight as simulate

NS = 1_000_000_000
T0 = 1_700_000_000 * NS
IMU_ROW = (0.0, 0.0, 0.0, 0.0, 0.0, 9.8)


def settings(**live_values: object) -> config.Settings:
    return config.load_settings('xv5_transition', overrides={f'live.{k}': v for k, v in live_values.items()})


def buffers(**live_values: object) -> intake.LiveBuffers:
    return intake.LiveBuffers(settings(**live_values).live)


def feed_imu(b: intake.LiveBuffers, seconds: np.ndarray) -> list[str]:
    return [b.add('imu', T0 + int(round(s * NS)), IMU_ROW) for s in seconds]


def held_imu(b: intake.LiveBuffers) -> np.ndarray:
    """Seconds after T0 of the IMU samples the next window would hold."""
    snapshot, _ = b.snapshot()
    return np.round((m.seconds_to_ns(snapshot.record.imu.t) - T0) / NS, 6)


# ------------------------------------------------------------------------------------------ buffers


def test_ring_buffer_keeps_the_newest_capacity_samples():
    ring = intake.RingBuffer(4, 1)
    evicted = [ring.append(ns, (float(ns),)) for ns in range(6)]
    assert evicted == [None] * 4 + [0, 1] and ring.size == 4 and ring.newest == 5
    stamps, rows = ring.copy()
    assert stamps.tolist() == [2, 3, 4, 5] and rows[:, 0].tolist() == [2.0, 3.0, 4.0, 5.0]
    assert ring.contains(3) and not ring.contains(1)


def test_memory_is_bounded_by_window_times_max_rate():
    b = buffers(window=2.0, min_window=1.0, max_rate=100.0)
    feed_imu(b, np.arange(0, 20, 0.01))  # 2000 samples at 100 Hz
    assert all(ring.stamps.size == 201 for ring in b._buffers.values())
    assert held_imu(b)[0] == pytest.approx(17.99) and b.counts['imu']['overrun'] == 0


def test_window_holds_the_latest_live_window_seconds():
    b = buffers(window=5.0, min_window=1.0)
    feed_imu(b, np.arange(0, 12, 0.01))
    held = held_imu(b)
    assert held[-1] == pytest.approx(11.99) and held[0] == pytest.approx(6.99)


def test_out_of_order_samples_are_kept_sorted_and_counted():
    b = buffers()
    seconds = np.arange(0, 2, 0.01)
    order = seconds.copy()
    order[10], order[11] = seconds[11], seconds[10]  # two samples swapped in transport
    outcomes = feed_imu(b, order)
    assert outcomes.count('out_of_order') == 1 and b.counts['imu']['out_of_order'] == 1
    np.testing.assert_allclose(held_imu(b), np.round(seconds, 6))


def test_duplicates_are_dropped_and_counted():
    b = buffers()
    seconds = np.arange(0, 1, 0.01)
    feed_imu(b, seconds)
    assert feed_imu(b, [seconds[-1], seconds[50]]) == ['duplicate', 'duplicate']
    assert b.counts['imu']['duplicate'] == 2 and len(held_imu(b)) == 100


def test_late_pose_older_than_the_imu_window_is_dropped():
    b = buffers(window=2.0, min_window=1.0)
    feed_imu(b, np.arange(0, 5, 0.01))
    assert b.add('pose', T0 + 2 * NS, (0.0,) * 6 + (1.0,)) == 'late'
    assert b.add('pose', T0 + 4 * NS, (0.0,) * 6 + (1.0,)) == 'accepted'
    assert b.counts['pose']['late'] == 1 and b.status()['pose_samples'] == 1


def test_a_backwards_jump_restarts_every_buffer():
    b = buffers(jump_threshold=1.0)
    feed_imu(b, np.arange(10, 15, 0.01))
    b.add('pose', T0 + 14 * NS, (0.0,) * 6 + (1.0,))
    assert feed_imu(b, [0.0])[0] == 'jump'  # e.g. a replay that loops
    feed_imu(b, np.arange(0.01, 1, 0.01))
    assert held_imu(b)[0] == 0.0 and len(held_imu(b)) == 100
    assert b.status()['pose_samples'] == 0 and b.counts['imu']['jump'] == 1
    assert 'buffers restarted' in b.take_events()[0] and b.take_events() == []


def test_an_imu_gap_beyond_the_threshold_restarts_but_a_small_one_does_not():
    b = buffers(jump_threshold=1.0)
    feed_imu(b, np.arange(0, 3, 0.01))
    assert feed_imu(b, [3.5])[0] == 'accepted'
    assert feed_imu(b, [5.0])[0] == 'jump'
    assert b.status()['imu_samples'] == 1 and b.counts['imu']['jump'] == 1


def test_non_finite_values_and_negative_stamps_are_invalid():
    b = buffers()
    assert b.add('imu', T0, (math.nan,) + IMU_ROW[1:]) == 'invalid'
    assert b.add('air_data', -5, (1.0, 2.0, 3.0)) == 'invalid'
    assert b.add('pose', -1, ()) == 'invalid'  # how the node passes on a payload it cannot decode
    assert b.counts['imu']['invalid'] == 1 and b.counts['pose']['invalid'] == 1
    assert b.counts['air_data']['invalid'] == 1 and b.status()['imu_samples'] == 0


def test_input_faster_than_max_rate_counts_overruns_once_logged():
    b = buffers(window=1.0, min_window=0.5, max_rate=50.0)
    feed_imu(b, np.arange(0, 2, 0.01))  # 100 Hz into buffers sized for 50 Hz
    assert b.counts['imu']['overrun'] > 0
    events = b.take_events()
    assert len(events) == 1 and 'faster than live.max_rate' in events[0]


def test_snapshot_waits_for_min_window_and_names_what_is_missing():
    b = buffers(min_window=5.0)
    feed_imu(b, np.arange(0, 2, 0.01))
    snapshot, reason = b.snapshot(5.0)
    assert snapshot is None and '200 IMU samples over 1.99 s buffered' in reason and '5 s' in reason
    assert b.snapshot(0.0)[0] is not None
    assert b.status()['window_fill'] == pytest.approx(1.99 / 30.0)


# ------------------------------------------------------------------------------------ same as a bag


@pytest.fixture(scope='module')
def flight():
    return simulate.simulate('xv5_transition', 0, duration=24.0)


def feed_flight(b: intake.LiveBuffers, record, *, shuffle: bool = False) -> None:
    """Every sample of a simulated record, interleaved by stamp (locally reordered with ``shuffle``)."""
    events = []
    imu, pose, air = record.imu, record.pose, record.air_data
    for ns, w, a in zip(m.seconds_to_ns(imu.t), imu.angular_velocity, imu.linear_acceleration):
        events.append((int(ns), 'imu', tuple(w) + tuple(a)))
    for ns, p, q in zip(m.seconds_to_ns(pose.t), pose.position, pose.orientation):
        events.append((int(ns), 'pose', tuple(p) + tuple(q)))
    for ns, v in zip(m.seconds_to_ns(air.t), air.velocity):
        events.append((int(ns), 'air_data', tuple(v)))
    events.sort(key=lambda e: e[0])
    if shuffle:  # swap every 7th IMU sample with the next and repeat every 11th message: transport hiccups
        imu_at = [i for i, event in enumerate(events) if event[1] == 'imu']
        for i, j in zip(imu_at[0:-1:7], imu_at[1::7]):
            events[i], events[j] = events[j], events[i]
        events += events[::11]
    for ns, key, row in events:
        b.add(key, ns, row)


def test_a_window_of_reordered_and_repeated_messages_equals_the_bag_record(flight, tmp_path):
    from flight_state_estimator import bagio

    simulate.write_simulation(tmp_path / 'bag', flight)
    expected = bagio.read_flight(tmp_path / 'bag', need_pose=True, need_air_data=True)
    b = buffers(window=60.0)
    feed_flight(b, flight.record, shuffle=True)
    snapshot, _ = b.snapshot()
    got = snapshot.record
    for name in ('t', 'angular_velocity', 'linear_acceleration'):
        np.testing.assert_array_equal(getattr(got.imu, name), getattr(expected.imu, name), err_msg=name)
    np.testing.assert_array_equal(got.pose.t, expected.pose.t)
    np.testing.assert_array_equal(got.pose.orientation, expected.pose.orientation)
    np.testing.assert_array_equal(got.air_data.velocity, expected.air_data.velocity)
    n = sum(len(series.t) for series in (flight.record.imu, flight.record.pose, flight.record.air_data))
    assert sum(c['duplicate'] for c in b.counts.values()) == len(range(0, n, 11))
    assert sum(c['out_of_order'] for c in b.counts.values()) > 0 and snapshot.origin == got.imu.t[0]


# -------------------------------------------------------------------------------------- estimating


def test_warm_start_takes_the_previous_state_at_the_new_window_start(flight):
    b = buffers(window=15.0)
    record = flight.record
    feed_flight(b, _cut(record, 16.0))
    estimator = LiveEstimator(settings().estimator)
    first = estimator.estimate(b.snapshot()[0])
    feed_flight(b, _cut(record, 24.0))
    snapshot = b.snapshot()[0]
    options, warm = estimator.options_for(snapshot)
    t0 = snapshot.record.imu.t[0]
    odom = first.outputs.odometry
    i = int(np.argmin(np.abs(odom.t - t0)))
    assert odom.t[i] == t0  # the new window starts on a sample the previous one smoothed
    guess = options.initial_guess
    assert (guess['x0'], guess['y0'], guess['z0']) == tuple(odom.position[i])
    assert (guess['vx0'], guess['vy0'], guess['vz0']) == tuple(odom.velocity[i])
    previous = {r.name: r.value for r in first.outputs.parameters}
    assert guess['gyro_bias_z'] == previous['gyro_bias_z']
    assert guess['pose_roll_bias'] == previous['pose_roll_bias'] and len(warm) == 17


def test_a_warm_started_window_starts_near_the_solution_and_ends_at_the_same_estimate(flight):
    from flight_state_estimator.core.evaluation import evaluate
    from flight_state_estimator.core.problem import build_problem, initial_values

    b = buffers(window=15.0)
    feed_flight(b, _cut(flight.record, 16.0))
    warm = LiveEstimator(settings().estimator)
    warm.estimate(b.snapshot()[0])
    feed_flight(b, _cut(flight.record, 24.0))
    snapshot = b.snapshot()[0]
    cold = LiveEstimator(settings().estimator)

    def first_cost(estimator: LiveEstimator) -> float:
        problem = build_problem(snapshot.record, estimator.options_for(snapshot)[0])
        return evaluate(problem, initial_values(problem), jacobian=False).cost

    start_warm, start_cold = first_cost(warm), first_cost(cold)
    hot, plain = warm.estimate(snapshot), cold.estimate(snapshot)
    assert hot.converged and plain.converged and hot.warm_started and not plain.warm_started
    assert start_warm < 1.2 * hot.cost < start_cold / 100  # the previous window knew this state
    for h, c in zip(hot.outputs.parameters, plain.outputs.parameters):
        assert h.name == c.name and abs(h.value - c.value) < 0.01 * c.std_error, h.name


def test_without_a_converged_previous_estimate_nothing_is_warm_started(flight):
    estimator = LiveEstimator(settings().estimator)
    b = buffers()
    feed_flight(b, _cut(flight.record, 8.0))
    options, warm = estimator.options_for(b.snapshot()[0])
    assert warm == () and options.initial_guess == {}


def test_fixed_parameters_keep_the_configured_value(flight):
    from flight_state_estimator.core.records import ParameterRow

    base = settings().estimator
    estimator = LiveEstimator(dataclasses.replace(base, fixed=('z0',), initial_guess={'z0': 55.0}))
    rows = [ParameterRow('z0', 50.0, 0.0, 'm', free=False), ParameterRow('gyro_bias_x', 0.01, 0.001, 'rad/s')]
    estimator.previous = LiveResult(_outputs_with(rows), True, 'converged', 3, 1.0, 0.1, ())
    b = buffers()
    feed_flight(b, _cut(flight.record, 8.0))
    options, warm = estimator.options_for(b.snapshot()[0])
    assert warm == ('gyro_bias_x',) and options.initial_guess == {'z0': 55.0, 'gyro_bias_x': 0.01}


def test_zero_weight_windows_count_from_the_first_sample_of_the_flight():
    est = LiveEstimator(config.load_settings('wake_vortex').estimator)  # air data ignored 9-21 s
    record = simulate.simulate('wake_vortex', 0, duration=30.0).record
    b = buffers(window=15.0)
    feed_flight(b, record)
    snapshot = b.snapshot()[0]
    options, _ = est.options_for(snapshot)
    shift = snapshot.record.imu.t[0] - snapshot.origin
    assert shift == pytest.approx(15.0, abs=0.02)
    ((start, end),) = options.air_data.zero_weight_windows
    assert (start, end) == pytest.approx((9.0 - shift, 21.0 - shift))
    assert options.window is None


def test_live_settings_refuse_bag_windows_and_an_existing_output(tmp_path):
    with pytest.raises(ConfigError, match=r"'window\.end' selects part of a bag and does not apply live"):
        check_settings(config.load_settings('xv5_transition', overrides={'window.end': 10.0}))
    with pytest.raises(BagError, match=r'output bag exists already; .*-p overwrite:=true'):
        check_settings(config.load_settings('xv5_transition', overrides={'output_bag': str(tmp_path)}))
    with pytest.raises(BagError, match=r'was not written by flight_state_estimator'):  # only our own
        check_settings(config.load_settings('xv5_transition', overrides={'output_bag': str(tmp_path),
                                                                              'overwrite': True}))
    with pytest.raises(ConfigError, match='nothing to fit'):
        check_settings(config.load_settings())


def _cut(record, seconds: float):
    """The part of a simulated record up to ``seconds`` after its first IMU sample."""
    t_end = record.imu.t[0] + seconds
    imu, pose, air = record.imu, record.pose, record.air_data

    def part(series, **arrays):
        keep = series.t <= t_end
        return type(series)(t=series.t[keep], **{k: v[keep] for k, v in arrays.items()})

    return dataclasses.replace(
        record,
        imu=part(imu, angular_velocity=imu.angular_velocity, linear_acceleration=imu.linear_acceleration),
        pose=part(pose, position=pose.position, orientation=pose.orientation),
        air_data=part(air, velocity=air.velocity))


def _outputs_with(rows):
    from flight_state_estimator.core.records import BiasEstimate, OdometrySeries, OutputSeries

    empty = np.zeros((0, 3))
    odom = OdometrySeries(np.zeros(0), empty, np.zeros((0, 4)), empty, empty, np.zeros((0, 6, 6)),
                          np.zeros((0, 6, 6)))
    biases = BiasEstimate(0.0, *([np.zeros(3)] * 6))
    return OutputSeries(odom, None, biases, rows)


def test_run_estimate_in_a_spawned_process_gives_the_messages_the_node_publishes(flight):
    """The node's estimating process: arguments and results must pickle; warnings come back."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor


    b = buffers()
    feed_flight(b, _cut(flight.record, 8.0))
    snapshot = b.snapshot()[0]
    estimator = LiveEstimator(settings().estimator)
    options, warm = estimator.options_for(snapshot)
    encode = (TopicNames(), FrameNames(), frozenset({'/fse/odometry', '/fse/parameters'}))
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context('spawn'),
                             initializer=estimating_process_init) as pool:
        result, batches = pool.submit(run_estimate, snapshot.record, options, warm, encode).result()
    here, _ = run_estimate(snapshot.record, options, warm)
    assert [topic for topic, _ in batches] == ['/fse/odometry', '/fse/parameters']  # parameters last
    assert len(batches[0][1]) == len(snapshot.record.imu.t) and len(batches[1][1]) == 1
    assert (result.cost, result.converged, result.message) == (here.cost, here.converged, here.message)
    np.testing.assert_array_equal(result.outputs.odometry.position, here.outputs.odometry.position)
    assert any('correlate beyond 0.95' in template for template, _ in result.warnings)


def test_live_estimates_leave_the_additional_sources_out(caplog):
    from flight_state_estimator.core.options import EstimatorOptions, SourceOptions

    radar = SourceOptions('radar_a', 'radar', '/radar_a', (1.0, 1e-3, 1e-3), (False,) * 3,
                          site=(0.0, 0.0, 0.0))
    with caplog.at_level('WARNING', logger='flight_state_estimator'):
        estimator = LiveEstimator(EstimatorOptions(sources=(radar,)))
    assert estimator.options.sources == ()
    assert 'additional sources (radar_a) are not subscribed' in caplog.text
