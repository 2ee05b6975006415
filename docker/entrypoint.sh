#!/usr/bin/env bash
# The image's entry point: run a command in the suite's environment, the shell the README gives
# (`source env.sh` of the repository this script belongs to: the venv, the ROS 2 wheels and the
# colcon workspace as its install/local_setup.bash sets it up, which the installed console
# scripts need). Runs outside Docker just as well:
#   docker/entrypoint.sh ros2_ws/install/lib/posture_generator/posture_generator_node
#   docker/entrypoint.sh bash scripts/run_nodes.sh 2
# Without a command: an interactive bash in that environment. Commands run in the repository.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
# shellcheck source=/dev/null
source "$ROOT/env.sh"
cd "$ROOT"
if [ "$#" -eq 0 ]; then
  set -- bash
fi
exec "$@"
