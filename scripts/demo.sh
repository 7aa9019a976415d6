#!/usr/bin/env bash
# The README's main command: builds the workspace and runs two closed-loop scenarios, each
# guidance -> shield_ik_node -> fake_hydraulics -> joint_states -> shield_ik_node:
#   eq37  fake_guidance plays the paper's Eq. 37 run at 10x speed; summary + out/demo.png
#         (setpoints, measured strokes, following error);
#   jump  shield_ik_ros.demo_jump at the real limits: a 50 mm target jump, an unreachable
#         target (controlled stop) and a recovery 80 mm away; summary + out/demo_jump.png.
# `bash scripts/demo.sh` runs both (about 30 s after the build), `bash scripts/demo.sh jump` one.
# Ends by itself and stops every process it started.
set -eo pipefail
scenarios=("$@")
[ ${#scenarios[@]} -gt 0 ] || scenarios=(eq37 jump)
for s in "${scenarios[@]}"; do
  case "$s" in eq37|jump) ;; *) echo "usage: bash scripts/demo.sh [eq37] [jump]" >&2; exit 2 ;; esac
done
root="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck disable=SC1091
. "$root/scripts/env.sh"
cd "$root"
out="$root/out"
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

for s in "${scenarios[@]}"; do
  "$s"
done
