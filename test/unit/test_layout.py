"""The package layout reads at a glance: every module says its one job in the first line of its docstring,
and none is over about 600 lines unless its docstring says why it stays one module."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / 'flight_state_estimator'
MODULES = sorted(PACKAGE.rglob('*.py'))
MAX_LINES = 600
#: How a longer module's docstring states its reason ("One module of ~850 lines on purpose: ...").
REASON = 'on purpose'


@pytest.mark.parametrize('path', MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_every_module_says_its_job_and_keeps_to_one(path):
    text = path.read_text(encoding='utf-8')
    doc = ast.get_docstring(ast.parse(text))
    assert doc and doc.splitlines()[0].strip(), f'{path.name}: no docstring saying what the module holds'
    lines = text.count('\n')
    if lines > MAX_LINES:
        assert REASON in ' '.join(doc.split()), (
            f'{path.relative_to(PACKAGE)}: {lines} lines; split it by job, or say in its docstring why it '
            f'stays one module ("... {REASON}: ...")')
