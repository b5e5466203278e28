#!/usr/bin/env python3
"""The highest IMU rate the live node sustains without loss on this machine.

For each rate: start the live estimator node (a separate process, sensor-data QoS on /imu, the default
queue depth), publish a stationary IMU at that rate plus 20 Hz pose from this process for a few
seconds with header stamps exactly 1/rate apart, then read the node's own counts on /diagnostics
(``imu.received``, ``dropped``) and its estimates during the run. The node estimates a 10-s window every
2 s meanwhile, so the figure holds while it is busy estimating. The throughput figure of docs/ros.md comes
from this script:

    python benchmarks/live_throughput.py --rates 1000 2000 3000 5000 7000 10000

Run it on an idle machine: other processes compete for the same cores (2 on the development machine).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

NS = 1_000_000_000
G = 9.80665
CONFIG = """\
estimator:
  ros__parameters:
    pose:
      position_sigma: [0.5, 0.5, 0.5]
      attitude_sigma: [0.01, 0.01, 0.01]
      estimate_attitude_bias: [false, false, false]
    imu:
      accel_noise_density: 0.002
      gyro_noise_density: 0.0001
    live:
      window: {window}
      period: {period}
      min_window: 2.0
      max_rate: {max_rate}
      queue_depth: {depth}
"""


def payloads(rate: float, seconds: float, t0_ns: int, rng: np.random.Generator) -> tuple[list, list]:
    """Serialized (stamp ns, CDR) of a stationary IMU at ``rate`` and a 20 Hz pose at the origin."""
    from flight_state_estimator.bagio import encoding as m
    from flight_state_estimator.core.records import ImuSeries, PoseSeries

    n = int(rate * seconds)
    t = (t0_ns + np.round(np.arange(n) * NS / rate).astype(np.int64)) / NS
    imu = ImuSeries(t=t, angular_velocity=rng.normal(0, 1e-3, (n, 3)),
                    linear_acceleration=rng.normal([0, 0, G], 0.02, (n, 3)))
    tp = t[0] + np.arange(0.0, seconds, 0.05)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (tp.size, 1))
    pose = PoseSeries(t=tp, position=rng.normal(0, 0.5, (tp.size, 3)), orientation=q)
    return ([bytes(raw) for _, raw in m.encode_imu(imu, 'base_link')],
            [(ns, bytes(raw)) for ns, raw in m.encode_pose(pose, 'map')])


class Rig:
    """This process's side: publishers for /imu and /pose, a /diagnostics subscriber."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Imu

        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node('fse_throughput_rig')
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.imu = self.node.create_publisher(Imu, '/imu', qos)
        self.pose = self.node.create_publisher(PoseStamped, '/pose', qos)
        self.status: list = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.status.append, 10)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.05)

    def wait_matched(self, timeout: float = 30.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.imu.get_subscription_count() and self.pose.get_subscription_count():
                return True
            self.spin(0.05)
        return False

    def publish(self, rate: float, imu: list, pose: list) -> float:
        """Publish at ``rate``: every millisecond, what is due (sleeping in between, so the publisher
        does not take a core from the node); returns the achieved rate."""
        start = time.perf_counter()
        k, k_pose = 0, 0
        while k < len(imu):
            elapsed = time.perf_counter() - start
            due = min(len(imu), int(elapsed * rate) + 1)
            for raw in imu[k:due]:
                self.imu.publish(raw)
            k = due
            while k_pose < len(pose) and k_pose * 0.05 <= elapsed:
                self.pose.publish(pose[k_pose][1])
                k_pose += 1
            time.sleep(0.001)
        return len(imu) / (time.perf_counter() - start)

    def last_status(self) -> dict[str, str]:
        if not self.status:
            return {}
        return {kv.key: kv.value for kv in self.status[-1].status[0].values}

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def run_rate(rig: Rig, rate: float, args: argparse.Namespace, workdir: Path) -> dict:
    config = workdir / 'throughput.yaml'
    config.write_text(CONFIG.format(window=args.window, period=args.period, max_rate=max(args.rates) * 1.25,
                                     depth=args.depth))
    env = {**os.environ, 'PYTHONPATH': str(ROOT)}
    node = subprocess.Popen([sys.executable, '-m', 'flight_state_estimator.node', '--ros-args',
                             '--params-file', str(config)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        if not rig.wait_matched():
            raise RuntimeError('the live node did not subscribe')
        rig.spin(0.5)  # discovery settles (ROS-ON-PIP.md)
        imu, pose = payloads(rate, args.seconds, time.time_ns(), np.random.default_rng(0))
        achieved = rig.publish(rate, imu, pose)
        rig.status.clear()
        rig.spin(2.0)  # let the node drain its queue and report
        status = rig.last_status()
    finally:
        node.send_signal(signal.SIGINT)
        log, _ = node.communicate(timeout=60)
    received = int(status.get('imu.received', 0))
    return {'rate': rate, 'achieved': achieved, 'published': len(imu), 'received': received,
            'lost': len(imu) - received, 'estimates': int(status.get('estimates', 0)),
            'estimate_s': status.get('last_estimate_s', ''), 'log': log}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rates', type=float, nargs='+', default=[1000, 2000, 3000, 5000, 7000, 10000])
    parser.add_argument('--seconds', type=float, default=20.0, help='publishing time per rate (s)')
    parser.add_argument('--window', type=float, default=10.0, help='live.window of the node (s)')
    parser.add_argument('--period', type=float, default=2.0, help='live.period of the node (s)')
    parser.add_argument('--depth', type=int, default=10000, help='live.queue_depth of the node (messages)')
    args = parser.parse_args()
    os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 70))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rig = Rig()
    rows = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for rate in args.rates:
                row = run_rate(rig, rate, args, Path(tmp))
                rows.append(row)
                print(f"{row['rate']:8.0f} Hz (published at {row['achieved']:8.0f} Hz): "
                      f"{row['received']:6d} of {row['published']:6d} received, {row['lost']:6d} lost; "
                      f"{row['estimates']} estimates, last {row['estimate_s']} s", flush=True)
                if 'Traceback' in row['log']:
                    print(row['log'], file=sys.stderr)
    finally:
        rig.close()
    lossless = [r['rate'] for r in rows if r['lost'] == 0 and r['achieved'] >= 0.98 * r['rate']]
    print(f'highest IMU rate without loss: {max(lossless):.0f} Hz' if lossless else 'loss at every rate')
    return 0


if __name__ == '__main__':
    sys.exit(main())
