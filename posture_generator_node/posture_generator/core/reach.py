"""Reach bounds: contact sets that no configuration can close, found from link lengths alone.

Each contact's two surfaces meet at one point. A point on a link is at most a fixed length from
every joint above it (the sum of the joint offsets along the way, plus a prismatic joint's
travel), so a surface carried by a robot mounted in the world stays within that length of the
robot's first joint, whose origin does not move; two surfaces of one free body (the stick, a
floating robot) stay within the path length between them through the tree. Chaining these upper
bounds through the contacts bounds the distance between two fixed points of the world; when the
points are farther apart than the shortest chain, no posture with those contacts exists, and the
posture generator says so without running Ipopt (a planner's children of unreachable hand-overs
then cost nothing). Only a necessary condition: a set that passes may still be infeasible.

Before the lengths, the support: the free bodies (objects, floating robots) joined to each other
by the contacts form groups, and a group that no contact joins to a fixed robot or the
environment receives no external force but gravity, so with a non-zero gravity and mass it
cannot be in static equilibrium (a box let go of, a humanoid with no foot on the floor).
"""
import itertools

import numpy as np

SLACK = 1e-6   # m: rounding room, so that a set exactly at full stretch is left to the solver


class ReachBounds:
    def __init__(self, system):
        self.system = system
        self._chains = {name: self._chain(surface) for name, surface in system.surfaces.items()}

    def bounds(self, surface_name):
        """({joint id: bound of the distance from the surface's points to the joint's origin},
        (key, label, world point, bound of the distance to it) for a surface hanging from a
        fixed point of the world, None for one on a free body)."""
        return self._chains[surface_name]

    def unreachable(self, contacts) -> str | None:
        """Why no configuration closes these contacts, or None when the bounds allow it."""
        unsupported = self.unsupported(contacts)
        if unsupported:
            return unsupported
        names, position, edges = self._graph(contacts)
        count = len(names)
        if count < 2:
            return None
        span = np.full((count, count), np.inf)
        np.fill_diagonal(span, 0.0)
        for (i, k), length in edges.items():
            span[i, k] = span[k, i] = min(span[i, k], length)
        for middle in range(count):   # Floyd-Warshall: the tightest chain between any two nodes
            span = np.minimum(span, span[:, [middle]] + span[[middle], :])
        anchors = [i for i in range(count) if i in position]
        for i, k in itertools.combinations(anchors, 2):
            apart = float(np.linalg.norm(position[i] - position[k]))
            if apart > span[i, k] + SLACK:
                return (f"{names[i]} and {names[k]} are {apart:.3f} m apart, but their links and "
                        f"the contacts {', '.join(c.id for c in contacts)} reach at most "
                        f"{span[i, k]:.3f} m")
        return None

    def unsupported(self, contacts) -> str | None:
        """Why a group of free bodies cannot be balanced (no contact leads to the world), or
        None. Only with gravity and a group that has mass."""
        system = self.system
        if not np.any(system.model.gravity.linear):
            return None
        group = {name: name for name in system.entities}   # union-find over entities

        def root(name):
            while group[name] != name:
                name = group[name]
            return name

        for contact in contacts:
            group[root(contact.a.entity)] = root(contact.b.entity)
        anchored = {root(name) for name, entity in system.entities.items()
                    if not entity.root_joint_id}
        free = [name for name, entity in system.entities.items()
                if entity.root_joint_id and root(name) not in anchored]
        for name in free:
            members = [other for other in free if root(other) == root(name)]
            if sum(system.entities[m].mass for m in members) > 0.0:
                return (f"{' and '.join(repr(m) for m in members)} "
                        f"{'rest' if len(members) > 1 else 'rests'} on no contact that leads to a "
                        f"fixed robot or the environment (contacts "
                        f"{', '.join(c.id for c in contacts) or 'none'}): nothing balances "
                        f"{'their' if len(members) > 1 else 'its'} weight")
        return None

    def _graph(self, contacts):
        """Nodes: the contacts' meeting points and the fixed points they hang from; edges: upper
        bounds of their distances. Returns names, {node: world position of a fixed point}, edges."""
        names, position, index, edges = [], {}, {}, {}

        def node(key, label, point=None):
            if key not in index:
                index[key] = len(names)
                names.append(label)
                if point is not None:
                    position[index[key]] = point
            return index[key]

        def link(i, k, length):
            if i != k and np.isfinite(length):
                edges[(i, k)] = min(edges.get((i, k), np.inf), length)

        chains = {}
        for contact in contacts:
            meet = node(("contact", contact.id), f"contact {contact.id}")
            for surface in (contact.a, contact.b):
                chain, anchor = self.bounds(surface.name)
                chains.setdefault(meet, []).append(chain)
                if anchor is not None:
                    key, label, point, length = anchor
                    link(meet, node(key, label, point), length)
        # two meeting points on one body, or on bodies of one tree: through their deepest
        # common joint
        for (i, first), (k, second) in itertools.combinations(chains.items(), 2):
            for chain_i, chain_k in itertools.product(first, second):
                common = chain_i.keys() & chain_k.keys()
                if common:
                    link(i, k, min(chain_i[j] + chain_k[j] for j in common))
        return names, position, edges

    def _chain(self, surface):
        """The bounds() of one surface, walking up its joints."""
        model = self.system.model
        frame = model.frames[surface.frame_id]
        spread = float(np.hypot(*surface.half_extents))   # from the centre to any point of it
        if surface.joint_id == 0:   # fixed in the world: the surface's centre itself
            centre = frame.placement.translation.copy()
            return {}, (("surface", surface.name), f"surface {surface.name}", centre, spread)
        length = float(np.linalg.norm(frame.placement.translation)) + spread
        chain, anchor = walk_to_anchor(model, surface.joint_id, length)
        if anchor is None:
            return chain, None
        joint, point, total = anchor
        return chain, (("joint", joint), f"joint {model.names[joint]}", point, total)


def walk_to_anchor(model, joint, length):
    """Bounds of the distance from points fixed on the body of `joint` (at most `length` from
    its origin) to the origin of each joint above it: ({joint id: bound}, anchor), the anchor
    (first joint of a robot mounted in the world, its fixed world origin, the bound to it) or
    None when the chain hangs from a free flyer or a joint kind this bound does not know."""
    chain = {}
    while True:
        chain[joint] = length
        kind = model.joints[joint].shortname()
        if kind == "JointModelFreeFlyer":
            return chain, None
        if not (_is_revolute(kind) or _is_prismatic(kind)):
            return chain, None   # a joint this bound does not know: no anchor, no claim
        # o_joint = o_parent + R_parent (offset + travel along the axis)
        travel = 0.0
        if _is_prismatic(kind):
            idx = model.joints[joint].idx_q
            travel = float(max(abs(model.lowerPositionLimit[idx]),
                               abs(model.upperPositionLimit[idx])))
        parent = model.parents[joint]
        if parent == 0:   # the first joint of a mounted robot: its placement is fixed
            return chain, (joint, model.jointPlacements[joint].translation.copy(), length + travel)
        length += float(np.linalg.norm(model.jointPlacements[joint].translation)) + travel
        joint = parent


def item_spheres(system):
    """Per collision item (System.geometries order): a fixed world point and a bound of the
    distance from it to any point of the item, whatever the configuration: for an item fixed
    in the world its bounding sphere, for one on a mounted robot its robot's first joint and the
    links' length; (nan point, inf) for an item on a free body (an object, a floating robot).
    Two items whose points are farther apart than the two bounds can never come closer than
    that gap: System drops such pairs when the scenario is loaded."""
    model = system.model
    points = np.full((len(system.geometries), 3), np.nan)
    bounds = np.full(len(system.geometries), np.inf)
    for index, item in enumerate(system.geometries):
        offset = float(np.linalg.norm(item.placement.translation)) + item.radius
        if item.joint_id == 0:
            points[index], bounds[index] = item.placement.translation, item.radius
            continue
        _, anchor = walk_to_anchor(model, item.joint_id, offset)
        if anchor is not None:
            points[index], bounds[index] = anchor[1], anchor[2]
    return points, bounds


REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
PRISMATIC = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"}


def _is_revolute(kind: str) -> bool:
    return kind in REVOLUTE


def _is_prismatic(kind: str) -> bool:
    return kind in PRISMATIC
