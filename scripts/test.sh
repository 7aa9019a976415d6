#!/usr/bin/env bash
# The project's test command: sets up (or reuses) the environment, builds, runs every test.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -k jacobian`.
set -eo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck disable=SC1091
. "$root/scripts/env.sh"
cd "$root"
echo "shield_ik test: ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE"
# The test folders of pytest.ini that exist (a package may have none yet).
dirs=()
for d in src/shield_ik_core/test src/shield_ik_ros/test test; do [ -d "$d" ] && dirs+=("$d"); done
python -m pytest "${dirs[@]}" "$@"
