"""The one parameter schema: every validation rule, file loading, --set, shipped configs."""

from __future__ import annotations

import ast
import dataclasses
import math
import re
import sys
import time
import typing
from pathlib import Path

import pytest

from flight_state_estimator import params as config
from flight_state_estimator.core.options import (
    AirDataOptions,
    EstimatorOptions,
    ImuOptions,
    PoseOptions,
    RepairOptions,
    SegmentOptions,
    SolverOptions,
)
from flight_state_estimator.errors import ConfigError
from flight_state_estimator.params.names import FrameNames, TopicNames

ROOT = Path(__file__).resolve().parents[2]


def check(**flat: object) -> dict:
    """Validate flat keys (``pose__position_sigma`` stands for ``pose.position_sigma``)."""
    return config.validate([('test', {k.replace('__', '.'): v for k, v in flat.items()})])


def write(tmp_path: Path, text: str, name: str = 'c.yaml') -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------------------------------ schema


def test_schema_covers_every_estimator_option():
    covered = {e.key for e in config.SCHEMA}
    for prefix, cls in [('imu', ImuOptions), ('pose', PoseOptions), ('air_data', AirDataOptions),
                        ('solver', SolverOptions), ('segments', SegmentOptions)]:
        for f in dataclasses.fields(cls):
            assert f'{prefix}.{f.name}' in covered, f'{cls.__name__}.{f.name} has no config key'
    repair_keys = {'max_bad_fraction': 'input.max_bad_fraction', 'clock_jump': 'input.clock_jump',
                   'accel_range': 'imu.accel_range', 'gyro_range': 'imu.gyro_range',
                   'gap_factor': 'imu.gap_factor', 'gap_policy': 'imu.gap_policy',
                   'max_bridge': 'imu.max_bridge', 'max_speed': 'air_data.max_speed',
                   'outlier_distance': 'input.outlier_distance', 'max_rotation_step': 'imu.max_rotation_step'}
    assert {f.name for f in dataclasses.fields(RepairOptions)} == set(repair_keys)
    assert set(repair_keys.values()) <= covered
    grouped = {'imu', 'pose', 'air_data', 'solver', 'repair', 'segments'}
    top = {f.name for f in dataclasses.fields(EstimatorOptions)} - grouped
    assert top == {'fixed', 'initial_guess', 'prior', 'window', 'gravity', 'sources', 'map_origin'}  # by hand


def test_defaults_give_the_core_defaults():
    assert config.estimator_options(check()) == EstimatorOptions()


def test_every_entry_has_a_description_and_a_valid_default():
    for e in config.SCHEMA:
        assert e.description and e.rule()
        assert config.validate([('defaults', {e.key: e.default})])[e.key] == e.default


def test_keys_of_the_brief_have_their_defaults():
    v = check()
    assert (v['input_bag'], v['output_bag'], v['output_storage'], v['overwrite']) == ('', '', 'mcap', False)
    assert (v['topics.odometry'], v['topics.bias_gyro'], v['topics.parameters']) == (
        '/fse/odometry', '/fse/bias/gyro', '/fse/parameters')
    assert (v['frames.map'], v['frames.base_link']) == ('map', 'base_link')
    assert (v['solver.max_iterations'], v['solver.uncertainty']) == (30, 'process_noise')
    assert v['gravity'] == 9.80665
    assert v['pose.estimate_attitude_bias'] == [True, True, True]
    assert v['pose.zero_weight_windows'] == [] and v['parameters.fixed'] == []


def test_entry_by_key_knows_dynamic_groups():
    assert config.entry_by_key('prior.yaw0').prefix == 'prior'
    assert config.entry_by_key('initial_guess.accel_bias_x').prefix == 'initial_guess'
    assert config.entry_by_key('prior.nope') is None
    assert config.entry_by_key('gravity').unit == 'm/s^2'


def test_schema_markdown_lists_every_key():
    table = config.schema_markdown()
    for e in config.SCHEMA:
        assert f'| `{e.key}` |' in table
    assert '`prior.<name>`' in table and '`initial_guess.<name>`' in table


# ------------------------------------------------------------------------------------------ rules


def test_unknown_key_suggests_the_close_one():
    with pytest.raises(ConfigError, match=r"^test: unknown key 'pose\.postion_sigma' \(did you mean "
                                          r"'pose\.position_sigma'\?\)$"):
        check(pose__postion_sigma=[1, 1, 1])


def test_unknown_key_without_a_close_match():
    with pytest.raises(ConfigError, match=r"^test: unknown key 'completely_else'$"):
        check(completely_else=1)


def test_unknown_parameter_name_in_dynamic_keys():
    with pytest.raises(ConfigError, match=r"unknown parameter name in 'prior\.yaw00' \(did you mean "
                                          r"'prior\.yaw0'\?\) \(names: fse config --keys"):
        check(prior__yaw00=[0.5, 0.1])


def test_dynamic_group_needs_names():
    with pytest.raises(ConfigError, match=r"'prior' needs parameter names below it, e\.g\. prior: \{yaw0: "):
        check(prior=[])


def test_path_must_be_a_string():
    with pytest.raises(ConfigError, match=r"'input_bag' must be a path \(a string; '' = none\), got 5"):
        check(input_bag=5)


def test_report_must_be_html_or_pdf():
    assert check(report='out/flight.HTML')['report'] == 'out/flight.HTML'
    assert check(report='flight.pdf')['report'] == 'flight.pdf' and check()['report'] == ''
    with pytest.raises(ConfigError, match=r"^test: 'report' must be a path ending in \.html or \.pdf \(''"
                                          r" = none\), got 'flight\.png'$"):
        check(report='flight.png')
    assert config.parse_set(['report=on.pdf']) == {'report': 'on.pdf'}  # a path stays a string


def test_topic_must_be_a_ros_name():
    with pytest.raises(ConfigError, match=r"'topics\.imu' must be a ROS topic name, got 'my imu'"):
        check(topics__imu='my imu')
    assert check(topics__imu='~/imu', topics__pose='relative/pose')['topics.imu'] == '~/imu'


def test_frame_must_not_start_with_a_slash():
    with pytest.raises(ConfigError, match=r"'frames\.map' must be a frame id \(no leading /\), got '/map'"):
        check(frames__map='/map')


def test_choice_lists_the_choices_and_suggests():
    with pytest.raises(ConfigError, match=r"'output_storage' must be one of mcap, sqlite3, got 'mcpa' "
                                          r"\(did you mean 'mcap'\?\)"):
        check(output_storage='mcpa')


def test_attitude_model_choice():
    with pytest.raises(ConfigError, match=r"'pose\.attitude_model' must be one of euler, misalignment"):
        check(pose__attitude_model='quaternion')


def test_bool_must_be_true_or_false():
    with pytest.raises(ConfigError, match=r"'overwrite' must be true or false, got 'maybe'"):
        check(overwrite='maybe')
    with pytest.raises(ConfigError, match=r"'keep_alive' must be true or false, got 1"):
        check(keep_alive=1)


def test_int_bounds_and_type():
    with pytest.raises(ConfigError, match=r"'solver\.max_iterations' must be an integer >= 1, got 0"):
        check(solver__max_iterations=0)
    with pytest.raises(ConfigError, match=r"'solver\.max_iterations' must be an integer >= 1, got 2\.5"):
        check(solver__max_iterations=2.5)
    with pytest.raises(ConfigError, match=r"'solver\.max_iterations' must be an integer >= 1, got true"):
        check(solver__max_iterations=True)
    assert check(solver__max_iterations=12.0)['solver.max_iterations'] == 12


def test_float_exclusive_bound():
    with pytest.raises(ConfigError, match=r"'gravity' must be a number > 0, got 0"):
        check(gravity=0)


def test_float_inclusive_bound():
    with pytest.raises(ConfigError, match=r"'imu\.gyro_noise_density' must be a number >= 0, got -0\.1"):
        check(imu__gyro_noise_density=-0.1)


def test_float_must_be_finite_and_numeric():
    with pytest.raises(ConfigError, match=r"'window\.start' must be a number >= 0, got nan"):
        check(window__start=math.nan)
    with pytest.raises(ConfigError, match=r"'linger' must be a number >= 0, got '1 s'"):
        check(linger='1 s')


def test_integers_are_accepted_where_floats_are_expected():
    v = check(gravity=9, pose__position_sigma=[0, 1, 2], prior__yaw0=[1, 2], initial_guess__x0=3)
    assert v['gravity'] == 9.0 and isinstance(v['gravity'], float)
    sigma = v['pose.position_sigma']
    assert sigma == [0.0, 1.0, 2.0] and all(isinstance(x, float) for x in sigma)
    assert v['prior.yaw0'] == [1.0, 2.0] and v['initial_guess.x0'] == 3.0


def test_vec3_needs_three_numbers():
    with pytest.raises(ConfigError,
                       match=r"^test: 'air_data\.sigma' must be 3 numbers >= 0, got \[0\.3, 0\.3\]$"):
        check(air_data__sigma=[0.3, 0.3])


def test_vec3_needs_non_negative_numbers():
    with pytest.raises(ConfigError,
                       match=r"'pose\.attitude_sigma' must be 3 numbers >= 0, got \[0\.1, -0\.1, 0\]"):
        check(pose__attitude_sigma=[0.1, -0.1, 0])
    with pytest.raises(ConfigError, match=r"'pose\.position_sigma' must be 3 numbers >= 0, got 0\.5"):
        check(pose__position_sigma=0.5)


def test_flags3_needs_three_booleans():
    with pytest.raises(ConfigError, match=r"'imu\.estimate_gyro_bias' must be 3 booleans \(true/false\), "
                                          r"got \[1, 1, 1\]"):
        check(imu__estimate_gyro_bias=[1, 1, 1])


def test_windows_need_pairs():
    with pytest.raises(ConfigError, match=r"'air_data\.zero_weight_windows' must be a flat list of start, "
                                          r"end pairs in s \(0 <= start < end\), got \[11\.0\]"):
        check(air_data__zero_weight_windows=[11.0])


def test_windows_need_start_before_end():
    with pytest.raises(ConfigError, match=r"'pose\.zero_weight_windows' must be a flat list .* got \[5, 3\]"):
        check(pose__zero_weight_windows=[5, 3])
    with pytest.raises(ConfigError, match=r"'pose\.zero_weight_windows' must be .* got \[-1, 3\]"):
        check(pose__zero_weight_windows=[-1, 3])
    assert check(pose__zero_weight_windows=[1, 2, 5, 6])['pose.zero_weight_windows'] == [1.0, 2.0, 5.0, 6.0]


def test_fixed_names_are_checked_with_suggestions():
    with pytest.raises(ConfigError, match=r"'parameters\.fixed' has unknown parameter names 'x00' \(did you "
                                          r"mean 'x0'\?\), 'zzz' \(names: x0, y0, z0"):
        check(parameters__fixed=['x00', 'y0', 'zzz'])


def test_fixed_must_be_a_list_of_strings():
    with pytest.raises(ConfigError, match=r"'parameters\.fixed' must be a list of parameter names, got 'x0'"):
        check(parameters__fixed='x0')


def test_initial_guess_must_be_a_number():
    with pytest.raises(ConfigError, match=r"'initial_guess\.yaw0' must be a number, got 'north'"):
        check(initial_guess__yaw0='north')


def test_prior_needs_value_and_positive_sigma():
    with pytest.raises(ConfigError, match=r"'prior\.gyro_bias_z' must be \[value, sigma\] with sigma > 0, "
                                          r"got \[0, 0\]"):
        check(prior__gyro_bias_z=[0, 0])
    with pytest.raises(ConfigError, match=r"'prior\.x0' must be \[value, sigma\] with sigma > 0, got 1\.0"):
        check(prior__x0=1.0)


def test_window_end_after_start():
    with pytest.raises(ConfigError, match=r"'window\.end' must be 0 \(to the end\) or > window\.start "
                                          r"\(10\), got 5"):
        check(window__start=10, window__end=5)


def test_attitude_parameter_names_follow_the_model():
    with pytest.raises(ConfigError, match=r"'parameters\.fixed': parameter 'pose_misalignment_x' does not "
                                          r"exist with pose\.attitude_model 'euler'"):
        check(parameters__fixed=['pose_misalignment_x'])
    with pytest.raises(ConfigError, match=r"'prior\.pose_roll_bias': parameter 'pose_roll_bias' does not "
                                          r"exist with pose\.attitude_model 'misalignment'"):
        check(pose__attitude_model='misalignment', prior__pose_roll_bias=[0, 0.1])


def test_every_problem_is_reported_at_once_grouped_by_source():
    layers = [('config/x.yaml', {'pose.postion_sigma': [1, 1, 1], 'air_data.sigma': [0.3, 0.3]}),
              ('--set', {'gravity': -1})]
    with pytest.raises(ConfigError) as err:
        config.validate(layers)
    assert str(err.value) == (
        "config/x.yaml: 'air_data.sigma' must be 3 numbers >= 0, got [0.3, 0.3]; unknown key "
        "'pose.postion_sigma' (did you mean 'pose.position_sigma'?); --set: 'gravity' must be a number > 0, "
        'got -1')
    assert err.value.exit_code == 2


def test_later_layers_win():
    v = config.validate([('a', {'gravity': 9.0}), ('b', {'gravity': 9.5})])
    assert v['gravity'] == 9.5


# ------------------------------------------------------------------------------------------ options


def test_estimator_options_mapping():
    v = check(window__start=2, pose__zero_weight_windows=[1, 2, 3, 4], parameters__fixed=['x0', 'x0', 'y0'],
              prior__yaw0=[0.5, 0.1], initial_guess__roll0=0.1, solver__uncertainty='cramer_rao')
    opts = config.estimator_options(v)
    assert opts.window == (2.0, math.inf)
    assert opts.pose.zero_weight_windows == ((1.0, 2.0), (3.0, 4.0))
    assert opts.fixed == ('x0', 'y0')
    assert opts.prior == {'yaw0': (0.5, 0.1)} and opts.initial_guess == {'roll0': 0.1}
    assert opts.solver.uncertainty == 'cramer_rao'
    assert config.estimator_options(check(window__start=1, window__end=5)).window == (1.0, 5.0)


def test_check_runnable_needs_an_input_bag_and_something_to_fit():
    settings = config.build_settings(check())
    with pytest.raises(ConfigError,
                       match=r"'input_bag' is required .*; nothing to fit: pose\.position_sigma"):
        config.check_runnable(settings)
    config.check_runnable(config.build_settings(check(input_bag='x', air_data__sigma=[0.3, 0.3, 0.3])))


def test_build_settings_uses_the_topic_and_frame_names():
    s = config.build_settings(check(topics__imu='/a/imu', frames__map='world', output_storage='sqlite3'))
    assert s.topics == dataclasses.replace(TopicNames(), imu='/a/imu')
    assert s.frames == FrameNames(map='world', base_link='base_link')
    assert s.output_storage == 'sqlite3' and s.values['topics.imu'] == '/a/imu'
    hints = typing.get_type_hints(config.Settings)
    assert (hints['topics'], hints['frames']) == (TopicNames, FrameNames)


def test_params_imports_no_bag_io_node_or_cli():
    allowed = {'flight_state_estimator.core.options', 'flight_state_estimator.errors', 'yaml'}
    package = ROOT / 'flight_state_estimator' / 'params'
    for path in package.glob('*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 2:
                names = [f'flight_state_estimator.{node.module or node.names[0].name}']
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or '']
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue  # within params (level 1)
            for name in names:
                ok = name in allowed or name.split('.')[0] in sys.stdlib_module_names
                assert ok, f'{path.name} imports {name}: params may use the core options and errors only'


# ------------------------------------------------------------------------------------------ files


def test_shipped_configs_match_the_scenarios():
    shipped = config.shipped_configs()
    assert {'xv5_transition', 'wake_vortex', 'gnss_ahrs', 'calibration', 'platform'} <= set(shipped)
    xv5 = config.load_settings('xv5_transition').estimator
    assert xv5.pose.position_sigma == (0.6, 0.6, 0.6) and xv5.pose.attitude_sigma == (0.0035, 0.0035, 0.0)
    assert xv5.pose.estimate_attitude_bias == (True, True, False) and xv5.air_data.sigma == (0.0, 0.0, 0.0)
    assert (xv5.imu.accel_noise_density, xv5.imu.gyro_noise_density) == (0.002, 0.0001)  # = simulator
    wake = config.load_settings('wake_vortex').estimator
    assert wake.pose.position_sigma == (0.0, 0.0, 0.0) and wake.pose.attitude_sigma == (0.0035,) * 3
    assert wake.air_data.sigma == (0.3,) * 3 and wake.air_data.zero_weight_windows == ((9.0, 21.0),)
    assert wake.fixed == ('x0', 'y0', 'z0') and wake.pose.estimate_attitude_bias == (True, True, True)
    assert wake.prior == {'pose_yaw_bias': (0.0, 0.0175)}  # yaw bias and yaw0 are one unknown otherwise
    gnss = config.load_settings('gnss_ahrs').estimator
    assert gnss.pose.position_sigma == (1.5, 1.5, 2.5) and gnss.pose.attitude_model == 'misalignment'
    assert gnss.pose.attitude_sigma == (0.005, 0.005, 0.017) and gnss.imu.accel_noise_density == 0.002
    assert gnss.air_data.sigma == (0.0, 0.0, 0.0)  # wind output only: fitting needs wind parameters


@pytest.mark.parametrize('name', ['xv5_transition', 'wake_vortex', 'gnss_ahrs', 'multi_source',
                                  'calibration', 'platform'])
def test_shipped_configs_set_and_comment_every_key(name):
    path = ROOT / 'config' / f'{name}.yaml'
    keys = set(config.read_params_file(path))
    schema = {e.key for e in config.SCHEMA}
    static = {k for k in keys if not k.startswith(('prior.', 'initial_guess.'))
              and (k in schema or not k.startswith('sources.'))}  # sources.<name>.*: test_config_sources
    assert static == {e.key for e in config.SCHEMA if not e.ros_own}  # use_sim_time: rclpy's, commented
    assert '# use_sim_time: false' in path.read_text()
    for line in path.read_text().splitlines():
        if re.match(r'^\s*[a-z_]+:\s*[^\s#]', line):  # a key with a value
            assert '#' in line, f'{name}: no comment on {line.strip()!r}'
    text = path.read_text()
    assert 'prior:' in text and '# initial_guess:' in text


def test_read_params_file_flattens_nested_keys(tmp_path):
    path = write(tmp_path, 'estimator:\n  ros__parameters:\n    pose:\n      position_sigma: [1, 1, 2]\n'
                           '    prior:\n      yaw0: [0.5, 0.1]\n    solver.max_iterations: 5\n')
    assert config.read_params_file(path) == {'pose.position_sigma': [1, 1, 2], 'prior.yaw0': [0.5, 0.1],
                                             'solver.max_iterations': 5}


def test_read_params_file_reads_exponents_as_floats(tmp_path):
    path = write(tmp_path, 'estimator:\n  ros__parameters:\n    solver:\n      cost_tolerance: 1e-6\n'
                           '      condition_limit: 2E+10\n')
    assert config.read_params_file(path) == {'solver.cost_tolerance': 1e-6, 'solver.condition_limit': 2e10}


def test_wildcard_then_named_section(tmp_path):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    gravity: 9.7\n    linger: 2.0\n'
                           '/estimator:\n  ros__parameters:\n    gravity: 9.8\n')
    assert config.read_params_file(path) == {'gravity': 9.8, 'linger': 2.0}


def test_single_other_node_name_is_accepted(tmp_path):
    path = write(tmp_path, 'my_estimator:\n  ros__parameters:\n    gravity: 9.7\n')
    assert config.read_params_file(path) == {'gravity': 9.7}


def test_several_node_sections_pick_ours_or_fail(tmp_path):
    ours = write(tmp_path, 'other:\n  ros__parameters: {a: 1}\n'
                           'estimator:\n  ros__parameters: {gravity: 9.7}\n')
    assert config.read_params_file(ours) == {'gravity': 9.7}
    path = write(tmp_path, 'a:\n  ros__parameters: {gravity: 1.0}\nb:\n  ros__parameters: {gravity: 2.0}\n')
    with pytest.raises(ConfigError, match=r"c\.yaml: sections for several nodes \(a, b\); expected one, or "
                                          r"one named 'estimator'"):
        config.read_params_file(path)


def test_section_without_ros_parameters(tmp_path):
    path = write(tmp_path, 'estimator:\n  gravity: 9.7\n')
    with pytest.raises(ConfigError, match=r"section 'estimator' must hold 'ros__parameters:'"):
        config.read_params_file(path)


def test_ros_parameters_without_node_name(tmp_path):
    path = write(tmp_path, 'ros__parameters:\n  gravity: 9.7\n')
    with pytest.raises(ConfigError, match=r"'ros__parameters' must be under a node name"):
        config.read_params_file(path)


@pytest.mark.parametrize('text', ['', '- a\n- b\n', 'just text\n'])
def test_not_a_params_file(tmp_path, text):
    with pytest.raises(ConfigError, match=r'c\.yaml: expected a ROS 2 parameters file'):
        config.read_params_file(write(tmp_path, text))


def test_yaml_syntax_error_names_the_line(tmp_path):
    path = write(tmp_path, 'estimator:\n  ros__parameters:\n    gravity: [1, 2\n')
    with pytest.raises(ConfigError, match=r'c\.yaml: not valid YAML: .*\(line \d+, column \d+\)'):
        config.read_params_file(path)


def test_unreadable_file(tmp_path):
    with pytest.raises(ConfigError, match=r'nope\.yaml: cannot read the config file'):
        config.read_params_file(tmp_path / 'nope.yaml')


def test_empty_map_is_refused_like_ros_does(tmp_path):
    path = write(tmp_path, 'estimator:\n  ros__parameters:\n    prior: {}\n')
    with pytest.raises(ConfigError, match=r"'prior' is an empty map, which ROS cannot parse"):
        config.read_params_file(path)


def test_mixed_int_and_float_list_is_refused_like_ros_does(tmp_path):
    path = write(tmp_path, 'estimator:\n  ros__parameters:\n    air_data:\n      sigma: [0, 0.3, 0.3]\n')
    with pytest.raises(ConfigError, match=r"'air_data\.sigma' mixes float and int items, which ROS refuses "
                                          r"\(write 0\.0, not 0\)"):
        config.read_params_file(path)


def test_key_without_value_is_refused(tmp_path):
    path = write(tmp_path, 'estimator:\n  ros__parameters:\n    input_bag:\n')
    with pytest.raises(ConfigError, match=r"'input_bag' has no value"):
        config.read_params_file(path)


def test_nested_list_is_refused(tmp_path):
    path = write(tmp_path, 'estimator:\n  ros__parameters:\n    pose:\n      zero_weight_windows: [[1, 2]]\n')
    with pytest.raises(ConfigError, match=r"'pose\.zero_weight_windows' must be a flat list \(ROS parameters "
                                          r'cannot nest lists\)'):
        config.read_params_file(path)


# ------------------------------------------------------------------------------------------ --set


def test_set_values_use_yaml_syntax():
    flat = config.parse_set(['air_data.sigma=[0.3,0.3,0.3]', 'parameters.fixed=[x0, y0]', 'gravity=9.8',
                             'overwrite=true', 'solver.cost_tolerance=1e-7'])
    assert flat == {'air_data.sigma': [0.3, 0.3, 0.3], 'parameters.fixed': ['x0', 'y0'], 'gravity': 9.8,
                    'overwrite': True, 'solver.cost_tolerance': 1e-7}


def test_set_arguments_read_back_as_they_were():
    """The gate's fixes are printed as --set arguments (cli.output) and ROS -p ones (node.main)."""
    fix = {'sources.gnss.estimate_delay': True, 'segments.bias_model': 'random_walk',
           'imu.gyro_bias_random_walk': 1e-4, 'solver.max_iterations': 60,
           'sources.gnss.estimate_bias': [True, False, True]}
    words = config.set_arguments(fix).split()
    assert words[::2] == ['--set'] * len(fix) and config.parse_set(words[1::2]) == fix
    assert config.set_arguments({'solver.noise': 'estimated'}, ros=True) == '-p solver.noise:=estimated'


def test_set_strings_are_taken_verbatim():
    flat = config.parse_set(['input_bag=on', 'output_bag="my out"', 'topics.imu=/a/imu', 'output_bag='])
    assert flat == {'input_bag': 'on', 'output_bag': '', 'topics.imu': '/a/imu'}


def test_set_maps_are_flattened():
    assert config.parse_set(['prior={yaw0: [0.5, 0.1]}']) == {'prior.yaw0': [0.5, 0.1]}


def test_set_needs_key_equals_value():
    with pytest.raises(ConfigError, match=r"^--set: 'gravity' must be key=value, e\.g\. air_data\.sigma="):
        config.parse_set(['gravity'])


def test_set_value_must_be_yaml():
    with pytest.raises(ConfigError, match=r"^--set: 'air_data\.sigma=\[0\.3,': not valid YAML: "):
        config.parse_set(['air_data.sigma=[0.3,'])


def test_set_values_are_validated_like_the_file():
    with pytest.raises(ConfigError, match=r"^--set: 'air_data\.sigma' must be 3 numbers >= 0, got \[0\.3\]$"):
        config.load_settings(sets=['air_data.sigma=[0.3]'])


# ------------------------------------------------------------------------------------------ front door


def test_resolve_config_by_name_or_path(tmp_path):
    assert config.resolve_config('xv5_transition').name == 'xv5_transition.yaml'
    assert config.resolve_config('wake_vortex.yaml').name == 'wake_vortex.yaml'
    path = write(tmp_path, 'estimator:\n  ros__parameters: {gravity: 9.7}\n')
    assert config.resolve_config(str(path)) == path


def test_resolve_unknown_config_lists_the_shipped_ones():
    with pytest.raises(ConfigError, match=r"config 'xv5_transiton' is neither a file nor a shipped config "
                                          r"\(shipped: .*xv5_transition.*\) "
                                          r"\(did you mean 'xv5_transition'\?\)"):
        config.resolve_config('xv5_transiton')


def test_load_settings_precedence(tmp_path):
    path = write(tmp_path, 'estimator:\n  ros__parameters:\n    gravity: 9.7\n    output_bag: a\n'
                           '    input_bag: from_file\n')
    s = config.load_settings(path, ['gravity=9.75', 'output_bag=b'], {'output_bag': 'c'})
    assert (s.estimator.gravity, s.output_bag, s.input_bag) == (9.75, 'c', 'from_file')


def test_to_params_yaml_round_trips(tmp_path):
    values = config.load_settings('wake_vortex', ['prior.yaw0=[0.5, 0.1]']).values
    path = write(tmp_path, config.to_params_yaml(values))
    assert config.validate([('x', config.read_params_file(path))]) == values


# ------------------------------------------------------------------------------------------ live mode


def test_live_keys_have_their_defaults():
    live = config.build_settings(check()).live
    assert (live.window, live.period, live.min_window, live.max_rate) == (30.0, 5.0, 5.0, 2000.0)
    assert (live.queue_depth, live.jump_threshold) == (10_000, 1.0)
    assert live.qos == {'imu': 'sensor_data', 'pose': 'reliable', 'air_data': 'reliable'}
    assert live.capacity == 60_001  # a full window at max_rate, plus one


def test_live_window_must_be_positive():
    with pytest.raises(ConfigError, match=r"'live\.window' must be a number > 0, got 0"):
        check(live__window=0)


def test_live_period_may_be_zero_but_not_negative():
    assert check(live__period=0)['live.period'] == 0.0
    with pytest.raises(ConfigError, match=r"'live\.period' must be a number >= 0, got -1"):
        check(live__period=-1)


def test_live_min_window_must_fit_in_the_window():
    with pytest.raises(ConfigError, match=r"'live\.min_window' \(40 s\) must not exceed 'live\.window'"):
        check(live__min_window=40)


def test_random_walk_biases_need_their_random_walk_densities():
    with pytest.raises(ConfigError, match=r"'imu\.gyro_bias_random_walk' must be > 0 with segments\."):
        check(segments__bias_model='random_walk', imu__accel_bias_random_walk=0.001)
    values = check(segments__bias_model='random_walk', imu__accel_bias_random_walk=0.001,
                   imu__gyro_bias_random_walk=1e-5)
    assert values['segments.bias_model'] == 'random_walk'


def test_live_queue_depth_is_a_positive_integer():
    with pytest.raises(ConfigError, match=r"'live\.queue_depth' must be an integer >= 1, got 0"):
        check(live__queue_depth=0)


def test_live_max_rate_and_jump_threshold_are_positive():
    with pytest.raises(ConfigError, match=r"'live\.max_rate' must be a number > 0, got 0"):
        check(live__max_rate=0)
    with pytest.raises(ConfigError, match=r"'live\.jump_threshold' must be a number > 0, got 0"):
        check(live__jump_threshold=0)


def test_live_qos_is_a_choice():
    with pytest.raises(ConfigError, match=r"'live\.qos\.imu' must be one of sensor_data, reliable, got 'b'"):
        check(live__qos__imu='b')
    assert config.build_settings(check(live__qos__pose='sensor_data')).live.qos['pose'] == 'sensor_data'


def test_use_sim_time_is_accepted_by_the_cli_and_type_checked():
    """rclpy declares use_sim_time itself; a rig's params file may set it for every node."""
    assert check(use_sim_time=True)['use_sim_time'] is True
    with pytest.raises(ConfigError, match=r"'use_sim_time' must be true or false, got 'yes'"):
        check(use_sim_time='yes')
    entry = config.entry_by_key('use_sim_time')
    assert entry.ros_own and entry.node_only


# ------------------------------------------------------------------------- config files are untrusted


def _bomb(kind: str) -> str:
    """A 1 KB YAML alias bomb: 9 levels of 9 aliases each (9^9 values once expanded)."""
    if kind == 'list':
        lines = ['a0: &a0 [x, x, x, x, x, x, x, x, x]']
        lines += [f'a{i}: &a{i} [{", ".join([f"*a{i - 1}"] * 9)}]' for i in range(1, 9)]
    else:
        lines = ['a0: &a0 {k0: 1, k1: 2, k2: 3, k3: 4, k4: 5, k5: 6, k6: 7, k7: 8, k8: 9}']
        lines += [f'a{i}: &a{i} {{{", ".join(f"k{j}: *a{i - 1}" for j in range(9))}}}' for i in range(1, 9)]
    return '\n'.join(lines) + '\nestimator:\n  ros__parameters:\n    gravity: *a8\n'


@pytest.mark.parametrize(('text', 'message'), [
    (_bomb('list'), r'refused: more than 64 aliases \(\*name\); a parameters file needs none \(line \d+'),
    (_bomb('map'), r'refused: more than 64 aliases'),
    ('a: &a {x1: 1, x2: 2}\n' + ''.join(f'b{i}: &b{i} {{<<: *{"a" if i == 0 else f"b{i - 1}"}, y{i}: {i}}}\n'
                                        for i in range(40)) + 'estimator:\n  ros__parameters:\n    x: *b39\n',
     r"unknown key 'x\.x1'"),  # 41 merge aliases: within the limits, and nothing explodes
    ('estimator:\n  ros__parameters:\n    x: &x [1, *x]\n', r'refused: an alias refers to the map or list'),
    ('estimator: &e\n  ros__parameters:\n    x: *e\n', r'refused: an alias refers to the map or list it is'),
    ('estimator:\n  ros__parameters:\n    x: ' + '{a: ' * 5000 + '1' + '}' * 5000 + '\n',
     r'(refused: nested deeper than 32 levels|not valid YAML: .*depth)'),
    ('estimator:\n  ros__parameters:\n    x: ' + '[' * 5000 + ']' * 5000 + '\n',
     r'(refused: nested deeper than 32 levels|not valid YAML: .*depth)'),
])
def test_yaml_bombs_and_deep_nesting_are_refused_in_milliseconds(tmp_path, text, message):
    path = write(tmp_path, text)
    started = time.perf_counter()
    with pytest.raises(ConfigError, match=message) as caught:
        config.validate([(str(path), config.read_params_file(path))])
    assert time.perf_counter() - started < 2.0  # was: never finished, 1.8 GB, or RecursionError
    assert str(caught.value).startswith(str(path)) and len(str(caught.value)) < 300


def test_a_deep_or_bombed_set_value_is_refused_too():
    with pytest.raises(ConfigError, match=r"^--set: 'gravity=\[\[\[.*more characters\)': (refused: "
                                          r"nested|not valid YAML: .*depth)"):
        config.parse_set(['gravity=' + '[' * 5000 + ']' * 5000])
    with pytest.raises(ConfigError, match=r"'report': a value of \d+ characters, more than the 65536"):
        config.parse_set(['report=' + 'x' * 70_000 + '.html'])


def test_encoding_errors_and_huge_files_are_one_line(tmp_path):
    latin = tmp_path / 'latin.yaml'
    latin.write_bytes('# caf\xe9\nestimator:\n  ros__parameters:\n    gravity: 9.8\n'.encode('latin-1'))
    with pytest.raises(ConfigError, match=r'latin\.yaml: not UTF-8 text \(byte 0xe9 on line 1\); save it as '
                                          'UTF-8'):
        config.read_params_file(latin)
    big = tmp_path / 'big.yaml'
    big.write_text('estimator:\n  ros__parameters:\n    gravity: 9.8\n' + '#' * (3 * 2**20) + '\n')
    started = time.perf_counter()
    with pytest.raises(ConfigError, match=r'big\.yaml: more than 1 MiB: not a parameters file'):
        config.read_params_file(big)
    assert time.perf_counter() - started < 1.0
    bom = tmp_path / 'bom.yaml'
    bom.write_bytes(b'\xef\xbb\xbfestimator:\n  ros__parameters:\n    gravity: 9.8\n')
    assert config.read_params_file(bom) == {'gravity': 9.8}


def test_long_values_and_keys_are_cut_in_messages(tmp_path):
    path = write(tmp_path, "estimator:\n  ros__parameters:\n    output_storage: '" + 'x' * 500_000
                 + "'\n    " + 'k' * 1000 + ': 1\n')
    with pytest.raises(ConfigError) as caught:
        config.validate([(str(path), config.read_params_file(path))])
    text = str(caught.value)
    assert "'output_storage' must be one of mcap, sqlite3, got 'xxx" in text and 'more characters' in text
    assert len(text) < 600  # both problems, each cut: never the 10 MB value echoed whole


def test_thousands_of_unknown_keys_are_summed_up_quickly():
    started = time.perf_counter()
    with pytest.raises(ConfigError, match=r"unknown key 'key0'.*; and 4980 more unknown keys$"):
        config.validate([('f', {f'key{i}': i for i in range(5000)})])
    assert time.perf_counter() - started < 2.0
