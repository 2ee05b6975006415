"""Strategy ``greedy``: the thesis's Algorithm 5 (SearchTree), iterative, with backtracking.

At the current node: Adj(sigma) minus visited postures, n_min filter; all children solved in one
``solve_many`` call; the feasible ones sorted (SearchRun.greedy_order: metric plus the contact
changes still needed to the final posture, so that among near-equal children the search takes
the one that heads for the final contacts; ties: sorted contact ids) and kept as this level's
remaining children; descend into the best. A node with no feasible unvisited child is a dead end:
go back one level and take that level's next best remaining child. A posture (a node's identity,
tree.node_key: its contacts and which final contacts sit at their targets) is *visited* when the
search descends into it (as in the thesis: a child solved but not entered may be solved again,
from another parent); visited postures are never entered again.

Goal test: on the root, then on each solved child as soon as its batch returns (among goal
children the best metric whose motion is found wins) -- the search stops there instead of
descending elsewhere first.

Lazy motions (run.py, SearchRun.enter): a child's motion from its parent is planned when the
search descends into it or takes it as the goal; a child without one is passed over like a
visited one (and retried before no_plan). With two generators or more, the child's own children
are solved while its motion is planned (SearchRun.enter_expanding): the same search, in less
time.

Children refused without a proof (run.py) are solved again, with the problem's retry options,
once every level is exhausted and before the search answers no_plan; the unvisited ones that
come back feasible become levels again (the deepest parent's on top, as the search would have
taken them) and the search goes on from there.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from .run import SearchRun


@dataclass
class _Level:
    node: Node
    remaining: deque = field(default_factory=deque)


def search_greedy(run: SearchRun, root: Node) -> None:
    """Runs until a Stop is raised (goal_reached, no_plan, budget_exhausted, cancelled, ...)."""
    store = run.store
    if run.is_goal(root):
        run.reached(root)
    visited = {root.key}
    stack: list[_Level] = []
    current, evaluated = root, None
    while True:
        if evaluated is None:   # (else solved with current's motion: SearchRun.enter_expanding)
            evaluated = run.expand(current, run.children_of(current, lambda key: key in visited))
        nodes = [run.add_node(ev, current) for ev in evaluated if ev.feasible]
        _reach_first(run, sorted((n for n in nodes if run.is_goal(n)), key=run.greedy_order))
        stack.append(_Level(current, deque(sorted(nodes, key=run.greedy_order))))

        # choose the next node: best remaining child of the deepest level that has one
        while True:
            if not stack:
                stack = _revive(run, visited)
            if not stack:
                run.no_plan(f"every reachable posture was explored ({len(visited)} visited)")
            level = stack[-1]
            nxt, evaluated = None, None
            while level.remaining:
                candidate = level.remaining.popleft()
                if candidate.key not in visited:
                    entered, evaluated = run.enter_expanding(
                        candidate, lambda key: key in visited or key == candidate.key)
                    if entered:
                        nxt = candidate
                        break
                store.release(candidate)
            if nxt is not None:
                visited.add(nxt.key)
                current = nxt
                break
            stack.pop()
            store.release(level.node)
            if stack:
                run.stats["backtracks"] += 1
                run.emit("backtrack", **{"from": level.node.contacts,
                                         "to": stack[-1].node.contacts})


def _revive(run: SearchRun, visited: set) -> list:
    """Levels of the refused children that feasible retries bring back (empty: none)."""
    by_parent: dict = {}

    def accept(parent, ev):
        by_parent.setdefault(parent.id, (parent, []))[1].append(run.add_node(ev, parent))

    run.retry_refused(lambda parent, key: key in visited, accept)
    _reach_first(run, sorted((n for _, nodes in by_parent.values() for n in nodes
                              if run.is_goal(n)), key=run.greedy_order))
    levels = sorted(by_parent.values(), key=lambda item: (item[0].depth, item[0].id))
    return [_Level(parent, deque(sorted(nodes, key=run.greedy_order)))
            for parent, nodes in levels]


def _reach_first(run: SearchRun, goals: list) -> None:
    """Stops the search at the first of the goal nodes (best first) that it can enter (its
    motion found); the others stay children like any other."""
    for goal in goals:
        if run.enter(goal):
            run.reached(goal)
