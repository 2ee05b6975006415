"""The planner's metric, step cost, heuristic and goal test (docs/contracts.md).

    metric(result) = w1 * ||p_object - p_goal||^2 + w2 * ||tau||^2
    step cost      = metric(child) + w3          (w3: weights.contact_change, one contact change)

``p_object`` is ``result["entities"][goal.object]["base"]["position"]``; ``tau`` gathers the
``"torques"`` values of every entity. Without a goal position the distance term is 0.

Every transition adds or removes one contact, so a posture P still needs at least
``changes_to_final(P)`` transitions (the final contacts it lacks; with the exact match, also the
ones it has too many), each costing at least w3: ``w3 * changes_to_final(P)`` never overestimates
the cost still to pay (admissible) and drops by at most w3 per transition (consistent), which is
what keeps the optimal strategy optimal when it uses it as its heuristic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Optional, Sequence

import numpy as np

EXACT = "exact"
SUPERSET = "superset"
FINAL_MATCH_MODES = (EXACT, SUPERSET)


class MetricError(ValueError):
    """A result lacks what the metric needs (goal object, base position) or holds non-finite values."""


@dataclass(frozen=True)
class Goal:
    """Optional object goal: ``object`` (entity name), ``position`` (3-vector, world), ``tolerance``
    (m, used by the goal test only), ``quaternion`` (passed to the posture generator only)."""

    object: Optional[str] = None
    position: Optional[tuple] = None
    tolerance: Optional[float] = None
    quaternion: Optional[tuple] = None

    @property
    def has_position(self) -> bool:
        return self.object is not None and self.position is not None


@dataclass(frozen=True)
class Weights:
    object_distance: float = 1.0  # w1
    torque: float = 1.0e-4  # w2
    # w3: the cost of one contact change, paid by every posture after the root. It makes the
    # search prefer fewer changes and gives it a heuristic; 0 is the thesis's cost.
    contact_change: float = 1.0

    def as_dict(self) -> dict:
        """The posture request's weights (the posture generator does not know contact_change)."""
        return {"object_distance": self.object_distance, "torque": self.torque}


def object_position(result: dict, goal: Optional[Goal]) -> Optional[np.ndarray]:
    """World position of the goal object's base in ``result``; None without a goal object."""
    if goal is None or goal.object is None:
        return None
    try:
        pos = result["entities"][goal.object]["base"]["position"]
    except (KeyError, TypeError) as exc:
        raise MetricError(f"result has no base position for entity {goal.object!r}") from exc
    arr = np.asarray(pos, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise MetricError(f"bad base position for entity {goal.object!r}: {pos!r}")
    return arr


def goal_distance(result: dict, goal: Optional[Goal]) -> Optional[float]:
    """||p_object - p_goal|| or None when the goal has no object position."""
    if goal is None or not goal.has_position:
        return None
    p = object_position(result, goal)
    return float(np.linalg.norm(p - np.asarray(goal.position, dtype=float)))


def _values(torques) -> Iterable:
    if not torques:
        return ()
    if isinstance(torques, dict):
        return torques.values()
    return torques


def torque_norm_sq(result: dict) -> float:
    """||tau||^2 over all entities' ``"torques"`` values."""
    total = 0.0
    for name, entity in (result.get("entities") or {}).items():
        for value in _values((entity or {}).get("torques")):
            v = float(value)
            if not math.isfinite(v):
                raise MetricError(f"non-finite torque in entity {name!r}")
            total += v * v
    return total


def metric(result: dict, weights: Weights, goal: Optional[Goal]) -> float:
    """w1 * ||p_object - p_goal||^2 + w2 * ||tau||^2 (always >= 0 for non-negative weights)."""
    d = goal_distance(result, goal)
    value = weights.torque * torque_norm_sq(result)
    if d is not None:
        value += weights.object_distance * d * d
    if not math.isfinite(value):
        raise MetricError("non-finite metric")
    return float(value)


def changes_to_final(posture: Iterable[str], final: Iterable[str], mode: str = EXACT) -> int:
    """The fewest transitions from ``posture`` to one that matches ``final`` (one contact each)."""
    posture, final = frozenset(posture), frozenset(final)
    missing = len(final - posture)
    return missing + len(posture - final) if mode == EXACT else missing


def posture_matches_final(posture: Iterable[str], final: Iterable[str], mode: str = EXACT) -> bool:
    """``exact``: posture == final (the thesis's sigma_n = sigma_final);
    ``superset``: posture contains every contact of final."""
    posture, final = frozenset(posture), frozenset(final)
    if mode == EXACT:
        return posture == final
    if mode == SUPERSET:
        return posture >= final
    raise ValueError(f"unknown final_match mode {mode!r}")


def is_goal(posture: Iterable[str], result: dict, final: Iterable[str],
            goal: Optional[Goal], mode: str = EXACT) -> bool:
    """Goal test: the posture matches the final posture and, if the goal has a position and a
    tolerance, the object lies within the tolerance of the goal position."""
    if not posture_matches_final(posture, final, mode):
        return False
    if goal is not None and goal.has_position and goal.tolerance is not None:
        return goal_distance(result, goal) <= goal.tolerance
    return True


def as_vector3(value: Sequence, what: str) -> tuple:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be 3 finite numbers, got {value!r}")
    return tuple(float(x) for x in arr)
