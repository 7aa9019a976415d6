"""The node's logic modules import no rclpy (so they are testable and fuzzable without DDS).

Every module of the package is checked, found in its directory: a new module is logic unless it
is added to ROS_MODULES with its reason.
"""

import os
from pathlib import Path
import subprocess
import sys

PACKAGE_DIR = Path(__file__).resolve().parents[1] / 'shield_ik_ros'

#: The modules that may import rclpy at import time, each because it is ROS plumbing itself.
ROS_MODULES = frozenset((
    'node',             # the lifecycle node: parameters, topics, timers; its decisions are logic
    'node_io',          # the node's publishers, subscriptions and services (message types)
    'qos',              # rclpy QoS profiles of the topics, shared by the node and the tools
    'process',          # signal flag and spin loop of every executable (rclpy executor)
    'deadline',         # the deadline tick thread: takes messages from rclpy subscriptions
    'declare',          # declares a schema on an rclpy node (descriptors, overrides)
    'messages',         # the node's preallocated ROS messages
    'fake_guidance',    # console script: a guidance publisher node
    'fake_hydraulics',  # console script: the ROS node around hydraulics.py (logic, checked)
    'record',           # console script record_setpoints: a subscriber node writing a file
    'steering_node',    # console script shield_steering: the ROS node around steering_logic
    'fake_erector',     # console script: the ROS node around erector.py (logic, checked)
    'record_bag',       # console script: raw subscriptions written by bag.py (logic, checked)
    'fake_tunnel',      # console script: the ROS node around tunnel_world.py (logic, checked)
))
# Not listed, so checked: demo_jump and demo_report are `python -m` tools whose scenario and
# report code is tested without ROS (test_demo_tools.py); demo_jump imports rclpy in run() only.


def package_modules():
    return sorted(p.stem for p in PACKAGE_DIR.glob('*.py') if p.stem != '__init__')


def test_the_allow_list_names_modules_of_the_package():
    assert ROS_MODULES <= set(package_modules()), ROS_MODULES - set(package_modules())


def test_logic_modules_do_not_import_rclpy():
    logic = [m for m in package_modules() if m not in ROS_MODULES]
    assert {'setpoints', 'feedback', 'hydraulics', 'steering_logic'} <= set(logic)     # the directory was read
    # In a fresh interpreter (other tests of the session import rclpy themselves), one import
    # at a time: the first module that brings rclpy in is named.
    code = '\n'.join([
        'import importlib, sys',
        f'for name in {logic!r}:',
        "    importlib.import_module('shield_ik_ros.' + name)",
        "    ros = sorted(m for m in sys.modules if m == 'rclpy' or m.startswith('rclpy.'))",
        "    assert not ros, f'shield_ik_ros.{name} imports {ros[:3]}'",
        "print('ok')"])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    result = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip() == 'ok'
