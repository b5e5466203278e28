"""The node under load and faults, across processes with real DDS (issue 7): a burst at 10x the IMU
rate, a publisher that disappears and comes back, SIGTERM in the middle of an estimate; and bag mode on
a bag that needs repairs or cannot be read. Each checks that the node keeps running or ends cleanly
(exit 0, a complete output bag) and that nothing it received was lost: the counts on its /diagnostics
against what was sent, and the samples in the bag it writes."""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import rclpy
import rclpy.executors
from rclpy.context import Context
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config' / 'xv5_transition.yaml'
NOMINAL_RATE = 100.0  # Hz, the simulated IMU


@pytest.fixture(scope='module')
def flight():
    from flight_state_estimator.sim import flight as simulate

    return simulate.simulate('xv5_transition', 0, duration=20.0).record


class Rig:
    """This process's side: publishers of the input topics and a /diagnostics subscriber."""

    def __init__(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.context = Context()
        rclpy.init(context=self.context)  # domain from ROS_DOMAIN_ID (conftest)
        self.node = rclpy.create_node('fse_test_faults', context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.status: list[dict[str, str]] = []
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_status, qos)
        self.publishers: dict[str, object] = {}
        self.sent = {'imu': 0, 'pose': 0, 'air_data': 0}

    def _on_status(self, msg) -> None:
        self.status.append({kv.key: kv.value for kv in msg.status[0].values})

    def open(self) -> None:
        """(Re)create the publishers: a sensor driver coming up."""
        from geometry_msgs.msg import PoseStamped, Vector3Stamped
        from sensor_msgs.msg import Imu

        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10_000,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        self.publishers = {key: self.node.create_publisher(kind, topic, qos) for key, kind, topic in
                           (('imu', Imu, '/imu'), ('pose', PoseStamped, '/pose'),
                            ('air_data', Vector3Stamped, '/air_data'))}
        matched = lambda: all(p.get_subscription_count() for p in self.publishers.values())  # noqa: E731
        assert self.spin_until(matched, 30), 'the node did not subscribe'

    def close(self) -> None:
        """Destroy the publishers: the driver disappears."""
        for publisher in self.publishers.values():
            self.node.destroy_publisher(publisher)
        self.publishers = {}

    def publish(self, messages: list[tuple[int, str, bytes]], rate: float) -> None:
        """(stamp ns, key, CDR) in order, at ``rate`` messages per second of IMU (others in between)."""
        start = time.monotonic()
        imu_sent = 0
        for _, key, raw in messages:
            self.publishers[key].publish(raw)
            self.sent[key] += 1
            if key == 'imu':
                imu_sent += 1
                ahead = imu_sent / rate - (time.monotonic() - start)
                if ahead > 0:
                    time.sleep(ahead)
        for publisher in self.publishers.values():
            publisher.wait_for_all_acked(rclpy.duration.Duration(seconds=10))

    def spin_until(self, done: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if done():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return done()

    def received(self) -> dict[str, int]:
        last = self.status[-1] if self.status else {}
        return {key: int(last.get(f'{key}.received', -1)) for key in self.sent}

    def all_received(self, timeout: float = 15.0) -> dict[str, str]:
        """Wait until the node's counts reach what was sent; its last status."""
        assert self.spin_until(lambda: self.received() == self.sent, timeout), (self.received(), self.sent)
        return self.status[-1]

    def shutdown(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def rig():
    rig = Rig()
    yield rig
    rig.shutdown()


def serialized(record, start: float = -np.inf, end: float = np.inf) -> list[tuple[int, str, bytes]]:
    """The record's messages with stamps in [start, end) (s from its first IMU sample), in stamp order."""
    from flight_state_estimator.bagio import encoding as m

    t0 = record.imu.t[0]
    streams = [('imu', m.encode_imu(record.imu, 'base_link')), ('pose', m.encode_pose(record.pose, 'map')),
               ('air_data', m.encode_vector3(record.air_data.t, record.air_data.velocity, 'base_link'))]
    out = [(ns, key, bytes(raw)) for key, items in streams for ns, raw in items
           if start <= ns / 1e9 - t0 < end]
    return sorted(out, key=lambda x: (x[0], x[1]))


def start_node(spawn, *params: str):
    return spawn('flight_state_estimator.node', '--ros-args', '--params-file', CONFIG,
                 '-p', 'live.period:=0.0', '-p', 'live.qos.imu:=reliable', *params)


def assert_clean_end(code: int, log: str, out: Path, imu_samples: int) -> None:
    from flight_state_estimator import bagio

    assert code == 0 and 'Traceback' not in log, log
    assert f'wrote {out}' in log, log
    written = bagio.read_output(out)
    assert written.odometry.t.size == imu_samples, (written.odometry.t.size, imu_samples)
    assert written.summary['converged'], written.summary['message']


def test_a_burst_at_ten_times_the_imu_rate_loses_nothing(flight, rig, spawn, finish, tmp_path):
    out = tmp_path / 'out'
    node = start_node(spawn, '-p', f'output_bag:={out}')
    rig.open()
    rig.publish(serialized(flight), rate=10 * NOMINAL_RATE)  # 20 s of flight in 2 s
    last = rig.all_received()
    assert last['dropped'] == '0' and last['imu.overrun'] == '0', last
    assert node.poll() is None
    code, log = finish(node, signal.SIGTERM, timeout=60)
    assert_clean_end(code, log, out, flight.imu.t.size)


def test_a_publisher_that_disappears_and_comes_back(flight, rig, spawn, finish, tmp_path):
    out = tmp_path / 'out'
    node = start_node(spawn, '-p', f'output_bag:={out}')
    rig.open()
    rig.publish(serialized(flight, end=8.0), rate=4 * NOMINAL_RATE)
    rig.all_received()
    rig.close()  # the driver is gone for a while; 0.3 s of samples are never sent
    time.sleep(1.0)
    assert node.poll() is None
    rig.open()
    rig.publish(serialized(flight, start=8.3), rate=4 * NOMINAL_RATE)
    last = rig.all_received()
    assert last['dropped'] == '0' and last['imu.jump'] == '0', last
    code, log = finish(node, signal.SIGTERM, timeout=60)
    assert_clean_end(code, log, out, flight.imu.t.size)  # every sample, the 0.3-s gap bridged at 100 Hz
    assert '/imu: gap_bridged: 1 IMU gaps (0.320000 s in all)' in log, log


def test_sigterm_in_the_middle_of_an_estimate_ends_cleanly(rig, spawn, finish, tmp_path):
    from std_srvs.srv import Trigger

    from flight_state_estimator.sim import flight as simulate

    flight = simulate.simulate('xv5_transition', 1, duration=60.0).record  # an estimate of seconds
    out = tmp_path / 'out'
    node = start_node(spawn, '-p', f'output_bag:={out}', '-p', 'live.window:=70.0')
    rig.open()
    rig.publish(serialized(flight), rate=30 * NOMINAL_RATE)
    rig.all_received()
    client = rig.node.create_client(Trigger, '/estimator/estimate')
    assert client.wait_for_service(timeout_sec=10)
    client.call_async(Trigger.Request())
    assert rig.spin_until(lambda: rig.status and rig.status[-1].get('busy') == 'true', 15), rig.status[-1:]
    code, log = finish(node, signal.SIGTERM, timeout=60)  # while it estimates
    assert_clean_end(code, log, out, flight.imu.t.size)


# ----------------------------------------------------------------------------------------- bag mode


def test_bag_mode_repairs_like_the_cli(flight, spawn, finish, tmp_path):
    from flight_state_estimator import bagio

    flight.imu.angular_velocity[321, 0] = np.nan
    try:
        bagio.write_input_bag(tmp_path / 'in', flight, validate=False)
    finally:
        flight.imu.angular_velocity[321, 0] = flight.imu.angular_velocity[320, 0]
    out = tmp_path / 'out'
    code, log = finish(spawn('flight_state_estimator.node', '--ros-args', '--params-file', CONFIG,
                             '-p', f'input_bag:={tmp_path / "in"}', '-p', f'output_bag:={out}',
                             '-p', 'linger:=0.0'), timeout=60)
    assert code == 0 and 'Traceback' not in log, log
    assert '/imu: non_finite: 1 samples with a non-finite value dropped' in log
    written = bagio.read_output(out)
    assert [r['kind'] for r in written.summary['repairs']] == ['non_finite']


def test_bag_mode_on_a_corrupt_bag_is_one_error_line(flight, spawn, finish, tmp_path):
    from flight_state_estimator import bagio

    bagio.write_input_bag(tmp_path / 'in', flight, storage='sqlite3')
    data = next((tmp_path / 'in').glob('*.db3'))
    with data.open('r+b') as fh:
        fh.truncate(data.stat().st_size // 2)
    out = tmp_path / 'out'
    code, log = finish(spawn('flight_state_estimator.node', '--ros-args', '--params-file', CONFIG,
                             '-p', f'input_bag:={tmp_path / "in"}', '-p', f'output_bag:={out}'), timeout=60)
    errors = [line for line in log.splitlines() if 'ERROR' in line]
    assert code == 4 and len(errors) == 1 and 'malformed' in errors[0] and 'Traceback' not in log, log
    assert not out.exists()
