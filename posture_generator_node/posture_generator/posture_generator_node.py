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
PROBLEM_TOO_LARGE, CONTRADICTORY_POSTURE, INTERNAL_ERROR, or BUSY: see Admission) and
``message`` starts with the offending field. See service_core.py.

Parameters (all read once at start-up, hence read-only): model_dirs, scenario_dirs (relative
entries are resolved against $CONTACT_PLANNING_ROOT, else the repository the package runs from,
else the current directory), max_request_bytes, cache_size, result_cache_size, service_name,
solutions_topic, max_queued_requests, service_queue_depth; the limits max_solve_time_s
(options.time_limit_s is clamped to it), max_json_depth, max_entities, max_links, max_joints,
max_contacts, max_collision_pairs (see core/limits.py).

Admission: one request is solved at a time, by a solver thread (service_core.SolveQueue): a
generator is one CPU's worth of solving, and more generator processes are how the planner gets
more (README, "Limits and faults"). The service callback is a coroutine that hands the request
to that thread and awaits its outcome, so the executor takes every request as soon as it
arrives: up to ``max_queued_requests`` wait in order behind the one being solved, and any
request beyond is answered at once with ``success`` False and ``error_code`` BUSY (PlanMotion
requests wait in the same line, and are refused BUSY alike). The service's
history (``service_queue_depth``, KEEP_LAST) only has to hold the requests that arrive between
two takes of the executor; rclpy's default of 10 dropped requests of a burst unanswered.

Health: ``<service_name>/health`` (contact_planning_interfaces/srv/GeneratorHealth; with the
default name /posture_generator/solve_posture/health) says which request is being solved, for
how long, and which wait. The executor answers it while a solve runs, so an answer means the
process is alive: the planner asks it of a generator whose call runs long or timed out.

SIGINT / SIGTERM: rclpy shuts the context down, spin returns, the node exits with status 0.
"""
from __future__ import annotations

import collections
import os
import sys
import time
from pathlib import Path

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from rclpy.task import Future

from contact_planning_interfaces.srv import GeneratorHealth, PlanMotion, SolvePosture

from .core import RequestError
from .core.limits import Limits
from .service_core import (DEFAULT_CACHE_SIZE, DEFAULT_MAX_QUEUED_REQUESTS,
                           DEFAULT_MAX_REQUEST_BYTES, DEFAULT_MAX_SOLVE_TIME_S,
                           DEFAULT_SERVICE_QUEUE_DEPTH, LIMIT_PARAMETERS, RESULT_CACHE_SIZE,
                           PostureService, SolveQueue, error_message, resolve_dirs)

NODE_NAME = "posture_generator"
SOLUTIONS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)


def service_qos(depth: int) -> QoSProfile:
    """QoS of a service that takes bursts: rclpy's service default (reliable, volatile) with a
    history of `depth` requests instead of 10 (a request beyond the history is dropped by the
    middleware before the node sees it, and never answered)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth),
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def queue_depth_parameter(node, default: int = DEFAULT_SERVICE_QUEUE_DEPTH) -> int:
    """Declare `service_queue_depth` (both nodes declare it alike); its value."""
    return node.declare_parameter("service_queue_depth", default, _int(
        "History depth of the node's services (requests received and not yet taken by the "
        "executor, and responses not yet acknowledged): it must cover the largest burst of "
        "simultaneous requests; the executor takes each at once and answers BUSY beyond what "
        "the node holds.", 10, 100_000)).value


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
        result_cache_size = self.declare_parameter(
            "result_cache_size", RESULT_CACHE_SIZE,
            ParameterDescriptor(description="Solved results kept by request (LRU): the same "
                                "request again, request_id and motion aside, gets the posture "
                                "solved for it without a second solve, as the planner's lazy "
                                "motions send it. 0: every request is solved.", read_only=True,
                                integer_range=[IntegerRange(from_value=0, to_value=100_000,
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
        max_queued = self.declare_parameter(
            "max_queued_requests", DEFAULT_MAX_QUEUED_REQUESTS, _int(
                "Requests that may wait behind the one being solved (answered in order); a "
                "request beyond is answered at once with error_code BUSY. A queued request's wait "
                "counts against its caller's timeout.", 0, 1000)).value
        depth = queue_depth_parameter(self)
        self.limits = declare_limits(self)

        self.model_dirs = resolve_dirs(model_dirs)
        self.scenario_dirs = resolve_dirs(scenario_dirs)
        self.core = PostureService(self.model_dirs, self.scenario_dirs, max_bytes, cache_size,
                                   self.limits, max_solve_time, result_cache_size)
        self._publisher = self.create_publisher(String, topic, SOLUTIONS_QOS)
        # Results are published after the response has gone out: the caller waits on the
        # response, the topic's subscribers do not. A guard condition hands the message to the
        # executor, which runs it once the service callback (and its send_response) is done.
        self._unpublished = collections.deque()
        self._publish_later = self.create_guard_condition(self._publish_pending)
        self.solver = SolveQueue(self.core.handle, max_queued)
        # Reentrant: a request awaiting its solve must not keep the next ones (nor health
        # requests) from being taken, as the node's default mutually exclusive group would.
        group = ReentrantCallbackGroup()
        self._service = self.create_service(SolvePosture, service_name, self._on_request,
                                            qos_profile=service_qos(depth), callback_group=group)
        self._health = self.create_service(GeneratorHealth, f"{self._service.service_name}/health",
                                           self._on_health, qos_profile=service_qos(depth),
                                           callback_group=group)
        # a motion between any two postures of a scenario (docs/contracts.md, "Motions"); it
        # waits in the solver's line like a posture request (the core solves one at a time)
        self._motion_service = self.create_service(PlanMotion, "~/plan_motion",
                                                   self._on_motion_request,
                                                   qos_profile=service_qos(depth),
                                                   callback_group=group)
        self.get_logger().info(
            f"serving {self._service.service_name} (one solving, {max_queued} waiting, then "
            f"BUSY), {self._motion_service.service_name} and {self._health.service_name}, "
            f"publishing {self._publisher.topic_name}; "
            f"models {self.model_dirs}, scenarios {self.scenario_dirs} "
            f"({', '.join(self.core.library.scenario_names()) or 'none found'})")

    @property
    def service_name(self) -> str:
        return self._service.service_name

    async def _through_solver(self, text, handle=None):
        """Hand a request to the solver thread and await its outcome (success, error_code,
        message, json) (a coroutine: the executor goes on taking requests); BUSY at once when
        the node holds all it takes."""
        done = Future(executor=self.executor)
        done.add_done_callback(lambda _f: None)  # completing it wakes the executor
        try:
            self.solver.submit(text, done.set_result, handle)
        except RequestError as exc:
            return False, exc.code, error_message(exc), ""
        return await done

    async def _on_request(self, request, response):
        started = time.perf_counter()
        success, code, message, result_json = await self._through_solver(request.problem_json)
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

    def _on_health(self, _request, response):
        status = self.solver.status()
        response.solving, response.solving_for_s = status["solving"], status["solving_for_s"]
        response.queued, response.max_queued = status["queued"], status["max_queued"]
        response.answered, response.busy = status["answered"], status["busy"]
        return response

    async def _on_motion_request(self, request, response):
        success, code, message, motion_json = await self._through_solver(
            request.request_json, self.core.handle_motion)
        response.success, response.error_code = success, code
        response.message, response.motion_json = message, motion_json
        if not success:
            self.get_logger().warning(f"motion request refused: {code}: {message}")
        return response

    def _publish_pending(self):
        while self._unpublished:
            self._publisher.publish(self._unpublished.popleft())


SERVICE_PROFILES = Path(__file__).resolve().with_name("fastdds_service_profiles.xml")


def use_service_profiles() -> None:
    """Before rclpy.init: our Fast DDS profiles (fastdds_service_profiles.xml: a service waits up
    to 2 s, not 100 ms, for a new client's response reader before it answers), unless the user
    points FASTRTPS_DEFAULT_PROFILES_FILE at profiles of their own."""
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(SERVICE_PROFILES))


def main(args=None) -> int:
    use_service_profiles()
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
    if node is not None:
        node.solver.stop(timeout=0.0)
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
