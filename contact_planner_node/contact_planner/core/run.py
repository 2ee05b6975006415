"""Shared machinery of one search run: statistics, events, budgets, cancellation, solving batches.

Strategies (greedy.py, optimal.py) stop the run by raising :class:`Stop`; search.plan turns the
stop into the plan JSON.

Final targets. A kept contact stays where it was made (the memory constraint), so a contact of
the final posture made early, wherever that posture's own objective put it, may be in a place
from which the final posture cannot bring the object to its goal (a stick handed over near its
end, then held at arm's length). So, when a search would end no_plan after it reached the final
contacts with the object out of the goal's tolerance, the run solves the final posture once on
its own (warm-started from the root, the kept contacts where the root has them): if that
posture reaches the goal, its locations of the final contacts are their *targets*, and the
search runs once more from the root (search.py). There, every transfer that makes a final
contact is offered twice: with the contact free (the thesis's child) and with the contact at its
target. Plans that the thesis's children already reach pay nothing for this. A node's identity
is its contact set plus the final contacts it holds at their targets (within PLACED_TOLERANCE),
so the search can come back to a contact set with a final contact moved onto its target: a
re-grasp is a transit that releases it followed by the transfer that makes it at its target,
while other contacts hold the object. The identities stay finite (at most 2^|final| per contact
set), so both strategies still end.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, NamedTuple, Optional

from .metric import MetricError, changes_to_final, is_goal, metric, posture_matches_final
from .postures import (TRANSFER, Adjacent, Posture, adjacent_postures, invalid_reason,
                       posture_key)
from .problem import PlanningProblem
from .requests import (build_child_request, build_request, build_root_request,
                       fixed_locations_from, initial_guess_from, locations_by_id)
from .solver_interface import (MOTION_REQUEST_SUFFIX, PROVEN, RETRYABLE, Cancelled,
                               PostureSolver, SolverUnavailable, concurrency, is_feasible)
from .tree import Node, NodeStore, node_key

# a contact is at its target when its location is within these of the target's (m, m, rad)
PLACED_TOLERANCE = (0.01, 0.01, 0.05)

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
            "retried": 0, "retried_solved": 0, "motions_not_found": 0, "target_solves": 0,
            "speculative_solves": 0}


class Stop(Exception):
    """Ends the search. ``node``: the goal node (goal_reached) or None (best partial is used)."""

    def __init__(self, status: str, message: str, node: Optional[Node] = None):
        super().__init__(message)
        self.status = status
        self.message = message
        self.node = node


class Candidate(NamedTuple):
    """A child to solve: an adjacent posture and, for a transfer that makes a final contact at
    its target, that target location ({x, y, theta}); None: the new contact is free."""

    adjacent: Adjacent
    target: Optional[dict] = None


@dataclass
class Evaluated:
    """A solved child before the strategy decides to store it."""

    adjacent: Adjacent
    result: dict
    status: str
    feasible: bool
    metric: Optional[float]
    target: Optional[dict] = None
    motion_request: Optional[dict] = None  # lazy motions: the request that asks for its motion


@dataclass
class Refused:
    """A child refused without a proof, kept (with its parent) to be solved again before the
    search answers no_plan."""

    parent: Node
    candidate: Candidate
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
        self.motionless_results = 0           # of refused["other"]: solved, no motion found
        self.targets: dict = {}               # final contact id -> target location
        self.final_contacts_missed = False    # a posture with the final contacts missed the goal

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

    def _nodes_spent(self) -> bool:
        limit = self.problem.budgets.max_nodes
        return limit is not None and self.stats["nodes_expanded"] >= limit

    def _postures_exceeded(self, n_requests: int) -> bool:
        limit = self.problem.budgets.max_postures
        return limit is not None and self.stats["postures_solved"] + n_requests > limit

    def check_expansion(self) -> None:
        """Before expanding a node: the node budget."""
        if self._nodes_spent():
            self._stop_budget("nodes", f"{self.problem.budgets.max_nodes} expansions")

    def check_batch(self, n_requests: int) -> None:
        """Before a solve batch (and before each expansion): cancel, time, posture budget.
        A batch that does not fit the posture budget entirely is not started."""
        if self._cancel is not None and self._cancel():
            self.emit("cancelled")
            raise Stop(CANCELLED, "cancelled by request")
        limit_t = self.problem.budgets.time_limit_s
        if limit_t is not None and self.elapsed() >= limit_t:
            self._stop_budget("time", f"{limit_t:g} s")
        if self._postures_exceeded(n_requests):
            self._stop_budget("postures", f"{self.problem.budgets.max_postures} solves, "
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
        solved = self.stats["postures_solved"] + self.stats["speculative_solves"]
        return f"{self.problem.request_id}/{solved + offset}"

    # ------------------------------------------------------------------ solving
    def _solve(self, requests: list, postures: bool = True, abandon_if=None) -> list:
        """postures False: the requests ask for motions of postures solved before (or are
        counted by the caller). abandon_if: see solver_interface.PostureSolver."""
        self.stats["solver_calls"] += 1
        try:
            results = self.solver.solve_many(requests) if abandon_if is None else \
                self.solver.solve_many(requests, abandon_if=abandon_if)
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
        if postures:
            self.stats["postures_solved"] += len(requests)
        return results

    def _evaluate(self, adjacent: Adjacent, result, parent: Optional[Node], batch_time: float,
                  retry: bool = False, target: Optional[dict] = None):
        p = self.problem
        status = result.get("status") if isinstance(result, dict) else None
        feasible, value = is_feasible(result), None
        motion_reason = motion_refusal(result) if feasible else None
        if motion_reason is not None:  # the posture holds, but no motion reaches it (a retry)
            feasible, status = False, MOTION_NOT_FOUND
            self.stats["motions_not_found"] += 1
            self.motionless_results += 1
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
                  **({"at_target": True} if target is not None else {}),
                  **({"message": refusal} if isinstance(refusal, str) and refusal else {}))
        return Evaluated(adjacent, result if isinstance(result, dict) else {}, status, feasible,
                         value, target)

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

    def children_of(self, node: Node, exclude: Callable[[tuple], bool]) -> list:
        """The candidates of Adj(node) (after the n_min filter; a transfer of a final contact
        that has a target twice, free and at its target) whose identity (tree.node_key, as far
        as it is known before the solve) ``exclude`` does not exclude."""
        out = []
        for a in adjacent_postures(node.posture, self.problem.contacts, self.problem.n_min,
                                   self.problem.keep_contacts):
            for candidate in self._candidates(a):
                if not exclude(self.expected_key(node, candidate)):
                    out.append(candidate)
        return out

    def _candidates(self, a: Adjacent) -> list:
        if a.transition == TRANSFER and a.contact_id in self.targets:
            return [Candidate(a), Candidate(a, self.targets[a.contact_id])]
        return [Candidate(a)]

    def expected_key(self, parent: Node, candidate: Candidate) -> tuple:
        """The child's identity as its request fixes it: its contacts, the parent's placed final
        contacts that it keeps, the new one if it is made at its target. (A free new contact
        may still land on its target: the stored node's key says so.)"""
        child = candidate.adjacent.child
        placed = parent.placed & child
        if candidate.target is not None:
            placed = placed | {candidate.adjacent.contact_id}
        return node_key(child, placed)

    def _child_request(self, parent: Node, candidate: Candidate, options: dict, offset: int,
                       warm_start: bool = True) -> dict:
        p = self.problem
        placed = ({candidate.adjacent.contact_id: candidate.target}
                  if candidate.target is not None else None)
        return build_child_request(scenario=p.scenario, system=p.system,
                                   parent_posture=parent.posture, parent_result=parent.result,
                                   child_posture=candidate.adjacent.child, goal=p.goal,
                                   weights=p.weights, options=options,
                                   request_id=self._request_id(offset),
                                   motion_options=p.motion_options if p.motions else None,
                                   warm_start=warm_start, placed=placed)

    # ------------------------------------------------------------------ final targets
    def solve_targets(self, root: Node) -> bool:
        """The final posture solved on its own, once; its final contacts' locations become
        targets if it reaches the goal (see the module's docstring). Returns whether there are
        targets now. Skipped without a goal tolerance (then where a contact is does not decide
        the goal test), when no posture with the final contacts was reached (then where they
        are did not stop the search), or when the request turns it off."""
        p = self.problem
        goal = p.goal
        movable = p.final_posture - p.keep_contacts
        contacts = p.final_posture | p.keep_contacts
        if (self.stats["target_solves"] or not p.place_final_contacts or not movable
                or not self.final_contacts_missed
                or goal is None or not goal.has_position or goal.tolerance is None
                or invalid_reason(contacts, p.contacts)
                # the root was this very solve (its final contacts free) and missed the goal
                or (contacts == p.initial_posture and not movable & p.initial_locations.keys())):
            return False
        self.check_batch(1)
        request = build_request(scenario=p.scenario, system=p.system, contacts=contacts,
                                goal=goal, weights=p.weights, options=self._options(),
                                request_id=self._request_id(0),
                                fixed_locations=fixed_locations_from(root.result,
                                                                     p.keep_contacts),
                                initial_guess=initial_guess_from(root.result))
        (result,) = self._solve([request])
        self.stats["target_solves"] += 1
        status = result.get("status") if isinstance(result, dict) else None
        reaches = is_feasible(result) and is_goal(contacts, result, p.final_posture, goal,
                                                  p.final_match)
        if reaches:
            locations = locations_by_id(result)
            self.targets = {cid: locations[cid] for cid in posture_key(movable)
                            if cid in locations}
        self.emit("final_targets", contacts=list(posture_key(contacts)),
                  status=status if status is not None else "missing", reaches_goal=reaches,
                  targets=dict(self.targets))
        return bool(self.targets)

    def placed_in(self, posture: Posture, result: dict) -> frozenset:
        """The contacts of ``posture`` that ``result`` holds at their targets."""
        if not self.targets:
            return frozenset()
        locations = locations_by_id(result)
        return frozenset(cid for cid in posture & self.targets.keys()
                         if cid in locations and _near(locations[cid], self.targets[cid]))

    # ------------------------------------------------------------------ heuristic, order
    def heuristic(self, posture: Posture) -> float:
        """A lower bound of the cost from ``posture`` to the goal (metric.py): admissible and
        consistent, so the optimal strategy stays optimal."""
        p = self.problem
        return p.weights.contact_change * changes_to_final(posture, p.final_posture,
                                                           p.final_match)

    def greedy_order(self, node: Node) -> tuple:
        """How greedy ranks siblings: metric plus the contact changes still needed, a final
        contact away from its target counting two (release, re-make); then the contacts."""
        misplaced = len((node.posture & self.targets.keys()) - node.placed)
        pull = self.heuristic(node.posture) + 2 * self.problem.weights.contact_change * misplaced
        return (node.metric + pull, posture_key(node.posture), -len(node.placed))

    def expand(self, node: Node, children: list, solved: Optional[tuple] = None) -> list:
        """Check budgets, emit node_expanded, solve all children in ONE solve_many call (or
        take `solved`, their (requests, results, batch time) from enter_expanding)."""
        self.check_expansion()
        self.check_batch(len(children))
        self.stats["nodes_expanded"] += 1
        self.emit("node_expanded", contacts=node.contacts, depth=node.depth, metric=node.metric,
                  cumulative_cost=node.cost, n_children=len(children))
        if not children:
            return []
        if solved is None:
            requests = self._children_requests(node, children)
            t = self.elapsed()
            # Lazy motions: the postures now, the motion of a child when the search enters it
            # (enter): most solved children are never entered, and their motions cost as much
            # as their postures.
            results = self._solve([_without_motion(r) for r in requests])
            batch_time = self.elapsed() - t
        else:
            requests, results, batch_time = solved
            self.stats["postures_solved"] += len(requests)
        evaluated = [self._evaluate(c.adjacent, r, node, batch_time, target=c.target)
                     for c, r in zip(children, results)]
        for ev, request in zip(evaluated, requests):
            if ev.feasible and "motion" in request:
                ev.motion_request = request
        for c, ev in zip(children, evaluated):
            if ev.feasible or ev.status not in RETRYABLE + (MOTION_NOT_FOUND,):
                continue
            if self.problem.retry_options:
                self.store.hold(node)   # its result is the retry's warm start
                self.refused.append(Refused(node, c, ev.status))
            else:
                self.not_retried += 1
        return evaluated

    def retry_refused(self, skip: Callable[[Node, tuple], bool],
                      accept: Callable[[Node, "Evaluated"], None]) -> int:
        """Solve again, in one batch and with problem.retry_options (a larger budget, more
        starts), every child refused without a proof that the strategy still wants (``skip``
        says which it does not), and hand each one now feasible to ``accept(parent, ev)``,
        which stores it (while its parent is still held). ``skip`` gets the parent and the
        child's expected identity. Each child is retried once. Returns how many were
        accepted."""
        waiting, self.refused = self.refused, []
        wanted = [r for r in waiting
                  if not skip(r.parent, self.expected_key(r.parent, r.candidate))]
        try:
            if not wanted:
                return []
            self.check_batch(len(wanted))
            options = self._options(retry=True)
            # a motion not found: another posture of the same contacts (not warm-started from
            # the parent) may have one
            requests = [self._child_request(r.parent, r.candidate, options, i,
                                            warm_start=r.status != MOTION_NOT_FOUND)
                        for i, r in enumerate(wanted)]
            t = self.elapsed()
            results = self._solve(requests)
            batch_time = self.elapsed() - t
            revived = 0
            for r, result in zip(wanted, results):
                ev = self._evaluate(r.candidate.adjacent, result, r.parent, batch_time,
                                    retry=True, target=r.candidate.target)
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

    def _children_requests(self, node: Node, children: list) -> list:
        options = self._options()
        return [self._child_request(node, c, options, i) for i, c in enumerate(children)]

    def enter(self, node: Node) -> bool:
        """Whether the search may enter ``node`` (descend into it, or take it as the goal): its
        motion from the parent, asked for now if its posture was solved without (lazy motions,
        expand), is found. The request is the child's own again, with its ``motion``: the
        generator answers with the posture it solved for it (its result cache) and the motion.
        A child without a motion is refused like an infeasible one (motion_planned event,
        statistics.motions_not_found) and solved again, without the warm start, before the
        search answers no_plan (retry_options)."""
        if node.no_motion:
            return False
        if node.motion_request is None:
            return True
        self.check_batch(0)
        t = self.elapsed()
        (result,) = self._solve([self._take_motion_request(node)], postures=False)
        return self._entered(node, result, t)

    def enter_expanding(self, node: Node, exclude: Callable[[tuple], bool]) -> tuple:
        """enter(node), and when its motion is still to be planned and the solver solves two
        requests at once or more (two generators: solver_interface.concurrency), node's
        expansion (its children, ``exclude`` as children_of's) solved in the same batch: the
        motion is planned on one generator while the children's postures are solved on the
        others, instead of one after the other. Returns (entered, the children's evaluations
        as expand gives them, or None: expand the node as usual). The search is the same as
        with enter then expand: the batch is sent only when the expansion fits the budgets,
        and its children are kept only if the node is entered from the very posture they
        were built from; a motion not found ends the batch at once (its children abandoned).
        Children asked for nothing (the node not entered after all, or its posture solved
        again elsewhere) count in statistics.speculative_solves, not in postures_solved."""
        if node.no_motion or node.motion_request is None or concurrency(self.solver) < 2:
            return self.enter(node), None
        children = self.children_of(node, exclude)
        # (an expansion the budgets stop is not sent: enter, and expand stops the search)
        if not children or self._nodes_spent() or self._postures_exceeded(len(children)):
            return self.enter(node), None
        self.check_batch(0)
        base = node.result
        requests = self._children_requests(node, children)
        t = self.elapsed()
        # the batch ends as soon as the motion is known not to be found: its children are not
        # wanted then (the solver abandons them)
        refused = lambda result: self._motion_verdict(result)[0] is not None  # noqa: E731
        results = self._solve([self._take_motion_request(node)]
                              + [_without_motion(r) for r in requests], postures=False,
                              abandon_if=refused)
        batch_time = self.elapsed() - t
        if not self._entered(node, results[0], t):
            self.stats["speculative_solves"] += len(requests)
            return False, None
        if not _same_posture(base, node.result):
            self.stats["speculative_solves"] += len(requests)
            return True, None
        return True, self.expand(node, children, (requests, results[1:], batch_time))

    def _take_motion_request(self, node: Node) -> dict:
        """The child's request again, to ask for its motion (once: the node forgets it)."""
        request, node.motion_request = node.motion_request, None
        return dict(request, request_id=request["request_id"] + MOTION_REQUEST_SUFFIX)

    def _entered(self, node: Node, result, started: float) -> bool:
        """Whether node's motion request's result lets the search enter it (see enter)."""
        parent = self.store.get(node.parent)
        reason, value = self._motion_verdict(result)
        motion = result.get("motion") if isinstance(result, dict) else None
        self.emit("motion_planned", contacts=node.contacts, parent=parent.contacts,
                  status="not_found" if reason else "found",
                  compute_time_s=float((motion or {}).get("compute_time_s",
                                                          self.elapsed() - started)),
                  **({"reason": reason} if reason else {}))
        if reason is None:
            # the posture solved for the request: the same, unless another generator (without
            # this result in its cache) solved it again
            node.result, node.metric = result, value
            node.cost = parent.cost + value + self.problem.weights.contact_change
            return True
        self._refuse_motion(node, parent)
        return False

    def _motion_verdict(self, result) -> tuple:
        """(why the child cannot be entered or None, its metric) of a motion request's result."""
        if not is_feasible(result):
            message = result.get("message") if isinstance(result, dict) else None
            return f"its posture was not solved again ({message or 'no result'})", None
        reason = motion_refusal(result)
        if reason is not None:
            return reason, None
        try:
            return None, metric(result, self.problem.weights, self.problem.goal)
        except (MetricError, KeyError, TypeError, ValueError) as exc:
            return f"its result is unusable ({exc})", None

    def _refuse_motion(self, node: Node, parent: Node) -> None:
        node.no_motion = True
        self.stats["motions_not_found"] += 1
        if self.problem.retry_options:
            self.store.hold(parent)   # its result is the retry's start
            candidate = Candidate(Adjacent(node.posture, node.transition, node.changed_contact),
                                  node.target)
            self.refused.append(Refused(parent, candidate, MOTION_NOT_FOUND))
        else:
            self.not_retried += 1

    # ------------------------------------------------------------------ nodes
    def add_node(self, ev: Evaluated, parent: Optional[Node]) -> Node:
        child = ev.adjacent.child
        node = self.store.add(posture=child, parent=parent, result=ev.result,
                              metric=ev.metric, transition=ev.adjacent.transition,
                              changed_contact=ev.adjacent.contact_id,
                              step_cost=self.problem.weights.contact_change,
                              placed=self.placed_in(child, ev.result))
        node.motion_request, node.target = ev.motion_request, ev.target
        if self.best is None or (node.metric, node.cost) < (self.best.metric, self.best.cost):
            old, self.best = self.best, node
            self.store.pin(node)
            if old is not None:
                self.store.unpin(old)
        return node

    def is_goal(self, node: Node) -> bool:
        p = self.problem
        if not is_goal(node.posture, node.result, p.final_posture, p.goal, p.final_match):
            # the final contacts made, the object out of tolerance: where they are may be why
            self.final_contacts_missed |= posture_matches_final(node.posture, p.final_posture,
                                                                p.final_match)
            return False
        return True

    def reached(self, node: Node) -> None:
        self.emit("goal_reached", contacts=node.contacts, cumulative_cost=node.cost)
        second = (f"; by the second search, with {', '.join(sorted(node.placed))} at the final "
                  "posture's target" if node.placed else "")
        raise Stop(GOAL_REACHED, f"goal reached: {node.depth + 1} postures "
                   f"({node.depth} transitions), cumulative cost {node.cost:.6g}{second}", node)

    def no_plan(self, explored: str) -> None:
        """Raises the no_plan stop; search.plan emits its event (unless a second search with
        the final targets finds a plan)."""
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
        unusable = refused["other"] - self.motionless_results
        if unusable:
            parts.append(f"{unusable} unusable results")
        if self.stats["motions_not_found"]:
            parts.append(f"{self.stats['motions_not_found']} without a motion from the parent")
        return f"; of the refused children: {', '.join(parts)}" if parts else ""


def _near(location: dict, target: dict) -> bool:
    dx, dy, dtheta = PLACED_TOLERANCE
    turn = (location["theta"] - target["theta"] + math.pi) % (2 * math.pi) - math.pi
    return (abs(location["x"] - target["x"]) <= dx and abs(location["y"] - target["y"]) <= dy
            and abs(turn) <= dtheta)


def _fmt(p) -> str:
    return "{" + ", ".join(posture_key(p)) + "}"


def _same_posture(a: dict, b: dict) -> bool:
    """Whether two results of a child give its children the same requests (the contacts'
    locations and the joints and bases that build_child_request takes from a parent)."""
    return locations_by_id(a) == locations_by_id(b) and \
        initial_guess_from(a) == initial_guess_from(b)


def _without_motion(request: dict) -> dict:
    return {k: v for k, v in request.items() if k != "motion"}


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
