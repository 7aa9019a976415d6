# The paper's shield machine (Applied Sciences 2022, Table 1) as ROS 2 parameters.
# One file for the node (`--ros-args --params-file`) and for the core's `shield-ik --config`.
# Values marked ASSUMPTION are not given by the paper: override them for a real machine.
# SI units throughout (REP-103): metres, seconds, degrees only where the name says _deg.
shield_ik_node:
  ros__parameters:
    geometry:
      layout: uniform                 # 'uniform' (Eq. 4, clock angles) or 'explicit'
      cylinder_count: 27              # Table 1
      ring_radius_m: 2.990            # R0, Table 1 (circle of shoes on the segment ring)
      shield_radius_m: 2.990          # R0, Table 1 (circle of front hinges on the backplane)
      first_cylinder_angle_deg: 0.0   # cylinder 1 at 12 o'clock (paper Figs. 10-13)
      numbering: counterclockwise     # as seen looking forward: No. 4 top-left, No. 11 bottom-left
      # Hinge-to-hinge length at zero stroke; the paper does not give it.
      closed_length_m: 2.600          # ASSUMPTION: not in the paper
      # Explicit layout (layout: explicit) adds flat [x1, y1, z1, x2, ...] lists in metres:
      #   ring_points_m: [...]        # A_i in the ring frame
      #   shield_points_m: [...]      # B_i in the shield frame
      #   closed_lengths_m: [...]     # optional, one per cylinder; default closed_length_m for all
    limits:
      stroke_min_m: 0.0               # fully retracted
      stroke_max_m: 2.150             # Table 1: 220/180 x 2150 mm cylinders
      # Rate limits are one value for all cylinders; 0 disables a limit. The Eq. 37 run peaks at
      # 0.049 m/s (0.0493) and 0.00155 m/s^2.
      max_speed_m_s: 0.10             # ASSUMPTION: |stroke velocity| limit
      max_accel_m_s2: 0.02            # ASSUMPTION: |stroke acceleration| limit
      max_sway_angle_deg: 5.0         # ASSUMPTION: cone half-angle of both joints; 0 disables
      max_condition_number: 1000.0    # steering Jacobian (advance, pitch, yaw columns); 0 disables
    groups:
      # Pressure zones. Four names and no member lists mean the default 90-degree sectors
      # centred on top, left, bottom and right, in that order (the paper's Fig. 4). Explicit
      # zones list 1-based cylinder numbers under each name, for example `A: [1, 2, 3, 25]`.
      names: [A, B, C, D]
    # Thrust forces and the ring build: the hold check before every release (docs/statics.md).
    thrust:
      # Bore 220 mm (Table 1) at 35 MPa: pi x 0.11^2 x 35e6 = 1.330 MN per cylinder. 35 MPa is
      # a typical maximum working pressure of shield thrust cylinders (31.5-35 MPa systems).
      max_cylinder_force_n: 1330000.0   # ASSUMPTION: 35 MPa at the 220 mm bore
    ring_build:
      # Face support pressure 0.2 MPa (earth and water pressure at a moderate cover for a 6.5 m
      # machine) on the whole 6.56 m face: 0.2e6 x pi x 3.28^2 = 6.76 MN, held by the engaged
      # cylinders alone (skin friction, which also resists, is left out: conservative).
      hold_force_n: 6760000.0         # ASSUMPTION: 0.2 MPa face support on the 6.56 m face
      # 12 of 27: with 6.76 MN the engaged cylinders then carry 0.56 MN each on average, 42 % of
      # their force, and the load on the newly built ring stays spread over many shoes.
      min_engaged: 12                 # ASSUMPTION: 12 of 27 cylinders stay engaged
      retract_speed_m_s: 0.05         # ASSUMPTION: released cylinders retracting from the ring
      approach_speed_m_s: 0.01        # ASSUMPTION: extending onto the new segment's face
      clearance_m: 0.05               # ASSUMPTION: retract to 50 mm short of the new face
