#!/usr/bin/env bash
# Run the test suite: set up (quick when done), then pytest on tests/. Extra arguments go to
# pytest (e.g. `bash scripts/test.sh -k posture -x`). Exits with pytest's exit code.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"

bash "${ROOT}/scripts/setup.sh"
# shellcheck source=/dev/null
source "${ROOT}/env.sh"
cd "$ROOT"

# Safety net for nodes started by tests: stay on this machine. Tests give each run its own
# ROS_DOMAIN_ID; this default only keeps a stray node off the domain others use.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 100 + 1 ))}"
export PYTHONUNBUFFERED=1

# --reruns: the integration tests talk over real DDS between processes, and discovery on a loaded
# 2-core machine occasionally loses a race (a first message sent before both sides matched, a
# replay that waits for a subscriber); a test that fails again on its second rerun is a failure.
exec python -m pytest tests \
  -p no:cacheprovider \
  --timeout=600 \
  --reruns 2 --reruns-delay 2 \
  -ra \
  --durations=15 \
  "$@"
