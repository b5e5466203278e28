"""`fse estimate` on bad bags: each a one-line error naming what is wrong and where, its exit code, and
no output bag left behind."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from flight_state_estimator import bagio, simulate
from flight_state_estimator.bagio import TopicNames
from flight_state_estimator.core.records import FlightRecord, ImuSeries, PoseSeries


@pytest.fixture(scope='module')
def flight():
    return simulate.simulate('xv5_transition', 0, duration=20.0)


def with_imu(record: FlightRecord, **changes) -> FlightRecord:
    return dataclasses.replace(record, imu=dataclasses.replace(record.imu, **changes))


def nan_rate(record):
    w = record.imu.angular_velocity.copy()
    w[123, 2] = np.nan
    return with_imu(record, angular_velocity=w)


def duplicate_stamp(record):
    t = record.imu.t.copy()
    t[200] = t[199]
    return with_imu(record, t=t)


def nan_pose(record):
    p = record.pose.position.copy()
    p[7, 0] = np.inf
    return dataclasses.replace(record, pose=PoseSeries(record.pose.t, p, record.pose.orientation))


def no_pose(record):
    return dataclasses.replace(record, pose=None)


CASES = {
    'missing topic lists the topics present': (no_pose, {}, 3, r"/pose.*not in .*(/imu|topics present)"),
    'NaN sample named by topic and field': (nan_rate, {}, 3, r'/imu: angular_velocity.z is nan at stamp \d+'),
    'Inf in the pose named': (nan_pose, {}, 3, r'/pose: pose.position.x is inf at stamp \d+'),
    'duplicate stamps named': (duplicate_stamp, {}, 3, r'/imu.*duplicate'),
}


@pytest.mark.parametrize('case', CASES)
def test_bad_bag_is_one_line_with_its_exit_code(case, flight, run_fse, tmp_path):
    make, topics, code, pattern = CASES[case]
    bag = tmp_path / 'in'
    bagio.write_input_bag(bag, make(flight.record), topics=TopicNames(**topics), validate=False)
    out = tmp_path / 'out'
    proc = run_fse(['estimate', bag, '-o', out, '-c', 'xv5_transition'])
    assert proc.returncode == code, proc.stderr
    assert proc.stderr.count('\n') == 1 and proc.stderr.startswith('fse: error: '), proc.stderr
    assert re.search(pattern, proc.stderr, re.IGNORECASE), proc.stderr
    assert not out.exists()
    assert 'Traceback' not in proc.stderr


def test_wrong_message_type_is_named(flight, run_fse, tmp_path):
    bag = tmp_path / 'in'
    # The air data written on the pose topic: a Vector3Stamped where a PoseStamped is expected.
    rec = dataclasses.replace(flight.record, pose=None)
    bagio.write_input_bag(bag, rec, topics=TopicNames(air_data='/pose'))
    proc = run_fse(['estimate', bag, '-o', tmp_path / 'out', '-c', 'xv5_transition'])
    assert proc.returncode == 3, proc.stderr
    assert 'Vector3Stamped' in proc.stderr and 'PoseStamped' in proc.stderr
    assert proc.stderr.count('\n') == 1


def test_empty_bag_says_so(run_fse, tmp_path):
    bag = tmp_path / 'in'
    rec = FlightRecord(imu=ImuSeries(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))))
    bagio.write_input_bag(bag, rec, validate=False)
    proc = run_fse(['estimate', bag, '-o', tmp_path / 'out', '-c', 'xv5_transition'])
    assert proc.returncode in (3, 4), proc.stderr
    assert proc.stderr.count('\n') == 1 and ('0 messages' in proc.stderr or 'no messages' in proc.stderr
                                             or 'empty' in proc.stderr), proc.stderr


def test_unreadable_file_is_named(run_fse, tmp_path):
    bag = tmp_path / 'broken.mcap'
    bag.write_bytes(b'\x89MCAP0\r\n' + b'\x00' * 64)
    proc = run_fse(['estimate', bag, '-o', tmp_path / 'out', '-c', 'xv5_transition'])
    assert proc.returncode == 4, proc.stderr
    assert str(bag) in proc.stderr and proc.stderr.count('\n') == 1


def test_unsorted_stamps_are_named(flight, run_fse, tmp_path):
    # Header stamps out of order against the record order: sort the record times but not the stamps
    # by writing the IMU with one stamp moved back.
    t = flight.record.imu.t.copy()
    t[300] = t[290]
    bag = tmp_path / 'in'
    bagio.write_input_bag(bag, with_imu(flight.record, t=t), validate=False)
    proc = run_fse(['estimate', bag, '-o', tmp_path / 'out', '-c', 'xv5_transition'])
    assert proc.returncode == 3, proc.stderr
    assert '/imu' in proc.stderr and ('backwards' in proc.stderr or 'duplicate' in proc.stderr), proc.stderr
