"""`fse estimate` on bad bags. Each defect gives either a one-line error naming what is wrong and where
(topic, stamp, key) with its exit code and no output, or a counted, logged repair (in the JSON's
`repairs`) and an estimate that agrees with the clean one. The input bag is never modified."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from flight_state_estimator import bagio
from flight_state_estimator.bagio import messages as m
from flight_state_estimator.bagio.encoding import encode_imu, encode_pose, encode_vector3
from flight_state_estimator.bagio.stamps import seconds_to_ns
from flight_state_estimator.core.records import AirDataSeries, FlightRecord, ImuSeries, PoseSeries
from flight_state_estimator.params.names import FrameNames, TopicNames
from flight_state_estimator.sim import flight as simulate
from flight_state_estimator.sim.truth import truth_path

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
    write_recorded(bag, rec, lambda key, t: seconds_to_ns(t[0]) + np.arange(t.size))  # in arrival order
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
    write_recorded(bag, rec, lambda key, t: seconds_to_ns(t + (100.0 if key == 'pose' else 0.0)))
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
    streams = [('imu', '/imu', m.IMU, record.imu.t, encode_imu(record.imu, 'base_link')),
               ('pose', '/pose', m.POSE_STAMPED, record.pose.t, encode_pose(record.pose, 'map')),
               ('air_data', '/air_data', m.VECTOR3_STAMPED, record.air_data.t,
                encode_vector3(record.air_data.t, record.air_data.velocity, 'base_link'))]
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


# ============================================================================ issue 15: never lose a flight
#
# Each case: the inputs byte-identical after, no traceback, no partial or foreign output, and (for an
# error) one line under 300 characters naming the topic, key or path at fault.


ROOT = Path(__file__).resolve().parents[2]


def source_env(**extra: str) -> dict[str, str]:
    """The environment of a subprocess that runs this checkout's package (as the run_fse fixture's)."""
    paths = filter(None, [str(ROOT), os.environ.get('PYTHONPATH')])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(paths))
    return {**env, **extra}


def tree(path: Path) -> dict[str, str]:
    """Every file below ``path`` (names relative to it) -> sha256: what must stay as it was."""
    return {str(f.relative_to(path)): hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(path.rglob('*')) if f.is_file()}


def error_line(proc, code: int, pattern: str) -> str:
    """The one error line of a refused run: exit code, under 300 characters, matching ``pattern``."""
    assert proc.returncode == code, proc.stderr
    assert 'Traceback' not in proc.stderr, proc.stderr
    (line,) = [line for line in proc.stderr.splitlines() if line.startswith('fse: error: ')]
    assert len(line) < 300 and re.search(pattern, line), line
    return line


@pytest.fixture(scope='module')
def short_bag(flight, tmp_path_factory):
    """The 20-s simulated XV-5 flight as a bag with its truth file, written once."""
    path = tmp_path_factory.mktemp('short') / 'xv5'
    simulate.write_simulation(path, flight)
    return path


@pytest.fixture
def room(short_bag, tmp_path):
    """tmp_path/xv5: a copy of the 20-s simulated bag, with its truth file."""
    shutil.copytree(short_bag, tmp_path / 'xv5')
    shutil.copy(truth_path(short_bag), truth_path(tmp_path / 'xv5'))
    return tmp_path


def run_in_process(argv: list[str], capsys, monkeypatch) -> object:
    """`fse ARGV` in this process (for refusals that end before any work: no subprocess to start), as a
    CompletedProcess-like object; the signal handlers of the CLI are left out (they are pytest's here)."""
    from types import SimpleNamespace

    from flight_state_estimator import cli, outputs

    monkeypatch.setattr(outputs, 'handle_termination', lambda: None)
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return SimpleNamespace(returncode=code, stdout=captured.out, stderr=captured.err)


# (arguments of fse estimate, cwd below the room, exit code, what the error line says)
REFUSED = [
    ('flight1/bag -o flight1 --overwrite', '.', 4, r'fse: error: flight1: the output bag contains the input '
                                                   r'flight1/bag'),
    ('bag -o . --overwrite', 'flight1', 4, r'fse: error: \.: the output bag contains the input bag'),
    ('xv5 -o xv5/xv5.mcap --overwrite', '.', 4, r'xv5/xv5\.mcap: the output bag is inside the input xv5'),
    ('xv5 -o xv5/estimate', '.', 4, r'xv5/estimate: the output bag is inside the input xv5'),
    ('xv5 -o out/e --report xv5/report.html', '.', 4, r'xv5/report\.html: the report is inside the input'),
    ('xv5 -o xv5.truth.npz --overwrite', '.', 4, r'xv5\.truth\.npz: the output bag is the input xv5\.truth'),
    ('xv5 -o out/r_files --report out/r.html --overwrite', '.', 2,
     r"out/r_files: the output bag is the report's figure folder out/r_files of the same run"),
    ('xv5 -o foreign --overwrite', '.', 4, r'foreign: exists and was not written by flight_state_estimator'),
    ('xv5 -o out/e --report foreign.html --overwrite', '.', 4, r'foreign\.html: exists and was not written'),
    ('xv5 -o link/estimate --overwrite', '.', 4, r'link/estimate: the output bag is inside the input xv5;'),
]


@pytest.mark.parametrize(('args', 'cwd', 'code', 'pattern'), REFUSED, ids=[r[0] for r in REFUSED])
def test_outputs_that_would_touch_an_input_or_each_other_are_refused_before_any_work(
        room, capsys, monkeypatch, args, cwd, code, pattern):
    (room / 'flight1').mkdir()
    shutil.copytree(room / 'xv5', room / 'flight1' / 'bag')
    (room / 'flight1' / 'notes.txt').write_text('the flight test card')
    (room / 'out').mkdir()
    (room / 'foreign').mkdir()
    (room / 'foreign' / 'data.csv').write_text('1,2,3')
    (room / 'foreign.html').write_text('<html>someone else</html>')
    (room / 'link').symlink_to(room / 'xv5')
    before = tree(room)
    monkeypatch.chdir(room / cwd)
    proc = run_in_process(['estimate', *args.split(), '-c', 'xv5_transition'], capsys, monkeypatch)
    error_line(proc, code, pattern)
    assert tree(room) == before, 'something was written, moved or deleted'
    assert 'reading' not in proc.stderr  # refused before any work


def test_a_fleet_whose_input_is_another_inputs_output_is_refused(room, capsys, monkeypatch):
    logs = room / 'logs'
    logs.mkdir()
    shutil.copytree(room / 'xv5', logs / 'a')
    shutil.copytree(room / 'xv5', logs / 'a_estimate')  # an input, and a's output
    before = tree(room)
    proc = run_in_process(['estimate', logs / 'a', logs / 'a_estimate', '-o', logs, '-c', 'xv5_transition',
                           '--overwrite'], capsys, monkeypatch)
    error_line(proc, 4, r'a_estimate: the output bag is the input .*a_estimate')
    assert tree(room) == before


def test_two_runs_on_one_output_cannot_both_claim_it(room, run_fse):
    first = stalled_run(room)  # holds out/ while it writes it
    try:
        wait_staged(first)
        proc = run_fse(['estimate', 'xv5', '-o', 'out', '-c', 'xv5_transition', '--storage', 'sqlite3'],
                       cwd=room)
        error_line(proc, 4, rf'out: another run is writing this output bag \(locked by process {first.pid}\)')
    finally:
        first.terminate()
        assert first.wait(timeout=30) == 143
    assert sorted(p.name for p in room.iterdir()) == ['xv5', 'xv5.truth.npz']  # neither wrote anything


#: Runs `fse` with the bag writer stalled after it wrote the bag into its temporary (so a signal lands
#: while the output is being written) and the report's PNG writer failing when FSE_FAIL_REPORT is set.
STALLED = '''
import os, sys, time
from flight_state_estimator import cli
from flight_state_estimator.bagio import mcap_bulk
from flight_state_estimator.report import writer
real = mcap_bulk.write_bag
def stalled(directory, *args, **kwargs):
    real(directory, *args, **kwargs)
    print(f'STAGED {directory}', file=sys.stderr, flush=True)
    if not os.environ.get('FSE_FAIL_REPORT'):
        time.sleep(120)
def full_disk(fig):
    raise OSError(28, 'No space left on device')
mcap_bulk.write_bag = stalled
if os.environ.get('FSE_FAIL_REPORT'):
    writer._png = full_disk
sys.exit(cli.main(sys.argv[1:]))
'''


def stalled_run(room: Path, *args: str, **env: str) -> subprocess.Popen:
    argv = [sys.executable, '-c', STALLED, 'estimate', 'xv5', '-o', 'out', '-c', 'xv5_transition', '-q',
            '--set', 'solver.max_iterations=2', *args]  # what is written does not matter here: be quick
    return subprocess.Popen(argv, cwd=room, env=source_env(**env), text=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)


def wait_staged(proc: subprocess.Popen) -> str:
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if line.startswith('STAGED '):
            return line.split(' ', 1)[1].strip()
    raise AssertionError(''.join(lines))


def test_sigterm_while_the_bag_is_written_removes_every_temporary(room):
    signum = signal.SIGTERM
    before = tree(room / 'xv5')
    proc = stalled_run(room)
    staged = Path(wait_staged(proc))
    assert staged.is_dir() and staged.parent.name.startswith('.out.fse-')
    proc.send_signal(signum)
    err = proc.stderr.read()
    assert proc.wait(timeout=30) == 143, err
    assert 'Traceback' not in err
    assert err.strip().splitlines()[-1] == 'fse: terminated by SIGTERM: stopped, nothing written'
    assert sorted(p.name for p in room.iterdir()) == ['xv5', 'xv5.truth.npz']  # no bag, temporary or lock
    assert tree(room / 'xv5') == before


def test_after_a_sigkill_the_next_run_removes_what_was_left(room, run_fse):
    proc = stalled_run(room)
    wait_staged(proc)
    proc.kill()
    proc.wait(timeout=30)
    left = sorted(p.name for p in room.iterdir() if p.name.startswith('.out.'))
    left.remove('.out.fse-lock')  # its lock file: no longer locked, its process is gone
    assert len(left) == 1 and left[0].startswith('.out.fse-') and left[0].endswith('.partial')
    assert not (room / 'out').exists()
    proc = run_fse(['estimate', 'xv5', '-o', 'out', '-c', 'xv5_transition', '--set',
                    'solver.max_iterations=2'], cwd=room)
    assert proc.returncode == 6, proc.stderr  # not converged in 2 iterations: written all the same
    assert re.search(rf'fse: warning: out: removed .*{re.escape(left[0])}, a temporary left by an '
                     'interrupted run', proc.stderr), proc.stderr
    assert sorted(p.name for p in room.iterdir()) == ['out', 'xv5', 'xv5.truth.npz']


def test_bag_and_report_are_written_both_or_neither(room):
    proc = stalled_run(room, '--report', 'report.html', FSE_FAIL_REPORT='1')
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == 4, err
    (line,) = [x for x in err.splitlines() if x.startswith('fse: error: ')]
    assert re.match(r'fse: error: Writing report\.html: \[Errno 28\] No space left on device', line), line
    assert sorted(p.name for p in room.iterdir()) == ['xv5', 'xv5.truth.npz']  # the complete bag went too


# -------------------------------------------------------------------------- reads compared with the listing


def relisted(bag: Path, topic: str, count: int) -> None:
    """Make the bag's metadata.yaml list ``count`` messages of ``topic`` (what a damaged file then lacks)."""
    import yaml

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    for t in meta['rosbag2_bagfile_information']['topics_with_message_count']:
        if t['topic_metadata']['name'] == topic:
            t['message_count'] = count
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))


def cut_last_chunk(bag: Path, message: int = 100) -> None:
    """Nine bytes changed in the last chunk: one Message record's length made to run to the chunk's end,
    so rosbags skips every message after it, silently."""
    import struct

    from flight_state_estimator.bagio import mcap_bulk

    path = next(bag.glob('*.mcap'))
    last = mcap_bulk.read_summary(path).chunks[-1]
    data = bytearray(path.read_bytes())
    pos = last.offset + 9 + 28
    pos += 4 + struct.unpack_from('<I', data, pos)[0]
    end = pos + 8 + struct.unpack_from('<Q', data, pos)[0]
    pos += 8
    seen = 0
    while pos < end:
        opcode, length = data[pos], struct.unpack_from('<Q', data, pos + 1)[0]
        seen += opcode == 0x05
        if seen == message:
            struct.pack_into('<Q', data, pos + 1, end - pos - 9 - 100)
            break
        pos += 9 + length
    path.write_bytes(bytes(data))


def test_a_damaged_mcap_that_reads_short_is_refused_by_estimate_info_and_replay(long_bag, capsys,
                                                                                monkeypatch):
    room = long_bag.parent
    cut_last_chunk(long_bag)  # the 40-s flight: its second chunk
    before = tree(room)
    monkeypatch.chdir(room)
    pattern = (r'in: topic /(imu|air_data|pose): only \d+ of the \d+ messages the bag lists could be read '
               r'\(\d+(\.\d+)?% lost; the largest stretch without it: record times .* s to .* s\), more than '
               r'input\.max_bad_fraction \(1%\)')
    proc = run_in_process(['info', 'in'], capsys, monkeypatch)
    error_line(proc, 4, pattern)
    assert re.search(r'/imu +sensor_msgs/msg/Imu +2734 of 4001 listed', proc.stdout), proc.stdout
    error_line(run_in_process(['info', 'in', '--config-skeleton'], capsys, monkeypatch), 4, pattern)
    error_line(run_in_process(['replay', 'in', '--delay', '0', '--no-clock'], capsys, monkeypatch), 4,
               pattern)
    proc = run_in_process(['estimate', 'in', '-o', 'out', '-c', 'xv5_transition'], capsys, monkeypatch)
    error_line(proc, 4, r'in: (topic /\w+: only \d+ of the \d+|CDR message size mismatch)')
    proc = run_in_process(['estimate', 'in', '-o', 'out'], capsys, monkeypatch)  # no config: generated
    error_line(proc, 4, pattern)
    assert tree(room) == before


def test_a_few_messages_short_is_a_counted_repair_and_many_an_error(flight, clean, run_fse, capsys,
                                                                     monkeypatch, tmp_path):
    bag = write(tmp_path, flight.record)
    relisted(bag, '/imu', 2010)  # 9 of 2010 missing: 0.45 %
    out = tmp_path / 'out'
    proc = estimate(run_fse, bag, out)
    result = assert_repaired(proc, out, clean, {'unread': '/imu'}, tolerance=1e-6)
    unread = next(r for r in result['repairs'] if r['kind'] == 'unread')
    assert unread['count'] == 9
    assert '9 of the 2010 messages the bag lists could not be read' in unread['detail']
    relisted(bag, '/pose', 800)  # half of /pose
    out2 = tmp_path / 'out2'
    proc = run_in_process(['estimate', bag, '-o', out2, '-c', 'xv5_transition'], capsys, monkeypatch)
    assert_one_line_error(proc, out2, 4, r'/pose: only 400 of the 800 messages the bag lists could be read '
                                         r'\(50% lost')


def test_a_sqlite3_row_of_text_is_counted_as_unread_not_a_traceback(flight, tmp_path):
    import sqlite3

    bag = write(tmp_path, flight.record, storage='sqlite3')
    with sqlite3.connect(next(bag.glob('*.db3'))) as db:
        db.execute("update messages set data = 'not bytes' where id = 10")  # was: TypeError
    before = checksum(bag)
    record = bagio.read_flight(bag, need_pose=True, need_air_data=True, check=False)
    (unread,) = [r for r in record.repairs if r.kind == 'unread']
    assert unread.count == 1  # row 10: the order rosbags wrote them in (an /air_data message)
    info = bagio.describe_bag(bag)
    topic = info.topic(unread.topic)
    assert (topic.count, topic.listed) == (topic.listed - 1, topic.listed) and not info.refused
    assert checksum(bag) == before


def test_types_swapped_in_metadata_name_the_topic(room, capsys, monkeypatch):
    meta = room / 'xv5' / 'metadata.yaml'
    text = meta.read_text()
    meta.write_text(text.replace('type: sensor_msgs/msg/Imu', 'type: X').replace(
        'type: geometry_msgs/msg/PoseStamped', 'type: sensor_msgs/msg/Imu').replace(
        'type: X', 'type: geometry_msgs/msg/PoseStamped'))
    monkeypatch.chdir(room)
    error_line(run_in_process(['info', 'xv5'], capsys, monkeypatch), 4,
               r'topic /imu: metadata\.yaml lists its type as geometry_msgs/msg/PoseStamped, but its '
               r'type_description_hash is the hash of sensor_msgs/msg/Imu')


# ---------------------------------------------------------------------------- physical plausibility


def test_implausible_samples_are_repaired_and_never_reach_the_outputs(flight, clean, run_fse, tmp_path):
    rec = copy(flight.record)
    rec.air_data.velocity[[50, 150, 250]] = 1e30  # three air-data samples at 1e30
    rec.pose.position[200, 0] += 10_000.0  # one /pose sample 10 km off
    rec.imu.linear_acceleration[1200, 2] = 1e6  # a 1e6 spike in the IMU
    out = tmp_path / 'out'
    proc = estimate(run_fse, write(tmp_path, rec), out)
    result = assert_repaired(proc, out, clean, {'implausible': '/air_data', 'outlier': '/pose'})
    assert ('implausible', '/imu') in {(r['kind'], r['topic']) for r in result['repairs']}
    wind = bagio.read_output(out).wind
    assert np.all(np.isfinite(wind.velocity)) and np.abs(wind.velocity).max() < 50.0  # was 8.6e29 m/s


@pytest.mark.parametrize(('change', 'pattern'), [
    ('imu_1hz', r'topic /imu \(frame_id base_link\): 1 Hz is too slow for the dynamics of this flight: .*'
                r'record the IMU at \d+ Hz or more'),
    ('frd', r'topic /imu \(frame_id imu_link\): the specific force points down \(mean z -\d+\.\d+ m/s\^2.*'
            r'FRD \(PX4\) read as FLU'),
    ('year_2100', r'/imu: 2001 of 2001 samples \(100%\) are bad \(2001 stamp out of range from stamp'),
    ('negative', r'/imu: 500 of 2001 samples \(25%\) are bad \(500 stamp out of range'),  # -5 s .. 15 s
])
def test_an_imu_that_does_not_fit_physics_is_refused_before_the_solver(flight, capsys, monkeypatch, tmp_path,
                                                                       change, pattern):
    rec = copy(flight.record)
    frames = FrameNames()
    bag = tmp_path / 'in'
    if change == 'imu_1hz':
        rec = with_imu(rec, np.arange(0, rec.imu.t.size, 100))
    elif change == 'frd':
        rec.imu.linear_acceleration[:, 1:] *= -1
        rec.imu.angular_velocity[:, 1:] *= -1
        frames = FrameNames(base_link='imu_link')
    if change in ('year_2100', 'negative'):  # seconds no int32 ROS time holds, as a recorder wraps them
        write_imu_seconds(bag, rec, 4_102_444_800 if change == 'year_2100' else -5)
    else:
        bagio.write_input_bag(bag, rec, validate=False, frames=frames)
    out = tmp_path / 'out'
    before = checksum(bag)
    proc = run_in_process(['estimate', bag, '-o', out, '-c', 'xv5_transition'], capsys, monkeypatch)
    assert checksum(bag) == before
    assert_one_line_error(proc, out, 3, pattern)
    assert 'iteration' not in proc.stderr  # refused before the solver, naming the topic


def write_imu_seconds(path: Path, record: FlightRecord, first_sec: int) -> None:
    """An mcap bag whose /imu header seconds start at ``first_sec`` (stored as int32, wrapping), the other
    topics and the record times as simulated."""
    import struct

    offset = first_sec - int(record.imu.t[0])
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        streams = [('/imu', m.IMU, encode_imu(record.imu, 'base_link')),
                   ('/pose', m.POSE_STAMPED, encode_pose(record.pose, 'map'))]
        messages = []
        for topic, msgtype, encoded in streams:
            conn = writer.add_connection(topic, msgtype, typestore=m.TYPESTORE)
            for ns, raw in encoded:
                raw = bytearray(raw)
                if topic == '/imu':
                    sec = struct.unpack_from('<i', raw, 4)[0] + offset
                    struct.pack_into('<i', raw, 4, (sec + 2**31) % 2**32 - 2**31)
                messages.append((ns, conn, bytes(raw)))
        for ns, conn, raw in sorted(messages, key=lambda x: x[0]):
            writer.write(conn, ns, raw)


# --------------------------------------------------------------------------------------- fse report


def rewritten(source: Path, target: Path, change) -> Path:
    """A copy of an output bag with its /fse/parameters message changed by ``change(msg)`` (or, with
    change None, without any /fse/odometry message)."""
    topics = bagio.bag_topics(source).topics
    with Writer(target, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {name: writer.add_connection(name, msgtype, typestore=m.TYPESTORE)
                 for name, (msgtype, _) in topics.items()}
        for msg in bagio.raw_messages(source):
            data = msg.data
            if msg.topic == '/fse/odometry' and change is None:
                continue
            if msg.topic == '/fse/parameters' and change is not None:
                decoded = m.TYPESTORE.deserialize_cdr(bytes(data), msg.msgtype)
                change(decoded)
                data = m.TYPESTORE.serialize_cdr(decoded, msg.msgtype)
            writer.write(conns[msg.topic], msg.ns, bytes(data))
    return target


def set_value(key: str, value: str):
    def change(msg):
        for status in msg.status:
            for kv in status.values:
                if kv.key == key:
                    kv.value = value
    return change


@pytest.fixture(scope='module')
def estimated_bag(short_bag, run_fse, tmp_path_factory):
    out = tmp_path_factory.mktemp('estimated') / 'out'
    proc = run_fse(['estimate', short_bag, '-o', out, '-c', 'xv5_transition', '-q'])
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.mark.parametrize(('case', 'pattern'), [
    ('nan parameter', r'topic /fse/parameters: parameter x0 has value nan: not an output bag of '
                      r'flight_state_estimator \(it never writes NaN\)'),
    ('no odometry', r'topic /fse/odometry has no message: not the output of a finished estimate'),
    ('malformed summary', r"topic /fse/parameters: summary entry 'residuals' is a list, not a dict"),
    ('an input bag', r'topic /fse/odometry missing; topics present: /air_data'),
])
def test_fse_report_refuses_what_is_not_a_finished_output_bag(estimated_bag, xv5_bag, capsys, monkeypatch,
                                                              tmp_path, case, pattern):
    if case == 'an input bag':
        bag = xv5_bag
    else:
        change = {'nan parameter': set_value('x0', 'nan'), 'no odometry': None,
                  'malformed summary': set_value('residuals', '[1, 2]')}[case]
        bag = rewritten(estimated_bag, tmp_path / 'bag', change)
    before = tree(bag)
    report = tmp_path / 'r.html'
    proc = run_in_process(['report', bag, '-o', report], capsys, monkeypatch)
    error_line(proc, 4, pattern)
    assert not report.exists() and sorted(p.name for p in tmp_path.iterdir()) == (['bag'] if bag != xv5_bag
                                                                                    else [])
    assert tree(bag) == before


def test_fse_info_into_a_closed_pipe_ends_quietly(xv5_bag):
    script = (f'"{sys.executable}" -m flight_state_estimator info "{xv5_bag}" | head -n 0; '
              'echo "${PIPESTATUS[0]}"')
    proc = subprocess.run(['bash', '-c', script],
                          env=source_env(), capture_output=True, text=True, timeout=120)
    assert proc.stdout.strip() == '141' and proc.stderr == '', proc.stderr
