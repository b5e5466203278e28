"""The real-data benchmark's instrument (benchmarks/real_holdout.py, holdout_logs.py, gtsam_smoother.py) on
small arrays: the frames of its stopgap reader, the hold-out windows, the bridges and the scores. The
benchmark itself (gtsam, the logs) runs as a script, not here."""

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'benchmarks'))

import gtsam_smoother  # noqa: E402
import holdout_logs  # noqa: E402
import real_holdout  # noqa: E402

from flight_state_estimator.core.frames import ENU_FROM_NED, FLU_FROM_FRD  # noqa: E402
from flight_state_estimator.core.records import FlightRecord, ImuSeries  # noqa: E402


def test_px4_quaternion_becomes_flu_to_enu_and_back():
    # level, nose north: FRD -> NED is the identity; in ROS the body x points north = ENU y (yaw 90 deg)
    q = holdout_logs.enu_quaternion_from_ned_frd(np.array([[1.0, 0.0, 0.0, 0.0]]))
    assert Rotation.from_quat(q[0]).as_euler('ZYX', degrees=True) == pytest.approx([90.0, 0.0, 0.0], abs=1e-9)
    R_ned_frd = Rotation.from_euler('ZYX', [0.7, -0.2, 0.3]).as_matrix()  # any attitude
    wxyz = Rotation.from_matrix(R_ned_frd).as_quat()[[3, 0, 1, 2]]
    R_enu_flu = Rotation.from_quat(holdout_logs.enu_quaternion_from_ned_frd(wxyz[None])[0]).as_matrix()
    assert ENU_FROM_NED.T @ R_enu_flu @ FLU_FROM_FRD == pytest.approx(R_ned_frd, abs=1e-12)


def test_the_husky_mount_is_a_rotation_that_puts_gravity_on_body_z():
    R = holdout_logs.HUSKY_BODY_FROM_IMU
    assert R @ R.T == pytest.approx(np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    assert R @ np.array([0.0, 9.8, 0.0]) == pytest.approx([0.0, 0.0, 9.8])  # imu_link reads gravity on +y


def _flight(t_gnss, enu, windows, velocity=None):
    imu_t = np.arange(0.0, t_gnss[-1] + 0.01, 0.01)
    imu = ImuSeries(imu_t, np.zeros((imu_t.size, 3)), np.tile([0.0, 0.0, 9.8], (imu_t.size, 1)))
    zero = np.zeros(t_gnss.size)
    gnss = holdout_logs.navsatfix_series(t_gnss, zero, zero, zero, np.ones((t_gnss.size, 3)))
    return real_holdout.Flight('f', 'f', FlightRecord(imu=imu, sources=(gnss,)), windows, t_gnss, enu,
                               np.ones((t_gnss.size, 3)), velocity, {}, None)


def test_withheld_fixes_are_the_ones_inside_the_windows_and_nothing_else_is_removed():
    t = np.arange(0.0, 30.0, 0.2)
    flight = _flight(t, np.zeros((t.size, 3)), ((5.0, 10.0), (20.0, 22.0)))
    held = flight.withheld
    assert held.sum() == 25 + 10 and not held[t < 5.0 - 1e-9].any() and held[(t > 5.1) & (t < 9.9)].all()
    record = real_holdout.withheld_record(flight)
    kept = record.source_named('gnss')
    assert kept.t == pytest.approx(t[~held]) and kept.data['latitude'].size == (~held).sum()
    assert record.imu is flight.record.imu


def test_bridges_are_exact_on_the_tracks_they_can_represent():
    t = np.arange(0.0, 40.0, 0.2)
    cubic = np.column_stack([0.01 * t**3 - 0.3 * t**2 + t, 2.0 * t, 0.5 * t**2])
    velocity = np.column_stack([0.03 * t**2 - 0.6 * t + 1.0, np.full(t.size, 2.0), t])
    flight = _flight(t, cubic, ((10.0, 18.0), (25.0, 31.0)), velocity)
    hermite, linear = real_holdout.run_bridges(flight)
    held = flight.withheld
    assert hermite.position == pytest.approx(cubic[held], abs=1e-9)  # a cubic with its true velocity
    assert linear.position[:, 1] == pytest.approx(cubic[held, 1], abs=1e-9)  # the linear component
    # without the receiver's velocity: the slope of the fixes over 1 s beside the window
    straight = np.column_stack([3.0 * t, -t, np.zeros(t.size)])
    flight = _flight(t, straight, ((10.0, 18.0),))
    hermite, _ = real_holdout.run_bridges(flight)
    assert hermite.position == pytest.approx(straight[flight.withheld], abs=1e-9)


def test_scores_are_rms_and_max_and_the_coverage_counts_the_receiver_noise():
    t = np.arange(0.0, 10.0, 0.5)
    flight = _flight(t, np.zeros((t.size, 3)), ((2.0, 8.0),))
    n = int(flight.withheld.sum())
    error = np.tile([3.0, 4.0, -2.0], (n, 1))
    covariance = np.tile(np.diag([3.0, 3.0, 3.0]), (n, 1, 1))  # + the receiver's 1 m^2: sigma 2 m
    row = real_holdout.score(flight, real_holdout.Prediction('m', error, covariance, 0.0))
    assert (row['h_rms'], row['h_max'], row['v_rms'], row['v_max']) == pytest.approx((5.0, 5.0, 2.0, 2.0))
    # scores are rounded to 1e-3 for the tables
    assert row['coverage_h'] == pytest.approx(np.sqrt((1.5**2 + 2.0**2) / 2), abs=1e-3)
    assert row['coverage_v'] == pytest.approx(1.0, abs=1e-3)
    flight.truth = (t, np.zeros((t.size, 3)))
    row = real_holdout.score(flight, real_holdout.Prediction('m', error, covariance, 0.0))
    assert row['truth']['coverage_v'] == pytest.approx(2.0 / np.sqrt(3.0), abs=1e-3)  # the state covariance


def test_the_frd_sabotage_flips_y_and_z_of_both_triads_and_the_delay_sabotage_only_the_gnss_stamps():
    t = np.arange(0.0, 10.0, 0.5)
    flight = _flight(t, np.zeros((t.size, 3)), ((2.0, 8.0),))
    rates = np.tile([0.1, 0.2, 0.3], (flight.record.imu.t.size, 1))
    imu = dataclasses.replace(flight.record.imu, angular_velocity=rates)
    flight.record = dataclasses.replace(flight.record, imu=imu)
    flipped = real_holdout._frd_as_flu(flight).imu
    assert flipped.angular_velocity[0] == pytest.approx([0.1, -0.2, -0.3])
    assert flipped.linear_acceleration[0] == pytest.approx([0.0, 0.0, -9.8])
    late = real_holdout._gnss_late(flight)
    assert late.source_named('gnss').t == pytest.approx(t + 0.3) and late.imu is flight.record.imu


def test_keyframes_hold_every_fix_and_query_and_are_never_further_apart_than_asked():
    imu_t = np.arange(0.0, 20.0, 0.005)
    fixes = np.arange(0.1, 19.9, 0.2)
    queries = np.array([5.05, 12.333])
    keyframes = gtsam_smoother.keyframe_times(imu_t, fixes, queries, 0.15)
    assert np.all(np.diff(keyframes) <= 0.15 + 1e-9) and np.all(np.diff(keyframes) > 0)
    assert np.isin(np.round(np.r_[fixes, queries], 9), np.round(keyframes, 9)).all()
    assert keyframes[0] == pytest.approx(fixes[0]) and keyframes[-1] == pytest.approx(fixes[-1])


def test_the_levelled_start_puts_the_measured_specific_force_on_the_vertical():
    f = Rotation.from_euler('xyz', [0.1, -0.15, 0.0]).inv().apply([0.0, 0.0, 9.8])
    R = gtsam_smoother._levelled(f, 0.4)
    assert R @ f == pytest.approx([0.0, 0.0, 9.8], abs=1e-9)
    assert np.arctan2(R[1, 0], R[0, 0]) == pytest.approx(0.4, abs=0.02)  # the heading asked for


def test_following_the_gate_adds_each_fix_until_converged_or_none_is_left(monkeypatch):
    fixes = [{'sources.gnss.estimate_delay': True}, {'solver.noise': 'estimated'}, {}]
    calls = []

    def run_ours(flight, method, extra):
        calls.append(dict(extra))
        k = len(calls) - 1
        status = 'poor_fit' if fixes[k] else 'converged'
        return real_holdout.Prediction(method, np.zeros((1, 3)), None, 2.0, status,
                                       {'gate': {'fix': fixes[k]}})

    monkeypatch.setattr(real_holdout, 'run_ours', run_ours)
    prediction = real_holdout.run_following(None)
    assert calls == [{}, fixes[0], {**fixes[0], **fixes[1]}]
    assert prediction.status == 'converged' and prediction.fit['followed'] == fixes[:2]
    assert prediction.seconds == 6.0
    fixes[:] = [{'solver.max_iterations': 30 * 2 ** k} for k in range(10)]  # a fix every time: at most 4
    calls.clear()
    prediction = real_holdout.run_following(None)
    assert len(calls) == real_holdout.FOLLOW_ROUNDS + 1 and len(prediction.fit['followed']) == 4
