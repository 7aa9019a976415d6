"""The paper's Eq. 32/34 stroke accelerations against the exact form of docs/conventions.md.

Eq. 34 lets u_i rotate with the shield (du_i/dt = omega x u_i). That is right when the cylinders
do not swing and wrong by the swing term when they do; both halves are asserted.
"""

import numpy as np

from core_reference import central_second, motion, SmoothPath
from shield_ik_core import default_machine, paper_stroke_accelerations, solve, strokes


def test_paper_form_equals_exact_form_for_pure_advance_with_acceleration():
    m = default_machine()
    p = m.retracted_position() + [0.8, 0.0, 0.0]
    v, a = [0.05, 0.0, 0.0], [0.012, 0.0, 0.0]
    exact = solve(m, p, [0, 0, 0, 1], velocity=v, acceleration=a).accelerations
    paper = paper_stroke_accelerations(m, p, [0, 0, 0, 1], velocity=v, acceleration=a)
    np.testing.assert_allclose(exact, 0.012, rtol=0, atol=1e-15)   # parallel cylinders: l'' = a_x
    np.testing.assert_allclose(paper, exact, rtol=0, atol=1e-15)


def test_paper_form_equals_exact_form_along_a_batch_of_advancing_poses():
    m = default_machine()
    n = 6
    p = m.retracted_position() + np.outer(np.linspace(0.1, 2.0, n), [1.0, 0.0, 0.0])
    rot = np.broadcast_to(np.eye(3), (n, 3, 3))
    v = np.outer(np.linspace(0.0, 0.09, n), [1.0, 0, 0])
    a = np.outer(np.linspace(-0.01, 0.01, n), [1.0, 0, 0])
    exact = solve(m, p, rot, velocity=v, acceleration=a).accelerations
    paper = paper_stroke_accelerations(m, p, rot, velocity=v, acceleration=a)
    assert exact.shape == paper.shape == (n, m.cylinder_count)
    np.testing.assert_allclose(paper, exact, rtol=0, atol=1e-15)


def test_lateral_velocity_gives_swing_acceleration_that_paper_form_drops():
    # d_i = (x, y0, 0) for every cylinder of the uniform layout at zero attitude, so
    # q = |d|, u_y = y0 / q and, for v = (0, v_y, 0), l'' = v_y^2 (1 - u_y^2) / q exactly.
    m = default_machine()
    x, y0, vy = m.retracted_position()[0] + 0.7, 0.04, 0.08
    q = np.hypot(x, y0)
    expected = vy ** 2 * (1 - (y0 / q) ** 2) / q
    exact = solve(m, [x, y0, 0.0], np.eye(3), velocity=[0.0, vy, 0.0]).accelerations
    paper = paper_stroke_accelerations(m, [x, y0, 0.0], np.eye(3), velocity=[0.0, vy, 0.0])
    np.testing.assert_allclose(exact, expected, rtol=1e-12)
    np.testing.assert_allclose(paper, 0.0, rtol=0, atol=1e-18)
    np.testing.assert_allclose(exact - paper, expected, rtol=1e-12)
    assert expected > 1e-3


def test_exact_minus_paper_is_the_cylinder_swing_term_under_rotation():
    # Written out with np.cross per cylinder: l'' = u'.b + u.b' with b = v + w x r and
    # u' = (b - (u.b) u) / q, while Eq. 34 uses u' = w x u. Their difference is
    # (|b|^2 - l'^2) / q + u.(w x (w x r)) - (w x u).v.
    m = default_machine()
    rng = np.random.default_rng(4)
    path = SmoothPath(rng, m.retracted_position() + [1.0, 0, 0], 0.05, 0.02, 0.05)
    p, rot, v, w, a, alpha = path.twist_accel(0.6)
    expected = []
    for ring, shield in zip(m.ring_points, m.shield_points):
        r = rot @ shield
        d = p + r - ring
        q = np.linalg.norm(d)
        u = d / q
        b = v + np.cross(w, r)
        ldot = u @ b
        expected.append((b @ b - ldot ** 2) / q + u @ np.cross(w, np.cross(w, r))
                        - np.cross(w, u) @ v)
    exact = solve(m, p, rot, **motion(v, w, a, alpha)).accelerations
    paper = paper_stroke_accelerations(m, p, rot, **motion(v, w, a, alpha))
    np.testing.assert_allclose(exact - paper, expected, rtol=0, atol=1e-14)
    assert np.max(np.abs(expected)) > 1e-4   # the difference is real, not rounding


def test_exact_form_is_the_one_that_matches_the_stroke_equation():
    m = default_machine()
    x0 = m.retracted_position()[0] + 0.7
    y0, vy = 0.04, 0.08

    def stroke(t):
        return strokes(m, [x0, y0 + vy * t, 0.0], np.eye(3))

    fd = central_second(stroke, 0.0, 1e-2)
    exact = solve(m, [x0, y0, 0.0], np.eye(3), velocity=[0.0, vy, 0.0]).accelerations
    paper = paper_stroke_accelerations(m, [x0, y0, 0.0], np.eye(3), velocity=[0.0, vy, 0.0])
    np.testing.assert_allclose(exact, fd, rtol=0, atol=1e-9)
    assert np.min(np.abs(paper - fd)) > 1e-3
