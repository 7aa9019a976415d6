# geometry_msgs/msg/Accel on target_accel: a and alpha in the ring frame {A}, the Eq. 37 run at
# t = 25 s (decelerating advance).
#   ros2 topic pub -r 10 target_accel geometry_msgs/msg/Accel "$(cat msg_examples/target_accel.yaml)"
linear: {x: -0.001046829629945832, y: -1.74471604990972e-05, z: -1.74471604990972e-05}
angular: {x: -6.343758428252198e-12, y: 1.1631171013542341e-05, z: -1.1630363526977403e-05}
