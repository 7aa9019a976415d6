# Recorded from shield_ik_node by shield_ik_ros.record (diagnostic_msgs/msg/DiagnosticArray).
header:
  stamp:
    sec: 1797268436
    nanosec: 690232700
  frame_id: ''
status:
- level: 0
  name: 'shield_ik_node: inputs'
  message: inputs fresh
  hardware_id: shield thrust mechanism (27 cylinders)
  values:
  - key: node
    value: /shield_ik_node
  - key: target_pose stamp age s
    value: '0.027'
  - key: target_pose receive age s
    value: '0.024'
  - key: target_twist age s
    value: '0.026'
  - key: target_accel age s
    value: '0.024'
  - key: twist source
    value: target_twist
  - key: twist frame
    value: ring
  - key: received target_pose
    value: '38'
  - key: received target_twist
    value: '38'
  - key: received target_accel
    value: '38'
  - key: rejected total
    value: '0'
  - key: rejected non_finite
    value: '0'
  - key: rejected bad_quaternion
    value: '0'
  - key: rejected wrong_frame_id
    value: '0'
  - key: rejected future_stamp
    value: '0'
  - key: rejected older_than_held
    value: '0'
  - key: rejected too_old
    value: '0'
  - key: last rejected
    value: none
- level: 0
  name: 'shield_ik_node: feasibility'
  message: all limits hold
  hardware_id: shield thrust mechanism (27 cylinders)
  values:
  - key: node
    value: /shield_ik_node
  - key: state
    value: tracking
  - key: unreachable_policy
    value: hold
  - key: strokes m
    value: 0.8525 0.8465 0.8424 0.8405 0.8408 0.8432 0.8478 0.8542 0.8621 0.8710 0.8805 0.8901 0.8992
      0.9074 0.9142 0.9193 0.9223 0.9231 0.9217 0.9182 0.9127 0.9055 0.8970 0.8877 0.8781 0.8687 0.8600
- level: 0
  name: 'shield_ik_node: timing'
  message: on time
  hardware_id: shield thrust mechanism (27 cylinders)
  values:
  - key: node
    value: /shield_ik_node
  - key: rate_hz
    value: '100'
  - key: achieved rate Hz
    value: '99.994'
  - key: ticks in window
    value: '100'
  - key: missed ticks in window
    value: '0'
  - key: late ticks in window
    value: '0'
  - key: compute p50 us
    value: '869.5'
  - key: compute p99 us
    value: '1445.2'
  - key: compute max us
    value: '3255.4'
  - key: start latency p50 us
    value: '253.4'
  - key: start latency p99 us
    value: '390.1'
  - key: start latency max us
    value: '433.7'
  - key: ticks total
    value: '399'
  - key: missed ticks total
    value: '0'
  - key: late ticks total
    value: '1'
  - key: gc collections in window
    value: '0'
  - key: gc max pause in window us
    value: '0.0'
