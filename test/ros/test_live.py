"""Live mode and replay across processes, with real rclpy and DDS (the acceptance tests of issue 8).

Every process (the live node, the replay, this test's listener) runs on a domain id of its own with
discovery limited to localhost. The live node runs on sim time: the replay publishes a simulated
flight 4x faster than real time together with /clock, so the periodic estimates follow /clock.
"""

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
NS = 1_000_000_000
DURATION = 20.0  # s of simulated flight


@pytest.fixture(scope='module')
def flight(tmp_path_factory):
    """(input bag, output bag, outputs) of a 20-s XV-5 flight estimated in bag mode (the reference)."""
    from flight_state_estimator import params as config
    from flight_state_estimator import pipeline
    from flight_state_estimator.sim import flight as simulate

    root = tmp_path_factory.mktemp('live')
    bag, out = root / 'xv5_20s', root / 'reference'
    simulate.write_simulation(bag, simulate.simulate('xv5_transition', 0, duration=DURATION))
    overrides = {'input_bag': str(bag), 'output_bag': str(out)}
    result = pipeline.run(config.load_settings('xv5_transition', overrides=overrides))
    assert result.converged
    return bag, out, result.outputs


class Listener:
    """A node in this process: records what arrives (message, monotonic arrival time) per topic."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context)  # domain from ROS_DOMAIN_ID (conftest)
        self.node = rclpy.create_node('fse_test_live_listener', context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list] = {}

    def subscribe(self, msg_type: type, topic: str, latched: bool = False, depth: int = 20_000) -> list:
        durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                         durability=durability)
        box = self.received.setdefault(topic, [])
        self.node.create_subscription(msg_type, topic, lambda msg: box.append((msg, time.monotonic())), qos)
        return box

    def spin_until(self, done: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if done():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return done()

    def quiet(self, box: list, seconds: float, timeout: float) -> bool:
        """Spin until nothing arrived in ``box`` for ``seconds`` (e.g. a published batch is through)."""
        def idle() -> bool:
            return not box or time.monotonic() - box[-1][1] > seconds

        return self.spin_until(idle, timeout)

    def call(self, client, request, timeout: float):
        future = client.call_async(request)
        self.spin_until(future.done, timeout)
        assert future.done(), 'no service response'
        return future.result()

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def listener():
    listener = Listener()
    yield listener
    listener.close()


def stamp_ns(header) -> int:
    return header.stamp.sec * NS + header.stamp.nanosec


def diagnostics(msg) -> dict[str, str]:
    (status,) = msg.status
    return {kv.key: kv.value for kv in status.values}


# ------------------------------------------------------------------------------------------ live mode


def assert_odometry_matches(received, reference, factor: float = 0.05) -> None:
    """Same stamps; position, attitude and velocity within ``factor`` of the reference standard errors."""
    from flight_state_estimator.bagio import stamps as m
    from flight_state_estimator.core.frames import R_from_quaternion, log_so3

    ref = reference.odometry
    assert [stamp_ns(o.header) for o in received] == m.seconds_to_ns(ref.t).tolist()
    p = np.array([[o.pose.pose.position.x, o.pose.pose.position.y, o.pose.pose.position.z] for o in received])
    q = np.array([[o.pose.pose.orientation.x, o.pose.pose.orientation.y, o.pose.pose.orientation.z,
                   o.pose.pose.orientation.w] for o in received])
    v = np.array([[o.twist.twist.linear.x, o.twist.twist.linear.y, o.twist.twist.linear.z] for o in received])
    sd_pose = np.sqrt(np.diagonal(ref.pose_covariance, axis1=1, axis2=2))
    sd_vel = np.sqrt(np.diagonal(ref.twist_covariance, axis1=1, axis2=2))[:, :3]
    assert np.all(np.abs(p - ref.position) <= factor * sd_pose[:, :3])
    difference = R_from_quaternion(q) @ np.swapaxes(R_from_quaternion(ref.orientation), 1, 2)
    angle = np.linalg.norm(log_so3(difference), axis=1)
    assert np.all(angle <= factor * sd_pose[:, 3:].min(axis=1))
    assert np.all(np.abs(v - ref.velocity) <= factor * sd_vel)


def assert_path_matches(path, reference, factor: float = 0.05) -> None:
    """The nav_msgs/Path of a window: every stamp, positions within ``factor`` of the standard errors."""
    from flight_state_estimator.bagio import stamps as m

    ref = reference.odometry
    assert [stamp_ns(p.header) for p in path.poses] == m.seconds_to_ns(ref.t).tolist()
    assert {p.header.frame_id for p in path.poses} == {'map'} and path.header.frame_id == 'map'
    p = np.array([[s.pose.position.x, s.pose.position.y, s.pose.position.z] for s in path.poses])
    sd = np.sqrt(np.diagonal(ref.pose_covariance, axis1=1, axis2=2))[:, :3]
    assert np.all(np.abs(p - ref.position) <= factor * sd)


#: A rig node of its own: subscribes /fse/odometry with rclpy's default depth of 10, prints each stamp.
DEPTH_10_SUBSCRIBER = '''
import sys
import rclpy
from nav_msgs.msg import Odometry

rclpy.init()
node = rclpy.create_node('fse_test_depth_10')
node.create_subscription(Odometry, '/fse/odometry', lambda m: print(
    m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, flush=True), 10)
print('ready', flush=True)
try:
    rclpy.spin(node)
except KeyboardInterrupt:
    pass
'''


def test_live_node_on_sim_time_estimates_a_replayed_flight_like_bag_mode(flight, tmp_path, spawn, listener,
                                                                          finish):
    """Acceptance: live node and publisher in separate processes; the latched path of the estimate on
    request and the bag written at SIGTERM match the bag-mode estimate within 5% of its standard
    errors; a subscriber with the default depth of 10 gets every odometry stamp once, in order."""
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry, Path
    from std_srvs.srv import Trigger

    from flight_state_estimator import bagio
    from flight_state_estimator.bagio import stamps as m

    bag, _, reference = flight
    n_imu = len(reference.odometry.t)
    out = tmp_path / 'live_out'
    script = tmp_path / 'depth_10_subscriber.py'
    script.write_text(DEPTH_10_SUBSCRIBER)
    rig = spawn(script)
    assert rig.stdout.readline().strip() == 'ready'
    odometry = listener.subscribe(Odometry, '/fse/odometry')
    paths = listener.subscribe(Path, '/fse/path', latched=True, depth=1)
    parameters = listener.subscribe(DiagnosticArray, '/fse/parameters', latched=True)
    status = listener.subscribe(DiagnosticArray, '/diagnostics', depth=100)
    client = listener.node.create_client(Trigger, '/estimator/estimate')
    node = spawn('flight_state_estimator.node', '--ros-args', '--params-file',
                 ROOT / 'config' / 'xv5_transition.yaml', '-p', 'use_sim_time:=true',
                 '-p', 'live.period:=5.0', '-p', 'live.min_window:=2.0', '-p', f'output_bag:={out}')
    assert client.wait_for_service(timeout_sec=30), 'the live node did not come up'
    replay = spawn('flight_state_estimator.replay', '--input', bag, '--rate', '4', '--delay', '0.5',
                   '--wait-for', '/imu', '--wait-for', '/pose', '--wait-for', '/air_data')
    listener.spin_until(lambda: replay.poll() is not None, 60)  # a subscriber that spins meanwhile
    code, log = finish(replay)
    assert code == 0, log

    def settled() -> bool:
        last = diagnostics(status[-1][0]) if status else {}
        return last.get('imu.received') == str(n_imu) and last.get('busy') == 'false'

    assert listener.spin_until(settled, 15), status[-1:] and diagnostics(status[-1][0])
    last, header = diagnostics(status[-1][0]), status[-1][0].header
    assert last['dropped'] == '0' and last['pose.received'] == '400' and last['air_data.received'] == '400'
    # 20 s of /clock in 5 s of wall time: one estimate per 5 s of /clock (a wall-clock timer: 1 or 2)
    assert int(last['estimates']) >= 3
    assert stamp_ns(header) <= int(m.seconds_to_ns(reference.odometry.t[-1]))  # node time = /clock, not wall

    assert listener.quiet(odometry, 1.0, 15)  # the paced series of the periodic estimates are through
    parameters.clear()
    paths.clear()
    response = listener.call(client, Trigger.Request(), timeout=30)
    assert response.success, response.message
    assert f'({n_imu} IMU samples): converged' in response.message
    imu_ns = m.seconds_to_ns(reference.odometry.t).tolist()
    assert listener.spin_until(lambda: parameters and paths and odometry[-1][0].header.stamp.sec * NS
                               + odometry[-1][0].header.stamp.nanosec == imu_ns[-1], 15)
    assert_path_matches(paths[-1][0], reference)
    assert listener.quiet(odometry, 1.0, 15)
    code, printed = finish(rig, signal.SIGINT)
    stamps = [int(line) for line in printed.split() if line.isdigit()]
    first = imu_ns.index(stamps[0])
    assert stamps == imu_ns[first:]  # every stamp once, in order, to the last one: nothing lost at depth 10
    assert first < n_imu - 5 * 100  # the first estimate sent its last period (5 s at 100 Hz) and more
    assert [stamp_ns(o.header) for o, _ in odometry] == stamps  # the same stream as the deep subscriber

    code, log = finish(node, signal.SIGTERM)
    assert code == 0 and 'Traceback' not in log, log
    assert 'live: final estimate' in log and f'wrote {out}' in log
    written = bagio.read_output(out)
    assert len(written.odometry.t) == n_imu
    np.testing.assert_array_equal(written.odometry.t, reference.odometry.t)
    factor = 0.05
    sd = np.sqrt(np.diagonal(reference.odometry.pose_covariance, axis1=1, axis2=2))[:, :3]
    assert np.all(np.abs(written.odometry.position - reference.odometry.position) <= factor * sd)


# ------------------------------------------------------------------------------------------ replay


def test_replay_publishes_every_message_with_its_recorded_stamp_and_clock(flight, spawn, listener, finish):
    """Acceptance: a subscriber in another process receives every message of an output bag with the
    recorded stamps, and /clock ticks through every recorded time at the rate asked for."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock

    from flight_state_estimator.bagio import stamps as m

    _, out, reference = flight
    rate = 5.0
    odometry = listener.subscribe(Odometry, '/fse/odometry')
    wind = listener.subscribe(Vector3Stamped, '/fse/wind')
    biases = [listener.subscribe(Vector3Stamped, f'/fse/bias/{key}', latched=True)
              for key in ('accel', 'gyro', 'attitude')]
    parameters = listener.subscribe(DiagnosticArray, '/fse/parameters', latched=True)
    clock = listener.subscribe(Clock, '/clock')
    replay = spawn('flight_state_estimator.replay', out, '--rate', rate, '--delay', '0.5', '--wait-for',
                   '/fse/odometry', '--wait-for', '/fse/wind', '--wait-for', '/clock')
    n_odom, n_wind = len(reference.odometry.t), len(reference.wind.t)
    listener.spin_until(lambda: replay.poll() is not None and len(odometry) >= n_odom and parameters, 30)
    code, log = finish(replay)
    assert code == 0 and 'Traceback' not in log, log

    odom_ns = m.seconds_to_ns(reference.odometry.t).tolist()
    assert [stamp_ns(o.header) for o, _ in odometry] == odom_ns
    assert [stamp_ns(w.header) for w, _ in wind] == m.seconds_to_ns(reference.wind.t).tolist() and n_wind
    t_bias = int(m.seconds_to_ns(reference.biases.t))
    assert all(len(b) == 1 and stamp_ns(b[0][0].header) == t_bias for b in biases)
    assert len(parameters) == 1 and stamp_ns(parameters[0][0].header) == t_bias
    x = [o.pose.pose.position.x for o, _ in odometry]
    np.testing.assert_array_equal(x, reference.odometry.position[:, 0])  # the recorded bytes, unchanged

    ticks = np.array([c.clock.sec * NS + c.clock.nanosec for c, _ in clock])
    arrival = np.array([t for _, t in clock])
    assert np.all(np.diff(ticks) > 0)
    assert set(odom_ns) | set(m.seconds_to_ns(reference.wind.t).tolist()) == set(ticks.tolist())
    slope = np.polyfit(arrival, ticks / NS, 1)[0]  # recorded seconds per wall second
    assert slope == pytest.approx(rate, rel=0.1)


def test_replay_from_an_offset_in_a_loop_until_interrupted(flight, spawn, listener, finish):
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock

    from flight_state_estimator.bagio import stamps as m

    _, out, reference = flight
    odometry = listener.subscribe(Odometry, '/fse/odometry')
    clock = listener.subscribe(Clock, '/clock')
    start = int(m.seconds_to_ns(reference.odometry.t[0])) + 15 * NS
    replay = spawn('flight_state_estimator.replay', out, '--rate', '10', '--start', '15', '--loop',
                   '--delay', '0.5', '--wait-for', '/fse/odometry', '--wait-for', '/clock')
    ticks = lambda: [c.clock.sec * NS + c.clock.nanosec for c, _ in clock]  # noqa: E731
    assert listener.spin_until(lambda: sum(np.diff(ticks()) < 0) >= 2, 20), 'the clock never went back twice'
    code, log = finish(replay, signal.SIGINT)
    assert code == 0 and 'Traceback' not in log, log
    stamps = [stamp_ns(o.header) for o, _ in odometry]
    assert min(stamps) == start and max(stamps) == int(m.seconds_to_ns(reference.odometry.t[-1]))
    assert min(ticks()) == start


def test_replay_delivers_the_latched_topics_of_an_output_bag_to_a_late_subscriber(flight, spawn, listener,
                                                                                  finish):
    """As ros2 bag play does with the bag's offered QoS: biases, bias Imu, path and parameters, published
    once near the end of a pass, reach a subscriber that starts after that, at once - not when the next
    pass publishes them again."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Path
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu

    from flight_state_estimator.bagio import stamps as m

    _, out, reference = flight
    t_bias = int(m.seconds_to_ns(reference.biases.t))
    clock = listener.subscribe(Clock, '/clock')
    replay = spawn('flight_state_estimator.replay', out, '--start', '16', '--rate', '2', '--loop',
                   '--delay', '0.5', '--wait-for', '/clock')
    ticks = lambda: [c.clock.sec * NS + c.clock.nanosec for c, _ in clock]  # noqa: E731
    assert listener.spin_until(lambda: t_bias in ticks(), 30), 'the first pass never reached the biases'
    listener.spin_until(lambda: False, 0.3)  # the biases are out (published right after their tick)
    late = [listener.subscribe(kind, topic, latched=True, depth=1) for kind, topic in (
        (Vector3Stamped, '/fse/bias/accel'), (Imu, '/fse/bias/imu'), (Path, '/fse/path'),
        (DiagnosticArray, '/fse/parameters'))]
    assert listener.spin_until(lambda: all(late), 10), [len(box) for box in late]
    arrived = max(box[0][1] for box in late)
    before = [ns for (c, t), ns in zip(clock, ticks()) if t <= arrived]
    assert before.count(t_bias) == 1  # before the second pass reached (and published) them again
    code, log = finish(replay, signal.SIGINT)
    assert code == 0 and 'Traceback' not in log, log
    assert all(stamp_ns(box[0][0].header) == t_bias for box in late)
    assert len(late[2][0][0].poses) == len(reference.odometry.t)
