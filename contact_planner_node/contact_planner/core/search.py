"""Entry point of the contact planner: :func:`plan`.

    plan(problem, solver, events, cancel) -> plan JSON (dict)

Plan JSON::

    {"status": "goal_reached" | "no_plan" | "budget_exhausted" | "cancelled"
               | "initial_infeasible" | "solver_error",
     "strategy": "greedy" | "optimal", "request_id": str,
     "postures": [{"contacts": [sorted ids], "result": <posture result>,
                   "transition": None | "transfer" | "transit", "changed_contact": id | None,
                   "metric": float, "cumulative_cost": float}, ...],
     "statistics": {"nodes_expanded", "postures_solved", "feasible", "infeasible", "backtracks",
                    "wall_time_s", "peak_stored_nodes", "solver_calls"},
     "message": str}

``postures`` is the plan (root .. goal) when the goal is reached; otherwise the best partial path:
root .. the stored node with the lowest metric (ties: lowest cumulative cost) -- just the root if
nothing better was found, empty for initial_infeasible or a stop before the root was solved.
``cumulative_cost`` = sum of the step costs (metric + weights.contact_change) of the postures
after the root (root: 0).

Events (``events(dict)``), each with ``kind``, ``request_id``, ``seq`` (0, 1, 2, ...) and
``time_s`` (since the start):
  started {strategy, initial_posture, final_posture}
  child_solved {contacts, parent (None for the root), transition, changed_contact, status,
                metric (None unless feasible), solve_time_s[, at_target]}
  final_targets {contacts, status, reaches_goal, targets}  (the final posture on its own, when
                the search would end no_plan; run.py)
  node_expanded {contacts, depth, metric, cumulative_cost, n_children}
  backtrack {from, to}                      (greedy)
  goal_reached {contacts, cumulative_cost}
  budget_exhausted {which: "nodes" | "postures" | "time"}
  no_plan {} | cancelled {} | initial_infeasible {status} | solver_error {message}
  finished {status, statistics}             (always last)
``cancel()`` is polled before each solve batch / expansion; a solver may also raise
``solver_interface.Cancelled`` from ``solve_many`` to stop during a batch (the batch is not
counted).
"""

from __future__ import annotations

import time
from typing import Callable, Optional

from .greedy import search_greedy
from .optimal import search_optimal
from .problem import GREEDY, OPTIMAL, Budgets, PlanningProblem, ProblemError  # noqa: F401
from .run import (BUDGET_EXHAUSTED, CANCELLED, GOAL_REACHED, INITIAL_INFEASIBLE,  # noqa: F401
                  NO_PLAN, PLAN_STATUSES, SOLVER_ERROR, SearchRun, Stop)
from .solver_interface import PostureSolver
from .tree import Node

_STRATEGIES = {GREEDY: search_greedy, OPTIMAL: search_optimal}


def posture_entry(node: Node) -> dict:
    return {"contacts": node.contacts, "result": node.result, "transition": node.transition,
            "changed_contact": node.changed_contact, "metric": node.metric,
            "cumulative_cost": node.cost}


def _search(run: SearchRun, root: Node) -> None:
    """The strategy's search; when it ends no_plan, once more with the final posture's targets
    (run.py, "Final targets"), if the final posture on its own reaches the goal."""
    search = _STRATEGIES[run.problem.strategy]
    run.store.hold(root)   # the second search starts from it again
    try:
        search(run, root)
    except Stop as stop:
        if stop.status != NO_PLAN or not run.solve_targets(root):
            raise
        search(run, root)
    finally:
        run.store.unhold(root)
    raise AssertionError("search strategy returned without a Stop")  # pragma: no cover


def plan(problem: PlanningProblem, solver: PostureSolver,
         events: Optional[Callable[[dict], None]] = None,
         cancel: Optional[Callable[[], bool]] = None, *,
         clock: Callable[[], float] = time.monotonic) -> dict:
    """Search a sequence of postures from ``problem.initial_posture`` to its final posture.

    Raises ProblemError (before any event) if the problem is malformed. Exceptions other than
    SolverUnavailable raised by the solver or the callbacks propagate.
    """
    problem.validate()
    run = SearchRun(problem, solver, events, cancel, clock)
    run.emit("started", strategy=problem.strategy,
             initial_posture=sorted(problem.initial_posture),
             final_posture=sorted(problem.final_posture))
    try:
        root = run.solve_root()
        _search(run, root)
    except Stop as stop:
        status, message, node = stop.status, stop.message, stop.node
    if status == NO_PLAN:
        run.emit("no_plan")
    if node is None:
        node = run.best
    postures = [] if node is None else [posture_entry(n) for n in run.store.path(node)]
    if status != GOAL_REACHED and postures:
        message += (f"; best partial path: {len(postures)} postures ending at "
                    "{" + ", ".join(postures[-1]["contacts"]) + "}"
                    f" (metric {postures[-1]['metric']:.6g})")
    statistics = run.statistics()
    run.emit("finished", status=status, statistics=dict(statistics))
    return {"status": status, "strategy": problem.strategy, "request_id": problem.request_id,
            "postures": postures, "statistics": statistics, "message": message}
