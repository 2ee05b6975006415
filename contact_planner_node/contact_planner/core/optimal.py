"""Strategy ``optimal``: the minimal-cumulative-cost path, by uniform-cost search (Dijkstra).

Cost: ``g(root) = 0`` and ``g(child) = g(parent) + metric(child)``: the sum of the metrics of the
postures after the root (the root is common to every path, so counting it would not change the
answer). Metrics are >= 0, so the first goal node popped from the frontier is optimal.

State identity: the state is the posture (contact set). The configuration that realises a posture
depends on the path (memory constraint, warm start); the search keeps, per posture, the node
reached with the lowest g while it waits in the frontier, and once a posture is expanded (closed)
its configuration is final: the first-expanded, cheapest path's. Closed postures are never solved
again; with metrics >= 0 no later path could reach them more cheaply. A child whose posture waits
in the frontier with g <= g(parent) is not even solved (it cannot be improved).

Memory: only generated feasible nodes are stored, each with its result once and a parent pointer;
closed nodes stay only while a stored descendant (or the pinned best partial node) needs them.
The goal test is applied when a node is popped (needed for optimality).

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
    frontier: list = [(0.0, next(tie), root.id)]
    open_best: dict = {root.posture: root.id}  # posture -> id of its cheapest frontier node
    closed: set = set()

    def cannot_improve(p, g) -> bool:
        if p in closed:
            return True
        other = store.get(open_best.get(p))
        return other is not None and other.cost <= g

    def push(parent: Node, ev) -> None:
        g = parent.cost + ev.metric
        other = store.get(open_best.get(ev.adjacent.child))
        if other is not None and other.cost <= g:
            return
        child = run.add_node(ev, parent)
        if other is not None:
            store.release(other)
        open_best[child.posture] = child.id
        heapq.heappush(frontier, (child.cost, next(tie), child.id))

    while True:
        while frontier:
            _, _, node_id = heapq.heappop(frontier)
            node = store.get(node_id)
            if node is None or open_best.get(node.posture) != node_id:
                continue  # superseded by a cheaper node of the same posture
            del open_best[node.posture]
            if run.is_goal(node):
                run.reached(node)
            closed.add(node.posture)
            children = run.children_of(node, lambda p, g=node.cost: cannot_improve(p, g))
            for ev in run.expand(node, children):
                if ev.feasible:
                    push(node, ev)
            store.release(node)
        if not run.retry_refused(lambda parent, p: cannot_improve(p, parent.cost), push):
            break
    run.no_plan(f"the frontier is empty ({len(closed)} postures expanded)")
