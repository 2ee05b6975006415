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
    # Solved results kept by request (LRU, 0..100000; 0: none): the same request again
    # (request_id and motion aside) gets the posture solved for it, as the planner's lazy motions
    # send it (the child's request again, with its motion).
    result_cache_size: 256
    # Service and result topic; "~/" = under the node's name (/posture_generator/solve_posture).
    service_name: "~/solve_posture"
    solutions_topic: "~/solutions"
    # Requests that may wait behind the one being solved (0..1000, answered in order); a request
    # beyond is answered at once with error_code BUSY. A queued request's wait counts against its
    # caller's timeout; PlanMotion requests (~/plan_motion) wait in the same line. The health
    # service <service_name>/health lists them.
    max_queued_requests: 4
    # History depth of the services (10..100000): it must cover the largest burst of simultaneous
    # requests (rclpy's default, 10, dropped the rest of a burst unanswered).
    service_queue_depth: 100
    # Longest solve (s, 0.01..3600): a request's options.time_limit_s (default 10) above it is
    # clamped; the solver then stops with status time_limit.
    max_solve_time_s: 60.0
    # Problem-size caps (over a cap: PROBLEM_TOO_LARGE naming the quantity; nesting:
    # REQUEST_TOO_LARGE). See posture_generator/core/limits.py.
    max_json_depth: 32          # nesting of the request JSON (4..500)
    max_entities: 16            # entities of a scenario (1..10000)
    max_links: 500              # URDF links of all entities (1..1e6)
    max_joints: 200             # movable joints of all entities, a free-flyer counts one (1..1e5)
    max_contacts: 100           # candidate contacts of a scenario (1..1e5)
    max_collision_pairs: 10000  # collision pairs a solve may check, an upper bound (1..1e8)
