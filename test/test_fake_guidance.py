"""fake_guidance publishes consistent targets; with the node it reproduces the core's Eq. 37."""

import math

from geometry_msgs.msg import Accel, PoseStamped, Twist
import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy
from shield_ik_core import (default_machine, matrix_from_quaternion, paper_trajectory,
                            steering_manoeuvre)
from shield_ik_core.cli import write_trajectory_csv

from node_harness import arrays, FAKE_GUIDANCE_EXE, Probe, Process, stamp_ns, TIMEOUT_S

MACHINE = default_machine()
P0 = MACHINE.retracted_position()


class GuidanceListener:
    """Collects what fake_guidance publishes (best effort: it publishes reliable)."""

    def __init__(self, probe):
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.poses, self.twists, self.accels = [], [], []
        probe.node.create_subscription(PoseStamped, 'target_pose', self.poses.append, qos)
        probe.node.create_subscription(Twist, 'target_twist', self.twists.append, qos)
        probe.node.create_subscription(Accel, 'target_accel', self.accels.append, qos)


def start_guidance(tmp_path, namespace, **params):
    return Process(FAKE_GUIDANCE_EXE, tmp_path / f'{namespace}_guidance.log', namespace=namespace,
                   params=params, params_file=None)


def test_paper_trajectory_is_played_time_scaled_and_exits_at_end(ros, tmp_path):
    probe = Probe('fg_paper')
    listener = GuidanceListener(probe)
    scale = 25.0
    proc = start_guidance(tmp_path, 'fg_paper', time_scale=scale, rate_hz=20.0,
                          exit_at_end=True, wait_for_subscribers=1)
    try:
        assert probe.spin_until(lambda: proc.proc.poll() is not None, timeout=50 / scale + 30)
        assert proc.proc.returncode == 0, proc.output()
    finally:
        proc.close()
        probe.close()
    poses = listener.poses
    assert poses, 'no target_pose received'
    positions = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                          for p in poses])
    # Each pose lies on Eq. 37 at the trajectory time its advance gives (the first messages may
    # be lost to discovery, so the start time is not known here) ...
    tau = np.degrees(np.arcsin(np.clip((positions[:, 0] - P0[0]) / 1.5, -1, 1))) * 100 / 180
    ref = paper_trajectory(tau, P0)
    np.testing.assert_allclose(positions, ref.positions, atol=1e-9)
    quaternions = [(p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                    p.pose.orientation.w) for p in poses]
    np.testing.assert_allclose(matrix_from_quaternion(quaternions), ref.rotations, atol=1e-6)
    # ... trajectory time runs `scale` times faster than the stamps (away from the flat end) ...
    early = tau < 40.0
    # From the first half of the run on, however many a loaded machine delivered.
    assert tau[0] < 25.0 and np.count_nonzero(early) >= 2, tau
    stamps = np.array([stamp_ns(p) for p in poses]) * 1e-9
    np.testing.assert_allclose(tau[early] - tau[0], scale * (stamps[early] - stamps[0]),
                               atol=1e-4)
    # ... and the last one is the end of the run.
    np.testing.assert_allclose(positions[-1], paper_trajectory([50.0], P0).positions[0],
                               atol=1e-9)
    assert all(p.header.frame_id == 'ring' for p in poses)
    # Velocities are scaled by k: the peak advance speed of Eq. 37 is 1.5 pi / 100 m/s.
    peak = max(t.linear.x for t in listener.twists)
    assert 0.9 * 1.5 * math.pi / 100 * scale < peak <= 1.5 * math.pi / 100 * scale + 1e-12
    # Accelerations by k^2 (peak 1.5 (pi/100)^2 at the end, decelerating).
    low = min(a.linear.x for a in listener.accels)
    assert -1.5 * (math.pi / 100) ** 2 * scale ** 2 - 1e-12 <= low < \
        -0.9 * 1.5 * (math.pi / 100) ** 2 * scale ** 2


def test_csv_trajectory_without_twist_is_played_with_derived_twist(ros, tmp_path):
    times = np.linspace(0.0, 6.0, 61)
    traj = steering_manoeuvre(times, P0 + [0.5, 0.0, 0.0])
    path = tmp_path / 'trajectory.csv'
    write_trajectory_csv(path, times, traj.positions, traj.rotations)
    probe = Probe('fg_csv')
    listener = GuidanceListener(probe)
    proc = start_guidance(tmp_path, 'fg_csv', trajectory_file=str(path), rate_hz=20.0,
                          time_scale=2.0, exit_at_end=True, wait_for_subscribers=1)
    def final_pose_received():
        q = listener.poses[-1].pose.orientation if listener.poses else None
        return q is not None and np.allclose(matrix_from_quaternion((q.x, q.y, q.z, q.w)),
                                             traj.rotations[-1], rtol=0, atol=1e-9)
    try:
        assert probe.spin_until(lambda: proc.proc.poll() is not None, timeout=TIMEOUT_S + 10)
        assert proc.proc.returncode == 0, proc.output()
        # Samples already delivered may still wait in this process's queue.
        assert probe.spin_until(final_pose_received, timeout=5.0), 'final pose not received'
    finally:
        proc.close()
        probe.close()
    # Derived twist (finite differences of the file) is close to the analytic one, times 2.
    mid = len(listener.twists) // 2
    assert mid > 1, len(listener.twists)
    v = np.array([[t.linear.x, t.linear.y, t.linear.z] for t in listener.twists])
    assert np.all(np.abs(v[1:mid, 0] - 2 * 0.02) < 2e-3)


def test_node_with_fake_guidance_reproduces_the_core_paper_run(launch, tmp_path):
    # Eq. 37 at 25x: speeds x25, accels x625 exceed the default limits; scale them for the run.
    scale = 25.0
    proc, probe = launch({'limits.max_speed_m_s': 0.1 * scale,
                          'limits.max_accel_m_s2': 0.02 * scale ** 2,
                          'diagnostics_period_s': 0.2})
    guidance = start_guidance(tmp_path, probe.namespace, time_scale=scale, rate_hz=20.0,
                              wait_for_subscribers=1)
    try:
        # Run to the end (2 s) and a little beyond: the guidance then holds the final pose.
        assert probe.spin_until(
            lambda: (s := probe.latest_status('inputs')) is not None
            and int(dict((kv.key, kv.value) for kv in s.values)['received target_pose'])
            >= 20 * 50 / scale + 10, timeout=50 / scale + 30)
        assert probe.spin_for_messages(probe.setpoints, 20)
    finally:
        guidance.close()
    final = paper_trajectory([50.0], P0).solve(MACHINE)
    strokes = arrays(probe.setpoints[-1])[0]
    np.testing.assert_allclose(strokes, final.strokes[0], atol=1e-6)
    # Every setpoint within the stroke range, and no rejected input.
    allp = np.array([arrays(m)[0] for m in probe.setpoints])
    assert np.all((allp >= -1e-9) & (allp <= 2.15 + 1e-9))
    status = probe.latest_status('inputs')
    assert dict((kv.key, kv.value) for kv in status.values)['rejected total'] == '0'
    # Group A (top) and B (left) end with the smaller strokes, as the paper reports.
    means = final.group_mean_strokes[0]
    assert means[0] < means[2] and means[1] < means[3]


def test_wrongly_typed_parameter_exits_2_naming_it_without_traceback(ros):
    import subprocess
    proc = subprocess.run([str(FAKE_GUIDANCE_EXE), '--ros-args', '-p', 'rate_hz:=fast'],
                          capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode == 2
    assert 'rate_hz' in proc.stderr + proc.stdout
    assert 'Traceback' not in proc.stderr
