"""Output bags as ROS tools and analysis tools take them (issue 16): one file named as asked, offered QoS
that latches the once-per-estimate topics, zstd chunks, TF beside a recorded tree, the covariance-carrying
standard messages, the geodetic trajectory, and `fse export` - checked against the bag's own values,
read with the independent mcap library where it matters."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages

from flight_state_estimator import bagio, cli, export, geodesy, pipeline
from flight_state_estimator import params as config
from flight_state_estimator.bagio import messages as m
from flight_state_estimator.bagio import writer as bag_writer
from flight_state_estimator.bagio.stamps import seconds_to_ns
from flight_state_estimator.core.records import OdometrySeries
from flight_state_estimator.errors import BagError
from flight_state_estimator.params.names import FrameNames
from flight_state_estimator.sim import flight as simulate

LATCHED = {'/fse/bias/accel', '/fse/bias/gyro', '/fse/bias/attitude', '/fse/bias/imu', '/fse/path',
           '/fse/parameters'}
SERIES = {'/fse/odometry', '/tf', '/fse/fix', '/fse/wind', '/fse/wind_with_covariance'}


@pytest.fixture(scope='module')
def estimate(tmp_path_factory):
    """A 30-s multi-source flight (radars, GNSS, baro, air data) estimated into ``out.mcap``."""
    root = tmp_path_factory.mktemp('interop')
    bag, out = root / 'flight.mcap', root / 'out.mcap'
    simulate.write_simulation(bag, simulate.simulate('multi_source', 0, duration=30.0))
    settings = config.load_settings('multi_source', overrides={'input_bag': str(bag), 'output_bag': str(out)})
    result = pipeline.run(settings)
    assert result.converged and result.frames.tf_frames == ('map', 'base_link')  # no TF tree recorded
    return bag, out, result.outputs


@pytest.fixture(scope='module')
def decoded(estimate):
    """topic -> messages of the output bag, decoded by the independent mcap_ros2 reader."""
    return messages_by_topic(estimate[1])


def stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def messages_by_topic(path: Path) -> dict[str, list]:
    found: dict[str, list] = {}
    for item in read_ros2_messages(str(path)):
        found.setdefault(item.channel.topic, []).append(item.ros_msg)
    return found


# ------------------------------------------------------------------------------------- the bag itself


def test_o_name_mcap_is_that_one_self_describing_file(estimate):
    bag, out, _ = estimate
    assert bag.is_file() and out.is_file() and not (out.parent / 'out').exists()
    with out.open('rb') as fh:
        reader = make_reader(fh)
        header, summary = reader.get_header(), reader.get_summary()
        metadata = {record.name: record.metadata for record in reader.iter_metadata()}
    assert header.profile == 'ros2' and 'rosbag2' in metadata
    info = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
    assert info['storage_identifier'] == 'mcap' and info['message_count'] == summary.statistics.message_count
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}  # output_compression's default
    assert bagio.read_output(out).odometry.t.size == 3001


def test_offered_qos_latches_the_once_per_estimate_topics_as_rosbag2_records_them(estimate):
    _, out, _ = estimate
    with out.open('rb') as fh:
        channels = make_reader(fh).get_summary().channels.values()
        offered = {ch.topic: yaml.safe_load(ch.metadata['offered_qos_profiles']) for ch in channels}
    assert set(offered) == LATCHED | SERIES
    for topic, (profile,) in offered.items():  # rosbag2 v9: names, not numbers; infinite durations
        assert profile['durability'] == ('transient_local' if topic in LATCHED else 'volatile'), topic
        assert profile['reliability'] == 'reliable' and profile['history'] == 'keep_last'
        assert profile['depth'] == (1 if topic in LATCHED else 10)
        assert profile['deadline'] == profile['lifespan'] == {'sec': 9223372036, 'nsec': 854775807}
        assert profile['liveliness'] == 'automatic' and profile['avoid_ros_namespace_conventions'] is False
    assert bagio.bag_topics(out).offered == {t: 'transient_local' if t in LATCHED else 'volatile'
                                             for t in LATCHED | SERIES}


def test_a_db3_name_is_one_sqlite3_file_that_keeps_the_qos(estimate, tmp_path):
    _, out, _ = estimate
    outputs = bagio.read_output(out)
    target = tmp_path / 'flight_estimate.db3'
    bagio.write_output(target, outputs)  # storage 'mcap' by default: the name decides
    assert target.is_file() and not list(tmp_path.glob('*/'))
    assert {t for t, d in bagio.bag_topics(target).offered.items() if d == 'transient_local'} == LATCHED
    np.testing.assert_array_equal(bagio.read_output(target).odometry.position, outputs.odometry.position)


def test_a_single_file_output_is_ours_to_replace_a_foreign_one_is_not_and_it_carries_the_status(
        estimate, tmp_path):
    _, out, result_outputs = estimate
    outputs = bagio.read_output(out)
    for name in ('again.mcap', 'again.db3'):
        target = tmp_path / name
        bagio.write_output(target, outputs)
        before = target.stat().st_mtime_ns
        bagio.write_output(target, outputs, overwrite=True)  # our own: replaced
        assert target.is_file() and target.stat().st_mtime_ns >= before
        assert not list(tmp_path.glob('.*partial'))
        foreign = tmp_path / f'foreign{target.suffix}'
        foreign.write_bytes(b'not ours')
        with pytest.raises(BagError, match='not written by flight_state_estimator|not ours|did not write'):
            bagio.write_output(foreign, outputs, overwrite=True)
        assert foreign.read_bytes() == b'not ours'
    with out.open('rb') as fh:  # the status travels in the metadata, beside the marker
        metadata = {record.name: record.metadata for record in make_reader(fh).iter_metadata()}
    custom = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])['custom_data']
    assert custom['fse_status'] == result_outputs.summary['status'] == 'converged'
    assert custom['fse_fit_quality'] == 'passed' and 'flight_state_estimator' in custom['fse']


def test_zstd_chunks_are_smaller_and_read_back_the_same(estimate, tmp_path):
    _, out, _ = estimate
    outputs = bagio.read_output(out)
    bagio.write_output(tmp_path / 'plain.mcap', outputs, compression='none')
    bagio.write_output(tmp_path / 'zstd.mcap', outputs, compression='zstd')
    plain, packed = (tmp_path / 'plain.mcap').stat().st_size, (tmp_path / 'zstd.mcap').stat().st_size
    assert packed < 0.7 * plain
    a, b = bagio.read_output(tmp_path / 'plain.mcap'), bagio.read_output(tmp_path / 'zstd.mcap')
    np.testing.assert_array_equal(a.odometry.pose_covariance, b.odometry.pose_covariance)
    np.testing.assert_array_equal(a.wind.covariance, b.wind.covariance)


# ------------------------------------------------------------------------- the standard messages


def test_wind_bias_and_path_messages_carry_the_estimate_and_its_covariance(estimate, decoded):
    _, out, outputs = estimate
    msgs = decoded
    wind, twist = msgs['/fse/wind'], msgs['/fse/wind_with_covariance']
    assert [stamp(w) for w in wind] == [stamp(w) for w in twist] and len(wind) == len(outputs.wind.t)
    np.testing.assert_array_equal([[t.twist.twist.linear.x, t.twist.twist.linear.y, t.twist.twist.linear.z]
                                   for t in twist], [[w.vector.x, w.vector.y, w.vector.z] for w in wind])
    cov = np.array([np.reshape(t.twist.covariance, (6, 6)) for t in twist])
    np.testing.assert_array_equal(cov[:, :3, :3], outputs.wind.covariance)
    assert np.all(cov[:, 3:, :] == 0) and {t.header.frame_id for t in twist} == {'map'}
    assert np.all(np.linalg.eigvalsh(cov[:, :3, :3]) > 0)  # air data not fitted here: the inertial part only
    (imu,) = msgs['/fse/bias/imu']
    rows = {r.name: r for r in outputs.parameters}
    assert imu.header.frame_id == 'base_link'
    np.testing.assert_array_equal([imu.linear_acceleration.x, imu.linear_acceleration.y,
                                   imu.linear_acceleration.z], outputs.biases.accel)
    np.testing.assert_allclose(np.diag(np.reshape(imu.linear_acceleration_covariance, (3, 3))),
                               [rows[f'accel_bias_{a}'].std_error ** 2 for a in 'xyz'], rtol=1e-12)
    np.testing.assert_allclose(np.diag(np.reshape(imu.angular_velocity_covariance, (3, 3))),
                               [rows[f'gyro_bias_{a}'].std_error ** 2 for a in 'xyz'], rtol=1e-12)
    (path,) = msgs['/fse/path']
    assert len(path.poses) == len(outputs.odometry.t) and path.header.frame_id == 'map'
    positions = [[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in path.poses]
    np.testing.assert_array_equal(positions, outputs.odometry.position)
    assert stamp(path) == stamp(msgs['/fse/parameters'][0])
    assert [stamp(p) for p in path.poses] == seconds_to_ns(outputs.odometry.t).tolist()


def test_the_geodetic_trajectory_is_the_odometry_in_wgs84(estimate, decoded):
    """Back to map ENU about the bag's own map origin: the odometry's positions and covariances."""
    _, out, _ = estimate
    back = bagio.read_output(out)
    g, o = back.geodetic, back.odometry
    origin = tuple(back.summary['map_origin'])
    enu = geodesy.enu_from_geodetic(g.latitude, g.longitude, g.altitude, origin)
    np.testing.assert_allclose(enu, o.position, atol=1e-6)
    turn = geodesy.enu_rotation(g.latitude, g.longitude) @ geodesy.enu_rotation([origin[0]], [origin[1]])[0].T
    np.testing.assert_allclose(np.swapaxes(turn, 1, 2) @ g.position_covariance @ turn,
                               o.pose_covariance[:, :3, :3], rtol=1e-9, atol=1e-15)
    fixes = decoded['/fse/fix']
    assert {(tf.transforms[0].header.frame_id, tf.transforms[0].child_frame_id) for tf in decoded['/tf']} == {
        ('map', 'base_link')}
    kinds = {(f.status.status, f.position_covariance_type, f.header.frame_id) for f in fixes}
    assert kinds == {(0, 3, 'base_link')}  # STATUS_FIX, COVARIANCE_TYPE_KNOWN, the body frame
    np.testing.assert_array_equal([f.latitude for f in fixes], g.latitude)


# ------------------------------------------------------------------------------------------ export


def read_csv(path: Path) -> dict[str, list[str]]:
    with path.open(newline='') as fh:
        rows = list(csv.reader(fh))
    return {name: [row[i] for row in rows[1:]] for i, name in enumerate(rows[0])}


def floats(values: list[str]) -> np.ndarray:
    return np.array([float(v) if v else math.nan for v in values])


def test_export_csv_and_parquet_hold_the_bag_values_exactly(estimate, tmp_path):
    pq = pytest.importorskip('pyarrow.parquet')
    _, out, _ = estimate
    back = bagio.read_output(out)
    o, g = back.odometry, back.geodetic
    assert cli.main(['export', str(out), '-o', str(tmp_path / 'flight.csv'), '-q']) == 0
    assert cli.main(['export', str(out), '--format', 'parquet', '-o', str(tmp_path / 'flight'), '-q']) == 0
    states, parquet = read_csv(tmp_path / 'flight.csv'), pq.read_table(tmp_path / 'flight.parquet')
    assert list(states) == parquet.column_names == list(export.COLUMNS['states'])
    for name, expected in (('t', o.t), ('x', o.position[:, 0]), ('qw', o.orientation[:, 3]),
                           ('vy', o.velocity[:, 1]), ('wz', o.angular_velocity[:, 2]),
                           ('sd_z', np.sqrt(o.pose_covariance[:, 2, 2])), ('latitude', g.latitude),
                           ('sd_up', np.sqrt(g.position_covariance[:, 2, 2]))):
        np.testing.assert_array_equal(floats(states[name]), expected, err_msg=name)  # repr: exact
        np.testing.assert_array_equal(parquet.column(name).to_numpy(), expected, err_msg=name)
    assert parquet.schema.field('sd_x').metadata == {b'unit': b'm'}
    assert states['utc'][0] == '2023-11-14T22:13:24.000000Z' and o.t[0] == 1_700_000_004.0
    rpy = floats(states['roll']), floats(states['pitch']), floats(states['yaw'])
    from scipy.spatial.transform import Rotation

    expected_rpy = Rotation.from_quat(o.orientation).as_euler('ZYX')[:, ::-1]
    np.testing.assert_allclose(np.column_stack(rpy), expected_rpy, atol=1e-12)
    wind = read_csv(tmp_path / 'flight_wind.csv')
    np.testing.assert_array_equal(floats(wind['north']), back.wind.velocity[:, 1])
    np.testing.assert_array_equal(floats(wind['sd_east']), np.sqrt(back.wind.covariance[:, 0, 0]))
    table = read_csv(tmp_path / 'flight_parameters.csv')
    assert table['name'] == [r.name for r in back.parameters]
    np.testing.assert_array_equal(floats(table['std_error']), [r.std_error for r in back.parameters])


def test_export_refuses_existing_files_and_a_suffix_of_the_other_format(estimate, tmp_path, capsys):
    _, out, _ = estimate
    (tmp_path / 'f_wind.csv').write_text('mine')
    assert cli.main(['export', str(out), '-o', str(tmp_path / 'f.csv')]) == 4
    assert 'f_wind.csv: exists already' in capsys.readouterr().err
    assert (tmp_path / 'f_wind.csv').read_text() == 'mine' and not (tmp_path / 'f.csv').exists()
    assert cli.main(['export', str(out), '--format', 'parquet', '-o', str(tmp_path / 'f.csv')]) == 2
    assert 'a parquet export ends in .parquet' in capsys.readouterr().err


def test_fse_info_on_an_output_bag_names_no_source(estimate, capsys):
    _, out, _ = estimate
    info = bagio.describe_bag(out)
    assert info.sources == () and bagio.info.is_output_bag(info)
    assert cli.main(['info', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'radar' not in text and 'an output bag of flight_state_estimator' in text


# ------------------------------------------------------------------------------------- TF beside a tree


def test_the_output_tf_loads_beside_a_recorded_tree_without_a_conflict(tmp_path):
    """An input bag with map -> odom -> base_link on /tf: the estimate's /tf is map -> base_link_smoothed,
    so every frame of the union of both trees has one parent (without a tree: map -> base_link, above)."""
    flight = simulate.simulate('xv5_transition', 0, duration=20.0)
    record, t = flight.record, flight.record.imu.t[::10]
    n = t.size
    zero = OdometrySeries(t, np.zeros((n, 3)), np.tile([0, 0, 0, 1.0], (n, 1)),
                          np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 6, 6)),
                          np.zeros((n, 6, 6)))
    odom_to_body = FrameNames(tf_parent='odom', tf_child='base_link')
    tree = tmp_path / 'tree.mcap'
    streams = [bag_writer._Stream(topic, msgtype, items) for topic, msgtype, items in (
        ('/imu', m.IMU, bagio.bulk.encode_imu(record.imu, 'base_link')),
        ('/pose', m.POSE_STAMPED, bagio.bulk.encode_pose(record.pose, 'map')),
        ('/tf', m.TF_MESSAGE, bagio.bulk.encode_tf(zero, FrameNames(tf_parent='map', tf_child='odom'))),
        ('/tf_static', m.TF_MESSAGE, bagio.bulk.encode_tf(zero, odom_to_body)),
    )]
    bag_writer._write_bag(tree, streams, storage='mcap', overwrite=False)
    out = tmp_path / 'out.mcap'
    result = pipeline.run(config.load_settings('xv5_transition', overrides={'input_bag': str(tree),
                                                                             'output_bag': str(out)}))
    assert result.frames.tf_frames == ('map', 'base_link_smoothed')
    written = {(tf.transforms[0].header.frame_id, tf.transforms[0].child_frame_id)
               for tf in messages_by_topic(out)['/tf']}
    assert written == {('map', 'base_link_smoothed')}
    union = written | {('map', 'odom'), ('odom', 'base_link')}
    children = [child for _, child in union]
    assert len(children) == len(set(children))  # one parent per frame: no conflict
    explicit = config.with_tf_frames(config.load_settings(sets=['tf.child=flu_estimate']), True)
    assert explicit.frames.tf_frames == ('map', 'flu_estimate')  # an explicit child stays


# ------------------------------------------------------------------------------------------ replay plan


def test_replay_latches_what_the_bag_offered_transient_local(estimate, tmp_path):
    """As ros2 bag play: the recorded durability decides; a bag without QoS latches single messages."""
    from argparse import Namespace

    replay = pytest.importorskip('flight_state_estimator.replay')
    bag, out, _ = estimate
    args = Namespace(output=str(out), input=None, rate=1.0, start=0.0, delay=0.0, loop=False, clock=True,
                     wait_for=[])
    plan = replay.plan_replay(args)
    assert {t for t, (_, latched) in plan.topics.items() if latched} == LATCHED
    no_qos = replay.plan_replay(Namespace(**{**vars(args), 'output': str(bag)}))  # an input bag: no QoS
    assert not any(latched for _, latched in no_qos.topics.values())
