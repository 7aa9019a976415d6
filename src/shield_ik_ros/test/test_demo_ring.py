"""The ring demo's report (shield_ik_ros.demo_ring) on a bag made here, without DDS.

The bag is a ring cycle as the demo records it, made from the guidance's own logic
(shield_ik_ros.ring_cycle): two pushes in ring_1 and ring_2 frames, a build between them with
its 'ring build' diagnostics and the change on ring_transforms. The report must put the poses
into the first ring continuously, find the pushes and the build, and name the smallest tail gap.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TransformStamped
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from shield_ik_core import default_machine, quaternion_from_matrix

from shield_ik_ros import demo_ring
from shield_ik_ros.bag import BagWriter
from shield_ik_ros.ring_cycle import CyclePhase, ring_step, RingCycle, RingPush

T0 = 1_800_000_000.0      # an epoch-like origin, as the stamps are
NS = '/demo'


def _stamp(header, t):
    header.stamp.sec = int(t)
    header.stamp.nanosec = int(round((t - int(t)) * 1e9))


def _status(t, ring, phase, engaged, gap):
    msg = DiagnosticArray()
    _stamp(msg.header, t)
    values = {'node': f'{NS}/shield_ik_node', 'ring': str(ring), 'phase': phase,
              'segments released': '2 of 3' if phase != 'pushing' else '0 of 3',
              'engaged count': str(engaged), 'min_tail_gap_m': f'{gap:.4f}',
              'min_tail_gap_cylinder': '20'}
    msg.status = [DiagnosticStatus(name='shield_ik_node: inputs', message='ok'),
                  DiagnosticStatus(name='shield_ik_node: ring build', message=phase,
                                   values=[KeyValue(key=k, value=v) for k, v in values.items()])]
    return msg


def make_bag(path):
    """A recorded ring cycle: (the bag path, the ring step used, the build interval)."""
    origin, rotation = ring_step(1.5, 0.04, 270.0, 6.2)
    push = RingPush(origin, rotation, 0.5, 0.5)
    cycle = RingCycle([2.8, 0.0, 0.0], np.eye(3), push, ring_number=1, cycles=2, pause_s=0.5)
    cycle.begin(T0)
    build = None
    change_t = None
    machine = default_machine()
    with BagWriter(path) as writer:
        for topic, kind in (('target_pose', 'geometry_msgs/msg/PoseStamped'),
                            ('ring_transforms', 'geometry_msgs/msg/TransformStamped'),
                            ('joint_states', 'sensor_msgs/msg/JointState'),
                            ('estimated_pose', 'geometry_msgs/msg/PoseWithCovarianceStamped'),
                            ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')):
            writer.add_topic(topic if topic.startswith('/') else f'{NS}/{topic}', kind)
        t = T0
        while cycle.phase != CyclePhase.DONE or t < (change_t or 0) + 3.0:
            target, _ = cycle.sample(t)
            msg = PoseStamped()
            _stamp(msg.header, t)
            msg.header.frame_id = cycle.frame_id()
            p, q = msg.pose.position, msg.pose.orientation
            p.x, p.y, p.z = (float(x) for x in target.position)
            q.x, q.y, q.z, q.w = (float(x) for x in quaternion_from_matrix(target.rotation))
            writer.write(f'{NS}/target_pose', serialize_message(msg), int(t * 1e9))
            # The node's estimate: frame 'ring', stamped with a measurement 150 ms before it is
            # published, received 10 ms later (the next one after the change, stamped before
            # it, is in the new ring). The one of the change's step comes late: received
            # after the change but still in the old ring.
            estimate = PoseWithCovarianceStamped()
            _stamp(estimate.header, t - 0.15)
            estimate.header.frame_id = 'ring'
            estimate.pose.pose = msg.pose
            late = cycle.phase == CyclePhase.WAITING and cycle.number == 1 and build \
                is not None and t >= build + 3.0
            writer.write(f'{NS}/estimated_pose', serialize_message(estimate),
                         int((t + (0.03 if late else 0.01)) * 1e9))
            js = JointState(name=machine.cylinder_names,
                            position=[float(target.position[0] - 2.8)] * 27)
            _stamp(js.header, t)
            writer.write(f'{NS}/joint_states', serialize_message(js), int(t * 1e9))
            if cycle.phase == CyclePhase.WAITING and cycle.number == 1:
                if build is None:
                    build = t + 0.4
                if t >= build + 3.0:         # the build ends: the change of reference
                    change = TransformStamped()
                    _stamp(change.header, t)
                    change.header.frame_id, change.child_frame_id = 'ring_1', 'ring_2'
                    tr, rq = change.transform.translation, change.transform.rotation
                    tr.x, tr.y, tr.z = (float(x) for x in origin)
                    rq.x, rq.y, rq.z, rq.w = (float(x) for x in quaternion_from_matrix(rotation))
                    # Twice (a transient-local history after a reconnection): kept once.
                    for _ in range(2):
                        writer.write(f'{NS}/ring_transforms', serialize_message(change),
                                     int((t + 0.02) * 1e9))
                    cycle.on_ring_transform(1, 2, origin, rotation, t)
                    change_t = t
            if cycle.phase == CyclePhase.WAITING and cycle.number == 2:
                cycle.on_ring_transform(2, 3, origin, rotation, t)     # not recorded
            building = build is not None and build <= t and change_t is None
            gap = 0.030 - 0.004 * (t - T0) / 10.0 + (0.0 if building else 0.002)
            status = _status(t, cycle.number, 'retracting' if building else 'pushing',
                             23 if building else 27, gap)
            writer.write('/diagnostics', serialize_message(status), int(t * 1e9))
            t = round(t + 0.1, 6)
    return path, (origin, rotation), (build, change_t)


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    return make_bag(tmp_path_factory.mktemp('ring') / 'ring.mcap')


def test_targets_are_continuous_in_the_first_ring_across_the_change(recorded):
    path, (origin, rotation), (_, change_t) = recorded
    run = demo_ring.load_run(path)
    assert run.first_ring == 1 and len(run.changes) == 1          # the repeat kept once
    chain = run.chain()
    np.testing.assert_allclose(chain[2][1], origin)
    np.testing.assert_allclose(chain[2][0], rotation, atol=1e-15)
    t, p, r = run.in_first_ring(run.targets)
    # 10 Hz samples of a push at 0.5 m/s: steps of at most 5 cm, none at the change.
    steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    assert steps.max() < 0.051
    k = int(np.searchsorted(t, change_t))
    assert steps[k - 2:k + 2].max() < 1e-9                       # at rest across it
    # The second push continues the curve: it ends on the start pose carried by two ring steps.
    end_expected = rotation @ (rotation @ np.array([2.8, 0, 0]) + origin) + origin
    np.testing.assert_allclose(p[-1], end_expected, atol=1e-9)
    np.testing.assert_allclose(r[-1], rotation @ rotation, atol=1e-12)


def test_estimates_in_the_plain_ring_frame_are_continuous_across_the_change(recorded):
    path, _, (_, change_t) = recorded
    run = demo_ring.load_run(path)
    t, p, _ = run.in_first_ring(run.targets)
    te, pe, _ = run.in_first_ring(run.estimates)
    # Each estimate is its target's pose: the same in the first ring, also the ones stamped
    # before the change but published after it (in the new ring).
    np.testing.assert_allclose(te, t - 0.15, atol=1e-6)
    np.testing.assert_allclose(pe, p, atol=1e-9)
    after = np.flatnonzero(t > change_t)[0]
    assert te[after] < change_t                  # stamped before, received after the change


def test_summary_names_pushes_build_change_and_smallest_gap(recorded):
    path, _, (build, change_t) = recorded
    run = demo_ring.load_run(path)
    pushes = demo_ring.pushes(run)
    assert len(pushes) == 2
    for start, end, advance in pushes:
        # Two ramps of 2 v / a = 2 s (0.5 m each), 0.5 m at 0.5 m/s between them.
        assert end - start == pytest.approx(2 * 2.0 + 0.5 / 0.5, abs=0.21)
        assert advance == pytest.approx(1.5, abs=1e-3)
    builds = demo_ring.builds(run)
    assert len(builds) == 1 and builds[0]['ring'] == 2
    assert builds[0]['start'] == pytest.approx(build, abs=0.11)
    assert builds[0]['end'] == pytest.approx(change_t, abs=1e-6)
    lines = demo_ring.summarize(run)
    text = '\n'.join(lines)
    assert 'ring build of ring 2' in text and 'segments released 2 of 3' in text
    assert 'ring_1 -> ring_2' in text
    gt, gaps = run.status_series('min_tail_gap_m')
    smallest = f'smallest tail gap {gaps.min() * 1e3:.1f} mm (cylinder 20)'
    assert smallest in text, text
    assert 'cylinders bearing on a ring: 23 to 27' in text


def test_plot_writes_the_png(recorded, tmp_path):
    pytest.importorskip('matplotlib')
    path, _, _ = recorded
    png = tmp_path / 'ring.png'
    copy = tmp_path / 'copy.png'
    assert demo_ring.main([str(path), str(png), '--copy', str(copy)]) == 0
    assert png.stat().st_size > 10_000 and copy.read_bytes() == png.read_bytes()
