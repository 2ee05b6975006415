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
        self.reach, roots = self._reach_bounds()
        self._indices = {}
        self.free_q = [system.model.joints[e.root_joint_id].idx_q
                       for e in system.entities.values() if e.root_joint_id]
        # per item: which free base carries it (index into free_q, -1: none), rho from the base
        self.root = np.array([self.free_q.index(idx) if idx >= 0 else -1 for idx, _ in roots],
                             int)
        self.root_rho = np.array([rho for _, rho in roots])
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

    def motion_bounds(self, q_a, q_b) -> np.ndarray:
        """D_g for every collision item between two configurations."""
        dq = np.abs(pin.difference(self.system.model, q_a, q_b))
        return dq @ self.reach + self._base_terms(q_a, q_b)

    def pair_bounds(self, q_a, q_b, pairs) -> np.ndarray:
        """D per pair (rows of `pairs`, an index array from `index`): how far the two items'
        points can move relative to each other between two configurations."""
        reach, same_base = self._pair_reach(pairs)
        dq = np.abs(pin.difference(self.system.model, q_a, q_b))
        bounds = dq @ reach
        if self.free_q:
            terms = self._base_terms(q_a, q_b)
            bounds += np.where(same_base, 0.0, terms[pairs[:, 0]] + terms[pairs[:, 1]])
        return bounds

    def _base_terms(self, q_a, q_b) -> np.ndarray:
        """Per item, how far its free base's motion moves it: translation plus turn times rho."""
        moved = np.zeros(len(self.free_q))
        turned = np.zeros(len(self.free_q))
        for k, idx_q in enumerate(self.free_q):
            moved[k] = np.linalg.norm(q_b[idx_q:idx_q + 3] - q_a[idx_q:idx_q + 3])
            qa = pin.Quaternion(q_a[idx_q + 6], *q_a[idx_q + 3:idx_q + 6])
            qb = pin.Quaternion(q_b[idx_q + 6], *q_b[idx_q + 3:idx_q + 6])
            turned[k] = qa.angularDistance(qb)
        carried = self.root >= 0
        out = np.zeros(len(self.root))
        out[carried] = moved[self.root[carried]] + turned[self.root[carried]] * self.root_rho[carried]
        return out

    def _pair_reach(self, pairs):
        """(nv x pairs reach without the dofs that move both items, pairs on one base)."""
        key = ("reach", pairs.tobytes())
        kept = self._indices.get(key)
        if kept is None:
            first, second = pairs[:, 0], pairs[:, 1]
            moves = self.reach > 0.0                         # nv x items
            both = moves[:, first] & moves[:, second]
            reach = np.where(both, 0.0, self.reach[:, first] + self.reach[:, second])
            same_base = (self.root[first] >= 0) & (self.root[first] == self.root[second])
            kept = self._indices[key] = (reach, same_base)
            self._trim()
        return kept

    def index(self, pairs) -> np.ndarray:
        """The pairs as an n x 2 array (kept per list: a segment's list is asked for often)."""
        if isinstance(pairs, np.ndarray):
            return pairs
        key = id(pairs)
        kept = self._indices.get(key)
        if kept is None or kept[0] is not pairs or len(kept[1]) != len(pairs):
            kept = self._indices[key] = (pairs, np.asarray(pairs, int).reshape(-1, 2))
            self._trim()
        return kept[1]

    def _trim(self):
        while len(self._indices) > 128:
            self._indices.pop(next(iter(self._indices)))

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
        index = self.index(pairs)
        depth = np.minimum(self.thickness[index[:, 0]], self.thickness[index[:, 1]])
        return np.flatnonzero(lower < -depth)

    def measured_motion(self, frames_a, frames_b) -> float:
        """Largest displacement of a collision item between two configurations: its centre's
        plus its turn times its bounding radius (a measure for spacing waypoints, not a bound
        along the path)."""
        if not len(self.radii):
            return 0.0
        centres_a, centres_b = frames_a.centres, frames_b.centres
        cos = (np.einsum("nij,nij->n", frames_a.rotations, frames_b.rotations) - 1.0) / 2.0
        angles = np.arccos(np.clip(cos, -1.0, 1.0))
        return float(np.max(np.linalg.norm(centres_b - centres_a, axis=1) + angles * self.radii))

    def lower_bounds(self, frames, pairs, reach: float, with_exact: bool = False):
        """Per pair (in order), a lower bound of its signed distance: coal's distance for the
        pairs whose bounding volumes (sphere and world axis-aligned box) are within `reach`
        (m) of each other, the larger of the two volumes' gaps for the others (with_exact:
        also the mask of the pairs that have coal's)."""
        if not len(pairs):
            return (np.zeros(0), np.zeros(0, bool)) if with_exact else np.zeros(0)
        centres = frames.centres
        index = self.index(pairs)
        first, second = index[:, 0], index[:, 1]
        offset = centres[first] - centres[second]
        gaps = (np.sqrt(np.einsum("ij,ij->i", offset, offset))
                - self.radii[first] - self.radii[second])
        box_centres, box_halves = frames.boxes(self.box_centres, self.box_halves)
        apart = np.maximum(np.abs(box_centres[first] - box_centres[second])
                           - box_halves[first] - box_halves[second], 0.0)
        gaps = np.maximum(gaps, np.sqrt(np.einsum("ij,ij->i", apart, apart)))
        exact = gaps < reach
        near = np.flatnonzero(exact)
        if len(near):
            gaps[near] = self.distances.distances(frames, list(map(tuple, index[near].tolist())))
        return (gaps, exact) if with_exact else gaps

    def refine(self, frames, pairs, lower, exact, rows):
        """coal's distances, in place of the sphere gaps, for the pairs of `rows` that lack
        them (lower and exact as lower_bounds gave them, updated)."""
        rows = rows[~exact[rows]]
        if len(rows):
            index = self.index(pairs)[rows]
            lower[rows] = self.distances.distances(frames, list(map(tuple, index.tolist())))
            exact[rows] = True

    @staticmethod
    def uncleared(lower_a, lower_b, pair_bounds: np.ndarray, margin) -> np.ndarray:
        """Rows of the pairs the certificate cannot clear on this segment (empty: clear)."""
        worst = 0.5 * (lower_a + lower_b - pair_bounds)
        return np.flatnonzero(worst < margin - CERTIFICATE_SLACK)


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
