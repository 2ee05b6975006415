"""What the PlanContacts service does, without ROS: request JSON in, plan JSON out.

    service = PlanningService(model_dirs, scenario_dirs, max_request_bytes, default_time_limit_s,
                              limits, caps)
    problem = service.prepare(request_json)            # RequestError on bad input
    plan = service.run(problem, solver, events, cancel)  # the plan dict (always; see below)
    queue = PlanQueue(max_running, max_queued, run)     # plans in threads of their own

Request (msgs_schemas/schemas/plan_contacts_request.schema.json): ``scenario`` (a name) or
``system`` (an inline scenario), and optionally ``initial_posture``, ``final_posture``, ``goal``
({object, position, tolerance, quaternion}), ``strategy`` (greedy | optimal), ``weights``
({object_distance, torque}), ``n_min``, ``final_match`` (exact | superset), ``budgets``
({max_nodes, max_postures, time_limit_s}), ``solver_options`` (the posture requests' options),
``motions`` (default true: a motion for every transition, see docs/contracts.md "Motions"),
``motion_options`` and ``request_id``. Whatever is missing comes from the scenario; ``{"scenario":
"seed_s2_two_platforms", "strategy": "greedy"}`` is complete. Without a time budget the
service's ``default_time_limit_s`` applies; without a request_id one is generated.

Checks (``prepare``), each refusal naming the field: size, strict JSON, nesting depth, finite
numbers, the schema, magnitudes (limits.check_values; budgets excepted); the scenario (named,
or inline: its schema), its entity and contact counts, every model read through the
ModelLibrary's path rules and scanned as URDF (INVALID_MODEL, PATH_NOT_ALLOWED), links, joints
and collision pairs (PROBLEM_TOO_LARGE), surfaces on known entities and links, contacts
between known surfaces; the initial and final postures (UNKNOWN_CONTACT, SURFACE_REUSED,
CONTRADICTORY_POSTURE: a contact whose surfaces cannot meet, see
posture_generator/core/limits.py); no candidate contact on one rigid body (INVALID_SCENARIO,
as the posture generator would answer); the goal object (UNKNOWN_ENTITY).

Caps (:class:`PlanCaps`, node parameters): the plan's budgets are clamped to max_plan_time_s,
max_plan_nodes and max_plan_postures (absent budgets become the caps, except the time budget,
whose default is default_time_limit_s), and every posture request's options.time_limit_s to
max_solve_time_s. A clamp is noted at the end of the plan's message.

Response semantics (the node's PlanContacts response): ``success`` is True iff the request was
valid and the search ran to a status; the plan's ``status`` then says how it ended
(goal_reached, no_plan, budget_exhausted, cancelled, initial_infeasible, solver_error).
``success`` False: the request was refused (``error_code`` as for SolvePosture, message
``"<field>: <what>"``) or the planner failed (INTERNAL_ERROR; a plan with status
``internal_error`` and a ``finished`` event are still emitted so that listeners do not wait).
"""
from __future__ import annotations

import collections
import json
import logging
import threading
import time
import traceback
import uuid
from dataclasses import dataclass, field
from typing import Callable, Optional

from posture_generator.core import ModelLibrary, RequestError
from posture_generator.core import errors
from posture_generator.core.generator import DEFAULT_OPTIONS
from posture_generator.core.limits import Limits, check_values, scan_scenario
from posture_generator.core.schemas import validate
from posture_generator.service_core import parse_json_request

from .core import search
from .core.postures import invalid_reason
from .core.run import empty_statistics
from .core.problem import DEFAULT_RETRY_OPTIONS, PlanningProblem, ProblemError

DEFAULT_MAX_REQUEST_BYTES = 4_000_000
DEFAULT_TIME_LIMIT_S = 300.0
MAX_REQUEST_ID = 150  # posture request ids are "<request_id>/<n>", at most 200 characters
INTERNAL_ERROR_STATUS = "internal_error"

REQUEST_ID_IN_USE = "REQUEST_ID_IN_USE"  # a plan with this request_id is running or queued
BUSY = "BUSY"  # the plan queue is full

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlanCaps:
    """Node-side caps on a plan (see the module docstring)."""

    max_plan_time_s: float = 3600.0
    max_plan_nodes: int = 100_000
    max_plan_postures: int = 1_000_000
    max_solve_time_s: float = 60.0


class PlanningService:
    def __init__(self, model_dirs, scenario_dirs, max_request_bytes=DEFAULT_MAX_REQUEST_BYTES,
                 default_time_limit_s=DEFAULT_TIME_LIMIT_S, limits: Optional[Limits] = None,
                 caps: Optional[PlanCaps] = None):
        self.library = ModelLibrary(model_dirs=list(model_dirs), scenario_dirs=list(scenario_dirs))
        self.max_request_bytes = int(max_request_bytes)
        self.limits = limits or Limits()
        self.caps = caps or PlanCaps()
        self.default_time_limit_s = min(float(default_time_limit_s), self.caps.max_plan_time_s)

    # ------------------------------------------------------------------ request -> problem
    def prepare(self, request_json) -> PlanningProblem:
        """Parse, validate and complete a request; raises RequestError naming the field."""
        return self.prepare_with_notes(request_json)[0]

    def prepare_with_notes(self, request_json):
        """(PlanningProblem, notes): notes say which budgets or limits were clamped."""
        request = parse_json_request(request_json, self.max_request_bytes, field="request_json",
                                     max_depth=self.limits.max_json_depth)
        validate(request, "plan_contacts_request")
        check_values(request, skip=("budgets",))
        if "system" in request:
            scenario = request["system"]
            validate(scenario, "scenario", where="system")
            prefix = "system/"
        else:
            scenario = self.library.load_scenario(request["scenario"])
            prefix = ""
        # every model read (path rules) and scanned as URDF; sizes; surfaces and contacts
        shape = scan_scenario(scenario, self.library, self.limits, prefix)

        problem = {"contacts": scenario["contacts"]}
        if "system" in request:
            problem["system"] = scenario
        else:
            problem["scenario"] = request["scenario"]
        for key in ("initial_posture", "final_posture"):
            value = request.get(key, scenario.get(key))
            if value is None:
                raise RequestError(errors.SCHEMA_VIOLATION, key,
                                   "missing: neither the request nor the scenario gives it")
            where = key if key in request else prefix + key
            self._check_posture(scenario, value, where)
            shape.check_posture(scenario, value, where)
            problem[key] = list(value)
        # a candidate contact on one rigid body: the posture generators refuse such a
        # scenario (INVALID_SCENARIO), so say it now rather than at the first solve
        for cid, reason in shape.same_body_contacts(scenario):
            raise RequestError(errors.INVALID_SCENARIO, f"{prefix}contacts/{cid}",
                               f"candidate contact {cid!r} can never be made: {reason}")
        goal = request.get("goal", scenario.get("goal"))
        if goal is not None:
            entity = scenario["entities"].get(goal["object"])
            where = "goal/object" if "goal" in request else prefix + "goal/object"
            if entity is None:
                raise RequestError(errors.UNKNOWN_ENTITY, where,
                                   f"unknown entity {goal['object']!r} "
                                   f"(known: {', '.join(scenario['entities'])})")
            if entity["kind"] not in ("object", "floating_robot"):
                raise RequestError(errors.UNKNOWN_ENTITY, where,
                                   f"entity {goal['object']!r} is a {entity['kind']}: "
                                   "only objects and floating robots move")
            problem["goal"] = goal
        weights = {**(scenario.get("weights") or {}), **(request.get("weights") or {})}
        problem["weights"] = {k: weights[k] for k in ("object_distance", "torque", "contact_change")
                              if k in weights}
        problem["budgets"], notes = self._budgets(request.get("budgets") or {})
        problem["options"], more = self._solver_options(
            {**(scenario.get("solver_options") or {}), **(request.get("solver_options") or {})})
        notes += more
        if "retry_options" in request and request["retry_options"] is None:
            problem["retry_options"] = None
        else:
            asked = request.get("retry_options") or {}
            problem["retry_options"], more = self._solver_options(
                {**DEFAULT_RETRY_OPTIONS, **asked}, "retry_options")
            notes += more if "time_limit_s" in asked else []   # the default's cap is no news
        problem["initial_locations"] = self._initial_locations(request, scenario,
                                                               problem["initial_posture"])
        for key in ("final_match", "keep_contacts", "motions"):   # the scenario's, unless the request's
            if key in scenario:
                problem[key] = scenario[key]
        for key in ("strategy", "n_min", "final_match", "keep_contacts", "motions",
                    "motion_options", "place_final_contacts"):
            if key in request:
                problem[key] = request[key]
        problem["request_id"] = request.get("request_id") or uuid.uuid4().hex[:12]
        try:
            return PlanningProblem.from_dict(problem), notes
        except ProblemError as exc:
            raise RequestError(errors.SCHEMA_VIOLATION, exc.field.replace(".", "/"),
                               exc.message) from None

    def _budgets(self, asked: dict):
        """The request's budgets clamped to the caps; absent ones get the cap (time: the
        default time limit). Returns (budgets, notes about clamped values)."""
        caps, notes = self.caps, []
        budgets = dict(asked)
        for key, cap, default, param in (
                ("time_limit_s", caps.max_plan_time_s, self.default_time_limit_s,
                 "max_plan_time_s"),
                ("max_nodes", caps.max_plan_nodes, caps.max_plan_nodes, "max_plan_nodes"),
                ("max_postures", caps.max_plan_postures, caps.max_plan_postures,
                 "max_plan_postures")):
            value = budgets.get(key)
            if value is None:
                budgets[key] = default
            elif value > cap:
                budgets[key] = cap
                notes.append(f"budgets/{key} {value:g} clamped to {param} = {cap:g}")
        return budgets, notes

    @staticmethod
    def _initial_locations(request, scenario, initial_posture) -> dict:
        """Where the initial posture's contacts are: the scenario's initial_locations of the
        contacts in the initial posture, overridden by the request's (which must be in it)."""
        locations = {cid: loc for cid, loc in (scenario.get("initial_locations") or {}).items()
                     if cid in initial_posture}
        for cid, loc in (request.get("initial_locations") or {}).items():
            if cid not in initial_posture:
                raise RequestError(errors.UNKNOWN_CONTACT, f"initial_locations/{cid}",
                                   f"contact {cid!r} is not in the initial posture "
                                   f"{sorted(initial_posture)}")
            locations[cid] = loc
        return locations

    def _solver_options(self, asked: dict, field_name: str = "solver_options"):
        """The posture requests' options, their time limit capped at max_solve_time_s (it is
        always sent, so that every generator applies the same one)."""
        options, notes = dict(asked), []
        cap = self.caps.max_solve_time_s
        value = options.get("time_limit_s")
        if value is None:
            options["time_limit_s"] = min(float(DEFAULT_OPTIONS["time_limit_s"]), cap)
        elif value > cap:
            options["time_limit_s"] = cap
            notes.append(f"{field_name}/time_limit_s {value:g} clamped to "
                         f"max_solve_time_s = {cap:g}")
        return options, notes

    @staticmethod
    def _check_posture(scenario, ids, where) -> None:
        contacts = {cid: tuple(c["surfaces"]) for cid, c in scenario["contacts"].items()}
        for index, cid in enumerate(ids):
            if cid not in contacts:
                raise RequestError(errors.UNKNOWN_CONTACT, f"{where}/{index}",
                                   f"unknown contact {cid!r} (known: {', '.join(contacts)})")
        reason = invalid_reason(ids, contacts)
        if reason:
            raise RequestError(errors.SURFACE_REUSED, where, reason)

    # ------------------------------------------------------------------ search
    def run(self, problem: PlanningProblem, solver, events=None, cancel=None,
            notes=()) -> dict:
        """Run the search. Always returns a plan dict and always ends the events with
        ``finished``: an unexpected exception gives a plan with status ``internal_error``.
        ``notes`` (clamped budgets and the like) are appended to the plan's message."""
        last = {"seq": -1}
        started = time.monotonic()

        def emit(event):
            last["seq"] = event.get("seq", last["seq"])
            if events is not None:
                events(event)

        try:
            plan = search.plan(problem, solver, emit, cancel)
        except Exception as exc:
            _log.error("planner failure:\n%s", traceback.format_exc())
            wall = time.monotonic() - started
            statistics = empty_statistics()
            statistics["wall_time_s"] = wall
            message = f"internal error: {type(exc).__name__}: {exc}"
            if events is not None:
                events({"kind": "finished", "request_id": problem.request_id,
                        "seq": last["seq"] + 1, "time_s": wall,
                        "status": INTERNAL_ERROR_STATUS, "statistics": dict(statistics)})
            plan = {"status": INTERNAL_ERROR_STATUS, "strategy": problem.strategy,
                    "request_id": problem.request_id, "postures": [],
                    "statistics": statistics, "message": message}
        plan["scenario"] = problem.scenario if problem.scenario is not None \
            else str(problem.system.get("name", "inline"))
        if notes:
            plan["message"] = f"{plan['message']} ({'; '.join(notes)})"
        return plan

    # ------------------------------------------------------------------ all in one
    def handle(self, request_json, solver, events=None, cancel=None):
        """(success, error_code, message, plan_json) as the PlanContacts response."""
        try:
            problem = self.prepare(request_json)
        except RequestError as exc:
            return False, exc.code, f"{exc.field}: {exc.message}" if exc.field else exc.message, ""
        except Exception as exc:
            _log.error("internal error preparing a plan request:\n%s", traceback.format_exc())
            return False, errors.INTERNAL_ERROR, f"internal error: {type(exc).__name__}: {exc}", ""
        plan = self.run(problem, solver, events, cancel)
        return response_of(plan)


# --------------------------------------------------------------------------------------------
# Plans in threads of their own: at most max_running at once, the next max_queued waiting
# --------------------------------------------------------------------------------------------
@dataclass(eq=False)
class PlanJob:
    problem: PlanningProblem
    notes: list = field(default_factory=list)
    on_done: Optional[Callable[[dict], None]] = None  # called with the plan, in any thread
    token: threading.Event = field(default_factory=threading.Event)  # set = cancel
    state: str = "queued"  # queued | running | done

    @property
    def request_id(self) -> str:
        return self.problem.request_id


class PlanQueue:
    """First come, first served. ``run_job(job) -> plan`` runs in a worker thread; a queued job
    that is cancelled is run at once in a thread of its own (with its token set the search
    stops before any solve, so this is immediate) instead of waiting for a free worker.

    A request_id names one plan at a time: while a plan with that id is queued or running,
    another is refused (REQUEST_ID_IN_USE), so events, plans and CancelPlan stay unambiguous.
    """

    def __init__(self, max_running: int, max_queued: int, run_job: Callable[[PlanJob], dict]):
        self.max_running = max(1, int(max_running))
        self.max_queued = max(0, int(max_queued))
        self._run_job = run_job
        self._queue: collections.deque = collections.deque()
        self._running: list = []
        self._cond = threading.Condition()
        self._stopping = False
        self._cancelled_threads: list = []  # queued plans cancelled, being answered
        self._workers = [threading.Thread(target=self._work, name=f"plan-worker-{i}",
                                          daemon=True) for i in range(self.max_running)]
        for worker in self._workers:
            worker.start()

    def submit(self, job: PlanJob) -> int:
        """Queue a job; RequestError BUSY or REQUEST_ID_IN_USE when it cannot be taken. Returns
        how many plans wait before it (0: it starts at once)."""
        with self._cond:
            if self._stopping:
                raise RequestError(BUSY, "(root)", "the planner is shutting down")
            if any(j.request_id == job.request_id for j in self._running + list(self._queue)):
                raise RequestError(REQUEST_ID_IN_USE, "request_id",
                                   f"a plan with request_id {job.request_id!r} is already "
                                   "running or queued")
            self._check_room()
            self._queue.append(job)
            self._cond.notify()
            free = self.max_running - len(self._running)
            return max(0, len(self._queue) - free)

    def check_room(self) -> None:
        """RequestError BUSY if a new plan would be refused now (a cheap check made before a
        request is parsed, so that a burst is refused quickly)."""
        with self._cond:
            self._check_room()

    def _check_room(self):
        free = self.max_running - len(self._running)
        if len(self._queue) >= self.max_queued + max(0, free):
            raise RequestError(BUSY, "(root)",
                               f"{len(self._running)} plans are running and "
                               f"{len(self._queue)} queued, the most this node takes "
                               f"(max_concurrent_plans = {self.max_running}, "
                               f"max_queued_plans = {self.max_queued}); retry later")

    def cancel(self, request_id: str = "") -> list:
        """Cancel the running and queued plans with this request_id (empty: all). Returns
        the jobs cancelled."""
        with self._cond:
            jobs = [j for j in self._running + list(self._queue)
                    if not request_id or j.request_id == request_id]
            queued = [j for j in jobs if j.state == "queued"]
            for job in queued:
                self._queue.remove(job)
                job.state = "running"
        for job in jobs:
            job.token.set()
        for job in queued:  # answered now (a cancelled search stops before its first solve),
            # in a thread of its own: the CancelPlan call does not wait for the plan's output
            thread = threading.Thread(target=self._finish, args=(job,), daemon=True,
                                      name=f"plan-cancelled-{job.request_id}")
            with self._cond:
                self._cancelled_threads = [t for t in self._cancelled_threads if t.is_alive()]
                self._cancelled_threads.append(thread)
            thread.start()
        return jobs

    def request_ids(self) -> dict:
        with self._cond:
            return {"running": [j.request_id for j in self._running],
                    "queued": [j.request_id for j in self._queue]}

    def stop(self, timeout: float = 5.0) -> None:
        """Cancel everything, let the workers finish their plans, join them."""
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        self.cancel("")
        deadline = time.monotonic() + timeout
        with self._cond:
            threads = self._workers + self._cancelled_threads
        for thread in threads:
            thread.join(timeout=max(0.0, deadline - time.monotonic()))

    # --- internals -----------------------------------------------------------------------------
    def _work(self):
        while True:
            with self._cond:
                while not self._queue and not self._stopping:
                    self._cond.wait()
                if not self._queue:
                    return
                job = self._queue.popleft()
                job.state = "running"
                self._running.append(job)
            try:
                self._finish(job)
            finally:
                with self._cond:
                    if job in self._running:
                        self._running.remove(job)

    def _finish(self, job: PlanJob):
        try:
            plan = self._run_job(job)
        except Exception as exc:  # run_job is PlanningService.run-based and should not raise
            _log.error("plan %s failed:\n%s", job.request_id, traceback.format_exc())
            plan = {"status": INTERNAL_ERROR_STATUS, "strategy": job.problem.strategy,
                    "request_id": job.request_id, "postures": [],
                    "statistics": empty_statistics(),
                    "message": f"internal error: {type(exc).__name__}: {exc}"}
        job.state = "done"
        if job.on_done is not None:
            job.on_done(plan)


def response_of(plan: dict):
    """(success, error_code, message, plan_json) of a finished plan."""
    if plan["status"] == INTERNAL_ERROR_STATUS:
        return False, errors.INTERNAL_ERROR, plan["message"], ""  # the srv: empty on failure
    return True, "", f"{plan['status']}: {plan['message']}", json.dumps(plan, allow_nan=False)
