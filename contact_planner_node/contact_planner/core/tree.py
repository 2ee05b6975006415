"""Search-tree storage with bounded memory.

Each stored node holds its posture result once and a parent pointer (no copied paths). A node is
dropped as soon as nothing needs it: the search has *released* it (closed and done, superseded,
dead end), it is not *pinned* (the best partial node is pinned) and no stored node has it as parent.
Dropping a node may in turn drop its ancestors. ``peak`` is the largest number of nodes stored at
once (the thesis's method 2 kept everything and ran out of memory).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Optional

from .postures import Posture, posture_key


@dataclass(eq=False)
class Node:
    id: int
    posture: Posture
    parent: Optional[int]  # parent node id, None for the root
    result: dict
    metric: float
    cost: float  # cumulative cost g: the step costs (metric + contact_change) after the root
    depth: int
    transition: Optional[str]  # None (root) | "transfer" | "transit"
    changed_contact: Optional[str]
    # the final posture's contacts that this posture holds where the final posture's own solve
    # puts them (run.py, "Final targets"): with the contacts, what tells two nodes apart
    placed: frozenset = frozenset()
    n_children: int = 0  # stored nodes whose parent this is
    released: bool = False
    pinned: bool = False
    # lazy motions (run.py, SearchRun.enter): the child request that asks for the motion from the
    # parent, until the search enters the node; the target its new contact was made at
    motion_request: Optional[dict] = None
    no_motion: bool = False   # asked, and not found: the search does not enter it
    target: Optional[dict] = None

    @property
    def contacts(self) -> list:
        return list(posture_key(self.posture))

    @property
    def key(self) -> tuple:
        """The search state: the contact set, and which final contacts sit at their target."""
        return node_key(self.posture, self.placed)


def node_key(posture, placed=frozenset()) -> tuple:
    return (frozenset(posture), frozenset(placed))


class NodeStore:
    def __init__(self) -> None:
        self._nodes: dict[int, Node] = {}
        self._next_id = 0
        self.peak = 0

    def __len__(self) -> int:
        return len(self._nodes)

    def __contains__(self, node_id: int) -> bool:
        return node_id in self._nodes

    def get(self, node_id: Optional[int]) -> Optional[Node]:
        return None if node_id is None else self._nodes.get(node_id)

    def add(self, *, posture: Posture, parent: Optional[Node], result: dict, metric: float,
            transition: Optional[str] = None, changed_contact: Optional[str] = None,
            step_cost: float = 0.0, placed: frozenset = frozenset()) -> Node:
        """step_cost: what the path pays beyond the posture's metric to reach it from its parent
        (the contact change)."""
        node = Node(id=self._next_id, posture=frozenset(posture),
                    parent=None if parent is None else parent.id, result=result,
                    metric=float(metric),
                    cost=0.0 if parent is None else parent.cost + float(metric) + step_cost,
                    depth=0 if parent is None else parent.depth + 1,
                    transition=transition, changed_contact=changed_contact,
                    placed=frozenset(placed))
        self._next_id += 1
        self._nodes[node.id] = node
        if parent is not None:
            parent.n_children += 1
        self.peak = max(self.peak, len(self._nodes))
        return node

    def release(self, node: Node) -> None:
        """The search no longer needs ``node`` for itself (it may stay as an ancestor or pinned)."""
        node.released = True
        self._collect(node)

    def pin(self, node: Node) -> None:
        node.pinned = True

    def hold(self, node: Node) -> None:
        """Keep ``node`` (and its ancestors) stored while something outside the tree needs it,
        like a child waiting to be solved again; each hold ends with one unhold."""
        node.n_children += 1

    def unhold(self, node: Node) -> None:
        node.n_children -= 1
        self._collect(node)

    def unpin(self, node: Node) -> None:
        node.pinned = False
        self._collect(node)

    def _collect(self, node: Optional[Node]) -> None:
        while (node is not None and node.id in self._nodes and node.released
               and not node.pinned and node.n_children == 0):
            del self._nodes[node.id]
            parent = self._nodes.get(node.parent)
            if parent is not None:
                parent.n_children -= 1
            node = parent

    def path(self, node: Node) -> list[Node]:
        """Root .. node, following parent pointers."""
        out = []
        current: Optional[Node] = node
        while current is not None:
            out.append(current)
            current = self._nodes.get(current.parent)
        out.reverse()
        return out

    def __iter__(self) -> Iterator[Node]:
        return iter(list(self._nodes.values()))
