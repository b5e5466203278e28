"""core.repair on small arrays: each defect is either repaired (counted, first stamp named) or a
one-line InputError naming topic and stamp; the gap detector tells gaps from changes of rate."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest

from flight_state_estimator.core.options import EstimatorOptions, PoseOptions, RepairOptions
from flight_state_estimator.core.records import AirDataSeries, FlightRecord, ImuSeries, PoseSeries
from flight_state_estimator.core.repair import find_imu_gaps, repair_record, stamp_offset_repair
from flight_state_estimator.errors import InputError

T0 = 1000.0
TOPICS = {'imu': '/imu', 'pose': '/pose', 'air_data': '/air_data'}


def record(n: int = 1000, rate: float = 100.0) -> FlightRecord:
    t = T0 + np.arange(n) / rate
    w = np.column_stack([np.sin(t), np.cos(t), 0.1 * t - 100.0])
    f = np.column_stack([np.zeros(n), np.zeros(n), np.full(n, 9.8)])
    tp = T0 + np.arange(0, n / rate, 0.1)
    pose = PoseSeries(tp, np.column_stack([tp, 2 * tp, 0 * tp]), np.tile([0.0, 0.0, 0.0, 1.0], (tp.size, 1)))
    air = AirDataSeries(tp.copy(), np.ones((tp.size, 3)))
    return FlightRecord(ImuSeries(t, w, f), pose, air)


def options(**repair) -> EstimatorOptions:
    return EstimatorOptions(pose=PoseOptions(position_sigma=(1.0, 1.0, 1.0)), repair=RepairOptions(**repair))


def kinds(result) -> dict[str, int]:
    return {r.kind: r.count for r in result.repairs}


# ----------------------------------------------------------------------------------------------- gaps


def test_a_gap_is_found_with_its_start_end_and_local_interval():
    t = np.concatenate([np.arange(0, 1, 0.01), np.arange(1.5, 2.5, 0.01)])
    (gap,) = find_imu_gaps(t, 5.0)
    assert gap.sample == 99 and gap.start == pytest.approx(0.99) and gap.end == pytest.approx(1.5)
    assert gap.interval == pytest.approx(0.01) and gap.length == pytest.approx(0.51)


@pytest.mark.parametrize('rates', [(100.0, 400.0), (400.0, 100.0), (100.0, 10.0), (50.0, 1000.0)])
def test_a_change_of_rate_is_not_a_gap(rates):
    a = np.arange(0, 1, 1 / rates[0])
    b = a[-1] + np.arange(1, 200) / rates[1]
    assert find_imu_gaps(np.concatenate([a, b]), 5.0) == []


def test_jitter_is_not_a_gap_but_a_dropout_next_to_a_rate_change_is():
    rng = np.random.default_rng(1)
    t = np.cumsum(0.01 * (1 + 0.3 * rng.uniform(-1, 1, 2000)))
    assert find_imu_gaps(t, 5.0) == []
    a, b = np.arange(0, 1, 0.01), 1.2 + np.arange(0, 1, 0.0025)  # 100 Hz, 0.2 s dropout, 400 Hz
    (gap,) = find_imu_gaps(np.concatenate([a, b]), 5.0)
    assert gap.start == pytest.approx(0.99) and gap.end == pytest.approx(1.2)


def test_too_few_intervals_tell_no_gaps():
    assert find_imu_gaps(np.array([0.0, 1.0, 5.0]), 5.0) == []


# ------------------------------------------------------------------------------------ bad samples


def test_non_finite_samples_are_dropped_counted_and_named(caplog):
    rec = record()
    rec.imu.angular_velocity[123, 2] = np.nan
    rec.imu.linear_acceleration[400, 0] = np.inf
    rec.pose.position[3, 1] = np.nan
    with caplog.at_level(logging.WARNING):
        out = repair_record(rec, options(), TOPICS)
    assert out.record.imu.t.size == 998 and out.record.pose.t.size == rec.pose.t.size - 1
    imu = [r for r in out.repairs if r.topic == '/imu'][0]
    assert (imu.kind, imu.count, imu.first_stamp) == ('non_finite', 2, pytest.approx(T0 + 1.23))
    assert 'angular_velocity.z is nan' in imu.detail
    assert '/imu: non_finite: 2 samples with a non-finite value dropped' in caplog.text
    assert '/pose: non_finite: 1 samples' in caplog.text


def test_too_many_bad_samples_is_an_error_naming_the_topic_and_fraction():
    rec = record()
    rec.imu.angular_velocity[100:120, 0] = np.nan
    with pytest.raises(InputError, match=r'/imu: 20 of 1000 samples \(2%\) are bad \(20 non finite from '
                                         r'stamp 1001\.000000 s\); more than input\.max_bad_fraction \(1%\)'):
        repair_record(rec, options(), TOPICS)
    out = repair_record(rec, options(max_bad_fraction=0.05), TOPICS)
    assert kinds(out) == {'non_finite': 20, 'gap_bridged': 1}  # 20 in a row leave a 0.21-s gap: bridged
    assert out.record.imu.t.size == 1000


def test_max_bad_fraction_zero_refuses_any_repair():
    rec = record()
    rec.air_data.velocity[0, 0] = np.nan
    with pytest.raises(InputError, match=r'/air_data: 1 of 100 samples'):
        repair_record(rec, options(max_bad_fraction=0.0), TOPICS)


def test_backwards_and_repeated_stamps_are_sorted_and_dropped():
    rec = record()
    t = rec.imu.t
    for a in (t, rec.imu.angular_velocity, rec.imu.linear_acceleration):
        a[[300, 301]] = a[[301, 300]]  # one message recorded late: stamp and values travel together
    t[500] = t[499]  # a repeated stamp
    out = repair_record(rec, options(), TOPICS)
    assert kinds(out) == {'out_of_order': 1, 'duplicate': 1}
    assert np.all(np.diff(out.record.imu.t) > 0) and out.record.imu.t.size == 999
    # the reordered pair travels with its values
    i = int(np.searchsorted(out.record.imu.t, T0 + 3.0))
    assert out.record.imu.angular_velocity[i, 0] == pytest.approx(np.sin(T0 + 3.0))


def test_pervasive_backwards_stamps_are_an_error():
    rec = record()
    rec.imu.t[1:400:2], rec.imu.t[2:401:2] = rec.imu.t[2:401:2].copy(), rec.imu.t[1:400:2].copy()
    with pytest.raises(InputError, match=r'/imu: 200 of 1000 samples .* out of order from stamp'):
        repair_record(rec, options(), TOPICS)


def test_a_clock_jump_is_named_or_split_to_the_longest_part():
    rec = record()
    rec.imu.t[700:] -= 50.0  # the clock was set back by 50 s after 7 s
    with pytest.raises(InputError, match=r'/imu: clock jump: header stamp 957\.000000 s \(index 700\) '
                                         r'is 49\.990000 s behind .* imu\.gap_policy: split'):
        repair_record(rec, options(), TOPICS)
    out = repair_record(rec, options(gap_policy='split'), TOPICS)
    assert out.record.imu.t.size == 700 and out.record.imu.t[0] == T0
    assert kinds(out)['clock_jump'] == 1


def test_saturated_samples_are_dropped_and_a_long_run_is_a_gap():
    rec = record()
    rec.imu.linear_acceleration[200:203, 2] = 160.0  # a 30-ms spike at a +-16 g accelerometer's limit
    out = repair_record(rec, options(accel_range=156.9), TOPICS)
    assert kinds(out) == {'saturated': 3} and out.record.imu.t.size == 997
    rec.imu.linear_acceleration[200:280, 2] = 160.0  # 0.8 s clipped
    with pytest.raises(InputError, match=r'/imu: IMU gap of 0\.810000 s from stamp 1001\.990000 s .* '
                                         r'longer than imu\.max_bridge'):
        repair_record(rec, options(accel_range=156.9), TOPICS)
    out = repair_record(rec, options(accel_range=156.9, gap_policy='split'), TOPICS)
    assert out.record.imu.t[0] == pytest.approx(T0 + 2.8) and out.record.imu.t.size == 720
    rec.imu.linear_acceleration[200:280, 2] = 150.0  # within 16 g, the full scale assumed without a range
    assert repair_record(rec, options(), TOPICS).record.imu.t.size == 1000


# -------------------------------------------------------------------------------------- gap policies


def gapped() -> FlightRecord:
    rec = record()
    keep = np.ones(1000, bool)
    keep[300:320] = False  # 0.21 s without IMU samples
    imu = rec.imu
    return dataclasses.replace(rec, imu=ImuSeries(imu.t[keep], imu.angular_velocity[keep],
                                                  imu.linear_acceleration[keep]))


def test_bridge_interpolates_at_the_local_interval_and_names_the_gap():
    out = repair_record(gapped(), options(), TOPICS)
    (r,) = out.repairs
    assert r.kind == 'gap_bridged' and r.first_stamp == pytest.approx(T0 + 2.99)
    assert '1002.990000 s to 1003.200000 s (0.210000 s)' in r.detail
    t = out.record.imu.t
    assert t.size == 1000 and np.allclose(np.diff(t), 0.01)
    for k in range(3):
        expect = np.interp(t[300:320], [t[299], t[320]], [out.record.imu.angular_velocity[299, k],
                                                          out.record.imu.angular_velocity[320, k]])
        assert np.allclose(out.record.imu.angular_velocity[300:320, k], expect)


def test_error_policy_stops_naming_the_gap():
    with pytest.raises(InputError, match=r'^/imu: IMU gap of 0\.210000 s from stamp 1002\.990000 s to '
                                         r'1003\.200000 s .*imu\.gap_policy is error'):
        repair_record(gapped(), options(gap_policy='error'), TOPICS)


def test_split_keeps_the_longest_part_and_moves_zero_weight_windows():
    pose = PoseOptions(position_sigma=(1.0, 1.0, 1.0), zero_weight_windows=((4.0, 5.0),))
    opts = dataclasses.replace(options(gap_policy='split'), pose=pose)
    out = repair_record(gapped(), opts, TOPICS)
    assert out.record.imu.t[0] == pytest.approx(T0 + 3.2) and out.record.imu.t[-1] == pytest.approx(T0 + 9.99)
    assert np.allclose(out.options.pose.zero_weight_windows, [(0.8, 1.8)])
    assert out.repairs[0].kind == 'split'


def test_the_window_is_cut_first_so_gaps_outside_it_do_not_matter():
    opts = dataclasses.replace(options(gap_policy='error'), window=(4.0, 9.0))
    out = repair_record(gapped(), opts, TOPICS)
    assert out.repairs == [] and out.options.window is None
    assert out.record.imu.t[0] == pytest.approx(T0 + 4.0)


# ------------------------------------------------------------------------------------------ sources


def test_a_measured_source_without_samples_in_the_window_is_an_error():
    rec = record()
    rec.pose.t += 100.0
    with pytest.raises(InputError, match=r'/pose: no samples inside the estimated IMU window 1000\.000000 s '
                                         r'to 1009\.990000 s \(its 100 samples span 1100'):
        repair_record(rec, options(), TOPICS)


def test_an_unused_source_without_samples_in_the_window_is_a_warning(caplog):
    rec = record()
    rec.air_data.t -= 100.0
    with caplog.at_level(logging.WARNING):
        out = repair_record(rec, options(), TOPICS)
    assert out.record.air_data is None
    assert '/air_data: no samples inside the estimated IMU window' in caplog.text


def test_clean_input_is_returned_unchanged():
    rec = record()
    out = repair_record(rec, options(), TOPICS)
    assert out.repairs == [] and np.array_equal(out.record.imu.t, rec.imu.t)


def test_stamp_offsets_are_named_with_their_size():
    header = np.arange(100) * 0.01
    assert stamp_offset_repair('/imu', header, header + 0.002, 1.0, False) is None
    r = stamp_offset_repair('/imu', header, header - 3600.0, 1.0, False)
    assert r.kind == 'stamp_offset' and '+3600.000000 s (median' in r.detail and r.count == 100
    r = stamp_offset_repair('/imu', header, header - 3600.0, 1.0, True)
    assert r.kind == 'record_times'


def test_split_moves_the_manoeuvre_windows_and_keeps_those_before_it():
    from flight_state_estimator.core.options import SegmentOptions

    opts = dataclasses.replace(options(gap_policy='split'),
                               segments=SegmentOptions(windows=((1.0, 3.5), (5.0, 7.0))))
    out = repair_record(gapped(), opts, TOPICS)
    assert np.allclose(out.options.segments.windows, [(-2.2, 0.3), (1.8, 3.8)])


def test_gaps_between_manoeuvre_windows_do_not_count():
    from flight_state_estimator.core.options import SegmentOptions

    for policy in ('error', 'split', 'bridge'):  # the gap at 2.99 s lies between the windows
        opts = dataclasses.replace(options(gap_policy=policy, max_bridge=0.0),
                                   segments=SegmentOptions(windows=((1.0, 2.0), (5.0, 7.0))))
        out = repair_record(gapped(), opts, TOPICS)
        assert out.repairs == [] and out.record.imu.t.size == 980
        assert out.options.segments.windows == ((1.0, 2.0), (5.0, 7.0))


def test_segment_policy_keeps_every_part_and_multiple_shooting_starts_a_segment_there():
    from flight_state_estimator.core.segments import plan_segments

    out = repair_record(gapped(), options(gap_policy='segment'), TOPICS)
    (r,) = out.repairs
    assert r.kind == 'gap_segmented' and r.count == 1 and r.first_stamp == pytest.approx(T0 + 2.99)
    assert out.record.imu.t.size == 980  # nothing dropped, nothing interpolated
    plan = plan_segments(out.record.imu.t - out.record.imu.t[0], out.options)
    assert plan.count == 2 and plan.linked == (False, False)
    assert plan.stop[0] == 299 and plan.start[1] == 300
