"""Every public function of the core documents its parameters and what it returns (numpydoc).

Public: named in ``shield_ik_core.__all__`` or in the ``__all__`` of a library module, in
subpackages too (the command-line modules are not the library). A function with parameters
needs a ``Parameters`` section; one that returns a value needs ``Returns``. Where a docstring
speaks of quaternions it states their order, (x, y, z, w).
"""

import ast
import importlib
import inspect
import pkgutil
import re
import textwrap

import pytest

import shield_ik_core


def _section(name):
    return re.compile(rf'^[ \t]*{name}\n[ \t]*-{{{len(name)}}}[ \t]*$', re.M)


PARAMETERS, RETURNS, YIELDS = _section('Parameters'), _section('Returns'), _section('Yields')


def _public_functions():
    # Subpackages too (forward.fit, ...): what their modules offer each other is public.
    names = [info.name
             for info in pkgutil.walk_packages(shield_ik_core.__path__, 'shield_ik_core.')]
    modules = [shield_ik_core] + [
        importlib.import_module(name) for name in names
        if name.rsplit('.', 1)[1] not in ('cli', '__main__') and not name.endswith('_cli')]
    found = {}
    for module in modules:
        for name in getattr(module, '__all__', ()):
            obj = getattr(module, name)
            if inspect.isfunction(obj):
                found.setdefault(f'{obj.__module__}.{obj.__name__}', obj)
    return found


FUNCTIONS = _public_functions()


def _returns_a_value(function):
    """True if the body (not nested functions) has ``return <value>`` or ``yield``."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(function))).body[0]

    def visit(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda,
                                  ast.ClassDef)):
                continue
            if isinstance(child, (ast.Yield, ast.YieldFrom)):
                return True
            if isinstance(child, ast.Return) and child.value is not None and not (
                    isinstance(child.value, ast.Constant) and child.value.value is None):
                return True
            if visit(child):
                return True
        return False
    return visit(tree)


def test_the_public_functions_are_found():
    names = {key.rsplit('.', 1)[1] for key in FUNCTIONS}
    assert {'solve', 'strokes', 'extrapolate', 'paper_trajectory', 'matrix_from_quaternion',
            'read_trajectory_csv', 'workspace_envelope', 'load_machine'} <= names
    assert len(FUNCTIONS) > 40


@pytest.mark.parametrize('name', sorted(FUNCTIONS))
def test_public_function_has_numpydoc_parameters_and_returns(name):
    function = FUNCTIONS[name]
    doc = inspect.getdoc(function) or ''
    assert doc, f'{name} has no docstring'
    if inspect.signature(function).parameters:
        assert PARAMETERS.search(doc), f'{name}: no Parameters section'
        for parameter in inspect.signature(function).parameters:
            if parameter not in ('args', 'kwargs'):
                assert re.search(rf'\b{parameter}\b', doc.split('Parameters', 1)[1]), \
                    f'{name}: parameter {parameter} not documented'
    if _returns_a_value(function):
        assert RETURNS.search(doc) or YIELDS.search(doc), f'{name}: no Returns section'
    if re.search(r'quaternion', doc, re.I) and PARAMETERS.search(doc):
        assert '(x, y, z, w)' in doc, f'{name}: quaternion order (x, y, z, w) not stated'


def test_the_checks_catch_an_undocumented_function():
    def undocumented(position, orientation):
        """Strokes."""
        return position

    doc = inspect.getdoc(undocumented)
    assert not PARAMETERS.search(doc) and not RETURNS.search(doc)
    assert _returns_a_value(undocumented)

    def writes(path):
        """Write."""
        if path:
            return
        return None

    assert not _returns_a_value(writes)
