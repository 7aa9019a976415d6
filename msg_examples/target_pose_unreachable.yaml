# geometry_msgs/msg/PoseStamped on target_pose, deliberately unreachable: 2.5 m beyond the
# retracted pose, past the 2.15 m stroke of every cylinder. The node holds the last valid strokes
# and reports ERROR naming cylinders 1..27 and the stroke_max limit.
#   ros2 topic pub --once target_pose geometry_msgs/msg/PoseStamped "$(cat msg_examples/target_pose_unreachable.yaml)"
header:
  stamp: now
  frame_id: ring
pose:
  position: {x: 5.1, y: 0.0, z: 0.0}
  orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}
