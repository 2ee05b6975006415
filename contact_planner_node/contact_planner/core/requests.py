"""Posture requests built by the planner (formats in docs/contracts.md).

Root: the initial posture, the problem's initial locations (if any) fixed, no initial guess (the
scenario's guess is used).
Child of a solved parent:
  * ``fixed_locations``: the parent's location ``(x, y, theta)`` of every contact kept from parent
    to child -- the memory constraint the thesis lacked (its grasps slid between postures);
  * ``initial_guess``: the parent's ``entities`` (joints and base), a warm start;
  * goal, weights, options and the scenario reference (name or inline system) passed through;
  * ``motion`` (when the problem asks for motions): the parent posture (its entities and its
    contacts' locations) and the motion options, so that the generator plans the motion from
    the parent to the child's posture. The search sends a child's request without it first
    and again with it when it enters the child (lazy motions, run.py's SearchRun.enter; docs/
    contracts.md, "Motions"); a retry asks for both at once.
"""

from __future__ import annotations

import copy
from typing import Iterable, Optional

from .metric import Goal, Weights
from .postures import posture_key

MAX_REQUEST_ID = 200  # the request schema's maxLength


def scenario_ref(scenario: Optional[str], system: Optional[dict]) -> dict:
    """``{"scenario": name}`` or ``{"system": inline dict}``."""
    if system is not None:
        return {"system": system}
    return {"scenario": scenario}


def goal_for_request(goal: Optional[Goal]) -> Optional[dict]:
    """The request's ``goal`` (object, position[, quaternion]); None if the goal has no position."""
    if goal is None or not goal.has_position:
        return None
    out = {"object": goal.object, "position": list(goal.position)}
    if goal.quaternion is not None:
        out["quaternion"] = list(goal.quaternion)
    return out


def locations_by_id(result: dict) -> dict:
    """``{contact id: {"x", "y", "theta"}}`` from a result's ``"contacts"`` list."""
    out = {}
    for contact in result.get("contacts") or ():
        loc = contact.get("location") if isinstance(contact, dict) else None
        if loc is not None and "id" in contact:
            out[contact["id"]] = {"x": float(loc["x"]), "y": float(loc["y"]),
                                  "theta": float(loc["theta"])}
    return out


def fixed_locations_from(parent_result: dict, kept: Iterable[str]) -> dict:
    """The parent's locations of the kept contacts (contacts missing from the result are skipped)."""
    locations = locations_by_id(parent_result)
    return {cid: locations[cid] for cid in posture_key(kept) if cid in locations}


def initial_guess_from(parent_result: dict) -> dict:
    """The parent's ``entities`` reduced to what a guess uses: ``joints`` and ``base``."""
    out = {}
    for name, entity in (parent_result.get("entities") or {}).items():
        guess = {key: copy.deepcopy(entity[key]) for key in ("joints", "base")
                 if isinstance(entity, dict) and entity.get(key) is not None}
        out[name] = guess
    return out


def build_request(*, scenario: Optional[str], system: Optional[dict], contacts: Iterable[str],
                  goal: Optional[Goal], weights: Weights, options: Optional[dict],
                  request_id: str, fixed_locations: Optional[dict] = None,
                  initial_guess: Optional[dict] = None) -> dict:
    request = scenario_ref(scenario, system)
    request["contacts"] = list(posture_key(contacts))
    if fixed_locations:
        request["fixed_locations"] = fixed_locations
    if initial_guess:
        request["initial_guess"] = initial_guess
    goal_json = goal_for_request(goal)
    if goal_json is not None:
        request["goal"] = goal_json
    request["weights"] = weights.as_dict()
    if options:
        request["options"] = dict(options)
    request["request_id"] = request_id[:MAX_REQUEST_ID]
    return request


def build_root_request(*, scenario, system, contacts, goal, weights, options, request_id,
                       fixed_locations: Optional[dict] = None) -> dict:
    """The initial posture; ``fixed_locations``: where its contacts are (the problem's
    initial_locations, e.g. where an object lies on a table), the others are free."""
    return build_request(scenario=scenario, system=system, contacts=contacts, goal=goal,
                         weights=weights, options=options, request_id=request_id,
                         fixed_locations=fixed_locations)


def build_child_request(*, scenario, system, parent_posture: Iterable[str], parent_result: dict,
                        child_posture: Iterable[str], goal, weights, options,
                        request_id: str, motion_options: Optional[dict] = None,
                        warm_start: bool = True, placed: Optional[dict] = None) -> dict:
    """motion_options None: no motion asked; a dict (maybe empty): the motion from the parent.
    warm_start False: no initial guess (the scenario's is used), for another posture of the
    same contacts than the parent's configuration leads to. placed: where new contacts of the
    child must be made ({id: {x, y, theta}}), beside the kept ones' memory."""
    kept = frozenset(parent_posture) & frozenset(child_posture)
    fixed = {**fixed_locations_from(parent_result, kept), **(placed or {})}
    request = build_request(scenario=scenario, system=system, contacts=child_posture, goal=goal,
                            weights=weights, options=options, request_id=request_id,
                            fixed_locations=dict(sorted(fixed.items())),
                            initial_guess=initial_guess_from(parent_result) if warm_start
                            else None)
    if motion_options is not None:
        request["motion"] = motion_from(parent_result, motion_options)
    return request


def motion_from(parent_result: dict, motion_options: dict) -> dict:
    """A request's ``motion``: the parent posture reduced to what a motion needs."""
    contacts = [{"id": cid, "location": loc}
                for cid, loc in locations_by_id(parent_result).items()]
    motion = {"from": {"entities": initial_guess_from(parent_result), "contacts": contacts}}
    if motion_options:
        motion["options"] = dict(motion_options)
    return motion
