"""mypy has nothing to say about the package, with the repository's mypy.ini (strict for ``core/``).

CI runs pytest only, so the type check runs here. mypy's incremental cache (.mypy_cache in the
repository root) makes a second run take seconds; a cold one takes about 40 s on a 2-core machine.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_mypy_is_clean():
    proc = subprocess.run([sys.executable, '-m', 'mypy', '--no-error-summary', '--hide-error-context'],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f'mypy (mypy.ini) reports:\n{proc.stdout}{proc.stderr}'


def test_the_package_says_it_is_typed():
    assert (ROOT / 'flight_state_estimator' / 'py.typed').is_file()
    assert "package_data={package_name: ['py.typed']}" in (ROOT / 'setup.py').read_text()
