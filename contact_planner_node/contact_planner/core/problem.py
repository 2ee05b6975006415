"""The planning problem handed to :func:`contact_planner.core.search.plan`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Optional

from .metric import EXACT, FINAL_MATCH_MODES, SUPERSET, Goal, Weights, as_vector3
from .postures import Posture, invalid_reason

GREEDY = "greedy"
OPTIMAL = "optimal"
STRATEGIES = (GREEDY, OPTIMAL)
# The options (over solver_options) with which a child refused without a proof is solved once
# more before the search answers no_plan: 4x the feasibility budget and eight further starts
# whose perturbed guesses differ from the first solve's (another seed).
DEFAULT_RETRY_OPTIONS = {"max_iterations": 600, "restarts": 8, "seed": 1, "stall_iterations": 0,
                         "time_limit_s": 30.0}


class ProblemError(ValueError):
    """The planning problem is malformed; ``field`` names the offending part."""

    def __init__(self, field_name: str, message: str):
        super().__init__(f"{field_name}: {message}")
        self.field = field_name
        self.message = message


@dataclass(frozen=True)
class Budgets:
    """Search limits; None = unlimited.

    max_nodes: node expansions; max_postures: posture solves (the root included);
    time_limit_s: wall time of the whole search (also caps each request's options.time_limit_s).
    """

    max_nodes: Optional[int] = None
    max_postures: Optional[int] = None
    time_limit_s: Optional[float] = None


@dataclass(frozen=True)
class PlanningProblem:
    contacts: Mapping[str, tuple]  # id -> (surface_a, surface_b)
    initial_posture: Posture
    final_posture: Posture
    scenario: Optional[str] = None  # a scenario name ...
    system: Optional[dict] = None  # ... or an inline scenario (exactly one of the two)
    goal: Optional[Goal] = None
    weights: Weights = field(default_factory=Weights)
    strategy: str = GREEDY
    n_min: int = 1
    budgets: Budgets = field(default_factory=Budgets)
    solver_options: dict = field(default_factory=dict)
    request_id: str = ""
    # solve options for the retry of a child refused without a proof; None: no retries
    retry_options: Optional[dict] = field(default_factory=lambda: dict(DEFAULT_RETRY_OPTIONS))
    # where the initial posture's contacts are: {contact id: {"x", "y", "theta"}} (others free)
    initial_locations: dict = field(default_factory=dict)
    # "superset" (the goal test of our spec: the posture contains the final contacts and the
    # object is within tolerance of its goal) or "exact" (the thesis's sigma_n == sigma_final)
    final_match: str = SUPERSET
    # contacts of the initial posture that no transition removes (feet that stay put)
    keep_contacts: frozenset = frozenset()
    # plan a motion for every transition (the child requests carry the parent posture and these
    # options; a child whose motion is not found is refused); False: postures only
    motions: bool = True
    motion_options: dict = field(default_factory=dict)
    # solve the final posture once on its own and, for every transfer that makes one of its
    # contacts, also try that contact where this solve puts it (run.py, "Final targets")
    place_final_contacts: bool = True

    def __post_init__(self):
        object.__setattr__(self, "initial_posture", frozenset(self.initial_posture))
        object.__setattr__(self, "keep_contacts", frozenset(self.keep_contacts))
        object.__setattr__(self, "final_posture", frozenset(self.final_posture))
        object.__setattr__(self, "contacts",
                           {str(k): tuple(v) for k, v in dict(self.contacts).items()})

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        if (self.scenario is None) == (self.system is None):
            raise ProblemError("scenario", "give exactly one of scenario (name) or system (inline)")
        if self.scenario is not None and (not isinstance(self.scenario, str) or not self.scenario):
            raise ProblemError("scenario", "must be a non-empty string")
        if self.system is not None and not isinstance(self.system, dict):
            raise ProblemError("system", "must be an object")
        if not self.contacts:
            raise ProblemError("contacts", "no candidate contacts")
        for cid, surfaces in self.contacts.items():
            if len(surfaces) != 2 or not all(isinstance(s, str) and s for s in surfaces):
                raise ProblemError("contacts", f"{cid!r} must join two named surfaces")
            if surfaces[0] == surfaces[1]:
                raise ProblemError("contacts", f"{cid!r} joins surface {surfaces[0]!r} to itself")
        for name in ("initial_posture", "final_posture"):
            reason = invalid_reason(getattr(self, name), self.contacts)
            if reason:
                raise ProblemError(name, reason)
        if self.strategy not in STRATEGIES:
            raise ProblemError("strategy", f"must be one of {STRATEGIES}, got {self.strategy!r}")
        if not isinstance(self.n_min, int) or isinstance(self.n_min, bool) or self.n_min < 0:
            raise ProblemError("n_min", "must be a non-negative integer")
        if self.final_match not in FINAL_MATCH_MODES:
            raise ProblemError("final_match", f"must be one of {FINAL_MATCH_MODES}")
        for name in ("object_distance", "torque", "contact_change"):
            w = getattr(self.weights, name)
            if not isinstance(w, (int, float)) or not math.isfinite(w) or w < 0:
                raise ProblemError(f"weights.{name}", "must be a finite number >= 0")
        for name in ("max_nodes", "max_postures"):
            v = getattr(self.budgets, name)
            if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 0):
                raise ProblemError(f"budgets.{name}", "must be a non-negative integer or null")
        t = self.budgets.time_limit_s
        if t is not None and (not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0):
            raise ProblemError("budgets.time_limit_s", "must be a positive number or null")
        g = self.goal
        if g is not None:
            if g.position is not None:
                if g.object is None:
                    raise ProblemError("goal.object", "a goal position needs the object's name")
                try:
                    as_vector3(g.position, "goal.position")
                except ValueError as exc:
                    raise ProblemError("goal.position", str(exc)) from None
            if g.tolerance is not None and (not math.isfinite(g.tolerance) or g.tolerance < 0):
                raise ProblemError("goal.tolerance", "must be a finite number >= 0")
        if not isinstance(self.solver_options, dict):
            raise ProblemError("options", "must be an object")
        if self.retry_options is not None and not isinstance(self.retry_options, dict):
            raise ProblemError("retry_options", "must be an object or null")
        for cid in sorted(self.keep_contacts - self.initial_posture):
            raise ProblemError(f"keep_contacts.{cid}", "not a contact of the initial posture")
        for cid, location in self.initial_locations.items():
            if cid not in self.initial_posture:
                raise ProblemError(f"initial_locations.{cid}",
                                   "not a contact of the initial posture")
            if not isinstance(location, Mapping) or not all(
                    isinstance(location.get(k), (int, float)) and math.isfinite(location[k])
                    for k in ("x", "y", "theta")):
                raise ProblemError(f"initial_locations.{cid}",
                                   "must be {x, y, theta} with finite numbers")
        for name in ("motions", "place_final_contacts"):
            if not isinstance(getattr(self, name), bool):
                raise ProblemError(name, "must be true or false")
        if not isinstance(self.motion_options, dict):
            raise ProblemError("motion_options", "must be an object")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, d: Mapping) -> "PlanningProblem":
        """Build from a JSON-like dict; missing parts default to the inline ``system``'s.

        Keys: scenario | system, contacts ({id: [a, b]} or {id: {"surfaces": [a, b]}}),
        initial_posture, final_posture, goal {object, position, tolerance, quaternion},
        weights {object_distance, torque, contact_change}, strategy, n_min, final_match,
        budgets {max_nodes, max_postures, time_limit_s}, options, retry_options (absent: the
        defaults, null: no retries), initial_locations, keep_contacts, request_id, motions,
        motion_options, place_final_contacts.
        """
        if not isinstance(d, Mapping):
            raise ProblemError("problem", "must be an object")
        system = d.get("system")
        base = system if isinstance(system, Mapping) else {}

        def pick(key, default=None):
            value = d.get(key)
            return base.get(key, default) if value is None else value

        raw_contacts = pick("contacts", {}) or {}
        if not isinstance(raw_contacts, Mapping):
            raise ProblemError("contacts", "must map contact ids to surface pairs")
        contacts = {}
        for cid, spec in raw_contacts.items():
            surfaces = spec.get("surfaces") if isinstance(spec, Mapping) else spec
            if not isinstance(surfaces, (list, tuple)):
                raise ProblemError("contacts", f"{cid!r}: surfaces missing")
            contacts[cid] = tuple(surfaces)

        goal = None
        raw_goal = pick("goal")
        if raw_goal is not None:
            if not isinstance(raw_goal, Mapping):
                raise ProblemError("goal", "must be an object")
            pos = raw_goal.get("position")
            quat = raw_goal.get("quaternion")
            tol = raw_goal.get("tolerance")
            try:
                goal = Goal(object=raw_goal.get("object"),
                            position=None if pos is None else as_vector3(pos, "goal.position"),
                            tolerance=None if tol is None else float(tol),
                            quaternion=None if quat is None else tuple(float(q) for q in quat))
            except (TypeError, ValueError) as exc:
                raise ProblemError("goal", str(exc)) from None

        raw_w = pick("weights") or {}
        raw_b = d.get("budgets") or {}
        try:
            weights = Weights(object_distance=float(raw_w.get("object_distance", 1.0)),
                              torque=float(raw_w.get("torque", 1.0e-4)),
                              contact_change=float(raw_w.get("contact_change",
                                                             Weights.contact_change)))
            t = raw_b.get("time_limit_s")
            budgets = Budgets(max_nodes=raw_b.get("max_nodes"),
                              max_postures=raw_b.get("max_postures"),
                              time_limit_s=None if t is None else float(t))
        except (TypeError, ValueError, AttributeError) as exc:
            raise ProblemError("weights/budgets", str(exc)) from None

        for key in ("initial_posture", "final_posture"):
            value = pick(key)
            if value is None:
                raise ProblemError(key, "missing")
            if isinstance(value, str) or not isinstance(value, (list, tuple, set, frozenset)):
                raise ProblemError(key, "must be a list of contact ids")

        problem = cls(contacts=contacts,
                      initial_posture=frozenset(pick("initial_posture")),
                      final_posture=frozenset(pick("final_posture")),
                      scenario=d.get("scenario"), system=system, goal=goal, weights=weights,
                      strategy=d.get("strategy", GREEDY), n_min=d.get("n_min", 1),
                      budgets=budgets, solver_options=dict(d.get("options") or {}),
                      retry_options=(dict(DEFAULT_RETRY_OPTIONS) if "retry_options" not in d
                                     else d["retry_options"]),
                      initial_locations=_initial_locations(d, base, pick("initial_posture")),
                      request_id=str(d.get("request_id", "")),
                      final_match=d.get("final_match", SUPERSET),
                      keep_contacts=frozenset(_contact_ids(pick("keep_contacts", []),
                                                           "keep_contacts")),
                      motions=d.get("motions", True),
                      motion_options=dict(d.get("motion_options") or {}),
                      place_final_contacts=d.get("place_final_contacts", True))
        problem.validate()
        return problem


def _contact_ids(value, key: str) -> list:
    if isinstance(value, str) or not isinstance(value, (list, tuple, set, frozenset)):
        raise ProblemError(key, "must be a list of contact ids")
    return list(value)


def _initial_locations(d: Mapping, base: Mapping, initial_posture) -> dict:
    """The request's initial_locations, else the inline system's for the contacts of the initial
    posture (a scenario's may name contacts that another initial posture leaves out)."""
    if d.get("initial_locations") is not None:
        return dict(d["initial_locations"])
    given = base.get("initial_locations") or {}
    if not isinstance(given, Mapping):
        raise ProblemError("initial_locations", "must map contact ids to {x, y, theta}")
    return {cid: loc for cid, loc in given.items() if cid in set(initial_posture)}
