#!/usr/bin/env bash
# Run the test suite: set up (quick when done), then pytest on tests/. Extra arguments go to
# pytest (e.g. `bash scripts/test.sh -k posture -x`, `bash scripts/test.sh tests/unit -q`).
# Exits with pytest's exit code.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"

bash "${ROOT}/scripts/setup.sh"
# shellcheck source=/dev/null
source "${ROOT}/env.sh"
cd "$ROOT"

# Nodes started by tests stay on this machine. The session's ROS_DOMAIN_ID is chosen by the
# tests themselves when pytest starts (tests/conftest.py, tests/support/ros_domain.py): a random
# ID among those whose DDS ports are safe, locked against other sessions of this suite and checked
# empty by a short discovery; pytest then exports it to everything it starts. Set
# CONTACT_PLANNING_TEST_DOMAIN_ID to impose one (it is checked the same way).
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export PYTHONUNBUFFERED=1

# --reruns: the integration tests talk over real DDS between processes, and discovery on a loaded
# 2-core machine occasionally loses a race (a first message sent before both sides matched, a
# replay that waits for a subscriber); a test that fails again on its second rerun is a failure.
# tests/ unless the arguments name test paths themselves (`bash scripts/test.sh tests/unit -x`).
paths=(tests)
for arg in "$@"; do
  case "$arg" in
    -*) ;;
    *) if [ -e "${arg%%::*}" ]; then paths=(); fi ;;
  esac
done
exec python -m pytest "${paths[@]}" \
  -p no:cacheprovider \
  --timeout=600 \
  --reruns 2 --reruns-delay 2 \
  -ra \
  --durations=15 \
  "$@"
