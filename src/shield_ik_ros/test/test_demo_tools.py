"""The demo's ROS-free parts: the time-matched following error, and the jump scenario's summary
on a stream made offline by the core's SetpointGenerator (as the node makes it)."""

import math
import re
import subprocess
import sys

import numpy as np
import pytest
from shield_ik_core import default_machine, SetpointGenerator, solve

from shield_ik_ros import demo_jump
from shield_ik_ros.demo_report import following_error, interpolate_stream, measured_in_order

RNG = np.random.default_rng(7)


def cubic(t):
    """Strokes (N, 2) and velocities of two cubics in time."""
    c = np.array([[0.3, 0.02, -0.01, 0.004], [1.1, -0.05, 0.03, -0.002]])
    t = np.asarray(t)[:, None]
    x = c[:, 0] + c[:, 1] * t + c[:, 2] * t ** 2 + c[:, 3] * t ** 3
    v = c[:, 1] + 2 * c[:, 2] * t + 3 * c[:, 3] * t ** 2
    return x, v


def test_interpolation_between_setpoints_is_exact_for_cubic_strokes():
    t = np.arange(0.0, 2.0, 0.01)
    x, v = cubic(t)
    at = np.sort(RNG.uniform(0.0, t[-1], 300))
    np.testing.assert_allclose(interpolate_stream(t, x, v, at), cubic(at)[0], rtol=0,
                               atol=1e-13)
    # Linear interpolation would miss by up to a dt^2 / 8 (here ~ 1e-6 m): the test can tell.
    linear = np.column_stack([np.interp(at, t, x[:, k]) for k in range(2)])
    assert np.max(np.abs(linear - cubic(at)[0])) > 1e-7


def test_following_error_compares_each_measurement_with_the_setpoint_for_its_time():
    t = np.arange(0.0, 2.0, 0.01)
    x, v = cubic(t)
    # Measurements on another clock phase, some before and after the stream, 1 mm short.
    mt = np.sort(np.concatenate([RNG.uniform(-0.5, 2.5, 200), [0.0, t[-1]]]))
    measured = cubic(mt)[0] - np.array([0.001, -0.002])
    at, errors = following_error(t, x, v, mt, measured)
    inside = (mt >= 0.0) & (mt <= t[-1])
    np.testing.assert_array_equal(at, mt[inside])
    np.testing.assert_allclose(errors, np.tile([0.001, -0.002], (len(at), 1)), atol=1e-12)
    # A measurement a tick late, compared without matching in time, would differ by v dt.
    assert np.max(np.abs(x[1:] - x[:-1])) > 1e-4


def test_measured_columns_follow_the_setpoint_joint_names():
    data = {'joint_names': np.array(['c1', 'c2', 'c3']),
            'measured_joint_names': np.array(['c3', 'c1', 'c2']),
            'measured_stamp_ns': np.array([5, 6], np.int64),
            'measured_positions': np.array([[3.0, 1.0, 2.0], [30.0, 10.0, 20.0]])}

    class Data(dict):
        files = property(lambda self: list(self))
    stamps, positions = measured_in_order(Data(data))
    np.testing.assert_array_equal(positions, [[1.0, 2.0, 3.0], [10.0, 20.0, 30.0]])
    assert measured_in_order(Data({**data, 'measured_stamp_ns': np.array([], np.int64)})) is None


def offline_recording(machine):
    """The jump scenario's stream at 100 Hz as the node makes it (SetpointGenerator; a
    controlled stop while the target is unreachable), measured exactly, in the NPZ layout."""
    b = machine.limit_bounds
    gen = SetpointGenerator(b.max_speed, b.max_accel, b.stroke_min, b.stroke_max)
    gen.reset(np.full(machine.cylinder_count, demo_jump.START_STROKE_M))
    dt, zeros = 0.01, np.zeros(machine.cylinder_count)
    rows, phases, k = [], [], 0
    durations = {'rest': 1.0, 'jump': 1.2, 'unreachable': 2.5, 'recovery': 6.0}
    for name, _ in demo_jump.PHASES:
        stopped = rows[-1][0] if name == 'recovery' else None
        pose = demo_jump.phase_targets(machine, stopped)[name]
        solution = solve(machine, *pose)
        # Published 5 ms before the tick that first sees it (due trajectory_lead_s later).
        phases.append((name, int(round(k * dt * 1e9)) + 5_000_000, pose, solution))
        for _ in range(int(round(durations[name] / dt))):
            k += 1
            s = gen.step(dt, solution.strokes, zeros, zeros) if solution.feasible \
                else gen.stop(dt)
            rows.append((s.strokes.copy(), s.velocities.copy(), s.accelerations.copy()))
    stamps = np.arange(1, k + 1, dtype=np.int64) * 10_000_000
    due = stamps + 20_000_000                  # trajectory_lead_s 0.02
    x, v, a = (np.array([r[i] for r in rows]) for i in range(3))
    names = np.array(machine.cylinder_names)
    # Sensors at 50 Hz, 7 ms before each other tick's due time (the first before the stream),
    # reading the stream exactly; their names in reverse order.
    mt = due[::2] - 7_000_000
    return dict(stamp_ns=stamps, time_from_start_ns=np.full(k, 20_000_000, np.int64),
                positions=x, velocities=v, accelerations=a, joint_names=names,
                measured_stamp_ns=mt,
                measured_positions=interpolate_stream(due * 1e-9, x, v, mt * 1e-9)[:, ::-1],
                measured_joint_names=names[::-1],
                phase_names=np.array([p[0] for p in phases]),
                phase_start_ns=np.array([p[1] for p in phases], np.int64),
                phase_target_strokes=np.array([p[3].strokes for p in phases]),
                phase_feasible=np.array([p[3].feasible for p in phases]),
                phase_violation=np.array([', '.join(sorted({v.limit for v in p[3].violations}))
                                          for p in phases]),
                max_speed=b.max_speed, max_accel=b.max_accel, stroke_min=b.stroke_min,
                stroke_max=b.stroke_max)


@pytest.fixture(scope='module')
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp('jump') / 'jump.npz'
    np.savez(path, **offline_recording(default_machine()))
    return path


def test_jump_scenario_transitions_are_found_and_near_minimal(recording):
    data = np.load(recording)
    items = {i['name']: i for i in demo_jump.transitions(data)}
    assert list(items) == ['rest', 'jump', 'unreachable', 'recovery']
    assert items['rest']['end'] is not None and items['rest']['distance'] < 1e-12
    # The jump is interrupted by the unreachable target while the cylinders move.
    jump = items['jump']
    assert jump['end'] is None and jump['next'] == items['unreachable']['published']
    assert jump['distance'] == pytest.approx(demo_jump.JUMP_M, abs=1e-9)
    assert jump['minimal'] == pytest.approx(2 * math.sqrt(0.05 / 0.02))
    # The controlled stop from the speed it had, within max_accel (near v0 / a).
    stop = items['unreachable']
    assert not stop['feasible'] and 'ring_sway' in stop['violation']
    assert stop['speed'] > 0.01
    assert stop['minimal'] <= stop['duration'] <= 1.2 * stop['minimal'] + 0.05
    # The recovery: 80 mm further on average, 65-95 mm per cylinder (pitched), near-minimal.
    recovery = items['recovery']
    target = data['phase_target_strokes'][3]
    before = data['positions'][np.searchsorted(data['stamp_ns'], data['phase_start_ns'][3])]
    assert np.mean(target - before) == pytest.approx(demo_jump.RECOVERY_M, abs=1e-6)
    assert 0.09 < recovery['distance'] < 0.1
    assert recovery['minimal'] <= recovery['duration'] <= 1.2 * recovery['minimal'] + 0.05


def test_jump_scenario_summary_states_the_stream_rules(recording):
    lines = demo_jump.summarize(np.load(recording))
    text = '\n'.join(lines)
    assert 'stream-rule violations (shield_ik_core.stream.stream_violations): 0' in text
    step = [line for line in lines if line.startswith('largest stroke step')][0]
    ratios = [float(r) for r in re.findall(r'\): ([0-9.]+)', step)]
    assert len(ratios) == 2 and 0.2 < ratios[0] <= 1.0 and 0.9 < ratios[1] <= 1.0 + 1e-9
    assert 'controlled stop from' in text and 'exact tracking again at' in text
    # The measured strokes were the stream itself (sampled 3 ms after each tick): no error.
    error = [line for line in lines if line.startswith('largest following error')][0]
    assert ': 0.000 mm' in error
    assert 'bumpless start' in text


def test_jump_scenario_summary_reports_a_broken_stream(recording):
    data = dict(np.load(recording))
    x = data['positions'].copy()
    x[300:, 4] += 0.01             # a 10 mm step of one cylinder in one tick
    data['positions'] = x
    lines = demo_jump.summarize(data)
    step = [line for line in lines if line.startswith('largest stroke step')][0]
    assert float(re.findall(r'\): ([0-9.]+)', step)[0]) > 9.0
    assert not any(line.endswith('stream_violations): 0') for line in lines)


def test_plots_are_written_without_ros(recording, tmp_path):
    pytest.importorskip('matplotlib')
    png = tmp_path / 'jump.png'
    result = subprocess.run([sys.executable, '-m', 'shield_ik_ros.demo_jump', str(recording),
                             str(png), '--from'], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert png.stat().st_size > 20_000
    assert 'stream-rule violations' in result.stdout
