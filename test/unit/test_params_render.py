"""Text generated from the schema: the comments of the shipped parameters files (``params.render``)."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from flight_state_estimator.errors import ConfigError
from flight_state_estimator.params import render
from flight_state_estimator.params.files import params_from_text
from flight_state_estimator.params.schema import DYNAMIC, SCHEMA, SECTIONS, SOURCE_FIELDS

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted(p.stem for p in (ROOT / 'config').glob('*.yaml'))

SMALL = """# my flight: a header of the file's own
#   kept as it is
estimator:
  ros__parameters:
    gravity: 9.81   # whatever was written here before. Here: measured on the apron.
    solver:
      max_iterations: 40  # stale text
      cost_tolerance: 1e-9
"""


def test_the_shipped_configs_are_found():
    assert {'xv5_transition', 'wake_vortex', 'gnss_ahrs', 'multi_source', 'calibration', 'platform'} <= set(
        SHIPPED)


@pytest.mark.parametrize('name', SHIPPED)
def test_shipped_config_comments_are_generated_from_the_schema(name):
    text = (ROOT / 'config' / f'{name}.yaml').read_text()
    assert render.annotate(text, name) == text, (
        f'config/{name}.yaml: its comments differ from the schema; run '
        '`python -m flight_state_estimator.params config/*.yaml`')


def test_annotate_keeps_values_header_and_notes_and_writes_the_schema_text():
    out = render.annotate(SMALL)
    assert out.startswith('# my flight: a header of the file\'s own\n#   kept as it is\nestimator:\n'
                          '  ros__parameters:\n')
    assert params_from_text(out, 'out') == params_from_text(SMALL, 'in') == {
        'gravity': 9.81, 'solver.max_iterations': 40, 'solver.cost_tolerance': 1e-9}
    flat = ' '.join(' '.join(line.split('#', 1)[-1].split()) for line in out.splitlines())
    assert 'Gravity magnitude. Unit m^2' not in flat and 'Gravity magnitude. Unit m/s^2; default 9.80665. ' \
        'Here: measured on the apron.' in flat
    assert 'stale text' not in out and 'whatever was written' not in out
    assert 'Most quasi-linearization (Gauss-Newton) iterations. Default 30.' in flat
    assert '# use_sim_time: false' in out and '# initial_guess:' in out and '# prior:' in out
    assert render.annotate(out) == out  # stable


def test_every_value_line_gets_a_comment_within_the_width():
    out = render.annotate((ROOT / 'config' / 'multi_source.yaml').read_text())
    for line in out.splitlines():
        assert len(line) <= render.WIDTH, line
        if re.match(r'^\s*[a-z_]+:\s*[^\s#]', line):  # a key with a value
            assert '#' in line, line


def test_a_changed_description_changes_the_comments(monkeypatch):
    changed = tuple(dataclasses.replace(e, description='The pull of the earth.') if e.key == 'gravity' else e
                    for e in SCHEMA)
    monkeypatch.setattr(render, 'SCHEMA', changed)
    text = (ROOT / 'config' / 'xv5_transition.yaml').read_text()
    out = render.annotate(text)
    assert out != text and '# The pull of the earth. Unit m/s^2; default 9.80665.' in out


def test_the_schema_text_leaves_the_note_marker_to_the_files():
    texts = [e.description for e in SCHEMA] + [d.description for d in DYNAMIC + SOURCE_FIELDS]
    assert not [t for t in texts if render.NOTE.strip() in t]
    sections = {e.key.rsplit('.', 1)[0] for e in SCHEMA if '.' in e.key} | {d.prefix for d in DYNAMIC}
    assert sections <= set(SECTIONS), 'every group of keys needs its SECTIONS title'


def test_values_are_written_as_ros_and_fse_read_them():
    cases = {1e-9: '1.0e-9', 1e12: '1.0e+12', 0.001: '0.001', 9.80665: '9.80665', 12345678.5: '1.23456785e+7',
             -2.5e-7: '-2.5e-7', 3: '3', True: 'true', '': "''", 'true': "'true'", '/imu': '/imu',
             '1.5': "'1.5'", (0.0, 1.0): '[0.0, 1.0]', ('x0', 'y0'): '[x0, y0]'}
    for value, text in cases.items():
        assert render._yaml(value) == text
        back = params_from_text(f'estimator:\n  ros__parameters:\n    k: {text}\n', 'case')['k']
        assert back == (list(value) if isinstance(value, tuple) else value)


def test_annotate_refuses_a_file_that_does_not_validate():
    with pytest.raises(ConfigError, match=r"unknown key 'gravty' \(did you mean 'gravity'\?\)"):
        render.annotate('estimator:\n  ros__parameters:\n    gravty: 9.8\n')


def test_the_command_rewrites_only_what_differs(tmp_path, capsys):
    path = tmp_path / 'mine.yaml'
    path.write_text(SMALL)
    assert render.main([str(path)]) == 0 and render.annotate(SMALL) == path.read_text()
    assert 'comments regenerated' in capsys.readouterr().out
    assert render.main([str(path)]) == 0 and capsys.readouterr().out == ''
    assert render.main([]) == 2
