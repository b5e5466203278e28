"""Multiple shooting against simulated truth: the 120-s GNSS + AHRS flight (split automatically into
20-s segments) follows the GNSS where one trajectory cannot, and manoeuvres flown apart share their
instrument biases in one joint estimate."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flight_state_estimator.core import estimate
from flight_state_estimator.params import load_settings
from flight_state_estimator.sim.flight import simulate

IMU_BIASES = [f'{kind}_bias_{a}' for kind in ('accel', 'gyro') for a in 'xyz']


@functools.lru_cache(maxsize=None)
def gnss_flight(seed: int = 0):
    return simulate('gnss_ahrs', seed)


@functools.lru_cache(maxsize=None)
def gnss_estimate(*sets: str):
    return estimate(gnss_flight().record, load_settings('gnss_ahrs', list(sets)).estimator)


def errors(est, truth):
    od = est.odometry()
    i = np.searchsorted(truth.t, od.t)
    assert np.allclose(truth.t[i], od.t)
    position = np.sqrt(np.mean((od.position - truth.position[i]) ** 2, axis=0))
    rot = Rotation.from_quat(od.orientation).inv() * Rotation.from_quat(truth.orientation[i])
    return position, np.degrees(np.sqrt(np.mean(rot.magnitude() ** 2)))


def test_segments_follow_the_gnss_where_one_trajectory_cannot():
    truth = gnss_flight().truth
    segmented = gnss_estimate()
    single = gnss_estimate('segments.length=1000')
    assert len(segmented.summary()['segments']) == 6 and single.summary()['segments'] == []
    pos_seg, att_seg = errors(segmented, truth)
    pos_one, att_one = errors(single, truth)
    sigma = np.array([1.5, 1.5, 2.5])  # the simulated GNSS noise, ENU
    assert (pos_seg < sigma).all() and att_seg < 0.2  # issue 5's bars: below the GNSS noise, 0.2 deg
    assert np.linalg.norm(pos_seg) < 0.5 * np.linalg.norm(pos_one) and att_seg < att_one
    values, se = segmented.parameter_values(), segmented.standard_errors()
    for name in IMU_BIASES + [f'pose_misalignment_{a}' for a in 'xyz']:
        assert abs(values[name] - truth.parameters[name]) < 3.0 * se[name], name


def test_odometry_covariance_covers_the_state_errors():
    truth = gnss_flight().truth
    od = gnss_estimate().odometry()
    i = np.searchsorted(truth.t, od.t)
    err = od.position - truth.position[i]
    sd = np.sqrt(np.diagonal(od.pose_covariance[:, :3, :3], axis1=1, axis2=2))
    # Normalised errors over the whole flight: about unit rms (strongly correlated samples, so loose).
    z = np.sqrt(np.mean((err / sd) ** 2, axis=0))
    assert ((z > 0.3) & (z < 2.0)).all(), z


@pytest.mark.parametrize('windows', [[(0.0, 50.0), (70.0, 120.0)]])
def test_manoeuvres_estimated_jointly_have_smaller_bias_errors_than_each_alone(windows):
    truth = gnss_flight().truth
    flat = ','.join(f'{a},{b}' for a, b in windows)
    joint = gnss_estimate(f'segments.windows=[{flat}]')
    assert [r['t'] for r in joint.summary()['segments']] == pytest.approx(
        [truth.t[0] + a for a, _ in windows], abs=0.01)
    alone = [gnss_estimate(f'segments.windows=[{a},{b}]') for a, b in windows]
    values, se = joint.parameter_values(), joint.standard_errors()
    for name in IMU_BIASES:
        assert all(se[name] < one.standard_errors()[name] for one in alone), name
        assert abs(values[name] - truth.parameters[name]) < 3.0 * se[name], name


def test_segments_bridge_a_gnss_dropout():
    """30 s without GNSS (three 10-s segments with attitude only): the defects carry the position."""
    flight = gnss_flight()
    record = flight.record
    t = record.pose.t - record.imu.t[0]
    keep = (t < 40.0) | (t > 70.0)
    pose = dataclasses.replace(record.pose, t=record.pose.t[keep], position=record.pose.position[keep],
                               orientation=record.pose.orientation[keep])
    est = estimate(dataclasses.replace(record, pose=pose),
                   load_settings('gnss_ahrs', ['segments.length=10']).estimator)
    assert est.converged
    od, truth = est.odometry(), flight.truth
    i = np.searchsorted(truth.t, od.t)
    t = od.t - od.t[0]
    gap = (t > 40.0) & (t < 70.0)
    err = od.position - truth.position[i]
    sd = np.sqrt(np.diagonal(od.pose_covariance[:, :3, :3], axis1=1, axis2=2))
    assert sd[gap].mean() > 1.5 * sd[~gap].mean()  # the error bars grow without the GNSS ...
    z = np.sqrt(np.mean((err[gap] / sd[gap]) ** 2, axis=0))
    assert (z < 2.0).all(), z  # ... and still cover the errors inside the dropout
    position, attitude = errors(est, truth)
    assert (position < np.array([1.5, 1.5, 2.5])).all() and attitude < 0.2


def test_an_imu_dropout_starts_a_new_segment_with_the_segment_gap_policy():
    """5 s without IMU samples: too long to bridge; gap_policy segment estimates both sides, the
    biases shared, with no interpolated state inside the dropout."""
    from flight_state_estimator.core.repair import repair_record
    from flight_state_estimator.errors import InputError

    flight = gnss_flight()
    record = flight.record
    t = record.imu.t - record.imu.t[0]
    keep = (t < 50.0) | (t > 55.0)
    imu = dataclasses.replace(record.imu, t=record.imu.t[keep],
                              angular_velocity=record.imu.angular_velocity[keep],
                              linear_acceleration=record.imu.linear_acceleration[keep])
    gapped = dataclasses.replace(record, imu=imu)
    with pytest.raises(InputError, match='imu.max_bridge'):
        repair_record(gapped, load_settings('gnss_ahrs').estimator)
    repaired = repair_record(gapped, load_settings('gnss_ahrs', ['imu.gap_policy=segment']).estimator)
    assert [r.kind for r in repaired.repairs] == ['gap_segmented']
    est = estimate(repaired.record, repaired.options)
    assert est.converged
    od = est.odometry()
    t_od = od.t - record.imu.t[0]
    assert not ((t_od > 50.0) & (t_od < 55.0)).any()
    position, attitude = errors(est, flight.truth)
    assert (position < np.array([1.5, 1.5, 2.5])).all() and attitude < 0.2
    values, se = est.parameter_values(), est.standard_errors()
    for name in IMU_BIASES:
        assert abs(values[name] - flight.truth.parameters[name]) < 3.0 * se[name], name
