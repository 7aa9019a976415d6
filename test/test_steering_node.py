"""shield_steering closing the loop: guidance -> steering -> shield_ik_node -> fake_hydraulics.

shield_ik_node (require_feedback, time-compressed limits), fake_hydraulics and shield_steering
run as processes; this test is the guidance system. Ring 1 stands square to the demo drive's
DTA 50 m into it, 30 mm to the right of it; the shield starts 0.1 m of stroke out of it, so
30 mm right of the DTA. Each guidance fix is the shield's pose in the tunnel frame: forward
kinematics (shield_ik_core.forward) of fake_hydraulics' joint_states, composed with ring 1's
tunnel pose. The strokes observe the advance, pitch and yaw; the lateral and vertical offset and
roll come from the prior, the last target_pose the steering published (docs/steering_node.md).

Time-compressed: advance 0.05 m/s, min radius 15 m, trend change 100 mm/m per ring, so that the
whole correction (1.34 m, tolerance reached after 0.79 m) fits one push: about 27 s. Checked:
the offset comes back within steering.tolerance_m without swinging past it, the stream rules
hold on every consecutive pair of setpoints, and the 'steering' status names the plan.
"""

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from shield_ik_core import (default_machine, forward, machine_from_parameters,
                            quaternion_from_matrix,
                            strokes as stroke_equation)
from shield_ik_core.alignment import demo_alignment_path, load_alignment
from std_msgs.msg import Float64MultiArray

from node_harness import INSTALL, pose_msg, Process, stamp_ns, stream_faults

MACHINE = default_machine()
LIB = INSTALL / 'shield_ik_ros' / 'lib' / 'shield_ik_ros'
DTA = load_alignment(demo_alignment_path())
C0 = DTA.start + 50.0
RING_R = DTA.frame(C0)
HEADING = float(DTA.state(C0).heading)
RIGHT = np.array([np.sin(HEADING), -np.cos(HEADING), 0.0])
P_START = MACHINE.retracted_position() + [0.1, 0.0, 0.0]
RING_O = DTA.position(C0) + 0.03 * RIGHT - RING_R @ P_START
TOLERANCE_M = 0.01
LIMITS = {'limits.max_speed_m_s': 1.0, 'limits.max_accel_m_s2': 2.0}
NODE_PARAMS = {'require_feedback': True, 'rate_hz': 50.0, 'following_error_max_m': 0.2,
               'following_error_warn_m': 0.1, 'feedback_timeout_s': 3.0, **LIMITS}
STEERING_PARAMS = {
    'steering.first_ring_pose': [float(x) for x in (*RING_O, *quaternion_from_matrix(RING_R))],
    'steering.min_radius_m': 15.0, 'steering.max_trend_change_mm_per_m': 100.0,
    'steering.advance_speed_m_s': 0.05, 'steering.tolerance_m': TOLERANCE_M,
    'steering.guidance_timeout_s': 1.0, 'rate_hz': 20.0, 'diagnostics_period_s': 0.5}
#: Test time bound for the correction (s): it takes about 27 s at 0.05 m/s.
RUN_S = 50.0


def test_steering_brings_the_shield_back_onto_the_dta(launch, tmp_path):
    proc, probe = launch(NODE_PARAMS)
    ns = probe.namespace
    held = stroke_equation(MACHINE, P_START, (0.0, 0.0, 0.0, 1.0))
    hydraulics = Process(LIB / 'fake_hydraulics', tmp_path / f'{ns}_hydraulics.log',
                         namespace=ns, params={'max_speed_m_s': 1.5,
                                               'initial_strokes_m': held.tolist()},
                         params_file=None)
    steering = Process(LIB / 'shield_steering', tmp_path / f'{ns}_steering.log', namespace=ns,
                       params=STEERING_PARAMS, params_file=None)
    node = probe.node
    latest = {}
    deviations, statuses = [], []
    node.create_subscription(JointState, 'joint_states',
                             lambda m: latest.update(strokes=np.array(m.position),
                                                     stamp=stamp_ns(m)), 10)
    node.create_subscription(PoseStamped, 'target_pose',
                             lambda m: latest.__setitem__('target', m), 10)
    node.create_subscription(Float64MultiArray, 'steering/deviations',
                             lambda m: deviations.append(
                                 dict(zip([d.label for d in m.layout.dim], m.data))), 10)
    node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: statuses.extend(s for s in m.status
                                  if s.name == f'/{ns}/shield_steering: steering'), 10)
    guidance_pub = node.create_publisher(PoseStamped, 'guidance_pose', 10)
    frames = set()
    fixes = []                 # (ns, B's horizontal and vertical offset) of every fix sent

    def guidance():
        if 'strokes' not in latest:
            return
        prior_p, prior_q = P_START, (0.0, 0.0, 0.0, 1.0)
        if 'target' in latest:
            t = latest['target']
            frames.add(t.header.frame_id)
            prior_p = [t.pose.position.x, t.pose.position.y, t.pose.position.z]
            o = t.pose.orientation
            prior_q = (o.x, o.y, o.z, o.w)
        est = forward(MACHINE, latest['strokes'], prior_position=prior_p,
                      prior_orientation=prior_q)
        p = RING_O + RING_R @ est.position
        q = quaternion_from_matrix(RING_R @ est.rotation)
        # Stamped with the measurement's time (the strokes'), as a guidance system stamps its
        # fix: the steering advances the plan from then.
        guidance_pub.publish(pose_msg(p, q, latest['stamp'], 'tunnel'))
        fixes.append((probe.now_ns(), *DTA.deviation(p)[1:]))

    def back_on_line():
        # Both reference points on line: B within the tolerance and the shield straight.
        return len(deviations) > 20 and all(
            abs(d[k]) < TOLERANCE_M for d in deviations[-10:] for k in ('front_h', 'rear_h'))
    try:
        reached = probe.spin_until(back_on_line, timeout=RUN_S, every=guidance, period_s=0.1)
        log = steering.output()
        assert reached, (deviations[-1:], log[-2000:], proc.output()[-2000:])
        assert frames == {'ring_1'}, frames
        b = np.array(fixes)
        h = b[:, 1]
        # B started 30 mm right; never farther off, never past the DTA by more than the
        # tolerance, and on line (within it, the shield straight again) at the end.
        assert abs(h[0] - 0.03) < 1e-6, h[0]
        assert np.all(h <= 0.03 + 1e-4), h.max()
        assert np.all(h >= -TOLERANCE_M), h.min()
        assert np.all(np.abs(h[-10:]) < TOLERANCE_M) and np.all(np.abs(b[:, 2]) < 1e-3)
        # ... decreasing all the way, up to the fixes' noise: the unobserved lateral offset is
        # the last target's, which leads the machine by a varying share of a period (up to
        # 0.3 mm seen).
        rise = h - np.minimum.accumulate(h)
        assert rise.max() < 5e-4, rise.max()
        took = (b[-1, 0] - b[0, 0]) * 1e-9
        # The plan's figures: 0.79 m to the tolerance at 0.05 m/s is 16 s (and the machine's
        # lag); well short of it would mean the limits were not applied.
        assert 12.0 < took < RUN_S, took
        moved = np.flatnonzero(np.abs(h - 0.03) > 1e-4)[0]
        within = np.flatnonzero(np.abs(h) >= TOLERANCE_M)[-1] + 1
        print(f'B moving after {(b[moved, 0] - b[0, 0]) * 1e-9:.1f} s, B within the tolerance '
              f'after {(b[within, 0] - b[moved, 0]) * 1e-9:.1f} s more; ', end='')
        print(f'back within {TOLERANCE_M} m after {took:.1f} s, {len(fixes)} fixes, '
              f'largest swing past the DTA {1000 * max(0.0, -h.min()):.2f} mm')
        assert any(s.level == DiagnosticStatus.OK and {kv.key: kv.value for kv in s.values}.get('plan_rings')
                   for s in statuses), statuses[-1:]
        faults = stream_faults(probe.setpoints, machine_from_parameters(LIMITS))
        assert not faults, faults[:5]
        assert 'refused' not in log, log
    finally:
        steering.close()
        hydraulics.close()
    # A clean stop (SIGINT) is exit 0.
    assert steering.proc.returncode == 0, steering.output()[-2000:]


def test_bad_configuration_exits_2_naming_the_parameter(ros, tmp_path):
    bad = Process(LIB / 'shield_steering', tmp_path / 'bad.log', namespace='steer_bad',
                  params={'steering.max_deviation_m': -1.0}, params_file=None)
    try:
        assert bad.wait() == 2
        assert 'steering.max_deviation_m' in bad.output()
    finally:
        bad.close()
