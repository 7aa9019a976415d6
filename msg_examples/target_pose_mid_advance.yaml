# geometry_msgs/msg/PoseStamped on target_pose: the paper's Eq. 37 run at t = 25 s (half way):
# 1.06 m advanced, 0.018 m up and left, pitch -0.675 deg and yaw +0.675 deg (the stated attitude
# assumption of shield_ik_core.paper_trajectory).
#   ros2 topic pub -r 10 target_pose geometry_msgs/msg/PoseStamped "$(cat msg_examples/target_pose_mid_advance.yaml)"
header:
  stamp: now
  frame_id: ring
pose:
  position: {x: 3.660660171779821, y: 0.01767766952966369, z: 0.01767766952966369}
  orientation: {x: 3.4715391823204364e-05, y: -0.005891874630775415, z: 0.005891874630775415,
                w: 0.9999652846081768}
