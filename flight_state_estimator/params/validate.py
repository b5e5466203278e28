"""Checking configuration values: every key against its schema entry, the sources, the rules between keys.

``validate`` merges flat layers (defaults < file < --set < command line) and reports every problem at
once in one ``ConfigError``, grouped by the layer that set the offending key, with a did-you-mean for
unknown keys and choices. ``to_text`` writes a value as the user would in YAML, cut to stay one line.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from ..core.options import PARAMETER_NAMES, PARAMETER_UNITS, SIGMA_FLOOR, SOURCE_KINDS, SourceKind
from ..errors import ConfigError
from .schema import (
    DYNAMIC,
    DYNAMIC_BY_PREFIX,
    ENTRIES_BY_KEY,
    RESERVED_SOURCE_NAMES,
    SCHEMA,
    SOURCE_FIELD_BY_NAME,
    SOURCE_FIELDS,
    SOURCE_NAME_RE,
    SOURCE_TYPES,
    DynamicEntry,
    Entry,
    SourceField,
    entry_by_key,
    is_source_parameter,
)

__all__ = [
    'MAX_SHOWN',
    'cut',
    'did_you_mean',
    'dimension_rule',
    'listed',
    'pairs',
    'source_parameter_names',
    'to_text',
    'validate',
]

MAX_SHOWN = 60  # characters of a value or key quoted in a message

_AIR_DATA_ONLY = {  # parameter names that exist only with one air-data encoding
    'velocity': tuple(f'air_data_{k}_{a}' for k in ('bias', 'scale') for a in 'xyz'),
    'airspeed_angles': ('air_data_alpha_bias', 'air_data_beta_bias', 'air_data_alpha_scale',
                        'air_data_beta_scale'),
}
_PLATFORM_ONLY = ('platform_drift_x', 'platform_drift_y', 'platform_drift_z')
_STRAPDOWN_ONLY = ('gyro_bias_x', 'gyro_bias_y', 'gyro_bias_z',
                   *(f'gyro_{k}_{e}' for k, es in (('scale', 'xyz'), ('misalignment', ('xy', 'xz', 'yx', 'yz',
                                                                                      'zx', 'zy')))
                     for e in es))
_EULER_ONLY = ('pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias')
_MISALIGNMENT_ONLY = ('pose_misalignment_x', 'pose_misalignment_y', 'pose_misalignment_z')


def validate(layers: Iterable[tuple[str, Mapping[str, Any]]]) -> dict[str, Any]:
    """Merge flat layers (source, {key: value}) over the defaults and validate every key.

    Later layers win. Returns the complete flat mapping with typed values (floats as float, lists of
    3 as lists). Raises one ``ConfigError`` listing every problem, grouped by the source that set the
    offending key: ``"config/x.yaml: unknown key 'a' (did you mean 'b'?); --set: 'c' must be ..."``.
    """
    merged: dict[str, Any] = {e.key: e.default for e in SCHEMA}
    origin: dict[str, str] = {}
    problems: dict[str, list[str]] = {}
    for source, flat in layers:
        for key, value in flat.items():
            merged[key], origin[key] = value, source
    values: dict[str, Any] = {}
    source_keys: dict[str, Any] = {}
    unknown = 0  # unknown keys beyond the first few, counted only (suggestions for thousands take seconds)
    for key, value in merged.items():
        if key.startswith('sources.') and key not in ENTRIES_BY_KEY:
            source_keys[key] = value  # checked below, against sources.names and each source's type
            continue
        if sum(map(len, problems.values())) >= _MAX_PROBLEMS and entry_by_key(key) is None:
            unknown += 1
            continue
        message, typed = _check_key(key, value)
        if message:
            problems.setdefault(origin.get(key, 'defaults'), []).append(message)
        else:
            values[key] = typed
    if 'sources.names' in values:
        typed_sources, source_problems = _check_sources(values['sources.names'], source_keys)
        values.update(typed_sources)
        for key, message in source_problems:
            problems.setdefault(origin.get(key, 'defaults'), []).append(message)
    if not problems:
        for keys, message in _cross_checks(values):
            problems.setdefault(_last_origin(keys, origin), []).append(message)
    if problems:
        more = f'; and {unknown} more unknown keys' if unknown else ''
        raise ConfigError('; '.join(f'{src}: {listed(msgs)}' for src, msgs in problems.items()) + more)
    return values


_MAX_PROBLEMS = 20  # problems of a config worked out in full


def _last_origin(keys: Sequence[str], origin: Mapping[str, str]) -> str:
    sources = [origin[k] for k in keys if k in origin]
    return sources[-1] if sources else 'defaults'


def _check_key(key: str, value: Any) -> tuple[str | None, Any]:
    entry = entry_by_key(key)
    if entry is None:
        return _unknown_key(key), None
    if isinstance(entry, DynamicEntry):
        return _check_dynamic(key, entry, value)
    return _CHECKS[entry.kind](entry, value)


def _unknown_key(key: str) -> str:
    if len(key) > 2 * MAX_SHOWN:  # no key is that long: no suggestion (difflib would take seconds)
        return f"unknown key '{cut(key)}'"
    prefix, _, name = key.partition('.')
    if prefix in DYNAMIC_BY_PREFIX and not name:
        return (f"'{key}' needs parameter names below it, e.g. {key}: {{yaw0: ...}}; leave it out (or "
                'commented out) when empty')
    if prefix in DYNAMIC_BY_PREFIX:
        return (f"unknown parameter name in '{key}'{did_you_mean(name, PARAMETER_NAMES, prefix + '.')}"
                ' (names: fse config --keys, docs/configuration.md)')
    return f"unknown key '{key}'{did_you_mean(key, _all_keys())}"


def _all_keys() -> list[str]:
    return [e.key for e in SCHEMA] + [f'{d.prefix}.{n}' for d in DYNAMIC for n in PARAMETER_NAMES]


def did_you_mean(word: str, candidates: Iterable[str], prefix: str = '') -> str:
    match = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f" (did you mean '{prefix}{match[0]}'?)" if match else ''


def to_text(value: Any) -> str:
    """A value as the user would write it in YAML (``[0.3, 0.3]``, ``true``, ``'mcap'``), for messages:
    long strings and lists cut (``cut``), so a message stays one short line whatever the value."""
    if value is None:
        return 'null'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return repr(cut(value))
    if isinstance(value, (list, tuple)):
        items = [to_text(v) for v in value[:8]] + ([f'... ({len(value) - 8} more)'] if len(value) > 8 else [])
        return cut('[' + ', '.join(items) + ']', 2 * MAX_SHOWN)
    if isinstance(value, Mapping):
        shown = [f'{cut(str(k))}: {to_text(v)}' for k, v in list(value.items())[:8]]
        return cut('{' + ', '.join(shown) + ('...' if len(value) > 8 else '') + '}', 2 * MAX_SHOWN)
    if isinstance(value, float) and len(repr(value)) > 10:
        return f'{value:g}'
    return cut(str(value))


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _bound_ok(entry: Entry, x: float) -> bool:
    if entry.minimum is None:
        return True
    return x > entry.minimum if entry.exclusive else x >= entry.minimum


def _fail(entry: Entry, value: Any) -> tuple[str, None]:
    return f"'{entry.key}' must be {entry.rule()}, got {to_text(value)}", None


def _check_string(entry: Entry, value: Any) -> tuple[str | None, Any]:
    return (None, value) if isinstance(value, str) else _fail(entry, value)


_TOPIC_RE = re.compile(r'^(?:~/|/)?[A-Za-z_{][A-Za-z0-9_{}]*(/[A-Za-z_{][A-Za-z0-9_{}]*)*$')
_FRAME_RE = re.compile(r'^[A-Za-z0-9_][A-Za-z0-9_./-]*$')


_REPORT_SUFFIXES = ('.html', '.htm', '.pdf')  # = report.HTML_SUFFIXES + PDF_SUFFIX (that package is heavier)


def _check_report(entry: Entry, value: Any) -> tuple[str | None, Any]:
    ok = isinstance(value, str) and (value == '' or value.lower().endswith(_REPORT_SUFFIXES))
    return (None, value) if ok else _fail(entry, value)


def _check_topic(entry: Entry, value: Any) -> tuple[str | None, Any]:
    ok = isinstance(value, str) and _TOPIC_RE.match(value)
    return (None, value) if ok else _fail(entry, value)


def _check_frame(entry: Entry, value: Any) -> tuple[str | None, Any]:
    ok = isinstance(value, str) and _FRAME_RE.match(value)
    return (None, value) if ok else _fail(entry, value)


def _check_optional_frame(entry: Entry, value: Any) -> tuple[str | None, Any]:
    return (None, value) if value == '' else _check_frame(entry, value)


def _check_choice(entry: Entry, value: Any) -> tuple[str | None, Any]:
    if isinstance(value, str) and value in entry.choices:
        return None, value
    hint = did_you_mean(value, entry.choices) if isinstance(value, str) else ''
    return f"'{entry.key}' must be {entry.rule()}, got {to_text(value)}{hint}", None


def _check_bool(entry: Entry, value: Any) -> tuple[str | None, Any]:
    return (None, value) if isinstance(value, bool) else _fail(entry, value)


def _check_int(entry: Entry, value: Any) -> tuple[str | None, Any]:
    if _is_number(value) and float(value).is_integer() and _bound_ok(entry, value):
        return None, int(value)
    return _fail(entry, value)


def _check_float(entry: Entry, value: Any) -> tuple[str | None, Any]:
    if _is_number(value) and _bound_ok(entry, value):
        return None, float(value)
    return _fail(entry, value)


def _check_vec3(entry: Entry, value: Any) -> tuple[str | None, Any]:
    if (isinstance(value, (list, tuple)) and len(value) == 3
            and all(_is_number(x) and _bound_ok(entry, x) for x in value)):
        if entry.key.endswith('sigma'):
            floor = _below_floor(entry.key, value, entry.unit)
            if floor:
                return floor, None
        return None, [float(x) for x in value]
    return _fail(entry, value)


def _below_floor(key: str, sigmas: Sequence[float], unit: str) -> str | None:
    """Why a sigma list has a component below ``plausibility.SIGMA_FLOOR`` (0 = not measured), or None."""
    low = [x for x in sigmas if 0 < x < SIGMA_FLOOR]
    if not low:
        return None
    return (f"'{key}' has a sigma of {low[0]:g} {unit}, below {SIGMA_FLOOR:g}: no instrument is that precise "
            '(and its weight would overflow); give the real noise, or 0 = not measured')


def _check_flags3(entry: Entry, value: Any) -> tuple[str | None, Any]:
    if isinstance(value, (list, tuple)) and len(value) == 3 and all(isinstance(x, bool) for x in value):
        return None, list(value)
    return _fail(entry, value)


def _check_misalignment(entry: Entry, value: Any) -> tuple[str | None, Any]:
    flags = isinstance(value, (list, tuple)) and all(isinstance(x, bool) for x in value)
    if flags and len(value) in (0, 3, 6):
        return None, list(value)
    return _fail(entry, value)


def _check_windows(entry: Entry, value: Any) -> tuple[str | None, Any]:
    if not (isinstance(value, (list, tuple)) and len(value) % 2 == 0 and all(_is_number(x) for x in value)):
        return _fail(entry, value)
    windows = pairs([float(x) for x in value])
    if any(not 0.0 <= a < b for a, b in windows):
        return _fail(entry, value)
    return None, [x for pair in windows for x in pair]


def _check_names(entry: Entry, value: Any) -> tuple[str | None, Any]:
    if not (isinstance(value, (list, tuple)) and all(isinstance(x, str) for x in value)):
        return _fail(entry, value)
    unknown = [x for x in value if x not in PARAMETER_UNITS and not is_source_parameter(x)]
    if unknown:
        hints = ', '.join(f"'{x}'{did_you_mean(x, PARAMETER_NAMES)}" for x in unknown)
        names = ', '.join(PARAMETER_NAMES)
        return f"'{entry.key}' has unknown parameter names {hints} (names: {names})", None
    return None, list(dict.fromkeys(value))


def _check_source_names(entry: Entry, value: Any) -> tuple[str | None, Any]:
    if not (isinstance(value, (list, tuple)) and all(isinstance(x, str) for x in value)):
        example = 'e.g. [radar_a, gnss]'
        return f"'{entry.key}' must be a list of source names, {example}, got {to_text(value)}", None
    bad = [x for x in value if not SOURCE_NAME_RE.match(x) or x in RESERVED_SOURCE_NAMES]
    if bad:
        return (f"'{entry.key}': source names must be lower-case identifiers (a-z, 0-9, _; starting with a "
                f"letter) other than {', '.join(RESERVED_SOURCE_NAMES)}, got {to_text(bad)}"), None
    twice = sorted({x for x in value if list(value).count(x) > 1})
    if twice:
        return f"'{entry.key}' names a source twice: {to_text(twice)}", None
    return None, list(value)


def _check_geodetic(entry: Entry, value: Any) -> tuple[str | None, Any]:
    return _geodetic_problem(entry.key, value, entry.rule())


def _geodetic_problem(key: str, value: Any, rule: str) -> tuple[str | None, Any]:
    if isinstance(value, (list, tuple)) and len(value) == 0:
        return None, []
    if (isinstance(value, (list, tuple)) and len(value) == 3 and all(_is_number(x) for x in value)
            and -90.0 <= value[0] <= 90.0 and -180.0 <= value[1] <= 180.0):
        return None, [float(x) for x in value]
    return f"'{key}' must be {rule}, got {to_text(value)}", None


_CHECKS = {
    'str': _check_string, 'path': _check_string, 'report': _check_report, 'topic': _check_topic,
    'frame': _check_frame, 'optional_frame': _check_optional_frame,
    'choice': _check_choice, 'bool': _check_bool, 'int': _check_int, 'float': _check_float,
    'vec3': _check_vec3, 'flags3': _check_flags3, 'misalignment': _check_misalignment,
    'windows': _check_windows, 'names': _check_names,
    'source_names': _check_source_names, 'geodetic': _check_geodetic,
}


def _check_dynamic(key: str, entry: DynamicEntry, value: Any) -> tuple[str | None, Any]:
    if entry.kind == 'float':
        if _is_number(value):
            return None, float(value)
    elif (isinstance(value, (list, tuple)) and len(value) == 2 and all(_is_number(x) for x in value)
            and value[1] > 0):
        return None, [float(value[0]), float(value[1])]
    return f"'{key}' must be {entry.rule()}, got {to_text(value)}", None


def _check_sources(names: Sequence[str],
                   given: Mapping[str, Any]) -> tuple[dict[str, Any], list[tuple[str, str]]]:
    """Validate the ``sources.<name>.<field>`` keys against ``sources.names`` and each source's type.

    Returns (typed values of every source, defaults filled in; [(key, message)] problems).
    """
    problems: list[tuple[str, str]] = []
    by_source: dict[str, dict[str, Any]] = {name: {} for name in names}
    for key, value in given.items():
        _, _, rest = key.partition('.')
        source, _, field_name = rest.partition('.')
        if source not in by_source:
            hint = did_you_mean(source, names)
            listed = to_text(list(names)) if names else '[] (none)'
            problems.append((key, f"'{key}': source '{source}' is not in sources.names {listed}{hint}; add "
                             'it there or remove its keys'))
            continue
        if not field_name or '.' in field_name:
            problems.append((key, f"'{key}' is not a source key: write sources.{source}.<field>, fields: "
                             f"{', '.join(SOURCE_FIELD_BY_NAME)}"))
            continue
        by_source[source][field_name] = value
    typed: dict[str, Any] = {}
    for name, fields in by_source.items():
        out, found = _check_one_source(name, fields)
        typed.update(out)
        problems += found
    return typed, problems


def _check_one_source(name: str, fields: Mapping[str, Any]) -> tuple[dict[str, Any], list[tuple[str, str]]]:
    def key(field_name: str) -> str:
        return f'sources.{name}.{field_name}'

    kind = fields.get('type')
    if kind is None:
        return {}, [(key('type'), f"'{key('type')}' is required: one of {', '.join(SOURCE_TYPES)}")]
    if kind not in SOURCE_KINDS:
        hint = did_you_mean(kind, SOURCE_TYPES) if isinstance(kind, str) else ''
        return {}, [(key('type'), f"'{key('type')}' must be one of {', '.join(SOURCE_TYPES)}, got "
                     f'{to_text(kind)}{hint}')]
    spec = SOURCE_KINDS[kind]
    problems: list[tuple[str, str]] = []
    applicable = [f for f in SOURCE_FIELDS if kind in f.types]
    for field_name in fields:
        f = SOURCE_FIELD_BY_NAME.get(field_name)
        if f is None:
            hint = did_you_mean(field_name, [a.field for a in applicable], f'sources.{name}.')
            problems.append((key(field_name), f"unknown key '{key(field_name)}'{hint} (fields of type "
                             f"{kind}: {', '.join(a.field for a in applicable)})"))
        elif kind not in f.types:
            problems.append((key(field_name), f"'{key(field_name)}' does not apply to type {kind} (it "
                             f"applies to {', '.join(f.types)})"))
    out: dict[str, Any] = {key('type'): kind}
    for f in applicable[1:]:
        k = key(f.field)
        if f.field not in fields:
            default = _source_default(f, name, spec)
            if default is None:
                problems.append((k, f"'{k}' is required for type {kind}: {dimension_rule(f, spec)}"))
            else:
                out[k] = default
            continue
        message, value = _check_source_value(k, f, spec, fields[f.field])
        if message:
            problems.append((k, message))
        else:
            out[k] = value
    if problems:
        return out, problems
    if not any(out[key('sigma')]):
        problems.append((key('sigma'), f"'{key('sigma')}' is all 0: the source would not be used; give the "
                         f'noise of what it measures ({", ".join(spec.components)}) or remove {name} from '
                         'sources.names'))
    if kind == 'radar' and bool(out[key('site')]) == bool(out[key('site_geodetic')]):
        problems.append((key('type'), f"type radar needs its antenna position: give '{key('site')}' (map ENU "
                         f"m) or '{key('site_geodetic')}' (WGS-84), not both"))
    return out, problems


def _source_default(f: SourceField, name: str, spec: SourceKind) -> Any:
    if f.field == 'topic':
        return '' if spec.name == 'imu_orientation' else f'/{name}'  # '' = topics.imu
    if f.field == 'estimate_bias':
        return [False] * spec.dimension
    return None if f.default is None else (list(f.default) if isinstance(f.default, list) else f.default)


def dimension_rule(f: SourceField, spec: SourceKind) -> str:
    """The rule of a source field in words, with the components of the source's type."""
    if f.kind == 'vecd':
        parts = ', '.join(f'{c} {u}' for c, u in zip(spec.components, spec.units))
        return f'{spec.dimension} numbers >= 0 ({parts})'
    if f.kind == 'flagsd':
        return f'{spec.dimension} booleans ({", ".join(spec.components)})'
    return f.rule()


def _check_source_value(key: str, f: SourceField, spec: SourceKind, value: Any) -> tuple[str | None, Any]:
    def fail() -> tuple[str, None]:
        return f"'{key}' must be {dimension_rule(f, spec)}, got {to_text(value)}", None

    n = spec.dimension
    is_list = isinstance(value, (list, tuple))
    if f.kind == 'topic':
        if spec.name == 'imu_orientation' and value == '':
            return None, ''
        return (None, value) if isinstance(value, str) and _TOPIC_RE.match(value) else fail()
    if f.kind == 'vecd':
        ok = is_list and len(value) == n and all(_is_number(x) and x >= 0 for x in value)
        if ok and f.field == 'sigma':
            floor = _below_floor(key, value, '(its units)')
            if floor:
                return floor, None
        return (None, [float(x) for x in value]) if ok else fail()
    if f.kind == 'flagsd':
        ok = is_list and len(value) == n and all(isinstance(x, bool) for x in value)
        return (None, list(value)) if ok else fail()
    if f.kind == 'bool':
        return (None, value) if isinstance(value, bool) else fail()
    if f.kind == 'windows':
        entry = Entry(key, 'windows', [], 's', '')
        return _check_windows(entry, value)
    if f.kind in ('vec3', 'site'):
        if f.kind == 'site' and is_list and len(value) == 0:
            return None, []
        ok = is_list and len(value) == 3 and all(_is_number(x) for x in value)
        return (None, [float(x) for x in value]) if ok else fail()
    if f.kind == 'geodetic':
        return _geodetic_problem(key, value, f.rule())
    if f.kind == 'pressure':
        return (None, float(value)) if _is_number(value) and value > 0 else fail()
    if f.kind == 'float':
        return (None, float(value)) if _is_number(value) else fail()
    raise AssertionError(f.kind)  # pragma: no cover - every kind is handled above


def source_parameter_names(values: Mapping[str, Any]) -> dict[str, str]:
    """Public name -> unit of every bias of the configured sources."""
    out: dict[str, str] = {}
    for name in values.get('sources.names', []):
        spec = SOURCE_KINDS.get(values.get(f'sources.{name}.type', ''))
        if spec is not None:
            out.update({f'{name}_{b}': u for b, u in zip(spec.parameter_suffixes, spec.parameter_units,
                                                         strict=True)})
    return out


def _cross_checks(values: Mapping[str, Any]) -> list[tuple[tuple[str, ...], str]]:
    """Rules between keys: (keys involved, message)."""
    out: list[tuple[tuple[str, ...], str]] = []
    start, end = values['window.start'], values['window.end']
    if end != 0.0 and end <= start:
        out.append((('window.start', 'window.end'),
                    f"'window.end' must be 0 (to the end) or > window.start ({start:g}), got {end:g}"))
    parent = values['tf.parent'] or values['frames.map']
    child = values['tf.child'] or values['frames.base_link']  # automatic: base_link (or base_link_smoothed)
    if child == parent:
        out.append((('tf.parent', 'tf.child'), f'the /tf child ({child}) must differ from its parent '
                    f'({parent}): set tf.child or tf.parent to another frame'))
    min_window, window = values['live.min_window'], values['live.window']
    if min_window > window:
        out.append((('live.min_window', 'live.window'),
                    f"'live.min_window' ({min_window:g} s) must not exceed 'live.window' ({window:g} s)"))
    model, mode = values['pose.attitude_model'], values['imu.mode']
    wrong = _MISALIGNMENT_ONLY if model == 'euler' else _EULER_ONLY
    wrong_mode = _STRAPDOWN_ONLY if mode == 'platform' else _PLATFORM_ONLY
    source_parameters = source_parameter_names(values)
    for key in ['parameters.fixed'] + [k for k in values if k.startswith(('initial_guess.', 'prior.'))]:
        names = values[key] if key == 'parameters.fixed' else [key.split('.', 1)[1]]
        for name in names:
            if name in wrong:
                out.append(((key, 'pose.attitude_model'), f"'{key}': parameter '{name}' does not exist "
                            f"with pose.attitude_model '{model}'"))
            elif name not in PARAMETER_UNITS and name not in source_parameters:
                known = ', '.join(source_parameters) or 'none: sources.names is empty'
                out.append(((key, 'sources.names'), f"'{key}': parameter '{name}' is no bias of a configured "
                            f'source{did_you_mean(name, source_parameters)} (source parameters: {known})'))
            encoding = values['air_data.encoding']
            for other, names_only in _AIR_DATA_ONLY.items():
                if name in names_only and encoding != other:
                    out.append(((key, 'air_data.encoding'), f"'{key}': parameter '{name}' does not exist "
                                f"with air_data.encoding '{encoding}'"))
            if name in wrong_mode:
                out.append(((key, 'imu.mode'), f"'{key}': parameter '{name}' does not exist with imu.mode "
                            f"'{mode}'"))
    if values['segments.bias_model'] == 'random_walk':
        for key in ('imu.accel_bias_random_walk', 'imu.gyro_bias_random_walk'):
            if values[key] <= 0:
                out.append(((key, 'segments.bias_model'), f"'{key}' must be > 0 with segments.bias_model "
                            "'random_walk' (the prior that links the segments' biases); or use 'shared'"))
    if mode == 'platform':
        for key in ('imu.estimate_gyro_scale', 'imu.estimate_gyro_misalignment'):
            if any(values[key]):
                out.append(((key, 'imu.mode'), f"'{key}' needs measured rates: imu.mode 'platform' has "
                            'none (set it to false / [])'))
    return out


def cut(text: str, limit: int = MAX_SHOWN) -> str:
    """``text`` for a message: at most ``limit`` characters (+ how many more)."""
    return text if len(text) <= limit else f'{text[:limit]}... ({len(text) - limit} more characters)'


def listed(problems: Sequence[str], shown: int = 5) -> str:
    """The first ``shown`` problems joined, and how many more there are."""
    more = f'; and {len(problems) - shown} more' if len(problems) > shown else ''
    return '; '.join(problems[:shown]) + more


def pairs(flat: Sequence[float]) -> tuple[tuple[float, float], ...]:
    """A flat list of time windows (start, end, start, end, ...) as (start, end) pairs."""
    return tuple((flat[i], flat[i + 1]) for i in range(0, len(flat), 2))
