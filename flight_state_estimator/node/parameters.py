"""The node's ROS parameters: every schema key declared read-only with a descriptor, and read back plain.

Every schema key (``params.SCHEMA``) is declared with a descriptor (description, unit, rule) and dynamic
typing: the types are checked by ``params.validate``, which accepts ``-p gravity:=9`` (an INTEGER) for a
float key and reports every bad key at once. Overrides that match no key are reported as unknown keys,
not silently ignored.
"""

from __future__ import annotations

import array
from collections.abc import Sequence
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from .. import params
from ..core.options import PARAMETER_UNITS

__all__ = ['declare_schema', 'params_files', 'parameter_values']

#: rclpy's own parameters and QoS overrides: never reported as unknown keys.
_ROS_OWN_PREFIXES = ('qos_overrides.', 'use_sim_time', 'start_type_description_service')


def declare_schema(node: Node) -> list[str]:
    """Declare every schema key, and every dynamic key (``sources.*``) given as an override, on ``node``;
    returns the names declared."""
    declared = []
    for entry in params.SCHEMA:
        if entry.ros_own:  # declared by rclpy itself (use_sim_time); read back in parameter_values
            continue
        node.declare_parameter(entry.key, _ros_default(entry.default), _descriptor(entry))
        declared.append(entry.key)
    for name in _override_names(node):
        dynamic = params.entry_by_key(name)
        if isinstance(dynamic, params.DynamicEntry):
            node.declare_parameter(name, None, _dynamic_descriptor(name, dynamic))
            declared.append(name)
    return declared


def parameter_values(node: Node, declared: Sequence[str]) -> dict[str, Any]:
    """Flat key -> plain Python value of every declared parameter, rclpy's own schema keys and every
    unknown override (for ``params.validate`` to name)."""
    flat = {name: _plain(node.get_parameter(name).value) for name in declared}
    flat.update({e.key: _plain(node.get_parameter(e.key).value) for e in params.SCHEMA if e.ros_own})
    overrides = _overrides(node)
    for name in sorted(overrides):
        if name not in flat and not name.startswith(_ROS_OWN_PREFIXES):
            flat[name] = _plain(overrides[name].value)  # unknown: validate names it
    return flat


def params_files(args: Sequence[str]) -> tuple[str, ...]:
    """The files given as ``--params-file FILE`` after ``--ros-args``."""
    args = list(args)
    return tuple(args[i + 1] for i, arg in enumerate(args[:-1]) if arg == '--params-file')


def _overrides(node: Node) -> dict[str, Any]:
    # rclpy keeps the --params-file / -p values of this node here; there is no public accessor,
    # and without it a misspelt key would be silently ignored (test_node checks this still works).
    overrides: dict[str, Any] = getattr(node, '_parameter_overrides', {})
    return overrides


def _override_names(node: Node) -> list[str]:
    return sorted(_overrides(node))


def _ros_default(value: Any) -> Any:
    return list(value) if isinstance(value, (list, tuple)) else value


def _descriptor(entry: params.Entry) -> ParameterDescriptor:
    unit = f' [{entry.unit}]' if entry.unit else ''
    return ParameterDescriptor(
        name=entry.key, description=f'{entry.description}{unit}',
        additional_constraints=f'{entry.rule()}; default {params.to_text(entry.default)}',
        read_only=True, dynamic_typing=True,
    )


def _dynamic_descriptor(name: str, entry: params.DynamicEntry) -> ParameterDescriptor:
    unit = entry.unit if entry.unit != 'parameter' else PARAMETER_UNITS.get(name.split('.', 1)[1], '')
    return ParameterDescriptor(name=name, description=f'{entry.description} [{unit}]',
                               additional_constraints=entry.rule(), read_only=True, dynamic_typing=True)


def _plain(value: Any) -> Any:
    """rclpy parameter value -> plain Python (arrays to lists; NOT_SET, from a YAML ``[]``, to [])."""
    if value is None:
        return []
    if isinstance(value, (array.array, tuple, list)) or type(value).__name__ == 'ndarray':
        return [v.item() if hasattr(v, 'item') else v for v in value]
    return value
