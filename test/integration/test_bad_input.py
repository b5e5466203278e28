"""`fse estimate` on bad bags. Each defect gives either a one-line error naming what is wrong and where
(topic, stamp, key) with its exit code and no output, or a counted, logged repair (in the JSON's
`repairs`) and an estimate that agrees with the clean one. The input bag is never modified."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from flight_state_estimator import bagio, simulate
from flight_state_estimator.bagio import TopicNames
from flight_state_estimator.bagio import messages as m
from flight_state_estimator.core.records import AirDataSeries, FlightRecord, ImuSeries, PoseSeries

NS = 1_000_000_000


@pytest.fixture(scope='module')
def flight():
    return simulate.simulate('xv5_transition', 0, duration=20.0)


@pytest.fixture(scope='module')
def clean(flight, run_fse, tmp_path_factory):
    """The estimate of the clean bag (JSON), to compare the repaired ones with."""
    root = tmp_path_factory.mktemp('clean')
    bagio.write_input_bag(root / 'in', flight.record)
    proc = run_fse(['estimate', root / 'in', '-c', 'xv5_transition', '--json', '-q'])
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def checksum(path: Path) -> str:
    """sha256 over every file of a bag (names and bytes)."""
    h = hashlib.sha256()
    for f in sorted(p for p in ([path] if path.is_file() else path.rglob('*')) if p.is_file()):
        h.update(str(f.relative_to(path.parent)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def estimate(run_fse, bag: Path, out: Path, *sets: str) -> tuple:
    """`fse estimate BAG -o OUT -c xv5_transition --json [--set ...]`; the input must stay unchanged."""
    before = checksum(bag)
    args = ['estimate', bag, '-o', out, '-c', 'xv5_transition', '--json']
    for item in sets:
        args += ['--set', item]
    proc = run_fse(args)
    assert checksum(bag) == before, 'the input bag was modified'
    assert 'Traceback' not in proc.stderr, proc.stderr
    return proc


def assert_one_line_error(proc, out: Path, code: int, pattern: str) -> None:
    assert proc.returncode == code, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith('fse: error: ')]
    assert len(errors) == 1 and proc.stderr.rstrip().endswith(errors[0]), proc.stderr
    assert re.search(pattern, errors[0]), errors[0]
    assert not out.exists(), 'partial output'
    assert not list(out.parent.glob(f'.{out.name}*')), 'temporary output left behind'


def assert_repaired(proc, out: Path, clean: dict, kinds: dict[str, str], tolerance: float = 0.5) -> dict:
    """Exit 0, the output bag readable, each ``{kind: topic}`` repair in the JSON and a warning line,
    and every parameter within ``tolerance`` standard errors of the clean estimate."""
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    found = {(r['kind'], r['topic']): r for r in result['repairs']}
    for kind, topic in kinds.items():
        assert (kind, topic) in found and found[kind, topic]['count'] >= 1, result['repairs']
        detail = found[kind, topic]['detail'].removeprefix(f'{topic}: ')
        assert re.search(rf'fse: warning: .*{re.escape(detail[:60])}', proc.stderr), proc.stderr
    reference = {p['name']: p for p in clean['parameters']}
    for p in result['parameters']:
        if p['free']:
            se = reference[p['name']]['std_error']
            assert abs(p['value'] - reference[p['name']]['value']) < tolerance * se, (p, reference[p['name']])
    assert bagio.read_output(out).odometry.t.size > 0
    return result


def with_imu(record: FlightRecord, keep: np.ndarray | None = None, **changes) -> FlightRecord:
    imu = dataclasses.replace(record.imu, **changes)
    if keep is not None:
        imu = ImuSeries(imu.t[keep], imu.angular_velocity[keep], imu.linear_acceleration[keep])
    return dataclasses.replace(record, imu=imu)


def write(tmp_path: Path, record: FlightRecord, **kw) -> Path:
    bag = tmp_path / 'in'
    bagio.write_input_bag(bag, record, validate=False, **kw)
    return bag


def copy(record: FlightRecord) -> FlightRecord:
    r = record
    imu = ImuSeries(r.imu.t.copy(), r.imu.angular_velocity.copy(), r.imu.linear_acceleration.copy())
    return FlightRecord(imu,
                        PoseSeries(r.pose.t.copy(), r.pose.position.copy(), r.pose.orientation.copy()),
                        AirDataSeries(r.air_data.t.copy(), r.air_data.velocity.copy()))


# ------------------------------------------------------------------------------------ sample defects


def test_nan_and_inf_samples_are_dropped_with_a_warning_naming_topic_and_stamp(flight, clean, run_fse,
                                                                                 tmp_path):
    rec = copy(flight.record)
    rec.imu.angular_velocity[123, 2] = np.nan
    rec.imu.linear_acceleration[1500, 0] = np.inf
    rec.pose.position[7, 0] = np.inf
    out = tmp_path / 'out'
    proc = estimate(run_fse, write(tmp_path, rec), out)
    result = assert_repaired(proc, out, clean, {'non_finite': '/imu'})
    imu = next(r for r in result['repairs'] if r['topic'] == '/imu')
    assert imu['count'] == 2 and imu['first_stamp'] == pytest.approx(rec.imu.t[123])
    assert 'angular_velocity.z is nan' in imu['detail']
    assert re.search(r'fse: warning: /pose: non_finite: 1 samples .* position\.x is inf', proc.stderr)


def test_nan_in_many_samples_is_an_error(flight, run_fse, tmp_path):
    rec = copy(flight.record)
    rec.imu.angular_velocity[100:2000:10, 0] = np.nan  # 190 of 2001: a broken recording
    out = tmp_path / 'out'
    proc = estimate(run_fse, write(tmp_path, rec), out)
    assert_one_line_error(proc, out, 3, r'/imu: 190 of 2001 samples \(9\.5%\) are bad \(190 non finite '
                                        r'from stamp 1700000005\.000000 s\); more than '
                                        r'input\.max_bad_fraction \(1%\)')
    proc = estimate(run_fse, write(tmp_path, rec, overwrite=True), out, 'input.max_bad_fraction=0.1')
    assert proc.returncode == 0, proc.stderr  # allowed explicitly


def test_stamps_going_backwards_and_repeated_are_sorted_and_dropped(flight, clean, run_fse, tmp_path):
    rec = copy(flight.record)
    rec.imu.t[300] = rec.imu.t[299]  # a repeated stamp
    for a in (rec.pose.t, rec.pose.position, rec.pose.orientation):
        a[[50, 51]] = a[[51, 50]]  # a pose sample recorded late
    bag, out = tmp_path / 'in', tmp_path / 'out'
    write_recorded(bag, rec, lambda key, t: m.seconds_to_ns(t[0]) + np.arange(t.size))  # in arrival order
    proc = estimate(run_fse, bag, out)
    assert_repaired(proc, out, clean, {'duplicate': '/imu', 'out_of_order': '/pose'})


def test_pervasive_duplicate_stamps_are_an_error(flight, run_fse, tmp_path):
    rec = copy(flight.record)
    rec.imu.t[1:101:2] = rec.imu.t[0:100:2]  # 50 repeated stamps
    out = tmp_path / 'out'
    proc = estimate(run_fse, write(tmp_path, rec), out)
    assert_one_line_error(proc, out, 3,
                          r'/imu: 50 of 2001 samples .*\(50 duplicate from stamp 1700000004\.0+ s\)')


def test_saturated_imu_samples_are_treated_as_gaps(flight, clean, run_fse, tmp_path):
    rec = copy(flight.record)
    rec.imu.angular_velocity[1000:1004, 1] = 0.35  # 40 ms clipped at a 20 deg/s gyro's full scale
    bag, out = write(tmp_path, rec), tmp_path / 'out'
    proc = estimate(run_fse, bag, out, 'imu.gyro_range=0.349')
    assert_repaired(proc, out, clean, {'saturated': '/imu'})
    rec.imu.angular_velocity[1000:1080, 1] = 0.35  # 0.8 s clipped: too long to bridge
    bag, out = write(tmp_path, rec, overwrite=True), tmp_path / 'out2'
    proc = estimate(run_fse, bag, out, 'imu.gyro_range=0.349')
    assert_one_line_error(proc, out, 3, r'/imu: IMU gap of 0\.810000 s from stamp 1700000013\.990000 s to '
                                        r'1700000014\.800000 s .* longer than imu\.max_bridge')
    proc = estimate(run_fse, bag, out, 'imu.gyro_range=0.349', 'imu.gap_policy=split')
    assert proc.returncode == 0 and 'split' in {r['kind'] for r in json.loads(proc.stdout)['repairs']}


def test_imu_gaps_are_bridged_refused_or_split_as_configured(flight, clean, run_fse, tmp_path):
    keep = np.ones(flight.record.imu.t.size, bool)
    keep[800:830] = False  # 0.31 s without IMU samples, from 12.0 s
    bag, out = write(tmp_path, with_imu(flight.record, keep)), tmp_path / 'out'
    proc = estimate(run_fse, bag, out)
    result = assert_repaired(proc, out, clean, {'gap_bridged': '/imu'}, tolerance=1.0)
    assert '1700000011.990000 s to 1700000012.300000 s (0.310000 s)' in result['repairs'][0]['detail']
    assert bagio.read_output(out).odometry.t.size == flight.record.imu.t.size  # bridged at 100 Hz
    shutil.rmtree(out)
    proc = estimate(run_fse, bag, out, 'imu.gap_policy=error')
    assert_one_line_error(proc, out, 3, r'^fse: error: /imu: IMU gap of 0\.310000 s from stamp '
                                        r'1700000011\.990000 s to 1700000012\.300000 s .*gap_policy is error')
    proc = estimate(run_fse, bag, out, 'imu.gap_policy=split')
    assert proc.returncode == 0, proc.stderr
    (split,) = json.loads(proc.stdout)['repairs']
    assert split['kind'] == 'split'
    assert 'longest gap-free part 1700000012.300000 s to 1700000024.000000 s' in split['detail']
    assert bagio.read_output(out).odometry.t[0] == pytest.approx(1700000012.3)


def test_a_clock_jump_is_named_and_split_on_request(flight, run_fse, tmp_path):
    rec = copy(flight.record)
    for series in (rec.imu, rec.pose, rec.air_data):
        series.t[series.t >= 1700000018.0] -= 30.0  # the clock set back by 30 s at 14 s, recorded in order
    bag = tmp_path / 'in'
    write_recorded(bag, rec, lambda key, t: 1700000004 * NS + np.arange(t.size) * (10_000_000 if key == 'imu'
                                                                                    else 50_000_000))
    out = tmp_path / 'out'
    proc = estimate(run_fse, bag, out)
    assert_one_line_error(proc, out, 3, r'/imu: clock jump: header stamp 1699999988\.000000 s \(index 1400\) '
                                        r'is 29\.99\d+ s behind .*imu\.gap_policy: split')
    proc = estimate(run_fse, bag, out, 'imu.gap_policy=split')
    assert proc.returncode == 0, proc.stderr
    assert {r['kind'] for r in json.loads(proc.stdout)['repairs']} == {'clock_jump'}
    assert bagio.read_output(out).odometry.t[-1] == pytest.approx(1700000017.99)


def test_a_measured_source_without_samples_in_the_window_is_named(flight, run_fse, tmp_path):
    rec = copy(flight.record)
    rec.pose.t += 100.0  # pose on another clock
    out = tmp_path / 'out'
    proc = estimate(run_fse, write(tmp_path, rec), out)
    assert_one_line_error(proc, out, 3, r'/pose: no samples inside the estimated IMU window 1700000004\.0+ s '
                                        r'to 1700000024\.0+ s \(its 400 samples span 1700000104')


def test_header_stamps_far_from_record_times_warn_and_record_times_can_be_used(flight, clean, run_fse,
                                                                               tmp_path):
    rec = copy(flight.record)
    rec.pose.t -= 100.0  # the pose source stamps on a clock 100 s behind; recorded on time
    bag = tmp_path / 'in'
    write_recorded(bag, rec, lambda key, t: m.seconds_to_ns(t + (100.0 if key == 'pose' else 0.0)))
    out = tmp_path / 'out'
    proc = estimate(run_fse, bag, out)
    assert_one_line_error(proc, out, 3, r'/pose: no samples inside the estimated IMU window')
    assert re.search(r'fse: warning: /pose: stamp_offset: header stamps differ from the record times by '
                     r'-100\.0+ s \(median', proc.stderr), proc.stderr
    proc = estimate(run_fse, bag, out, 'input.use_record_times=true')
    assert_repaired(proc, out, clean, {'record_times': '/pose'})


def test_an_imu_rate_that_changes_mid_flight_needs_no_repair(flight, clean, run_fse, tmp_path):
    keep = np.ones(flight.record.imu.t.size, bool)
    keep[1000::2] = False  # 100 Hz, then 50 Hz from 14 s
    out = tmp_path / 'out'
    proc = estimate(run_fse, write(tmp_path, with_imu(flight.record, keep)), out, 'imu.gap_policy=error')
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result['repairs'] == []
    reference = {p['name']: p for p in clean['parameters']}
    for p in result['parameters']:
        if p['free']:
            ref = reference[p['name']]
            assert abs(p['value'] - ref['value']) < 0.5 * ref['std_error'], p


# --------------------------------------------------------------------------------------- bag defects


def write_recorded(path: Path, record: FlightRecord, record_ns, storage: str = 'mcap') -> None:
    """A bag whose record times are ``record_ns(key, t)`` (int ns) instead of the header stamps."""
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    streams = [('imu', '/imu', m.IMU, record.imu.t, m.encode_imu(record.imu, 'base_link')),
               ('pose', '/pose', m.POSE_STAMPED, record.pose.t, m.encode_pose(record.pose, 'map')),
               ('air_data', '/air_data', m.VECTOR3_STAMPED, record.air_data.t,
                m.encode_vector3(record.air_data.t, record.air_data.velocity, 'base_link'))]
    messages = []
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        for key, topic, msgtype, t, encoded in streams:
            conn = writer.add_connection(topic, msgtype, typestore=m.TYPESTORE)
            stamps = record_ns(key, t)
            messages += [(int(ns), i, conn, raw) for i, (ns, (_, raw)) in enumerate(zip(stamps, encoded))]
        for ns, _, conn, raw in sorted(messages, key=lambda x: x[0]):
            writer.write(conn, ns, raw)


@pytest.fixture
def long_bag(xv5_bag, tmp_path):
    """A copy of the 40-s simulated XV-5 bag (more than one mcap chunk) without its truth file."""
    bag = tmp_path / 'in'
    shutil.copytree(xv5_bag, bag)
    return bag


def test_a_truncated_mcap_is_read_up_to_its_last_complete_chunk(long_bag, run_fse, tmp_path):
    storage = next(long_bag.glob('*.mcap'))
    with storage.open('r+b') as fh:
        fh.truncate(int(storage.stat().st_size * 0.8))
    out = tmp_path / 'out'
    proc = estimate(run_fse, long_bag, out)
    assert proc.returncode == 0, proc.stderr
    assert re.search(r'fse: warning: .*xv5\.mcap: the \.mcap file has no footer \(truncated, or still being '
                     r'recorded\): read its 1 complete chunks', proc.stderr), proc.stderr
    assert [r['kind'] for r in json.loads(proc.stdout)['repairs']] == ['mcap_salvaged']
    t = bagio.read_output(out).odometry.t
    assert 15.0 < t[-1] - t[0] < 32.0  # the first chunk of the 40-s flight


def test_an_mcap_cut_before_its_first_chunk_is_an_error(long_bag, run_fse, tmp_path):
    storage = next(long_bag.glob('*.mcap'))
    with storage.open('r+b') as fh:
        fh.truncate(int(storage.stat().st_size * 0.3))
    out = tmp_path / 'out'
    assert_one_line_error(estimate(run_fse, long_bag, out), out, 4,
                          r'xv5\.mcap: the \.mcap file ends after \d+ bytes without its footer and holds no '
                          r'complete chunk')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_corrupt_bag_is_one_line_naming_the_file(flight, run_fse, tmp_path, storage):
    bag = write(tmp_path, flight.record, storage=storage)
    data = next(f for f in bag.iterdir() if f.suffix in ('.mcap', '.db3'))
    with data.open('r+b') as fh:
        fh.seek(data.stat().st_size // 2)
        fh.write(b'\xff' * 4096)
    out = tmp_path / 'out'
    assert_one_line_error(estimate(run_fse, bag, out), out, 4, rf'Reading {re.escape(str(bag))}: ')


def test_a_truncated_sqlite3_bag_is_one_line_naming_the_file(flight, run_fse, tmp_path):
    bag = write(tmp_path, flight.record, storage='sqlite3')
    data = next(bag.glob('*.db3'))
    with data.open('r+b') as fh:
        fh.truncate(data.stat().st_size // 2)
    out = tmp_path / 'out'
    assert_one_line_error(estimate(run_fse, bag, out), out, 4,
                          rf'Reading {re.escape(str(bag))}: .*malformed.*sqlite3 FILE \.recover')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_bag_still_being_recorded_is_read_from_its_storage_file(flight, clean, run_fse, tmp_path, storage):
    bag = write(tmp_path, flight.record, storage=storage)
    (bag / 'metadata.yaml').unlink()  # rosbag2 writes it when the recording ends
    out = tmp_path / 'out'
    proc = estimate(run_fse, bag, out)
    assert_repaired(proc, out, clean, {'no_metadata': 'bag'}, tolerance=1e-6)
    assert re.search(r'no metadata\.yaml \(still being recorded, .*\): reading in\.(mcap|db3) directly',
                     proc.stderr)


def test_a_missing_topic_suggests_the_topic_of_that_type(flight, run_fse, tmp_path):
    bag = tmp_path / 'in'
    bagio.write_input_bag(bag, flight.record, topics=TopicNames(imu='/vn100/imu'))
    out = tmp_path / 'out'
    assert_one_line_error(estimate(run_fse, bag, out), out, 3,
                          r'required topic /imu \(sensor_msgs/msg/Imu\) not in the bag; did you mean '
                          r'/vn100/imu \(of type sensor_msgs/msg/Imu: topics\.imu:=/vn100/imu\)\?')


def test_wrong_message_type_is_named(flight, run_fse, tmp_path):
    bag = tmp_path / 'in'
    # The air data written on the pose topic: a Vector3Stamped where a PoseStamped is expected.
    rec = dataclasses.replace(flight.record, pose=None)
    bagio.write_input_bag(bag, rec, topics=TopicNames(air_data='/pose'))
    out = tmp_path / 'out'
    assert_one_line_error(estimate(run_fse, bag, out), out, 3,
                          r'topic /pose has type geometry_msgs/msg/Vector3Stamped, expected '
                          r'geometry_msgs/msg/PoseStamped')


@pytest.mark.parametrize('samples', [0, 1])
def test_empty_and_single_sample_bags_say_so(flight, run_fse, tmp_path, samples):
    rec = with_imu(flight.record, np.arange(samples))
    out = tmp_path / 'out'
    expected = r'topic /imu is present but has 0 messages' if samples == 0 else r'imu: 1 samples; at least 10'
    assert_one_line_error(estimate(run_fse, write(tmp_path, rec), out), out, 3, expected)


def test_unreadable_file_is_named(run_fse, tmp_path):
    bag = tmp_path / 'broken.mcap'
    bag.write_bytes(b'\x89MCAP0\r\n' + b'\x00' * 64)
    out = tmp_path / 'out'
    assert_one_line_error(estimate(run_fse, bag, out), out, 4, re.escape(str(bag)))


# ------------------------------------------------------------------------------------------- config


@pytest.mark.parametrize(('where', 'text', 'pattern'), [
    ('file', 'imu:\n      gap_polcy: split',
     r"c\.yaml: unknown key 'imu\.gap_polcy' \(did you mean 'imu\.gap_policy'\?\)"),
    ('file', 'input:\n      max_bad_fraction: lots',
     r"'input\.max_bad_fraction' must be a number >= 0, got 'lots'"),
    ('set', 'imu.gap_policy=sometimes', r"--set: 'imu\.gap_policy' must be one of bridge, error, split"),
    ('set', 'input.clock_jmp=2',
     r"--set: unknown key 'input\.clock_jmp' \(did you mean 'input\.clock_jump'\?\)"),
    ('set', 'imu.gyro_range=[1,2]', r"--set: 'imu\.gyro_range' must be a number >= 0, got \[1, 2\]"),
])
def test_bad_config_is_one_line_naming_the_key(xv5_bag, run_fse, tmp_path, where, text, pattern):
    args = ['estimate', xv5_bag, '-o', tmp_path / 'out']
    if where == 'file':
        path = tmp_path / 'c.yaml'
        path.write_text(f'estimator:\n  ros__parameters:\n    pose:\n      position_sigma: [0.6, 0.6, 0.6]\n'
                        f'    {text}\n')
        args += ['-c', path]
    else:
        args += ['-c', 'xv5_transition', '--set', text]
    proc = run_fse(args)
    assert_one_line_error(proc, tmp_path / 'out', 2, pattern)


@pytest.fixture(scope='module')
def sources_flight():
    return simulate.simulate('multi_source', 0, duration=40.0)


def test_bad_samples_of_additional_sources_are_repaired_like_the_contract_topics(sources_flight, run_fse,
                                                                                 tmp_path):
    """A NaN radar range, an infinite baro pressure and a repeated altimeter stamp: each sample is
    dropped, named in a warning and the JSON's repairs, and the estimate agrees with the clean one."""
    record = sources_flight.record
    clean_bag = tmp_path / 'clean'
    bagio.write_input_bag(clean_bag, record)
    proc = run_fse(['estimate', clean_bag, '-c', 'multi_source', '--json', '-q'])
    assert proc.returncode == 0, proc.stderr
    clean = json.loads(proc.stdout)
    sources = []
    for s in record.sources:
        t, data = s.t.copy(), {k: v.copy() for k, v in s.data.items()}
        if s.name == 'radar_a':
            data['range'][11] = np.nan
        if s.name == 'baro':
            data['fluid_pressure'][20] = np.inf
        if s.name == 'radalt':
            t[31] = t[30]
        sources.append(dataclasses.replace(s, t=t, data=data))
    bag = write(tmp_path, dataclasses.replace(record, sources=tuple(sources)))
    out = tmp_path / 'out'
    before = checksum(bag)
    proc = run_fse(['estimate', bag, '-o', out, '-c', 'multi_source', '--json'])
    assert checksum(bag) == before and 'Traceback' not in proc.stderr, proc.stderr
    result = assert_repaired(proc, out, clean, {'non_finite': '/radar_a', 'duplicate': '/radalt'})
    assert ('non_finite', '/baro') in {(r['kind'], r['topic']) for r in result['repairs']}
    radar = next(r for r in result['repairs'] if r['topic'] == '/radar_a')
    assert radar['count'] == 1 and 'range is nan' in radar['detail']
