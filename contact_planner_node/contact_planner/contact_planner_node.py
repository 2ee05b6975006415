"""ROS 2 node ``contact_planner``: the PlanContacts service around the contact search core.

    python -m contact_planner.contact_planner_node \\
        --ros-args --params-file config/params/contact_planner.yaml
    ros2 run contact_planner contact_planner_node --ros-args --params-file ...

Interfaces (private names; with the default node name):
  /contact_planner/plan_contacts  contact_planning_interfaces/srv/PlanContacts
  /contact_planner/cancel         contact_planning_interfaces/srv/CancelPlan (by request_id;
                                  empty = every running or queued plan)
  /contact_planner/events         std_msgs/String, JSON (planner_event.schema.json), one per
                                  search step, reliable, volatile, depth 1000
  /contact_planner/plan           std_msgs/String, JSON (plan.schema.json), the final plan of
                                  every request, reliable, transient local, depth 1 (a late
                                  subscriber still gets the last plan)
  /contact_planner/posture_results std_msgs/String, every posture result received (JSON)
  /contact_planner/markers        visualization_msgs/MarkerArray, each solved posture and, at
                                  the end, each posture of the plan (frame `world`)
  /contact_planner/joint_states   sensor_msgs/JointState, one per robot, with the markers
  /contact_planner/trajectories   trajectory_msgs/JointTrajectory, at the end of a plan one per
                                  robot and transition (docs/contracts.md, "Motions")
  /contact_planner/motion_markers visualization_msgs/MarkerArray, the objects' paths along them

Recording (parameters record, recording_dir): one MCAP bag per request holding every message
above published for it (plan_output.py, recording/); the plan's ``recording.path`` says where.
recording_dir is checked at start-up; a plan whose bag cannot be written is answered as usual,
its ``recording`` ``{"path": null, "error": ...}``.

Every child posture is solved by a SolvePosture service (posture_client.py), never by the
library: the services listed in ``posture_services`` or, if it is empty, every SolvePosture
service on the graph, the children of one expansion in flight at once on as many services;
generators that stop answering their health service are left out (posture_health_*), and the
plan's ``solver_faults`` lists what went wrong.

PlanContacts response: ``success`` is True iff the request was valid and the search ran to a
status; the plan's ``status`` (goal_reached, no_plan, budget_exhausted, cancelled,
initial_infeasible, solver_error) says how it ended. ``success`` False: ``error_code`` as for
SolvePosture (INVALID_JSON, SCHEMA_VIOLATION, NOT_FINITE, UNKNOWN_SCENARIO, UNKNOWN_CONTACT,
UNKNOWN_ENTITY, UNKNOWN_SURFACE, UNKNOWN_LINK, SURFACE_REUSED, CONTRADICTORY_POSTURE,
PATH_NOT_ALLOWED, INVALID_MODEL, INVALID_SCENARIO, REQUEST_TOO_LARGE, PROBLEM_TOO_LARGE,
INTERNAL_ERROR), REQUEST_ID_IN_USE (a plan with that request_id is running or queued) or BUSY
(max_concurrent_plans are running and max_queued_plans are waiting: every request beyond is
answered so, none is left unanswered; the services keep a history of service_queue_depth
requests for a burst); ``message`` names the field, ``plan_json`` is empty.

Threads: plans run in worker threads of their own (planning_service.PlanQueue: at most
max_concurrent_plans at once, the next max_queued_plans waiting in order). The PlanContacts
callback is a coroutine that checks the request, queues it and awaits its plan, so it holds no
executor thread while the plan runs: the MultiThreadedExecutor stays free to complete posture
calls, serve CancelPlan and take further requests.

SIGINT / SIGTERM: running and queued plans are cancelled, their bags finished, the node exits
with status 0.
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
from rclpy.task import Future

from contact_planning_interfaces.srv import CancelPlan, PlanContacts
from posture_generator.core import RequestError
from posture_generator.core.limits import Limits
from posture_generator.posture_generator_node import (queue_depth_parameter, service_qos,
                                                     use_service_profiles)
from posture_generator.service_core import LIMIT_PARAMETERS, error_message, resolve_dirs

from .planning_service import (BUSY, DEFAULT_MAX_REQUEST_BYTES, DEFAULT_TIME_LIMIT_S,  # noqa: F401
                               PlanCaps, PlanJob, PlanningService, PlanQueue, response_of)
from .plan_output import PlanOutputs, RecordingSolver
from .posture_client import ServicePostureSolver

NODE_NAME = "contact_planner"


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
        self._declare_parameters()
        self.core = PlanningService(self.model_dirs, self.scenario_dirs, self._max_bytes,
                                    self._default_time_limit, self.limits, self.caps)
        self.stopping = threading.Event()
        self._group = ReentrantCallbackGroup()
        self.solver = ServicePostureSolver(self, self.posture_services, self._call_timeout,
                                           self._discovery_timeout, self._group,
                                           self._in_flight, self.stopping, self._quarantine,
                                           self._health_interval, self._health_timeout,
                                           self._queue_depth)
        self.plans = PlanQueue(self.max_concurrent_plans, self.max_queued_plans, self._run_job)
        # events, plan, posture results, markers, joint states; and the MCAP bag per request
        self.outputs = PlanOutputs(self, self.model_dirs, self.record, self.recording_dir)
        qos = service_qos(self._queue_depth)
        self._plan_service = self.create_service(PlanContacts, "~/plan_contacts", self._on_plan,
                                                 qos_profile=qos, callback_group=self._group)
        self._cancel_service = self.create_service(CancelPlan, "~/cancel", self._on_cancel,
                                                   qos_profile=qos, callback_group=self._group)
        if self._call_timeout <= self.caps.max_solve_time_s:
            self.get_logger().warning(
                f"posture_call_timeout_s ({self._call_timeout:g} s) is not above "
                f"max_solve_time_s ({self.caps.max_solve_time_s:g} s): a solve that uses its "
                "whole time limit will be taken for a dead generator")
        services = self.posture_services
        self.get_logger().info(
            f"serving {self._plan_service.service_name} and {self._cancel_service.service_name}; "
            f"posture services: {', '.join(services) if services else 'discovered by type'}; "
            f"scenarios {self.scenario_dirs}; {self.max_concurrent_plans} plans at once, "
            f"{self.max_queued_plans} queued")

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self):
        p = self.declare_parameter
        self.model_dirs = resolve_dirs(p("model_dirs", ["config"], _strings(
            "Model directories, as the posture generators' (an inline system's models are read "
            "from them, through the same path rules, to check the request before planning). "
            "Relative entries: against $CONTACT_PLANNING_ROOT, else the repository, else the "
            "cwd.")).value)
        self.scenario_dirs = resolve_dirs(p("scenario_dirs", ["config/scenarios"], _strings(
            "Directories searched for <scenario>.yaml (the scenario fills the request's "
            "missing fields); relative entries resolved as for model_dirs.")).value)
        p("posture_services", Parameter.Type.STRING_ARRAY, _strings(
            "SolvePosture services to use (e.g. ['/posture_generator/solve_posture']); "
            "unset or empty: every service of type contact_planning_interfaces/srv/SolvePosture "
            "on the graph, looked up while each batch runs."))
        try:
            self.posture_services = list(self.get_parameter("posture_services").value or [])
        except ParameterUninitializedException:
            self.posture_services = []
        self._call_timeout = p("posture_call_timeout_s", 75.0, _float(
            "Time allowed to one SolvePosture call from the moment it is sent (s); a service "
            "that exceeds it is left out of the batch, quarantined, and the request goes to "
            "another. Keep it above max_solve_time_s.", 0.1, 3600.0)).value
        self._discovery_timeout = p("posture_discovery_timeout_s", 10.0, _float(
            "How long a batch waits for a first posture service to appear (s) before the plan "
            "ends with solver_error.", 0.0, 600.0)).value
        self._quarantine = p("posture_quarantine_s", 30.0, _float(
            "How long a posture service that timed out, and offers no health service "
            "(<service>/health) that could clear it, is left out (s); an answer from it ends "
            "this earlier.", 0.0, 3600.0)).value
        self._health_interval = p("posture_health_interval_s", 1.0, _float(
            "How often a posture generator is asked for its health (<service>/health) while a "
            "call to it has run this long, or while it is suspect (s).", 0.05, 600.0)).value
        self._health_timeout = p("posture_health_timeout_s", 3.0, _float(
            "A generator that leaves a health request unanswered this long is suspect: its "
            "calls go to another generator and it gets no requests until it answers one "
            "(s).", 0.05, 600.0)).value
        self._queue_depth = queue_depth_parameter(self)
        self._in_flight = p("max_in_flight_per_service", 1, _int(
            "Requests sent to one posture service at a time, over all plans (1: a generator "
            "solves one at a time; more only queue there).", 1, 64)).value
        self._max_bytes = p("max_request_bytes", DEFAULT_MAX_REQUEST_BYTES, _int(
            "Largest request_json accepted (bytes); larger ones get REQUEST_TOO_LARGE.",
            1024, 100_000_000)).value
        self._default_time_limit = p("default_time_limit_s", DEFAULT_TIME_LIMIT_S, _float(
            "Wall-time budget of a plan whose request sets no budgets.time_limit_s (s).",
            0.1, 3600.0)).value
        defaults = PlanCaps()
        self.caps = PlanCaps(
            max_plan_time_s=p("max_plan_time_s", defaults.max_plan_time_s, _float(
                "Largest budgets.time_limit_s a plan may have (s); larger ones are clamped "
                "(the plan's message says so).", 0.1, 86400.0)).value,
            max_plan_nodes=p("max_plan_nodes", defaults.max_plan_nodes, _int(
                "Largest budgets.max_nodes (node expansions); larger or absent: this.",
                1, 100_000_000)).value,
            max_plan_postures=p("max_plan_postures", defaults.max_plan_postures, _int(
                "Largest budgets.max_postures (posture solves); larger or absent: this.",
                1, 1_000_000_000)).value,
            max_solve_time_s=p("max_solve_time_s", defaults.max_solve_time_s, _float(
                "Time limit of one posture solve sent to the generators (s): the request's "
                "solver_options.time_limit_s (default 10 s) is clamped to it.",
                0.01, 3600.0)).value)
        limit_defaults = Limits()
        self.limits = Limits(**{
            name: p(name, getattr(limit_defaults, name), _int(description, low, high)).value
            for name, description, low, high in LIMIT_PARAMETERS})
        self.max_concurrent_plans = p("max_concurrent_plans", 2, _int(
            "Plans run at once, each in a thread of its own (they share the posture "
            "generators).", 1, 64)).value
        self.max_queued_plans = p("max_queued_plans", 8, _int(
            "Plans waiting for a free slot, served in order; beyond: BUSY.", 0, 1000)).value
        self.record = bool(p("record", True, ParameterDescriptor(
            description="Write one MCAP bag per planning request (everything the planner "
            "publishes for it) into recording_dir; false: no bag.", read_only=True,
            type=ParameterType.PARAMETER_BOOL)).value)
        self.recording_dir = resolve_dirs([p("recording_dir", "recordings", ParameterDescriptor(
            description="Directory of the MCAP bags (<request_id>_<UTC time>.mcap); relative: "
            "resolved as for model_dirs.", read_only=True,
            type=ParameterType.PARAMETER_STRING)).value])[0]
        self.executor_threads = int(p("executor_threads", 4, _int(
            "Threads of the node's MultiThreadedExecutor (service callbacks, posture "
            "responses, CancelPlan); plans do not hold them.", 2, 64)).value)

    # ------------------------------------------------------------------ services
    async def _on_plan(self, request, response):
        """Check the request, queue it, await its plan (a coroutine: no thread is held)."""
        def answer(success, code, message, plan_json):
            response.success, response.error_code = success, code
            response.message, response.plan_json = message, plan_json
            return response

        try:
            self.plans.check_room()  # a full queue refuses a burst before parsing it
            problem, notes = self.core.prepare_with_notes(request.request_json)
            done = Future(executor=self.executor)
            done.add_done_callback(lambda _f: None)  # completing it wakes the executor
            waiting = self.plans.submit(PlanJob(problem, notes, on_done=done.set_result))
        except RequestError as exc:
            message = error_message(exc)
            self.get_logger().warning(f"plan request refused: {exc.code}: {message}")
            return answer(False, exc.code, message, "")
        except Exception as exc:
            self.get_logger().error(f"internal error preparing a plan: {exc!r}")
            return answer(False, "INTERNAL_ERROR", f"internal error: {type(exc).__name__}: {exc}",
                          "")
        self.get_logger().info(
            f"plan {problem.request_id}: {problem.scenario or 'inline system'}, strategy "
            f"{problem.strategy}, " + (f"queued behind {waiting} plan(s)" if waiting
                                       else "started"))
        plan = await done
        return answer(*response_of(plan))

    def _on_cancel(self, request, response):
        jobs = self.plans.cancel(request.request_id)
        response.success = bool(jobs)
        if jobs:
            response.message = f"cancelling {len(jobs)} plan(s)"
        else:
            ids = self.plans.request_ids()
            running = ", ".join(ids["running"] + ids["queued"]) or "none"
            response.message = (f"no running plan with request_id {request.request_id!r} "
                                f"(running or queued: {running})" if request.request_id
                                else "no plan is running")
        return response

    # ------------------------------------------------------------------ plans (worker threads)
    def _run_job(self, job: PlanJob) -> dict:
        """Run one plan; publish its events and plan. Called by PlanQueue, in its threads.
        Returns once the plan is published: after its drawings and motions, its bag finished
        (plan_output.PlanSession.plan)."""
        session = self.outputs.open(job.request_id)
        try:
            solver = self.solver.for_plan(lambda: job.token.is_set() or self.stopping.is_set())
            plan = self.core.run(job.problem, RecordingSolver(solver, session), session.event,
                                 lambda: job.token.is_set() or self.stopping.is_set(), job.notes)
            if solver.refusals and plan["status"] in ("initial_infeasible", "no_plan"):
                plan["message"] += f"; the posture generator refused: {solver.refusals[0]}"
            if solver.faults:
                plan["solver_faults"] = list(solver.faults)
            plan = session.plan(plan)
        finally:
            session.close()
        stats = plan["statistics"]
        self.get_logger().info(
            f"plan {job.request_id}: {plan['status']}, {len(plan['postures'])} postures, "
            f"{stats['postures_solved']} solved in {stats['wall_time_s']:.2f} s")
        return plan

    def stop(self):
        """Cancel running and queued plans, wake batches waiting for posture services, let
        the plan threads finish (their plans end cancelled)."""
        self.stopping.set()
        self.plans.stop(timeout=5.0)
        self.outputs.close_all()  # bags of plans that did not finish in time are finished too


def main(args=None) -> int:
    use_service_profiles()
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
