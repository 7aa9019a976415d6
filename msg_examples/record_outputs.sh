#!/usr/bin/env bash
# Records the output examples (recorded_*.yaml) from the real node: shield_ik_node with the
# default parameters, fake_guidance playing Eq. 37 at 10x, record_setpoints writing one message
# of each output type. Run from anywhere: bash msg_examples/record_outputs.sh
set -eo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck disable=SC1091
. "$root/scripts/env.sh"
out="$(mktemp -d)"
lib="$root/install/shield_ik_ros/lib/shield_ik_ros"
pids=()
trap 'for p in "${pids[@]}"; do kill -INT "$p" 2>/dev/null || true; done; wait; rm -rf "$out"' EXIT
"$lib/shield_ik_node" --ros-args -p limits.max_speed_m_s:=1.0 -p limits.max_accel_m_s2:=2.0 \
  >"$out/node.log" 2>&1 & pids+=($!)
"$lib/fake_guidance" --ros-args -p time_scale:=10.0 -p duration_s:=20.0 >"$out/guidance.log" 2>&1 &
pids+=($!)
"$lib/record_setpoints" --ros-args -p output:="$out/setpoints.npz" \
  -p examples_dir:="$root/msg_examples" -p stop_after_s:=4.0
ls -l "$root"/msg_examples/recorded_*.yaml
