"""`fse` end to end on simulated flights: simulate -> estimate -> output bag; info; demo; errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from flight_state_estimator import bagio
from flight_state_estimator import params as config
from flight_state_estimator.params.names import TopicNames

CONTRACT_TOPICS = {
    '/fse/odometry': 'nav_msgs/msg/Odometry',
    '/fse/wind': 'geometry_msgs/msg/Vector3Stamped',
    '/fse/bias/accel': 'geometry_msgs/msg/Vector3Stamped',
    '/fse/bias/gyro': 'geometry_msgs/msg/Vector3Stamped',
    '/fse/bias/attitude': 'geometry_msgs/msg/Vector3Stamped',
    '/fse/parameters': 'diagnostic_msgs/msg/DiagnosticArray',
    '/tf': 'tf2_msgs/msg/TFMessage',
}


def bag_topics(path: Path) -> dict[str, tuple[str, int]]:
    """topic -> (type, message count) of a bag, read with rosbags."""
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        counts: dict[str, tuple[str, int]] = {}
        for c in reader.connections:
            _, n = counts.get(c.topic, (c.msgtype, 0))
            counts[c.topic] = (c.msgtype, n + c.msgcount)
        return counts


@pytest.fixture(scope='module')
def estimated(xv5_bag, run_fse, tmp_path_factory):
    """One `fse estimate` of the simulated XV-5 bag with the shipped config."""
    out = tmp_path_factory.mktemp('est') / 'out'
    proc = run_fse(['estimate', xv5_bag, '-o', out, '-c', 'xv5_transition'])
    return proc, out


def test_estimate_writes_every_contract_topic(estimated, xv5_bag):
    proc, out = estimated
    assert proc.returncode == 0, proc.stderr
    topics = bag_topics(out)
    assert {t: topics[t][0] for t in CONTRACT_TOPICS} == CONTRACT_TOPICS
    n_imu = bag_topics(xv5_bag)['/imu'][1]
    assert topics['/fse/odometry'][1] == topics['/tf'][1] == n_imu
    assert all(topics[t][1] == 1 for t in ('/fse/bias/accel', '/fse/bias/gyro', '/fse/parameters'))
    assert next(out.glob('*.mcap'))


def test_estimate_prints_the_table_with_truth_and_logs_progress(estimated):
    proc, out = estimated
    header = proc.stdout.splitlines()[0].split()
    assert header[:2] == ['parameter', 'value'] and 'true' in header
    assert any(line.startswith('pose_pitch_bias') for line in proc.stdout.splitlines())
    assert 'converged after' in proc.stdout and f'wrote {out}' in proc.stdout
    assert 'fse: iteration 1' in proc.stderr and 'Traceback' not in proc.stderr


def test_output_bag_is_not_overwritten_without_the_flag(estimated, xv5_bag, run_fse):
    _, out = estimated
    before = {p: p.stat().st_mtime_ns for p in out.iterdir()}
    proc = run_fse(['estimate', xv5_bag, '-o', out, '-c', 'xv5_transition'])
    assert proc.returncode == 4
    assert proc.stderr.strip().splitlines()[-1].startswith(f'fse: error: {out}: output bag exists')
    assert {p: p.stat().st_mtime_ns for p in out.iterdir()} == before


def test_overwrite_flag_replaces_our_own_output_only(xv5_bag, run_fse, tmp_path):
    out = tmp_path / 'out'
    out.mkdir()
    (out / 'old.txt').write_text('old')  # a folder we did not write: never replaced
    proc = run_fse(['estimate', xv5_bag, '-o', out, '-c', 'xv5_transition', '--overwrite'])
    assert proc.returncode == 4 and 'was not written by flight_state_estimator' in proc.stderr
    assert (out / 'old.txt').read_text() == 'old'
    (out / 'old.txt').unlink()
    out.rmdir()
    bagio.write_input_bag(out, bagio.read_flight(xv5_bag, need_pose=False, need_air_data=False))
    proc = run_fse(['estimate', xv5_bag, '-o', out, '-c', 'xv5_transition', '--overwrite'])
    assert proc.returncode == 0, proc.stderr
    assert '/fse/odometry' in bag_topics(out) and '/imu' not in bag_topics(out)


def test_set_overrides_take_effect(xv5_bag, run_fse, tmp_path):
    out = tmp_path / 'out'
    proc = run_fse(['estimate', xv5_bag, '-o', out, '-c', 'xv5_transition', '--storage', 'sqlite3',
                    '--set', 'topics.odometry=/other/odometry', '--set', 'parameters.fixed=[z0]',
                    '--set', 'initial_guess.z0=50.0'])
    # z0 held 5 m below the truth: the fit converges, and the gate says that it does not fit (exit 7).
    assert proc.returncode == 7, proc.stderr
    assert 'poor fit: pose.z residuals' in proc.stderr and 'flagged poor_fit' in proc.stderr
    # the first remedy also as arguments to add, which read back as settings
    line = next(x for x in proc.stderr.splitlines() if 'the first remedy as settings' in x)
    assert config.parse_set(line.split('parameters file): ')[1].split()[1::2])
    assert '/other/odometry' in bag_topics(out) and '/fse/odometry' not in bag_topics(out)
    assert next(out.glob('*.db3'))
    rows = {r.name: r for r in bagio.read_output(out, TopicNames(odometry='/other/odometry')).parameters}
    assert rows['z0'].free is False and rows['z0'].value == 50.0 and rows['z0'].std_error == 0.0


def test_not_converged_still_writes_and_exits_6(xv5_bag, run_fse, tmp_path):
    out = tmp_path / 'out'
    proc = run_fse(['estimate', xv5_bag, '-o', out, '-c', 'xv5_transition',
                    '--set', 'solver.max_iterations=1'])
    assert proc.returncode == 6, proc.stderr
    assert proc.stderr.splitlines()[-1].startswith('fse: warning: not converged: ')
    assert '/fse/odometry' in bag_topics(out)


def test_missing_input_bag_is_one_line(run_fse, tmp_path):
    proc = run_fse(['estimate', tmp_path / 'nope', '-o', tmp_path / 'out', '-c', 'xv5_transition'])
    assert proc.returncode == 4
    assert proc.stderr == (f'fse: error: {tmp_path / "nope"}: no such bag or log (give a rosbag2 folder, '
                           '.mcap, .db3, ROS 1 .bag, PX4 .ulg or ArduPilot .bin / .log)\n')
    assert not (tmp_path / 'out').exists()


def test_info_suggests_the_shipped_config(xv5_bag, run_fse):
    proc = run_fse(['info', xv5_bag])
    assert proc.returncode == 0, proc.stderr
    assert '/imu' in proc.stdout and 'sensor_msgs/msg/Imu' in proc.stdout
    assert 'suggested config: xv5_transition' in proc.stdout
    assert f'fse estimate {xv5_bag} -o OUT -c xv5_transition' in proc.stdout


def test_info_on_a_non_bag_is_one_line(run_fse, tmp_path):
    (tmp_path / 'x.mcap').write_bytes(b'not a bag')
    proc = run_fse(['info', tmp_path / 'x.mcap'])
    assert proc.returncode in (3, 4)
    assert proc.stderr.startswith('fse: error: ') and proc.stderr.count('\n') == 1


@pytest.mark.parametrize('scenario', ['wake_vortex', 'gnss_ahrs'])
def test_simulate_then_estimate_with_the_matching_config(scenario, run_fse, tmp_path):
    bag = tmp_path / scenario
    proc = run_fse(['simulate', '--scenario', scenario, '--seed', '1', '-o', bag])
    assert proc.returncode == 0, proc.stderr
    assert run_fse(['simulate', '--scenario', scenario, '-o', bag]).returncode == 4  # exists
    proc = run_fse(['estimate', bag, '-o', tmp_path / 'out', '-c', scenario])
    assert proc.returncode == 0, proc.stderr
    assert set(CONTRACT_TOPICS) <= set(bag_topics(tmp_path / 'out'))


def test_demo_runs_twice_in_the_same_folder(run_fse, tmp_path):
    for _ in range(2):
        proc = run_fse(['demo'], cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
    assert 'true' in proc.stdout.splitlines()[0].split()
    demo = tmp_path / 'demo_output'
    assert set(CONTRACT_TOPICS) <= set(bag_topics(demo / 'output'))
    assert '/imu' in bag_topics(demo / 'input')
    html = (demo / 'report.html').read_text()
    assert html.count('data:image/png;base64,') == len(list((demo / 'report_files').glob('*.png'))) == 8
    assert f'{demo / "report.html"}' in proc.stdout.splitlines()[-1]
