# Parameters of the posture generator node (ROS 2 parameter file):
#   python -m posture_generator.posture_generator_node --ros-args --params-file config/params/posture_generator.yaml
#   ros2 run posture_generator posture_generator_node --ros-args --params-file <this file>
# The key is the node's name: a node renamed with `-r __node:=posture_generator_2` does not read
# this section (planning.launch.py passes these values to every generator it starts by name).
#
# Relative directories are resolved against $CONTACT_PLANNING_ROOT (set by env.sh), else the
# repository the package runs from (a checkout or a colcon --symlink-install), else the current
# directory. Absolute paths are used as they are.
posture_generator:
  ros__parameters:
    # Model paths of scenarios and requests (URDF) are relative to these; nothing else is read.
    model_dirs: ["config"]
    # Where <scenario>.yaml files are looked up (first match wins).
    scenario_dirs: ["config/scenarios"]
    # Largest problem_json accepted (bytes); larger ones get REQUEST_TOO_LARGE. Range 1024..1e8.
    max_request_bytes: 1000000
    # Loaded systems kept for reuse (LRU; named scenarios by name, inline ones by content).
    cache_size: 8
    # Service and result topic; "~/" = under the node's name (/posture_generator/solve_posture).
    service_name: "~/solve_posture"
    solutions_topic: "~/solutions"
