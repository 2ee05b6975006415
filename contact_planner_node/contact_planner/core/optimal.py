"""Strategy ``optimal``: the minimal-cumulative-cost path, by A* search.

Cost: ``g(root) = 0`` and ``g(child) = g(parent) + metric(child) + w3`` (w3 =
weights.contact_change): the sum of the step costs of the postures after the root (the root is
common to every path, so counting it would not change the answer). The frontier is ordered by
``g + h``, h = SearchRun.heuristic: w3 times the contact changes still needed to match the final
posture. Step costs are >= w3 and h drops by at most w3 per transition (consistent, hence
admissible), so the first goal node popped from the frontier is optimal, as with uniform-cost
search (h = 0 when w3 = 0: Dijkstra), and fewer nodes are expanded before it.

State identity: the state is the posture (its contact set, and which final contacts sit at their
targets: tree.node_key, run.py's "Final targets"). The configuration that realises a posture
depends on the path (memory constraint, warm start); the search keeps, per posture, the node
reached with the lowest g while it waits in the frontier, and once a posture is expanded (closed)
its configuration is final: the first-expanded, cheapest path's. Closed postures are never solved
again; with a consistent h no later path could reach them more cheaply. A child whose posture
waits in the frontier with g <= g(parent) + w3 is not even solved (it cannot be improved).

Memory: only generated feasible nodes are stored, each with its result once and a parent pointer;
closed nodes stay only while a stored descendant (or the pinned best partial node) needs them.
The goal test is applied when a node is popped (needed for optimality).

Lazy motions (run.py, SearchRun.enter): a node's motion from its parent is planned when it is
popped, before the goal test; a node without one is dropped (lazy edge evaluation: the edge is
removed, the posture may still be reached from another parent). A frontier node that keeps
another path out (a child not solved or not stored because it waits there more cheaply) has its
motion checked then, and leaves the frontier without one; so the plan is the cheapest among the
paths whose every transition has a motion. With two generators or more, a popped node that is not
a goal has its children solved while its motion is planned (SearchRun.enter_expanding; the
frontier nodes that keep some of them out have their motions checked before that batch rather
than after it).

Children refused without a proof (run.py) are solved again, with the problem's retry options,
when the frontier runs empty and before the search answers no_plan; those that come back feasible
enter the frontier with their cost and the search goes on. The plan is then the cheapest among
the postures the default budget found plus the retried ones.
"""

from __future__ import annotations

import heapq
import itertools

from .run import SearchRun
from .tree import Node


def search_optimal(run: SearchRun, root: Node) -> None:
    store = run.store
    tie = itertools.count()
    step = run.problem.weights.contact_change
    frontier: list = [(run.heuristic(root.posture), next(tie), root.id)]
    open_best: dict = {root.key: root.id}  # identity -> id of its cheapest frontier node
    closed: set = set()

    def waiting(key):
        """The frontier node of this identity, if any, with its motion from its parent: a node
        that keeps another path out must have one (lazy motions), else it leaves the frontier
        and the other path is taken."""
        other = store.get(open_best.get(key))
        if other is None or run.enter(other):
            return other
        del open_best[key]
        store.release(other)
        return None

    def cannot_improve(key, g_parent) -> bool:
        if key in closed:
            return True
        other = store.get(open_best.get(key))
        return other is not None and other.cost <= g_parent + step and waiting(key) is not None

    def push(parent: Node, ev) -> None:
        child = run.add_node(ev, parent)
        other = store.get(open_best.get(child.key))
        if other is not None and other.cost <= child.cost:
            other = waiting(child.key)   # it keeps the child out only with its motion
        if child.key in closed or (other is not None and other.cost <= child.cost):
            store.release(child)   # a free contact that landed on a posture already reached
            return
        if other is not None:
            store.release(other)
        open_best[child.key] = child.id
        heapq.heappush(frontier, (child.cost + run.heuristic(child.posture), next(tie),
                                  child.id))

    while True:
        while frontier:
            _, _, node_id = heapq.heappop(frontier)
            node = store.get(node_id)
            if node is None or open_best.get(node.key) != node_id:
                continue  # superseded by a cheaper node of the same posture
            del open_best[node.key]
            # (node's cost as it stands when the children are chosen: after its motion, if the
            # posture was solved again then)
            excluded = lambda key, n=node: cannot_improve(key, n.cost)  # noqa: E731
            if run.is_goal(node):   # (its children are not wanted: no speculative expansion)
                entered, evaluated = run.enter(node), None
            else:
                entered, evaluated = run.enter_expanding(node, excluded)
            if not entered:   # no motion from its parent: another path may reach it
                store.release(node)
                continue
            if run.is_goal(node):
                run.reached(node)
            closed.add(node.key)
            if evaluated is None:
                evaluated = run.expand(node, run.children_of(node, excluded))
            for ev in evaluated:
                if ev.feasible:
                    push(node, ev)
            store.release(node)
        if not run.retry_refused(lambda parent, key: cannot_improve(key, parent.cost), push):
            break
    run.no_plan(f"the frontier is empty ({len(closed)} postures expanded)")
