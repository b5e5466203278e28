"""No import circle in the package, counting function-level and TYPE_CHECKING imports too.

Every module is parsed with ``ast`` (nothing is imported). An edge runs from a module to each package
module it imports, wherever the import statement stands; an import inside a function or under
``if TYPE_CHECKING:`` hides a circle from Python but not from a reader, so it counts. A package's
``__init__`` counts only for the names it defines itself: ``from ..bagio import read_flight`` is an edge
to ``bagio.reader``, where ``bagio/__init__`` takes the name from. Circles are the strongly connected
components of that graph.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = 'flight_state_estimator'

KNOWN_CIRCLES: list[set[str]] = []  # none: add one here only with the reason it cannot be broken


@dataclass
class Module:
    """One module of the package: its dotted name, whether it is a package ``__init__``, its syntax tree."""

    name: str
    is_package: bool
    tree: ast.Module
    reexports: dict[str, tuple[str, str]] = field(default_factory=dict)  # name -> (module, name there)


def package_modules(root: Path = ROOT / PACKAGE) -> dict[str, Module]:
    """Every module under ``root`` by dotted name (``flight_state_estimator.core.frames``)."""
    modules = {}
    for path in sorted(root.rglob('*.py')):
        parts = list(path.relative_to(root.parent).with_suffix('').parts)
        is_package = parts[-1] == '__init__'
        if is_package:
            parts = parts[:-1]
        name = '.'.join(parts)
        modules[name] = Module(name, is_package, ast.parse(path.read_text(), str(path)))
    return modules


def import_base(module: Module, node: ast.ImportFrom) -> str:
    """The absolute module name a ``from ... import`` statement takes names from."""
    if not node.level:
        return node.module or ''
    parts = module.name.split('.')
    keep = len(parts) - node.level + (1 if module.is_package else 0)
    return '.'.join(parts[:keep] + ([node.module] if node.module else []))


def record_reexports(modules: dict[str, Module]) -> None:
    """Note, for each package ``__init__``, which names it takes from a module of its own package."""
    for module in modules.values():
        if not module.is_package:
            continue
        for node in module.tree.body:
            if isinstance(node, ast.ImportFrom):
                base = import_base(module, node)
                if base.startswith(module.name + '.') and base in modules:
                    for alias in node.names:
                        module.reexports[alias.asname or alias.name] = (base, alias.name)


def defining_module(modules: dict[str, Module], base: str, name: str) -> str:
    """The module that ``from base import name`` really depends on (a submodule, a re-export's source)."""
    seen = set()
    while (base, name) not in seen:
        seen.add((base, name))
        if f'{base}.{name}' in modules:
            return f'{base}.{name}'
        module = modules[base]
        if name not in module.reexports:
            return base
        base, name = module.reexports[name]
    return base


def imported_modules(modules: dict[str, Module], module: Module) -> set[str]:
    """The package modules ``module`` imports anywhere in its body (functions and TYPE_CHECKING included)."""
    found = set()
    for node in ast.walk(module.tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name in modules)
        elif isinstance(node, ast.ImportFrom):
            base = import_base(module, node)
            if base in modules:
                found.update(defining_module(modules, base, alias.name) for alias in node.names)
    return found - {module.name}


def import_graph(modules: dict[str, Module]) -> dict[str, set[str]]:
    """Module name -> the package modules it imports."""
    record_reexports(modules)
    return {name: imported_modules(modules, module) for name, module in modules.items()}


def circles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, successors = work[-1]
            for successor in successors:
                if successor not in index:
                    index[successor] = low[successor] = len(index)
                    stack.append(successor)
                    on_stack.add(successor)
                    work.append((successor, iter(sorted(graph[successor]))))
                    break
                if successor in on_stack:
                    low[node] = min(low[node], index[successor])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = set()
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.add(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        found.append(component)
    return found


def short(names: set[str]) -> list[str]:
    """Module names without the package prefix, sorted."""
    return sorted(name.removeprefix(PACKAGE + '.') for name in names)


def test_circles_finds_a_circle_and_only_circles():
    graph = {'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}, 'e': set()}
    assert circles(graph) == [{'a', 'b', 'c'}]
    assert circles({'a': {'b'}, 'b': set()}) == []


def test_reexports_resolve_to_the_defining_module(tmp_path):
    package = tmp_path / 'pkg'
    (package / 'sub').mkdir(parents=True)
    (package / '__init__.py').write_text('')
    (package / 'sub' / '__init__.py').write_text('from .impl import thing\nLOCAL = 1\n')
    (package / 'sub' / 'impl.py').write_text('def thing():\n    from ..user import helper\n')
    (package / 'user.py').write_text('from .sub import thing\n\ndef helper():\n    pass\n')
    (package / 'other.py').write_text('from pkg.sub import LOCAL\n')
    graph = import_graph(package_modules(package))
    assert graph['pkg.user'] == {'pkg.sub.impl'} and graph['pkg.other'] == {'pkg.sub'}
    assert circles(graph) == [{'pkg.user', 'pkg.sub.impl'}]


def test_no_import_circle():
    found = circles(import_graph(package_modules()))
    known = [{f'{PACKAGE}.{name}' for name in circle} for circle in KNOWN_CIRCLES]
    new = [circle for circle in found if not any(circle <= allowed for allowed in known)]
    assert not new, 'import circles (break each, e.g. move the shared part into a module both import):\n' + \
        '\n'.join(' <-> '.join(short(circle)) for circle in new)
