"""ROS 2 node ``contact_planner``: the PlanContacts service around the contact search core.

    python -m contact_planner.contact_planner_node \\
        --ros-args --params-file config/params/contact_planner.yaml
    ros2 run contact_planner contact_planner_node --ros-args --params-file ...

Interfaces (private names; with the default node name):
  /contact_planner/plan_contacts  contact_planning_interfaces/srv/PlanContacts
  /contact_planner/cancel         contact_planning_interfaces/srv/CancelPlan (by request_id;
                                  empty = every running plan)
  /contact_planner/events         std_msgs/String, JSON (planner_event.schema.json), one per
                                  search step, reliable, volatile, depth 1000
  /contact_planner/plan           std_msgs/String, JSON (plan.schema.json), the final plan of
                                  every request, reliable, transient local, depth 1 (a late
                                  subscriber still gets the last plan)

Every child posture is solved by a SolvePosture service (posture_client.py), never by the
library: the services listed in ``posture_services`` or, if it is empty, every SolvePosture
service on the graph, several requests in flight at once when several services exist.

PlanContacts response: ``success`` is True iff the request was valid and the search ran to a
status; the plan's ``status`` (goal_reached, no_plan, budget_exhausted, cancelled,
initial_infeasible, solver_error) says how it ended. ``success`` False: ``error_code`` as for
SolvePosture (INVALID_JSON, SCHEMA_VIOLATION, NOT_FINITE, UNKNOWN_SCENARIO, UNKNOWN_CONTACT,
UNKNOWN_ENTITY, UNKNOWN_SURFACE, SURFACE_REUSED, PATH_NOT_ALLOWED, INVALID_MODEL,
REQUEST_TOO_LARGE, INTERNAL_ERROR; BUSY when executor_threads - 1 plans are already running),
``message`` names the field, ``plan_json`` is empty.

Threads: a MultiThreadedExecutor; the services and the posture clients share a reentrant
callback group, so a PlanContacts callback can wait for SolvePosture responses while CancelPlan
requests and other plans are served.

SIGINT / SIGTERM: running plans are cancelled, the node exits with status 0.
"""
from __future__ import annotations

import json
import sys
import threading

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from contact_planning_interfaces.srv import CancelPlan, PlanContacts
from posture_generator.core import RequestError
from posture_generator.service_core import resolve_dirs

from .planning_service import (DEFAULT_MAX_REQUEST_BYTES, DEFAULT_TIME_LIMIT_S, PlanningService,
                               response_of)
from .posture_client import ServicePostureSolver

NODE_NAME = "contact_planner"
BUSY = "BUSY"  # more concurrent plans than the executor has threads to spare
EVENTS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
PLAN_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _float(description, low, high):
    return ParameterDescriptor(description=description, read_only=True,
                               floating_point_range=[FloatingPointRange(from_value=low,
                                                                        to_value=high, step=0.0)])


def _int(description, low, high):
    return ParameterDescriptor(description=description, read_only=True,
                               integer_range=[IntegerRange(from_value=low, to_value=high, step=1)])


def _strings(description):
    return ParameterDescriptor(description=description, read_only=True,
                               type=ParameterType.PARAMETER_STRING_ARRAY)


class ContactPlannerNode(Node):
    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        p = self.declare_parameter
        model_dirs = p("model_dirs", ["config"], _strings(
            "Model directories, as the posture generators' (used to refuse an inline system's "
            "model paths early). Relative entries: against $CONTACT_PLANNING_ROOT, else the "
            "repository, else the cwd.")).value
        scenario_dirs = p("scenario_dirs", ["config/scenarios"], _strings(
            "Directories searched for <scenario>.yaml (the scenario fills the request's "
            "missing fields); relative entries resolved as for model_dirs.")).value
        p("posture_services", Parameter.Type.STRING_ARRAY, _strings(
            "SolvePosture services to use (e.g. ['/posture_generator/solve_posture']); "
            "unset or empty: every service of type contact_planning_interfaces/srv/SolvePosture "
            "on the graph, looked up at each batch."))
        try:
            services = list(self.get_parameter("posture_services").value or [])
        except ParameterUninitializedException:
            services = []
        call_timeout = p("posture_call_timeout_s", 60.0, _float(
            "Time allowed to one SolvePosture call from the moment it is sent (s); a service "
            "that exceeds it is left out of the batch and the request goes to another.",
            0.1, 3600.0)).value
        discovery_timeout = p("posture_discovery_timeout_s", 10.0, _float(
            "How long a batch waits for a first posture service to appear (s) before the plan "
            "ends with solver_error.", 0.0, 600.0)).value
        in_flight = p("max_in_flight_per_service", 1, _int(
            "Requests sent to one posture service at a time (1: a generator solves one at a "
            "time; more only queue there).", 1, 64)).value
        max_bytes = p("max_request_bytes", DEFAULT_MAX_REQUEST_BYTES, _int(
            "Largest request_json accepted (bytes); larger ones get REQUEST_TOO_LARGE.",
            1024, 100_000_000)).value
        time_limit = p("default_time_limit_s", DEFAULT_TIME_LIMIT_S, _float(
            "Wall-time budget of a plan whose request sets no budgets.time_limit_s (s).",
            0.1, 3600.0)).value
        threads = p("executor_threads", 4, _int(
            "Threads of the node's MultiThreadedExecutor: each running plan holds one, so at "
            "most executor_threads - 1 plans run at once (more get BUSY); the others complete "
            "the posture calls and serve CancelPlan.", 2, 64)).value
        self.executor_threads = int(threads)
        # each running plan holds an executor thread; one must stay free for the responses
        self.max_concurrent_plans = self.executor_threads - 1

        self.model_dirs = resolve_dirs(model_dirs)
        self.scenario_dirs = resolve_dirs(scenario_dirs)
        self.core = PlanningService(self.model_dirs, self.scenario_dirs, max_bytes, time_limit)
        self.stopping = threading.Event()
        self._group = ReentrantCallbackGroup()
        self.solver = ServicePostureSolver(self, services, call_timeout, discovery_timeout,
                                           self._group, in_flight, self.stopping)
        self._running: dict = {}  # request_id -> [threading.Event, ...]
        self._running_lock = threading.Lock()
        self._events = self.create_publisher(String, "~/events", EVENTS_QOS)
        self._plan = self.create_publisher(String, "~/plan", PLAN_QOS)
        self._plan_service = self.create_service(PlanContacts, "~/plan_contacts", self._on_plan,
                                                 callback_group=self._group)
        self._cancel_service = self.create_service(CancelPlan, "~/cancel", self._on_cancel,
                                                   callback_group=self._group)
        self.get_logger().info(
            f"serving {self._plan_service.service_name} and {self._cancel_service.service_name}; "
            f"posture services: {', '.join(services) if services else 'discovered by type'}; "
            f"scenarios {self.scenario_dirs}")

    # ------------------------------------------------------------------ services
    def _on_plan(self, request, response):
        def answer(success, code, message, plan_json):
            response.success, response.error_code = success, code
            response.message, response.plan_json = message, plan_json
            return response

        try:
            problem = self.core.prepare(request.request_json)
        except RequestError as exc:
            message = f"{exc.field}: {exc.message}" if exc.field else exc.message
            self.get_logger().warning(f"plan request refused: {exc.code}: {message}")
            return answer(False, exc.code, message, "")
        except Exception as exc:
            self.get_logger().error(f"internal error preparing a plan: {exc!r}")
            return answer(False, "INTERNAL_ERROR", f"internal error: {type(exc).__name__}: {exc}",
                          "")
        token = threading.Event()
        rid = problem.request_id
        with self._running_lock:
            running = sum(len(tokens) for tokens in self._running.values())
            if running >= self.max_concurrent_plans:
                return answer(False, BUSY, f"(root): {running} plans are running, the most this "
                              f"node runs at once ({self.max_concurrent_plans} = executor_threads"
                              " - 1); retry later", "")
            self._running.setdefault(rid, []).append(token)
        self.get_logger().info(
            f"plan {rid}: {problem.scenario or 'inline system'}, strategy {problem.strategy}")
        try:
            plan = self.core.run(problem, self.solver, self._publish_event,
                                 lambda: token.is_set() or self.stopping.is_set())
        finally:
            with self._running_lock:
                tokens = self._running.get(rid, [])
                if token in tokens:
                    tokens.remove(token)
                if not tokens:
                    self._running.pop(rid, None)
        self._publish(self._plan, json.dumps(plan, allow_nan=False))
        stats = plan["statistics"]
        self.get_logger().info(
            f"plan {rid}: {plan['status']}, {len(plan['postures'])} postures, "
            f"{stats['postures_solved']} solved in {stats['wall_time_s']:.2f} s")
        return answer(*response_of(plan))

    def _on_cancel(self, request, response):
        with self._running_lock:
            if request.request_id:
                tokens = list(self._running.get(request.request_id, []))
            else:
                tokens = [t for ts in self._running.values() for t in ts]
            running = sorted(self._running)
        for token in tokens:
            token.set()
        response.success = bool(tokens)
        if tokens:
            response.message = f"cancelling {len(tokens)} plan(s)"
        elif request.request_id:
            response.message = (f"no running plan with request_id {request.request_id!r} "
                                f"(running: {', '.join(running) or 'none'})")
        else:
            response.message = "no plan is running"
        return response

    # ------------------------------------------------------------------ topics
    def _publish_event(self, event):
        self._publish(self._events, json.dumps(event, allow_nan=False))

    def _publish(self, publisher, text):
        msg = String()
        msg.data = text
        try:
            publisher.publish(msg)
        except Exception as exc:  # the context is shutting down
            if not self.stopping.is_set():
                self.get_logger().error(f"publish on {publisher.topic_name} failed: {exc!r}")

    def stop(self):
        """Cancel running plans and wake batches waiting for posture services."""
        self.stopping.set()
        with self._running_lock:
            for tokens in self._running.values():
                for token in tokens:
                    token.set()


def main(args=None) -> int:
    rclpy.init(args=args)
    node = None
    executor = None
    code = 0
    try:
        node = ContactPlannerNode()
        if not rclpy.ok():  # a signal during start-up: stop before building the executor
            raise ExternalShutdownException()
        executor = MultiThreadedExecutor(num_threads=node.executor_threads)
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # SIGINT / SIGTERM: rclpy has shut the context down; a clean exit
    except Exception as exc:
        if rclpy.ok():  # bad parameters and the like: say so, exit non-zero
            code = 1
            if node is not None:
                node.get_logger().fatal(f"{type(exc).__name__}: {exc}")
            else:
                print(f"contact_planner_node: {type(exc).__name__}: {exc}", file=sys.stderr)
        # else: a signal shut the context down while rclpy built a wait set or the executor
        # (it raises RCLError then, not ExternalShutdownException): still a clean stop
    if node is not None:
        node.stop()
    if executor is not None:
        try:
            executor.shutdown(timeout_sec=5.0)
        except Exception:
            pass
    if node is not None:
        try:
            node.destroy_node()
        except Exception:
            pass
    rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
