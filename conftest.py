"""Shared test fixtures: the repository root, a subprocess runner for `fse`, a simulated XV-5 bag.

Subprocesses run the source tree (PYTHONPATH = repository root), so the tests exercise this checkout
even where an older copy of the package is installed in the venv.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parent


def source_env(**extra: str) -> dict[str, str]:
    """The environment for a subprocess that runs this checkout's package."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT), *filter(None, [env.get('PYTHONPATH')])])
    env.update(extra)
    return env


@pytest.fixture(scope='session')
def repo_root() -> Path:
    """The repository root (where package.xml lives)."""
    return ROOT


@pytest.fixture(scope='session')
def run_fse() -> Callable[..., subprocess.CompletedProcess]:
    """Run `python -m flight_state_estimator ARGS` from the source tree; returns the completed process."""

    def run(args: Sequence[str], cwd: Path | None = None, timeout: float = 300.0
            ) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, '-m', 'flight_state_estimator', *map(str, args)], cwd=cwd,
                              env=source_env(), capture_output=True, text=True, timeout=timeout)

    return run


@pytest.fixture(scope='session')
def xv5_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated XV-5 transition bag (seed 0, mcap) with its truth file, written once per session."""
    from flight_state_estimator.sim import flight as simulate

    path = tmp_path_factory.mktemp('sim') / 'xv5'
    simulate.write_simulation(path, simulate.simulate('xv5_transition', 0), storage='mcap')
    return path


G = 9.80665


def flight_in_ros_frames(duration: float = 20.0, rate: float = 100.0):
    """Level flight north at 10 m/s, then a climbing turn: built with scipy in FLU / ENU only."""
    t = np.arange(0.0, duration, 1.0 / rate)
    yaw_rate = np.where(t > 8.0, np.radians(4.5), 0.0)  # ROS yaw rate: CCW, from north towards west
    roll = np.radians(20.0) * (np.clip((t - 6.0) / 2.0, 0.0, 1.0) - np.clip((t - 14.0) / 2.0, 0.0, 1.0))
    yaw = np.pi / 2 + np.cumsum(yaw_rate) / rate  # start heading north (ROS yaw 90 deg)
    rot = Rotation.from_euler('ZYX', np.column_stack([yaw, np.zeros_like(t), -roll]))
    speed, climb = 10.0, 2.0 * np.clip((t - 10.0) / 3.0, 0.0, 1.0)
    v_enu = np.column_stack([speed * np.cos(yaw), speed * np.sin(yaw), climb])
    pos = np.cumsum(v_enu, axis=0) / rate
    acc = np.gradient(v_enu, t, axis=0)
    f_flu = rot.inv().apply(acc + [0, 0, G])
    # Body rates from the attitude increments (FLU), central in time.
    d = (rot[1:] * rot[:-1].inv()).as_rotvec() * rate  # ENU-frame angular velocity between samples
    w_enu = np.vstack([d[:1], 0.5 * (d[1:] + d[:-1]), d[-1:]])
    w_flu = rot.inv().apply(w_enu)
    return t, rot, pos, v_enu, f_flu, w_flu


@pytest.fixture(scope='session')
def ros_frames_flight():
    """(t, rotation, position ENU, velocity ENU, specific force FLU, rates FLU) of a flight that goes
    north, turns left, climbs and rolls: built with scipy in ROS frames only."""
    return flight_in_ros_frames()
