"""Fixtures of the node integration tests (see node_harness.py)."""

import itertools
import os

import pytest
import rclpy

from node_harness import NODE_EXE, params_for_any_namespace, Probe, Process

_names = itertools.count()


@pytest.fixture(scope='session')
def ros():
    """rclpy for the test process, on the run's domain (scripts/env.sh exports it)."""
    if not NODE_EXE.exists():
        pytest.fail(f'{NODE_EXE} is missing: build first (. scripts/env.sh)')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    # Without scripts/env.sh, still one domain per run, shared by this process and its nodes.
    os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    rclpy.init()
    yield
    rclpy.try_shutdown()


@pytest.fixture
def launch(ros, tmp_path):
    """launch(params=..., ...) -> (Process, Probe) for a node in its own namespace."""
    started = []

    def start(params=None, namespace=None, wait=True, reliable_inputs=True, **kwargs):
        namespace = namespace or f't{os.getpid()}_{next(_names)}'
        kwargs.setdefault('params_file', params_for_any_namespace(tmp_path / 'params.yaml'))
        # Tests of other things run without feedback (the node then assumes the cylinders rest
        # at the first target's strokes); the feedback tests set require_feedback themselves.
        params = {'require_feedback': False, **(params or {})}
        # SHIELD_IK_TICK_MODE=timer runs every node test with the timer tick.
        mode = os.environ.get('SHIELD_IK_TICK_MODE')
        if mode and 'tick_mode' not in (params or {}):
            params = {**(params or {}), 'tick_mode': mode}
        rate_hz = float((params or {}).get('rate_hz', 100.0)) or 100.0
        proc = Process(NODE_EXE, tmp_path / f'{namespace}.log', namespace=namespace,
                       params=params, **kwargs)
        probe = Probe(namespace, reliable_inputs=reliable_inputs, rate_hz=rate_hz)
        started.append((proc, probe))
        if wait:
            probe.wait_for_node()
        return proc, probe

    yield start
    faults = []
    for proc, probe in started:
        try:
            faults += probe.stamp_faults()
            probe.close()
        finally:
            proc.close()
    # Every node test checks every output stamp: strictly increasing, on the tick grid.
    assert not faults, '\n'.join(faults[:10])


def pytest_collection_modifyitems(config, items):
    """The rerun policy, declared here only (README, Tests): a test that talks over DDS (it
    uses the ``ros`` fixture, itself or through ``launch``) may be retried twice, with
    pytest-rerunfailures when installed. Discovery and delivery between processes on a shared
    machine can miss once; a real defect fails all three runs. No other test is retried.
    """
    if not config.pluginmanager.hasplugin('rerunfailures'):
        return
    for item in items:
        if 'ros' in item.fixturenames:
            item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=1))


_RERUN_FAILURES = []


def pytest_runtest_logreport(report):
    """Keep the failure that each rerun retried: a rerun means a race, to be found and fixed."""
    if report.outcome == 'rerun':
        _RERUN_FAILURES.append(report)


def pytest_terminal_summary(terminalreporter):
    """Print each retried failure (rerunfailures itself names the test only)."""
    if _RERUN_FAILURES:
        terminalreporter.section('failures that were rerun')
        for report in _RERUN_FAILURES:
            terminalreporter.write_line(f'{report.nodeid} ({report.when}):')
            terminalreporter.write_line(str(report.longrepr)[-4000:])
