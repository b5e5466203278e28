"""Bulk CDR codecs (bagio.bulk): the arrays and bytes of the per-message rosbags path, and the fallback."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from flight_state_estimator.bagio import (
    bulk,
    encoding,
    read_flight,
    read_output,
    write_input_bag,
    write_output,
)
from flight_state_estimator.bagio import messages as m
from flight_state_estimator.bagio import reader as bag_reader
from flight_state_estimator.bagio.encoding import (
    encode_imu,
    encode_odometry,
    encode_pose,
    encode_tf,
    encode_vector3,
)
from flight_state_estimator.core.records import ImuSeries
from flight_state_estimator.errors import BagError
from flight_state_estimator.params.names import FrameNames

from .test_bagio import make_outputs, make_record

FRAME_IDS = ['', 'a', 'imu_link', 'base_link', 'abcdefghijk', 'frame_with_twenty_ch']  # every padding


def _reframed(payloads, msgtype, *, little_endian=True):
    """The payloads re-serialized with frame_id cycling through FRAME_IDS (and the given byte order)."""
    out = []
    for i, (ns, raw) in enumerate(payloads):
        msg = m.TYPESTORE.deserialize_cdr(raw, msgtype)
        msg.header.frame_id = FRAME_IDS[i % len(FRAME_IDS)]
        out.append((ns, bytes(m.TYPESTORE.serialize_cdr(msg, msgtype, little_endian=little_endian))))
    return out


def _write(path, storage, topics):
    """A rosbag2 bag of {topic: (msgtype, [(ns, payload)])}."""
    plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}[storage]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        for topic, (msgtype, items) in topics.items():
            connection = writer.add_connection(topic, msgtype, typestore=m.TYPESTORE)
            for ns, raw in items:
                writer.write(connection, ns, raw)


def _mixed_frame_bag(path, storage, *, little_endian=True, imu_orientation=True):
    record = make_record(imu_orientation=imu_orientation)
    topics = {
        '/imu': (m.IMU, _reframed(encode_imu(record.imu, 'base_link'), m.IMU, little_endian=little_endian)),
        '/pose': (m.POSE_STAMPED, _reframed(encode_pose(record.pose, 'map'), m.POSE_STAMPED,
                                            little_endian=little_endian)),
        '/air_data': (m.VECTOR3_STAMPED, _reframed(
            encode_vector3(record.air_data.t, record.air_data.velocity, 'base_link'), m.VECTOR3_STAMPED,
            little_endian=little_endian)),
    }
    _write(path, storage, topics)
    return record


@pytest.fixture
def deserialized(monkeypatch):
    """Counts the messages deserialized one by one (the per-message path)."""
    calls = []
    original = bag_reader.AnyReader.deserialize

    def counting(self, raw, msgtype):
        calls.append(msgtype)
        return original(self, raw, msgtype)

    monkeypatch.setattr(bag_reader.AnyReader, 'deserialize', counting)
    return calls


def _assert_same_record(a, b):
    for key in ('imu', 'pose', 'air_data'):
        sa, sb = getattr(a, key), getattr(b, key)
        for name in vars(sa):
            va, vb = getattr(sa, name), getattr(sb, name)
            if va is None or vb is None:
                assert va is None and vb is None, (key, name)
            else:
                assert np.array_equal(va, vb), (key, name)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
@pytest.mark.parametrize('imu_orientation', [True, False])
def test_bulk_and_per_message_reading_give_identical_arrays_with_mixed_frame_ids(
        tmp_path, storage, imu_orientation, deserialized):
    bag = tmp_path / 'mixed'
    record = _mixed_frame_bag(bag, storage, imu_orientation=imu_orientation)
    fast = read_flight(bag, need_pose=True, need_air_data=True)
    assert deserialized == []  # every topic decoded in bulk
    slow = read_flight(bag, need_pose=True, need_air_data=True, bulk=False)
    assert len(deserialized) == len(record.imu.t) + len(record.pose.t) + len(record.air_data.t)
    _assert_same_record(fast, slow)
    assert np.array_equal(fast.imu.angular_velocity, record.imu.angular_velocity)
    assert (fast.imu.orientation is not None) == imu_orientation


def test_big_endian_payloads_take_the_per_message_path(tmp_path, deserialized):
    bag = tmp_path / 'big'
    record = _mixed_frame_bag(bag, 'mcap', little_endian=False)
    flight = read_flight(bag, need_pose=True, need_air_data=True)
    assert len(deserialized) == len(record.imu.t) + len(record.pose.t) + len(record.air_data.t)
    reference = _mixed_frame_bag(tmp_path / 'little', 'mcap')
    _assert_same_record(flight, read_flight(tmp_path / 'little', need_pose=True, need_air_data=True))
    assert np.array_equal(flight.air_data.velocity, reference.air_data.velocity)


def test_one_irregular_payload_sends_its_topic_to_the_per_message_path(tmp_path, deserialized):
    record = make_record()
    imu = [(ns, bytes(raw)) for ns, raw in encode_imu(record.imu, 'base_link')]
    air = list(encode_vector3(record.air_data.t, record.air_data.velocity, 'base_link'))
    ns, raw = imu[5]
    imu[5] = ns, bytes(m.TYPESTORE.serialize_cdr(m.TYPESTORE.deserialize_cdr(raw, m.IMU), m.IMU,
                                                 little_endian=False))
    _write(tmp_path / 'one', 'sqlite3', {'/imu': (m.IMU, imu), '/air_data': (m.VECTOR3_STAMPED, air)})
    flight = read_flight(tmp_path / 'one', need_pose=False, need_air_data=True)
    assert deserialized == [m.IMU] * len(imu)  # the IMU per message, the air data still in bulk
    assert np.array_equal(flight.imu.linear_acceleration, record.imu.linear_acceleration)
    assert np.array_equal(flight.air_data.velocity, record.air_data.velocity)


def test_a_payload_with_trailing_bytes_is_refused_by_both_paths(tmp_path):
    record = make_record()
    imu = [(ns, bytes(raw)) for ns, raw in encode_imu(record.imu, 'base_link')]
    imu[3] = imu[3][0], imu[3][1] + b'\0' * 8
    assert bulk.decode_imu([raw for _, raw in imu]) is None
    _write(tmp_path / 'bad', 'mcap', {'/imu': (m.IMU, imu)})
    for flag in (True, False):
        with pytest.raises(BagError, match='size mismatch'):
            read_flight(tmp_path / 'bad', need_pose=False, need_air_data=False, bulk=flag)


def test_decode_cdr_refuses_what_does_not_fit_the_layout():
    ((_, raw),) = encode_vector3(np.array([1.0]), np.array([[1.0, 2.0, 3.0]]), 'map')
    good = bytes(raw)
    assert bulk.decode_cdr(m.VECTOR3_STAMPED, [good])['vector'].tolist() == [[1.0, 2.0, 3.0]]
    zero_length = good[:12] + (0).to_bytes(4, 'little') + good[16:]
    huge_length = good[:12] + (1000).to_bytes(4, 'little') + good[16:]
    xcdr2 = good[:1] + b'\x07' + good[2:]
    short = good[:10]
    for bad in ([], [good[:-8]], [good + b'\0' * 8], [zero_length], [huge_length], [xcdr2], [good, short]):
        assert bulk.decode_cdr(m.VECTOR3_STAMPED, bad) is None


def test_read_output_decodes_odometry_and_wind_in_bulk(tmp_path, deserialized):
    outputs = make_outputs()
    write_output(tmp_path / 'out', outputs)
    back = read_output(tmp_path / 'out')
    per_message = {m.ODOMETRY, m.TF_MESSAGE} & set(deserialized)
    assert not per_message and deserialized.count(m.VECTOR3_STAMPED) == 3  # only the three biases
    for name in vars(outputs.odometry):
        assert np.array_equal(getattr(back.odometry, name), getattr(outputs.odometry, name)), name
    assert np.array_equal(back.wind.velocity, outputs.wind.velocity)


# ---------------------------------------------------------------------------------------------- writing


def _bytes(items):
    return [(ns, bytes(raw)) for ns, raw in items]


@pytest.mark.parametrize('frames', [FrameNames(), FrameNames(map='', base_link='a'),
                                    FrameNames(map='world_enu', base_link='body_flu_frame')])
def test_bulk_encoders_write_exactly_the_bytes_of_the_rosbags_serializer(frames, monkeypatch):
    monkeypatch.setattr(bulk, 'ENCODE_CHUNK', 7)  # several chunks, the last one partial
    outputs = make_outputs(n=40)
    record = make_record(n=100, imu_orientation=True)
    no_orientation = replace(record.imu, orientation=None)
    pairs = [
        (encode_odometry(outputs.odometry, frames), bulk.encode_odometry(outputs.odometry, frames)),
        (encode_tf(outputs.odometry, frames), bulk.encode_tf(outputs.odometry, frames)),
        (encode_vector3(outputs.wind.t, outputs.wind.velocity, frames.map),
         bulk.encode_vector3(outputs.wind.t, outputs.wind.velocity, frames.map)),
        (encode_imu(record.imu, frames.base_link), bulk.encode_imu(record.imu, frames.base_link)),
        (encode_imu(no_orientation, frames.base_link), bulk.encode_imu(no_orientation, frames.base_link)),
        (encode_pose(record.pose, frames.map), bulk.encode_pose(record.pose, frames.map)),
    ]
    for reference, fast in pairs:
        expected = _bytes(reference)
        assert len(expected) > 7 and _bytes(fast) == expected


def test_bulk_and_per_message_bags_carry_the_same_messages(tmp_path):
    outputs = make_outputs()
    write_output(tmp_path / 'fast', outputs)
    write_output(tmp_path / 'slow', outputs, bulk=False)
    record = make_record()
    write_input_bag(tmp_path / 'in_fast', record, storage='sqlite3')
    write_input_bag(tmp_path / 'in_slow', record, storage='sqlite3', bulk=False)
    from flight_state_estimator.bagio import raw_messages

    for a, b in (('fast', 'slow'), ('in_fast', 'in_slow')):
        fast = [(r.topic, r.ns, bytes(r.data)) for r in raw_messages(tmp_path / a)]
        slow = [(r.topic, r.ns, bytes(r.data)) for r in raw_messages(tmp_path / b)]
        assert fast == slow and len(fast) > 50


def test_bulk_encoding_refuses_unrepresentable_stamps_like_the_per_message_path():
    imu = ImuSeries(t=np.array([1.0, np.nan]), angular_velocity=np.zeros((2, 3)),
                    linear_acceleration=np.zeros((2, 3)))
    from flight_state_estimator.errors import InputError

    for codec in (encoding, bulk):
        with pytest.raises(InputError, match=r'imu\.t\[1\] is nan'):
            list(codec.encode_imu(imu, 'base_link'))
