"""Topic names, types and QoS of what the planner publishes (and so records) for a request.

The QoS dicts are in :func:`contact_planner.recording.qos.qos_profile_yaml`'s form; use
:func:`rclpy_qos` to turn one into an rclpy ``QoSProfile`` for a publisher.
"""
from __future__ import annotations

EVENTS = "/contact_planner/events"                  # std_msgs/msg/String (planner_event JSON)
PLAN = "/contact_planner/plan"                      # std_msgs/msg/String (plan JSON)
MARKERS = "/contact_planner/markers"                # visualization_msgs/msg/MarkerArray
JOINT_STATES = "/contact_planner/joint_states"      # sensor_msgs/msg/JointState
POSTURE_RESULTS = "/contact_planner/posture_results"  # std_msgs/msg/String (posture result JSON)
TRAJECTORIES = "/contact_planner/trajectories"      # trajectory_msgs/msg/JointTrajectory
MOTION_MARKERS = "/contact_planner/motion_markers"  # visualization_msgs/msg/MarkerArray

STRING = "std_msgs/msg/String"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
JOINT_STATE = "sensor_msgs/msg/JointState"
JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"

TYPES = {EVENTS: STRING, PLAN: STRING, MARKERS: MARKER_ARRAY, JOINT_STATES: JOINT_STATE,
         POSTURE_RESULTS: STRING, TRAJECTORIES: JOINT_TRAJECTORY, MOTION_MARKERS: MARKER_ARRAY}

# Suggested publisher QoS (the node's own constants win where they exist: record what you offer).
EVENTS_QOS = {"history": "keep_last", "depth": 1000, "reliability": "reliable",
              "durability": "volatile"}
PLAN_QOS = {"history": "keep_last", "depth": 1, "reliability": "reliable",
            "durability": "transient_local"}
MARKERS_QOS = {"history": "keep_last", "depth": 10, "reliability": "reliable",
               "durability": "volatile"}
JOINT_STATES_QOS = {"history": "keep_last", "depth": 10, "reliability": "reliable",
                    "durability": "volatile"}
POSTURE_RESULTS_QOS = {"history": "keep_last", "depth": 100, "reliability": "reliable",
                       "durability": "volatile"}
# every robot's trajectory of every transition of a plan, published at the plan's end
TRAJECTORIES_QOS = {"history": "keep_last", "depth": 100, "reliability": "reliable",
                    "durability": "volatile"}
MOTION_MARKERS_QOS = MARKERS_QOS
QOS = {TRAJECTORIES: TRAJECTORIES_QOS, MOTION_MARKERS: MOTION_MARKERS_QOS, EVENTS: EVENTS_QOS, PLAN: PLAN_QOS, MARKERS: MARKERS_QOS, JOINT_STATES: JOINT_STATES_QOS,
       POSTURE_RESULTS: POSTURE_RESULTS_QOS}


def rclpy_qos(spec):
    """An rclpy QoSProfile from a QoS dict of this module or a :class:`.qos.QosSpec`."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    get = spec.get if isinstance(spec, dict) else (lambda k, d=None: getattr(spec, k, d))
    history = {"keep_all": HistoryPolicy.KEEP_ALL}.get(get("history", "keep_last"),
                                                       HistoryPolicy.KEEP_LAST)
    reliability = {"best_effort": ReliabilityPolicy.BEST_EFFORT}.get(
        get("reliability", "reliable"), ReliabilityPolicy.RELIABLE)
    durability = {"transient_local": DurabilityPolicy.TRANSIENT_LOCAL}.get(
        get("durability", "volatile"), DurabilityPolicy.VOLATILE)
    depth = max(1, int(get("depth", 10) or 1))
    return QoSProfile(history=history, depth=depth, reliability=reliability,
                      durability=durability)
