"""The node's logic modules import no rclpy (so they are testable and fuzzable without DDS)."""

import os
import subprocess
import sys

LOGIC_MODULES = ('settings', 'parameters', 'inputs', 'setpoints', 'guard', 'timing',
                 'diagnostics', 'throttle')


def test_logic_modules_do_not_import_rclpy():
    # In a fresh interpreter: other tests of the session import rclpy themselves.
    code = '\n'.join(
        ['import sys']
        + [f'import shield_ik_ros.{name}' for name in LOGIC_MODULES]
        + ["ros = sorted(m for m in sys.modules if m == 'rclpy' or m.startswith('rclpy.'))",
           "assert 'shield_ik_ros.setpoints' in sys.modules",
           "assert not ros, ros",
           "print('ok')"])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    result = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == 'ok'
