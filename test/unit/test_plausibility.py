"""core.plausibility on small arrays, and through repair_record: every check a counted repair naming
topic and first stamp, or a one-line InputError naming topic (and frame_id) and what to do."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from flight_state_estimator import params as config
from flight_state_estimator.core import plausibility as pl
from flight_state_estimator.core.options import (
    AirDataOptions,
    EstimatorOptions,
    PoseOptions,
    RepairOptions,
    SourceOptions,
)
from flight_state_estimator.core.records import (
    AirDataSeries,
    FlightRecord,
    ImuSeries,
    PoseSeries,
    SourceSeries,
)
from flight_state_estimator.core.repair import repair_record
from flight_state_estimator.errors import ConfigError, InputError
from flight_state_estimator.sim import flight as simulate

TOPICS = {'imu': '/imu', 'pose': '/pose', 'air_data': '/air_data'}
FRAMES = {'imu': 'base_link', 'pose': 'map', 'air_data': 'base_link'}


@pytest.fixture(scope='module')
def flight() -> FlightRecord:
    return simulate.simulate('xv5_transition', 0, duration=20.0).record


def copy(r: FlightRecord, **frame_ids: str) -> FlightRecord:
    imu = ImuSeries(r.imu.t.copy(), r.imu.angular_velocity.copy(), r.imu.linear_acceleration.copy())
    return FlightRecord(imu, PoseSeries(r.pose.t.copy(), r.pose.position.copy(), r.pose.orientation.copy()),
                        AirDataSeries(r.air_data.t.copy(), r.air_data.velocity.copy()), frame_ids=frame_ids)


def options(**repair) -> EstimatorOptions:
    pose = PoseOptions(position_sigma=(0.6, 0.6, 0.6), attitude_sigma=(0.0035, 0.0035, 0.0))
    return EstimatorOptions(pose=pose, air_data=AirDataOptions(), repair=RepairOptions(**repair))


def found(result) -> dict[tuple[str, str], object]:
    return {(r.topic, r.kind): r for r in result.repairs}


# -------------------------------------------------------------------------------------------- arrays


def test_stamps_out_of_range_are_the_ones_no_ros_time_holds():
    t = np.array([-1.0, 0.0, 1.7e9, 2.0**31 - 1, 2.0**31, 4.1e9, np.nan])
    assert pl.stamps_out_of_range(t).tolist() == [True, False, False, False, True, True, False]


def test_air_data_limits_per_encoding():
    v = np.array([[100.0, 0, 0], [0, 999.0, 20.0], [1e30, 0, 0], [800.0, 800.0, 0]])
    assert pl.air_data_implausible(v, 'velocity', 1000.0).tolist() == [False, False, True, True]
    angles = np.array([[50.0, 0.1, 0.0], [50.0, 4.0, 0.0], [50.0, 0.0, 1.6], [-2000.0, 0, 0]])
    assert pl.air_data_implausible(angles, 'airspeed_angles', 1000.0).tolist() == [False, True, True, True]
    assert pl.air_data_implausible(angles, 'airspeed', 1000.0).tolist() == [False, False, False, True]


def test_a_wild_point_is_off_the_track_but_noise_a_turn_and_a_fast_climb_are_not():
    rng = np.random.default_rng(0)
    t = np.arange(0, 60, 0.05)
    turn = np.column_stack([5000 * np.cos(0.05 * t), 5000 * np.sin(0.05 * t), 20.0 * t])  # 250 m/s, 20 m/s up
    p = turn + rng.normal(0, 0.6, turn.shape)
    assert not pl.position_outliers(p, 100.0).any()
    p[300, 1] += 10_000.0
    p[700, 2] -= 150.0
    assert np.flatnonzero(pl.position_outliers(p, 100.0)).tolist() == [300, 700]
    assert not pl.position_outliers(p, 0.0).any()  # 0: not checked
    assert not pl.position_outliers(p[:10], 100.0).any()  # too few to tell


def test_quaternion_norms_tell_zero_tiny_and_off_ones():
    q = np.array([[0, 0, 0, 1.0], [0, 0, 0, 1.3], [0, 0, 0, 0.0], [0, 0, 1e-300, 1e-300], [np.nan, 0, 0, 1],
                  [0, 0, 0, 1 + 1e-4]])
    degenerate, off = pl.quaternion_norms(q)
    assert degenerate.tolist() == [False, False, True, True, True, False]
    assert off.tolist() == [False, True, False, False, False, False]
    assert np.allclose(np.linalg.norm(pl.normalized(np.array([[0, 0, 3e-200, 4e-200]])), axis=1), 1.0)


def test_an_imu_too_slow_for_the_dynamics_names_the_rate_it_needs(flight):
    imu = flight.imu
    assert pl.imu_rate_problem(imu.t, imu.angular_velocity, 0.05) is None  # 100 Hz
    level, text = pl.imu_rate_problem(imu.t[::100], imu.angular_velocity[::100], 0.05)  # 0.098 rad
    assert level == 'error'
    assert re.match(r'1 Hz is too slow for the dynamics .* rad between two samples .*record the IMU at '
                    r'\d+ Hz or more$', text)
    level, text = pl.imu_rate_problem(imu.t[::20], imu.angular_velocity[::20], 0.05)  # 0.020 rad
    assert level == 'warning'
    assert re.match(r'5 Hz is slow for the dynamics .*fit-quality gate.*record the IMU at \d+ Hz or more$',
                    text)
    assert pl.imu_rate_problem(imu.t[::100], imu.angular_velocity[::100], 0.0) is None  # 0: not checked


@pytest.mark.parametrize('case', ['rest', 'flight'])
def test_an_frd_imu_read_as_flu_is_told_at_rest_and_in_flight(flight, case):
    if case == 'rest':
        f = np.tile([0.0, 0.0, pl.G], (500, 1)) + np.random.default_rng(1).normal(0, 0.05, (500, 3))
    else:
        f = flight.imu.linear_acceleration.copy()
    assert pl.imu_frame_problem(f) is None
    frd = f * [1.0, -1.0, -1.0]
    assert re.match(r'the specific force points down \(mean z -\d+\.\d+ m/s\^2.*FRD \(PX4\) read as FLU',
                    pl.imu_frame_problem(frd))
    assert 'other units' in pl.imu_frame_problem(f / pl.G)  # in g
    assert pl.imu_frame_problem(f[:5] * -1) is None  # too few samples to judge


# ------------------------------------------------------------------------------- through repair_record


def test_implausible_values_are_dropped_counted_and_named(flight):
    rec = copy(flight)
    rec.imu.linear_acceleration[600, 2] = 1e6  # a spike no MEMS accelerometer reads
    rec.imu.angular_velocity[900, 0] = -100.0  # 5700 deg/s
    rec.air_data.velocity[[10, 30, 50]] = 1e30
    out = repair_record(rec, options(), TOPICS, FRAMES)
    imu, air = found(out)[('/imu', 'implausible')], found(out)[('/air_data', 'implausible')]
    assert imu.count == 2 and imu.first_stamp == pytest.approx(rec.imu.t[600]) and '16 g' in imu.detail
    assert air.count == 3 and 'air_data.max_speed 1000 m/s' in air.detail
    assert out.record.imu.t.size == rec.imu.t.size - 2  # one missing sample each: no gap to bridge
    assert np.abs(out.record.air_data.velocity).max() < 100
    with_range = repair_record(copy(flight), options(accel_range=50.0), TOPICS)
    assert ('/imu', 'implausible') not in found(with_range)  # a configured range: saturation instead


def test_stamps_before_1970_or_after_2038_are_dropped_and_refused_when_all(flight):
    rec = copy(flight)
    rec.pose.t[5] = -3.0
    out = repair_record(rec, options(), TOPICS)
    (r,) = [r for r in out.repairs if r.kind == 'stamp_out_of_range']
    assert r.topic == '/pose' and r.count == 1 and '-3.0 s' in r.detail
    rec = copy(flight)
    rec.imu.t += 4.1e9 - rec.imu.t[0]  # year 2100
    with pytest.raises(InputError, match=r'^/imu: 2001 of 2001 samples \(100%\) are bad \(2001 stamp out of '
                                         r'range'):
        repair_record(rec, options(), TOPICS)


def test_a_position_10_km_off_is_an_outlier_and_only_where_positions_are_measured(flight):
    rec = copy(flight)
    rec.pose.position[77, 0] += 10_000.0
    r = found(repair_record(rec, options(), TOPICS))[('/pose', 'outlier')]
    assert r.count == 1 and r.first_stamp == pytest.approx(rec.pose.t[77])
    assert 'input.outlier_distance' in r.detail
    wake = dataclasses.replace(options(), pose=PoseOptions(attitude_sigma=(0.01, 0.01, 0.01)))
    assert ('/pose', 'outlier') not in found(repair_record(rec, wake, TOPICS))


def test_quaternions_normalized_and_empty_ones_dropped_where_the_attitude_is_used(flight):
    rec = copy(flight)
    rec.pose.orientation[::2] *= 1.3
    rec.pose.orientation[11] = 0.0
    rec.pose.orientation[13] *= 1e-300
    out = repair_record(rec, options(), TOPICS)
    assert found(out)[('/pose', 'bad_quaternion')].count == 2
    assert found(out)[('/pose', 'quaternion_normalized')].count == rec.pose.t.size // 2
    assert np.allclose(np.linalg.norm(out.record.pose.orientation, axis=1), 1.0)
    positions_only = dataclasses.replace(options(), pose=PoseOptions(position_sigma=(1.0, 1.0, 1.0)))
    assert {r.kind for r in repair_record(rec, positions_only, TOPICS).repairs} == set()  # not used: as given


def test_covariance_sigmas_are_raised_to_the_floor(flight):
    t = flight.pose.t
    cov = np.tile(np.eye(3) * 0.25, (t.size, 1, 1))
    cov[4] = np.eye(3) * 1e-300
    source = SourceSeries('gps', 'pose_covariance', '/gps', t.copy(),
                          {'position': flight.pose.position.copy(), 'position_covariance': cov})
    opts = dataclasses.replace(options(), sources=(SourceOptions('gps', 'pose_covariance', '/gps', (0.5,) * 3,
                                                                 (False,) * 3, sigma_from_covariance=True),))
    out = repair_record(dataclasses.replace(copy(flight), sources=(source,)), opts, TOPICS)
    r = found(out)[('/gps', 'sigma_floor')]
    assert r.count == 1 and r.first_stamp == pytest.approx(t[4])
    assert np.diagonal(out.record.sources[0].data['position_covariance'][4]) == pytest.approx([1e-12] * 3)


def test_a_frame_id_other_than_the_contract_is_a_warning(flight, caplog):
    out = repair_record(copy(flight, imu='base_link', pose='odom', air_data=''), options(), TOPICS, FRAMES)
    (r,) = out.repairs
    assert (r.topic, r.kind) == ('/pose', 'frame_id')
    assert "frame_id 'odom', not 'map' (frames.map)" in r.detail
    assert "/pose: frame_id: frame_id 'odom'" in caplog.text


def test_an_frd_imu_and_a_slow_imu_are_refused_naming_topic_and_frame(flight):
    rec = copy(flight, imu='imu_link')
    rec.imu.linear_acceleration[:, 1:] *= -1
    rec.imu.angular_velocity[:, 1:] *= -1
    with pytest.raises(InputError, match=r'^topic /imu \(frame_id imu_link\): the specific force points down '
                                         r'\(mean z -\d+\.\d+ m/s\^2.*FRD \(PX4\) read as FLU; convert it'):
        repair_record(rec, options(), TOPICS, FRAMES)
    slow = copy(flight)
    imu = slow.imu
    slow.imu = ImuSeries(imu.t[::20], imu.angular_velocity[::20], imu.linear_acceleration[::20])
    warned = [r for r in repair_record(slow, options(), TOPICS).repairs if r.kind == 'slow_imu']
    assert len(warned) == 1 and warned[0].topic == '/imu' and '5 Hz is slow' in warned[0].detail
    with pytest.raises(InputError, match=r'^topic /imu: 5 Hz is too slow for the dynamics .*record the IMU '
                                         r'at \d+ Hz or more'):
        repair_record(slow, options(max_rotation_step=0.01), TOPICS)
    assert repair_record(slow, options(max_rotation_step=0.0), TOPICS).record.imu.t.size == slow.imu.t.size


def test_every_shipped_scenario_passes_the_checks_untouched():
    for scenario, cfg in (('xv5_transition', 'xv5_transition'), ('wake_vortex', 'wake_vortex'),
                          ('gnss_ahrs', 'gnss_ahrs'), ('multi_source', 'multi_source'),
                          ('calibration', 'calibration'), ('platform', 'platform')):
        record = simulate.simulate(scenario, 0).record
        settings = config.load_settings(cfg)
        assert repair_record(record, settings.estimator).repairs == [], scenario


# --------------------------------------------------------------------------------------------- config


@pytest.mark.parametrize(('key', 'value'), [('pose.position_sigma', [1e-300, 0.6, 0.6]),
                                            ('air_data.sigma', [0.3, 1e-9, 0.3]),
                                            ('pose.attitude_sigma', [0.0, 0.0, 5e-7])])
def test_a_sigma_below_the_floor_is_a_config_error_naming_the_key(key, value):
    with pytest.raises(ConfigError, match=rf"'{re.escape(key)}' has a sigma of .*, below 1e-06: no "
                                          'instrument is that precise'):
        config.validate([('--set', {key: value})])


def test_the_plausibility_keys_reach_the_repair_options():
    values = config.validate([('f', {'air_data.max_speed': 400.0, 'input.outlier_distance': 0.0,
                                     'imu.max_rotation_step': 0.03})])
    repair = config.estimator_options(values).repair
    assert (repair.max_speed, repair.outlier_distance, repair.max_rotation_step) == (400.0, 0.0, 0.03)
    assert math.isclose(pl.DEFAULT_ACCEL_LIMIT, 156.9064)
    assert math.isclose(math.degrees(pl.DEFAULT_GYRO_LIMIT), 2000)

