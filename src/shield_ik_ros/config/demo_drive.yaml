# Overrides for `scripts/demo.sh drive`, loaded after paper_machine.yaml, demo_10x.yaml (limits
# 1.0 m/s and 2.0 m/s^2) and demo_ring.yaml (the compressed ring build). The drive pushes at
# 0.2 m/s (real drives: 20-80 mm/min), so its ring builds are compressed further: four segments
# of about seven cylinders each, extended onto the new segment at the demo's speed limit. Not a
# machine configuration.
/**:
  ros__parameters:
    ring:
      width_m: 1.5
      taper_m: 0.04
      outer_diameter_m: 6.3
      segment_count: 4
    ring_build:
      approach_speed_m_s: 1.0
