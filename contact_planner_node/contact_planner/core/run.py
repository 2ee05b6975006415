"""Shared machinery of one search run: statistics, events, budgets, cancellation, solving batches.

Strategies (greedy.py, optimal.py) stop the run by raising :class:`Stop`; search.plan turns the
stop into the plan JSON.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Optional

from .metric import MetricError, is_goal, metric
from .postures import Adjacent, Posture, adjacent_postures, posture_key
from .problem import PlanningProblem
from .requests import build_child_request, build_root_request
from .solver_interface import (PROVEN, RETRYABLE, Cancelled, PostureSolver, SolverUnavailable,
                               is_feasible)
from .tree import Node, NodeStore

# plan statuses
GOAL_REACHED = "goal_reached"
NO_PLAN = "no_plan"
BUDGET_EXHAUSTED = "budget_exhausted"
CANCELLED = "cancelled"
INITIAL_INFEASIBLE = "initial_infeasible"
SOLVER_ERROR = "solver_error"
PLAN_STATUSES = (GOAL_REACHED, NO_PLAN, BUDGET_EXHAUSTED, CANCELLED, INITIAL_INFEASIBLE,
                 SOLVER_ERROR)

INVALID_RESULT = "invalid_result"  # child_solved status of a "solved" result the metric can't use
MOTION_NOT_FOUND = "motion_not_found"  # ... of a "solved" result whose motion was not found


def empty_statistics() -> dict:
    """A plan's statistics before anything was done (plan.schema.json's statistics)."""
    return {"nodes_expanded": 0, "postures_solved": 0, "feasible": 0, "infeasible": 0,
            "backtracks": 0, "wall_time_s": 0.0, "peak_stored_nodes": 0, "solver_calls": 0,
            "refused": {"unreachable": 0, "infeasible": 0, "not_found": 0, "time_limit": 0,
                        "other": 0},
            "retried": 0, "retried_solved": 0, "motions_not_found": 0}


class Stop(Exception):
    """Ends the search. ``node``: the goal node (goal_reached) or None (best partial is used)."""

    def __init__(self, status: str, message: str, node: Optional[Node] = None):
        super().__init__(message)
        self.status = status
        self.message = message
        self.node = node


@dataclass
class Evaluated:
    """A solved child before the strategy decides to store it."""

    adjacent: Adjacent
    result: dict
    status: str
    feasible: bool
    metric: Optional[float]


@dataclass
class Refused:
    """A child refused without a proof, kept (with its parent) to be solved again before the
    search answers no_plan."""

    parent: Node
    adjacent: Adjacent
    status: str


class SearchRun:
    def __init__(self, problem: PlanningProblem, solver: PostureSolver,
                 events: Optional[Callable[[dict], None]] = None,
                 cancel: Optional[Callable[[], bool]] = None,
                 clock: Callable[[], float] = time.monotonic):
        self.problem = problem
        self.solver = solver
        self._events = events
        self._cancel = cancel
        self._clock = clock
        self._t0 = clock()
        self._seq = 0
        self.store = NodeStore()
        self.best: Optional[Node] = None  # best partial node (lowest metric), pinned
        self.stats = empty_statistics()
        self.refused: list[Refused] = []      # unproven refusals not yet retried
        self.failed_retries = 0               # refused again after their retry
        self.not_retried = 0                  # unproven refusals while retry_options is off

    # ------------------------------------------------------------------ events / time
    def elapsed(self) -> float:
        return self._clock() - self._t0

    def emit(self, kind: str, **fields) -> None:
        event = {"kind": kind, "request_id": self.problem.request_id, "seq": self._seq,
                 "time_s": self.elapsed()}
        event.update(fields)
        self._seq += 1
        if self._events is not None:
            self._events(event)

    def statistics(self) -> dict:
        self.stats["wall_time_s"] = self.elapsed()
        self.stats["peak_stored_nodes"] = self.store.peak
        stats = dict(self.stats)
        stats["refused"] = dict(self.stats["refused"])
        return stats

    # ------------------------------------------------------------------ budgets
    def _stop_budget(self, which: str, detail: str):
        self.emit("budget_exhausted", which=which)
        raise Stop(BUDGET_EXHAUSTED, f"budget exhausted ({which}: {detail})")

    def check_expansion(self) -> None:
        """Before expanding a node: the node budget."""
        limit = self.problem.budgets.max_nodes
        if limit is not None and self.stats["nodes_expanded"] >= limit:
            self._stop_budget("nodes", f"{limit} expansions")

    def check_batch(self, n_requests: int) -> None:
        """Before a solve batch (and before each expansion): cancel, time, posture budget.
        A batch that does not fit the posture budget entirely is not started."""
        if self._cancel is not None and self._cancel():
            self.emit("cancelled")
            raise Stop(CANCELLED, "cancelled by request")
        limit_t = self.problem.budgets.time_limit_s
        if limit_t is not None and self.elapsed() >= limit_t:
            self._stop_budget("time", f"{limit_t:g} s")
        limit_p = self.problem.budgets.max_postures
        if limit_p is not None and self.stats["postures_solved"] + n_requests > limit_p:
            self._stop_budget("postures", f"{limit_p} solves, "
                              f"{self.stats['postures_solved']} done, next batch {n_requests}")

    def _options(self, retry: bool = False) -> dict:
        options = dict(self.problem.solver_options)
        if retry:
            options.update(self.problem.retry_options or {})
        limit_t = self.problem.budgets.time_limit_s
        if limit_t is not None:
            remaining = max(limit_t - self.elapsed(), 1e-3)
            options["time_limit_s"] = min(float(options.get("time_limit_s", math.inf)), remaining)
        return options

    def _request_id(self, offset: int) -> str:
        return f"{self.problem.request_id}/{self.stats['postures_solved'] + offset}"

    # ------------------------------------------------------------------ solving
    def _solve(self, requests: list) -> list:
        self.stats["solver_calls"] += 1
        try:
            results = self.solver.solve_many(requests)
        except Cancelled:
            # the batch is abandoned: its postures are not counted as solved
            self.emit("cancelled")
            raise Stop(CANCELLED, "cancelled by request (during a solve batch)") from None
        except SolverUnavailable as exc:
            self.emit("solver_error", message=str(exc))
            raise Stop(SOLVER_ERROR, f"posture solver unavailable: {exc}") from None
        results = list(results) if results is not None else []
        if len(results) != len(requests):
            message = f"posture solver returned {len(results)} results for {len(requests)} requests"
            self.emit("solver_error", message=message)
            raise Stop(SOLVER_ERROR, message)
        self.stats["postures_solved"] += len(requests)
        return results

    def _evaluate(self, adjacent: Adjacent, result, parent: Optional[Node], batch_time: float,
                  retry: bool = False):
        p = self.problem
        status = result.get("status") if isinstance(result, dict) else None
        feasible, value = is_feasible(result), None
        motion_reason = motion_refusal(result) if feasible else None
        if motion_reason is not None:  # the posture holds, but no motion reaches it
            feasible, status = False, MOTION_NOT_FOUND
            self.stats["motions_not_found"] += 1
        if feasible:
            try:
                value = metric(result, p.weights, p.goal)
            except (MetricError, KeyError, TypeError, ValueError):
                feasible, status = False, INVALID_RESULT
        self.stats["feasible" if feasible else "infeasible"] += 1
        if not feasible:
            kind = status if status in self.stats["refused"] else "other"
            self.stats["refused"][kind] += 1
        solve_time = batch_time
        try:
            solve_time = float(result["solver"]["time_s"])
        except (KeyError, TypeError, ValueError):
            pass
        reason = motion_reason or _unreachable(result)
        refusal = "" if feasible or not isinstance(result, dict) else result.get("message")
        self.emit("child_solved", contacts=list(posture_key(adjacent.child)),
                  parent=None if parent is None else parent.contacts,
                  transition=adjacent.transition, changed_contact=adjacent.contact_id,
                  status=status if status is not None else "missing",
                  metric=value, solve_time_s=solve_time, **({"reason": reason} if reason else {}),
                  **({"retry": True} if retry else {}),
                  **({"message": refusal} if isinstance(refusal, str) and refusal else {}))
        return Evaluated(adjacent, result if isinstance(result, dict) else {}, status, feasible,
                         value)

    def solve_root(self) -> Node:
        """The initial posture, solved again with retry_options when refused without a proof:
        there is no other node to go on with."""
        ev = self._solve_root(retry=False)
        if not ev.feasible and ev.status in RETRYABLE and self.problem.retry_options:
            ev = self._solve_root(retry=True)
            self.stats["retried"] += 1
            self.stats["retried_solved"] += int(ev.feasible)
        if not ev.feasible:
            self.emit("initial_infeasible", status=ev.status)
            detail = ev.result.get("message") or ""
            if not detail and ev.status == "unreachable":
                detail = _unreachable(ev.result) or ""
            raise Stop(INITIAL_INFEASIBLE,
                       f"initial posture {_fmt(self.problem.initial_posture)} is not feasible "
                       f"(status {ev.status}{': ' + detail if detail else ''})")
        return self.add_node(ev, None)

    def _solve_root(self, retry: bool) -> Evaluated:
        p = self.problem
        self.check_batch(1)
        request = build_root_request(scenario=p.scenario, system=p.system,
                                     contacts=p.initial_posture, goal=p.goal, weights=p.weights,
                                     options=self._options(retry), request_id=self._request_id(0),
                                     fixed_locations=p.initial_locations)
        t = self.elapsed()
        (result,) = self._solve([request])
        return self._evaluate(Adjacent(p.initial_posture, None, None), result, None,
                              self.elapsed() - t, retry=retry)

    def children_of(self, node: Node, exclude: Callable[[Posture], bool]) -> list:
        """Adj(node) minus excluded postures, after the n_min filter."""
        return [a for a in adjacent_postures(node.posture, self.problem.contacts,
                                             self.problem.n_min, self.problem.keep_contacts)
                if not exclude(a.child)]

    def expand(self, node: Node, children: list) -> list:
        """Check budgets, emit node_expanded, solve all children in ONE solve_many call."""
        self.check_expansion()
        self.check_batch(len(children))
        self.stats["nodes_expanded"] += 1
        self.emit("node_expanded", contacts=node.contacts, depth=node.depth, metric=node.metric,
                  cumulative_cost=node.cost, n_children=len(children))
        if not children:
            return []
        p = self.problem
        options = self._options()
        requests = [build_child_request(scenario=p.scenario, system=p.system,
                                        parent_posture=node.posture, parent_result=node.result,
                                        child_posture=a.child, goal=p.goal, weights=p.weights,
                                        options=options, request_id=self._request_id(i),
                                        motion_options=(p.motion_options if p.motions
                                                        else None))
                    for i, a in enumerate(children)]
        t = self.elapsed()
        results = self._solve(requests)
        batch_time = self.elapsed() - t
        evaluated = [self._evaluate(a, r, node, batch_time) for a, r in zip(children, results)]
        for ev in evaluated:
            if ev.feasible or ev.status not in RETRYABLE + (MOTION_NOT_FOUND,):
                continue
            if self.problem.retry_options:
                self.store.hold(node)   # its result is the retry's warm start
                self.refused.append(Refused(node, ev.adjacent, ev.status))
            else:
                self.not_retried += 1
        return evaluated

    def retry_refused(self, skip: Callable[[Node, Posture], bool],
                      accept: Callable[[Node, "Evaluated"], None]) -> int:
        """Solve again, in one batch and with problem.retry_options (a larger budget, more
        starts), every child refused without a proof that the strategy still wants (``skip``
        says which it does not), and hand each one now feasible to ``accept(parent, ev)``,
        which stores it (while its parent is still held). Each child is retried once. Returns
        how many were accepted."""
        waiting, self.refused = self.refused, []
        wanted = [r for r in waiting if not skip(r.parent, r.adjacent.child)]
        try:
            if not wanted:
                return []
            self.check_batch(len(wanted))
            p = self.problem
            options = self._options(retry=True)
            requests = [build_child_request(scenario=p.scenario, system=p.system,
                                            parent_posture=r.parent.posture,
                                            parent_result=r.parent.result,
                                            child_posture=r.adjacent.child, goal=p.goal,
                                            weights=p.weights, options=options,
                                            request_id=self._request_id(i),
                                            motion_options=(p.motion_options if p.motions
                                                            else None),
                                            # another posture of the same contacts, whose
                                            # motion from the parent may exist
                                            warm_start=r.status != MOTION_NOT_FOUND)
                        for i, r in enumerate(wanted)]
            t = self.elapsed()
            results = self._solve(requests)
            batch_time = self.elapsed() - t
            revived = 0
            for r, result in zip(wanted, results):
                ev = self._evaluate(r.adjacent, result, r.parent, batch_time, retry=True)
                if ev.feasible:
                    accept(r.parent, ev)
                    revived += 1
                else:
                    self.failed_retries += 1
            self.stats["retried"] += len(wanted)
            self.stats["retried_solved"] += revived
            return revived
        finally:
            # a stored child keeps its parent now; the holds end here
            for r in waiting:
                self.store.unhold(r.parent)

    # ------------------------------------------------------------------ nodes
    def add_node(self, ev: Evaluated, parent: Optional[Node]) -> Node:
        node = self.store.add(posture=ev.adjacent.child, parent=parent, result=ev.result,
                              metric=ev.metric, transition=ev.adjacent.transition,
                              changed_contact=ev.adjacent.contact_id)
        if self.best is None or (node.metric, node.cost) < (self.best.metric, self.best.cost):
            old, self.best = self.best, node
            self.store.pin(node)
            if old is not None:
                self.store.unpin(old)
        return node

    def is_goal(self, node: Node) -> bool:
        p = self.problem
        return is_goal(node.posture, node.result, p.final_posture, p.goal, p.final_match)

    def reached(self, node: Node) -> None:
        self.emit("goal_reached", contacts=node.contacts, cumulative_cost=node.cost)
        raise Stop(GOAL_REACHED, f"goal reached: {node.depth + 1} postures "
                   f"({node.depth} transitions), cumulative cost {node.cost:.6g}", node)

    def no_plan(self, explored: str) -> None:
        self.emit("no_plan")
        raise Stop(NO_PLAN, f"no plan: {explored}{self._refusals()}")

    def _refusals(self) -> str:
        """What the refused children were: proofs, or searches that found nothing."""
        refused = self.stats["refused"]
        parts = []
        proven = sum(refused[k] for k in PROVEN)
        if proven:
            parts.append(f"{proven} proven unreachable")
        if self.stats["retried"]:
            parts.append(f"{self.failed_retries} of {self.stats['retried']} not found again when "
                         "retried with retry_options (a larger budget, more starts)")
        if self.not_retried:
            parts.append(f"{self.not_retried} not found and not retried (retry_options is off)")
        if refused["other"]:
            parts.append(f"{refused['other']} unusable results")
        return f"; of the refused children: {', '.join(parts)}" if parts else ""


def _fmt(p) -> str:
    return "{" + ", ".join(posture_key(p)) + "}"


def motion_refusal(result) -> Optional[str]:
    """Why a solved child is refused for its motion (the result's motion was asked for and not
    found), or None: a child without a motion (none asked) or with one found is not refused."""
    motion = result.get("motion") if isinstance(result, dict) else None
    if motion is None:
        return None
    if isinstance(motion, dict) and motion.get("status") == "found":
        return None
    message = motion.get("message") if isinstance(motion, dict) else None
    return message if isinstance(message, str) and message else "no motion from the parent"


def _unreachable(result) -> Optional[str]:
    """The posture generator's proof that no configuration closes the contacts, if it gave one."""
    try:
        reason = result["solver"]["unreachable"]
    except (KeyError, TypeError):
        return None
    return reason if isinstance(reason, str) and reason else None
