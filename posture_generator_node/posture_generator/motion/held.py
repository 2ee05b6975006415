"""Contacts held along a motion: A's frame stays at its location on B (6 equalities each).

The residual is the posture NLP's own (core.constraints.ContactPose) with the location fixed;
a contact being approached or left adds an offset along B's normal, so that A's patch stays
parallel to B's at that height (the approach/retreat of docs/contracts.md).
"""
import numpy as np
import pinocchio as pin

from ..core.constraints import ContactPose, Layout
from ..core.spatial import FLIP_X, rot_z


class HeldContacts:
    def __init__(self, system, contacts, locations: dict, lift: dict | None = None):
        """contacts: core Contact objects; locations: id -> (x, y, theta); lift: id -> height
        of A above B's surface along B's normal (m), 0 for a contact that touches."""
        self.system = system
        self.contacts = list(contacts)
        self.layout = Layout(system.model.nv, self.contacts)
        self.x = np.zeros(self.layout.n)
        for contact in self.contacts:
            self.x[self.layout.location(contact.id)] = locations[contact.id]
        self.blocks = [ContactPose(system, c, self.layout) for c in self.contacts]
        self.lift = np.array([float((lift or {}).get(c.id, 0.0)) for c in self.contacts])
        self.size = 6 * len(self.contacts)

    def set_lift(self, contact_id, height: float):
        self.lift[[c.id for c in self.contacts].index(contact_id)] = float(height)

    def residual(self, frames):
        """(values, Jacobian with respect to the tangent of q), 6 rows per contact."""
        nv = self.layout.nv
        if not self.contacts:
            return np.zeros(0), np.zeros((0, nv))
        values, jacobian = np.empty(self.size), np.empty((self.size, nv))
        for k, block in enumerate(self.blocks):
            v, j = block.calc(frames, self.x)
            v[2] -= self.lift[k]
            values[6 * k:6 * k + 6] = v
            jacobian[6 * k:6 * k + 6] = j[:, :nv]
        return values, jacobian

    def values(self, placements) -> np.ndarray:
        """The residual alone, from frame placements (no Jacobians: OMPL's many function calls)."""
        out = np.empty(self.size)
        for k, contact in enumerate(self.contacts):
            loc = self.x[self.layout.location(contact.id)]
            placement_a = placements[contact.a.frame_id]
            placement_b = placements[contact.b.frame_id]
            r_b = placement_b.rotation
            position = r_b.T @ (placement_a.translation - placement_b.translation)
            out[6 * k:6 * k + 3] = position - np.array([loc[0], loc[1], self.lift[k]])
            target = rot_z(loc[2]) @ FLIP_X
            out[6 * k + 3:6 * k + 6] = pin.log3(target.T @ r_b.T @ placement_a.rotation)
        return out

    def drift(self, frames) -> float:
        """Largest distance (m) of A's corners from where the location puts them on B (with
        the lift): the figure the 1 mm tolerance of a held contact is about."""
        worst = 0.0
        for k, contact in enumerate(self.contacts):
            loc = self.x[self.layout.location(contact.id)]
            placement_b = frames.frame(contact.b.frame_id)
            placement_a = frames.frame(contact.a.frame_id)
            c, s = np.cos(loc[2]), np.sin(loc[2])
            turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
            wanted_rotation = placement_b.rotation @ turn
            wanted_origin = placement_b.translation + placement_b.rotation @ np.array(
                [loc[0], loc[1], self.lift[k]])
            corners = contact.a.corners
            actual = corners @ placement_a.rotation.T + placement_a.translation
            wanted = corners @ wanted_rotation.T + wanted_origin
            worst = max(worst, float(np.max(np.linalg.norm(actual - wanted, axis=1))))
        return worst
