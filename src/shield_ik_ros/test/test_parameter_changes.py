"""Random sequences of parameter requests against the controller: none is lost, the settings in
force equal the parameter values after every tick, and the stream stays safe. No rclpy."""

import os

from hypothesis import given, note, settings, strategies as st
import numpy as np

from controller_rig import Rig
from logic_harness import feasible_position
from shield_ik_ros.parameters import PARAMETERS

#: Values per parameter, valid and invalid (out of range, wrong choice, read-only, idle-only).
POOL = {
    'rate_hz': [1.0, 50.0, 100.0, 250, 5000.0, 0.0],
    'input_timeout_s': [0.2, 0.6, 1.0, -1.0],
    'max_target_distance_m': [0.1, 50.0, 2000.0],
    'unreachable_policy': ['hold', 'scale_speed', 'bogus'],
    'following_error_warn_m': [0.001, 0.03],
    'following_error_max_m': [0.01, 0.05],
    'twist_frame': ['ring', 'shield'],
    'sensor_sigma_m': [1e-4, 1e-3],
    'ring_frame_id': ['ring', 'ring_2', 'bad frame'],
    'sensor_window': [3],
    'limits.max_speed_m_s': [0.01, 0.1, 0.0],
    'limits.max_accel_m_s2': [0.005, 0.02, 200.0],
    'limits.max_sway_angle_deg': [0.0, 2.0, 5.0, 95.0],
    'limits.max_condition_number': [500.0, 1000.0, 0.5],
}
REQUEST = st.dictionaries(st.sampled_from(sorted(POOL)), st.none(), min_size=1, max_size=3) \
    .flatmap(lambda d: st.fixed_dictionaries({n: st.sampled_from(POOL[n]) for n in d}))
STEP = st.tuples(REQUEST, st.integers(0, 3), st.sampled_from(['stay', 'stay', 'stay',
                                                              'deactivate', 'activate']))


def writable(parameters):
    return {n: v for n, v in parameters.items() if n in PARAMETERS and not PARAMETERS[n].read_only}


@settings(max_examples=int(os.environ.get('PARAMETER_EXAMPLES', 60)), deadline=None)
@given(st.lists(STEP, min_size=1, max_size=25))
def test_random_parameter_requests_are_applied_in_order_and_the_stream_stays_safe(steps):
    rig = Rig(require_feedback=False)
    p0 = np.array(feasible_position(0.5))
    rig.tick(20, guidance=True)
    for request, ticks, lifecycle in steps:
        note(f'request {request}, then {ticks} ticks, {lifecycle}')
        refused = rig.set(**request)
        for name in request:
            spec = PARAMETERS[name]
            if spec.read_only or (spec.idle_only and rig.c.lifecycle != 'inactive') \
                    or spec.reason(name, spec.coerce(request[name])) is not None:
                assert name in refused, (name, refused)
            elif name in refused:      # the one cross-check: warn level above the maximum
                assert 'following_error_warn_m' in refused[name], refused[name]
        for _ in range(ticks):
            # A slowly moving target, so that limit changes meet a moving stream.
            rig.pose(tuple(p0 + [0.01 * np.sin(rig.now_ns * 1e-9), 0.0, 0.0]))
            rig.tick()
            assert rig.in_force() == writable(rig.parameters)
        if lifecycle == 'deactivate' and rig.c.active:
            rig.c.deactivate()
        elif lifecycle == 'activate' and not rig.c.active:
            rig.c.activate()
    rig.tick()
    assert rig.in_force() == writable(rig.parameters)
    assert rig.violations() == []
