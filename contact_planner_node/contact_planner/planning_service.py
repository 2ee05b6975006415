"""What the PlanContacts service does, without ROS: request JSON in, plan JSON out.

    service = PlanningService(model_dirs, scenario_dirs, max_request_bytes, default_time_limit_s)
    problem = service.prepare(request_json)            # RequestError on bad input
    plan = service.run(problem, solver, events, cancel)  # the plan dict (always; see below)

Request (msgs_schemas/schemas/plan_contacts_request.schema.json): ``scenario`` (a name) or
``system`` (an inline scenario), and optionally ``initial_posture``, ``final_posture``, ``goal``
({object, position, tolerance, quaternion}), ``strategy`` (greedy | optimal), ``weights``
({object_distance, torque}), ``n_min``, ``final_match`` (exact | superset), ``budgets``
({max_nodes, max_postures, time_limit_s}), ``solver_options`` (the posture requests' options)
and ``request_id``. Whatever is missing comes from the scenario; ``{"scenario":
"seed_s2_two_platforms", "strategy": "greedy"}`` is complete. Without a time budget the
service's ``default_time_limit_s`` applies; without a request_id one is generated.

Response semantics (the node's PlanContacts response): ``success`` is True iff the request was
valid and the search ran to a status; the plan's ``status`` then says how it ended
(goal_reached, no_plan, budget_exhausted, cancelled, initial_infeasible, solver_error).
``success`` False: the request was refused (``error_code`` as for SolvePosture, message
``"<field>: <what>"``) or the planner failed (INTERNAL_ERROR; a plan with status
``internal_error`` and a ``finished`` event are still emitted so that listeners do not wait).
"""
from __future__ import annotations

import json
import logging
import time
import traceback
import uuid

from posture_generator.core import ModelLibrary, RequestError
from posture_generator.core import errors
from posture_generator.core.schemas import validate
from posture_generator.service_core import parse_json_request

from .core import search
from .core.postures import invalid_reason
from .core.problem import PlanningProblem, ProblemError

DEFAULT_MAX_REQUEST_BYTES = 4_000_000
DEFAULT_TIME_LIMIT_S = 300.0
MAX_REQUEST_ID = 150  # posture request ids are "<request_id>/<n>", at most 200 characters
INTERNAL_ERROR_STATUS = "internal_error"
STATISTICS_KEYS = ("nodes_expanded", "postures_solved", "feasible", "infeasible", "backtracks",
                   "wall_time_s", "peak_stored_nodes", "solver_calls")

_log = logging.getLogger(__name__)


class PlanningService:
    def __init__(self, model_dirs, scenario_dirs, max_request_bytes=DEFAULT_MAX_REQUEST_BYTES,
                 default_time_limit_s=DEFAULT_TIME_LIMIT_S):
        self.library = ModelLibrary(model_dirs=list(model_dirs), scenario_dirs=list(scenario_dirs))
        self.max_request_bytes = int(max_request_bytes)
        self.default_time_limit_s = float(default_time_limit_s)

    # ------------------------------------------------------------------ request -> problem
    def prepare(self, request_json) -> PlanningProblem:
        """Parse, validate and complete a request; raises RequestError naming the field."""
        request = parse_json_request(request_json, self.max_request_bytes, field="request_json")
        validate(request, "plan_contacts_request")
        if "system" in request:
            scenario = request["system"]
            validate(scenario, "scenario", where="system")
            self._check_models(scenario)
            prefix = "system/"
        else:
            scenario = self.library.load_scenario(request["scenario"])
            prefix = ""
        self._check_scenario(scenario, prefix)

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
            self._check_posture(scenario, value, key if key in request else prefix + key)
            problem[key] = list(value)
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
        problem["weights"] = {k: weights[k] for k in ("object_distance", "torque") if k in weights}
        budgets = dict(request.get("budgets") or {})
        budgets.setdefault("time_limit_s", self.default_time_limit_s)
        problem["budgets"] = budgets
        problem["options"] = dict(request.get("solver_options") or {})
        for key in ("strategy", "n_min", "final_match"):
            if key in request:
                problem[key] = request[key]
        problem["request_id"] = request.get("request_id") or uuid.uuid4().hex[:12]
        try:
            return PlanningProblem.from_dict(problem)
        except ProblemError as exc:
            raise RequestError(errors.SCHEMA_VIOLATION, exc.field.replace(".", "/"),
                               exc.message) from None

    def _check_models(self, scenario) -> None:
        """Inline systems: model paths only inside the configured model directories."""
        for name, entity in scenario["entities"].items():
            self.library.resolve_model(entity["model"], f"system/entities/{name}/model")

    @staticmethod
    def _check_scenario(scenario, prefix) -> None:
        entities, surfaces = scenario["entities"], scenario["surfaces"]
        for name, surface in surfaces.items():
            if surface["entity"] not in entities:
                raise RequestError(errors.UNKNOWN_ENTITY, f"{prefix}surfaces/{name}/entity",
                                   f"unknown entity {surface['entity']!r}")
        for cid, contact in scenario["contacts"].items():
            for index, name in enumerate(contact["surfaces"]):
                if name not in surfaces:
                    raise RequestError(errors.UNKNOWN_SURFACE,
                                       f"{prefix}contacts/{cid}/surfaces/{index}",
                                       f"unknown surface {name!r}")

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
    def run(self, problem: PlanningProblem, solver, events=None, cancel=None) -> dict:
        """Run the search. Always returns a plan dict and always ends the events with
        ``finished``: an unexpected exception gives a plan with status ``internal_error``."""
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
            statistics = {key: 0 for key in STATISTICS_KEYS}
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


def response_of(plan: dict):
    """(success, error_code, message, plan_json) of a finished plan."""
    if plan["status"] == INTERNAL_ERROR_STATUS:
        return False, errors.INTERNAL_ERROR, plan["message"], ""  # the srv: empty on failure
    return True, "", f"{plan['status']}: {plan['message']}", json.dumps(plan, allow_nan=False)
