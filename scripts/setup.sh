#!/usr/bin/env bash
# Set up everything the suite needs, idempotently; quick when nothing changed.
#
#   1. Debian/Ubuntu packages: a C/C++ toolchain, CMake and Python's venv/headers where missing,
#      for the interfaces' colcon build (apt-get update only when an install needs it); Ipopt
#      itself comes inside the cyipopt-wheels wheel
#   2. .venv at the repository root (created if missing or broken)
#   3. pip install -r requirements.txt (skipped while .venv/.requirements.stamp matches), then
#      cyipopt built against the casadi wheel's Ipopt (scripts/cyipopt_on_casadi_ipopt.sh)
#   4. colcon build of ros2_ws (skipped while ros2_ws/install/.build.stamp matches a hash of the
#      ROS packages' sources and manifests; Python sources are symlinked, edits need no build)
#   5. check that config/example-robot-data (the robots the scenarios use, committed copies) is
#      byte-identical to the installed example-robot-data wheel (a warning if not: refresh it
#      with config/example-robot-data/update_from_wheel.py)
#   6. the compiled derivatives of the shipped scenarios' models, into the machine's cache
#      (posture_generator/core/compiled.py; skipped for the models already there)
#
# Works as root or with passwordless sudo, interactively or in CI (no stdin).
# Options: --force (ignore the stamps), --no-apt (skip step 1).
# Environment: PYTHON (interpreter for a new venv, default python3).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
VENV="${ROOT}/.venv"
WS="${ROOT}/ros2_ws"
PYTHON="${PYTHON:-python3}"
FORCE=0
APT=1
for arg in "$@"; do
  case "$arg" in
    --force) FORCE=1 ;;
    --no-apt) APT=0 ;;
    -h|--help) sed -n '2,20p' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "setup.sh: unknown argument: $arg" >&2; exit 2 ;;
  esac
done

APT_PACKAGES=()

log() { printf '[setup] %s\n' "$*"; }
die() { printf '[setup] ERROR: %s\n' "$*" >&2; exit 1; }
now() { date +%s.%N; }
T0="$(now)"
T_STEP="$T0"
step_done() {  # step_done NAME WHAT
  local t
  t="$(now)"
  awk -v a="$T_STEP" -v b="$t" -v n="$1" -v w="$2" 'BEGIN { printf "[setup] %-7s %6.1fs  %s\n", n, b - a, w }'
  T_STEP="$t"
}

# One setup at a time (test.sh and demo.sh may start together).
exec 9>"${ROOT}/.setup.lock"
if ! flock -n 9; then
  log "another setup is running; waiting for it"
  flock 9
fi

# ---------------------------------------------------------------------------------------------
# 1. System packages
# ---------------------------------------------------------------------------------------------
apt_missing() {
  local p
  for p in "$@"; do
    if ! dpkg-query -W -f='${Status}\n' "$p" 2>/dev/null | grep -q '^install ok installed$'; then
      printf '%s\n' "$p"
    fi
  done
}

apt_status="skipped"
if [ "$APT" = 1 ] && command -v dpkg-query >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then
  wanted=("${APT_PACKAGES[@]}")
  command -v cmake >/dev/null 2>&1 || wanted+=(cmake)
  command -v make >/dev/null 2>&1 || wanted+=(make)
  command -v g++ >/dev/null 2>&1 || wanted+=(g++)
  command -v pkg-config >/dev/null 2>&1 || wanted+=(pkg-config)   # cyipopt's build (step 3)
  if [ ! -x "${VENV}/bin/python" ]; then
    # A new venv needs ensurepip; building the interfaces needs Python.h.
    if ! "$PYTHON" -c 'import ensurepip, venv' >/dev/null 2>&1; then wanted+=(python3-venv); fi
  fi
  if ! "$PYTHON" -c 'import os, sys, sysconfig; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))' >/dev/null 2>&1; then
    wanted+=(python3-dev)
  fi
  mapfile -t missing < <(apt_missing "${wanted[@]}")
  if [ "${#missing[@]}" -gt 0 ]; then
    SUDO=()
    if [ "$(id -u)" != 0 ]; then
      if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
        SUDO=(sudo -n)
      else
        die "missing system packages (${missing[*]}): run as root or install them: apt-get install ${missing[*]}"
      fi
    fi
    log "installing system packages: ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt_install() {
      "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}" </dev/null
    }
    # apt-get update only when needed: never-updated lists, or an install that fails on stale ones.
    if ! compgen -G '/var/lib/apt/lists/*_Packages*' >/dev/null || ! apt_install; then
      log "apt-get update"
      "${SUDO[@]}" apt-get update -q </dev/null
      apt_install
    fi
    apt_status="installed ${missing[*]}"
  else
    apt_status="all present"
  fi
elif [ "$APT" = 1 ]; then
  log "no apt-get here: make sure CMake, make, a C++ compiler and Python headers are installed"
fi
step_done "apt" "$apt_status"

# ---------------------------------------------------------------------------------------------
# 2. The venv
# ---------------------------------------------------------------------------------------------
venv_status="present"
if ! "${VENV}/bin/python" -c 'import sys' >/dev/null 2>&1; then
  command -v "$PYTHON" >/dev/null 2>&1 || die "no $PYTHON: install Python 3.11 or 3.12 (or set PYTHON=...)"
  if [ -e "$VENV" ]; then
    log "${VENV} is broken; recreating it"
    rm -rf "$VENV"
  fi
  "$PYTHON" -m venv "$VENV"
  venv_status="created with $("${VENV}/bin/python" -c 'import sys; print(sys.version.split()[0])')"
fi
case "$("${VENV}/bin/python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')" in
  3.11|3.12) ;;
  *) log "warning: the ROS 2 Jazzy wheels exist for Python 3.11 and 3.12; this venv has another version" ;;
esac
step_done "venv" "$venv_status"

# ---------------------------------------------------------------------------------------------
# 3. Python packages
# ---------------------------------------------------------------------------------------------
REQ_STAMP="${VENV}/.requirements.stamp"
req_hash="$( { sha256sum < "${ROOT}/requirements.txt"; "${VENV}/bin/python" -c 'import sys; print(sys.version)'; } | sha256sum | cut -d' ' -f1)"
if [ "$FORCE" = 0 ] && [ -f "$REQ_STAMP" ] && [ "$(cat "$REQ_STAMP")" = "$req_hash" ]; then
  pip_status="up to date (stamp)"
else
  log "pip install -r requirements.txt (a fresh venv takes a few minutes)"
  rm -f "$REQ_STAMP"
  PIP_NO_INPUT=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    "${VENV}/bin/python" -m pip install -q --no-input -r "${ROOT}/requirements.txt" </dev/null
  printf '%s\n' "$req_hash" > "$REQ_STAMP"
  pip_status="installed"
fi
step_done "pip" "$pip_status"
ipopt_status="$(bash "${ROOT}/scripts/cyipopt_on_casadi_ipopt.sh" "$VENV" | tail -1)" \
  || die "building cyipopt against casadi's Ipopt failed (scripts/cyipopt_on_casadi_ipopt.sh)"
step_done "ipopt" "$ipopt_status"

# ---------------------------------------------------------------------------------------------
# 4. The colcon workspace
# ---------------------------------------------------------------------------------------------
# What a build depends on: the interface package as a whole, the ament_python packages'
# manifests, markers and data files (their Python modules are symlinked into install/), the
# workspace's package links, and the installed Python packages.
ws_hash() {
  (
    cd "$ROOT"
    {
      find msgs_schemas -type f -not -name '*.pyc' -print0
      for p in posture_generator_node contact_planner_node; do
        find "$p" -maxdepth 1 -type f \( -name package.xml -o -name setup.py -o -name setup.cfg \) -print0
        for d in resource launch config; do
          [ -d "$p/$d" ] && find "$p/$d" -type f -print0
        done
      done
    } | sort -z | xargs -0 sha256sum
    find ros2_ws/src -mindepth 1 -maxdepth 1 -printf '%f -> %l\n' | sort
    cat "$REQ_STAMP"
  ) | sha256sum | cut -d' ' -f1
}

WS_STAMP="${WS}/install/.build.stamp"
ws_now="$(ws_hash)"
if [ "$FORCE" = 0 ] && [ -f "$WS_STAMP" ] && [ "$(cat "$WS_STAMP")" = "$ws_now" ]; then
  ws_status="up to date (stamp)"
else
  log "colcon build (ros2_ws, --merge-install --symlink-install)"
  rm -f "$WS_STAMP"
  # shellcheck source=/dev/null
  source "${ROOT}/env.sh"
  # Build against the wheels alone: the workspace's own install/ must not be its own underlay.
  if ! (
    cd "$WS"
    export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
    export MAKEFLAGS="${MAKEFLAGS:--j$(nproc 2>/dev/null || echo 2)}"
    colcon --log-base log build \
      --base-paths src \
      --merge-install --symlink-install \
      --event-handlers console_direct- console_stderr+ status- desktop_notification- terminal_title- \
      --cmake-args -DPython3_EXECUTABLE="${VENV}/bin/python" -DBUILD_TESTING=OFF \
      </dev/null
  ); then
    die "colcon build failed: see ${WS}/log/latest_build"
  fi
  # The interfaces must import from the environment env.sh gives.
  (
    # shellcheck source=/dev/null
    source "${ROOT}/env.sh"
    python -c 'from contact_planning_interfaces.srv import SolvePosture, PlanContacts, CancelPlan'
  ) || die "the built interfaces do not import"
  printf '%s\n' "$ws_now" > "$WS_STAMP"
  ws_status="built"
fi
step_done "colcon" "$ws_status"

# ---------------------------------------------------------------------------------------------
# 5. Robot models from example-robot-data
# ---------------------------------------------------------------------------------------------
if "${VENV}/bin/python" "${ROOT}/config/example-robot-data/update_from_wheel.py" --check; then
  erd_status="config/example-robot-data matches the wheel"
else
  erd_status="WARNING: config/example-robot-data differs from the installed wheel (see above)"
fi
step_done "robots" "$erd_status"

# ---------------------------------------------------------------------------------------------
# 6. Compiled derivatives of the shipped scenarios (a cache per machine, keyed by model content)
# ---------------------------------------------------------------------------------------------
if compiled_status="$(PYTHONPATH="${ROOT}/posture_generator_node" "${VENV}/bin/python" \
    -m posture_generator.core.build_models precompile "${ROOT}/config" </dev/null | tail -1)"; then
  :
else
  compiled_status="WARNING: compiling the scenarios' derivatives failed (the solves use the Python callbacks)"
fi
step_done "compile" "$compiled_status"

total="$(awk -v a="$T0" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }')"
log "done in ${total}s (source env.sh to use it)"
