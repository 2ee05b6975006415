"""Static stability at a fixed configuration: a small LP over the contact forces.

Variables: a 3-D force at each corner of each contact's patch (the force A applies on B, as in
the posture NLP) and a margin s. Constraints:
  * static torques tau = G(q) + A f (core.constraints.StaticTorques, linear in f at fixed q):
    zero on every unactuated dof (each free body in equilibrium), within the URDF effort limits
    on the actuated ones;
  * each corner force inside the friction cone shifted by the suction pad's holding force,
    mu (f_n + adhesion/4) >= |f_t|, linearised as the inscribed 8-sided pyramid (so a force the
    LP accepts is inside the true cone), with every facet at least s newtons away.
Objective: maximise s (capped at MAX_MARGIN, the figure reported as the stability margin).
The waypoint is stable when the LP is feasible with s >= 0.

scipy's HiGHS (scipy.optimize.linprog, method "highs"): an exact LP in about a millisecond for
these 25 to 50 variables, from a maintained solver the scientific Python stack already ships,
rather than a QP solver whose objective (e.g. least-squares forces) the question does not need.
"""
import numpy as np
from scipy.optimize import linprog

from ..core.constraints import contact_points
from ..core.spatial import skew

FACETS = 8
MAX_MARGIN = 50.0       # N: beyond this the margin is reported as this
MAX_FORCE = 1e5         # N per corner component: keeps the LP bounded
COS_HALF_FACET = float(np.cos(np.pi / FACETS))
_ANGLES = 2.0 * np.pi * np.arange(FACETS) / FACETS


class StabilityCheck:
    def __init__(self, system):
        self.system = system
        self.unactuated = system.unactuated_dofs
        self.actuated = system.actuated_dofs
        self.effort = system.effort[self.actuated]
        mask = system.support_mask
        self.signs = {}
        for cid, contact in system.contacts.items():
            a, b = contact.a.joint_id, contact.b.joint_id
            if a == 0:
                sign = -mask[b].astype(float)
            elif b == 0:
                sign = mask[a].astype(float)
            else:
                sign = mask[a].astype(float) - mask[b]
            self.signs[cid] = sign

    def check(self, frames, contact_ids, guess: dict | None = None):
        """(margin s in N, forces {id: 4x3}, torques on the actuated dofs); margin None when no
        forces balance the configuration at all.

        First the forces closest to `guess` (the previous waypoint's) that balance the free
        bodies are tried: when they satisfy every constraint they prove the waypoint stable at
        a hundredth of the LP's cost (their slack is the margin reported); otherwise the LP
        maximises the margin."""
        contacts = [self.system.contacts[c] for c in contact_ids]
        nf = 12 * len(contacts)
        gravity = frames.gravity_torque()
        torque, cone, cone_bound = self._matrices(frames, contacts)
        u, a = self.unactuated, self.actuated
        if guess is not None and all(c.id in guess for c in contacts):
            f0 = np.concatenate([np.asarray(guess[c.id], float).ravel() for c in contacts])
        else:
            f0 = np.zeros(nf)
        if len(u) and nf:
            correction, *_ = np.linalg.lstsq(torque[u], -gravity[u] - torque[u] @ f0, rcond=None)
            f = f0 + correction
            balanced = np.max(np.abs(torque[u] @ f + gravity[u])) < 1e-6
        else:
            f, balanced = f0, not len(u)
        if balanced:
            tau = gravity + torque @ f
            slack = float(np.min(cone_bound - cone @ f, initial=MAX_MARGIN))
            if slack >= 0.0 and np.all(np.abs(tau[a]) <= self.effort):
                return min(slack, MAX_MARGIN), self._by_contact(contacts, f), tau[a]
        return self._linear_program(contacts, gravity, torque, cone, cone_bound)

    def _matrices(self, frames, contacts):
        """Static torques tau = G + T f, and the cone facets (cone f + s <= bound)."""
        nv, nf = self.system.model.nv, 12 * len(contacts)
        lin, ang = frames.columns[:3].T, frames.columns[3:].T          # nv x 3
        torque = np.zeros((nv, nf))
        cone = np.zeros((FACETS * 4 * len(contacts), nf))
        bound = np.zeros(len(cone))
        for k, contact in enumerate(contacts):
            points = contact_points(frames, contact)
            normal = frames.frame(contact.a.frame_id).rotation[:, 2]
            t1 = np.cross(normal, [1.0, 0.0, 0.0])
            if np.linalg.norm(t1) < 0.3:
                t1 = np.cross(normal, [0.0, 1.0, 0.0])
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(normal, t1)
            facets = (np.cos(_ANGLES)[:, None] * t1 + np.sin(_ANGLES)[:, None] * t2
                      - contact.mu * COS_HALF_FACET * normal)                 # FACETS x 3
            sign = self.signs[contact.id][:, None]
            for corner, point in enumerate(points):
                col = 12 * k + 3 * corner
                torque[:, col:col + 3] = sign * (lin + ang @ skew(point))
                rows = slice(FACETS * (4 * k + corner), FACETS * (4 * k + corner + 1))
                cone[rows, col:col + 3] = facets
                bound[rows] = contact.mu * COS_HALF_FACET * contact.adhesion / 4.0
        return torque, cone, bound

    def _linear_program(self, contacts, gravity, torque, cone, cone_bound):
        nf = torque.shape[1]
        u, a = self.unactuated, self.actuated
        a_ub = np.vstack([np.hstack([cone, np.ones((len(cone), 1))]),
                          np.hstack([torque[a], np.zeros((len(a), 1))]),
                          np.hstack([-torque[a], np.zeros((len(a), 1))])])
        b_ub = np.concatenate([cone_bound, self.effort - gravity[a], self.effort + gravity[a]])
        cost = np.zeros(nf + 1)
        cost[-1] = -1.0
        bounds = [(-MAX_FORCE, MAX_FORCE)] * nf + [(None, MAX_MARGIN)]
        a_eq = np.hstack([torque[u], np.zeros((len(u), 1))]) if len(u) else None
        result = linprog(cost, A_ub=a_ub if len(a_ub) else None,
                         b_ub=b_ub if len(b_ub) else None, A_eq=a_eq,
                         b_eq=-gravity[u] if len(u) else None, bounds=bounds, method="highs")
        if result.status != 0:
            return None, {}, None
        f = result.x[:nf]
        tau = gravity + torque @ f
        return float(result.x[-1]), self._by_contact(contacts, f), tau[a]

    @staticmethod
    def _by_contact(contacts, f):
        return {c.id: f[12 * k:12 * k + 12].reshape(4, 3) for k, c in enumerate(contacts)}
