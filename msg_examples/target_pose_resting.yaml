# geometry_msgs/msg/PoseStamped on target_pose: the fully retracted start pose P0 = (2.6, 0, 0)
# of the paper's machine (every stroke 0), zero attitude. `stamp: now` is ros2 topic pub's
# keyword for the current time (the node rejects stamps older than input_timeout_s).
#   ros2 topic pub -r 10 target_pose geometry_msgs/msg/PoseStamped "$(cat msg_examples/target_pose_resting.yaml)"
header:
  stamp: now
  frame_id: ring
pose:
  position: {x: 2.6, y: 0.0, z: 0.0}
  orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}
