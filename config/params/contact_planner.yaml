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
    # Time allowed to one SolvePosture call (s, 0.1..3600); then the request goes elsewhere and
    # the generator is suspect until it answers a health request. Keep it above max_solve_time_s.
    posture_call_timeout_s: 75.0
    # A generator with a call running this long, or suspect, is asked for its health
    # (<service>/health) this often (s, 0.05..600).
    posture_health_interval_s: 1.0
    # A generator that leaves a health request unanswered this long is suspect: its calls go to
    # another generator, and it gets no requests until it answers one (s, 0.05..600).
    posture_health_timeout_s: 3.0
    # A generator offering no health service is left out this long after a timeout (s, 0..3600).
    posture_quarantine_s: 30.0
    # How long a batch waits for a first posture service (s, 0..600) before solver_error.
    posture_discovery_timeout_s: 10.0
    # Requests in flight per posture service (1..64; a generator solves one at a time).
    max_in_flight_per_service: 1
    # Largest request_json accepted (bytes, 1024..1e8); larger ones get REQUEST_TOO_LARGE.
    max_request_bytes: 4000000
    # Wall-time budget of a plan whose request gives no budgets.time_limit_s (s, 0.1..3600).
    default_time_limit_s: 300.0
    # Threads of the node's executor (2..64): callbacks and posture responses; plans run in
    # threads of their own.
    executor_threads: 4
    # Plans run at once (1..64) and plans waiting in order for a slot (0..1000); beyond: BUSY.
    max_concurrent_plans: 2
    max_queued_plans: 8
    # History depth of plan_contacts and cancel (10..100000): it must cover the largest burst of
    # simultaneous requests (each is answered: a plan, or BUSY); also the depth of the clients
    # of the posture services.
    service_queue_depth: 100
    # Node-side caps on a request's budgets (larger ones are clamped, absent ones get the cap;
    # the time budget's default is default_time_limit_s).
    max_plan_time_s: 3600.0     # s, 0.1..86400
    max_plan_nodes: 100000      # node expansions, 1..1e8
    max_plan_postures: 1000000  # posture solves, 1..1e9
    # Time limit of one posture solve sent to the generators (s, 0.01..3600): the request's
    # solver_options.time_limit_s (default 10) is clamped to it.
    max_solve_time_s: 60.0
    # Problem-size caps, as the posture generator's (see posture_generator.yaml).
    max_json_depth: 32
    max_entities: 16
    max_links: 500
    max_joints: 200
    max_contacts: 100
    max_collision_pairs: 10000
    # One MCAP bag per planning request with everything the planner published for it
    # (events, plan, posture results, markers, joint states); false: no bag.
    record: true
    # Where the bags go (<request_id>_<UTC time>.mcap); relative: as for model_dirs. Checked at
    # start-up; a plan whose bag cannot be written is still answered (its recording.error says why).
    recording_dir: "recordings"
