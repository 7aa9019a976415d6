"""The library does not depend on its command line: no library module imports the CLI."""

import ast
from pathlib import Path

import shield_ik_core

PACKAGE = Path(shield_ik_core.__file__).parent
# The command line: cli.py, its helper modules *_cli.py and python -m shield_ik_core.
CLI_SIDE = {'cli.py', '__main__.py'}


def _imports_the_cli(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            module = node.module or ''
            names = {a.name for a in node.names}
            if node.level == 1 and (module == 'cli' or module.endswith('_cli')
                                    or (module == '' and ('cli' in names or any(
                                        n.endswith('_cli') for n in names)))):
                yield node.lineno
            if node.level == 0 and module.startswith('shield_ik_core.') \
                    and module.split('.')[1].endswith('cli'):
                yield node.lineno
        elif isinstance(node, ast.Import):
            if any(a.name.startswith('shield_ik_core.') and a.name.split('.')[1].endswith('cli')
                   for a in node.names):
                yield node.lineno


def test_no_library_module_imports_the_cli():
    library = [p for p in sorted(PACKAGE.glob('*.py'))
               if p.name not in CLI_SIDE and not p.stem.endswith('_cli')]
    assert {p.name for p in library} >= {'kinematics.py', 'workspace.py', 'trajectory_csv.py'}
    offenders = {p.name: list(_imports_the_cli(ast.parse(p.read_text(encoding='utf-8'))))
                 for p in library}
    assert {name: lines for name, lines in offenders.items() if lines} == {}


def test_the_check_sees_the_import_forms_it_forbids():
    for text in ('from .cli import _plot', 'from . import cli', 'import shield_ik_core.cli',
                 'from shield_ik_core.cli import CliError', 'from .forward_cli import x'):
        assert list(_imports_the_cli(ast.parse(text))), text
    assert not list(_imports_the_cli(ast.parse('from .kinematics import solve')))
