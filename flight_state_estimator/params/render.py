"""Parameter text for people, generated from the schema: the key table of docs/configuration.md.

The schema (``params.schema``) is the one source of every key's meaning; nothing here writes a second
copy of it.
"""

from __future__ import annotations

from .schema import DYNAMIC, SCHEMA, SOURCE_FIELDS, SOURCE_TYPES
from .validate import to_text

__all__ = ['schema_markdown']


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
