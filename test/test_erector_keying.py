"""fake_erector with ``taper_rule: attitude`` keys the ring before its build (one ring, short).

fake_guidance (ring_cycle) pushes one ring along rings widest on the right (270 deg), so the
shield ends the push yawed left by one taper angle; shield_ik_node's next ring is set widest at
12 o'clock (0 deg). The erector, following estimated_pose, must set ring.widest_angle_deg to
270 deg at rest before it starts the build: the change on ring_transforms then carries the ring
of Ring.transform() at 270 deg, the new face square to the shield.
"""

import re

import numpy as np
from rcl_interfaces.srv import GetParameters
from shield_ik_core import matrix_from_quaternion, Ring

from node_harness import ring_changes, TIMEOUT_S, Tools

#: The guidance's rings (the drive's curve) and the node's next ring, keyed wrong on purpose.
GUIDED = Ring(1.5, 0.04, 270.0, 6.3)
NODE_RING = {'ring.width_m': 1.5, 'ring.taper_m': 0.04, 'ring.widest_angle_deg': 0.0,
             'ring.outer_diameter_m': 6.3}
START_STROKE_M = 0.1
NODE_PARAMS = {'require_feedback': True, 'limits.max_speed_m_s': 1.0,
               'limits.max_accel_m_s2': 2.0, 'following_error_warn_m': 0.05,
               'following_error_max_m': 0.5, 'diagnostics_period_s': 0.2,
               'ring_build.retract_speed_m_s': 1.0, 'ring_build.approach_speed_m_s': 0.25,
               'ring.segment_count': 4, **NODE_RING}
RUN_TIMEOUT_S = 60.0
KEY_LINE = re.compile(r'ring 2: widest side at ([-0-9.e+]+) deg \(([0-9.]+) mrad of lean left')


def test_attitude_rule_keys_the_ring_to_the_shield_before_the_build(launch, tmp_path):
    proc, probe = launch(NODE_PARAMS)
    ns = probe.namespace
    changes = ring_changes(probe)
    tools = Tools(tmp_path, ns)
    start = tools.start
    try:
        start('fake_hydraulics', {'max_speed_m_s': 1.5, 'max_extrapolation_s': 0.5,
                                  'initial_stroke_m': START_STROKE_M})
        erector = start('fake_erector', {
            'rings': 1, 'place_time_s': 0.2, 'poll_period_s': 0.1, 'timeout_s': RUN_TIMEOUT_S,
            'taper_rule': 'attitude', 'key_positions': 16,
            'ring_taper_m': NODE_RING['ring.taper_m'],
            'ring_outer_diameter_m': NODE_RING['ring.outer_diameter_m']})
        assert probe.spin_until(lambda: probe.setpoints), proc.output()
        start('fake_guidance', {
            'mode': 'ring_cycle', 'ring_cycles': 1, 'ring_width_m': GUIDED.width_m,
            'ring_taper_m': GUIDED.taper_m, 'ring_widest_angle_deg': GUIDED.widest_angle_deg,
            'ring_outer_diameter_m': GUIDED.outer_diameter_m,
            'start_advance_m': START_STROKE_M, 'push_speed_m_s': 0.5, 'push_accel_m_s2': 0.5,
            'push_pause_s': 0.5, 'rate_hz': 50.0, 'wait_for_subscribers': 1})
        assert probe.spin_until(lambda: erector.proc.poll() is not None,
                                timeout=RUN_TIMEOUT_S + TIMEOUT_S), erector.output()
        assert erector.proc.returncode == 0, erector.output()
        log = erector.output()
        assert 'ring 2 built (4 segments): ring build 1 of 1 complete' in log, log
        # The key that counted: the last one before the build started. (One at the rest before
        # the push may come first: a shield square to ring 1 gets 0 deg.)
        before_build = log[:log.index('start (ring build 1 of 1)')]
        keys = KEY_LINE.findall(before_build)
        assert keys, log
        angle, residual_mrad = float(keys[-1][0]), float(keys[-1][1])
        assert angle == 270.0, log
        # The push turned the shield by the guided ring's taper: next to nothing is left.
        assert residual_mrad < 0.5, log
        # The node's next ring was set so, and the change carries that ring.
        client = probe.node.create_client(GetParameters, 'shield_ik_node/get_parameters')
        assert client.wait_for_service(timeout_sec=TIMEOUT_S)
        future = client.call_async(GetParameters.Request(names=['ring.widest_angle_deg']))
        assert probe.spin_until(future.done)
        assert future.result().values[0].double_value == 270.0
        assert probe.spin_until(lambda: changes)
        (change,) = changes
        assert (change.header.frame_id, change.child_frame_id) == ('ring_1', 'ring_2')
        r = change.transform.rotation
        origin, rotation = GUIDED.transform()
        np.testing.assert_allclose(matrix_from_quaternion([r.x, r.y, r.z, r.w]), rotation,
                                   atol=1e-12)
        t = change.transform.translation
        np.testing.assert_allclose([t.x, t.y, t.z], origin, atol=1e-12)
    finally:
        tools.close()
