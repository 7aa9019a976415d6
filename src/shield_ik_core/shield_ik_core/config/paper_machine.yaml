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
      # The shield as a straight cylinder, for the tail gap (docs/rings.md).
      shield_diameter_m: 6.560        # D, Table 1
      shell_thickness_m: 0.060        # Table 1; inner radius R_s = D/2 - 0.060 = 3.220 m
      tail_length_m: 6.2              # B to the tail end: Table 1 body 8.0 - front 1.8
      front_length_m: 1.8             # L_BC, Table 1 (cutterhead centre to B; not used by the IK)
    limits:
      stroke_min_m: 0.0               # fully retracted
      stroke_max_m: 2.150             # Table 1: 220/180 x 2150 mm cylinders
      # Rate limits are one value for all cylinders; 0 disables a limit. The Eq. 37 run peaks at
      # 0.049 m/s (0.0493) and 0.00155 m/s^2.
      max_speed_m_s: 0.10             # ASSUMPTION: |stroke velocity| limit
      max_accel_m_s2: 0.02            # ASSUMPTION: |stroke acceleration| limit
      max_sway_angle_deg: 5.0         # ASSUMPTION: cone half-angle of both joints; 0 disables
      max_condition_number: 1000.0    # steering Jacobian (advance, pitch, yaw columns); 0 disables
      # Tail gap Delta r between shield skin and ring, at the ring's face and the tail end
      # (always computed). A limit of 0.02 m (ASSUMPTION: room for the tail seal brushes) is
      # what a real machine needs, but the reference runs' assumed attitudes (0.95 deg for
      # Eq. 37, 1.5 deg steering) swing the 6.2 m tail through the 70 mm gap: with it, Eq. 37
      # is infeasible after 15 s (docs/rings.md). Off (0) until they are made tail-feasible.
      min_tail_gap_m: 0.0             # 0 disables; 0.02 recommended for a real machine
    groups:
      # Pressure zones. Four names and no member lists mean the default 90-degree sectors
      # centred on top, left, bottom and right, in that order (the paper's Fig. 4). Explicit
      # zones list 1-based cylinder numbers under each name, for example `A: [1, 2, 3, 25]`.
      names: [A, B, C, D]
    ring:
      # Segment rings (docs/rings.md). The paper gives no ring; every value is an ASSUMPTION.
      # width and taper are the next ring's, set before its build.
      width_m: 1.5                    # ASSUMPTION: within the 2.150 m stroke with room to retract
      taper_m: 0.04                   # ASSUMPTION: widest - narrowest width, typical universal ring
      widest_angle_deg: 0.0           # ASSUMPTION: widest side at 12 o'clock (clock angle, deg)
      outer_diameter_m: 6.3           # ASSUMPTION: 70 mm nominal gap in the 6.44 m skin, as tail
                                      # seals are designed for
      number: 1                       # the current ring's number at start (frames ring_<N>)
      segment_count: 6                # default erection order: 6 equal segments, invert first
      # segment_cylinders: ["13,14,15,16", ...]  # explicit order, one entry per segment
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
# The steering limits (docs/steering.md) for shield_steering and `shield-ik steer`; a section of
# its own, since shield_ik_node refuses parameters it does not know.
shield_steering:
  ros__parameters:
    ring:
      width_m: 1.5                    # as shield_ik_node's ring.width_m: the trend-change window
    steering:
      min_radius_m: 250.0             # ASSUMPTION: 6.5 m shields manage 150-250 m; the cautious end
      max_trend_change_mm_per_m: 5.0  # ASSUMPTION: a few mm/m per ring, as guidance practice
      tolerance_m: 0.01               # guidance displays count +-10 mm as on line
      advance_speed_m_s: 8.333e-4     # 50 mm/min; real drives advance 20-80 mm/min
      max_deviation_m: 1.0            # ASSUMPTION: beyond 1 m a correction curve hides a problem
      max_guidance_jump_m: 0.05       # ASSUMPTION: 50 mm beyond the advance is a survey error
