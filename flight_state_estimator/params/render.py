"""Parameter text for people, generated from the schema: the docs key table and parameters-file comments.

The schema (``params.schema``) is the one source of every key's meaning. ``schema_markdown`` is the key
table of docs/configuration.md (``fse config --keys``); ``annotate`` rewrites a parameters file with
every comment generated from the schema, keeping the file's values, its header comment (everything
above the node name) and its own notes: a comment's part after ``Here:`` says why this file sets that
value, and the comment of a named source's map (``sources.<name>:``) says what that source is. The
shipped config/*.yaml are kept so (a test compares them); after a schema change run
``python -m flight_state_estimator.params config/*.yaml``.
"""

from __future__ import annotations

import sys
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..core.options import PARAMETER_UNITS, SOURCE_KINDS
from .files import params_from_text
from .schema import DYNAMIC, SCHEMA, SECTIONS, SOURCE_FIELD_BY_NAME, SOURCE_FIELDS, SOURCE_TYPES
from .validate import dimension_rule, source_parameter_names, to_text, validate

__all__ = ['NOTE', 'annotate', 'schema_markdown']

NOTE = 'Here: '  # starts a file's own note in a generated comment
WIDTH = 110  # characters of a line, comments wrapped within
_INDENT = 4  # of the keys below 'ros__parameters:'
_COLUMN = 44  # the comments of a map line up here unless a line is longer


def schema_markdown() -> str:
    """The table of every key (docs/configuration.md): key, type/rule, default, unit, meaning."""
    rows = ['| key | value | default | unit | meaning |', '| --- | --- | --- | --- | --- |']
    for e in SCHEMA:
        default = to_text(e.default)
        rows.append(f'| `{e.key}` | {e.rule()} | `{default}` | {e.unit or "-"} | {e.description} |')
    for d in DYNAMIC:
        rows.append(f'| `{d.prefix}.<name>` | {d.rule()} | none | of the parameter | {d.description} |')
    for f in SOURCE_FIELDS:
        default = 'required' if f.default is None else f'`{to_text(f.default)}`'
        default = {'topic': '`/<name>`', 'estimate_bias': 'all `false`'}.get(f.field, default)
        types = 'every type' if f.types == SOURCE_TYPES else ', '.join(f.types)
        rows.append(f'| `sources.<name>.{f.field}` | {f.rule()} | {default} | {f.unit or "-"} | '
                    f'({types}) {f.description} |')
    return '\n'.join(rows)


# ------------------------------------------------------------------------------------- file comments


@dataclass
class _Key:
    key: str  # dotted
    value: Any
    text: str  # the generated comment
    commented: bool = False  # shown commented out (an example, or a key rclpy declares itself)


@dataclass
class _Map:
    key: str  # dotted
    text: str
    commented: bool = False
    children: dict[str, _Key | _Map] = field(default_factory=dict)


def annotate(text: str, source: str = 'parameters file') -> str:
    """``text``, a parameters file, with every comment generated from the schema (module docstring).

    The keys come in schema order, one map per group, values written as ROS and ``fse -c`` read them.
    Raises ``ConfigError`` for a file that does not validate.
    """
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith('#'))
    node_lines = lines[start:start + 2]  # 'estimator:', '  ros__parameters:'
    values = params_from_text(text, source)
    validate([(source, values)])
    notes = _notes(lines[start + 2:])
    root = _tree(values, notes)
    body = _render(root, _INDENT)
    return '\n'.join([*lines[:start], *node_lines, *body]) + '\n'


def _tree(values: Mapping[str, Any], notes: Mapping[str, str]) -> _Map:
    """The file's keys as nested maps in schema order, with the examples of empty groups."""
    root = _Map('', '')

    def add(key: str, item: _Key | _Map) -> None:
        node = root
        *parents, leaf = key.split('.')
        for i, part in enumerate(parents):
            sub = '.'.join(parents[:i + 1])
            text = _join(SECTIONS.get(sub, ''), notes.get(sub, ''))
            child = node.children.setdefault(part, _Map(sub, text))
            assert isinstance(child, _Map)
            node = child
        node.children[leaf] = item

    seen_fields: set[str] = set()
    for e in SCHEMA:
        if e.key in values or e.ros_own:
            text = _join(f'{e.description} {_default(e.unit, _yaml(e.default))}', notes.get(e.key, ''))
            add(e.key, _Key(e.key, values.get(e.key, e.default), text, commented=e.key not in values))
        if e.key == 'sources.map_origin':
            for name in values.get('sources.names', []):
                for key in [k for k in values if k.startswith(f'sources.{name}.')]:
                    add(key, _Key(key, values[key], _join(_source_text(key, values, seen_fields),
                                                          notes.get(key, ''))))
        if e.key == 'parameters.fixed':
            units = {**PARAMETER_UNITS, **source_parameter_names(values)}
            for d in DYNAMIC:
                keys = [k for k in values if k.startswith(d.prefix + '.')]
                if not keys:
                    name, example = d.example
                    group = _Map(d.prefix, f'{d.description} Commented out while empty: ROS cannot parse an '
                                 'empty map.', commented=True)
                    group.children[name] = _Key(f'{d.prefix}.{name}', example, _unit_text(name, units))
                    add(d.prefix, group)
                for key in keys:
                    name = key.split('.', 1)[1]
                    add(key, _Key(key, values[key], _join(_unit_text(name, units), notes.get(key, ''))))
    return root


def _render(node: _Map, indent: int, commented: bool = False) -> list[str]:
    """The lines of one map's children, their comments lined up."""
    items = list(node.children.items())
    lead = [' ' * indent + ('# ' if commented or item.commented else '') + name + ':'
            + (' ' + _yaml(item.value) if isinstance(item, _Key) else '') for name, item in items]
    column = min(max(len(x) for x in lead) + 2, max(_COLUMN, indent + 24))
    out: list[str] = []
    after_map = False
    for (name, item), first in zip(items, lead, strict=True):
        if indent == _INDENT and out and (isinstance(item, _Map) or after_map):
            out.append('')  # a blank line around the top-level maps
        after_map = isinstance(item, _Map)
        out += _commented_line(first, item.text, max(column, len(first) + 2))
        if isinstance(item, _Map):
            out += _render(item, indent + 2, commented or item.commented)
    return out


def _commented_line(first: str, text: str, column: int) -> list[str]:
    """``first`` with ``text`` as its comment, wrapped within WIDTH under ``column``."""
    if not text:
        return [first]
    wrapped = textwrap.wrap(text, max(WIDTH - column - 2, 40), break_long_words=False, break_on_hyphens=False)
    return [first.ljust(column) + '# ' + wrapped[0], *(' ' * column + '# ' + w for w in wrapped[1:])]


def _notes(lines: Sequence[str]) -> dict[str, str]:
    """The file's own notes: dotted key -> the comment part after NOTE (of a value), or the whole
    comment of a named source's map (``sources.<name>``)."""
    notes: dict[str, str] = {}
    path: list[tuple[int, str]] = []  # (indent, name) of the open maps
    i = 0
    while i < len(lines):
        line = lines[i]
        i += 1
        stripped = line.lstrip()
        if not stripped or stripped.startswith('#') or ':' not in stripped:
            continue
        indent = len(line) - len(stripped)
        name, _, rest = stripped.partition(':')
        value, comment_at = _split_comment(rest)
        while path and path[-1][0] >= indent:
            path.pop()
        key = '.'.join([p for _, p in path] + [name.strip()])
        if not value.strip():
            path.append((indent, name.strip()))
        if comment_at < 0:
            continue
        column = len(line) - len(rest) + comment_at
        parts = [line[column + 1:].strip()]
        while i < len(lines) and lines[i].strip().startswith('#') and lines[i].index('#') == column:
            parts.append(lines[i][column + 1:].strip())
            i += 1
        comment = ' '.join(p for p in parts if p)
        if not value.strip() and key.count('.') == 1 and key.startswith('sources.') and key not in SECTIONS:
            notes[key] = comment
        elif NOTE in comment:
            notes[key] = comment.split(NOTE, 1)[1]
    return notes


def _split_comment(rest: str) -> tuple[str, int]:
    """(value text, index of its comment's '#' or -1) of what follows a key's colon."""
    quote = ''
    for i, char in enumerate(rest):
        if quote:
            quote = '' if char == quote else quote
        elif char in '\'"':
            quote = char
        elif char == '#' and (i == 0 or rest[i - 1].isspace()):
            return rest[:i], i
    return rest, -1


def _source_text(key: str, values: Mapping[str, Any], seen: set[str]) -> str:
    """The comment of ``sources.<name>.<field>``: the field's text at its first use in the file, after
    that its rule for this source's type."""
    _, name, field_name = key.split('.')
    f = SOURCE_FIELD_BY_NAME[field_name]
    spec = SOURCE_KINDS[values[f'sources.{name}.type']]
    if f.field == 'type':
        default = 'Required.'
    elif f.field == 'topic':
        default = "Default '' = topics.imu." if spec.name == 'imu_orientation' else f'Default /{name}.'
    elif f.field == 'estimate_bias':
        default = 'Default all false.'
    elif f.default is None:
        default = 'Required.'
    else:
        default = _default(f.unit, _yaml(f.default))
    if field_name in seen:
        rule = dimension_rule(f, spec)
        return f'{rule[0].upper()}{rule[1:]}. {default}'
    seen.add(field_name)
    said = f.field in ('type', 'topic', 'sigma', 'estimate_bias')  # the text says 'Required' or the default
    return f.description if said else f'{f.description} {default}'


def _unit_text(name: str, units: Mapping[str, str]) -> str:
    unit = units.get(name, 's' if name.endswith('_delay') else '')
    return f'{name} in {unit}.' if unit not in ('', '-') else f'{name}: no unit.'


def _default(unit: str, default: str) -> str:
    return f'Unit {unit}; default {default}.' if unit else f'Default {default}.'


def _join(text: str, note: str) -> str:
    note = ' '.join(note.split())
    return f'{text} {NOTE}{note}' if text and note else text or note


def _yaml(value: Any) -> str:
    """A value as a parameters file writes it: flow lists, floats with a '.' (ROS reads 1e-9 as a string
    otherwise in some parsers), strings quoted only where YAML would read them as something else."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return _float(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_yaml(x) for x in value) + ']'
    text = yaml.safe_dump(value, width=10**6)
    return text[:-len('\n...\n')] if text.endswith('\n...\n') else text.rstrip('\n')


def _float(x: float) -> str:
    text = repr(x)
    if 'e' not in text and abs(x) < 1e7:
        return text
    digits = next(p for p in range(17) if float(f'{x:.{p}e}') == x)
    mantissa, exponent = f'{x:.{digits}e}'.split('e')
    return f'{mantissa if "." in mantissa else mantissa + ".0"}e{int(exponent):+d}'


def main(argv: Sequence[str] | None = None) -> int:
    """Rewrite each named parameters file with its comments generated from the schema."""
    paths = list(sys.argv[1:] if argv is None else argv)
    if not paths:
        print('usage: python -m flight_state_estimator.params FILE.yaml ...', file=sys.stderr)
        return 2
    for name in paths:
        path = Path(name)
        text = path.read_text(encoding='utf-8')
        annotated = annotate(text, name)
        if annotated != text:
            path.write_text(annotated, encoding='utf-8')
            print(f'{name}: comments regenerated')
    return 0
