"""The tick path's core functions never raise on finite input of any magnitude (issue 11).

``extrapolate`` and ``solve`` are what the node calls on every tick. A finite but absurd target
(an angular velocity of 1e160 rad/s, an acceleration of 1e308) must come back as a result that
says so, an inf or NaN field or an infeasible solution with an input violation, never as an
exception (which would stop the node) or a floating-point warning.
"""

import math
import warnings

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from shield_ik_core import (default_machine, extrapolate, matrix_from_quaternion, solve,
                            Target)
from shield_ik_core.kinematics import INPUT_LIMIT, MAX_INPUT_MAGNITUDE

MACHINE = default_machine()
START = MACHINE.retracted_position() + [0.5, 0.0, 0.0]
FIELDS = ('position', 'velocity', 'angular_velocity', 'acceleration', 'angular_acceleration')

# Magnitudes across the whole double range, with the values that broke the node (1e160
# squares to inf; 1e308 doubles to inf) and small ones near a real motion.
magnitude = st.one_of(
    st.floats(min_value=-1e308, max_value=1e308, allow_nan=False, allow_infinity=False),
    st.builds(lambda sign, exponent: sign * 10.0 ** exponent, st.sampled_from([-1.0, 1.0]),
              st.floats(min_value=-300.0, max_value=308.0)),
    st.sampled_from([0.0, 1e-3, -0.05, 1e50, 1.1e50, 1e154, 1e160, -1e160, 1e308, -1e308]))
vector = st.lists(magnitude, min_size=3, max_size=3).map(lambda x: np.array(x, float))
# A few coordinates stay near a real pose so that feasible targets occur too.
near_start = st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3).map(
    lambda x: START + np.array(x))
quaternion = st.one_of(
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
        lambda q: np.linalg.norm(q) > 0.1).map(lambda q: np.array(q) / np.linalg.norm(q)),
    st.lists(st.floats(-0.005, 0.005), min_size=3, max_size=3).map(
        lambda v: np.array(v + [1.0]) / np.linalg.norm(v + [1.0])))
small = st.lists(st.floats(-1e-3, 1e-3), min_size=3, max_size=3).map(np.array)


@st.composite
def targets(draw):
    """A Target whose every vector is either near a real motion or of any finite magnitude."""
    position = draw(st.one_of(near_start, vector))
    twist = [draw(st.one_of(small, vector)) for _ in range(4)]
    return Target(position, matrix_from_quaternion(draw(quaternion)), *twist)


def _largest(x):
    """max |x_i| (NaN if any x_i is NaN)."""
    return float(np.max(np.abs(x)))


def _check_solution(sol, target):
    """Feasible only for finite, in-range inputs; otherwise an input violation says why."""
    bad = [name for name in FIELDS if not _largest(getattr(target, name)) <= MAX_INPUT_MAGNITUDE]
    if not np.isfinite(target.rotation).all():
        bad.insert(0, 'orientation')
    violations = sol.violations
    for v in violations:
        assert str(v)                     # the node puts these texts in its diagnostics
    inputs = [v.quantity for v in violations if v.limit == INPUT_LIMIT]
    assert sorted(inputs) == sorted(bad)
    if bad:
        assert sol.feasible is False
        assert violations[0].limit == INPUT_LIMIT
    if sol.feasible:
        for name in ('strokes', 'velocities', 'accelerations'):
            assert np.isfinite(getattr(sol, name)).all()
    sol.ring_sway_deg, sol.shield_sway_deg, sol.group_mean_strokes, sol.to_dict()


@settings(max_examples=400, deadline=None)
@given(target=targets(), dt=st.one_of(st.floats(0.0, 60.0), st.sampled_from([0.0, 0.01, 60.0])))
def test_extrapolate_then_solve_never_raise_or_warn_at_any_magnitude(target, dt):
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        x = extrapolate(target, dt)
        for name in FIELDS:
            assert getattr(x, name).shape == (3,)
        assert x.rotation.shape == (3, 3)
        if np.isfinite(x.rotation).all():
            # A finite rotation is a rotation, whatever the size of its increment.
            np.testing.assert_allclose(x.rotation @ x.rotation.T, np.eye(3), atol=1e-12)
        else:
            assert np.isnan(x.rotation).all()
        _check_solution(solve(MACHINE, x), x)


@settings(max_examples=300, deadline=None)
@given(target=targets())
def test_solve_never_raises_or_warns_at_any_magnitude_single_and_batch(target):
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        _check_solution(solve(MACHINE, target), target)
        # The same target next to a feasible one in a batch: the same verdict, per sample.
        rest = Target(START, np.eye(3), *(np.zeros(3) for _ in range(4)))
        pair = Target(*(np.stack([getattr(target, f), getattr(rest, f)])
                        for f in ('position', 'rotation') + FIELDS[1:]))
        batch = solve(MACHINE, pair)
        assert bool(batch.feasible[1])
        assert bool(batch.feasible[0]) == solve(MACHINE, target).feasible
        assert all(v.sample == 0 for v in batch.violations)


@pytest.mark.parametrize('field, value', [('angular_velocity', 1e160),
                                          ('angular_acceleration', 1e308),
                                          ('acceleration', 1e308), ('velocity', -1e308)])
def test_the_fuzzed_messages_that_stopped_the_node_give_a_flagged_result(field, value):
    # Issue 11: target_twist.angular.z = 1e160 and target_accel.angular.x = 1e308.
    parts = {name: np.zeros(3) for name in FIELDS}
    parts['position'] = START
    parts[field] = np.array([0.0, 0.0, value])
    target = Target(rotation=np.eye(3), **parts)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        x = extrapolate(target, 0.5)
        sol = solve(MACHINE, x)
    assert sol.feasible is False
    first = sol.violations[0]
    assert first.limit == INPUT_LIMIT and first.cylinder is None
    assert first.quantity in ('orientation', field, 'velocity', 'angular_velocity', 'position')
    assert ('non-finite' in str(first)) or ('out of range' in str(first))
    assert math.isnan(first.value) or not math.isfinite(first.value) \
        or abs(first.value) > MAX_INPUT_MAGNITUDE


def test_an_in_range_target_is_solved_exactly_as_before():
    # The input check changes nothing below MAX_INPUT_MAGNITUDE: a feasible target stays so.
    target = Target(START, np.eye(3), np.array([0.02, 0, 0]), np.array([0, 1e-4, 0]),
                    np.zeros(3), np.zeros(3))
    sol = solve(MACHINE, extrapolate(target, 0.1))
    assert sol.feasible is True and sol.violations == []
