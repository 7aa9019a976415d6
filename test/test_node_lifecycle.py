"""The installed executable: a bad start-up configuration exits 2 naming the parameter, integer
values for doubles are taken, a parameters file builds the machine, signals stop it cleanly.

One bad value per path that reaches the exit (rclpy's declaration: an unknown name, a wrong
type; the node's ranges; the core's machine; the groups): every reason of each is tested
without DDS (src/shield_ik_ros/test/test_settings.py, src/shield_ik_core/test/test_config.py).
"""

from pathlib import Path
import signal

import pytest

from node_harness import (DEFAULT_PARAMS, get_parameter, NODE_EXE, params_for_any_namespace,
                          pose_msg, Process)

EXIT_CONFIG_ERROR = 2


def write_params(path, **overrides):
    """The default file with ``section.name: value`` lines replaced or added."""
    text = DEFAULT_PARAMS.read_text(encoding='utf-8')
    lines = text.splitlines()
    for dotted, value in overrides.items():
        section, name = dotted.split('.', 1) if '.' in dotted else (None, dotted)
        if section is None:
            lines.insert(lines.index('  ros__parameters:') + 1, f'    {name}: {value}')
            continue
        head = lines.index(f'    {section}:')
        for k in range(head + 1, len(lines)):
            if lines[k].strip().startswith(f'{name}:'):
                lines[k] = f'      {name}: {value}'
                break
        else:
            lines.insert(head + 1, f'      {name}: {value}')
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return params_for_any_namespace(path, path)


@pytest.mark.parametrize('overrides, needle', [
    ({'limits.stroke_max_m': -1.0}, 'limits.stroke_max_m'),
    ({'geometry.numbering': 'sideways'}, 'geometry.numbering'),
    ({'geometry.ring_radius_m': 'big'}, 'geometry.ring_radius_m'),
    ({'limits.max_sped_m_s': 0.2}, 'limits.max_sped_m_s'),
    ({'groups.names': '[A, B, C]'}, 'groups.names'),
    ({'rate_hz': 0.0}, 'rate_hz'),
    # 0 is the core's "no limit"; the node's stream needs finite limits.
    ({'limits.max_speed_m_s': 0.0}, 'limits.max_speed_m_s = 0'),
])
def test_bad_startup_configuration_exits_nonzero_naming_the_parameter(ros, tmp_path, overrides,
                                                                      needle):
    params = write_params(tmp_path / 'bad.yaml', **overrides)
    proc = Process(NODE_EXE, tmp_path / 'node.log', namespace='bad_config', params_file=params)
    try:
        rc = proc.wait()
        output = proc.output()
    finally:
        proc.close()
    assert rc == EXIT_CONFIG_ERROR, output
    assert 'FATAL' in output and needle in output, output


def test_integer_values_for_float_parameters_are_accepted(launch):
    proc, probe = launch({'rate_hz': 50, 'limits.max_speed_m_s': 1})
    assert probe.spin_for_messages(probe.diagnostics, 1)
    assert proc.proc.poll() is None, proc.output()
    for name, value in (('rate_hz', 50.0), ('limits.max_speed_m_s', 1.0)):
        got = get_parameter(probe, name)
        assert got == value and isinstance(got, float), (name, got)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_the_node_cleanly_in_the_timer_tick(launch, sig):
    """The timer tick's stop (test_node_deadline.py stops the deadline tick)."""
    from shield_ik_core import default_machine
    proc, probe = launch({'rate_hz': 1000.0, 'tick_mode': 'timer'})
    position = default_machine().retracted_position() + [0.5, 0.0, 0.0]

    def publish():
        probe.pose_pub.publish(pose_msg(position, (0.0, 0.0, 0.0, 1.0), probe.now_ns()))
    assert probe.spin_until(lambda: len(probe.setpoints) > 100, every=publish)
    # By itself, with status 0, through its stop flag (Process.stop kills it after TIMEOUT_S:
    # status -9). How long it takes is bench/bench_node.py's (stop after SIGINT).
    rc, _ = proc.stop(sig)
    assert rc == 0, (rc, proc.output())
    assert 'stopping' in proc.output() and 'Traceback' not in proc.output()


EXPLICIT = """/**:
  ros__parameters:
    geometry:
      layout: explicit
      ring_points_m: [0.0, 0.0, 2.0, 0.0, 1.732051, 1.0, 0.0, 1.732051, -1.0,
                      0.0, 0.0, -2.0, 0.0, -1.732051, -1.0, 0.0, -1.732051, 1.0]
      shield_points_m: [0.0, 0.0, 1.9, 0.0, 1.645448, 0.95, 0.0, 1.645448, -0.95,
                        0.0, 0.0, -1.9, 0.0, -1.645448, -0.95, 0.0, -1.645448, 0.95]
      closed_lengths_m: [1.5, 1.5, 1.5, 1.5, 1.5, 1.6]
    limits:
      stroke_min_m: 0.0
      stroke_max_m: 1.0
    groups:
      names: [upper, lower]
      upper: [1, 2, 6]
      lower: [3, 4, 5]
    ring_build:
      min_engaged: 3          # of 6 (the default 12 is the paper machine's: refused here)
"""


def test_explicit_layout_and_groups_from_a_file_build_the_machine(launch, tmp_path):
    from shield_ik_core import load_machine, solve
    path = tmp_path / 'explicit.yaml'
    path.write_text(EXPLICIT, encoding='utf-8')
    proc, probe = launch({'diagnostics_period_s': 0.2, 'input_timeout_s': 5.0},
                         params_file=path)
    machine = load_machine(str(path))
    assert machine.groups == {'upper': [1, 2, 6], 'lower': [3, 4, 5]}
    position = (1.6, 0.0, 0.0)
    assert probe.spin_until(lambda: probe.setpoints, every=lambda: probe.pose_pub.publish(
        pose_msg(position, (0.0, 0.0, 0.0, 1.0), probe.now_ns())))     # fresh: never too old
    setpoint = probe.setpoints[-1]
    assert list(setpoint.joint_names) == [f'cylinder_{i:02d}' for i in range(1, 7)]
    expected = solve(machine, position, (0.0, 0.0, 0.0, 1.0)).strokes
    assert list(setpoint.points[0].positions) == pytest.approx(list(expected), abs=1e-9)
    # Cylinder 6 is 0.1 m longer when closed: its stroke is 0.1 m shorter.
    assert setpoint.points[0].positions[5] == pytest.approx(expected[0] - 0.1, abs=1e-6)


def test_installed_default_parameters_are_a_real_copy_of_the_core_file():
    from shield_ik_core import default_config_path
    assert DEFAULT_PARAMS.is_file() and not DEFAULT_PARAMS.is_symlink()
    assert DEFAULT_PARAMS.read_bytes() == Path(default_config_path()).read_bytes()
