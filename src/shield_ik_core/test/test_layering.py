"""Layering: no library module imports the command line, and no module imports itself back.

Every import statement counts, at the top or inside a function (a lazy import still makes the
two modules depend on each other), in every module of the package: the command-line modules
(cli.py, its helpers *_cli.py, __main__.py) and the forward subpackage included.
"""

import ast
import importlib.util
from pathlib import Path

import pytest

import shield_ik_core

PACKAGE = Path(shield_ik_core.__file__).parent


def _module_paths(root, package):
    """{dotted name: (path, is a package)} of every module below ``root``."""
    found = {}
    for path in sorted(root.rglob('*.py')):
        parts = (package,) + path.relative_to(root).with_suffix('').parts
        is_package = parts[-1] == '__init__'
        name = '.'.join(parts[:-1] if is_package else parts)
        # x.py beside x/__init__.py: a module left over in an install tree; Python imports the
        # package, the graph would mix the two.
        assert name not in found, f'{path} and {found[name][0]}: one is stale, rebuild clean'
        found[name] = (path, is_package)
    return found


def import_graph(root, package):
    """{module: {imported module of the package: first line}} from the modules' source.

    ``from X import name`` imports the module X.name when there is one, else X; imports of
    other packages are left out.
    """
    modules = _module_paths(root, package)
    graph = {}
    for name, (path, is_package) in modules.items():
        base = name.split('.') if is_package else name.split('.')[:-1]
        edges = graph[name] = {}
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                origin = node.module or ''
                if node.level:
                    origin = '.'.join(base[:len(base) + 1 - node.level]
                                      + ([node.module] if node.module else []))
                targets = [f'{origin}.{a.name}' if f'{origin}.{a.name}' in modules else origin
                           for a in node.names]
            else:
                continue
            for target in targets:
                if target in modules and target != name:
                    edges.setdefault(target, node.lineno)
    return graph


def import_cycles(graph):
    """The cycles of ``graph``, each as [m0, m1, ..., m0] (depth-first, each back edge once)."""
    cycles, state, path = [], {}, []

    def visit(module):
        state[module] = 'open'
        path.append(module)
        for target in sorted(graph[module]):
            if state.get(target) == 'open':
                cycles.append(path[path.index(target):] + [target])
            elif target not in state:
                visit(target)
        path.pop()
        state[module] = 'done'

    for module in sorted(graph):
        if module not in state:
            visit(module)
    return cycles


def _is_cli(module):
    last = module.rsplit('.', 1)[-1]
    return last in ('cli', '__main__') or last.endswith('_cli')


def _library_imports_of_the_cli(graph):
    return {module: {t: line for t, line in edges.items() if _is_cli(t)}
            for module, edges in graph.items()
            if not _is_cli(module) and any(_is_cli(t) for t in edges)}


GRAPH = import_graph(PACKAGE, 'shield_ik_core')


def test_the_graph_holds_every_module():
    assert {'shield_ik_core', 'shield_ik_core.cli', 'shield_ik_core.forward_cli',
            'shield_ik_core.stream_cli', 'shield_ik_core.__main__',
            'shield_ik_core.kinematics'} <= set(GRAPH)
    assert {'shield_ik_core.forward', 'shield_ik_core.forward.fit'} <= set(GRAPH)
    assert 'shield_ik_core.forward_cli' in GRAPH['shield_ik_core.cli']


def test_no_library_module_imports_the_cli():
    assert _library_imports_of_the_cli(GRAPH) == {}


def test_no_import_cycle():
    assert import_cycles(GRAPH) == []


def test_no_import_cycle_in_the_node_package():
    spec = importlib.util.find_spec('shield_ik_ros')       # locates it; imports no rclpy
    if spec is None or not spec.submodule_search_locations:
        pytest.skip('shield_ik_ros is not installed')
    root = Path(list(spec.submodule_search_locations)[0])
    graph = import_graph(root, 'shield_ik_ros')
    assert 'shield_ik_ros.node' in graph
    assert import_cycles(graph) == []


def _package(tmp_path, files):
    root = tmp_path / 'pkg'
    for name, text in {'__init__.py': '', **files}.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text, encoding='utf-8')
    return import_graph(root, 'pkg')


def test_the_checks_see_lazy_and_relative_imports(tmp_path):
    graph = _package(tmp_path, {
        'a.py': 'import numpy\n\n\ndef f():\n    from .b import x\n',
        'b.py': 'from . import a\n',
        'c.py': 'from .sub.d import y\n',
        'sub/__init__.py': 'from .d import y\n',
        'sub/d.py': 'import pkg.c\n',
        'e.py': 'from .forward_cli import x\n',
        'forward_cli.py': 'from .e import z\n',
        'f.py': 'def g():\n    from .cli import main\n',
        'cli.py': '',
        'ok.py': 'from .a import f\nfrom .sub import y\n'})
    assert graph['pkg.a'] == {'pkg.b': 5}
    assert graph['pkg.b'] == {'pkg.a': 1}
    assert graph['pkg.sub'] == {'pkg.sub.d': 1}
    assert sorted(map(tuple, import_cycles(graph))) == [
        ('pkg.a', 'pkg.b', 'pkg.a'), ('pkg.c', 'pkg.sub.d', 'pkg.c'),
        ('pkg.e', 'pkg.forward_cli', 'pkg.e')]
    assert _library_imports_of_the_cli(graph) == {'pkg.e': {'pkg.forward_cli': 1},
                                                  'pkg.f': {'pkg.cli': 2}}
    assert graph['pkg.ok'] == {'pkg.a': 1, 'pkg.sub': 2}
