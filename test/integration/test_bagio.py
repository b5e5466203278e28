"""Integration tests of bagio: real bags written to tmp_path and read back (rosbags and the MCAP reader)."""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from flight_state_estimator.bagio import (
    bulk,
    describe_bag,
    encoding,
    format_bag_info,
    read_flight,
    read_output,
    write_input_bag,
    write_output,
)
from flight_state_estimator.bagio import messages as m
from flight_state_estimator.bagio.cdr import vector3_sample_from_cdr
from flight_state_estimator.bagio.decoding import decode_imu, imu_series
from flight_state_estimator.bagio.encoding import encode_imu
from flight_state_estimator.bagio.stamps import seconds_to_ns
from flight_state_estimator.config_suggestion import suggest_config
from flight_state_estimator.core.records import (
    AirDataSeries,
    BiasEstimate,
    FlightRecord,
    ImuSeries,
    OdometrySeries,
    OutputSeries,
    ParameterRow,
    PoseSeries,
    WindSeries,
)
from flight_state_estimator.errors import BagError, InputError
from flight_state_estimator.params.names import TopicNames

with warnings.catch_warnings():  # its module docstring is issued as a (misplaced) DeprecationWarning
    warnings.simplefilter('ignore', DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

NS = 1_000_000_000


def _yaw_quaternions(yaw, roll=0.0):
    """(N, 4) xyzw of Z-Y-X (yaw, 0, roll)."""
    yaw = np.asarray(yaw, dtype=float)
    cy, sy, cr, sr = np.cos(yaw / 2), np.sin(yaw / 2), np.cos(roll / 2), np.sin(roll / 2)
    return np.stack([sr * cy, sr * sy, cr * sy, cr * cy], axis=1)


def make_record(n=400, *, t0=3.0, positions=True, yaw_rate=0.1, imu_orientation=False, air=True):
    """A small flight: 100 Hz IMU, 10 Hz pose, 20 Hz air data; values random but reproducible."""
    rng = np.random.default_rng(7)
    t = t0 + np.arange(n) * 0.01
    imu = ImuSeries(
        t=t,
        angular_velocity=rng.normal(0, 0.1, (n, 3)),
        linear_acceleration=rng.normal(0, 0.5, (n, 3)) + [0.0, 0.0, 9.81],
        orientation=_yaw_quaternions(rng.uniform(-3, 3, n), 0.1) if imu_orientation else None,
    )
    tp = t[::10]
    position = rng.normal(0, 20, (len(tp), 3)) if positions else np.zeros((len(tp), 3))
    pose = PoseSeries(t=tp, position=position, orientation=_yaw_quaternions(yaw_rate * (tp - t0), 0.05))
    ta = t[::5] + 0.001
    air_data = AirDataSeries(t=ta, velocity=rng.normal([50.0, 0.0, 2.0], 1.0, (len(ta), 3))) if air else None
    return FlightRecord(imu=imu, pose=pose, air_data=air_data)


def make_outputs(n=50, *, wind=True):
    rng = np.random.default_rng(11)
    t = 100.0 + np.arange(n) * 0.02
    a = rng.normal(size=(n, 6, 6))
    cov = a @ a.transpose(0, 2, 1)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    odometry = OdometrySeries(
        t=t,
        position=rng.normal(size=(n, 3)),
        orientation=q,
        velocity=rng.normal(size=(n, 3)),
        angular_velocity=rng.normal(size=(n, 3)),
        pose_covariance=cov,
        twist_covariance=2 * cov,
    )
    biases = BiasEstimate(
        t=float(t[-1]),
        accel=np.array([0.01, -0.02, 0.03]),
        accel_std=np.array([1e-3, 2e-3, 3e-3]),
        gyro=np.array([1e-4, 2e-4, -3e-4]),
        gyro_std=np.array([1e-5, 2e-5, 3e-5]),
        attitude=np.array([0.017, -0.01, 0.0]),
        attitude_std=np.array([1e-3, 1e-3, 0.0]),
    )
    rows = [
        ParameterRow(f'accel_bias_{c}', v, s, 'm/s^2')
        for c, v, s in zip('xyz', biases.accel, biases.accel_std, strict=True)
    ]
    rows += [
        ParameterRow(f'gyro_bias_{c}', v, s, 'rad/s', std_error_cramer_rao=s / 2, true_value=0.0)
        for c, v, s in zip('xyz', biases.gyro, biases.gyro_std, strict=True)
    ]
    rows += [
        ParameterRow('pose_roll_bias', 0.017, 1e-3, 'rad'),
        ParameterRow('pose_pitch_bias', -0.01, 1e-3, 'rad'),
        ParameterRow('pose_yaw_bias', 0.0, 0.0, 'rad', free=False),
    ]
    wind_series = WindSeries(t=t[::5] + 0.005, velocity=rng.normal(size=(len(t[::5]), 3))) if wind else None
    summary = {
        'converged': True,
        'message': 'converged in 6 iterations',
        'iterations': 6,
        'cost': 12.5,
        'rms': {'x': 0.5, 'roll': 0.001},
    }
    return OutputSeries(odometry=odometry, wind=wind_series, biases=biases, parameters=rows, summary=summary)


def assert_ns_equal(a, b):
    assert np.array_equal(seconds_to_ns(a), seconds_to_ns(b))


def leftovers(directory: Path):
    return sorted(p.name for p in directory.iterdir() if p.name.startswith('.'))


# ------------------------------------------------------------------------------------------ round trips


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
@pytest.mark.parametrize('imu_orientation', [False, True])
def test_flight_record_round_trip(tmp_path, storage, imu_orientation):
    record = make_record(imu_orientation=imu_orientation)
    write_input_bag(tmp_path / 'flight', record, storage=storage)
    assert (tmp_path / 'flight' / f'flight.{"mcap" if storage == "mcap" else "db3"}').is_file()
    back = read_flight(tmp_path / 'flight', need_pose=True, need_air_data=True)
    assert back.source == str(tmp_path / 'flight')
    assert_ns_equal(back.imu.t, record.imu.t)
    np.testing.assert_allclose(back.imu.t, record.imu.t, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(back.imu.angular_velocity, record.imu.angular_velocity)
    np.testing.assert_array_equal(back.imu.linear_acceleration, record.imu.linear_acceleration)
    if imu_orientation:
        np.testing.assert_array_equal(back.imu.orientation, record.imu.orientation)
    else:
        assert back.imu.orientation is None
    assert_ns_equal(back.pose.t, record.pose.t)
    np.testing.assert_array_equal(back.pose.position, record.pose.position)
    np.testing.assert_array_equal(back.pose.orientation, record.pose.orientation)
    assert_ns_equal(back.air_data.t, record.air_data.t)
    np.testing.assert_array_equal(back.air_data.velocity, record.air_data.velocity)


def test_optional_topics_read_when_present_and_none_when_absent(tmp_path):
    record = make_record(air=False)
    write_input_bag(tmp_path / 'b', record)
    back = read_flight(tmp_path / 'b', need_pose=False, need_air_data=False)
    assert back.pose is not None and back.air_data is None
    np.testing.assert_array_equal(back.pose.position, record.pose.position)
    with pytest.raises(InputError, match=r'required topic /air_data .* topics\.air_data'):
        read_flight(tmp_path / 'b', need_pose=True, need_air_data=True)


def test_epoch_stamps_keep_nanoseconds_in_the_bag(tmp_path):
    record = make_record(t0=1_767_225_600.0)
    record.imu.t = record.imu.t + 123e-9
    write_input_bag(tmp_path / 'b', record)
    stamps = [
        x.ros_msg.header.stamp for x in read_ros2_messages(str(tmp_path / 'b' / 'b.mcap'), topics=['/imu'])
    ]
    assert [s.sec * NS + s.nanosec for s in stamps] == seconds_to_ns(record.imu.t).tolist()
    back = read_flight(tmp_path / 'b', need_pose=False, need_air_data=False)
    assert_ns_equal(back.imu.t, record.imu.t)  # float64 at epoch: ~0.24 us resolution, but same ns here


def test_header_stamps_win_over_record_times(tmp_path):
    """A bag recorded with a clock offset: the reader must use header.stamp, not the record time."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    imu = make_record(n=20).imu
    with Writer(tmp_path / 'b', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/imu', m.IMU, typestore=typestore)
        for i, (_, raw) in enumerate(encode_imu(imu, 'base_link')):
            writer.write(conn, 10**15 + 7 * i, raw)  # record times unrelated to the stamps
    back = read_flight(tmp_path / 'b', need_pose=False, need_air_data=False)
    assert_ns_equal(back.imu.t, imu.t)


def test_reads_ros1_bags(tmp_path):
    ros1 = get_typestore(Stores.ROS1_NOETIC)
    imu = make_record(n=30).imu
    T = ros1.types
    with Writer1(tmp_path / 'flight.bag') as writer:
        conn = writer.add_connection('/imu', 'sensor_msgs/msg/Imu', typestore=ros1)
        for i, (ns, w, a) in enumerate(
            zip(
                seconds_to_ns(imu.t).tolist(),
                imu.angular_velocity.tolist(),
                imu.linear_acceleration.tolist(),
                strict=True,
            )
        ):
            msg = T['sensor_msgs/msg/Imu'](
                header=T['std_msgs/msg/Header'](
                    seq=i,
                    stamp=T['builtin_interfaces/msg/Time'](sec=ns // NS, nanosec=ns % NS),
                    frame_id='base_link',
                ),
                orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.array([-1.0] + [0.0] * 8),
                angular_velocity=T['geometry_msgs/msg/Vector3'](x=w[0], y=w[1], z=w[2]),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=T['geometry_msgs/msg/Vector3'](x=a[0], y=a[1], z=a[2]),
                linear_acceleration_covariance=np.zeros(9),
            )
            writer.write(conn, ns, ros1.serialize_ros1(msg, 'sensor_msgs/msg/Imu'))
    back = read_flight(tmp_path / 'flight.bag', need_pose=False, need_air_data=False)
    assert_ns_equal(back.imu.t, imu.t)
    np.testing.assert_array_equal(back.imu.linear_acceleration, imu.linear_acceleration)
    assert back.imu.orientation is None and back.pose is None
    info = describe_bag(tmp_path / 'flight.bag')
    assert info.storage == 'ros1' and info.topic('/imu').count == 30


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_output_round_trip(tmp_path, storage):
    outputs = make_outputs()
    write_output(tmp_path / 'out', outputs, storage=storage)
    back = read_output(tmp_path / 'out')
    o, b = outputs.odometry, back.odometry
    assert_ns_equal(b.t, o.t)
    for name in (
        'position',
        'orientation',
        'velocity',
        'angular_velocity',
        'pose_covariance',
        'twist_covariance',
    ):
        np.testing.assert_array_equal(getattr(b, name), getattr(o, name), err_msg=name)
    assert_ns_equal(back.wind.t, outputs.wind.t)
    np.testing.assert_array_equal(back.wind.velocity, outputs.wind.velocity)
    assert_ns_equal(back.biases.t, outputs.biases.t)
    for name in ('accel', 'accel_std', 'gyro', 'gyro_std', 'attitude', 'attitude_std'):
        np.testing.assert_array_equal(getattr(back.biases, name), getattr(outputs.biases, name), err_msg=name)
    assert back.parameters == outputs.parameters
    assert back.summary == outputs.summary


def test_reading_reports_progress_up_to_every_listed_message(tmp_path, monkeypatch):
    """Per message (rosbags' reader: sqlite3) every _PROGRESS_EVERY messages."""
    from flight_state_estimator.bagio import topics

    monkeypatch.setattr(topics, '_PROGRESS_EVERY', 100)
    record = make_record(n=1000)
    write_input_bag(tmp_path / 'in', record, storage='sqlite3')
    calls = []
    read_flight(tmp_path / 'in', need_pose=True, need_air_data=True, progress=lambda *a: calls.append(a))
    listed = 1000 + len(record.pose.t) + len(record.air_data.t)
    assert calls[0] == (0, listed) and calls[-1] == (listed, listed)
    assert [c[0] for c in calls[1:-1]] == list(range(100, listed, 100))
    write_output(tmp_path / 'out', make_outputs(n=250), storage='sqlite3')
    calls.clear()
    read_output(tmp_path / 'out', progress=lambda *a: calls.append(a))
    listed = 250 + 50 + 3 + 1 + 1  # odometry, wind, three biases, parameters, bias Imu; /tf, path: not read
    assert calls[0] == (0, listed) and calls[-1] == (listed, listed) and len(calls) == 5


def test_bulk_mcap_reading_reports_progress_chunk_by_chunk(tmp_path, monkeypatch):
    """The bulk reader reports after each 1 MiB chunk (once _PROGRESS_EVERY more messages are read)."""
    from flight_state_estimator.bagio import topics

    monkeypatch.setattr(topics, '_PROGRESS_EVERY', 100)
    record = make_record(n=6000)  # ~2.3 MB of Imu: three chunks
    write_input_bag(tmp_path / 'in', record)
    calls = []
    read_flight(tmp_path / 'in', need_pose=True, need_air_data=True, progress=lambda *a: calls.append(a))
    listed = 6000 + len(record.pose.t) + len(record.air_data.t)
    assert calls[0] == (0, listed) and calls[-1] == (listed, listed)
    done = [c[0] for c in calls]
    assert len(done) >= 4 and done == sorted(set(done)) and all(c[1] == listed for c in calls)


def test_output_without_wind_has_no_wind_topic(tmp_path):
    write_output(tmp_path / 'out', make_outputs(wind=False))
    assert read_output(tmp_path / 'out').wind is None
    assert describe_bag(tmp_path / 'out').topic('/fse/wind') is None


def test_output_bag_decoded_by_the_independent_mcap_reader(tmp_path):
    outputs = make_outputs()
    write_output(tmp_path / 'out', outputs)
    by_topic: dict[str, list] = {}
    for item in read_ros2_messages(str(tmp_path / 'out' / 'out.mcap')):
        stamp = getattr(item.ros_msg, 'header', None) or item.ros_msg.transforms[0].header
        assert item.log_time_ns == stamp.stamp.sec * NS + stamp.stamp.nanosec  # record time = header stamp
        by_topic.setdefault(item.channel.topic, []).append(item.ros_msg)
    assert sorted(by_topic) == [
        '/fse/bias/accel',
        '/fse/bias/attitude',
        '/fse/bias/gyro',
        '/fse/bias/imu',
        '/fse/odometry',
        '/fse/parameters',
        '/fse/path',
        '/fse/wind',
        '/tf',
    ]
    o = outputs.odometry
    odom = by_topic['/fse/odometry']
    assert len(odom) == len(o.t)
    assert {(x.header.frame_id, x.child_frame_id) for x in odom} == {('map', 'base_link')}
    np.testing.assert_array_equal(
        [[x.pose.pose.position.x, x.pose.pose.position.y, x.pose.pose.position.z] for x in odom], o.position
    )
    np.testing.assert_array_equal(
        [
            [
                x.pose.pose.orientation.x,
                x.pose.pose.orientation.y,
                x.pose.pose.orientation.z,
                x.pose.pose.orientation.w,
            ]
            for x in odom
        ],
        o.orientation,
    )
    np.testing.assert_array_equal(
        [[x.twist.twist.linear.x, x.twist.twist.linear.y, x.twist.twist.linear.z] for x in odom], o.velocity
    )
    np.testing.assert_array_equal(
        [[x.twist.twist.angular.x, x.twist.twist.angular.y, x.twist.twist.angular.z] for x in odom],
        o.angular_velocity,
    )
    np.testing.assert_array_equal([list(x.pose.covariance) for x in odom], o.pose_covariance.reshape(-1, 36))
    np.testing.assert_array_equal(
        [list(x.twist.covariance) for x in odom], o.twist_covariance.reshape(-1, 36)
    )
    tf = by_topic['/tf']
    assert len(tf) == len(o.t) and all(len(x.transforms) == 1 for x in tf)
    assert {(x.transforms[0].header.frame_id, x.transforms[0].child_frame_id) for x in tf} == {
        ('map', 'base_link')
    }
    np.testing.assert_array_equal([[x.transforms[0].transform.rotation.w] for x in tf], o.orientation[:, 3:])
    wind = by_topic['/fse/wind']
    assert {x.header.frame_id for x in wind} == {'map'}
    np.testing.assert_array_equal([[x.vector.x, x.vector.y, x.vector.z] for x in wind], outputs.wind.velocity)
    for key in ('accel', 'gyro', 'attitude'):
        (msg,) = by_topic[f'/fse/bias/{key}']
        assert msg.header.frame_id == 'base_link'
        assert msg.header.stamp.sec * NS + msg.header.stamp.nanosec == seconds_to_ns(outputs.biases.t)
        np.testing.assert_array_equal(
            [msg.vector.x, msg.vector.y, msg.vector.z], getattr(outputs.biases, key)
        )
    (diag,) = by_topic['/fse/parameters']
    status = next(s for s in diag.status if s.name == 'fse/parameters')
    assert status.level == 0 and status.message == 'converged in 6 iterations'
    values = {kv.key: kv.value for kv in status.values}
    for row in outputs.parameters:
        assert float(values[row.name]) == row.value
        assert float(values[f'{row.name}.std_error']) == row.std_error
        assert values[f'{row.name}.unit'] == row.unit
        assert values[f'{row.name}.free'] == ('true' if row.free else 'false')


# --------------------------------------------------------------------------------------------- atomicity


def test_nan_in_outputs_writes_nothing(tmp_path):
    outputs = make_outputs()
    outputs.odometry.position[-1, 2] = np.nan
    with pytest.raises(InputError, match=r'outputs\.odometry\.position\[49, 2\] is nan: no NaN or Inf'):
        write_output(tmp_path / 'out', outputs)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize('use_bulk', [True, False])
def test_failure_mid_write_leaves_no_target_and_no_temporary(tmp_path, monkeypatch, use_bulk):
    codec = bulk if use_bulk else encoding
    real = codec.encode_odometry

    def failing(odom, frames):
        for i, item in enumerate(real(odom, frames)):
            if i == 30:
                raise RuntimeError('disk on fire')
            yield item

    monkeypatch.setattr(codec, 'encode_odometry', failing)
    with pytest.raises(RuntimeError, match='disk on fire'):
        write_output(tmp_path / 'out', make_outputs(), bulk=use_bulk)
    assert list(tmp_path.iterdir()) == []


def test_existing_target_kept_without_overwrite_and_on_failed_overwrite(tmp_path, monkeypatch):
    target = tmp_path / 'out'
    first = make_outputs(wind=False)
    write_output(target, first)
    with pytest.raises(BagError, match=r'out: output bag exists already; .*--overwrite \(node: -p overwrite'):
        write_output(target, make_outputs())
    assert read_output(target).wind is None

    real = bulk.encode_odometry

    def failing(odom, frames):
        yield from list(real(odom, frames))[:5]
        raise RuntimeError('killed')

    monkeypatch.setattr(bulk, 'encode_odometry', failing)
    with pytest.raises(RuntimeError, match='killed'):
        write_output(target, make_outputs(), overwrite=True)
    monkeypatch.undo()
    assert read_output(target).wind is None  # the old bag, intact
    assert leftovers(tmp_path) == []

    write_output(target, make_outputs(), overwrite=True, storage='sqlite3')
    assert read_output(target).wind is not None
    assert sorted(p.name for p in target.iterdir()) == ['metadata.yaml', 'out.db3']
    assert leftovers(tmp_path) == []


def test_write_input_bag_is_atomic_and_refuses_unknown_storage(tmp_path):
    record = make_record()
    record.air_data.velocity[-1, 0] = np.inf
    with pytest.raises(InputError, match=r'record: topic /air_data: air_data\.velocity\.x is inf at stamp'):
        write_input_bag(tmp_path / 'b', record)
    with pytest.raises(BagError, match=r"Unknown bag storage 'zip': use one of mcap, sqlite3"):
        write_input_bag(tmp_path / 'b', make_record(), storage='zip')
    with pytest.raises(BagError, match=r"Unknown bag storage 'bag'"):
        write_output(tmp_path / 'o', make_outputs(), storage='bag')
    assert list(tmp_path.iterdir()) == []


def _bad_outputs(change):
    outputs = make_outputs()
    change(outputs)
    return outputs


@pytest.mark.parametrize(
    ('change', 'match'),
    [
        (
            lambda o: setattr(o.odometry, 'velocity', o.odometry.velocity[:-1]),
            r'outputs\.odometry\.velocity has shape \(49, 3\), expected \(50, 3\)',
        ),
        (
            lambda o: o.odometry.t.__setitem__(7, o.odometry.t[6]),
            r'outputs\.odometry\.t\[7\] = 100\.12 s does not increase from outputs\.odometry\.t\[6\]',
        ),
        (
            lambda o: o.odometry.twist_covariance.__setitem__((3, 5, 5), np.inf),
            r'outputs\.odometry\.twist_covariance\[3, 5, 5\] is inf',
        ),
        (lambda o: setattr(o.biases, 't', float('nan')), r'outputs\.biases\.t is nan'),
        (
            lambda o: setattr(o.parameters[2], 'std_error', float('nan')),
            r'outputs\.parameters\[2\] \(accel_bias_z\)\.std_error is nan',
        ),
        (
            lambda o: setattr(o.wind, 't', o.wind.t - 200.0),
            r'outputs\.wind\.t\[0\] = -99\.995 s is outside 0',
        ),
        (
            lambda o: o.summary.__setitem__('cost', float('inf')),
            r"outputs\.summary\['cost'\] holds a non-finite",
        ),
    ],
)
def test_bad_outputs_are_refused_before_writing(tmp_path, change, match):
    with pytest.raises(InputError, match=match):
        write_output(tmp_path / 'out', _bad_outputs(change))
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------- read errors


def test_missing_topic_lists_the_topics_present_and_the_config_key(tmp_path):
    write_input_bag(tmp_path / 'b', make_record(), topics=TopicNames(imu='/sensors/imu'))
    with pytest.raises(
        InputError,
        match=r'b: required topic /imu \(sensor_msgs/msg/Imu\) not in the bag; did you mean /sensors/imu '
        r'\(of type sensor_msgs/msg/Imu: topics\.imu:=/sensors/imu\)\? topics present: '
        r'/air_data \[geometry_msgs/msg/Vector3Stamped, 80 msgs\], '
        r'/pose \[.*\], /sensors/imu \[sensor_msgs/msg/Imu, 400 msgs\]; '
        r'remap it with the config key topics\.imu$',
    ):
        read_flight(tmp_path / 'b', need_pose=False, need_air_data=False)
    back = read_flight(tmp_path / 'b', TopicNames(imu='/sensors/imu'), need_pose=True, need_air_data=True)
    assert len(back.imu.t) == 400


def test_wrong_type_names_expected_and_found(tmp_path):
    write_input_bag(tmp_path / 'b', make_record(), topics=TopicNames(air_data='/imu', imu='/imu_raw'))
    with pytest.raises(
        InputError,
        match=r'topic /imu has type geometry_msgs/msg/Vector3Stamped, expected '
        r'sensor_msgs/msg/Imu; point topics\.imu at',
    ):
        read_flight(tmp_path / 'b', need_pose=False, need_air_data=False)


def test_wrong_type_on_an_optional_topic_is_ignored_with_a_warning(tmp_path, caplog):
    write_input_bag(tmp_path / 'b', make_record(), topics=TopicNames(air_data='/pose', pose='/pose_other'))
    with caplog.at_level(logging.WARNING):
        back = read_flight(tmp_path / 'b', need_pose=False, need_air_data=False)
    assert back.pose is None
    assert 'topic /pose has type geometry_msgs/msg/Vector3Stamped' in caplog.text
    with pytest.raises(InputError, match=r'expected geometry_msgs/msg/PoseStamped; point topics\.pose'):
        read_flight(tmp_path / 'b', need_pose=True, need_air_data=False)


def test_empty_topic_is_an_explicit_error(tmp_path):
    record = make_record()
    record.air_data = AirDataSeries(t=np.zeros(0), velocity=np.zeros((0, 3)))
    write_input_bag(tmp_path / 'b', record)
    with pytest.raises(InputError, match=r'topic /air_data is present but has 0 messages'):
        read_flight(tmp_path / 'b', need_pose=True, need_air_data=True)
    assert read_flight(tmp_path / 'b', need_pose=True, need_air_data=False).air_data is None


def test_topic_read_as_empty_although_listed_says_so(tmp_path):
    """The real-world trap: the index lists messages, rosbags reads none, silently."""
    record = make_record()
    record.imu = ImuSeries(
        t=np.zeros(0), angular_velocity=np.zeros((0, 3)), linear_acceleration=np.zeros((0, 3))
    )
    write_input_bag(tmp_path / 'b', record, storage='sqlite3')
    meta = tmp_path / 'b' / 'metadata.yaml'
    text = meta.read_text()
    assert 'message_count: 0' in text
    meta.write_text(text.replace('message_count: 0', 'message_count: 400', 1))
    with pytest.raises(BagError, match=r'topic /imu: only 0 of the 400 messages the bag lists could be read '
                                       r'\(100% lost: none could be read: written by a tool rosbags cannot '
                                       r'read, or truncated\), more than input\.max_bad_fraction \(1%\)'):
        read_flight(tmp_path / 'b', need_pose=False, need_air_data=False)


def test_nan_is_an_error_naming_topic_stamp_and_field(tmp_path, caplog):
    record = make_record()
    record.imu.angular_velocity[123, 1] = np.nan
    record.pose.position[2, 0] = np.nan
    write_input_bag(tmp_path / 'b', record, validate=False)
    with pytest.raises(
        InputError,
        match=r'topic /imu: angular_velocity\.y is nan at stamp 4\.230000000 s '
        r'\(index 123\)',
    ):
        read_flight(tmp_path / 'b', need_pose=False, need_air_data=False)
    record.imu.angular_velocity[123, 1] = 0.0
    write_input_bag(tmp_path / 'b', record, validate=False, overwrite=True)
    with pytest.raises(
        InputError, match=r'topic /pose: pose\.position\.x is nan at stamp 3\.200000000 s \(index 2\)'
    ):
        read_flight(tmp_path / 'b', need_pose=True, need_air_data=False)
    with caplog.at_level(logging.WARNING):
        assert read_flight(tmp_path / 'b', need_pose=False, need_air_data=False).pose is None
    assert 'pose.position.x is nan' in caplog.text


def test_stamps_going_back_are_an_error(tmp_path):
    """Recorded in arrival order (record time increasing) while a header stamp jumps back."""
    imu = make_record(n=300).imu
    imu.t[200] = imu.t[198] - 0.0005
    with Writer(tmp_path / 'b', version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conn = writer.add_connection('/imu', m.IMU, typestore=m.TYPESTORE)
        for i, (_, raw) in enumerate(encode_imu(imu, 'base_link')):
            writer.write(conn, 5 * NS + i * 10_000_000, raw)
    with pytest.raises(
        InputError,
        match=r'topic /imu: header stamp 4\.979500000 s at index 200 goes back from '
        r'4\.990000000 s; stamps must increase',
    ):
        read_flight(tmp_path / 'b', need_pose=False, need_air_data=False)
    info = describe_bag(tmp_path / 'b')
    assert info.topic('/imu').non_increasing == 1


def test_duplicate_stamps_are_an_error(tmp_path):
    record = make_record()
    record.imu.t[101] = record.imu.t[100]
    write_input_bag(tmp_path / 'b', record, validate=False)
    with pytest.raises(
        InputError, match=r'topic /imu: duplicate header stamp 4\.000000000 s at index 10[01]'
    ):
        read_flight(tmp_path / 'b', need_pose=False, need_air_data=False)


@pytest.mark.parametrize(
    ('make', 'match'),
    [
        (lambda p: p / 'missing', r'no such file or directory'),
        (
            lambda p: (p / 'notes.txt').write_text('hello') and p / 'notes.txt',
            r"Unrecognized storage format '\.txt'",
        ),
        (lambda p: (p / 'bad.mcap').write_bytes(b'garbage') and p / 'bad.mcap', r'File magic is invalid'),
        (lambda p: (p / 'bad.db3').write_bytes(b'garbage' * 100) and p / 'bad.db3', r'not a database'),
        (lambda p: (p / 'empty').mkdir() or p / 'empty', r'metadata file .* does not exist'),
    ],
)
def test_not_a_bag_is_a_bag_error(tmp_path, make, match):
    path = make(tmp_path)
    with pytest.raises(BagError, match=rf'^Reading {tmp_path}/\S+: .*{match}'):
        read_flight(path, need_pose=False, need_air_data=False)
    with pytest.raises(BagError, match=match):
        describe_bag(path)


def test_read_output_of_an_input_bag_says_so(tmp_path):
    write_input_bag(tmp_path / 'b', make_record())
    with pytest.raises(
        BagError, match=r'topic /fse/odometry missing; .* output bag of flight_state_estimator'
    ):
        read_output(tmp_path / 'b')


# ----------------------------------------------------------------------------------------------- info


def test_describe_bag_counts_rates_and_gaps(tmp_path):
    t = np.concatenate([np.arange(100) * 0.01, 1.5 + np.arange(50) * 0.01])  # 0.51 s hole after t = 0.99
    n = len(t)
    record = FlightRecord(
        imu=ImuSeries(t=t + 10.0, angular_velocity=np.zeros((n, 3)), linear_acceleration=np.zeros((n, 3)))
    )
    write_input_bag(tmp_path / 'b', record)
    write_output(tmp_path / 'out', make_outputs())
    info = describe_bag(tmp_path / 'b')
    assert info.storage == 'mcap' and info.message_count == 150 and len(info.topics) == 1
    imu = info.topic('/imu')
    assert (imu.msgtype, imu.count, imu.gaps, imu.non_increasing, imu.stamp_source) == (
        'sensor_msgs/msg/Imu',
        150,
        1,
        0,
        'header',
    )
    assert imu.first_stamp == pytest.approx(10.0, abs=1e-9) and imu.last_stamp == pytest.approx(
        11.99, abs=1e-9
    )
    assert imu.duration == pytest.approx(1.99, abs=1e-9)
    assert imu.mean_rate == pytest.approx(149 / 1.99)
    assert imu.largest_gap == pytest.approx(0.51, abs=1e-9)
    out = describe_bag(tmp_path / 'out')
    assert out.topic('/fse/odometry').count == 50 and out.topic('/fse/odometry').gaps == 0
    assert out.topic('/fse/parameters').count == 1 and out.topic('/fse/parameters').mean_rate == 0.0
    assert out.topic('/tf').stamp_source == 'record'  # TFMessage has no header of its own
    text = format_bag_info(info)
    assert '/imu' in text and 'sensor_msgs/msg/Imu' in text and '0.5100' in text
    assert 'pose' not in text  # no pose topic, no pose line


def test_suggest_config_for_the_shipped_cases(tmp_path):
    xv5 = make_record(yaw_rate=0.0, air=False)
    roll = 0.05 + 0.1 * np.sin(xv5.pose.t - xv5.pose.t[0])  # a vertical gyro: roll varies, yaw is 0
    xv5.pose.orientation = _yaw_quaternions(np.zeros(xv5.pose.t.size), roll)
    cases = {
        'xv5': (xv5, 'xv5_transition'),
        'placeholder': (make_record(yaw_rate=0.0, air=False), None),  # constant roll, pitch and yaw
        'gnss': (make_record(yaw_rate=0.2, air=False), 'gnss_ahrs'),
        'wake': (make_record(positions=False), 'wake_vortex'),
        'nothing': (make_record(positions=False, air=False), None),
    }
    for name, (record, expected) in cases.items():
        write_input_bag(tmp_path / name, record)
        config, reason = suggest_config(tmp_path / name)
        assert config == expected, (name, reason)
        assert reason
    assert 'orientation is constant (roll, pitch and yaw): a placeholder' in suggest_config(
        tmp_path / 'placeholder')[1]
    info = describe_bag(tmp_path / 'xv5')
    assert info.pose.yaw_range < 1e-9 and info.pose.position_range > 10
    assert info.pose.roll_range > 0.05 and info.pose.pitch_range < 1e-9
    assert suggest_config(info)[0] == 'xv5_transition'
    assert 'yaw range 0.0000 rad' in format_bag_info(info)
    zero_attitude = make_record()
    zero_attitude.pose.orientation[:] = 0.0
    write_input_bag(tmp_path / 'position_only', zero_attitude)
    assert suggest_config(tmp_path / 'position_only')[0] is None
    write_input_bag(tmp_path / 'imu_only', FlightRecord(imu=make_record().imu))
    config, reason = suggest_config(tmp_path / 'imu_only')
    assert config is None and 'no geometry_msgs/msg/PoseStamped messages on /pose' in reason


# ------------------------------------------------------------------------------- raw messages (replay)


def test_raw_messages_yield_every_message_in_record_time_order(tmp_path):
    from flight_state_estimator.bagio import bag_topics, raw_messages

    record = make_record(n=100)
    write_input_bag(tmp_path / 'in', record)
    info = bag_topics(tmp_path / 'in')
    assert info.topics == {'/imu': (m.IMU, 100), '/pose': (m.POSE_STAMPED, 10),
                           '/air_data': (m.VECTOR3_STAMPED, 20)}
    assert (info.start_ns, info.end_ns) == tuple(seconds_to_ns(record.imu.t[[0, -1]]))
    messages = list(raw_messages(tmp_path / 'in'))
    stamps = [msg.ns for msg in messages]
    assert len(messages) == 130 and stamps == sorted(stamps)
    imu = [m.TYPESTORE.deserialize_cdr(msg.data, m.IMU) for msg in messages if msg.topic == '/imu']
    back = imu_series(decode_imu(imu))
    np.testing.assert_array_equal(back.angular_velocity, record.imu.angular_velocity)
    later = list(raw_messages(tmp_path / 'in', ['/pose'], start_ns=stamps[50]))
    assert {msg.topic for msg in later} == {'/pose'} and all(msg.ns >= stamps[50] for msg in later)
    assert len(later) == sum(1 for msg in messages[50:] if msg.topic == '/pose')


def test_raw_messages_of_a_ros1_bag_are_cdr(tmp_path):
    from flight_state_estimator.bagio import raw_messages

    ros1 = get_typestore(Stores.ROS1_NOETIC)
    T = ros1.types
    with Writer1(tmp_path / 'flight.bag') as writer:
        conn = writer.add_connection('/air_data', m.VECTOR3_STAMPED, typestore=ros1)
        for i in range(3):
            stamp = T['builtin_interfaces/msg/Time'](sec=5 + i, nanosec=7)
            header = T['std_msgs/msg/Header'](seq=i, stamp=stamp, frame_id='base_link')
            vector = T['geometry_msgs/msg/Vector3'](x=float(i), y=2.0, z=3.0)
            msg = T[m.VECTOR3_STAMPED](header=header, vector=vector)
            writer.write(conn, (5 + i) * NS, ros1.serialize_ros1(msg, m.VECTOR3_STAMPED))
    messages = list(raw_messages(tmp_path / 'flight.bag'))
    assert [(msg.topic, msg.ns) for msg in messages] == [('/air_data', (5 + i) * NS) for i in range(3)]
    assert [vector3_sample_from_cdr(msg.data) for msg in messages] == [
        ((5 + i) * NS + 7, (float(i), 2.0, 3.0)) for i in range(3)]
