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
    while frontier:
        _, _, node_id = heapq.heappop(frontier)
        node = store.get(node_id)
        if node is None or open_best.get(node.posture) != node_id:
            continue  # superseded by a cheaper node of the same posture
        del open_best[node.posture]
        if run.is_goal(node):
            run.reached(node)
        closed.add(node.posture)

        def skip(p, g=node.cost):
            if p in closed:
                return True
            other = store.get(open_best.get(p))
            return other is not None and other.cost <= g

        children = run.children_of(node, skip)
        evaluated = run.expand(node, children)
        for ev in evaluated:
            if not ev.feasible:
                continue
            g = node.cost + ev.metric
            other = store.get(open_best.get(ev.adjacent.child))
            if other is not None and other.cost <= g:
                continue
            child = run.add_node(ev, node)
            if other is not None:
                store.release(other)
            open_best[child.posture] = child.id
            heapq.heappush(frontier, (child.cost, next(tie), child.id))
        store.release(node)
    run.no_plan(f"the frontier is empty ({len(closed)} postures expanded)")
