"""Gauss-Newton projection of a configuration onto the held-contact constraints, optionally
pushing the collision pairs that come too close away at the same time.

Damped least squares on the contacts' residual with Pinocchio's frame Jacobians: each step is
the smallest tangent change (over the dofs allowed to move) that would zero the linearised
residual; a joint at a limit that the step would push beyond is held there (an active set), so
that a wrist at its limit leaves the work to the other joints instead of stalling the
iteration. Converges in a few steps from a point near the constraint manifold (an interpolated
waypoint), and says so when it does not.

With pairs to keep clear, every pair closer than the target distance adds a row that moves it
to the target along its witness normal (coal's witness points: the distance's first-order
change), the held contacts' rows staying: for a redundant arm the least change that does both
is a self-motion (the elbow turns away, the wrist unfolds), for a held object the robots carry
it off the floor. A pair is a row only while it is too close (an inequality, made active when
violated), so that pairs already clear do not pin the configuration.
"""
import numpy as np
import pinocchio as pin

from ..core.constraints import PairDistances
from ..core.curvature import cross
from . import profile
from .frames import Frames

TOLERANCE = 1e-7       # m and rad: a projected waypoint's residual
MAX_STEPS = 25
DAMPING = 1e-6         # squared: keeps the step defined near singular arm configurations
PUSH_TOLERANCE = 5e-4  # m: a pushed pair may end this much short of its target
PUSH_STEPS = 8         # Gauss-Newton steps that push; the held contacts alone after them
PUSH_BAND = 1e-3       # m beyond the target: pairs this near keep their distance in a push
PUSH_PROGRESS = 1e-4   # m: a push that gains less in a step has gone as far as it can
PUSH_STEP = 0.01       # m: the most one step asks a pair to move
PUSH_DAMPING = 1e-4    # squared: the push's steps stay short where its rows are near-singular


class Projector:
    def __init__(self, system, sweep):
        self.system, self.sweep = system, sweep
        model = system.model
        self.lower = model.lowerPositionLimit.copy()
        self.upper = model.upperPositionLimit.copy()
        self.bounded = (np.abs(self.lower) < 1e10) & (np.abs(self.upper) < 1e10)
        # one-dof joints: their q index and tangent index
        single = [j for j in range(1, model.njoints)
                  if model.joints[j].nq == 1 and model.joints[j].nv == 1]
        self.revolute_q = np.array([model.joints[j].idx_q for j in single], int)
        self.revolute_v = np.array([model.joints[j].idx_v for j in single], int)
        self.distances = PairDistances(system)
        self.item_joint = np.array([g.joint_id for g in system.geometries], int)

    def clamp(self, q: np.ndarray) -> np.ndarray:
        q = q.copy()
        b = self.bounded
        q[b] = np.clip(q[b], self.lower[b], self.upper[b])
        return q

    def project(self, q: np.ndarray, held, movable: np.ndarray | None = None,
                stiffness: np.ndarray | None = None, pairs=None, target: float | None = None):
        """(q on the manifold, its Frames) or (None, None) when Gauss-Newton does not converge.

        movable: boolean mask over the tangent dofs allowed to change (None: all); stiffness:
        per tangent dof, how much a change of it costs against the others' (the step is the
        least change in that weighted norm; None: all alike).

        pairs and target: also push the collision pairs (System.geometries index pairs)
        closer than `target` (m) towards it, in the null space of the held contacts (they
        keep priority: the push takes what freedom they leave), as far as that freedom goes:
        the result holds the contacts, and the pairs are at the target, or as far from it as
        the push could get them before it stopped making progress (the caller checks the
        margin)."""
        model = self.system.model
        q = self.clamp(q)
        scale = np.ones(model.nv) if stiffness is None else 1.0 / np.sqrt(stiffness)
        if movable is not None:
            scale = scale * movable
        best, best_nearest = None, -np.inf   # of the pushed iterates that hold the contacts
        for step_number in range(MAX_STEPS + 1):
            profile.count("pushed steps" if pairs else "projection steps")
            frames = Frames(self.system, q)
            values, jac = held.residual(frames)
            held_ok = not len(values) or np.max(np.abs(values)) < TOLERANCE
            pushing = pairs and step_number < PUSH_STEPS
            push = self._push_rows(frames, pairs, target) if pushing else None
            if push is None:
                if held_ok:   # the push's best iterate unless this one went as far
                    return best if best is not None and step_number >= PUSH_STEPS else (q, frames)
            elif held_ok:
                nearest = float(np.min(push[0])) + target
                if nearest >= target - PUSH_TOLERANCE:
                    return q, frames
                if nearest < best_nearest + PUSH_PROGRESS:   # as far as the push goes
                    return (q, frames) if nearest > best_nearest else best
                best, best_nearest = (q, frames), nearest
            step = self._bounded_step(q, jac, scale, values, push)
            q = self.clamp(pin.integrate(model, q, step))
        return best if best is not None else (None, None)

    def _push_rows(self, frames, pairs, target):
        """(residuals, rows) of the pairs near the target: the ones closer than it move to it
        along their witness normals, the ones just beyond it (PUSH_BAND) keep their distance,
        so that pushing one pair does not bring another in; None when no pair is near."""
        volumes = self.sweep.lower_bounds(frames, pairs, -np.inf)   # bounding volumes' gaps
        rows = np.flatnonzero(volumes < target + PUSH_BAND)
        if not len(rows):
            return None
        index = self.sweep.pair_set(pairs).index[rows]
        d, p1, p2, n = self.distances.compute(frames, list(map(tuple, index.tolist())))
        near = d < target + PUSH_BAND
        if not near.any():
            return None
        index, d, p1, p2, n = index[near], d[near], p1[near], p2[near], n[near]
        mask = self.system.support_mask
        lin, ang = frames.columns[:3], frames.columns[3:]
        along = n @ lin
        rows = ((along + cross(p2, n) @ ang) * mask[self.item_joint[index[:, 1]]]
                - (along + cross(p1, n) @ ang) * mask[self.item_joint[index[:, 0]]])
        # a step asks at most PUSH_STEP of each pair: the witness normals are a first-order
        # picture, poor for deep penetrations
        return np.clip(d - target, -PUSH_STEP, 0.0), rows

    def _bounded_step(self, q, jac, scale, values, push=None):
        """The damped least-squares step for the held contacts, plus the push's in their null
        space, with the joints it would push beyond a limit held there (a few rounds: holding
        one joint may make the step push another)."""
        step = np.zeros(len(scale))
        for _ in range(6):
            step = self._step(jac * scale, scale, values, push)
            blocked = self._pushing_limits(q, step)
            if not blocked.any():
                break
            scale = scale * ~blocked
        return step

    @staticmethod
    def _step(jac, scale, values, push=None):
        """In the scaled dofs z (q's change is scale * z): the least z that zeroes the
        linearised held residual, plus the least change within its null space that moves the
        pushed pairs to their targets (linearised after the first part)."""
        if len(values):
            gram = jac @ jac.T
            gram[np.diag_indices_from(gram)] += DAMPING
            solve = np.linalg.solve
            z = -(jac.T @ solve(gram, values))
        else:
            z = np.zeros(len(scale))
        if push is not None:
            residual, rows = push
            rows = rows * scale
            if len(values):   # the rows as seen through the held contacts' null space
                rows = rows - (rows @ jac.T) @ np.linalg.solve(gram, jac)
            push_gram = rows @ rows.T
            push_gram[np.diag_indices_from(push_gram)] += PUSH_DAMPING
            z = z - rows.T @ np.linalg.solve(push_gram, residual + rows @ z)
        return scale * z

    def _pushing_limits(self, q, step) -> np.ndarray:
        """Tangent dofs at a joint limit that `step` pushes further out."""
        blocked = np.zeros(len(step), bool)
        at_low = self.bounded & (q <= self.lower + 1e-9)
        at_high = self.bounded & (q >= self.upper - 1e-9)
        rows = self.revolute_v
        blocked[rows] = ((at_low[self.revolute_q] & (step[rows] < 0))
                         | (at_high[self.revolute_q] & (step[rows] > 0)))
        return blocked
