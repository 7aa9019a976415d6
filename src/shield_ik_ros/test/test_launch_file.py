"""The launch file is installed, and names only installed executables and files.

The launch tools are not on PyPI, so the file runs here against minimal stand-ins of the
``launch`` and ``launch_ros`` classes it uses, which record what it asks for. On a ROS install
``ros2 launch shield_ik_ros shield_ik.launch.py`` runs it for real.
"""

import importlib.util
from pathlib import Path
import sys
import types

import pytest

ROOT = Path(__file__).resolve().parents[3]
SHARE = ROOT / 'install' / 'shield_ik_ros' / 'share'
LAUNCH_FILE = SHARE / 'shield_ik_ros' / 'launch' / 'shield_ik.launch.py'
LIB = ROOT / 'install' / 'shield_ik_ros' / 'lib' / 'shield_ik_ros'


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _Substitution(_Recorded):
    """Resolves against the launch arguments given to :func:`_resolve`."""


def _resolve(value, arguments):
    if isinstance(value, _Substitution):
        kind = type(value).__name__
        if kind == 'LaunchConfiguration':
            return arguments[value.args[0]]
        if kind == 'FindPackageShare':
            return str(SHARE / value.args[0])
        if kind == 'PathJoinSubstitution':
            return str(Path(*(_resolve(p, arguments) for p in value.args[0])))
        if kind == 'IfCondition':
            return _resolve(value.args[0], arguments).lower() == 'true'
    return value


@pytest.fixture
def launch_description(monkeypatch):
    """Load the installed launch file with the stand-ins; returns its LaunchDescription."""
    if not LAUNCH_FILE.exists():
        pytest.fail(f'{LAUNCH_FILE} is not installed (colcon build)')
    names = {'launch': ['LaunchDescription'], 'launch.actions': ['DeclareLaunchArgument'],
             'launch.conditions': [], 'launch.substitutions': [], 'launch_ros': [],
             'launch_ros.actions': ['Node'], 'launch_ros.substitutions': []}
    substitutions = {'launch.conditions': ['IfCondition'],
                     'launch.substitutions': ['LaunchConfiguration', 'PathJoinSubstitution'],
                     'launch_ros.substitutions': ['FindPackageShare']}
    for module, classes in names.items():
        fake = types.ModuleType(module)
        for cls in classes:
            setattr(fake, cls, type(cls, (_Recorded,), {}))
        for cls in substitutions.get(module, []):
            setattr(fake, cls, type(cls, (_Substitution,), {}))
        monkeypatch.setitem(sys.modules, module, fake)
    spec = importlib.util.spec_from_file_location('shield_ik_launch', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.generate_launch_description()


def _entities(description):
    (entities,) = description.args
    declared = {e.args[0]: e.kwargs for e in entities
                if type(e).__name__ == 'DeclareLaunchArgument'}
    nodes = [e.kwargs for e in entities if type(e).__name__ == 'Node']
    return declared, nodes


def test_launch_arguments_are_declared_with_descriptions(launch_description):
    declared, _ = _entities(launch_description)
    assert set(declared) == {'params_file', 'namespace', 'fake_guidance'}
    assert all(kw.get('description') for kw in declared.values())


@pytest.mark.parametrize('fake_guidance, expected', [
    ('false', ['shield_ik_node']), ('true', ['shield_ik_node', 'fake_guidance'])])
def test_launch_starts_installed_executables_with_the_installed_parameters(
        launch_description, fake_guidance, expected):
    declared, nodes = _entities(launch_description)
    arguments = {name: _resolve(kw['default_value'], {}) for name, kw in declared.items()}
    arguments['fake_guidance'] = fake_guidance
    started = [n for n in nodes if _resolve(n.get('condition', True), arguments) is not False]
    assert [n['executable'] for n in started] == expected
    for node in started:
        assert node['package'] == 'shield_ik_ros'
        assert (LIB / node['executable']).is_file(), node['executable']
    (params,) = started[0]['parameters']
    params_file = Path(_resolve(params, arguments))
    assert params_file == SHARE / 'shield_ik_ros' / 'config' / 'paper_machine.yaml'
    assert params_file.is_file()
    assert all(_resolve(n['namespace'], arguments) == '' for n in started)
