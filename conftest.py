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

import pytest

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
    from flight_state_estimator import simulate

    path = tmp_path_factory.mktemp('sim') / 'xv5'
    simulate.write_simulation(path, simulate.simulate('xv5_transition', 0), storage='mcap')
    return path
