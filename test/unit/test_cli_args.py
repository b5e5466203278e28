"""`fse` argument handling, exit codes and start-up cost, with the pipeline replaced by fakes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from flight_state_estimator import cli, pipeline, replay_args
from flight_state_estimator.cli import commands, dispatch
from flight_state_estimator.cli.parser import build_parser
from flight_state_estimator.errors import BagError, InputError

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def fake_run(monkeypatch):
    """Replace the estimate by a recorder; returns the list of Settings it was called with."""
    calls = []

    def run(settings, progress=None, **kwargs):
        calls.append(settings)
        outputs = SimpleNamespace(parameters=[], summary={'iterations': 3})
        converged = calls[-1].values.get('gravity') != 1.0
        return pipeline.RunResult(outputs, status='converged' if converged else 'not_converged',
                                  message='cost still decreasing', output_bag=settings.output_bag)

    monkeypatch.setattr(pipeline, 'run', run)
    monkeypatch.setattr(pipeline, 'parameter_table', lambda result, truth=None: 'TABLE')
    monkeypatch.setattr(pipeline, 'load_truth', lambda path: None)
    return calls


def test_parser_estimate_arguments():
    args = build_parser().parse_args(['estimate', 'in', '-o', 'out', '-c', 'xv5_transition', '--set',
                                          'a=1', '--set', 'b=[1,2]', '--storage', 'sqlite3', '--overwrite'])
    assert (args.input, args.output, args.config) == ('in', 'out', 'xv5_transition')
    assert args.sets == ['a=1', 'b=[1,2]']
    assert (args.storage, args.overwrite, args.func) == ('sqlite3', True, commands.cmd_estimate)


def test_estimate_without_a_config_generates_one_and_names_a_missing_input(capsys, tmp_path):
    assert cli.main(['estimate', str(tmp_path / 'in'), '-o', str(tmp_path / 'out')]) == 4
    err = capsys.readouterr().err
    assert err.startswith('fse: error: Reading ') and 'no such file or directory' in err
    assert err.count('\n') == 1


def test_a_fleet_without_a_config_names_its_missing_inputs(capsys, tmp_path):
    pytest.importorskip('distributed')
    assert cli.main(['estimate', str(tmp_path / 'a'), str(tmp_path / 'b'), '-o', str(tmp_path / 'out')]) == 4
    err = capsys.readouterr().err
    missing = f'{tmp_path / "a"}, {tmp_path / "b"}'
    assert err == (f'fse: error: {missing}: no such bag or log (give rosbag2 folders, .mcap, .db3, ROS 1 '
                   '.bag, PX4 .ulg, ArduPilot .bin / .log)\n')


def test_storage_choices_are_checked(capsys):
    with pytest.raises(SystemExit):
        cli.main(['estimate', 'in', '-c', 'x', '--storage', 'zip'])
    assert "invalid choice: 'zip'" in capsys.readouterr().err


def test_simulate_and_demo_arguments():
    args = build_parser().parse_args(['simulate', '--scenario', 'wake_vortex', '--seed', '4', '-o', 'b',
                                          '--duration', '12.5'])
    assert (args.scenario, args.seed, args.output) == ('wake_vortex', 4, 'b')
    assert (args.duration, args.storage) == (12.5, 'mcap')
    assert build_parser().parse_args(['demo']).output == commands.DEMO_DIR


def test_command_line_arguments_override_the_config(fake_run, tmp_path, capsys):
    code = cli.main(['estimate', 'IN', '-o', 'OUT', '-c', 'xv5_transition', '--set', 'output_bag=ignored',
                     '--set', 'imu.gyro_noise_density=0.001', '--storage', 'sqlite3', '--overwrite'])
    assert code == 0
    (settings,) = fake_run
    assert (settings.input_bag, settings.output_bag, settings.output_storage) == ('IN', 'OUT', 'sqlite3')
    assert settings.overwrite and settings.estimator.imu.gyro_noise_density == 0.001
    out = capsys.readouterr().out
    assert out.startswith('TABLE\n') and 'converged after 3 iterations; wrote OUT' in out


def test_quiet_and_verbose_are_accepted_before_and_after_the_command():
    parse = build_parser().parse_args
    assert parse(['estimate', 'in', '-c', 'x']).quiet == 0
    assert parse(['-q', 'estimate', 'in', '-c', 'x']).quiet == 1
    assert parse(['estimate', 'in', '-c', 'x', '--quiet']).quiet == 1
    assert parse(['report', 'out', '-o', 'r.html', '-v']).verbose == 1


def test_json_puts_only_json_on_stdout(fake_run, capsys):
    code = cli.main(['estimate', 'IN', '-o', 'OUT', '-c', 'xv5_transition', '--json'])
    assert code == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    assert (data['input_bag'], data['output_bag']) == ('IN', 'OUT')
    assert (data['converged'], data['iterations']) == (True, 3)
    assert data['parameters'] == [] and data['report'] == []
    assert 'converged after 3 iterations; wrote OUT' in captured.err


def test_report_needs_an_output_path(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(['report', 'OUT'])
    assert exit_.value.code == 2 and '-o/--output' in capsys.readouterr().err


def test_not_converged_warns_and_exits_6(fake_run, capsys):
    code = cli.main(['estimate', 'IN', '-o', 'OUT', '-c', 'xv5_transition', '--set', 'gravity=1'])
    assert code == pipeline.EXIT_NOT_CONVERGED == 6
    err = capsys.readouterr().err
    assert err == 'fse: warning: not converged: cost still decreasing; wrote OUT\n'


def test_config_error_is_one_line_with_exit_2(capsys):
    code = cli.main(['estimate', 'IN', '-o', 'OUT', '-c', 'xv5_transition',
                     '--set', 'pose.postion_sigma=[1,1,1]', '--set', 'air_data.sigma=[0.3,0.3]'])
    assert code == 2
    err = capsys.readouterr().err
    assert err == ("fse: error: --set: 'air_data.sigma' must be 3 numbers >= 0, got [0.3, 0.3]; unknown key "
                   "'pose.postion_sigma' (did you mean 'pose.position_sigma'?)\n")


@pytest.mark.parametrize('error', [BagError('out: output bag exists'), InputError('in: topic /imu missing')])
def test_every_fse_error_is_one_line_and_its_exit_code(monkeypatch, capsys, error):
    def fail(settings, progress=None, **kwargs):
        raise error

    monkeypatch.setattr(pipeline, 'run', fail)
    assert cli.main(['estimate', 'IN', '-c', 'xv5_transition']) == error.exit_code
    assert capsys.readouterr().err == f'fse: error: {error}\n'


def test_multi_line_messages_are_joined(monkeypatch, capsys):
    monkeypatch.setattr(pipeline, 'run', lambda s, *a, **kw: (_ for _ in ()).throw(InputError('a\n  b')))
    cli.main(['estimate', 'IN', '-c', 'xv5_transition'])
    assert capsys.readouterr().err == 'fse: error: a b\n'


def test_unknown_config_name(capsys):
    assert cli.main(['estimate', 'IN', '-c', 'no_such_config']) == 2
    err = capsys.readouterr().err
    assert "fse: error: config 'no_such_config' is neither a file nor a shipped config" in err


def test_config_command_prints_a_readable_params_file(tmp_path, capsys):
    assert cli.main(['config', '-c', 'wake_vortex', '--set', 'gravity=9.8']) == 0
    path = tmp_path / 'effective.yaml'
    path.write_text(capsys.readouterr().out)
    from flight_state_estimator import params as config

    values = config.validate([('x', config.read_params_file(path))])
    assert values['gravity'] == 9.8 and values['parameters.fixed'] == ['x0', 'y0', 'z0']


def test_config_keys_and_list(capsys):
    assert cli.main(['config', '--keys']) == 0
    assert '| `pose.position_sigma` |' in capsys.readouterr().out
    assert cli.main(['config', '--list']) == 0
    assert 'xv5_transition\t' in capsys.readouterr().out


def test_logging_goes_to_stderr_at_info(capsys):
    import logging

    dispatch._setup_logging(0)
    logging.getLogger('flight_state_estimator.core.estimator').info('iteration 1: cost 3')
    logging.getLogger('flight_state_estimator').warning('careful')
    logging.getLogger('flight_state_estimator').debug('hidden')
    assert capsys.readouterr().err == 'fse: iteration 1: cost 3\nfse: warning: careful\n'


_PROBE = """
import json, sys
from flight_state_estimator import cli
try:
    cli.main(sys.argv[1:])
except SystemExit:
    pass
heavy = sorted(m for m in sys.modules
               if m.split('.')[0] in {'numpy', 'scipy', 'rosbags', 'rclpy', 'yaml', 'matplotlib'})
print(json.dumps(heavy))
"""


@pytest.mark.parametrize('argv', [['--help'], ['estimate', '--help'], ['report', '--help'],
                                  ['replay', '--help'], ['--version']])
def test_help_imports_nothing_heavy(argv):
    """`fse --help` must start fast: no numpy, scipy, rosbags, rclpy, matplotlib or even yaml is imported."""
    proc = subprocess.run([sys.executable, '-c', _PROBE, *argv], capture_output=True, text=True, cwd=ROOT,
                          check=True, env={**os.environ, 'PYTHONPATH': str(ROOT)})
    assert json.loads(proc.stdout.splitlines()[-1]) == []


_OWN_PROBE = """
import json, sys
from flight_state_estimator import cli
try:
    cli.main(sys.argv[1:])
except SystemExit:
    pass
print(json.dumps(sorted(m for m in sys.modules if m.startswith('flight_state_estimator'))))
"""


def test_help_loads_only_the_command_line_modules():
    """`fse --help` loads the cli package, its argument modules and the light errors/outputs, nothing else of
    the package (a module-level import of pipeline, config, bagio... in cli would pull numpy in)."""
    proc = subprocess.run([sys.executable, '-c', _OWN_PROBE, '--help'], capture_output=True, text=True,
                          cwd=ROOT, check=True, env={**os.environ, 'PYTHONPATH': str(ROOT)})
    loaded = set(json.loads(proc.stdout.splitlines()[-1]))
    package = 'flight_state_estimator'
    cli_modules = {f'{package}.cli{part}' for part in ('', '.commands', '.dispatch', '.output', '.parser')}
    light = {f'{package}.{name}' for name in ('errors', 'outputs', 'replay_args')}
    assert loaded == {package, *light, *cli_modules}


def test_only_the_node_and_replay_import_rclpy():
    import ast

    importers = set()
    for path in sorted((ROOT / 'flight_state_estimator').rglob('*.py')):
        tree = ast.parse(path.read_text())
        names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module or '' for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        if any(n.split('.')[0] == 'rclpy' for n in names):
            importers.add(path.relative_to(ROOT).as_posix())
    node = {path for path in importers if path.startswith('flight_state_estimator/node/')}
    assert node and importers - node == {'flight_state_estimator/replay.py'}


def test_ros_args_only_apply_to_replay(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(['info', 'bag', '--ros-args', '-r', 'a:=b'])
    assert exit_info.value.code == 2 and '--ros-args only applies to fse replay' in capsys.readouterr().err
    assert replay_args.split_ros_args(['BAG', '--rate', '2', '--ros-args', '-r', 'a:=b']) == (
        ['BAG', '--rate', '2'], ['--ros-args', '-r', 'a:=b'])


@pytest.mark.parametrize('argv, message', [
    (['replay'], 'give an output bag to replay, --input BAG, or both'),
    (['replay', 'x', '--rate', '0'], '--rate must be a finite number > 0, got 0'),
    (['replay', 'x', '--start', '-1', '--delay', '-2'],
     '--start must be a finite number >= 0, got -1; --delay must be a finite number >= 0, got -2'),
    (['replay', 'x', '--rate', 'nan'], '--rate must be a finite number > 0, got nan'),
    (['replay', 'x', '--rate', 'inf'], '--rate must be a finite number > 0, got inf'),
    (['replay', 'x', '--delay', 'nan'], '--delay must be a finite number >= 0, got nan'),
    (['replay', 'x', '--start', 'inf'], '--start must be a finite number >= 0, got inf'),
    (['replay', 'x', '--start', 'nan'], '--start must be a finite number >= 0, got nan'),
])
def test_replay_arguments_are_checked_in_one_line(argv, message, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith('fse: error: ') and message in err and len(err.splitlines()) == 1


def test_replay_of_a_missing_bag_is_a_bag_error(tmp_path, capsys):
    assert cli.main(['replay', str(tmp_path / 'nothing')]) == 4
    assert 'no such file or directory' in capsys.readouterr().err


def test_the_cli_offers_exactly_the_simulator_scenarios():
    """cli keeps its own copy (it must not import the simulator to start fast); they must agree."""
    from flight_state_estimator.sim import flight as simulate

    assert commands.SCENARIOS == simulate.SCENARIOS
