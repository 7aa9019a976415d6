"""The node's per-tick calls on (3, n) setpoint blocks equal the general calls bit for bit.

``solve_ahead(machine, target, dt)`` is ``solve(machine, extrapolate(target, dt))``;
``IKSolution.setpoint`` stacks strokes, velocities and accelerations;
``SetpointGenerator.step_setpoint(dt, block)`` is ``step(dt, *block)``. Equal means the same
floats, not close ones: the node's tick uses the block forms, the tests and tools the others.
"""

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from shield_ik_core import (default_machine, extrapolate, paper_trajectory, solve, solve_ahead,
                            Target)
from shield_ik_core.stream import SetpointGenerator, StreamMode

MACHINE = default_machine()
N = MACHINE.cylinder_count
TRAJECTORY = paper_trajectory(np.arange(0.0, 50.0, 0.5), machine=MACHINE)


def assert_same_solution(a, b):
    """Every result of two solutions identical (NaN equal to NaN)."""
    for name in ('strokes', 'velocities', 'accelerations', 'setpoint', 'lengths',
                 'unit_vectors', 'jacobian', 'ring_sway_deg', 'shield_sway_deg', 'tail_gaps'):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.steering_condition, b.steering_condition)
    np.testing.assert_array_equal(a.feasible, b.feasible)
    assert [str(v) for v in a.violations] == [str(v) for v in b.violations]


def perturbed(k, dv, dw, da, db):
    t = TRAJECTORY.target(k)
    return Target(position=t.position, rotation=t.rotation,
                  velocity=t.velocity + dv, angular_velocity=t.angular_velocity + dw,
                  acceleration=t.acceleration + da, angular_acceleration=t.angular_acceleration + db)


SMALL = st.tuples(*[st.floats(-0.05, 0.05)] * 3).map(np.array)


@settings(max_examples=60, deadline=None)
@given(k=st.integers(0, len(TRAJECTORY.times) - 1), dv=SMALL, dw=SMALL, da=SMALL, db=SMALL,
       dt=st.floats(0.0, 0.5))
def test_solve_ahead_is_solve_of_extrapolate(k, dv, dw, da, db, dt):
    target = perturbed(k, dv, dw, da, db)
    ahead = solve_ahead(MACHINE, target, dt)
    assert_same_solution(ahead, solve(MACHINE, extrapolate(target, dt)))
    # The block is the three rows, not a copy that could drift from them.
    np.testing.assert_array_equal(ahead.setpoint,
                                  np.stack((ahead.strokes, ahead.velocities, ahead.accelerations)))


@pytest.mark.parametrize('case', ['far', 'nan_velocity', 'inf_position', 'huge_accel',
                                  'integer_position', 'nan_rotation'])
def test_solve_ahead_is_solve_of_extrapolate_off_the_fast_path(case):
    t = TRAJECTORY.target(40)
    fields = dict(position=t.position, rotation=t.rotation, velocity=t.velocity,
                  angular_velocity=t.angular_velocity, acceleration=t.acceleration,
                  angular_acceleration=t.angular_acceleration)
    if case == 'far':                       # unreachable: infeasible with stroke violations
        fields['position'] = t.position + [5.0, 0.0, 0.0]
    elif case == 'nan_velocity':
        fields['velocity'] = np.array([np.nan, 0.0, 0.0])
    elif case == 'inf_position':
        fields['position'] = np.array([np.inf, 0.0, 0.0])
    elif case == 'huge_accel':
        fields['angular_acceleration'] = np.array([0.0, 1e200, 0.0])
    elif case == 'integer_position':        # not float (3,): the general path
        fields['position'] = np.array([4, 0, 0])
    elif case == 'nan_rotation':
        fields['rotation'] = np.full((3, 3), np.nan)
    target = Target(**fields)
    with np.errstate(all='raise'):          # neither path may warn
        ahead = solve_ahead(MACHINE, target, 0.02)
        general = solve(MACHINE, extrapolate(target, 0.02))
    assert_same_solution(ahead, general)
    if case != 'integer_position':
        assert not ahead.feasible


def test_solve_ahead_of_a_batch_is_the_batch_solve():
    target = TRAJECTORY.target(slice(10, 14))
    assert target.position.shape == (4, 3)
    ahead = solve_ahead(MACHINE, target, 0.1)
    assert_same_solution(ahead, solve(MACHINE, extrapolate(target, 0.1)))
    assert ahead.setpoint.shape == (4, 3, N)


def generators():
    b = MACHINE.limit_bounds
    return [SetpointGenerator(b.max_speed, b.max_accel, MACHINE.stroke_min, MACHINE.stroke_max)
            for _ in range(2)]


def assert_same_sample(a, b):
    for name in ('strokes', 'velocities', 'accelerations', 'setpoint'):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.mode, a.remaining_s, a.target_scale) == (b.mode, b.remaining_s, b.target_scale)


def test_step_setpoint_is_step_of_the_rows_through_jumps_and_a_limit_change():
    dt = 0.01
    blocks = paper_trajectory(np.arange(10.0, 30.0, dt), machine=MACHINE).solve(MACHINE).setpoint
    by_rows, by_block = generators()
    for gen in (by_rows, by_block):
        gen.reset(blocks[0, 0] - 0.02)      # 20 mm behind, at rest: a transition first
    modes = set()
    for k, block in enumerate(blocks[1:], start=1):
        if k == 800:                        # tracking since 622; a guidance jump: 5 mm on every stroke
            blocks[k:, 0] += 0.005
        if k == 1300:                        # lowered limits: braked onto inside the generator
            for gen in (by_rows, by_block):
                gen.set_limits(0.5 * MACHINE.limit_bounds.max_speed,
                               0.5 * MACHINE.limit_bounds.max_accel)
        kept = block.copy()
        a = by_rows.step(dt, *block)
        b = by_block.step_setpoint(dt, block)
        np.testing.assert_array_equal(block, kept)          # read, never modified
        assert_same_sample(a, b)
        modes.add((k // 100, b.mode))
    # Each part of the run was covered: the catch-up, tracking, the jump's transition and
    # tracking again, on the old limits and on the new ones.
    for part, mode in [(0, StreamMode.TRANSITION), (7, StreamMode.TRACKING),
                       (8, StreamMode.TRANSITION), (12, StreamMode.TRACKING),
                       (19, StreamMode.TRACKING)]:
        assert (part, mode) in modes


def test_step_setpoint_refuses_a_wrong_shape_and_a_step_before_reset():
    gen, _ = generators()
    with pytest.raises(RuntimeError, match='reset'):
        gen.step_setpoint(0.01, np.zeros((3, N)))
    gen.reset(np.full(N, 1.0))
    with pytest.raises(ValueError, match=rf'setpoint: expected shape \(3, {N}\), got \(3, 4\)'):
        gen.step_setpoint(0.01, np.zeros((3, 4)))
    with pytest.raises(ValueError, match='dt = 0.0'):
        gen.step_setpoint(0.0, np.zeros((3, N)))
