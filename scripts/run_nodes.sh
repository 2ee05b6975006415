#!/usr/bin/env bash
# The suite without `ros2 launch` (what planning.launch.py starts): N posture generators and the
# planner, from the same installed entry points (the console scripts under
# ros2_ws/install/lib/<pkg>/ that `ros2 run` and `ros2 launch` start) and parameter files, until
# Ctrl-C (SIGINT/SIGTERM stop every node cleanly; the planner finishes its bags).
#
#   bash scripts/run_nodes.sh [num_generators]        # default 2
#
# Extra generators are named posture_generator_2, _3, ... and serve /posture_generator_<i>/...;
# they read a copy of config/params/posture_generator.yaml keyed by their name.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
bash "$ROOT/scripts/setup.sh" >/dev/null
# shellcheck source=/dev/null
source "$ROOT/env.sh"
cd "$ROOT"

count="${1:-2}"
case "$count" in
  ''|*[!0-9]*|0) echo "run_nodes: the number of generators must be a positive integer, not '$count'" >&2; exit 2 ;;
esac
params="$ROOT/config/params"
bin="$ROOT/ros2_ws/install/lib"
work="$(mktemp -d)"
pids=()
stop() {
  kill -INT "${pids[@]}" 2>/dev/null || true
  wait "${pids[@]}" 2>/dev/null || true
  rm -rf "$work"
}
trap stop INT TERM EXIT

"$bin/posture_generator/posture_generator_node" --ros-args \
  --params-file "$params/posture_generator.yaml" &
pids+=($!)
for i in $(seq 2 "$count"); do
  sed "s/^posture_generator:/posture_generator_$i:/" "$params/posture_generator.yaml" \
    > "$work/posture_generator_$i.yaml"
  "$bin/posture_generator/posture_generator_node" --ros-args \
    --params-file "$work/posture_generator_$i.yaml" -r "__node:=posture_generator_$i" &
  pids+=($!)
done
"$bin/contact_planner/contact_planner_node" --ros-args \
  --params-file "$params/contact_planner.yaml" &
pids+=($!)
echo "run_nodes: $count posture generator(s) and the planner (ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-0}); Ctrl-C stops them"
wait
