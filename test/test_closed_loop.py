"""The closed loop on the paper's Eq. 37 run, as scripts/demo.sh runs it.

fake_guidance (Eq. 37 at 10x) -> shield_ik_node (require_feedback, config/demo_10x.yaml's limits)
-> fake_hydraulics -> joint_states -> shield_ik_node. The following error -- each measured
stroke against the setpoint stream interpolated at the measurement's stamp
(shield_ik_ros.demo_report.following_error) -- stays below FOLLOWING_ERROR_BOUND_M, the bound the
docs/demo.md states; the stream obeys its rules throughout and the loop ends on the core's offline
solution.
"""

import dataclasses

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from shield_ik_core import default_machine, paper_trajectory
from shield_ik_ros.demo_report import following_error
import yaml

from node_harness import (arrays, FAKE_GUIDANCE_EXE, INSTALL, Process, setpoint_time_ns,
                          stamp_ns, stream_faults, TIMEOUT_S, values)

MACHINE = default_machine()
SHARE = INSTALL / 'shield_ik_ros' / 'share' / 'shield_ik_ros'
HYDRAULICS_EXE = INSTALL / 'shield_ik_ros' / 'lib' / 'shield_ik_ros' / 'fake_hydraulics'
SCALE = 10.0
#: Measured on the shared 2-core VM (docs/demo.md): 0.19-0.44 mm in 13 of 15 runs,
#: 0.75 and 2.7 mm in the other two, in the start transient (the stream's acceleration steps;
#: the cylinders extrapolate the newest setpoint) with node ticks missed there. The bound leaves
#: room for a loaded machine: a 70 ms stall at an acceleration step of 4 m/s^2 costs 10 mm.
FOLLOWING_ERROR_BOUND_M = 0.01
#: A gap in the setpoints or the measurements longer than this is a stall, s.
STALL_S = 0.1
#: After a stall the cylinders catch up (at 1.5 m/s, then the 0.1 s position loop), s.
STALL_RECOVERY_S = 1.0


def demo_10x_parameters():
    """The node parameters of config/demo_10x.yaml, flattened (``limits.max_speed_m_s``: 1.0)."""
    text = (SHARE / 'config' / 'demo_10x.yaml').read_text(encoding='utf-8')
    flat = {}

    def walk(prefix, node):
        for key, value in node.items():
            if isinstance(value, dict):
                walk(f'{prefix}{key}.', value)
            else:
                flat[prefix + key] = value
    walk('', yaml.safe_load(text)['/**']['ros__parameters'])
    return flat


def test_closed_loop_on_eq37_holds_the_following_error_the_readme_states(launch, tmp_path):
    params = demo_10x_parameters()
    assert params['limits.max_speed_m_s'] == 0.1 * SCALE      # the scaled limits, as the demo
    proc, probe = launch({**params, 'require_feedback': True, 'diagnostics_period_s': 0.2})
    measured = []
    probe.node.create_subscription(JointState, 'joint_states', measured.append,
                                   QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE))
    ns = probe.namespace
    # As scripts/demo.sh runs them: 1.5x the speed limit, and the cylinders ride through a stall
    # of their own process on the last setpoint's extrapolation.
    hydraulics = Process(HYDRAULICS_EXE, tmp_path / f'{ns}_hydraulics.log', namespace=ns,
                         params={'max_speed_m_s': 1.5 * 0.1 * SCALE, 'max_extrapolation_s': 0.5},
                         params_file=None)
    guidance = None
    try:
        # With feedback the node publishes the measured (retracted) strokes at rest.
        first = probe.spin_for_messages(probe.setpoints, 1)[0]
        np.testing.assert_allclose(arrays(first)[0], 0.0, atol=1e-12)
        # This process hears the cylinders too (discovery may take seconds on a loaded machine).
        assert probe.spin_until(lambda: measured), 'no joint_states from fake_hydraulics'
        guidance = Process(FAKE_GUIDANCE_EXE, tmp_path / f'{ns}_guidance.log', namespace=ns,
                           params={'time_scale': SCALE, 'exit_at_end': True,
                                   'wait_for_subscribers': 1}, params_file=None)
        assert probe.spin_until(lambda: guidance.proc.poll() is not None,
                                timeout=50 / SCALE + TIMEOUT_S), guidance.output()
        assert guidance.proc.returncode == 0, guidance.output()
        # The final ticks at the end pose, and their measurements.
        probe.spin_for_messages(probe.setpoints, 30)
        feasibility = probe.latest_status('feasibility')
    finally:
        if guidance is not None:
            guidance.close()
        hydraulics.close()
    setpoints = probe.setpoints
    names = list(setpoints[0].joint_names)
    order = [list(measured[0].name).index(name) for name in names]
    origin = setpoint_time_ns(setpoints[0])
    t = np.array([setpoint_time_ns(m) - origin for m in setpoints]) * 1e-9
    x, v = (np.array([arrays(m)[k] for m in setpoints]) for k in range(2))
    mt = np.array([stamp_ns(m) - origin for m in measured]) * 1e-9
    mx = np.array([m.position for m in measured])[:, order]
    at, errors = following_error(t, x, v, mt, mx)
    # The stream moved through the run (50 s of Eq. 37 at SCALE: faster than 1 mm/s until its
    # last few ms), and the measurements cover it, from before the first move to after.
    moving = np.flatnonzero(np.any(v != 0.0, axis=1))
    assert len(moving) and mt[0] < t[moving[0]], (mt[0], t[moving[:1]])
    fast = np.flatnonzero(np.abs(v).max(axis=1) > 1e-3)
    assert t[fast[-1]] - t[fast[0]] > 0.9 * 50 / SCALE, t[fast[[0, -1]]]
    assert mt[-1] > t[fast[-1]], (mt[-1], t[fast[-1]])
    covered = np.count_nonzero(at >= t[moving[0]])
    # On this shared VM a process sometimes stalls for up to 0.35 s. A stall of the node (in its
    # missed ticks) leaves the cylinders on the last setpoint's extrapolation; a stall of the
    # fake_hydraulics process (a gap in its stamps) integrates the gap with the last setpoint it
    # had. Either way the cylinders then catch up: not the loop's following error (a real
    # hydraulic layer does not stall; a node stall is its own fault, in its diagnostics). The
    # measurements from a gap > STALL_S until STALL_RECOVERY_S after it are left out, counted.
    gaps = [(t[k], t[k + 1]) for k in np.flatnonzero(np.diff(t) > STALL_S)] + \
        [(mt[k], mt[k + 1]) for k in np.flatnonzero(np.diff(mt) > STALL_S)]
    judged = np.ones(len(at), bool)
    for begin, end in gaps:
        judged &= ~((at > begin) & (at <= end + STALL_RECOVERY_S))
    assert np.count_nonzero(judged & (at >= t[moving[0]])) > 0.5 * covered, \
        f'{len(gaps)} stalls left too little to judge'
    size = np.abs(errors[judged]).max(axis=1)
    largest = float(size.max())
    timing = values(probe.latest_status('timing'))
    print(f'closed loop, Eq. 37 at {SCALE:g}x: {len(t)} setpoints, {len(at)} measurements; '
          f'largest following error {largest * 1e3:.3f} mm, 99th percentile '
          f'{np.percentile(size, 99) * 1e3:.3f} mm; node missed ticks '
          f"{timing.get('missed ticks total')}, {len(gaps)} stalls > {STALL_S:g} s "
          f'({np.count_nonzero(~judged)} measurements left out; with them '
          f'{np.max(np.abs(errors)) * 1e3:.3f} mm)')
    # Kept for a look at a failure (pytest's tmp_path).
    np.savez(tmp_path / 'closed_loop.npz', t=t, x=x, v=v, mt=mt, mx=mx)
    assert largest < FOLLOWING_ERROR_BOUND_M, f'following error {largest * 1e3:.3f} mm'
    # The stream moved (the Eq. 37 run, not a hold) and obeyed its rules throughout.
    assert np.max(np.abs(v)) > 0.4, np.max(np.abs(v))
    scaled = dataclasses.replace(MACHINE, max_speed=params['limits.max_speed_m_s'],
                                 max_accel=params['limits.max_accel_m_s2'])
    faults = stream_faults(setpoints, scaled)
    assert not faults, faults[:5]
    # No following-error stop. (The node's own following error is its newest setpoint, for
    # now + trajectory_lead_s, minus the newest measurement: v x 0.03 s or so, not matched in
    # time, hence demo_10x.yaml's scaled thresholds.)
    assert feasibility is not None and 'following error' not in feasibility.message, \
        feasibility.message
    node_reported = max(float(values(s)['following error max m']) for report in probe.diagnostics
                        for s in report if s.name.endswith(': feasibility')
                        and 'following error max m' in values(s))
    print(f"node's own largest reported following error {node_reported * 1e3:.1f} mm")
    assert node_reported < params['following_error_max_m']
    final = paper_trajectory([50.0], MACHINE.retracted_position()).solve(MACHINE).strokes[0]
    np.testing.assert_allclose(x[-1], final, atol=1e-6)
    np.testing.assert_allclose(mx[-1], final, atol=1e-4)
