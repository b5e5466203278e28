"""The launch files (launch/*.launch.py) against the parameter schema.

launch and launch_ros are not on PyPI, so the files run here against stand-ins of exactly the documented
API they use (ROS 2 Jazzy: launch.LaunchDescription, launch.actions.DeclareLaunchArgument,
launch.substitutions.LaunchConfiguration / PathJoinSubstitution, launch_ros.actions.Node,
launch_ros.parameter_descriptions.ParameterValue, launch_ros.substitutions.FindPackageShare; keyword
arguments as their signatures have them). The checks: every launch argument is declared once and used,
the node is our executable under the schema's node name, its parameters file defaults to a shipped
config, every parameter it sets is a schema key with the type the schema wants, and the defaults of the
arguments pass the schema's validation.
"""

from __future__ import annotations

import runpy
import sys
import types
from pathlib import Path
from typing import Any

import pytest

from flight_state_estimator import params as config

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = sorted((ROOT / 'launch').glob('*.launch.py'))
TYPES = {'path': str, 'report': str, 'bool': bool, 'float': float, 'int': int, 'choice': str}


class _Recorded:
    """A stand-in: keeps its arguments; the keyword names are those of the real signature."""

    allowed: tuple[str, ...] = ()

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        unknown = set(kwargs) - set(self.allowed)
        assert not unknown, f'{type(self).__name__} has no argument {sorted(unknown)}'
        self.args, self.kwargs = args, kwargs


class LaunchDescription(_Recorded):
    allowed = ('deprecated_reason',)


class DeclareLaunchArgument(_Recorded):
    allowed = ('default_value', 'description', 'choices')


class LaunchConfiguration(_Recorded):
    allowed = ('default',)


class PathJoinSubstitution(_Recorded):
    pass


class Node(_Recorded):  # launch_ros.actions.Node and the ExecuteProcess keywords used
    allowed = ('executable', 'package', 'name', 'namespace', 'exec_name', 'parameters', 'remappings',
               'ros_arguments', 'arguments', 'output', 'emulate_tty')


class ParameterValue(_Recorded):
    allowed = ('value_type',)


class FindPackageShare(_Recorded):
    pass


@pytest.fixture
def stand_ins(monkeypatch):
    modules = {
        'launch': {'LaunchDescription': LaunchDescription},
        'launch.actions': {'DeclareLaunchArgument': DeclareLaunchArgument},
        'launch.substitutions': {'LaunchConfiguration': LaunchConfiguration,
                                 'PathJoinSubstitution': PathJoinSubstitution},
        'launch_ros': {},
        'launch_ros.actions': {'Node': Node},
        'launch_ros.parameter_descriptions': {'ParameterValue': ParameterValue},
        'launch_ros.substitutions': {'FindPackageShare': FindPackageShare},
    }
    for name, names in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(names)
        monkeypatch.setitem(sys.modules, name, module)


def describe(path: Path) -> tuple[dict[str, DeclareLaunchArgument], Node]:
    compile(path.read_text(), str(path), 'exec')  # valid Python for any interpreter that has launch
    description = runpy.run_path(str(path))['generate_launch_description']()
    (entities,) = description.args
    arguments = [e for e in entities if isinstance(e, DeclareLaunchArgument)]
    (node,) = [e for e in entities if isinstance(e, Node)]
    declared = {a.args[0]: a for a in arguments}
    assert len(declared) == len(arguments), 'a launch argument is declared twice'
    return declared, node


def test_there_are_a_bag_mode_and_a_live_launch_file():
    assert [p.name for p in LAUNCH] == ['estimator.launch.py', 'estimator_live.launch.py']


@pytest.mark.parametrize('path', LAUNCH, ids=lambda p: p.name)
def test_launch_file_agrees_with_the_schema(stand_ins, path):
    declared, node = describe(path)
    assert node.kwargs['package'] == config.PACKAGE and node.kwargs['name'] == config.NODE_NAME
    entry_point = f"'{node.kwargs['executable']} = flight_state_estimator.node:main'"
    assert entry_point in (ROOT / 'setup.py').read_text()
    params_file, overrides = node.kwargs['parameters']
    assert isinstance(params_file, LaunchConfiguration) and params_file.args == ('params_file',)
    default = declared['params_file'].kwargs['default_value']
    share, folder, name = default.args[0]
    assert isinstance(share, FindPackageShare) and share.args == (config.PACKAGE,) and folder == 'config'
    assert (ROOT / 'config' / name).is_file()
    used = {'params_file'}
    values = {}
    for key, value in overrides.items():
        entry = config.entry_by_key(key)
        assert isinstance(entry, config.Entry), f'{path.name}: {key} is not a schema key'
        assert isinstance(value, ParameterValue) and value.kwargs['value_type'] is TYPES[entry.kind], key
        (source,) = value.args
        assert isinstance(source, LaunchConfiguration)
        (argument,) = source.args
        used.add(argument)
        if 'default_value' in declared[argument].kwargs:  # as the launch argument's default text arrives
            text = declared[argument].kwargs['default_value']
            values[key] = {'true': True, 'false': False}.get(text, text) if entry.kind == 'bool' else (
                float(text) if entry.kind == 'float' else text)
        else:
            assert key == 'input_bag', f'{argument} has no default'  # bag mode: the one required argument
    assert used == set(declared), f'declared but unused: {sorted(set(declared) - used)}'
    config.validate([(path.name, values)])  # the defaults are valid settings
    for argument in declared.values():
        assert argument.kwargs.get('description'), f'{argument.args[0]}: no description'
