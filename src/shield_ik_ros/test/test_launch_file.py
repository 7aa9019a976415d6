"""The launch file is installed, and names only installed executables and files.

The launch tools are not on PyPI, so the file runs here against minimal stand-ins of the
``launch`` and ``launch_ros`` classes it uses, which record what it asks for. On a ROS install
``ros2 launch shield_ik_ros shield_ik.launch.py`` runs it for real.

``demo:=true`` must be the closed loop ``scripts/demo.sh eq37`` runs: the same three executables
(the script's recorder aside), the parameters the script gives them (read from the script), one
namespace, and topics that connect guidance -> node -> fake_hydraulics -> joint_states -> node
(read from the sources of the executables' modules).
"""

import ast
import collections
import importlib.metadata
import importlib.util
from pathlib import Path
import re
import shlex
import sys
import types

import pytest

ROOT = Path(__file__).resolve().parents[3]
SHARE = ROOT / 'install' / 'shield_ik_ros' / 'share'
LAUNCH_FILE = SHARE / 'shield_ik_ros' / 'launch' / 'shield_ik.launch.py'
LIB = ROOT / 'install' / 'shield_ik_ros' / 'lib' / 'shield_ik_ros'
CONFIG = SHARE / 'shield_ik_ros' / 'config'
DEMO_SH = ROOT / 'scripts' / 'demo.sh'
DEMO = ('fake_guidance', 'fake_hydraulics', 'shield_ik_node')
#: Who publishes what to whom in the demo's closed loop.
FLOWS = [('fake_guidance', 'target_pose', 'shield_ik_node'),
         ('fake_guidance', 'target_twist', 'shield_ik_node'),
         ('fake_guidance', 'target_accel', 'shield_ik_node'),
         ('shield_ik_node', 'cylinder_setpoints', 'fake_hydraulics'),
         ('fake_hydraulics', 'joint_states', 'shield_ik_node')]


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _Substitution(_Recorded):
    """Resolves against the launch arguments given to :func:`_resolve`."""


def _bool(text):
    """A condition's text as launch reads it ('true'/'1', 'false'/'0', any case)."""
    value = str(text).lower()
    if value not in ('true', '1', 'false', '0'):
        raise ValueError(f'{text!r} is not a boolean launch argument')
    return value in ('true', '1')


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
            return _bool(_resolve(value.args[0], arguments))
        if kind == 'UnlessCondition':
            return not _bool(_resolve(value.args[0], arguments))
        if kind == 'NotSubstitution':
            return str(not _bool(_resolve(value.args[0], arguments))).lower()
        if kind in ('AndSubstitution', 'OrSubstitution'):
            left, right = (_bool(_resolve(v, arguments)) for v in value.args)
            return str(left and right if kind == 'AndSubstitution' else left or right).lower()
        raise AssertionError(f'no stand-in resolves {kind}')
    return value


@pytest.fixture
def launch_description(monkeypatch):
    """Load the installed launch file with the stand-ins; returns its LaunchDescription."""
    if not LAUNCH_FILE.exists():
        pytest.fail(f'{LAUNCH_FILE} is not installed (colcon build)')
    # Only names that Jazzy's launch and launch_ros have: any other import fails here.
    names = {'launch': ['LaunchDescription'],
             'launch.actions': ['DeclareLaunchArgument', 'Shutdown'],
             'launch.conditions': [], 'launch.substitutions': [], 'launch_ros': [],
             'launch_ros.actions': ['Node'], 'launch_ros.substitutions': []}
    substitutions = {'launch.conditions': ['IfCondition', 'UnlessCondition'],
                     'launch.substitutions': ['LaunchConfiguration', 'PathJoinSubstitution',
                                              'AndSubstitution', 'OrSubstitution',
                                              'NotSubstitution'],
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


def _started(description, **given):
    """(arguments, the Node actions whose condition holds) for launch arguments ``given``."""
    declared, nodes = _entities(description)
    arguments = {name: _resolve(kw['default_value'], {}) for name, kw in declared.items()}
    assert set(given) <= set(arguments), 'an argument the launch file does not declare'
    arguments.update(given)
    return arguments, [n for n in nodes if _resolve(n.get('condition', True), arguments)]


def test_launch_arguments_are_declared_with_descriptions(launch_description):
    declared, _ = _entities(launch_description)
    assert set(declared) == {'params_file', 'namespace', 'node_name', 'fake_guidance', 'demo',
                             'steering'}
    assert all(kw.get('description') for kw in declared.values())


@pytest.mark.parametrize('fake_guidance, expected', [
    ('false', ['shield_ik_node']), ('true', ['shield_ik_node', 'fake_guidance'])])
def test_launch_starts_installed_executables_with_the_installed_parameters(
        launch_description, fake_guidance, expected):
    arguments, started = _started(launch_description, fake_guidance=fake_guidance)
    assert [n['executable'] for n in started] == expected
    for node in started:
        assert node['package'] == 'shield_ik_ros'
        assert (LIB / node['executable']).is_file(), node['executable']
    (params,) = started[0]['parameters']
    params_file = Path(_resolve(params, arguments))
    assert params_file == CONFIG / 'paper_machine.yaml'
    assert params_file.is_file()
    assert all(_resolve(n['namespace'], arguments) == '' for n in started)


def _demo_sh_eq37():
    """{executable: (parameters files, {name: value})} of scripts/demo.sh's eq37 scenario."""
    text = DEMO_SH.read_text(encoding='utf-8')
    body = re.search(r'^eq37\(\) \{\n(.*?)^\}', text, re.S | re.M).group(1)
    body = body.replace('\\\n', ' ')
    variables = dict(re.findall(r'^\s*local (\w+)=(\S+)$', body, re.M))
    started = {}
    for exe, args in re.findall(r'"\$lib/(\w+)"([^>&|]*)', body):
        for name, value in variables.items():
            args = args.replace(f'${name}', value)
        words = shlex.split(args)
        files = [Path(w).name for flag, w in zip(words, words[1:]) if flag == '--params-file']
        params = dict(w.split(':=', 1) for flag, w in zip(words, words[1:]) if flag == '-p')
        started[exe] = (files, {k: _typed(v) for k, v in params.items()})
    return started


def _typed(text):
    """A ``-p name:=value`` value as ROS types it (bool, int, float or string)."""
    if text in ('true', 'false'):
        return text == 'true'
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def test_demo_sh_is_read():
    # The script as the other demo tests read it: three processes plus the recorder.
    script = _demo_sh_eq37()
    assert set(script) == set(DEMO) | {'record_setpoints'}
    assert script['fake_guidance'][1]['time_scale'] == 10.0
    assert script['shield_ik_node'][0] == ['paper_machine.yaml', 'demo_10x.yaml']


@pytest.mark.parametrize('namespace', ['', 'tbm1'])
@pytest.mark.parametrize('fake_guidance', ['false', 'true'])
def test_demo_starts_the_closed_loop_of_demo_sh(launch_description, namespace, fake_guidance):
    arguments, started = _started(launch_description, demo='true', namespace=namespace,
                                  fake_guidance=fake_guidance)
    counts = collections.Counter(n['executable'] for n in started)
    assert sorted(counts.elements()) == sorted(DEMO), 'each of the three, once'
    script = _demo_sh_eq37()
    for node in started:
        exe = node['executable']
        assert node['package'] == 'shield_ik_ros'
        assert (LIB / exe).is_file(), exe
        assert _resolve(node['namespace'], arguments) == namespace, exe
        files, values = [], {}
        for entry in node.get('parameters', []):
            if isinstance(entry, dict):
                values.update(entry)
            else:
                files.append(Path(_resolve(entry, arguments)))
        assert all(f.is_file() and f.parent == CONFIG for f in files), files
        script_files, script_values = script[exe]
        assert [f.name for f in files] == script_files, exe
        assert values == script_values, exe
        # ROS parameters are typed: 1 for a double parameter would fail at start-up.
        declared = _tool_parameters(exe)
        for name, value in values.items():
            assert name in declared, f'{exe} declares no {name}'
            assert type(value) is type(declared[name]), f'{exe} {name}: {value!r}'


def test_demo_ends_with_the_guidance_run(launch_description):
    _, started = _started(launch_description, demo='true')
    (guidance,) = [n for n in started if n['executable'] == 'fake_guidance']
    assert type(guidance['on_exit']).__name__ == 'Shutdown'
    assert {k: v for p in guidance['parameters'] for k, v in p.items()}['exit_at_end'] is True


@pytest.mark.parametrize('demo', ['false', 'true'])
@pytest.mark.parametrize('name', [None, 'thrust_ik'])
def test_shield_ik_node_is_named_by_node_name(launch_description, demo, name):
    # name= makes launch pass -r __node:=NAME: the node is one node in the graph in either
    # tick mode, so the name is the user's (test/test_node_changes.py checks the graph).
    arguments = {'demo': demo, **({'node_name': name} if name else {})}
    resolved, started = _started(launch_description, **arguments)
    (node,) = [n for n in started if n['executable'] == 'shield_ik_node']
    assert _resolve(node['name'], resolved) == (name or 'shield_ik_node')


def _tool_module(exe):
    """The module an installed executable runs (its console_scripts entry point)."""
    points = importlib.metadata.distribution('shield_ik_ros').entry_points
    (point,) = [p for p in points if p.group == 'console_scripts' and p.name == exe]
    return point.value.split(':')[0]


def _tool_parameters(exe):
    """{name: default} an executable declares."""
    if exe == 'shield_ik_node':
        from shield_ik_ros.parameters import NODE_PARAMETERS
        return {name: spec.default for name, spec in NODE_PARAMETERS.items()}
    module = importlib.import_module(_tool_module(exe))
    return {name: spec.default for name, spec in module.PARAMETERS.items()}


def _topics(exe):
    """({topic: type} published, {topic: type} subscribed) by create_* calls in its module and
    in the package modules it imports (the node's topics are in node_io.py)."""
    module = _tool_module(exe)
    trees = [ast.parse(Path(importlib.util.find_spec(module).origin).read_text(encoding='utf-8'))]
    package = module.rsplit('.', 1)[0]
    for node in list(trees[0].body):
        if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
            spec = importlib.util.find_spec(f'{package}.{node.module}')
            trees.append(ast.parse(Path(spec.origin).read_text(encoding='utf-8')))
    found = {'create_publisher': {}, 'create_subscription': {}}
    for call in (c for tree in trees for c in ast.walk(tree)):
        if isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute) \
                and call.func.attr in found and len(call.args) >= 2 \
                and isinstance(call.args[1], ast.Constant):
            found[call.func.attr][call.args[1].value] = ast.unparse(call.args[0])
    return found['create_publisher'], found['create_subscription']


def _resolved(topic, node, arguments):
    """The full topic name in the node's namespace, after its remappings."""
    topic = dict(node.get('remappings', [])).get(topic, topic)
    if topic.startswith('/'):
        return topic
    namespace = _resolve(node['namespace'], arguments).strip('/')
    return '/' + '/'.join(p for p in (namespace, topic) if p)


@pytest.mark.parametrize('namespace', ['', 'tbm1'])
def test_demo_topics_close_the_loop(launch_description, namespace):
    arguments, started = _started(launch_description, demo='true', namespace=namespace)
    nodes = {n['executable']: n for n in started}
    topics = {exe: _topics(exe) for exe in nodes}
    for source, topic, sink in FLOWS:
        published, _ = topics[source]
        _, subscribed = topics[sink]
        assert topic in published, f'{source} publishes no {topic}'
        name = _resolved(topic, nodes[source], arguments)
        sinks = {_resolved(t, nodes[sink], arguments): kind for t, kind in subscribed.items()}
        assert name in sinks, f'{sink} does not subscribe {name} ({source} publishes it)'
        assert sinks[name] == published[topic], f'{topic}: types differ'


#: shield_steering <-> shield_ik_node (docs/steering_node.md).
STEERING_FLOWS = [('shield_steering', 'target_pose', 'shield_ik_node'),
                  ('shield_steering', 'target_twist', 'shield_ik_node'),
                  ('shield_steering', 'target_accel', 'shield_ik_node'),
                  ('shield_ik_node', 'ring_transforms', 'shield_steering'),
                  ('shield_ik_node', 'estimated_pose', 'shield_steering')]


@pytest.mark.parametrize('namespace', ['', 'tbm1'])
def test_steering_starts_beside_the_node_and_connects(launch_description, namespace):
    arguments, started = _started(launch_description, steering='true', namespace=namespace)
    nodes = {n['executable']: n for n in started}
    assert sorted(n['executable'] for n in started) == ['shield_ik_node', 'shield_steering']
    assert (LIB / 'shield_steering').is_file()
    # Its own defaults only: the node's parameters file would be unknown parameters to it.
    assert not nodes['shield_steering'].get('parameters')
    topics = {exe: _topics(exe) for exe in nodes}
    for source, topic, sink in STEERING_FLOWS:
        published, _ = topics[source]
        _, subscribed = topics[sink]
        assert topic in published, f'{source} publishes no {topic}'
        name = _resolved(topic, nodes[source], arguments)
        sinks = {_resolved(t, nodes[sink], arguments): kind for t, kind in subscribed.items()}
        assert name in sinks, f'{sink} does not subscribe {name} ({source} publishes it)'
        assert sinks[name] == published[topic], f'{topic}: types differ'


def test_steering_is_off_by_default_and_not_with_the_demo(launch_description):
    for given in ({}, {'demo': 'true', 'steering': 'true'}):
        _, started = _started(launch_description, **given)
        assert 'shield_steering' not in [n['executable'] for n in started], given
