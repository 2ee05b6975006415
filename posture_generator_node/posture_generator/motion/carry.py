"""Free bodies carried by the held contacts: coordinates without closed chains.

When every free body (object, floating base) is held by one held contact to a body placed
before it (the world, a robot, a free body placed earlier) and no held contact is left over,
a configuration is the moving robot joints alone: each free body's pose follows from its
holder's placement and the contact's location. A straight line in these joints is then the
motion a user expects (the robots move joint by joint, the objects ride along), and OMPL can
sample that space as it is, without projections.
"""
import numpy as np
import pinocchio as pin

from ..core.spatial import FLIP_X, rot_z


class Carried:
    """Coordinates in which the held contacts hold by construction: the robots' moving joints
    only, each free body placed by the held contact that attaches it to a body placed before it
    (the world, a robot, a free body attached earlier). Exists when the held contacts form such
    a tree over the free bodies with none left over (no closed chain): then the manifold is the
    joints' own space and OMPL samples it directly, without projections."""

    def __init__(self, system, held, locations, q_from, q_to):
        model = system.model
        self.system, self.q_ref, self.locations = system, q_from.copy(), locations
        moving = np.abs(pin.difference(model, q_from, q_to)) > 1e-9
        mask = system.support_mask
        for contact in held:
            moving |= mask[contact.a.joint_id] | mask[contact.b.joint_id]
        joints = [j for e in system.entities.values() for _, j in e.actuated_joints
                  if moving[model.joints[j].idx_v]]
        self.idx_q = np.array([model.joints[j].idx_q for j in joints], int)
        self.n = len(self.idx_q)
        self.chain = self._attachments(system, held)

    @staticmethod
    def _attachments(system, held):
        """[(root joint id, contact, the free body's surface is A)] in placing order, or None."""
        free = {e.root_joint_id for e in system.entities.values() if e.root_joint_id}
        placed, chain, left = {0}, [], list(held)
        model = system.model

        def root_of(joint_id):
            while joint_id and joint_id not in free:
                joint_id = model.parents[joint_id]
            return joint_id

        progress = True
        while free - placed and progress:
            progress = False
            for contact in list(left):
                root_a, root_b = root_of(contact.a.joint_id), root_of(contact.b.joint_id)
                for root, other, is_a in ((root_a, root_b, True), (root_b, root_a, False)):
                    if root and root not in placed and other in placed:
                        chain.append((root, contact, is_a))
                        placed.add(root)
                        left.remove(contact)
                        progress = True
                        break
        if free - placed or left:
            return None
        return chain

    def to_q(self, x) -> np.ndarray:
        system, model, data = self.system, self.system.model, self.system.data
        q = self.q_ref.copy()
        q[self.idx_q] = np.asarray(x, float)
        for root, contact, is_a in self.chain:
            # the placements this body's pose depends on: its holder's surface and its own
            pin.forwardKinematics(model, data, q)
            mine, other = (contact.a, contact.b) if is_a else (contact.b, contact.a)
            other_frame = pin.updateFramePlacement(model, data, other.frame_id)
            mine_frame = pin.updateFramePlacement(model, data, mine.frame_id)
            loc = self.locations[contact.id]
            relation = pin.SE3(rot_z(loc[2]) @ FLIP_X, np.array([loc[0], loc[1], 0.0]))
            target = other_frame * (relation if is_a else relation.inverse())
            relative = data.oMi[root].actInv(mine_frame)
            idx = model.joints[root].idx_q
            q[idx:idx + 7] = pin.SE3ToXYZQUAT(target * relative.inverse())
        return q

    def from_q(self, q) -> np.ndarray:
        return np.asarray(q, float)[self.idx_q].copy()


    def interpolate(self, q_from, q_to, s: float) -> np.ndarray:
        """The configuration at s of the straight line in these coordinates."""
        a, b = self.from_q(q_from), self.from_q(q_to)
        return self.to_q(a + s * (b - a))
