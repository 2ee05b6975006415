"""Collision checks of the swept motion between two waypoints, by bounding body-point motion.

Between two waypoints the robots' joints move linearly (as a joint_trajectory_controller
interpolates) and each free body's position linearly, its orientation along the shortest arc.
No point of a collision item then moves farther than a bound D_g computed from the joint
changes: sum over the joints j that move it of |dq_j| times rho_jg, the longest the chain from
joint j to the item can reach (link offsets plus the item's bounding sphere), plus, for an item
on a free body, the base's translation and its rotation angle times rho. A pair whose distance
is d_a and d_b at the two ends keeps at least (d_a + d_b - D_1 - D_2) / 2 all along (the
distance changes no faster than the two items' points move), so the segment is proven clear
when that is at least the margin (less CERTIFICATE_SLACK); otherwise it is cut in two and each
half is checked again (conservative advancement). Pairs whose bounding spheres stay apart by
more than the margin plus the items' motion need no distance computation at all.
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
        self.reach, self.roots = self._reach_bounds()
        self._indices = {}
        self.free_q = [system.model.joints[e.root_joint_id].idx_q
                       for e in system.entities.values() if e.root_joint_id]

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
                else:
                    prismatic = "Prismatic" in jmodel.shortname()
                    reach[jmodel.idx_v, g] = 1.0 if prismatic else chain + offset
                chain += float(np.linalg.norm(model.jointPlacements[joint].translation))
                joint = model.parents[joint]
            roots.append(root)
        return reach, roots

    def motion_bounds(self, q_a, q_b) -> np.ndarray:
        """D_g for every collision item between two configurations."""
        model = self.system.model
        dq = np.abs(pin.difference(model, q_a, q_b))
        bounds = dq @ self.reach
        for g, (idx_q, rho) in enumerate(self.roots):
            if idx_q >= 0:
                translation = np.linalg.norm(q_b[idx_q:idx_q + 3] - q_a[idx_q:idx_q + 3])
                qa = pin.Quaternion(q_a[idx_q + 6], *q_a[idx_q + 3:idx_q + 6])
                qb = pin.Quaternion(q_b[idx_q + 6], *q_b[idx_q + 3:idx_q + 6])
                angle = qa.angularDistance(qb)
                bounds[g] += translation + angle * rho
        return bounds

    def index(self, pairs) -> np.ndarray:
        """The pairs as an n x 2 array (kept per list: a segment's list is asked for often)."""
        if isinstance(pairs, np.ndarray):
            return pairs
        key = id(pairs)
        kept = self._indices.get(key)
        if kept is None or kept[0] is not pairs or len(kept[1]) != len(pairs):
            kept = self._indices[key] = (pairs, np.asarray(pairs, int).reshape(-1, 2))
            if len(self._indices) > 64:
                self._indices.pop(next(iter(self._indices)))
        return kept[1]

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

    def lower_bounds(self, frames, pairs, reach: float) -> np.ndarray:
        """Per pair (in order), a lower bound of its signed distance: coal's distance for the
        pairs whose bounding spheres are within `reach` (m), the sphere gap for the others."""
        if not len(pairs):
            return np.zeros(0)
        centres = frames.centres
        index = self.index(pairs)
        gaps = (np.linalg.norm(centres[index[:, 0]] - centres[index[:, 1]], axis=1)
                - self.radii[index[:, 0]] - self.radii[index[:, 1]])
        near = np.flatnonzero(gaps < reach)
        if len(near):
            gaps[near] = self.distances.distances(frames, list(map(tuple, index[near].tolist())))
        return gaps

    def uncleared(self, pairs, lower_a, lower_b, bounds: np.ndarray, margin) -> np.ndarray:
        """Rows of the pairs the certificate cannot clear on this segment (empty: clear)."""
        if not len(pairs):
            return np.zeros(0, int)
        index = self.index(pairs)
        worst = 0.5 * (lower_a + lower_b - bounds[index[:, 0]] - bounds[index[:, 1]])
        return np.flatnonzero(worst < margin - CERTIFICATE_SLACK)
