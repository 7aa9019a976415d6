"""Setpoint stamps stay on the tick grid, strictly increasing, when the tick is preempted.

The node sleeps inside every 7th tick (test-only parameter), between its clock read and its
publish, where a preemption by another process would hit. Every stamp received must still be
origin + k * period; the ticks the pause swallowed are gaps in k, counted as missed. A pause
beyond trajectory_lead_s makes that tick's setpoint overdue: counted per setpoint, and the
receiver sees it late too. (How the counts become the 'timing' report, e.g. every setpoint
overdue with a lead of 0: src/shield_ik_ros/test/test_diagnostics.py, test_timing.py.)
"""

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
from shield_ik_core import default_machine

from node_harness import pose_msg, stamp_ns, values

RATE_HZ = 250.0
PERIOD_NS = 4_000_000


def publish_until_setpoints(probe):
    """A reachable target, published until the node's setpoints arrive."""
    msg = pose_msg(default_machine().retracted_position() + [0.5, 0.0, 0.0], (0, 0, 0, 1),
                   probe.now_ns())
    assert probe.spin_until(lambda: probe.setpoints, every=lambda: probe.pose_pub.publish(msg))


def test_stamps_stay_on_the_grid_through_injected_pauses(launch):
    proc, probe = launch({'rate_hz': RATE_HZ, 'input_timeout_s': 60.0,
                          'diagnostics_period_s': 0.5, 'debug_tick_pause_s': 0.011,
                          'debug_tick_pause_every': 7})
    publish_until_setpoints(probe)
    received = probe.spin_for_messages(probe.setpoints, 300)
    stamps = np.array([stamp_ns(m) for m in received])
    gaps = np.diff(stamps)
    assert np.all(gaps > 0)
    assert np.all(gaps % PERIOD_NS == 0), sorted(set((gaps % PERIOD_NS).tolist()))[:5]
    # The pauses did cost ticks: gaps of more than one period, and the node counts them.
    assert np.any(gaps > PERIOD_NS)
    status = probe.wait_for_status('timing', lambda s: int(values(s)['missed ticks total']) > 0)
    assert status is not None and status.level == DiagnosticStatus.WARN
    assert not probe.stamp_faults()


def test_a_tick_paused_beyond_the_lead_writes_overdue_setpoints_counted(launch):
    # 100 Hz, lead 20 ms, a 30 ms pause inside every 5th tick: those setpoints are overdue.
    proc, probe = launch({'input_timeout_s': 60.0, 'diagnostics_period_s': 0.2,
                          'debug_tick_pause_s': 0.03, 'debug_tick_pause_every': 5})
    publish_until_setpoints(probe)
    status = probe.wait_for_status('timing',
                                   lambda s: int(values(s)['overdue setpoints in window']) > 0)
    assert status is not None and status.level == DiagnosticStatus.WARN
    assert 'setpoints written after stamp + trajectory_lead_s (0.02 s)' in status.message
    # Counted per setpoint (the paused ticks', 1 in 5), not every tick of the window.
    v = values(status)
    assert int(v['overdue setpoints in window']) < int(v['ticks in window']), v
    probe.spin_for_messages(probe.setpoints, 30)
    count = len(probe.setpoints)
    late = np.array(probe.setpoints_tx_ns[:count]) - np.array(
        [stamp_ns(m) for m in probe.setpoints[:count]])
    assert np.any(late > 20_000_000)                 # the receiver sees them overdue too
    assert not probe.stamp_faults()
