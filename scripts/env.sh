# Source this file: creates or reuses the project's environment, builds the workspace and
# sources it. With ROS 2 already sourced (ROS_DISTRO set, e.g. /opt/ros/jazzy) it uses that ROS
# and does not install the PyPI wheels.
# Variables: SHIELD_IK_VENV (default .venv), SHIELD_IK_SKIP_BUILD=1 to skip colcon build.
_shield_ik_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
_shield_ik_venv="${SHIELD_IK_VENV:-$_shield_ik_root/.venv}"
_shield_ik_python="${PYTHON:-python3}"

_shield_ik_fail() { echo "shield_ik env: $*" >&2; return 1; }

if [ ! -x "$_shield_ik_venv/bin/python" ]; then
  echo "shield_ik env: creating $_shield_ik_venv"
  if [ -n "${ROS_DISTRO:-}" ]; then
    # Sourced ROS: see its Python packages (rclpy, numpy from apt) from inside the venv.
    "$_shield_ik_python" -m venv --system-site-packages "$_shield_ik_venv" || _shield_ik_fail "venv failed" || return 1
  else
    "$_shield_ik_python" -m venv "$_shield_ik_venv" || _shield_ik_fail "venv failed" || return 1
  fi
fi
# Keep colcon from crawling the venv when someone runs a plain `colcon build` at the root.
touch "$_shield_ik_venv/COLCON_IGNORE"
# shellcheck disable=SC1091
. "$_shield_ik_venv/bin/activate"

# Install only when the requirement files changed since the last install.
_shield_ik_reqs=("$_shield_ik_root/requirements/runtime.txt" "$_shield_ik_root/requirements/dev.txt")
_shield_ik_constraints=()
if [ -z "${ROS_DISTRO:-}" ]; then
  _shield_ik_reqs+=("$_shield_ik_root/requirements/ros-pypi.txt")
  # Known versions of everything (tests and CI): a new upstream release cannot break main.
  # With a sourced ROS the apt packages (numpy, rclpy) are the versions, so none are forced.
  _shield_ik_reqs+=("$_shield_ik_root/requirements/constraints.txt")
  _shield_ik_constraints=(-c "$_shield_ik_root/requirements/constraints.txt")
fi
_shield_ik_stamp="$_shield_ik_venv/.shield_ik_requirements"
_shield_ik_want="$(cat "${_shield_ik_reqs[@]}" | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$_shield_ik_stamp" 2>/dev/null)" != "$_shield_ik_want" ]; then
  echo "shield_ik env: installing requirements (log: $_shield_ik_venv/pip.log)"
  _shield_ik_args=()
  for _f in "${_shield_ik_reqs[@]}"; do
    case "$_f" in */constraints.txt) ;; *) _shield_ik_args+=(-r "$_f") ;; esac
  done
  _shield_ik_args+=("${_shield_ik_constraints[@]}")
  if python -m pip install --disable-pip-version-check "${_shield_ik_args[@]}" >"$_shield_ik_venv/pip.log" 2>&1; then
    echo "$_shield_ik_want" > "$_shield_ik_stamp"
  else
    tail -n 20 "$_shield_ik_venv/pip.log" >&2
    _shield_ik_fail "pip install failed" || return 1
  fi
fi

# DDS stays on loopback; a domain id per run unless the caller chose one.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 90) + 10 ))}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"

if [ "${SHIELD_IK_SKIP_BUILD:-0}" != 1 ]; then
  echo "shield_ik env: colcon build (log: $_shield_ik_root/log/)"
  if ! (cd "$_shield_ik_root" && colcon build --base-paths src >"$_shield_ik_venv/colcon.log" 2>&1); then
    tail -n 30 "$_shield_ik_venv/colcon.log" >&2
    _shield_ik_fail "colcon build failed" || return 1
  fi
fi
if [ -f "$_shield_ik_root/install/setup.bash" ]; then
  # colcon's setup scripts read unset variables; relax nounset while sourcing.
  case $- in *u*) set +u; . "$_shield_ik_root/install/setup.bash"; set -u ;;
             *) . "$_shield_ik_root/install/setup.bash" ;; esac
fi
export SHIELD_IK_ROOT="$_shield_ik_root"
