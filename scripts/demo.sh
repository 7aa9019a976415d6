#!/usr/bin/env bash
# The README's main command: builds the workspace, runs shield_ik_node with fake_guidance playing
# the paper's Eq. 37 run at 10x speed, records the setpoints, prints a summary and writes
# out/demo.png. Ends by itself (about 15 s) and stops every process it started.
set -eo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck disable=SC1091
. "$root/scripts/env.sh"
cd "$root"
scale=10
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

echo "shield_ik demo: Eq. 37 at ${scale}x (ROS_DOMAIN_ID=$ROS_DOMAIN_ID, logs in out/demo_*.log)"
echo "  Played ${scale}x faster, stroke speeds are ${scale}x and accelerations"
echo "  $((scale * scale))x the real run's; config/demo_10x.yaml raises the limits by the same"
echo "  factors (max_speed_m_s 0.1 -> 1.0, max_accel_m_s2 0.02 -> 2.0)."
"$lib/record_setpoints" --ros-args -p output:="$out/demo_setpoints.npz" \
  >"$out/demo_record.log" 2>&1 & pids+=($!)
"$lib/shield_ik_node" --ros-args --params-file "$share/paper_machine.yaml" \
  --params-file "$share/demo_10x.yaml" >"$out/demo_node.log" 2>&1 & pids+=($!)
# fake_guidance starts the trajectory once the node subscribes, and exits at its end (5 s).
"$lib/fake_guidance" --ros-args -p time_scale:=$scale.0 -p exit_at_end:=true \
  -p wait_for_subscribers:=1 >"$out/demo_guidance.log" 2>&1 || {
  echo "fake_guidance failed:" >&2; tail -n 5 "$out/demo_guidance.log" >&2; exit 1; }
sleep 0.6   # the last ticks at the final pose and one more diagnostics report (before stale)
stop_all
python -m shield_ik_ros.demo_report "$out/demo_setpoints.npz" "$out/demo.png" \
  --time-scale "$scale"
