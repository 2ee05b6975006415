"""Gauss-Newton projection of a configuration onto the held-contact constraints.

Damped least squares on the contacts' residual with Pinocchio's frame Jacobians: each step is
the smallest tangent change (over the dofs allowed to move) that would zero the linearised
residual; joints are kept within their limits. Converges in a few steps from a point near the
constraint manifold (an interpolated waypoint), and says so when it does not.
"""
import numpy as np
import pinocchio as pin

from .frames import Frames

TOLERANCE = 1e-7       # m and rad: a projected waypoint's residual
MAX_STEPS = 25
DAMPING = 1e-6         # squared: keeps the step defined near singular arm configurations


class Projector:
    def __init__(self, system):
        self.system = system
        model = system.model
        self.lower = model.lowerPositionLimit.copy()
        self.upper = model.upperPositionLimit.copy()
        self.bounded = (np.abs(self.lower) < 1e10) & (np.abs(self.upper) < 1e10)
        # one-dof joints: their q index and tangent index
        single = [j for j in range(1, model.njoints)
                  if model.joints[j].nq == 1 and model.joints[j].nv == 1]
        self.revolute_q = np.array([model.joints[j].idx_q for j in single], int)
        self.revolute_v = np.array([model.joints[j].idx_v for j in single], int)

    def clamp(self, q: np.ndarray) -> np.ndarray:
        q = q.copy()
        b = self.bounded
        q[b] = np.clip(q[b], self.lower[b], self.upper[b])
        return q

    def project(self, q: np.ndarray, held, movable: np.ndarray | None = None,
                stiffness: np.ndarray | None = None):
        """(q on the manifold, its Frames) or (None, None) when Gauss-Newton does not converge.

        movable: boolean mask over the tangent dofs allowed to change (None: all); stiffness:
        per tangent dof, how much a change of it costs against the others' (the step is the
        least change in that weighted norm; None: all alike)."""
        model = self.system.model
        q = self.clamp(q)
        for _ in range(MAX_STEPS + 1):
            frames = Frames(self.system, q)
            values, jac = held.residual(frames)
            if not len(values) or np.max(np.abs(values)) < TOLERANCE:
                return q, frames
            scale = np.ones(model.nv) if stiffness is None else 1.0 / np.sqrt(stiffness)
            if movable is not None:
                scale = scale * movable
            for _ in range(4):
                # a joint at a limit that the step would push beyond is held there (active set)
                step = self._step(jac * scale, scale, values)
                blocked = self._pushing_limits(q, step)
                if not blocked.any():
                    break
                scale = scale * ~blocked
            q = self.clamp(pin.integrate(model, q, step))
        return None, None

    @staticmethod
    def _step(jac, scale, values):
        gram = jac @ jac.T
        gram[np.diag_indices_from(gram)] += DAMPING
        return -scale * (jac.T @ np.linalg.solve(gram, values))

    def _pushing_limits(self, q, step) -> np.ndarray:
        """Tangent dofs at a joint limit that `step` pushes further out."""
        blocked = np.zeros(len(step), bool)
        at_low = self.bounded & (q <= self.lower + 1e-9)
        at_high = self.bounded & (q >= self.upper - 1e-9)
        rows = self.revolute_v
        blocked[rows] = ((at_low[self.revolute_q] & (step[rows] < 0))
                         | (at_high[self.revolute_q] & (step[rows] > 0)))
        return blocked

    def clear(self, q, held, pairs, margin, movable=None, stiffness=None,
              clearance: float = 3e-3):
        """From q on the held contacts, the nearest configuration (Gauss-Newton, as project)
        that also keeps every pair at least margin + clearance apart: the pairs too close are
        pushed to that distance along their witness normals while the held contacts stay. For
        a redundant arm this is a self-motion (the elbow turns away); (None, None) if the
        pairs cannot all be cleared."""
        from ..core.constraints import PairDistances
        from ..core.curvature import cross

        model, system = self.system.model, self.system
        distances = PairDistances(system)
        mask = system.support_mask
        firsts = np.array([system.geometries[i].joint_id for i, _ in pairs], int)
        seconds = np.array([system.geometries[k].joint_id for _, k in pairs], int)
        target = margin + clearance
        for _ in range(MAX_STEPS):
            frames = Frames(system, q)
            values, jac = held.residual(frames)
            close = distances.closer_than(frames, pairs, target - 1e-4)
            if not close and (not len(values) or np.max(np.abs(values)) < TOLERANCE):
                return q, frames
            if close:
                rows = [pairs.index(p) for p in close]
                d, p1, p2, n = distances.compute(frames, close)
                lin, ang = frames.columns[:3], frames.columns[3:]
                along = n @ lin
                jc = ((along + cross(p2, n) @ ang) * mask[seconds[rows]]
                      - (along + cross(p1, n) @ ang) * mask[firsts[rows]])
                values = np.concatenate([values, d - target])
                jac = np.vstack([jac, jc])
            scale = np.ones(model.nv) if stiffness is None else 1.0 / np.sqrt(stiffness)
            if movable is not None:
                scale = scale * movable
            step = self._step(jac * scale, scale, values)
            q = self.clamp(pin.integrate(model, q, step))
        return None, None
