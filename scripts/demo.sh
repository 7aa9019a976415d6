#!/usr/bin/env bash
# The README's main command: builds the workspace and runs closed-loop scenarios, each
# guidance -> shield_ik_node -> fake_hydraulics -> joint_states -> shield_ik_node:
#   eq37  fake_guidance plays the paper's Eq. 37 run at 10x speed; summary + out/demo.png
#         (setpoints, measured strokes, following error);
#   jump  shield_ik_ros.demo_jump at the real limits: a 50 mm target jump, an unreachable
#         target (controlled stop) and a recovery 80 mm away; summary + out/demo_jump.png;
#   ring  three ring cycles (push, ring build by fake_erector, change of reference) on tapered
#         rings, time-compressed, recorded as an MCAP bag; summary + out/demo_ring.png, copied
#         to docs/figures/ring_cycle.png;
#   drive RINGS (20) rings along the demo drive's LandXML axis (a 350 m curve): shield_steering
#         steers from fake_tunnel's noisy guidance (ground drift, one outage), fake_erector builds
#         each ring with its key aimed at where the shield goes; summary + out/demo_drive.png,
#         copied to docs/figures/drive.png.
# `bash scripts/demo.sh` runs eq37 and jump (about 30 s after the build), `bash scripts/demo.sh
# ring` the ring cycles (about 100 s), `bash scripts/demo.sh drive` the drive (about 8 min; `drive 3`
# for three rings). Ends by itself and stops every process it started.
set -eo pipefail
scenarios=("$@")
[ ${#scenarios[@]} -gt 0 ] || scenarios=(eq37 jump)
drive_rings=20
if [ "${scenarios[0]}" = drive ] && [ ${#scenarios[@]} -eq 2 ]; then
  drive_rings=${scenarios[1]}; scenarios=(drive)
fi
for s in "${scenarios[@]}"; do
  case "$s" in eq37|jump|ring|drive) ;; *)
    echo "usage: bash scripts/demo.sh [eq37] [jump] [ring] | drive [RINGS]" >&2; exit 2 ;; esac
done
root="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck disable=SC1091
. "$root/scripts/env.sh"
cd "$root"
out="${SHIELD_IK_DEMO_OUT:-$root/out}"   # SHIELD_IK_DEMO_OUT: elsewhere (the tests)
mkdir -p "$out"
lib="$root/install/shield_ik_ros/lib/shield_ik_ros"
share="$root/install/shield_ik_ros/share/shield_ik_ros/config"
pids=()
stop_all() {
  for p in "${pids[@]}"; do kill -INT "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do
    for _ in $(seq 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$p" 2>/dev/null || true
  done
  pids=()
}
trap stop_all EXIT
# wait_for LOG TEXT: until TEXT is in LOG (60 s at most; discovery is slow on a loaded machine),
# failing early if a started process died.
wait_for() {
  for _ in $(seq 600); do
    grep -q "$2" "$1" 2>/dev/null && return 0
    for p in "${pids[@]}"; do
      kill -0 "$p" 2>/dev/null || { echo "a demo process exited early; see out/*.log" >&2; return 1; }
    done
    sleep 0.1
  done
  echo "timed out waiting for '$2' in $1" >&2
  return 1
}

# wait_erector PID LOG TIMEOUT_S: until fake_erector exits (0: every ring built), failing early
# if another demo process died.
wait_erector() {
  local status=
  for _ in $(seq $(( $3 * 10 ))); do
    if ! kill -0 "$1" 2>/dev/null; then
      wait "$1" && status=0 || status=$?
      break
    fi
    for p in "${pids[@]}"; do
      kill -0 "$p" 2>/dev/null || [ "$p" = "$1" ] || {
        echo "a demo process exited early; see out/*.log" >&2; return 1; }
    done
    sleep 0.1
  done
  [ "$status" = 0 ] || { echo "fake_erector failed (status ${status:-timeout}):" >&2
    tail -n 5 "$2" >&2; return 1; }
}

eq37() {
  local scale=10
  echo "== eq37: the paper's Eq. 37 run at ${scale}x, in a closed loop (ROS_DOMAIN_ID=$ROS_DOMAIN_ID, logs in out/demo_*.log)"
  echo "  Played ${scale}x faster, stroke speeds are ${scale}x and accelerations"
  echo "  $((scale * scale))x the real run's; config/demo_10x.yaml raises the limits by the same"
  echo "  factors (max_speed_m_s 0.1 -> 1.0, max_accel_m_s2 0.02 -> 2.0)."
  "$lib/record_setpoints" --ros-args -p output:="$out/demo_setpoints.npz" \
    >"$out/demo_record.log" 2>&1 & pids+=($!)
  # The cylinders start retracted, where Eq. 37 starts; 1.5x the demo's speed limit, as the
  # default; they extrapolate the last setpoint for up to 0.5 s, riding through a stall of a
  # process on a loaded machine.
  "$lib/fake_hydraulics" --ros-args -p max_speed_m_s:=1.5 -p max_extrapolation_s:=0.5 \
    >"$out/demo_hydraulics.log" 2>&1 & pids+=($!)
  "$lib/shield_ik_node" --ros-args --params-file "$share/paper_machine.yaml" \
    --params-file "$share/demo_10x.yaml" >"$out/demo_node.log" 2>&1 & pids+=($!)
  # The node publishes the measured strokes at rest once it has feedback: all three connected.
  wait_for "$out/demo_record.log" 'first setpoint received'
  # fake_guidance starts the trajectory once the node subscribes, and exits at its end (5 s).
  "$lib/fake_guidance" --ros-args -p time_scale:=$scale.0 -p exit_at_end:=true \
    -p wait_for_subscribers:=1 >"$out/demo_guidance.log" 2>&1 || {
    echo "fake_guidance failed:" >&2; tail -n 5 "$out/demo_guidance.log" >&2; return 1; }
  sleep 0.6   # the last ticks at the final pose and one more diagnostics report (before stale)
  stop_all
  python -m shield_ik_ros.demo_report "$out/demo_setpoints.npz" "$out/demo.png" \
    --time-scale "$scale"
}

jump() {
  echo "== jump: target jump, unreachable target, recovery at the real limits (0.1 m/s, 0.02 m/s^2)"
  "$lib/fake_hydraulics" --ros-args -p initial_stroke_m:=0.6 -p max_extrapolation_s:=0.5 \
    >"$out/demo_jump_hydraulics.log" 2>&1 & pids+=($!)
  "$lib/shield_ik_node" --ros-args --params-file "$share/paper_machine.yaml" \
    >"$out/demo_jump_node.log" 2>&1 & pids+=($!)
  python -m shield_ik_ros.demo_jump "$out/demo_jump.npz" "$out/demo_jump.png" --record-only \
    >"$out/demo_jump.log" 2>&1 || {
    echo "demo_jump failed:" >&2; tail -n 5 "$out/demo_jump.log" >&2; return 1; }
  stop_all
  python -m shield_ik_ros.demo_jump "$out/demo_jump.npz" "$out/demo_jump.png" --from
}

ring() {
  # Tapered rings (taper 0.04 m, widest on the right, 270 deg): every ring turns the drive
  # 0.36 deg to the left. The node and fake_guidance get the same geometry.
  local rings=3 width=1.5 taper=0.04 widest=270.0 diameter=6.3
  # The cylinders start 0.1 m out (more than ring_build.clearance_m, 0.05 m): after a push of one
  # ring width every shoe can retract clear of the new ring's face.
  local start=0.1
  echo "== ring: $rings ring cycles on tapered rings (taper $taper m, widest side at $widest deg),"
  echo "  time-compressed (ROS_DOMAIN_ID=$ROS_DOMAIN_ID, logs in out/demo_ring_*.log)"
  echo "  Pushes at 0.25 m/s (real drives: 20-80 mm/min), retraction at 1 m/s, each segment"
  echo "  placed in 0.3 s; config/demo_10x.yaml's limits and config/demo_ring.yaml's build speeds."
  rm -f "$out/demo_ring.mcap"
  "$lib/record_bag" --ros-args -p output:="$out/demo_ring.mcap" \
    >"$out/demo_ring_record.log" 2>&1 & pids+=($!)
  "$lib/fake_hydraulics" --ros-args -p max_speed_m_s:=1.5 -p max_extrapolation_s:=0.5 \
    -p initial_stroke_m:=$start >"$out/demo_ring_hydraulics.log" 2>&1 & pids+=($!)
  "$lib/shield_ik_node" --ros-args --params-file "$share/paper_machine.yaml" \
    --params-file "$share/demo_10x.yaml" --params-file "$share/demo_ring.yaml" \
    -p ring.width_m:=$width -p ring.taper_m:=$taper -p ring.widest_angle_deg:=$widest \
    -p ring.outer_diameter_m:=$diameter >"$out/demo_ring_node.log" 2>&1 & pids+=($!)
  "$lib/fake_erector" --ros-args -p rings:=$rings -p place_time_s:=0.3 -p poll_period_s:=0.1 \
    -p timeout_s:=60.0 >"$out/demo_ring_erector.log" 2>&1 & local erector=$!; pids+=($!)
  # The node publishes the measured strokes at rest once it has feedback: all connected.
  wait_for "$out/demo_ring_record.log" 'first message on .*cylinder_setpoints'
  "$lib/fake_guidance" --ros-args -p mode:=ring_cycle -p ring_cycles:=$rings \
    -p ring_width_m:=$width -p ring_taper_m:=$taper -p ring_widest_angle_deg:=$widest \
    -p ring_outer_diameter_m:=$diameter -p start_advance_m:=$start -p push_speed_m_s:=0.25 \
    -p push_accel_m_s2:=0.25 -p rate_hz:=50.0 -p wait_for_subscribers:=1 \
    >"$out/demo_ring_guidance.log" 2>&1 & pids+=($!)
  # Until the erector has built every ring (it exits 0; 1 after a timeout), at most 300 s.
  wait_erector "$erector" "$out/demo_ring_erector.log" 300
  sleep 1.0   # at rest on the last ring: its last reports
  stop_all
  python -m shield_ik_ros.demo_ring "$out/demo_ring.mcap" "$out/demo_ring.png" \
    --copy "$root/docs/figures/ring_cycle.png"
}

drive() {
  # Ring 1 stands square to the DTA at chainage 1300 (in the clothoid before the 350 m curve),
  # 40 mm right of it and 30 mm below; the shield starts 0.1 m of stroke out of it.
  local rings=$drive_rings chainage=1300.0 right=0.04 up=-0.03 start=0.1
  # The guidance falls silent for 2 s in the middle of ring 5's push (ring 2's in a short run).
  local outage=$(( rings < 5 ? 2 : 5 ))
  # B's x in the ring at the retracted pose is 2.6 m: each push ends 1.62 m of stroke out (a
  # ring width and the clearance the build needs on the taper's widest side).
  local push_end=4.22
  local first
  first=$(python -m shield_ik_ros.demo_drive first-ring-pose --chainage $chainage \
    --right $right --up $up)
  echo "== drive: $rings rings along the demo drive from chainage $chainage, starting"
  echo "  $(python -c "print(round($right*1000), 'mm right,', round(-$up*1000), 'mm low')"); advance 0.2 m/s (time-compressed), guidance 10 Hz, targets 20 Hz"
  echo "  with 1 mm noise, ground drift, an outage in ring $outage (logs in $out/demo_drive_*.log)"
  rm -f "$out/demo_drive.mcap"
  "$lib/record_bag" --ros-args -p output:="$out/demo_drive.mcap" \
    >"$out/demo_drive_record.log" 2>&1 & pids+=($!)
  "$lib/fake_hydraulics" --ros-args -p max_speed_m_s:=1.5 -p max_extrapolation_s:=0.5 \
    -p initial_stroke_m:=$start >"$out/demo_drive_hydraulics.log" 2>&1 & pids+=($!)
  "$lib/shield_ik_node" --ros-args --params-file "$share/paper_machine.yaml" \
    --params-file "$share/demo_10x.yaml" --params-file "$share/demo_ring.yaml" \
    --params-file "$share/demo_drive.yaml" >"$out/demo_drive_node.log" 2>&1 & pids+=($!)
  "$lib/fake_tunnel" --ros-args -p first_ring_pose:="$first" -p initial_stroke_m:=$start \
    -p guidance_rate_hz:=10.0 -p outage_ring:=$outage -p outage_s:=2.0 \
    >"$out/demo_drive_tunnel.log" 2>&1 & pids+=($!)
  # Time-compressed 240x (0.2 m/s against 50 mm/min), the steering's timings and jump scale
  # with it: the guidance may be 1 s old, and after a stall the shield catches up with its
  # target at up to the 1 m/s limit for a moment, so a jump is 0.15 m beyond the advance.
  "$lib/shield_steering" --ros-args -p steering.first_ring_pose:="$first" \
    -p steering.max_guidance_jump_m:=0.15 -p steering.advance_speed_m_s:=0.2 -p steering.push_end_x_m:=$push_end \
    -p steering.guidance_timeout_s:=1.0 -p rate_hz:=20.0 -p diagnostics_period_s:=0.5 \
    >"$out/demo_drive_steering.log" 2>&1 & pids+=($!)
  wait_for "$out/demo_drive_record.log" 'first message on .*cylinder_setpoints'
  "$lib/fake_erector" --ros-args -p rings:=$rings -p place_time_s:=0.2 -p poll_period_s:=0.1 \
    -p timeout_s:=60.0 -p taper_rule:=aim -p ring_width_m:=1.5 -p ring_taper_m:=0.04 \
    -p ring_outer_diameter_m:=6.3 >"$out/demo_drive_erector.log" 2>&1 &
  local erector=$!; pids+=($!)
  wait_erector "$erector" "$out/demo_drive_erector.log" $(( rings * 60 + 60 ))
  sleep 1.0   # at rest on the last ring: its last reports
  stop_all
  python -m shield_ik_ros.demo_drive report "$out/demo_drive.mcap" "$out/demo_drive.png" \
    --json "$out/demo_drive.json" \
    $([ "$rings" = 20 ] && echo --copy "$root/docs/figures/drive.png")
}

for s in "${scenarios[@]}"; do
  "$s"
done
