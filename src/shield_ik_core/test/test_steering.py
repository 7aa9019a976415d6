"""Steering: the 1-D planner's limits and optimality, the budget split, the curve, the pushes.

The DTA here is tests/steering_reference.py (lines, clothoids and arcs by quadrature, written
apart from shield_ik_core.alignment); derivatives are checked against central differences of
the poses themselves, optimality against the LP of shield_ik_core.steering.optimum.
"""

import math

from hypothesis import assume, given, settings, strategies as st
import numpy as np
import pytest

from shield_ik_core import default_machine
from shield_ik_core.kinematics import LIMITS
from shield_ik_core.machine import ConfigError
from shield_ik_core.motion import rotation_log
from shield_ik_core.rotations import matrix_from_euler_zyx
from shield_ik_core.steering import (grid_optimum, plan_correction, plan_offset, plan_planes,
                                     plan_pushes, STEERING_PARAMETERS, SteeringError,
                                     SteeringSettings)
from shield_ik_core.steering.offset import MIN_RADIUS, TREND_CHANGE

from steering_reference import demo_reference, ReferenceAlignment

W = 1.5


def _limits(k=1 / 250, dg=0.005, w=W, tol=0.01):
    return dict(max_curvature=k, max_trend_change=dg, ring_width_m=w, tolerance_m=tol)


def _dense(plan, per_m=400):
    s = np.linspace(0.0, plan.length_m + 1.0, int((plan.length_m + 1.0) * per_m) + 2)
    return s, plan.evaluate(s)


def _integrated(plan, s):
    """e and g from integrating the piece curvatures again from the start (independent)."""
    e, g = np.empty_like(s), np.empty_like(s)
    e0, g0 = plan.offsets[0], plan.trends[0]
    lengths = np.diff(plan.knots)
    ends_e, ends_g = [e0], [g0]
    for length, u in zip(lengths, plan.curvatures):
        ends_e.append(ends_e[-1] + ends_g[-1] * length + 0.5 * u * length ** 2)
        ends_g.append(ends_g[-1] + u * length)
    for i, x in enumerate(s):
        k = min(np.searchsorted(plan.knots, x, side='right') - 1, len(lengths) - 1)
        if x >= plan.length_m:
            e[i], g[i] = ends_e[-1], ends_g[-1]
            continue
        d = x - plan.knots[k]
        e[i] = ends_e[k] + ends_g[k] * d + 0.5 * plan.curvatures[k] * d * d
        g[i] = ends_g[k] + plan.curvatures[k] * d
    return e, g


def _window_spread(s, g, w):
    """Largest max(g) - min(g) over any window [s, s + w] of a dense sampling."""
    step = s[1] - s[0]
    m = int(math.floor(w / step))           # windows no longer than w
    worst = 0.0
    for i in range(0, len(s) - 1):
        seg = g[i:i + m + 1]
        worst = max(worst, float(seg.max() - seg.min()))
    return worst


starts = st.tuples(st.floats(-0.6, 0.6), st.floats(-0.02, 0.02))
limits = st.tuples(st.floats(1 / 1500, 1 / 100), st.floats(0.001, 0.012), st.floats(0.9, 2.0),
                   st.floats(0.003, 0.05))


# --- the 1-D planner -------------------------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(starts, limits)
def test_planner_keeps_every_limit_and_ends_on_the_dta(start, lim):
    e0, g0 = start
    k, dg, w, tol = lim
    try:
        plan = plan_offset(e0, g0, **_limits(k, dg, w, tol))
    except SteeringError as exc:
        assert exc.limit in (MIN_RADIUS, TREND_CHANGE)
        return
    s, (e, g, u) = _dense(plan)
    assert e[0] == pytest.approx(e0, abs=1e-15) and g[0] == pytest.approx(g0, abs=1e-15)
    assert np.all(e[s >= plan.length_m] == 0.0) and np.all(g[s >= plan.length_m] == 0.0)
    # The pieces integrate to what evaluate() says and end on (0, 0).
    e_int, g_int = _integrated(plan, s)
    assert np.max(np.abs(e_int - e)) < 1e-9 and np.max(np.abs(g_int - g)) < 1e-11
    assert abs(e_int[-1]) < 1e-9 and abs(g_int[-1]) < 1e-11
    # Curvature, from differences of the trend (independent of the stored curvatures).
    slope = np.diff(g) / np.diff(s)
    assert np.max(np.abs(slope)) <= k * (1 + 1e-6) + 1e-12
    assert np.all(np.abs(plan.curvatures) <= k * (1 + 1e-9))
    # Trend change over any ring width.
    assert _window_spread(s, g, w) <= dg * (1 + 1e-6) + 1e-12
    # No overshoot beyond the tolerance; in tolerance from tolerance_reached_m on.
    side = np.sign(e0) if e0 != 0 else -np.sign(g0)
    assert np.min(side * e) >= -tol - 1e-12
    assert plan.overshoot_m <= tol
    after = s >= plan.tolerance_reached_m + 1e-9
    assert np.all(np.abs(e[after]) <= tol + 1e-12)
    if abs(e0) > tol:
        before = s < plan.tolerance_reached_m - 1e-6
        assert np.any(np.abs(e[before]) > tol)


#: The LP's grid: 12 cells per ring width, and limits whose burst length dg / k is a whole
#: number of cells (else the grid cannot hold the optimum's pieces and is longer by more).
CELLS = 12
aligned = st.tuples(st.integers(1, CELLS), st.floats(0.001, 0.012), st.floats(0.9, 2.0),
                    st.floats(0.003, 0.05))


@settings(max_examples=20, deadline=None)
@given(st.tuples(st.floats(-0.3, 0.3), st.floats(-0.012, 0.012)), aligned)
def test_planner_uses_no_more_rings_than_the_lp_optimum(start, lim):
    e0, g0 = start
    cells, dg, w, tol = lim
    k = dg / (cells * w / CELLS)
    assume(1 / 1500 <= k <= 1 / 50)
    assume(abs(e0) > 1e-4 or abs(g0) > 1e-5)
    try:
        plan = plan_offset(e0, g0, **_limits(k, dg, w, tol))
    except SteeringError:
        return
    assume(plan.length_m < 25.0 * w)               # LP size
    best = grid_optimum(e0, g0, **_limits(k, dg, w, tol), cells_per_ring=CELLS)
    assert best is not None
    # The planner is the continuous optimum; the grid's can only be longer (its switch points
    # sit on the grid), by less than a cell or two.
    assert plan.length_m <= best.length_m * (1 + 1e-9) + 1e-9
    assert plan.rings <= int(math.ceil(best.length_m / w - 1e-9))
    assert best.length_m - plan.length_m <= 2 * best.cell_m + 1e-9


def test_planner_without_trend_limit_is_the_bang_bang_of_a_double_integrator():
    # Curvature bound a: from rest at e0 the fastest return is 2 sqrt(e0 / a).
    plan = plan_offset(0.1, 0.0, **_limits(k=1 / 1000))
    assert plan.limit == MIN_RADIUS
    assert plan.length_m == pytest.approx(2 * math.sqrt(0.1 * 1000), rel=1e-12)
    assert list(plan.curvatures) == [-1 / 1000, 1 / 1000]


def test_planner_with_binding_trend_limit_front_loads_each_ring():
    plan = plan_offset(0.1, 0.0, **_limits(k=1 / 100, dg=0.005))
    assert plan.limit == TREND_CHANGE
    # Full curvature for dg / k = 0.5 m at the start of each ring width, then coasting.
    assert plan.curvatures[0] == pytest.approx(-0.01)
    assert plan.knots[1] == pytest.approx(0.5)
    assert plan.curvatures[1] == pytest.approx(0.0, abs=1e-12)
    uniform = 2 * math.sqrt(0.1 / (0.005 / W))
    assert plan.length_m < uniform


def test_a_start_heading_across_too_steeply_is_refused_naming_the_limit():
    with pytest.raises(SteeringError) as exc:
        plan_offset(0.002, -0.02, **_limits(k=1 / 1000))
    assert exc.value.limit == MIN_RADIUS
    assert 'steering.tolerance_m' in str(exc.value) and 'past' in str(exc.value)
    with pytest.raises(SteeringError) as exc:
        plan_offset(0.002, -0.02, **_limits(k=1 / 100))
    assert exc.value.limit == TREND_CHANGE
    # Allowed on request, with the least overshoot the limits give.
    plan = plan_offset(0.002, -0.02, **_limits(k=1 / 1000), allow_overshoot=True)
    assert plan.overshoot_m == pytest.approx(0.02 ** 2 * 1000 / 2 - 0.002, rel=1e-9)


def test_planner_refuses_non_finite_input():
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match='offset_m'):
            plan_offset(bad, 0.0, **_limits())
    with pytest.raises(ValueError, match='max_curvature'):
        plan_offset(0.1, 0.0, **_limits(k=0.0))


# --- the two planes --------------------------------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(starts, starts, st.floats(0.0, 1 / 300), st.floats(0.0, 1 / 2000))
def test_budget_split_keeps_the_3d_radius_and_finishes_both_planes_together(h, v, c_h, c_v):
    s = SteeringSettings()
    try:
        plans = plan_planes(h, v, s, (c_h, c_v))
    except SteeringError as exc:
        assert exc.limit in (MIN_RADIUS, TREND_CHANGE)
        return
    k_h, k_v = plans.budget
    assert math.hypot(c_h + k_h, c_v + k_v) <= s.max_curvature * (1 + 1e-12)
    for plan, k in ((plans.horizontal, k_h), (plans.vertical, k_v)):
        if len(plan.curvatures):
            assert np.max(np.abs(plan.curvatures)) <= k * (1 + 1e-9)
    if h != (0.0, 0.0) and v != (0.0, 0.0):
        assert math.hypot(c_h + k_h, c_v + k_v) == pytest.approx(s.max_curvature, rel=1e-9)


def test_a_plane_on_the_dta_leaves_the_whole_budget_to_the_other():
    s = SteeringSettings()
    plans = plan_planes((0.1, 0.0), (0.0, 0.0), s, (0.0, 0.0))
    assert plans.budget[0] == pytest.approx(s.max_curvature)
    assert plans.vertical.length_m == 0.0
    alone = plan_offset(0.1, 0.0, max_curvature=s.max_curvature,
                        max_trend_change=s.max_trend_change, ring_width_m=s.ring_width_m,
                        tolerance_m=s.tolerance_m)
    assert plans.horizontal.length_m == pytest.approx(alone.length_m)


def test_a_dta_as_tight_as_the_radius_limit_leaves_no_budget():
    s = SteeringSettings(min_radius_m=300.0)
    with pytest.raises(SteeringError, match='leaving no curvature') as exc:
        plan_planes((0.1, 0.0), (0.0, 0.0), s, (1 / 290, 0.0))
    assert exc.value.limit == MIN_RADIUS


# --- settings --------------------------------------------------------------------------------

def test_settings_from_parameters_defaults_and_refusals():
    s = SteeringSettings.from_parameters({})
    assert s.min_radius_m == STEERING_PARAMETERS['steering.min_radius_m'].default
    assert s.advance_speed_m_s == pytest.approx(50e-3 / 60)
    s = SteeringSettings.from_parameters({'steering.min_radius_m': 180, 'ring.width_m': 1.2})
    assert (s.min_radius_m, s.ring_width_m) == (180.0, 1.2)
    with pytest.raises(ConfigError, match='steering.min_radius_m'):
        SteeringSettings.from_parameters({'steering.min_radius_m': -5.0})
    with pytest.raises(ConfigError, match='steering.tolerence_m'):
        SteeringSettings.from_parameters({'steering.tolerence_m': 0.01})
    with pytest.raises(ConfigError, match='ring.width_m'):
        SteeringSettings(ring_width_m=0.0)


# --- the curve in the tunnel frame -----------------------------------------------------------

def _pose(alignment, c, h=0.08, v=-0.05, attitude=(0.01, 0.002, 0.003)):
    return alignment.point_at(c, h, v), alignment.frame(c) @ matrix_from_euler_zyx(*attitude)


def _demo_drive():
    alignment = pytest.importorskip('shield_ik_core.alignment')
    return alignment.load_alignment(alignment.demo_alignment_path())


#: The DTAs the curve is checked on, with chainages on a line, a clothoid and an arc (and on
#: the demo drive a circular crest in the profile): the reference of this folder (no elements:
#: its curvature rates by differences) and the demo drive (rates from its elements).
DTAS = {'reference': (demo_reference, (1010.0, 1075.0, 1130.0, 1150.0)),
        'demo_drive': (_demo_drive, (1100.0, 1270.0, 1400.0, 1850.0))}


@pytest.fixture(scope='module', params=list(DTAS))
def reference(request):
    return DTAS[request.param][0]()


@pytest.fixture(scope='module', params=[0, 1, 2, 3])
def curve(request, reference):
    name = 'reference' if isinstance(reference, ReferenceAlignment) else 'demo_drive'
    c = DTAS[name][1][request.param]
    return plan_correction(reference, *_pose(reference, c), SteeringSettings())


def test_curve_starts_at_the_measured_pose(curve, reference):
    c = curve.start_chainage
    position, rotation = _pose(reference, c)
    s = curve.samples
    assert np.max(np.abs(s.tunnel_positions[0] - position)) < 1e-9
    assert np.max(np.abs(s.rotation[0] - rotation)) < 1e-12
    assert curve.start.horizontal_m == pytest.approx(0.08, abs=1e-9)


def test_curve_points_deviate_from_the_dta_by_the_planned_offsets(curve, reference):
    s = curve.samples
    for i in range(0, len(s.chainage), 9):
        c, h, v = reference.deviation(s.tunnel_positions[i])
        assert c == pytest.approx(s.chainage[i], abs=1e-8)
        assert h == pytest.approx(s.horizontal_m[i], abs=1e-8)
        assert v == pytest.approx(s.vertical_m[i], abs=1e-9)
    # Beyond the correction B is on the DTA, its axis on the DTA's tangent.
    done = s.chainage > curve.start_chainage + curve.length_m + 1e-6
    assert np.any(done)
    for i in np.flatnonzero(done)[::5]:
        assert np.max(np.abs(s.tunnel_positions[i] - reference.point_at(s.chainage[i]))) < 1e-8
        tangent = reference.frame(s.chainage[i])[:, 0]
        assert np.max(np.abs(s.rotation[i][:, 0] - tangent)) < 1e-9


def test_curve_radius_is_never_below_the_limit(curve):
    # Curvature from central differences of the sampled positions (not the jets).
    s = curve.samples
    p = s.position
    h = s.chainage[1] - s.chainage[0]
    d1 = (p[2:] - p[:-2]) / (2 * h)
    d2 = (p[2:] - 2 * p[1:-1] + p[:-2]) / h ** 2
    kappa = np.linalg.norm(np.cross(d1, d2), axis=1) / np.linalg.norm(d1, axis=1) ** 3
    assert np.max(kappa) <= curve.settings.max_curvature * (1 + 1e-3)
    assert np.max(s.curvature) <= curve.settings.max_curvature * (1 + 1e-9)


def _pieces_away(curve, c, margin):
    """True where c is more than margin from every knot of both plans."""
    ok = np.ones_like(c, dtype=bool)
    for plan in (curve.planes.horizontal, curve.planes.vertical):
        knots = curve.start_chainage + plan.knots
        ok &= np.min(np.abs(c[:, None] - knots[None, :]), axis=1) > margin
    return ok


def test_twist_and_accel_match_finite_differences_of_the_poses(curve):
    s = curve.samples
    c = s.chainage[1:-1][_pieces_away(curve, s.chainage[1:-1], 0.05)]
    c = c[::3]
    d = 1e-3
    mid, lo, hi = curve.sample(c), curve.sample(c - d), curve.sample(c + d)
    speed = curve.settings.advance_speed_m_s
    assert np.allclose(np.linalg.norm(mid.velocity, axis=1), speed, rtol=1e-12)
    dp = (hi.position - lo.position) / (2 * d)                 # dP/dc
    rate = speed / np.linalg.norm(dp, axis=1)                   # dc/dt from the poses
    assert np.allclose(mid.velocity, dp * rate[:, None], rtol=0, atol=speed * 1e-7)
    dv = (hi.velocity - lo.velocity) / (2 * d)
    scale = np.max(np.abs(mid.acceleration)) + 1e-30
    assert np.allclose(mid.acceleration, dv * rate[:, None], rtol=0, atol=scale * 1e-5)
    # omega: R(c + d) R(c - d)^T = Exp(2 d omega / rate).
    rel = hi.rotation @ np.swapaxes(lo.rotation, 1, 2)
    omega = rotation_log(rel) / (2 * d) * rate[:, None]
    w_scale = np.max(np.abs(mid.angular_velocity)) + 1e-30
    assert np.allclose(mid.angular_velocity, omega, rtol=0, atol=w_scale * 1e-6)
    dw = (hi.angular_velocity - lo.angular_velocity) / (2 * d)
    a_scale = np.max(np.abs(mid.angular_acceleration)) + 1e-30
    assert np.allclose(mid.angular_acceleration, dw * rate[:, None], rtol=0,
                       atol=a_scale * 1e-4)


def test_a_shield_on_the_dta_follows_it(reference):
    c = 1060.0
    curve = plan_correction(reference, reference.point_at(c), reference.frame(c),
                            SteeringSettings())
    # The start's deviation is zero to rounding (1e-10 m): a correction of millimetres.
    assert curve.rings <= 1 and curve.length_m < 0.05
    s = curve.samples
    for i in range(0, len(s.chainage), 20):
        assert np.max(np.abs(s.tunnel_positions[i] - reference.point_at(s.chainage[i]))) < 1e-8
        assert np.allclose(s.rotation[i], reference.frame(s.chainage[i]), atol=1e-9)


def test_start_refusals_name_their_parameter(reference):
    s = SteeringSettings()
    with pytest.raises(SteeringError) as exc:
        plan_correction(reference, *_pose(reference, 1050.0, h=1.2), s)
    assert exc.value.limit == 'steering.max_deviation_m' and '1200.0 mm' in str(exc.value)
    first = plan_correction(reference, *_pose(reference, 1050.0), s)
    with pytest.raises(SteeringError) as exc:
        plan_correction(reference, *_pose(reference, 1050.3, h=0.15), s, previous=first)
    assert exc.value.limit == 'steering.max_guidance_jump_m'
    # A fix close to the running plan replans.
    h_plan = float(first.offsets(1050.3)[0][0])
    plan_correction(reference, *_pose(reference, 1050.3, h=h_plan + 0.01), s, previous=first)


def test_a_dta_tighter_than_the_machine_is_refused():
    tight = ReferenceAlignment([(40.0, 1 / 240, 1 / 240)])
    with pytest.raises(SteeringError) as exc:
        plan_correction(tight, *_pose(tight, 1005.0), SteeringSettings())
    assert exc.value.limit == 'steering.min_radius_m'


# --- pushes, rings and the machine -----------------------------------------------------------

@pytest.fixture(scope='module')
def machine():
    return default_machine()


def test_following_rings_are_built_every_ring_width_against_the_last(curve, machine):
    pushes = plan_pushes(curve, machine)
    w = curve.settings.ring_width_m
    o, r = pushes.ring_origins, pushes.ring_rotations
    assert len(o) >= 19
    for k in range(len(o) - 1):
        assert np.allclose(o[k + 1], o[k] + r[k][:, 0] * w, atol=1e-9)
    rel = pushes.relative()
    x = rel['position'][:, 0]
    assert np.max(x) <= pushes.push_end_x_m + 1e-9
    for k, c in enumerate(pushes.build_chainages):
        at = np.flatnonzero(np.isclose(pushes.samples.chainage, c, atol=0, rtol=0))
        assert sorted(pushes.ring[at].tolist()) == [k, k + 1]
        end = at[pushes.ring[at] == k][0]
        assert x[end] == pytest.approx(pushes.push_end_x_m, abs=1e-9)
        new = at[pushes.ring[at] == k + 1][0]
        assert x[new] == pytest.approx(pushes.push_end_x_m - w, abs=0.01)
        # The shield starts the push nearly square on the new ring, close to its axis.
        assert rel['rotation'][new][0, 0] > math.cos(math.radians(0.5))
        assert np.hypot(*rel['position'][new][1:]) < 0.03
    # Each ring aims its successor's face centre at B's path (the sampled part of it).
    path = curve.samples.position
    for k in range(3, len(o)):
        d = o[k] - path[:-1]
        seg = path[1:] - path[:-1]
        t = np.clip(np.sum(d * seg, axis=1) / np.sum(seg * seg, axis=1), 0, 1)
        gap = np.min(np.linalg.norm(d - t[:, None] * seg, axis=1))
        assert gap < 5e-5, (k, gap)
    assert np.all(pushes.solution.feasible)


def test_targets_in_the_ring_frame_match_finite_differences(curve, machine):
    pushes = plan_pushes(curve, machine)
    targets = pushes.targets()
    assert len(targets) == len(pushes.samples.chainage)
    c = pushes.samples.chainage
    speed = curve.settings.advance_speed_m_s
    d = 1e-3
    picks = [i for i in range(0, len(c), 7) if _pieces_away(curve, c[i:i + 1], 2 * d)[0]]
    lo, hi = curve.sample(c[picks] - d), curve.sample(c[picks] + d)
    for j, i in enumerate(picks):
        k, target = targets[i]
        assert k == pushes.ring[i]
        o, r = pushes.ring_origins[k], pushes.ring_rotations[k]
        # The same poses by hand in ring k's frame, and their central differences.
        p_lo, p_hi = r.T @ (lo.position[j] - o), r.T @ (hi.position[j] - o)
        assert np.allclose(target.position, 0.5 * (p_lo + p_hi), atol=1e-8)   # + O(d^2)
        rate = speed / np.linalg.norm((p_hi - p_lo) / (2 * d))
        assert np.allclose(target.velocity, (p_hi - p_lo) / (2 * d) * rate,
                           atol=1e-7 * speed)
        rot_lo, rot_hi = r.T @ lo.rotation[j], r.T @ hi.rotation[j]
        omega = rotation_log(rot_hi @ rot_lo.T) / (2 * d) * rate
        assert np.allclose(target.angular_velocity, omega,
                           atol=1e-6 * np.max(np.abs(omega)) + 1e-15)
        assert np.allclose(target.acceleration,
                           r.T @ (hi.velocity[j] - lo.velocity[j]) / (2 * d) * rate,
                           atol=1e-5 * np.max(np.abs(target.acceleration)) + 1e-18)


def test_a_given_ring_pose_is_ring_zero_and_the_path_before_the_start_is_the_start_axis(
        curve, machine):
    # B 4.0 m ahead of the current ring's origin: the first build is 0.2 m into the plan, and
    # its successor aims at the start pose's axis extended back (B's path before the plan).
    s = curve.samples
    p0, r0 = s.tunnel_positions[0], s.rotation[0]
    origin = p0 - r0[:, 0] * 4.0
    pushes = plan_pushes(curve, machine, ring_pose=(origin, r0), push_end_x_m=4.2)
    assert np.allclose(pushes.ring_origins[0] + s.origin, origin, atol=1e-9)
    assert pushes.build_chainages[0] - s.chainage[0] == pytest.approx(0.2, abs=0.01)
    o2 = pushes.ring_origins[2] - s.position[0]
    axis = r0[:, 0]
    assert np.linalg.norm(o2 - (o2 @ axis) * axis) < 1e-9
    assert o2 @ axis < 0


class _TiltedRings:
    """A ring geometry whose transform tilts every ring by ``angle`` about -y (pitch up)."""

    def __init__(self, width, angle):
        self.width, self.angle = width, angle

    def transform(self):
        a = self.angle
        rot = np.array([[math.cos(a), 0.0, -math.sin(a)], [0.0, 1.0, 0.0],
                        [math.sin(a), 0.0, math.cos(a)]])
        return np.array([self.width, 0.0, 0.0]), rot


@pytest.fixture(scope='module')
def straight_curve():
    straight = ReferenceAlignment([(200.0, 0.0, 0.0)], second=0.0)
    return plan_correction(straight, *_pose(straight, 1020.0, h=0.02, v=0.01),
                           SteeringSettings())


def test_given_ring_transforms_compose_ring_after_ring(straight_curve, machine):
    curve = straight_curve
    rings = _TiltedRings(curve.settings.ring_width_m, 1e-5)
    pushes = plan_pushes(curve, machine, ring_transforms=rings)
    o_r, r_r = rings.transform()
    for k in range(len(pushes.ring_origins) - 1):
        assert np.allclose(pushes.ring_origins[k + 1],
                           pushes.ring_origins[k] + pushes.ring_rotations[k] @ o_r, atol=1e-9)
        assert np.allclose(pushes.ring_rotations[k + 1], pushes.ring_rotations[k] @ r_r,
                           atol=1e-12)


def test_rings_that_turn_away_make_the_plan_impossible_naming_the_limit(straight_curve,
                                                                      machine):
    curve = straight_curve
    # Rings that pitch 0.5 deg each while the shield follows the DTA: the shield is soon at
    # an attitude its joints cannot take relative to the ring.
    rings = _TiltedRings(curve.settings.ring_width_m, math.radians(0.5))
    with pytest.raises(SteeringError) as exc:
        plan_pushes(curve, machine, ring_transforms=rings)
    assert exc.value.limit in LIMITS
    assert exc.value.ring >= 1
    assert f'from ring {exc.value.ring} ' in str(exc.value)


def test_a_stroke_too_short_for_the_push_is_named(curve):
    short = default_machine()
    from shield_ik_core.machine import Machine
    short = Machine(short.ring_points, short.shield_points, short.closed_lengths,
                    stroke_min=0.0, stroke_max=1.2)
    with pytest.raises(SteeringError) as exc:
        plan_pushes(curve, short)
    assert exc.value.limit == 'stroke_max'
    assert exc.value.chainage is not None
