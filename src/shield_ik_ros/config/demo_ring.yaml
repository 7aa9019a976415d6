# Overrides for `scripts/demo.sh ring`, loaded after paper_machine.yaml and demo_10x.yaml (whose
# limits, 1.0 m/s and 2.0 m/s^2, it keeps). A ring build of the paper's machine at its defaults
# takes minutes (1.55 m of retraction per segment at 0.05 m/s); the demo compresses it: the
# released cylinders retract at the demo's speed limit and extend onto the new segment at a
# quarter of it. Not a machine configuration.
/**:
  ros__parameters:
    ring_build:
      retract_speed_m_s: 1.0
      approach_speed_m_s: 0.25
    # The plot's tail gap and engaged count come from the 'ring build' report: five a second.
    diagnostics_period_s: 0.2
    markers_period_s: 0.5
