"""Reading and writing parameters files: safe YAML, ROS 2 parameters files, ``--set`` values, shipped configs.

Rules that make one file work in both worlds (verified with rclpy 7.1.6 / rcl_yaml_param_parser):
integers are accepted where a float is expected (rcl reads ``[0, 0, 0]`` as an integer array), an empty
list ``[]`` reaches a node as a NOT_SET parameter and means the empty list here, and what rcl refuses
outright (an empty map ``prior: {}``, a list mixing ``0`` and ``0.5``, a key without value) is refused
by the file loader too, naming the key. A file is untrusted input: what no parameters file needs (over
1 MiB, not UTF-8, deep nesting, aliases, alias bombs) is refused in milliseconds.
"""

from __future__ import annotations

import functools
import os
import re
import site
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from ..errors import ConfigError
from .names import NODE_NAME, PACKAGE
from .schema import Entry, entry_by_key
from .validate import cut, did_you_mean, listed, to_text

__all__ = [
    'params_from_text',
    'parse_set',
    'read_params_file',
    'resolve_config',
    'shipped_configs',
    'to_params_yaml',
]


#: Limits of a parameters file (and of one --set value): untrusted input is refused in milliseconds.
MAX_CONFIG_BYTES = 2**20  # a parameters file of 1 MiB holds thousands of keys; ours hold a few hundred
MAX_SET_BYTES = 2**16
MAX_YAML_DEPTH = 32  # nesting levels of maps and lists (ours: 4)
MAX_YAML_ALIASES = 64  # *alias uses (ours: none)
MAX_YAML_NODES = 100_000  # values once every alias is expanded: an alias bomb's billions are refused


@functools.cache
def _yaml_loader() -> type:
    """A SafeLoader (libyaml's where installed) that reads floats as ROS does (``1e-6`` is a float, not a
    string)."""
    class Loader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):  # type: ignore[misc]
        pass

    Loader.yaml_implicit_resolvers = {k: list(v) for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
    Loader.add_implicit_resolver(
        'tag:yaml.org,2002:float',
        re.compile(r'^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'),
        list('-+0123456789'),
    )
    return Loader


def _check_events(events: Iterable[Any]) -> None:
    """_YamlLimit for a document nested deeper than MAX_YAML_DEPTH or with more than MAX_YAML_ALIASES
    aliases: what no parameters file needs, checked on the parser's events before anything is built."""
    depth = aliases = 0
    for event in events:
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise _YamlLimit(f'nested deeper than {MAX_YAML_DEPTH} levels', event.start_mark)
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1
        elif isinstance(event, yaml.AliasEvent):
            aliases += 1
            if aliases > MAX_YAML_ALIASES:
                raise _YamlLimit(f'more than {MAX_YAML_ALIASES} aliases (*name); a parameters file needs '
                                 'none', event.start_mark)


class _YamlLimit(Exception):
    """A YAML document beyond the limits of a parameters file (``_yaml_loader``)."""

    def __init__(self, problem: str, mark: Any = None) -> None:
        super().__init__(problem)
        self.problem, self.problem_mark = problem, mark


def _check_expansion(root: Any) -> None:
    """_YamlLimit when the composed node graph expands (aliases followed) to more than MAX_YAML_NODES
    values or refers to itself; linear in the distinct nodes (each one's expanded size is kept)."""
    sizes: dict[int, int] = {}
    open_nodes: set[int] = set()
    stack: list[tuple[Any, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if isinstance(node, yaml.ScalarNode):
            children = []
        elif isinstance(node, yaml.MappingNode):
            children = [c for pair in node.value for c in pair]
        else:
            children = list(node.value)
        if done:
            open_nodes.discard(key)
            sizes[key] = 1 + sum(sizes[id(c)] for c in children)
            if sizes[key] > MAX_YAML_NODES:
                raise _YamlLimit(f'expands to more than {MAX_YAML_NODES} values through its aliases (an '
                                 'alias bomb?)', node.start_mark)
            continue
        if key in sizes:
            continue
        if key in open_nodes:
            raise _YamlLimit('an alias refers to the map or list it is in (recursive)', node.start_mark)
        open_nodes.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in children if id(c) not in sizes)


def _load_yaml(text: str, source: str) -> Any:
    """The YAML document in ``text``, built only once it is within the limits of a parameters file
    (``_check_events``, ``_check_expansion``): a bomb is refused in milliseconds. ConfigError otherwise."""
    loader_class = _yaml_loader()
    try:
        _check_events(yaml.parse(text, Loader=loader_class))
        loader = loader_class(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            _check_expansion(node)
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except (yaml.YAMLError, _YamlLimit) as err:
        mark = getattr(err, 'problem_mark', None)
        where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark else ''
        problem = getattr(err, 'problem', None) or str(err).splitlines()[0]
        kind = 'refused' if isinstance(err, _YamlLimit) else 'not valid YAML'
        raise ConfigError(f'{source}: {kind}: {cut(str(problem))}{where}') from err


def _read_text(path: str | Path, source: str) -> str:
    """A parameters file's text: at most MAX_CONFIG_BYTES of UTF-8; one-line ConfigError otherwise."""
    try:
        with open(path, 'rb') as fh:
            data = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as err:
        raise ConfigError(f'{source}: cannot read the config file: {err.strerror or err}') from err
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError(f'{source}: more than {MAX_CONFIG_BYTES // 2**20} MiB: not a parameters file (ours '
                          'are a few KiB)')
    try:
        return data.decode('utf-8-sig')
    except UnicodeDecodeError as err:
        line = data.count(b'\n', 0, err.start) + 1
        raise ConfigError(f'{source}: not UTF-8 text (byte 0x{data[err.start]:02x} on line {line}); save it '
                          'as UTF-8') from err


def read_params_file(path: str | Path) -> dict[str, Any]:
    """The flat parameters of our node from a ROS 2 parameters YAML file.

    Accepts sections ``estimator:`` / ``/estimator:``, wildcards like ``/**:`` (merged first), or one
    section of any other node name; each must hold ``ros__parameters``. Also refuses what rcl would
    refuse, so that a file the CLI accepts also works with ``--params-file``, and what no parameters
    file needs (untrusted input: over 1 MiB, not UTF-8, deep nesting, aliases, alias bombs).
    """
    source = cut(str(path), 200)
    return params_from_text(_read_text(path, source), source)


def params_from_text(text: str, source: str) -> dict[str, Any]:
    """The flat parameters of our node from the text of a parameters file (``read_params_file``);
    ``source`` names it in messages."""
    data = _load_yaml(text, source)
    sections = _node_sections(data, source)
    flat: dict[str, Any] = {}
    problems: list[str] = []
    for name, section in sections:
        params = section.get('ros__parameters') if isinstance(section, dict) else None
        if not isinstance(params, dict):
            problems.append(f"section '{cut(name)}' must hold 'ros__parameters:' with the parameters below "
                            'it')
            continue
        _flatten(params, '', flat, problems)
    if problems:
        raise ConfigError(f'{source}: ' + listed(problems))
    return flat


def _node_sections(data: Any, source: str) -> list[tuple[str, Any]]:
    expected = f"a ROS 2 parameters file ('{NODE_NAME}:' or '/**:', then 'ros__parameters:')"
    if not isinstance(data, dict) or not data:
        raise ConfigError(f'{source}: expected {expected}')
    keys = [str(k) for k in data]
    if 'ros__parameters' in keys:
        raise ConfigError(f"{source}: 'ros__parameters' must be under a node name, e.g. '{NODE_NAME}:' or "
                          "'/**:'")
    wild = [k for k in keys if '*' in k]
    named = [k for k in keys if '*' not in k]
    if len(named) > 1:
        ours = [k for k in named if k.rstrip('/').rsplit('/', 1)[-1] == NODE_NAME]
        if len(ours) != 1:
            raise ConfigError(f"{source}: sections for several nodes ({cut(', '.join(named))}); expected "
                              f"one, or one named '{NODE_NAME}'")
        named = ours
    return [(k, data[k]) for k in wild + named]


def _flatten(tree: Mapping, prefix: str, out: dict[str, Any], problems: list[str]) -> None:
    for k, value in tree.items():
        key = f'{prefix}{k}'
        if isinstance(value, Mapping):
            if not value:
                problems.append(f"'{cut(key)}' is an empty map, which ROS cannot parse: remove it or "
                                'comment it out')
            _flatten(value, key + '.', out, problems)
            continue
        problem = _ros_compat_problem(key, value)
        if problem:
            problems.append(problem)
        out[key] = value


def _ros_compat_problem(key: str, value: Any) -> str | None:
    """Why rcl_yaml_param_parser would refuse this value, or None."""
    key = cut(key)
    if value is None:
        return f"'{key}' has no value, which ROS refuses: give a value ('' for an empty string) or remove it"
    if not isinstance(value, list):
        return None
    kinds = {'bool' if isinstance(x, bool) else type(x).__name__ for x in value}
    if any(isinstance(x, (list, dict)) for x in value):
        return f"'{key}' must be a flat list (ROS parameters cannot nest lists), got {to_text(value)}"
    if len(kinds) > 1:
        hint = ' (write 0.0, not 0)' if kinds == {'int', 'float'} else ''
        return f"'{key}' mixes {' and '.join(sorted(kinds))} items, which ROS refuses{hint}: {to_text(value)}"
    return None


def parse_set(items: Sequence[str], source: str = '--set') -> dict[str, Any]:
    """Flat values from ``key=value`` strings; values use YAML syntax (``air_data.sigma=[0.3,0.3,0.3]``)."""
    flat: dict[str, Any] = {}
    problems: list[str] = []
    for item in items:
        key, sep, text = item.partition('=')
        key = key.strip()
        if not sep or not key:
            problems.append(f"'{cut(item)}' must be key=value, e.g. air_data.sigma=[0.3,0.3,0.3]")
            continue
        if len(item) > MAX_SET_BYTES:
            problems.append(f"'{cut(key)}': a value of {len(item)} characters, more than the "
                            f'{MAX_SET_BYTES} a --set takes; put it in a parameters file')
            continue
        entry = entry_by_key(key)
        if isinstance(entry, Entry) and entry.kind in ('str', 'path', 'report', 'topic', 'frame', 'choice'):
            flat[key] = _unquote(text.strip())  # strings verbatim: a path 'on' stays a path
            continue
        try:
            value = _load_yaml(text, f"'{cut(item)}'") if text.strip() else ''
        except ConfigError as err:
            problems.append(str(err))
            continue
        if isinstance(value, Mapping):
            _flatten(value, key + '.', flat, problems)
        else:
            flat[key] = value
    if problems:
        raise ConfigError(f'{source}: ' + listed(problems))
    return flat


def set_arguments(values: Mapping[str, Any], ros: bool = False) -> str:
    """Flat values as command-line arguments, each value one shell word: ``--set key=value`` (the
    inverse of ``parse_set``) or, ``ros``, ``-p key:=value`` for ``ros2 run ... --ros-args``."""
    form = '-p {}:={}' if ros else '--set {}={}'
    return ' '.join(form.format(key, _word(value)) for key, value in values.items())


def _word(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(_word(v) for v in value) + ']'
    return repr(value) if isinstance(value, float) else str(value)


def _unquote(text: str) -> str:
    if len(text) >= 2 and text[0] == text[-1] and text[0] in '\'"':
        return text[1:-1]
    return text


def _config_dirs() -> list[Path]:
    """Where shipped configs live: the source checkout this code runs from (its configs are the ones
    that match this code), then the installed share/ folders."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes += [sys.prefix, site.getuserbase()]
    dirs = [Path(__file__).resolve().parents[2] / 'config']
    dirs += [Path(p) / 'share' / PACKAGE / 'config' for p in prefixes]
    return [d for d in dict.fromkeys(dirs) if d.is_dir()]


def shipped_configs() -> dict[str, Path]:
    """Shipped config name (e.g. 'xv5_transition') -> file, the first found of each name."""
    found: dict[str, Path] = {}
    for folder in _config_dirs():
        for path in sorted(folder.glob('*.yaml')):
            found.setdefault(path.stem, path)
    return found


def resolve_config(name_or_path: str) -> Path:
    """A config file path, or a shipped config name (``xv5_transition`` or ``xv5_transition.yaml``)."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = shipped_configs()
    stem = path.name[:-5] if path.name.endswith('.yaml') else path.name
    if path.parent == Path('.') and stem in shipped:
        return shipped[stem]
    names = ', '.join(shipped) or 'none found'
    raise ConfigError(f"config '{name_or_path}' is neither a file nor a shipped config "
                      f'(shipped: {names}){did_you_mean(stem, shipped)}')


def to_params_yaml(values: Mapping[str, Any], node_name: str = NODE_NAME) -> str:
    """Flat values as a ROS 2 parameters file that both ``--params-file`` and ``fse -c`` read back."""
    tree: dict[str, Any] = {}
    for key, value in values.items():
        node = tree
        *parents, leaf = key.split('.')
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return yaml.safe_dump({node_name: {'ros__parameters': tree}}, sort_keys=False, default_flow_style=None)
