"""The drive demo's report (shield_ik_ros.demo_drive) on a bag made here, without DDS.

The bag is a drive as fake_tunnel records it: the true B on a known path beside the DTA (an
offset that decays linearly over the first rings, then stays at 2 mm right and 1 mm low), the
fixes, the tail gaps and two changes of reference. The report must find the deviations the
path was built with, against the alignment's own deviation function, the smallest tail gap and
the rings built.
"""

from geometry_msgs.msg import PoseStamped, TransformStamped
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from shield_ik_core import quaternion_from_matrix
from shield_ik_core.alignment import demo_alignment_path, load_alignment
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from shield_ik_ros import demo_drive
from shield_ik_ros.bag import BagWriter

DTA = load_alignment(demo_alignment_path())
T0 = 1_800_000_000.0
C0 = 1100.0          # on the first line, at a constant grade: the DTA frame is constant
W = 1.5


def _stamp(header, t):
    header.stamp.sec = int(t)
    header.stamp.nanosec = int(round((t - int(t)) * 1e9))


def offsets(s):
    """(h, v) of B, m, at s m along the drive: 30 mm right / 20 mm low decaying over 6 m."""
    k = max(0.0, 1.0 - s / 6.0)
    return 0.002 + 0.028 * k, -0.001 - 0.019 * k


def pose_at(s):
    c = C0 + s
    frame = DTA.frame(c)
    h, v = offsets(s)
    return DTA.position(c) - h * frame[:, 1] + v * frame[:, 2], frame


def make_bag(path):
    with BagWriter(path) as writer:
        for topic, kind in (('/drive/true_pose', 'geometry_msgs/msg/PoseStamped'),
                            ('/guidance_pose', 'geometry_msgs/msg/PoseStamped'),
                            ('/drive/tail_gaps', 'std_msgs/msg/Float64MultiArray'),
                            ('/ring_transforms', 'geometry_msgs/msg/TransformStamped')):
            writer.add_topic(topic, kind)
        changes = 0
        for k, s in enumerate(np.arange(0.0, 10 * W, 0.05)):
            t = T0 + 0.25 * k
            p, r = pose_at(s)
            msg = PoseStamped()
            _stamp(msg.header, t)
            msg.header.frame_id = 'tunnel'
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in p)
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = (float(x) for x in quaternion_from_matrix(r))
            for topic in ('/drive/true_pose', '/guidance_pose'):
                writer.write(topic, serialize_message(msg), int(t * 1e9))
            gaps = Float64MultiArray()
            gaps.layout.dim = [MultiArrayDimension(label=x, size=1, stride=1)
                               for x in ['ring'] + [f'gap_{i:02d}' for i in range(1, 28)]]
            gaps.data = [1.0 + changes] + [0.07 - 0.01 * s / 7.5 + 0.001 * i for i in range(27)]
            writer.write('/drive/tail_gaps', serialize_message(gaps), int(t * 1e9))
            if s >= W * (changes + 1) and changes < 2:
                change = TransformStamped()
                _stamp(change.header, t)
                changes += 1
                change.header.frame_id = f'ring_{changes}'
                change.child_frame_id = f'ring_{changes + 1}'
                change.transform.rotation.w = 1.0
                writer.write('/ring_transforms', serialize_message(change), int(t * 1e9))
    return path


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    return demo_drive.load_drive(make_bag(tmp_path_factory.mktemp('drive') / 'drive.mcap'))


def test_the_report_finds_the_deviations_the_path_was_built_with(run):
    figures, lines = demo_drive.summarize(run, DTA, converged_after_rings=4, width_m=W)
    assert figures['rings built'] == 2
    # The true B, straight along the DTA's frame: front and rear deviations from the
    # alignment's own function, not from the offsets above (which are B's).
    start = demo_drive.deviations(DTA, run.true_p[:1], run.true_r[:1])[0]
    assert figures['start front h / v (mm)'] == pytest.approx(tuple(1e3 * start[1:3]))
    # B's offsets reach (2, -1) mm after 6 m, the front (1.8 m ahead) earlier: on a straight
    # DTA the front's deviation is B's. From 4 ring widths (6 m) of the front on, it is there
    # (up to the offsets' slope over 1.8 m, 1.8 x 28/6000 rad, before B gets there).
    mean_h, mean_v = figures['mean |h| / |v| after convergence (mm), front']
    assert mean_h == pytest.approx(2.0, abs=0.2) and mean_v == pytest.approx(1.0, abs=0.2)
    worst_h, worst_v = figures['largest |h| / |v| after convergence (mm), front']
    assert 2.0 <= worst_h < 2.2 and 1.0 <= worst_v < 1.2
    rear_h, rear_v = figures['largest |h| / |v| after convergence (mm), rear']
    # The shield is straight along the DTA frame at B: on a straight DTA its rear is offset as
    # much as its front.
    assert (rear_h, rear_v) == pytest.approx((worst_h, worst_v), abs=1e-3)
    # The smallest gap is the last row's cylinder 1: 70 - 10 * s_last / 7.5 mm.
    s_last = 10 * W - 0.05
    assert figures['smallest tail gap (mm)'] == pytest.approx(70.0 - 10.0 * s_last / 7.5)
    assert any('a SIMULATION' in line and '2244' in line for line in lines)


def test_a_short_run_takes_its_second_half(run):
    figures, _ = demo_drive.summarize(run, DTA, converged_after_rings=50, width_m=W)
    span = figures['chainage to'] - figures['chainage from']
    assert figures['converged from chainage'] == pytest.approx(
        figures['chainage from'] + 0.5 * span)


def test_the_plot_is_written(run, tmp_path):
    pytest.importorskip('matplotlib')
    figures, _ = demo_drive.summarize(run, DTA)
    png = tmp_path / 'drive.png'
    demo_drive.plot(run, DTA, png, figures)
    assert png.stat().st_size > 10_000


def test_first_ring_pose_is_square_to_the_dta_and_offset(capsys):
    pose = demo_drive.first_ring_pose(DTA, 1300.0, 0.04, -0.03)
    frame = DTA.frame(1300.0)
    # 40 mm along the DTA frame's right (-y) and 30 mm along its -z, its axes the frame's.
    np.testing.assert_allclose((np.array(pose[:3]) - DTA.position(1300.0)) @ frame,
                               [0.0, -0.04, -0.03], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.abs(quaternion_from_matrix(frame)), np.abs(pose[3:]),
                               rtol=0, atol=1e-12)
    c, h, v = DTA.deviation(np.array(pose[:3]))
    assert (c, h, v) == pytest.approx((1300.0, 0.04, -0.03), abs=5e-4)
    assert demo_drive.main(['first-ring-pose', '--chainage', '1300', '--right', '0.04',
                            '--up', '-0.03']) == 0
    assert np.allclose(eval(capsys.readouterr().out), pose, rtol=0, atol=1e-9)


def test_a_bag_without_the_drive_is_refused(tmp_path):
    path = tmp_path / 'empty.mcap'
    with BagWriter(path) as writer:
        writer.add_topic('/guidance_pose', 'geometry_msgs/msg/PoseStamped')
    with pytest.raises(ValueError, match='no drive/true_pose'):
        demo_drive.load_drive(path)
