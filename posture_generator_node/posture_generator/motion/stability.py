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

from ..core.curvature import cross
from . import profile

FACETS = 8
MAX_MARGIN = 50.0       # N: beyond this the margin is reported as this
MAX_FORCE = 1e5         # N per corner component: keeps the LP bounded
COS_HALF_FACET = float(np.cos(np.pi / FACETS))
_ANGLES = 2.0 * np.pi * np.arange(FACETS) / FACETS
_CORNERS = np.arange(4)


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
            f = f0 + _least_change(torque[u], -gravity[u] - torque[u] @ f0)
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
        torque = np.empty((nv, nf))
        cone = np.zeros((FACETS * 4 * len(contacts), nf))
        bound = np.empty(len(cone))
        for k, contact in enumerate(contacts):
            placement = frames.frame(contact.a.frame_id)
            rotation = placement.rotation
            points = contact.a.corners @ rotation.T + placement.translation   # 4 x 3
            normal = rotation[:, 2]
            t1 = np.array([0.0, normal[2], -normal[1]])        # normal x (1, 0, 0)
            if t1 @ t1 < 0.09:
                t1 = np.array([-normal[2], 0.0, normal[0]])    # normal x (0, 1, 0)
            t1 /= np.sqrt(t1 @ t1)
            t2 = cross(normal, t1)
            facets = (np.cos(_ANGLES)[:, None] * t1 + np.sin(_ANGLES)[:, None] * t2
                      - contact.mu * COS_HALF_FACET * normal)                 # FACETS x 3
            # each corner's columns: the dof's twist moving the corner, (v + w x p) per dof
            moved = lin[:, None, :] + cross(ang[:, None, :], points[None, :, :])   # nv x 4 x 3
            torque[:, 12 * k:12 * k + 12] = self.signs[contact.id][:, None] * moved.reshape(nv, 12)
            rows = slice(4 * FACETS * k, 4 * FACETS * (k + 1))
            block = cone[rows, 12 * k:12 * k + 12].reshape(4, FACETS, 4, 3)
            block[_CORNERS, :, _CORNERS, :] = facets          # the same facets at each corner
            cone[rows, 12 * k:12 * k + 12] = block.reshape(4 * FACETS, 12)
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
        profile.count("force LPs")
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


def _least_change(matrix, rhs) -> np.ndarray:
    """The least-norm x with matrix x = rhs (normal equations of the few equilibrium rows;
    least squares when they are dependent)."""
    gram = matrix @ matrix.T
    try:
        return matrix.T @ np.linalg.solve(gram + 1e-12 * np.trace(gram) * np.eye(len(gram)), rhs)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(matrix, rhs, rcond=None)[0]
