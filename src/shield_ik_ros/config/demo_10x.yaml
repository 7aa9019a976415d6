# Overrides for scripts/demo.sh, loaded after paper_machine.yaml. The demo plays the paper's
# Eq. 37 run 10x faster, so stroke velocities are 10x and accelerations 100x those of the real
# 50 s run (peaks 0.047 m/s and 0.0015 m/s^2 become 0.47 m/s and 0.15 m/s^2). The speed and
# acceleration limits are raised by the same factors (0.1 -> 1.0 m/s, 0.02 -> 2.0 m/s^2) so the
# time-compressed run is judged like the real one. Not a machine configuration.
/**:
  ros__parameters:
    limits:
      max_speed_m_s: 1.0
      max_accel_m_s2: 2.0
    # The following error (the setpoint for each measurement's time minus the measurement) is
    # scaled by 10 as the speeds are (warn 0.005 -> 0.05 m, stop 0.02 -> 0.2 m). A process stall
    # of about 0.3 s, seen on a loaded shared 2-core VM, moves a 10x-fast setpoint 0.15-0.25 m:
    # the stop is set at 0.5 m so that such a stall does not end the demo.
    following_error_warn_m: 0.05
    following_error_max_m: 0.5
    # Reports twice a second, so the summary sees one taken before guidance stops.
    diagnostics_period_s: 0.5
    # Guidance stops at the end of the run; stay "tracking" through the demo's last 0.6 s.
    input_timeout_s: 1.0
