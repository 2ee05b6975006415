#!/usr/bin/env bash
# Run the demo: set up (quick when done), then `python -m posture_generator.demo` with the
# arguments given here.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"

bash "${ROOT}/scripts/setup.sh"
# shellcheck source=/dev/null
source "${ROOT}/env.sh"
cd "$ROOT"

exec python -m posture_generator.demo "$@"
