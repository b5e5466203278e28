"""The ROS node with real rclpy: parameters from params files (same values as the CLI) and bag mode.

In-process tests create nodes in their own rclpy contexts (no DDS traffic needed); the bag-mode test
runs the node as a separate process and receives its latched output topics in this process, on a
domain id of its own with discovery limited to localhost.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest
import rclpy
import rclpy.executors
import rclpy.parameter
from rclpy.context import Context
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from flight_state_estimator import params as config
from flight_state_estimator.errors import ConfigError
from flight_state_estimator.node import EstimatorNode

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def make_node():
    """make_node(*ros_args) -> EstimatorNode in a fresh rclpy context; all cleaned up afterwards."""
    made: list[tuple[EstimatorNode, Context]] = []

    def make(*ros_args: str) -> EstimatorNode:
        context = Context()
        args = ['estimator', '--ros-args', *map(str, ros_args)]
        rclpy.init(args=args, context=context)  # domain from ROS_DOMAIN_ID (conftest)
        node = EstimatorNode(context=context)
        made.append((node, context))
        return node

    yield make
    for node, context in made:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def node_values(node: EstimatorNode) -> dict:
    return config.validate([('parameters', node.parameter_values())])


def cli_values(path: Path) -> dict:
    return config.validate([(str(path), config.read_params_file(path))])


# ------------------------------------------------------------------------------------------ parameters


@pytest.mark.parametrize('name', ['xv5_transition', 'wake_vortex', 'gnss_ahrs'])
def test_shipped_configs_read_the_same_in_node_and_cli(make_node, name):
    path = ROOT / 'config' / f'{name}.yaml'
    assert node_values(make_node('--params-file', path)) == cli_values(path)


EDGE_CASES = """\
estimator:
  ros__parameters:
    pose:
      position_sigma: [0, 0, 0]        # rcl: INTEGER_ARRAY
      attitude_sigma: [1, 1, 0]
      zero_weight_windows: []          # rcl: NOT_SET
    air_data:
      sigma: [0.3, 0.3, 0.3]
      zero_weight_windows: [11, 19]
    parameters:
      fixed: [x0, y0, z0]              # rcl: STRING_ARRAY
    prior:
      yaw0: [0.5, 0.1]                 # nested dynamic key -> prior.yaw0
    initial_guess:
      roll0: 0                         # INTEGER for a float
    solver:
      max_iterations: 12
      cost_tolerance: 1e-8             # no decimal point: rcl reads a DOUBLE, so does the CLI
    gravity: 10
"""


def test_params_file_edge_cases_read_the_same_in_node_and_cli(make_node, tmp_path):
    path = tmp_path / 'edge.yaml'
    path.write_text(EDGE_CASES)
    values = node_values(make_node('--params-file', path))
    assert values == cli_values(path)
    assert values['pose.position_sigma'] == [0.0, 0.0, 0.0] and values['pose.zero_weight_windows'] == []
    assert values['air_data.zero_weight_windows'] == [11.0, 19.0]
    assert values['parameters.fixed'] == ['x0', 'y0', 'z0']
    assert values['prior.yaw0'] == [0.5, 0.1] and values['initial_guess.roll0'] == 0.0
    assert (values['solver.max_iterations'], values['solver.cost_tolerance']) == (12, 1e-8)
    assert values['gravity'] == 10.0 and isinstance(values['gravity'], float)


def test_command_line_overrides_are_typed_by_the_schema(make_node):
    node = make_node('-p', 'gravity:=9', '-p', 'pose.position_sigma:=[1,2,3]', '-p', 'parameters.fixed:=[x0]',
                     '-p', 'input_bag:=/data/flight', '-p', 'overwrite:=true', '-p', 'prior.x0:=[0, 1]')
    s = node.settings()
    assert s.estimator.gravity == 9.0 and s.estimator.pose.position_sigma == (1.0, 2.0, 3.0)
    assert s.estimator.fixed == ('x0',) and s.estimator.prior == {'x0': (0.0, 1.0)}
    assert (s.input_bag, s.overwrite) == ('/data/flight', True)


def test_unknown_and_invalid_keys_are_reported_at_once(make_node, tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('estimator:\n  ros__parameters:\n    pose:\n      postion_sigma: [1.0, 1.0, 1.0]\n'
                    '    air_data:\n      sigma: [0.3, 0.3]\n    prior:\n      yaw00: [0.5, 0.1]\n')
    with pytest.raises(ConfigError) as err:
        make_node('--params-file', path).settings()
    message = str(err.value)
    assert message.startswith("parameters: 'air_data.sigma' must be 3 numbers >= 0, got [0.3, 0.3]")
    assert "unknown key 'pose.postion_sigma' (did you mean 'pose.position_sigma'?)" in message
    assert "unknown parameter name in 'prior.yaw00' (did you mean 'prior.yaw0'?)" in message


def test_parameters_have_descriptors_from_the_schema(make_node):
    node = make_node('-p', 'prior.yaw0:=[0.5, 0.1]')
    d = node.describe_parameter('pose.position_sigma')
    assert d.description.endswith('[m]') and 'not measured' in d.description
    assert d.additional_constraints == '3 numbers >= 0; default [0.0, 0.0, 0.0]'
    assert d.read_only and d.dynamic_typing
    assert node.describe_parameter('prior.yaw0').description.endswith('[rad]')
    assert {e.key for e in config.SCHEMA} <= set(node.list_parameters([], 0).names)


def test_parameters_are_read_only(make_node):
    node = make_node()
    result = node.set_parameters([rclpy.parameter.Parameter('gravity', value=9.0)])[0]
    assert not result.successful


def test_wildcard_section_works_with_a_namespace(make_node, tmp_path):
    path = tmp_path / 'wild.yaml'
    path.write_text('/**:\n  ros__parameters:\n    gravity: 9.7\n    topics:\n      imu: /rig/imu\n')
    values = node_values(make_node('-r', '__ns:=/rig', '--params-file', path))
    assert values == cli_values(path) and values['topics.imu'] == '/rig/imu' and values['gravity'] == 9.7


# ------------------------------------------------------------------------------------------ processes


class Listener:
    """Subscribes (reliable, transient_local, deep history) to the node's odometry and parameters."""

    def __init__(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import Odometry

        self.context = Context()
        rclpy.init(context=self.context)  # domain from ROS_DOMAIN_ID (conftest)
        self.node = rclpy.create_node('fse_test_listener', context=self.context)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100_000,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.odometry: list = []
        self.parameters: list = []
        self.node.create_subscription(Odometry, '/fse/odometry', self.odometry.append, qos)
        self.node.create_subscription(DiagnosticArray, '/fse/parameters', self.parameters.append, qos)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def receive(self, n_odometry: int, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and (len(self.odometry) < n_odometry or not self.parameters):
            self.executor.spin_once(timeout_sec=0.1)

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def listener():
    listener = Listener()
    yield listener
    listener.close()


def imu_count(bag: Path) -> int:
    from flight_state_estimator import bagio

    return len(bagio.read_flight(bag, need_pose=True, need_air_data=False).imu.t)


@pytest.mark.slow
def test_bag_mode_publishes_latched_results_and_writes_the_bag(xv5_bag, tmp_path, listener, run_node, finish):
    from flight_state_estimator import bagio

    out = tmp_path / 'out'
    proc = run_node('--params-file', ROOT / 'config' / 'xv5_transition.yaml',
                    '-p', f'input_bag:={xv5_bag}', '-p', f'output_bag:={out}',
                    '-p', f'report:={tmp_path / "report.pdf"}')
    n_imu = imu_count(xv5_bag)
    listener.receive(n_imu)
    code, log = finish(proc)
    assert code == 0, log
    assert len(listener.odometry) == n_imu and len(listener.parameters) == 1
    first = listener.odometry[0]
    assert first.header.frame_id == 'map' and first.child_frame_id == 'base_link'
    status = listener.parameters[0].status[0]
    assert status.name == 'fse/parameters'
    assert {'x0', 'yaw0', 'pose_pitch_bias'} <= {kv.key for kv in status.values}
    written = bagio.read_output(out)
    assert len(written.odometry.t) == n_imu and {r.name for r in written.parameters} >= {'x0', 'yaw0'}
    assert 'converged after' in log and 'Traceback' not in log
    report = (tmp_path / 'report.pdf').read_bytes()  # the same report as `fse estimate --report`
    assert report.startswith(b'%PDF-') and len(re.findall(rb'/Type\s*/Page\b', report)) == 9
    assert f'wrote the report {tmp_path / "report.pdf"}' in log


@pytest.mark.slow
def test_keep_alive_serves_until_interrupted_then_exits_0(xv5_bag, listener, run_node, finish):
    import signal

    proc = run_node('--params-file', ROOT / 'config' / 'xv5_transition.yaml', '-p', f'input_bag:={xv5_bag}',
                    '-p', 'keep_alive:=true')
    listener.receive(imu_count(xv5_bag))
    assert listener.parameters, 'no results received'
    time.sleep(1.5)  # well past the default linger: still alive
    assert proc.poll() is None
    proc.send_signal(signal.SIGINT)
    code, log = finish(proc, timeout=30)
    assert code == 0 and 'Traceback' not in log, log


@pytest.mark.slow
def test_live_mode_without_data_exits_3_at_sigint_and_writes_no_bag(tmp_path, run_node, finish):
    """Without input_bag the node runs live; interrupted before any data came, it cannot write the
    output bag asked for: one error line, exit 3, nothing on disk."""
    import signal

    out = tmp_path / 'out'
    proc = run_node('--params-file', ROOT / 'config' / 'xv5_transition.yaml', '-p', f'output_bag:={out}')
    deadline = time.monotonic() + 30
    lines: list[str] = []
    while time.monotonic() < deadline and not any('live: window' in line for line in lines):
        lines.append(proc.stdout.readline())
    proc.send_signal(signal.SIGINT)
    code, log = finish(proc, timeout=30)
    log = ''.join(lines) + log
    assert code == 3 and 'Traceback' not in log, log
    assert 'live: subscribed to /imu (sensor_data, depth 10000)' in log
    errors = [line for line in log.splitlines() if 'ERROR' in line]
    assert len(errors) == 1 and 'too little data for the final estimate' in errors[0]
    assert f'nothing written to {out}' in errors[0]
    assert not out.exists() and not list(tmp_path.iterdir())


@pytest.mark.slow
def test_live_mode_refuses_bag_windows_before_subscribing(run_node, finish):
    config_file = ROOT / 'config' / 'xv5_transition.yaml'
    code, log = finish(run_node('--params-file', config_file, '-p', 'window.end:=10.0'))
    assert code == 2 and 'Traceback' not in log
    assert "'window.end' selects part of a bag and does not apply live" in log and 'subscribed' not in log


def test_use_sim_time_is_rclpys_parameter_and_reaches_the_settings(make_node):
    node = make_node('-p', 'use_sim_time:=true')
    assert node.get_parameter('use_sim_time').value is True
    assert node.settings().values['use_sim_time'] is True


@pytest.mark.slow
def test_bad_parameters_exit_2_naming_the_keys(tmp_path, run_node, finish):
    code, log = finish(run_node('-p', 'gravity:=-1', '-p', 'pose.postion_sigma:=[1.0,1.0,1.0]',
                                '-p', f'input_bag:={tmp_path}'))
    assert code == 2 and 'Traceback' not in log
    assert "'gravity' must be a number > 0, got -1" in log and "did you mean 'pose.position_sigma'?" in log


@pytest.mark.slow
def test_params_file_rcl_cannot_parse_is_one_error_line(tmp_path, run_node, finish):
    path = tmp_path / 'empty_map.yaml'
    path.write_text('estimator:\n  ros__parameters:\n    prior: {}\n    gravity: 9.8\n')  # rcl refuses this
    code, log = finish(run_node('--params-file', path))
    assert code == 2 and 'Traceback' not in log
    (line,) = [line for line in log.splitlines() if line.startswith('estimator: error: ')]
    assert "Couldn't parse params file" in line


def test_empty_map_as_last_key_reaches_the_node_and_is_named(make_node, tmp_path):
    path = tmp_path / 'empty_map_last.yaml'
    path.write_text('estimator:\n  ros__parameters:\n    gravity: 9.8\n    prior: {}\n')  # rcl: NOT_SET
    with pytest.raises(ConfigError, match=r"'prior' needs parameter names below it"):
        make_node('--params-file', path).settings()


@pytest.mark.slow
def test_existing_output_bag_is_refused(xv5_bag, tmp_path, run_node, finish):
    (tmp_path / 'out').mkdir()
    code, log = finish(run_node('--params-file', ROOT / 'config' / 'xv5_transition.yaml',
                                '-p', f'input_bag:={xv5_bag}', '-p', f'output_bag:={tmp_path / "out"}'))
    assert code == 4 and 'output bag exists' in log and 'Traceback' not in log


@pytest.mark.slow
def test_an_output_bag_around_its_input_is_refused_with_overwrite_too(xv5_bag, tmp_path, run_node, finish):
    """Issue 15: `-p output_bag:=flight1 -p overwrite:=true` for flight1/bag deleted the input."""
    import shutil

    shutil.copytree(xv5_bag, tmp_path / 'flight1' / 'bag')
    before = sorted(p.name for p in (tmp_path / 'flight1').rglob('*'))
    code, log = finish(run_node('--params-file', ROOT / 'config' / 'xv5_transition.yaml',
                                '-p', f'input_bag:={tmp_path / "flight1" / "bag"}',
                                '-p', f'output_bag:={tmp_path / "flight1"}', '-p', 'overwrite:=true'))
    errors = [line for line in log.splitlines() if 'ERROR' in line]
    assert code == 4 and len(errors) == 1 and 'Traceback' not in log, log
    assert 'the output bag contains the input' in errors[0]
    assert sorted(p.name for p in (tmp_path / 'flight1').rglob('*')) == before
