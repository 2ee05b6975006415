"""Collision checks of the swept motion between two waypoints, by bounding body-point motion.

Between two waypoints the robots' joints move linearly (as a joint_trajectory_controller
interpolates) and each free body's position linearly, its orientation along the shortest arc.
No point of a collision item then moves farther than a bound D_g computed from the joint
changes: sum over the joints j that move it of |dq_j| times rho_jg, the longest the chain from
joint j to the item can reach (link offsets plus the item's bounding sphere), plus, for an item
on a free body, the base's translation and its rotation angle times rho. A pair's distance
changes no faster than the two items move relative to each other, and a joint that moves both
items (the shoulder of an arm, for two links of its wrist) moves them rigidly together: the
pair's bound D is the sum over the joints that move one item but not the other (and the bases'
terms, unless both items ride on one base). A pair whose distance is d_a and d_b at the two
ends keeps at least (d_a + d_b - D) / 2 all along, so the segment is proven clear when that is
at least the margin (less CERTIFICATE_SLACK); otherwise it is cut in two and each half is
checked again (conservative advancement). Pairs whose bounding spheres stay apart by more than
the margin plus the items' motion need no distance computation at all.
"""
import numpy as np
import pinocchio as pin

from ..core.constraints import PairDistances

CERTIFICATE_SLACK = 5e-4   # m: what the proven lower bound may fall short of the margin


class SweptCollisions:
    def __init__(self, system):
        self.system = system
        self.distances = PairDistances(system)
        self.radii = np.array([g.radius for g in system.geometries])
        self.item_joints = np.array([g.joint_id for g in system.geometries], int)
        self.reach, roots = self._reach_bounds()
        self._indices = {}
        self.free_q = [system.model.joints[e.root_joint_id].idx_q
                       for e in system.entities.values() if e.root_joint_id]
        # per item: which free base carries it (index into free_q, -1: none), rho from the base
        self.root = np.array([self.free_q.index(idx) if idx >= 0 else -1 for idx, _ in roots],
                             int)
        self.root_rho = np.array([rho for _, rho in roots])
        self.free_index = np.array([[idx + k for k in range(7)] for idx in self.free_q],
                                   int).reshape(-1, 7)
        self.carried_items = self.root >= 0
        self.thickness = np.array([_half_thickness(g.shape) for g in system.geometries])
        self.box_centres, self.box_halves = _local_boxes(system.geometries)

    def _reach_bounds(self):
        """reach[i, g]: rho of tangent dof i for item g (0 when dof i does not move g); roots:
        per item, the idx_q of its free body's base (-1 for none) and rho from the base."""
        system, model = self.system, self.system.model
        n_items = len(system.geometries)
        reach = np.zeros((model.nv, n_items))
        roots = []
        for g, item in enumerate(system.geometries):
            offset = float(np.linalg.norm(item.placement.translation)) + item.radius
            chain = 0.0
            joint = item.joint_id
            root = (-1, 0.0)
            while joint > 0:
                jmodel = model.joints[joint]
                if jmodel.shortname() == "JointModelFreeFlyer":
                    root = (jmodel.idx_q, chain + offset)
                else:   # a prismatic dof moves points by its change; any other turns them
                    prismatic = "Prismatic" in jmodel.shortname()
                    rho = 1.0 if prismatic else chain + offset
                    if jmodel.nv > 1:   # planar, spherical: the larger of both, per dof
                        rho = max(rho, 1.0)
                    reach[jmodel.idx_v:jmodel.idx_v + jmodel.nv, g] = rho
                chain += float(np.linalg.norm(model.jointPlacements[joint].translation))
                joint = model.parents[joint]
            roots.append(root)
        return reach, roots

    def pair_bounds(self, q_a, q_b, pairs, rows=None) -> np.ndarray:
        """D per pair of the list `pairs` (or of its `rows`): how far the two items' points
        can move relative to each other between two configurations."""
        kept = self.pair_set(pairs)
        reach, same_base, first, second = kept.reach, kept.same_base, kept.first, kept.second
        if rows is not None:
            reach, same_base, first, second = reach[:, rows], same_base[rows], first[rows], \
                second[rows]
        dq = np.abs(pin.difference(self.system.model, q_a, q_b))
        bounds = dq @ reach
        if self.free_q:
            terms = self._base_terms(q_a, q_b)
            bounds += np.where(same_base, 0.0, terms[first] + terms[second])
        return bounds

    def _base_terms(self, q_a, q_b) -> np.ndarray:
        """Per item, how far its free base's motion moves it: translation plus turn times rho
        (the turn: the angle between the two orientations, along the shortest arc)."""
        free = self.free_index
        moved = np.linalg.norm(q_b[free[:, :3]] - q_a[free[:, :3]], axis=1)
        cosine = np.abs(np.einsum("ij,ij->i", q_a[free[:, 3:]], q_b[free[:, 3:]]))
        turned = 2.0 * np.arccos(np.minimum(cosine, 1.0))
        out = np.zeros(len(self.root))
        carried = self.carried_items
        out[carried] = moved[self.root[carried]] + turned[self.root[carried]] * self.root_rho[carried]
        return out

    def pair_set(self, pairs) -> "PairSet":
        """The arrays of a pair list, kept per list (a segment's list is asked for often)."""
        key = id(pairs)
        kept = self._indices.get(key)
        if kept is None or kept.pairs is not pairs:
            kept = self._indices[key] = PairSet(self, pairs)
            while len(self._indices) > 64:
                self._indices.pop(next(iter(self._indices)))
        return kept

    def chord(self, q_a, q_b, t: float) -> np.ndarray:
        """The executed path between two waypoints at fraction t: joints linear, free bodies'
        positions linear and orientations along the shortest arc (slerp)."""
        q = (1.0 - t) * q_a + t * q_b
        for idx_q in self.free_q:
            qa = pin.Quaternion(q_a[idx_q + 6], *q_a[idx_q + 3:idx_q + 6])
            qb = pin.Quaternion(q_b[idx_q + 6], *q_b[idx_q + 3:idx_q + 6])
            turn = qa.slerp(t, qb)
            q[idx_q + 3:idx_q + 7] = [turn.x, turn.y, turn.z, turn.w]
        return q

    def passes_through(self, lower, pairs) -> np.ndarray:
        """Rows of the pairs (lower bounds `lower`) that penetrate deeper than the thinner item's
        half thickness: one item is then across the other, not grazing it, and pushing them
        apart has no side to prefer."""
        return np.flatnonzero(lower < -self.pair_set(pairs).depth)

    def measured_motion(self, frames_a, frames_b, scale=None) -> float:
        """Largest displacement of a collision item between two configurations: its centre's
        plus its turn times its bounding radius (a measure for spacing waypoints, not a bound
        along the path); with `scale` (per item), the largest displacement times its scale."""
        if not len(self.radii):
            return 0.0
        centres_a, centres_b = frames_a.centres, frames_b.centres
        cos = (np.einsum("nij,nij->n", frames_a.rotations, frames_b.rotations) - 1.0) / 2.0
        angles = np.arccos(np.clip(cos, -1.0, 1.0))
        moved = np.linalg.norm(centres_b - centres_a, axis=1) + angles * self.radii
        return float(np.max(moved if scale is None else moved * scale))

    def lower_bounds(self, frames, pairs, reach: float, with_exact: bool = False):
        """Per pair (in order), a lower bound of its signed distance: coal's distance for the
        pairs whose bounding volumes (sphere and world axis-aligned box) are within `reach`
        (m) of each other, the larger of the two volumes' gaps for the others (with_exact:
        also the mask of the pairs that have coal's)."""
        if not len(pairs):
            return (np.zeros(0), np.zeros(0, bool)) if with_exact else np.zeros(0)
        gaps, exact = self._bounds(frames, self.pair_set(pairs), reach)
        return (gaps, exact) if with_exact else gaps

    def inherited_bounds(self, frames, pairs, reach: float, known, q_known, q):
        """lower_bounds (with their exact mask) at configuration q, from the bounds `known`
        at q_known: a pair cannot be closer than it was there less how far its items can
        move relative to each other in between (pair_bounds); only the pairs that bound
        leaves within `reach` are looked at again."""
        kept = self.pair_set(pairs)
        lower = known - self.pair_bounds(q_known, q, pairs)
        exact = np.zeros(len(lower), bool)
        rows = np.flatnonzero(lower < reach)
        if len(rows):
            fresh, fresh_exact = self._bounds(frames, kept, reach, rows)
            lower[rows] = np.where(fresh_exact, fresh, np.maximum(fresh, lower[rows]))
            exact[rows] = fresh_exact
        return lower, exact

    def _bounds(self, frames, kept, reach, rows=None):
        """(lower bounds, exact mask) of the pairs of `kept` (or of its rows): the bounding
        volumes' gaps first, coal for the pairs whose volumes are within `reach`."""
        first, second, radii = kept.first, kept.second, kept.radii
        if rows is not None:
            first, second, radii = first[rows], second[rows], radii[rows]
        centres = frames.centres
        offset = centres[first] - centres[second]
        gaps = np.sqrt(np.einsum("ij,ij->i", offset, offset)) - radii
        near = np.flatnonzero(gaps < reach)      # the boxes only where the spheres are near
        if len(near):
            box_centres, box_halves = frames.boxes(self.box_centres, self.box_halves)
            a, b = first[near], second[near]
            apart = np.maximum(np.abs(box_centres[a] - box_centres[b])
                               - box_halves[a] - box_halves[b], 0.0)
            gaps[near] = np.maximum(gaps[near], np.sqrt(np.einsum("ij,ij->i", apart, apart)))
        exact = gaps < reach
        near = np.flatnonzero(exact)
        if len(near):
            pairs = np.stack([first[near], second[near]], axis=1)
            gaps[near] = self.distances.distances(frames, list(map(tuple, pairs.tolist())))
        return gaps, exact

    def refine(self, frames, pairs, lower, exact, rows):
        """coal's distances, in place of the sphere gaps, for the pairs of `rows` that lack
        them (lower and exact as lower_bounds gave them, updated)."""
        rows = rows[~exact[rows]]
        if len(rows):
            lower[rows] = self.distances_of(frames, pairs, rows)
            exact[rows] = True

    def distances_of(self, frames, pairs, rows) -> np.ndarray:
        """coal's distances of the pairs of `rows`."""
        index = self.pair_set(pairs).index[rows]
        return self.distances.distances(frames, list(map(tuple, index.tolist())))

    @staticmethod
    def uncleared(lower_a, lower_b, pair_bounds: np.ndarray, margin) -> np.ndarray:
        """Rows of the pairs the certificate cannot clear on this segment (empty: clear)."""
        worst = 0.5 * (lower_a + lower_b - pair_bounds)
        return np.flatnonzero(worst < margin - CERTIFICATE_SLACK)


class PairSet:
    """A list of collision pairs as arrays: the items, their radii's sum, the reach of every
    dof that moves one item but not the other (nv x pairs), whether both ride on one free
    base, how deep they may sink into each other before one is across the other."""

    def __init__(self, sweep, pairs):
        self.pairs = pairs
        self.index = np.asarray(pairs, int).reshape(-1, 2)
        first, second = self.first, self.second = self.index[:, 0], self.index[:, 1]
        self.radii = sweep.radii[first] + sweep.radii[second]
        moves = sweep.reach > 0.0                                   # nv x items
        both = moves[:, first] & moves[:, second]
        self.reach = np.where(both, 0.0, sweep.reach[:, first] + sweep.reach[:, second])
        self.same_base = (sweep.root[first] >= 0) & (sweep.root[first] == sweep.root[second])
        self.depth = np.minimum(sweep.thickness[first], sweep.thickness[second])


def _half_thickness(shape) -> float:
    """Half the thinnest extent of a shape around its centre (its inscribed radius for a
    convex mesh): how deep another body may sink into it and still be on one side of it."""
    import coal
    if isinstance(shape, (coal.Capsule, coal.Sphere)):
        return float(shape.radius)
    if isinstance(shape, coal.Box):
        return float(np.min(shape.halfSide))
    if isinstance(shape, coal.Cylinder):
        return float(min(shape.radius, shape.halfLength))
    if isinstance(shape, coal.ConvexBase):
        from scipy.spatial import ConvexHull, QhullError
        points = np.asarray(shape.points())
        try:
            hull = ConvexHull(points)
        except (QhullError, ValueError):
            return 0.0
        centre = points[hull.vertices].mean(axis=0)
        return float(max(np.min(-(hull.equations[:, :3] @ centre + hull.equations[:, 3])), 0.0))
    return 0.0


def _local_boxes(items):
    """(centres, half extents) of every item's bounding box in its own frame (coal's)."""
    centres, halves = np.zeros((len(items), 3)), np.zeros((len(items), 3))
    for k, item in enumerate(items):
        item.shape.computeLocalAABB()
        low, high = np.asarray(item.shape.aabb_local.min_), np.asarray(item.shape.aabb_local.max_)
        centres[k], halves[k] = 0.5 * (low + high), 0.5 * (high - low)
    return centres, halves
