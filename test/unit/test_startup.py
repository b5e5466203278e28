"""`python -m flight_state_estimator --help` starts fast: none of the heavy libraries is imported.

Run in a fresh interpreter with ``-X importtime`` (every module imported, nested ones included), so
an import anywhere on the path from ``__main__`` to the help text counts, not only those ``cli`` makes.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: Libraries that take a noticeable time to import (numpy alone ~0.1-0.4 s; scipy, matplotlib more).
HEAVY = {'numpy', 'scipy', 'matplotlib', 'rosbags', 'rclpy', 'yaml', 'ruamel', 'pyarrow', 'dask',
         'distributed', 'fsspec', 'pymap3d', 'pyulog', 'pymavlink', 'lz4', 'mcap'}


def imported_modules(args: list[str]) -> set[str]:
    """Every module a fresh `python -X importtime -m flight_state_estimator ARGS` imports."""
    proc = subprocess.run([sys.executable, '-X', 'importtime', '-m', 'flight_state_estimator', *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=120,
                          env={**os.environ, 'PYTHONPATH': str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-2000:]
    names = set()
    for line in proc.stderr.splitlines():
        if line.startswith('import time:') and line.count('|') == 2:
            names.add(line.rsplit('|', 1)[1].strip())
    assert 'flight_state_estimator.cli' in names  # the probe sees the package's own imports
    return names


@pytest.mark.parametrize('args', [['--help'], ['estimate', '--help'], ['fleet', 'report', '--help']])
def test_help_imports_no_heavy_library(args):
    heavy = sorted(name for name in imported_modules(args) if name.split('.')[0] in HEAVY)
    assert not heavy, f'fse {" ".join(args)} imports {heavy[:10]}: import them in the command that needs them'
