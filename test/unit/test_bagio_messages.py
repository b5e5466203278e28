"""Unit tests of bagio.messages: time conversion, the input checks, message <-> array codecs."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from flight_state_estimator.bagio import messages as m
from flight_state_estimator.bagio.cdr import (
    cdr_header_stamps_ns,
    imu_sample_from_cdr,
    pose_sample_from_cdr,
    vector3_sample_from_cdr,
)
from flight_state_estimator.bagio.checks import check_series
from flight_state_estimator.bagio.decoding import (
    decode_imu,
    decode_odometry,
    decode_parameters,
    decode_pose,
    decode_vector3,
    imu_series,
    odometry_series,
    pose_series,
)
from flight_state_estimator.bagio.encoding import (
    encode_imu,
    encode_odometry,
    encode_parameters,
    encode_pose,
    encode_tf,
    encode_vector3,
)
from flight_state_estimator.bagio.stamps import format_stamp, header_stamp_ns, ns_to_seconds, seconds_to_ns
from flight_state_estimator.core.records import ImuSeries, OdometrySeries, ParameterRow, PoseSeries
from flight_state_estimator.errors import InputError
from flight_state_estimator.params.names import FrameNames, TopicNames

NS = 1_000_000_000


def _deserialize(payloads, msgtype):
    return [m.TYPESTORE.deserialize_cdr(raw, msgtype) for _, raw in payloads]


# ---------------------------------------------------------------------------------------------- time


def test_topic_and_frame_defaults_match_the_contract():
    t = TopicNames()
    assert (t.imu, t.pose, t.air_data) == ('/imu', '/pose', '/air_data')
    assert (t.odometry, t.wind, t.parameters, t.tf) == (
        '/fse/odometry',
        '/fse/wind',
        '/fse/parameters',
        '/tf',
    )
    assert (t.bias_accel, t.bias_gyro, t.bias_attitude) == (
        '/fse/bias/accel',
        '/fse/bias/gyro',
        '/fse/bias/attitude',
    )
    assert (FrameNames().map, FrameNames().base_link) == ('map', 'base_link')
    with pytest.raises(AttributeError):
        t.imu = '/x'  # frozen


def test_seconds_to_ns_is_the_nearest_integer_ns_even_for_epoch_stamps():
    rng = np.random.default_rng(0)
    t = np.concatenate(
        [rng.uniform(0, 100, 50), rng.uniform(1.6e9, 1.8e9, 50), [0.0, 0.5e-9, 1.5e-9, 2.0**31 - 1]]
    )
    ns = seconds_to_ns(t)
    assert ns.dtype == np.int64
    for value, got in zip(t, ns, strict=True):
        exact = Fraction(float(value)) * NS
        assert abs(exact - got) <= Fraction(1, 2) + Fraction(1, 10**6), value
    naive = np.array([round(x * 1e9) for x in t[50:100]])  # what round(t * 1e9) gives at epoch stamps
    worst = max(abs(Fraction(float(x)) * NS - int(k)) for x, k in zip(t[50:100], naive, strict=True))
    assert worst > 1  # ... off by more than a ns, which is why seconds_to_ns splits off the seconds


def test_seconds_to_ns_equals_round_t_1e9_for_small_stamps_and_carries_into_seconds():
    t = np.arange(1000) * 0.001 + 0.0005
    assert seconds_to_ns(t).tolist() == [round(x * 1e9) for x in t]
    assert int(seconds_to_ns(np.nextafter(3.0, 0.0))) == 3 * NS  # 2.9999999999999996 s -> 3 s exactly


@pytest.mark.parametrize(
    ('value', 'match'),
    [
        (np.nan, r'stamp\[0\] is nan: stamps must be finite'),
        (np.inf, r'stamp\[0\] is inf'),
        (-0.5, r'stamp\[0\] = -0.5 s is outside 0 \.\. 2147483647 s'),
        (2.0**31, r'outside 0 \.\. 2147483647 s'),
    ],
)
def test_seconds_to_ns_refuses_unrepresentable_stamps(value, match):
    with pytest.raises(InputError, match=match):
        seconds_to_ns(np.array([value]), name='stamp')


def test_ns_to_seconds_round_trips_through_seconds_to_ns():
    rng = np.random.default_rng(1)
    ns = rng.integers(0, 10**6 * NS, 10_000)
    assert np.array_equal(seconds_to_ns(ns_to_seconds(ns)), ns)
    assert ns_to_seconds(1_500_000_000) == 1.5


def test_format_stamp_is_exact():
    assert format_stamp(12 * NS + 1) == '12.000000001 s'
    assert format_stamp(1_700_000_000 * NS + 123) == '1700000000.000000123 s'


# -------------------------------------------------------------------------------------------- checks


def _stamps(n):
    return np.arange(n, dtype=np.int64) * 10_000_000 + 5 * NS


def test_check_series_accepts_good_data():
    check_series('/imu', _stamps(5), {'angular_velocity': np.zeros((5, 3))})
    check_series('/imu', _stamps(0), {'angular_velocity': np.zeros((0, 3))})


def test_check_series_names_topic_field_component_stamp_and_index_of_a_nan():
    values = np.zeros((5, 3))
    values[3, 2] = np.nan
    with pytest.raises(
        InputError,
        match=r'^bag\.mcap: topic /imu: linear_acceleration\.z is nan at stamp '
        r'5\.030000000 s \(index 3\); every used field must be finite',
    ):
        check_series(
            '/imu',
            _stamps(5),
            {'angular_velocity': np.zeros((5, 3)), 'linear_acceleration': values},
            source='bag.mcap',
        )


def test_check_series_flags_inf_and_quaternion_and_matrix_components():
    q = np.tile([0.0, 0.0, 0.0, 1.0], (4, 1))
    q[1, 3] = np.inf
    with pytest.raises(
        InputError, match=r'topic /pose: pose\.orientation\.w is inf at stamp 5\.010000000 s \(index 1\)'
    ):
        check_series('/pose', _stamps(4), {'pose.orientation': q})
    cov = np.zeros((2, 6, 6))
    cov[1, 4, 5] = np.nan
    with pytest.raises(InputError, match=r'pose\.covariance\[4\]\[5\] is nan .*\(index 1\)'):
        check_series('/odom', _stamps(2), {'pose.covariance': cov})


def test_check_series_refuses_stamps_going_back():
    stamps = _stamps(6)
    stamps[4] = stamps[2] - 1
    with pytest.raises(
        InputError,
        match=r'topic /imu: header stamp 5\.019999999 s at index 4 goes back from '
        r'5\.030000000 s; stamps must increase',
    ):
        check_series('/imu', stamps, {})


def test_check_series_refuses_duplicate_stamps():
    stamps = _stamps(6)
    stamps[5] = stamps[4]
    with pytest.raises(
        InputError,
        match=r'topic /air_data: duplicate header stamp 5\.040000000 s at index 5 '
        r'\(same as index 4\)',
    ):
        check_series('/air_data', stamps, {})


# -------------------------------------------------------------------------------------------- codecs


def _imu(n=20, orientation=True):
    rng = np.random.default_rng(2)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return ImuSeries(
        t=np.arange(n) * 0.01 + 1.0,
        angular_velocity=rng.normal(size=(n, 3)),
        linear_acceleration=rng.normal(size=(n, 3)) + [0, 0, 9.81],
        orientation=q if orientation else None,
    )


@pytest.mark.parametrize('orientation', [True, False])
def test_imu_encode_decode_round_trip(orientation):
    imu = _imu(orientation=orientation)
    payloads = list(encode_imu(imu, 'base_link'))
    msgs = _deserialize(payloads, m.IMU)
    assert [ns for ns, _ in payloads] == seconds_to_ns(imu.t).tolist()
    assert msgs[0].header.frame_id == 'base_link'
    if not orientation:  # REP-145: no orientation estimate
        assert msgs[0].orientation_covariance[0] == -1.0
    back = imu_series(decode_imu(msgs))
    np.testing.assert_array_equal(back.angular_velocity, imu.angular_velocity)
    np.testing.assert_array_equal(back.linear_acceleration, imu.linear_acceleration)
    assert np.array_equal(seconds_to_ns(back.t), seconds_to_ns(imu.t))
    if orientation:
        np.testing.assert_array_equal(back.orientation, imu.orientation)
    else:
        assert back.orientation is None


def test_imu_orientation_dropped_when_some_messages_have_none_or_all_are_zero():
    msgs = _deserialize(list(encode_imu(_imu(), 'base_link')), m.IMU)
    msgs[3].orientation_covariance = np.array([-1.0] + [0.0] * 8)
    assert 'orientation' not in decode_imu(msgs).fields
    zero = _imu()
    zero.orientation = np.zeros_like(zero.orientation)
    assert (
        'orientation' not in decode_imu(_deserialize(list(encode_imu(zero, 'base_link')), m.IMU)).fields
    )


def test_pose_and_vector3_round_trip():
    pose = PoseSeries(
        t=np.array([0.5, 1.5]),
        position=np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]),
        orientation=np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 0.0]]),
    )
    msgs = _deserialize(list(encode_pose(pose, 'map')), m.POSE_STAMPED)
    assert msgs[1].header.frame_id == 'map'
    back = pose_series(decode_pose(msgs))
    np.testing.assert_array_equal(back.position, pose.position)
    np.testing.assert_array_equal(back.orientation, pose.orientation)
    np.testing.assert_array_equal(back.t, pose.t)
    vec = _deserialize(
        list(encode_vector3(np.array([2.0]), np.array([[7.0, 8.0, 9.0]]), 'base_link')), m.VECTOR3_STAMPED
    )
    assert vec[0].header.frame_id == 'base_link'
    d = decode_vector3(vec)
    assert d.stamps_ns.tolist() == [2 * NS]
    np.testing.assert_array_equal(d.fields['vector'], [[7.0, 8.0, 9.0]])


def test_odometry_and_tf_encode_decode():
    n = 3
    rng = np.random.default_rng(3)
    cov = rng.normal(size=(n, 6, 6))
    odom = OdometrySeries(
        t=np.arange(n) + 0.25,
        position=rng.normal(size=(n, 3)),
        orientation=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        velocity=rng.normal(size=(n, 3)),
        angular_velocity=rng.normal(size=(n, 3)),
        pose_covariance=cov,
        twist_covariance=-cov,
    )
    msgs = _deserialize(list(encode_odometry(odom, FrameNames())), m.ODOMETRY)
    assert (msgs[0].header.frame_id, msgs[0].child_frame_id) == ('map', 'base_link')
    np.testing.assert_array_equal(msgs[1].pose.covariance, cov[1].reshape(36))  # row-major
    back = odometry_series(decode_odometry(msgs))
    for name in (
        't',
        'position',
        'orientation',
        'velocity',
        'angular_velocity',
        'pose_covariance',
        'twist_covariance',
    ):
        np.testing.assert_array_equal(getattr(back, name), getattr(odom, name), err_msg=name)
    tf = _deserialize(list(encode_tf(odom, FrameNames('world', 'body'))), m.TF_MESSAGE)
    (transform,) = tf[2].transforms
    assert (transform.header.frame_id, transform.child_frame_id) == ('world', 'body')
    assert transform.transform.translation.x == odom.position[2, 0]
    assert header_stamp_ns(transform.header) == seconds_to_ns(odom.t[2])


def test_parameters_keys_levels_and_round_trip():
    rows = [
        ParameterRow('accel_bias_x', 0.1, 0.01, 'm/s^2', std_error_coloured=0.012),
        ParameterRow('yaw0', -1.0 / 3.0, 0.0, 'rad', free=False, std_error_cramer_rao=0.0, true_value=-0.33),
    ]
    summary = {'converged': True, 'message': 'ok', 'iterations': np.int64(7), 'rms': {'x': np.float64(0.5)}}
    ((ns, raw),) = encode_parameters(40.0, rows, summary)
    msg = m.TYPESTORE.deserialize_cdr(raw, m.DIAGNOSTIC_ARRAY)
    assert ns == 40 * NS and header_stamp_ns(msg.header) == ns
    status = msg.status[0]
    assert (status.name, status.level, status.message) == ('fse/parameters', 0, 'ok')
    keys = {kv.key: kv.value for kv in status.values}
    assert keys['accel_bias_x'] == '0.1' and keys['accel_bias_x.std_error'] == '0.01'
    assert keys['accel_bias_x.unit'] == 'm/s^2' and keys['accel_bias_x.free'] == 'true'
    assert keys['yaw0.free'] == 'false' and 'accel_bias_x.true_value' not in keys
    assert keys['accel_bias_x.std_error_coloured'] == '0.012'
    back_rows, back_summary = decode_parameters(msg)
    assert back_rows == rows
    assert back_summary == {'converged': True, 'message': 'ok', 'iterations': 7, 'rms': {'x': 0.5}}
    ((_, raw),) = encode_parameters(40.0, rows, {'converged': False, 'message': 'max iterations'})
    status = m.TYPESTORE.deserialize_cdr(raw, m.DIAGNOSTIC_ARRAY).status[0]
    assert (status.level, status.message) == (1, 'max iterations')  # WARN


def test_parameters_refuse_a_nan_in_the_summary():
    with pytest.raises(InputError, match=r"outputs\.summary\['cost'\] holds a non-finite number"):
        list(encode_parameters(1.0, [], {'cost': float('nan')}))


@pytest.mark.parametrize('little_endian', [True, False])
def test_cdr_header_stamps_match_deserialized_stamps(little_endian):
    imu = _imu(orientation=False)
    imu.t = imu.t + 1.7e9
    payloads = [
        m.TYPESTORE.serialize_cdr(msg, m.IMU, little_endian=little_endian)
        for msg in _deserialize(list(encode_imu(imu, 'base_link')), m.IMU)
    ]
    expected = [header_stamp_ns(m.TYPESTORE.deserialize_cdr(p, m.IMU).header) for p in payloads]
    assert cdr_header_stamps_ns(payloads).tolist() == expected == seconds_to_ns(imu.t).tolist()


# ------------------------------------------------------------------- live samples straight from CDR


def _reserialized(payloads, msgtype, little_endian):
    """(stamp ns, message, CDR in the given byte order) of encoded payloads."""
    for ns, raw in payloads:
        msg = m.TYPESTORE.deserialize_cdr(raw, msgtype)
        yield ns, msg, m.TYPESTORE.serialize_cdr(msg, msgtype, little_endian=little_endian)


@pytest.mark.parametrize('little_endian', [True, False])
@pytest.mark.parametrize('frame_id', ['', 'a', 'imu_link', 'base_link', 'abcdefghijk'])  # every padding
def test_live_samples_from_cdr_match_the_deserialized_messages(frame_id, little_endian):
    imu = _imu(n=3)
    imu.t = imu.t + 1.7e9
    pose = PoseSeries(t=imu.t, position=imu.angular_velocity * 100, orientation=imu.orientation)
    for ns, msg, raw in _reserialized(encode_imu(imu, frame_id), m.IMU, little_endian):
        w, a = msg.angular_velocity, msg.linear_acceleration
        assert imu_sample_from_cdr(raw) == (ns, (w.x, w.y, w.z, a.x, a.y, a.z))
    for ns, msg, raw in _reserialized(encode_pose(pose, frame_id), m.POSE_STAMPED, little_endian):
        p, q = msg.pose.position, msg.pose.orientation
        assert pose_sample_from_cdr(raw) == (ns, (p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    vectors = encode_vector3(np.array([1.7e9 + 0.5]), np.array([[1.5, -2.0, 3.25]]), frame_id)
    ((ns, _, raw),) = _reserialized(vectors, m.VECTOR3_STAMPED, little_endian)
    assert vector3_sample_from_cdr(raw) == (ns, (1.5, -2.0, 3.25))


def test_live_sample_of_a_truncated_payload_raises_struct_error():
    import struct

    ((_, raw),) = encode_vector3(np.array([1.0]), np.array([[1.0, 2.0, 3.0]]), 'map')
    with pytest.raises(struct.error):
        vector3_sample_from_cdr(bytes(raw)[:-8])
