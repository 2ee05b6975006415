"""ROS 2 node ``posture_generator``: the SolvePosture service around the posture core.

    python -m posture_generator.posture_generator_node \\
        --ros-args --params-file config/params/posture_generator.yaml
    ros2 run posture_generator posture_generator_node --ros-args --params-file ...

Offers ``~/solve_posture`` (contact_planning_interfaces/srv/SolvePosture; with the default node
name: /posture_generator/solve_posture), ``~/plan_motion`` (contact_planning_interfaces/srv/
PlanMotion: the motion between two given postures, docs/contracts.md "Motions") and publishes every result on ``~/solutions``
(std_msgs/String, JSON; /posture_generator/solutions). Both names are private, so a second
instance started with ``-r __node:=posture_generator_2`` serves /posture_generator_2/solve_posture
(the ``service_name`` / ``solutions_topic`` parameters and ordinary remapping also work).

Response: ``success`` is True iff the request was valid and was solved to a status: the
posture result (msgs_schemas/schemas/posture_result.schema.json) is in ``result_json`` and its
``status`` says whether the posture is feasible (``solved``) or not (``unreachable``,
``infeasible``, ``not_found``, ``time_limit``, ``solver_error``; docs/contracts.md), and
``message`` why not. ``success`` False: the request was
refused; ``error_code`` is a stable code (INVALID_JSON, SCHEMA_VIOLATION, NOT_FINITE,
UNKNOWN_SCENARIO, UNKNOWN_ENTITY, UNKNOWN_SURFACE, UNKNOWN_CONTACT, UNKNOWN_JOINT, UNKNOWN_LINK,
SURFACE_REUSED, INVALID_MODEL, PATH_NOT_ALLOWED, INVALID_SCENARIO, REQUEST_TOO_LARGE,
PROBLEM_TOO_LARGE, CONTRADICTORY_POSTURE, INTERNAL_ERROR) and ``message`` starts with the
offending field. See service_core.py.

Parameters (all read once at start-up, hence read-only): model_dirs, scenario_dirs (relative
entries are resolved against $CONTACT_PLANNING_ROOT, else the repository the package runs from,
else the current directory), max_request_bytes, cache_size, service_name, solutions_topic;
the limits max_solve_time_s (options.time_limit_s is clamped to it), max_json_depth,
max_entities, max_links, max_joints, max_contacts, max_collision_pairs (see
core/limits.py).

One request is solved at a time (a SingleThreadedExecutor): a generator is one CPU's worth of
solving, and more generator processes are how the planner gets more (README, "Limits and
faults").

SIGINT / SIGTERM: rclpy shuts the context down, spin returns, the node exits with status 0.
"""
from __future__ import annotations

import collections
import sys
import time

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from contact_planning_interfaces.srv import PlanMotion, SolvePosture

from .core.limits import Limits
from .service_core import (DEFAULT_CACHE_SIZE, DEFAULT_MAX_REQUEST_BYTES,
                           DEFAULT_MAX_SOLVE_TIME_S, LIMIT_PARAMETERS, PostureService,
                           resolve_dirs)

NODE_NAME = "posture_generator"
SOLUTIONS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)


def _int(description, low, high):
    return ParameterDescriptor(description=description, read_only=True,
                               integer_range=[IntegerRange(from_value=low, to_value=high,
                                                           step=1)])


def declare_limits(node) -> Limits:
    """Declare the problem-size caps (LIMIT_PARAMETERS) on `node`; their values as Limits."""
    defaults = Limits()
    values = {name: node.declare_parameter(name, getattr(defaults, name),
                                           _int(description, low, high)).value
              for name, description, low, high in LIMIT_PARAMETERS}
    return Limits(**values)


def _string_array(description):
    return ParameterDescriptor(description=description, read_only=True,
                               type=ParameterType.PARAMETER_STRING_ARRAY)


class PostureGeneratorNode(Node):
    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        model_dirs = self.declare_parameter(
            "model_dirs", ["config"],
            _string_array("Directories that model paths (URDF) of scenarios and requests are "
                          "relative to; nothing outside them is ever read. Relative entries: "
                          "against $CONTACT_PLANNING_ROOT, else the repository, else the cwd.")
        ).value
        scenario_dirs = self.declare_parameter(
            "scenario_dirs", ["config/scenarios"],
            _string_array("Directories searched for <scenario>.yaml (first match wins); "
                          "relative entries resolved as for model_dirs.")
        ).value
        max_bytes = self.declare_parameter(
            "max_request_bytes", DEFAULT_MAX_REQUEST_BYTES,
            ParameterDescriptor(description="Largest problem_json accepted (bytes, UTF-8); "
                                "larger requests get REQUEST_TOO_LARGE.", read_only=True,
                                integer_range=[IntegerRange(from_value=1024,
                                                            to_value=100_000_000, step=1)])
        ).value
        cache_size = self.declare_parameter(
            "cache_size", DEFAULT_CACHE_SIZE,
            ParameterDescriptor(description="Number of loaded systems (scenarios and inline "
                                "systems, by content) kept for reuse (LRU).", read_only=True,
                                integer_range=[IntegerRange(from_value=1, to_value=1000,
                                                            step=1)])
        ).value
        service_name = self.declare_parameter(
            "service_name", "~/solve_posture",
            ParameterDescriptor(description="Name of the SolvePosture service ('~/' = under "
                                "the node's name).", read_only=True)
        ).value
        topic = self.declare_parameter(
            "solutions_topic", "~/solutions",
            ParameterDescriptor(description="Topic on which every result is published "
                                "(std_msgs/String, JSON).", read_only=True)
        ).value

        max_solve_time = self.declare_parameter(
            "max_solve_time_s", DEFAULT_MAX_SOLVE_TIME_S,
            ParameterDescriptor(description="Longest time one solve may take (s): a request's "
                                "options.time_limit_s (default 10 s) above it is clamped to it; "
                                "the solver then stops with status time_limit.", read_only=True,
                                floating_point_range=[FloatingPointRange(
                                    from_value=0.01, to_value=3600.0, step=0.0)])
        ).value
        self.limits = declare_limits(self)

        self.model_dirs = resolve_dirs(model_dirs)
        self.scenario_dirs = resolve_dirs(scenario_dirs)
        self.core = PostureService(self.model_dirs, self.scenario_dirs, max_bytes, cache_size,
                                   self.limits, max_solve_time)
        self._publisher = self.create_publisher(String, topic, SOLUTIONS_QOS)
        # Results are published after the response has gone out: the caller waits on the
        # response, the topic's subscribers do not. A guard condition hands the message to the
        # executor, which runs it once the service callback (and its send_response) is done.
        self._unpublished = collections.deque()
        self._publish_later = self.create_guard_condition(self._publish_pending)
        self._service = self.create_service(SolvePosture, service_name, self._on_request)
        # a motion between any two postures of a scenario (docs/contracts.md, "Motions")
        self._motion_service = self.create_service(PlanMotion, "~/plan_motion",
                                                   self._on_motion_request)
        self.get_logger().info(
            f"serving {self._service.service_name}, publishing {self._publisher.topic_name}; "
            f"models {self.model_dirs}, scenarios {self.scenario_dirs} "
            f"({', '.join(self.core.library.scenario_names()) or 'none found'})")

    @property
    def service_name(self) -> str:
        return self._service.service_name

    def _on_request(self, request, response):
        started = time.perf_counter()
        success, code, message, result_json = self.core.handle(request.problem_json)
        response.success = success
        response.error_code = code
        response.message = message
        response.result_json = result_json
        elapsed = time.perf_counter() - started
        if success:
            self.get_logger().debug(f"{message} in {elapsed:.3f} s")
            msg = String()
            msg.data = result_json
            self._unpublished.append(msg)
            self._publish_later.trigger()
        elif code == "INTERNAL_ERROR":
            self.get_logger().error(f"{code}: {message}")
        else:
            self.get_logger().warning(f"request refused: {code}: {message}")
        return response

    def _on_motion_request(self, request, response):
        success, code, message, motion_json = self.core.handle_motion(request.request_json)
        response.success, response.error_code = success, code
        response.message, response.motion_json = message, motion_json
        if not success:
            self.get_logger().warning(f"motion request refused: {code}: {message}")
        return response

    def _publish_pending(self):
        while self._unpublished:
            self._publisher.publish(self._unpublished.popleft())


def main(args=None) -> int:
    rclpy.init(args=args)
    node = None
    executor = SingleThreadedExecutor()
    try:
        node = PostureGeneratorNode()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # SIGINT / SIGTERM: rclpy has shut the context down; a clean exit
    except Exception as exc:  # bad parameters and the like: say so, exit non-zero
        if not rclpy.ok():
            # a signal shut the context down while spin was (re)building its wait set: rclpy
            # then raises RCLError instead of ExternalShutdownException; still a clean stop
            _shutdown(executor, node)
            return 0
        if node is not None:
            node.get_logger().fatal(f"{type(exc).__name__}: {exc}")
        else:
            print(f"posture_generator_node: {type(exc).__name__}: {exc}", file=sys.stderr)
        _shutdown(executor, node)
        return 1
    _shutdown(executor, node)
    return 0


def _shutdown(executor, node):
    try:
        executor.shutdown(timeout_sec=1.0)
    except Exception:
        pass
    if node is not None:
        try:
            node.destroy_node()
        except Exception:
            pass
    rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
