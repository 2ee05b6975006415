# Parameters of the contact planner node (ROS 2 parameter file):
#   python -m contact_planner.contact_planner_node --ros-args --params-file config/params/contact_planner.yaml
#   ros2 run contact_planner contact_planner_node --ros-args --params-file <this file>
#
# Relative directories are resolved against $CONTACT_PLANNING_ROOT (set by env.sh), else the
# repository the package runs from (a checkout or a colcon --symlink-install), else the current
# directory. Absolute paths are used as they are.
contact_planner:
  ros__parameters:
    # The posture generators' model directories (an inline system's model paths are refused
    # early when they leave them).
    model_dirs: ["config"]
    # Where <scenario>.yaml files are looked up; the scenario fills the request's missing fields.
    scenario_dirs: ["config/scenarios"]
    # SolvePosture services to call, e.g. ["/posture_generator/solve_posture",
    # "/posture_generator_2/solve_posture"]. Empty: every service of type
    # contact_planning_interfaces/srv/SolvePosture on the graph (looked up at each batch).
    posture_services: []
    # Time allowed to one SolvePosture call (s, 0.1..3600); then the request goes elsewhere.
    posture_call_timeout_s: 60.0
    # How long a batch waits for a first posture service (s, 0..600) before solver_error.
    posture_discovery_timeout_s: 10.0
    # Requests in flight per posture service (1..64; a generator solves one at a time).
    max_in_flight_per_service: 1
    # Largest request_json accepted (bytes, 1024..1e8); larger ones get REQUEST_TOO_LARGE.
    max_request_bytes: 4000000
    # Wall-time budget of a plan whose request gives no budgets.time_limit_s (s, 0.1..3600).
    default_time_limit_s: 300.0
    # Threads of the node's executor (2..64).
    executor_threads: 4
