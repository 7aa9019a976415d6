# geometry_msgs/msg/Twist on target_twist: v and omega of the shield in the ring frame {A}
# (twist_frame 'ring'), the Eq. 37 run at t = 25 s: 0.033 m/s advance, pitching down/yawing left.
#   ros2 topic pub -r 10 target_twist geometry_msgs/msg/Twist "$(cat msg_examples/target_twist.yaml)"
linear: {x: 0.03332162203618775, y: 0.0005553603672697958, z: 0.0005553603672697958}
angular: {x: 4.3624143144715475e-06, y: -0.0003701802653642867, z: 0.00037020596905482876}
