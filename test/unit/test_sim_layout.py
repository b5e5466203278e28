"""The simulator's layout: outside ``sim/`` only the CLI uses the simulator; the rest reads truth files.

``sim.truth`` (the truth file) imports no other module of ``sim`` and ``sim/__init__`` imports nothing,
so the estimation pipeline, the report and the fleet read a truth file without loading worlds, sensors
or scipy's signal and special functions.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / 'flight_state_estimator'
SIMULATOR_USERS = {'flight_state_estimator/cli/commands.py'}  # `fse simulate` and `fse demo`


def imported_modules(path: Path) -> set[str]:
    """Absolute names of every module ``path`` imports, at any level (functions included)."""
    parts = list(path.relative_to(ROOT).with_suffix('').parts)
    package = parts[:-1]  # the package a relative import starts from (also for an __init__)
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            module = '.'.join(base + ([node.module] if node.module else []))
            names |= {module} | {f'{module}.{alias.name}' for alias in node.names}
    return names


def sim_modules(names: set[str]) -> set[str]:
    return {n for n in names if n.startswith('flight_state_estimator.sim.') and n.count('.') == 2}


def test_outside_sim_only_the_cli_imports_more_than_the_truth_file():
    for path in sorted(PACKAGE.rglob('*.py')):
        relative = path.relative_to(ROOT).as_posix()
        if relative.startswith('flight_state_estimator/sim/') or relative in SIMULATOR_USERS:
            continue
        assert sim_modules(imported_modules(path)) <= {'flight_state_estimator.sim.truth'}, relative


def test_the_truth_file_module_imports_nothing_else_of_sim():
    assert not sim_modules(imported_modules(PACKAGE / 'sim' / 'truth.py'))
    assert not imported_modules(PACKAGE / 'sim' / '__init__.py')


def test_reading_a_truth_file_does_not_load_the_simulator(tmp_path):
    code = ('import json, sys\n'
            'from flight_state_estimator.sim.truth import load_truth\n'
            f'assert load_truth({str(tmp_path / "bag")!r}) is None\n'
            'loaded = [m for m in sys.modules if m.startswith("flight_state_estimator.sim")]\n'
            'print(json.dumps(sorted(loaded)))\n')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert json.loads(proc.stdout) == ['flight_state_estimator.sim', 'flight_state_estimator.sim.truth']
