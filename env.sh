# shellcheck shell=bash
# shellcheck disable=SC2317  # "return || exit" is for being sourced or run
# Environment of the suite: `source env.sh` (bash; from any directory; safe to source twice).
#
# Gives: the venv of scripts/setup.sh active; ROS 2 Jazzy from its PyPI wheels on the paths; the
# colcon workspace ros2_ws/install (merge install) sourced as colcon's own
# install/local_setup.bash does it (AMENT_PREFIX_PATH, CMAKE_PREFIX_PATH, LD_LIBRARY_PATH,
# PYTHONPATH with the ament_python packages' egg-info, COLCON_PREFIX_PATH); so that
#   python -c "from contact_planning_interfaces.srv import SolvePosture"
#   python -m posture_generator.posture_generator_node
#   ros2_ws/install/lib/posture_generator/posture_generator_node   (what `ros2 run` starts)
#   ros2 run <pkg> <executable>, ros2 launch contact_planner planning.launch.py  (with ros2cli)
# work. Run `bash scripts/setup.sh` first (it creates .venv and builds ros2_ws).

if [ -z "${BASH_VERSION:-}" ]; then
  echo "env.sh: source it from bash" >&2
  return 1 2>/dev/null || exit 1
fi

CONTACT_PLANNING_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd -P)"
export CONTACT_PLANNING_ROOT

_cp_venv="${CONTACT_PLANNING_ROOT}/.venv"
if [ ! -x "${_cp_venv}/bin/python" ]; then
  echo "env.sh: ${_cp_venv} does not exist yet: run 'bash scripts/setup.sh' first" >&2
  unset _cp_venv
  return 1 2>/dev/null || exit 1
fi

# _cp_path_prepend VAR DIR...: put DIRs (in the order given) at the front of the colon list VAR,
# removing earlier occurrences of them (so sourcing twice changes nothing).
_cp_path_prepend() {
  local var="$1" dir part kept
  shift
  local -a dirs=("$@") parts
  local IFS=':'
  read -r -a parts <<< "${!var:-}"
  kept=""
  for part in "${parts[@]}"; do
    [ -n "$part" ] || continue
    for dir in "${dirs[@]}"; do
      [ "$part" = "$dir" ] && continue 2
    done
    kept="${kept:+${kept}:}${part}"
  done
  local front=""
  for dir in "${dirs[@]}"; do
    front="${front:+${front}:}${dir}"
  done
  printf -v "$var" '%s' "${front}${kept:+:${kept}}"
  export "${var?}"
}

# The venv (its activate script deactivates a previous activation first).
# shellcheck disable=SC1091
source "${_cp_venv}/bin/activate"

# Python version of the venv (python3.11 on Debian 12, python3.12 on Ubuntu 24.04), read off
# its lib/ directory so that sourcing starts no interpreter.
_cp_pydir=""
for _cp_d in "${_cp_venv}"/lib/python3*; do
  [ -d "${_cp_d}/site-packages" ] && _cp_pydir="$(basename "${_cp_d}")"
done
_cp_site="${_cp_venv}/lib/${_cp_pydir}/site-packages"
_cp_install="${CONTACT_PLANNING_ROOT}/ros2_ws/install"

# colcon's own environment of the workspace, as `source install/local_setup.bash` gives it. The
# console scripts under install/lib/<pkg>/ (what `ros2 run` and `ros2 launch` start) look their
# package up with importlib.metadata; its egg-info lives in ros2_ws/build/<pkg>/, which only the
# packages' `pythonpath_develop` hooks put on PYTHONPATH. Missing before the first build
# (scripts/setup.sh sources this file to build). colcon's scripts do not run under `set -u`, which
# scripts sourcing this file may have on: it is switched off around them and restored.
if [ -f "${_cp_install}/local_setup.bash" ]; then
  _cp_flags="$-"
  set +u
  COLCON_CURRENT_PREFIX="${_cp_install}"
  # shellcheck disable=SC1091
  source "${_cp_install}/local_setup.bash"
  unset COLCON_CURRENT_PREFIX
  case "${_cp_flags}" in *u*) set -u ;; esac
fi

# Prefixes: the workspace first, then the ROS wheels installed in the venv.
_cp_path_prepend AMENT_PREFIX_PATH "${_cp_install}" "${_cp_venv}"
_cp_path_prepend CMAKE_PREFIX_PATH "${_cp_install}" "${_cp_venv}"

# Shared libraries: the workspace's interface libraries, the wheels' <venv>/lib and their
# site-packages/ros_*.libs (what the wheels' own bootstrapper would add by re-executing python;
# with them set here, _ROS_WHEELS_BOOTSTRAP_COMPLETE tells it to skip that re-exec).
_cp_libs=("${_cp_install}/lib" "${_cp_venv}/lib")
for _cp_d in "${_cp_site}"/ros_*.libs; do
  [ -d "${_cp_d}" ] && _cp_libs+=("${_cp_d}")
done
_cp_path_prepend LD_LIBRARY_PATH "${_cp_libs[@]}"
export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1

# Python: the workspace's generated interface modules (and the ament_python packages' develop
# links), then the two package source trees themselves, so that edits take effect at once and
# the packages import even before the first colcon build.
_cp_path_prepend PYTHONPATH \
  "${_cp_install}/lib/${_cp_pydir}/site-packages" \
  "${CONTACT_PLANNING_ROOT}/posture_generator_node" \
  "${CONTACT_PLANNING_ROOT}/contact_planner_node"

# ROS 2 settings that a sourced /opt/ros/jazzy/setup.bash would give; Fast DDS is the one RMW
# the wheels install. A value already set by the caller is kept.
export ROS_VERSION=2
export ROS_PYTHON_VERSION=3
export ROS_DISTRO="${ROS_DISTRO:-jazzy}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"

unset -f _cp_path_prepend
unset _cp_venv _cp_pydir _cp_site _cp_install _cp_libs _cp_d _cp_flags
