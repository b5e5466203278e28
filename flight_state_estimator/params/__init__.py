"""The parameters of flight_state_estimator, one schema shared by the ROS node and the CLI.

A configuration is a ROS 2 parameters YAML file (``estimator: ros__parameters: {...}``), nested dicts
flattened to dotted keys (``pose.position_sigma``). The node declares one ROS parameter per schema
entry; the CLI reads the same file and ``--set key=value`` overrides. Both hand the flat values to
``validate``, which reports every bad key at once in one ``ConfigError``, and to ``build_settings``,
which makes the ``Settings`` the pipeline runs on.

Modules: ``schema`` (every key, its text and rule), ``validate`` (checking values), ``files`` (reading
and writing parameters files), ``settings`` (``Settings`` from values), ``names`` (topic, frame and node
names), ``render`` (docs and file comments generated from the schema). This package imports the core's
options and nothing of the bag I/O, the node or the CLI.
"""

from .files import parse_set, read_params_file, resolve_config, set_arguments, shipped_configs, to_params_yaml
from .names import NODE_NAME, PACKAGE, FrameNames, TopicNames
from .render import schema_markdown
from .schema import DYNAMIC, SCHEMA, SOURCE_FIELDS, DynamicEntry, Entry, SourceField, entry_by_key
from .settings import (
    LiveSettings,
    Settings,
    build_settings,
    check_runnable,
    estimator_options,
    live_settings,
    load_settings,
    with_tf_frames,
)
from .validate import to_text, validate

__all__ = [
    'DYNAMIC',
    'NODE_NAME',
    'PACKAGE',
    'SCHEMA',
    'SOURCE_FIELDS',
    'DynamicEntry',
    'Entry',
    'FrameNames',
    'LiveSettings',
    'Settings',
    'SourceField',
    'TopicNames',
    'build_settings',
    'check_runnable',
    'entry_by_key',
    'estimator_options',
    'live_settings',
    'load_settings',
    'parse_set',
    'read_params_file',
    'resolve_config',
    'schema_markdown',
    'set_arguments',
    'shipped_configs',
    'to_params_yaml',
    'to_text',
    'validate',
    'with_tf_frames',
]
