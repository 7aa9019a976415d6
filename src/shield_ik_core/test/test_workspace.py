"""Workspace envelope and steering margin: analytic cases, symmetry, limits, margin sign, CLI."""

import csv
import math

import numpy as np
import pytest

from core_reference import motion
from shield_ik_core import (default_config_path, default_machine, load_parameters, Machine,
                            machine_from_parameters, matrix_from_euler_zyx, solve)
from shield_ik_core.cli import main
import shield_ik_core.workspace
from shield_ik_core.kinematics import LIMITS
from shield_ik_core.workspace import (DEFAULT_MAX_ANGLE_DEG, LIMIT_NAMES, limit_slacks,
                                      steering_margin, workspace_envelope)

R0_M = 2.99
CLOSED_M = 2.6
STROKE_MAX_M = 2.15


def _paper_machine(**overrides):
    parameters = load_parameters(default_config_path())
    parameters.update(overrides)
    return machine_from_parameters(parameters)


def _stroke_only_machine():
    """The paper's machine with only the stroke limits active."""
    return _paper_machine(**{'limits.max_sway_angle_deg': 0.0, 'limits.max_speed_m_s': 0.0,
                             'limits.max_accel_m_s2': 0.0, 'limits.max_condition_number': 0.0})


def _bisect(f, lo, hi, iterations=200):
    """Root of an increasing-or-decreasing f on [lo, hi] by bisection (independent of the code)."""
    f_lo = f(lo)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if (f(mid) > 0) == (f_lo > 0):
            lo, f_lo = mid, f(mid)
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _pitched_ring_strokes(pitch, x, count=27):
    """Closed form for the uniform ring (A_i = B_i = (0, R0 sin b, R0 cos b)) pitched about y.

    Ry(pitch) B_i = (R0 cos b sin pitch, R0 sin b, R0 cos b cos pitch), so with the shield
    origin at (x, 0, 0): d_i = (x + R0 cos b sin pitch, 0, R0 cos b (cos pitch - 1)).
    """
    c = np.cos(2 * np.pi * np.arange(count) / count)
    return np.hypot(x + R0_M * c * math.sin(pitch), R0_M * c * (math.cos(pitch) - 1)) - CLOSED_M


def _x_for_mean_stroke(pitch, mean_stroke):
    return _bisect(lambda x: _pitched_ring_strokes(pitch, x).mean() - mean_stroke, 0.0, 10.0)


def test_pitch_limit_at_mid_stroke_matches_single_cylinder_geometry():
    # At mid-range the top cylinder (No. 1, the only one exactly at 12 o'clock; the bottom
    # ones sit at +-6.7 deg from 6 o'clock) reaches its stroke limit first: at stroke_max when
    # pitching nose down, at stroke_min nose up. Its stroke is the single-cylinder expression
    # hypot(x + R0 sin(pitch), R0 (cos(pitch) - 1)) - L with x fixed by the mean stroke.
    mid = 0.5 * STROKE_MAX_M
    env = workspace_envelope(_stroke_only_machine(), mid, directions=4)

    def top_stroke(pitch):
        return _pitched_ring_strokes(pitch, _x_for_mean_stroke(pitch, mid))[0]

    down = _bisect(lambda p: top_stroke(p) - STROKE_MAX_M, 0.0, 0.6)
    up = _bisect(lambda p: top_stroke(-p), 0.0, 0.6)
    assert env.limits[0] == 'stroke_max' and env.cylinders[0] == 1
    assert env.limits[2] == 'stroke_min' and env.cylinders[2] == 1
    assert env.pitch_rad[0] == pytest.approx(down, abs=1e-6)
    assert -env.pitch_rad[2] == pytest.approx(up, abs=1e-6)
    # First order: R0 sin(pitch) = the remaining half stroke range.
    assert down == pytest.approx(math.asin(mid / R0_M), abs=0.01)


def test_envelope_axial_position_keeps_the_mean_stroke():
    env = workspace_envelope(_stroke_only_machine(), 0.8, directions=12)
    m = _stroke_only_machine()
    positions = np.stack([env.axial_position_m, np.zeros(12), np.zeros(12)], axis=1)
    rotations = matrix_from_euler_zyx(np.zeros(12), env.pitch_rad, env.yaw_rad)
    sol = solve(m, positions, rotations)
    np.testing.assert_allclose(sol.strokes.mean(axis=1), 0.8, atol=1e-12)
    assert np.all(sol.feasible)


def test_envelope_of_left_right_symmetric_ring_is_symmetric_in_yaw():
    # The 27-cylinder ring is symmetric under y -> -y, and Rz(-yaw) Ry(pitch) is the mirror
    # image of Rz(yaw) Ry(pitch): directions phi and -phi must have the same radius.
    env = workspace_envelope(_stroke_only_machine(), 0.9, directions=24)
    radius = env.radius_rad
    np.testing.assert_allclose(radius[1:], radius[1:][::-1], atol=1e-9)
    # ... but not top/bottom: 27 cylinders put one at 12 o'clock and none at 6 o'clock.
    assert abs(radius[0] - radius[12]) > 1e-4


def test_envelope_of_top_bottom_symmetric_ring_is_symmetric_in_pitch():
    machine = Machine.uniform(24, R0_M, CLOSED_M, 0.0, STROKE_MAX_M)
    env = workspace_envelope(machine, 1.3, directions=24)
    radius = env.radius_rad
    # phi -> pi - phi (pitch -> -pitch) and phi -> -phi (yaw -> -yaw).
    mirrored = radius[(12 - np.arange(24)) % 24]
    np.testing.assert_allclose(radius, mirrored, atol=1e-9)
    np.testing.assert_allclose(radius, radius[(-np.arange(24)) % 24], atol=1e-9)


def test_sway_limited_envelope_stops_where_shield_sway_reaches_the_limit():
    machine = default_machine()                      # 5 deg sway limit binds long before strokes
    env = workspace_envelope(machine, 1.0, directions=16)
    assert set(env.limits) == {'shield_sway'}
    positions = np.stack([env.axial_position_m, np.zeros(16), np.zeros(16)], axis=1)
    inside = solve(machine, positions, matrix_from_euler_zyx(0 * env.pitch_rad, env.pitch_rad,
                                                             env.yaw_rad))
    assert np.all(inside.feasible)
    np.testing.assert_allclose(inside.shield_sway_deg.max(axis=1), 5.0, atol=1e-6)
    grown = 1 + 1e-6
    outside = solve(machine, positions, matrix_from_euler_zyx(
        0 * env.pitch_rad, grown * env.pitch_rad, grown * env.yaw_rad))
    assert not np.any(outside.feasible)
    # Independent closed form for pure pitch: the sway at B_i is the angle between d_i and
    # the shield axis (cos p, 0, -sin p).
    pitch = env.pitch_rad[0]
    x = _x_for_mean_stroke(pitch, 1.0)
    c = np.cos(2 * np.pi * np.arange(27) / 27)
    d = np.stack([x + R0_M * c * math.sin(pitch), np.zeros(27),
                  R0_M * c * (math.cos(pitch) - 1)], axis=1)
    axis = np.array([math.cos(pitch), 0.0, -math.sin(pitch)])
    sway = np.degrees(np.arccos(d @ axis / np.linalg.norm(d, axis=1)))
    assert sway.max() == pytest.approx(5.0, abs=1e-6)


def test_speed_limit_with_steering_rate_makes_zero_attitude_unreachable():
    machine = _paper_machine(**{'limits.max_sway_angle_deg': 0.0})     # max speed 0.1 m/s
    # Advance 0.09 m/s plus R0 * 0.011 / R0 m/s from turning: the top cylinder needs 0.101.
    env = workspace_envelope(machine, 1.0, 0.09, 0.011 / R0_M, directions=8)
    assert not env.feasible_at_centre
    assert np.all(env.radius_rad == 0) and env.limits[0] == 'speed'
    slow = workspace_envelope(machine, 1.0, 0.09, 0.009 / R0_M, directions=8)
    still = workspace_envelope(machine, 1.0, directions=8)
    assert slow.feasible_at_centre
    assert np.all(slow.radius_rad <= still.radius_rad + 1e-9)


def test_limit_slacks_agree_with_solve_feasibility():
    machine = default_machine()
    rng = np.random.default_rng(3)
    count = 400
    euler = rng.normal(0.0, math.radians(4.0), (count, 3))
    positions = np.stack([rng.uniform(2.3, 5.0, count), rng.normal(0, 0.05, count),
                          rng.normal(0, 0.05, count)], axis=1)
    sol = solve(machine, positions, matrix_from_euler_zyx(euler[:, 0], euler[:, 1], euler[:, 2]),
                velocity=rng.normal(0, 0.05, (count, 3)),
                angular_velocity=rng.normal(0, 0.01, (count, 3)))
    slacks, _ = limit_slacks(sol)
    assert 0 < np.count_nonzero(sol.feasible) < count        # both kinds are exercised
    np.testing.assert_array_equal(slacks.min(axis=1) >= 0, sol.feasible)


@pytest.fixture(scope='module')
def boundary():
    machine = _stroke_only_machine()
    env = workspace_envelope(machine, 1.2, directions=8)
    return machine, env.axial_position_m[0], env.pitch_rad[0]


def _margin(machine, pitch, mean_stroke=1.2):
    # The margin holds the pose's mean stroke: place the pose at the envelope's advance.
    x = _x_for_mean_stroke(pitch, mean_stroke)
    return steering_margin(machine, [x, 0.0, 0.0], matrix_from_euler_zyx(0.0, pitch, 0.0),
                           directions=36)


def test_steering_margin_is_zero_on_the_boundary(boundary):
    machine, x, pitch = boundary
    assert x == pytest.approx(_x_for_mean_stroke(pitch, 1.2), abs=1e-9)
    margin = _margin(machine, pitch)
    assert margin.feasible
    assert abs(margin.angle_rad) < 1e-8 and abs(margin.slack) < 1e-8
    assert margin.limit == 'stroke_max'


def test_steering_margin_is_positive_inside_and_at_most_the_distance_to_the_edge(boundary):
    machine, x, pitch = boundary
    margin = _margin(machine, 0.5 * pitch)
    assert margin.feasible and margin.slack > 0
    assert 0 < margin.angle_rad <= 0.5 * pitch + 1e-6
    assert margin.angle_rad == pytest.approx(0.5 * pitch, rel=0.05)


def test_steering_margin_is_negative_outside(boundary):
    machine, x, pitch = boundary
    margin = _margin(machine, 1.2 * pitch)
    assert not margin.feasible and margin.slack < 0
    assert -0.2 * pitch - 1e-6 <= margin.angle_rad < 0
    # The outside pose really is unreachable, as solve says.
    x_out = _x_for_mean_stroke(1.2 * pitch, 1.2)
    assert not solve(machine, [x_out, 0, 0], matrix_from_euler_zyx(0, 1.2 * pitch, 0)).feasible


def test_workspace_command_prints_summary_and_writes_csv(tmp_path, capsys):
    path = tmp_path / 'envelope.csv'
    code = main(['workspace', '--advance', '1.0', '--directions', '8', '--csv', str(path)])
    out = capsys.readouterr().out
    assert code == 0
    assert 'max pitch up' in out and 'max yaw right' in out and 'shield_sway' in out
    with open(path, newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 8
    assert float(rows[2]['yaw_deg']) == pytest.approx(float(rows[2]['radius_deg']))
    assert {row['limit'] for row in rows} == {'shield_sway'}


def test_workspace_command_with_the_tail_gap_limit_reports_it_binding(tmp_path, capsys):
    # 0.02 m of the 70 mm gap left: the tail end, 6.2 m behind the origin, may swing 50 mm.
    cfg = tmp_path / 'gap.yaml'
    cfg.write_text('shield_ik_node:\n  ros__parameters:\n    limits:\n'
                   '      min_tail_gap_m: 0.02\n')
    path = tmp_path / 'envelope.csv'
    code = main(['workspace', '--config', str(cfg), '--advance', '1.0', '--directions', '8',
                 '--csv', str(path)])
    out = capsys.readouterr().out
    assert code == 0 and 'tail_gap' in out and 'limiting constraints: tail_gap 8/8' in out
    with open(path, newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert {row['limit'] for row in rows} == {'tail_gap'}
    for row in rows:
        assert float(row['radius_deg']) == pytest.approx(math.degrees(0.05 / 6.2), rel=0.02)


def test_tail_gap_slack_is_infinite_when_the_limit_is_off_and_zero_on_it():
    off = default_machine()
    # Lifted 0.05 m: 0.07 - 0.05 cos(6.7 deg) = 20.3 mm at cylinders 14 and 15 (next to 6
    # o'clock); 0.06 m: 10.4 mm, about half the limit short.
    p = off.retracted_position() + [1.0, 0.0, 0.05]
    k = LIMIT_NAMES.index('tail_gap')
    assert limit_slacks(solve(off, p, np.eye(3)))[0][k] == math.inf
    on = _paper_machine(**{'limits.min_tail_gap_m': 0.02})
    for lift, sign in ((0.0, 1), (0.01, -1)):
        sol = solve(on, p + [0, 0, lift], np.eye(3))
        slacks, cylinders = limit_slacks(sol)
        delta = math.radians(360 / 27 / 2)            # 6.7 deg from 6 o'clock
        gap = 3.22 - math.hypot(3.15 * math.sin(delta), 3.15 * math.cos(delta) + 0.05 + lift)
        assert slacks[k] == pytest.approx((gap - 0.02 + 1e-9) / 0.02, abs=1e-9)
        assert np.sign(slacks[k]) == sign and cylinders[k] in (14, 15)
        assert bool(sol.feasible) is (sign > 0)


def test_workspace_command_writes_plot(tmp_path):
    pytest.importorskip('matplotlib', reason='plotting needs matplotlib')
    path = tmp_path / 'envelope.png'
    assert main(['workspace', '--advance', '1.0', '--directions', '12', '--plot',
                 str(path)]) == 0
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@pytest.mark.parametrize('args, message', [
    (['--advance', '3.0'], 'outside the mean stroke range'),
    (['--advance', '1.0', '--directions', '2'], 'directions must be an integer in [3, '),
    (['--advance', '1.0', '--directions', '100000000'], 'directions must be an integer in [3, '),
    (['--advance', '1.0', '--max-angle', '95'], '--max-angle'),
    ([], 'required'),
])
def test_workspace_command_rejects_bad_arguments_in_one_line(args, message, capsys):
    assert main(['workspace'] + args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count('\n') == 1 and 'Traceback' not in err


@pytest.mark.parametrize('twist', [
    ([math.nan, 0.0, 0.0], None),
    (None, [0.0, math.nan, 0.0]),
])
def test_nan_twist_has_negative_infinite_slack_and_no_margin(twist):
    m = default_machine()
    p = m.retracted_position() + [1.0, 0.0, 0.0]
    sol = solve(m, p, np.eye(3), **motion(*twist))
    assert not sol.feasible
    slacks, _ = limit_slacks(sol)
    assert slacks[LIMIT_NAMES.index('speed')] == -math.inf
    margin = steering_margin(m, p, np.eye(3), *twist, directions=8)
    assert not margin.feasible and margin.slack == -math.inf


def test_nan_twist_is_infeasible_even_with_the_speed_limit_disabled():
    m = _paper_machine(**{'limits.max_speed_m_s': 0.0, 'limits.max_accel_m_s2': 0.0})
    p = m.retracted_position() + [1.0, 0.0, 0.0]
    slacks, _ = limit_slacks(solve(m, p, np.eye(3), velocity=[math.nan, 0.0, 0.0]))
    assert slacks[LIMIT_NAMES.index('speed')] == -math.inf
    # A finite twist with the limit disabled: unlimited slack.
    slacks, _ = limit_slacks(solve(m, p, np.eye(3), velocity=[5.0, 0.0, 0.0]))
    assert slacks[LIMIT_NAMES.index('speed')] == math.inf
    assert slacks[LIMIT_NAMES.index('acceleration')] == math.inf


def test_limit_names_are_the_kinematics_limits():
    assert LIMIT_NAMES == LIMITS


def test_function_and_command_line_share_the_default_search_bound():
    import inspect
    from shield_ik_core.cli import build_parser
    for function in (workspace_envelope, steering_margin):
        default = inspect.signature(function).parameters['max_angle_rad'].default
        assert default == math.radians(DEFAULT_MAX_ANGLE_DEG)
    args = build_parser().parse_args(['workspace', '--advance', '1.0'])
    assert args.max_angle == DEFAULT_MAX_ANGLE_DEG


def test_workspace_docstring_examples_run():
    import doctest
    result = doctest.testmod(shield_ik_core.workspace, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
