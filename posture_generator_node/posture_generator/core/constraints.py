"""The constraint blocks of the posture NLP.

Each block has a size, bounds, a fixed sparsity `structure(layout)` (rows x variables) and
`calc(kin, x)` returning its values and a dense Jacobian (q-columns with respect to the tangent v;
the NLP maps them to its variables), and `add_hessian(kin, curv, x, multipliers, hessian)` adding
the second derivatives of multipliers . values in the same coordinates (see curvature.py).
Forces are world-frame variables at the corners of surface A (the force A applies on B); the
location (x, y, theta) places A's centre on B's surface.
"""
import coal
import numpy as np
import pinocchio as pin

from .curvature import cross, wrench_on_twist
from .spatial import FLIP_X, rot_z, skew

CORNER_ROWS = np.repeat(np.arange(4), 3)  # the row of each of a contact's 12 force variables
# N: keeps the cone's gradient defined at zero tangential force. The row mu h - sqrt(|f_t|^2 + e^2)
# + e is exact at |f_t| = 0 and lets |f_t| exceed mu h by up to e as |f_t| grows: at 1e-3 N,
# bench_verdicts' heavy sticks had 'solved' postures whose corner forces of ~74 N (suction near
# its adhesion) lay 1.005e-3 N outside the true cone. At 1e-4 N the true cone holds within
# 1.1e-4 N (with the 1e-5 feasibility tolerance).
CONE_SMOOTHING = 1e-4
INF = 2e19
CURVATURE_DISTANCE = 0.05  # m: collision pairs this close to their margin enter the Hessian


class Layout:
    """Where each variable lives in x: the q increment, then per contact 3 location + 4x3 forces."""

    def __init__(self, nv: int, contacts):
        self.nv = nv
        self.offsets = {}
        n = nv
        for contact in contacts:
            self.offsets[contact.id] = n
            n += 15
        self.n = n

    def location(self, contact_id):
        start = self.offsets[contact_id]
        return slice(start, start + 3)

    def force(self, contact_id, corner):
        start = self.offsets[contact_id] + 3 + 3 * corner
        return slice(start, start + 3)

    def forces(self, contact_id):
        start = self.offsets[contact_id] + 3
        return slice(start, start + 12)


def contact_points(kin, contact) -> np.ndarray:
    placement = kin.frame(contact.a.frame_id)
    return contact.a.corners @ placement.rotation.T + placement.translation


class ContactPose:
    """A's frame sits on B's surface at (x, y) turned by theta, normals opposed (6 equalities)."""

    def __init__(self, system, contact, layout):
        self.contact, self.layout, self.system = contact, layout, system
        self.size = 6
        self.lower = np.zeros(6)
        self.upper = np.zeros(6)
        self.mask_a = system.support_mask[contact.a.joint_id].astype(float)
        self.mask_b = system.support_mask[contact.b.joint_id].astype(float)

    def structure(self):
        s = np.zeros((6, self.layout.n), bool)
        mask = self.system.support_mask
        s[:, :self.layout.nv] = mask[self.contact.a.joint_id] | mask[self.contact.b.joint_id]
        s[:, self.layout.location(self.contact.id)] = True
        return s

    def calc(self, kin, x):
        a, b = self.contact.a, self.contact.b
        loc = x[self.layout.location(self.contact.id)]
        placement_a, placement_b = kin.frame(a.frame_id), kin.frame(b.frame_id)
        r_a, r_b = placement_a.rotation, placement_b.rotation
        d = placement_a.translation - placement_b.translation
        omega_a, omega_b = kin.angular_jacobian(a.joint_id), kin.angular_jacobian(b.joint_id)
        values = np.empty(6)
        jac = np.zeros((6, self.layout.n))
        values[:3] = r_b.T @ d - np.array([loc[0], loc[1], 0.0])
        jac[:3, :self.layout.nv] = r_b.T @ (
            kin.point_jacobian(a.joint_id, placement_a.translation)
            - kin.point_jacobian(b.joint_id, placement_b.translation)
            + skew(d) @ omega_b)
        loc_cols = self.layout.location(self.contact.id).start
        jac[0, loc_cols] = -1.0
        jac[1, loc_cols + 1] = -1.0
        target = rot_z(loc[2]) @ FLIP_X
        error = target.T @ r_b.T @ r_a
        values[3:] = pin.log3(error)
        jlog = pin.Jlog3(error)
        jac[3:, :self.layout.nv] = jlog @ r_a.T @ (omega_a - omega_b)
        jac[3:, loc_cols + 2] = -jlog @ error.T @ target.T @ np.array([0.0, 0.0, 1.0])
        return values, jac

    def add_hessian(self, kin, curv, x, multipliers, hessian):
        """Position rows as products of body-attached vectors and points, orientation via log."""
        a, b = self.contact.a, self.contact.b
        nv = self.layout.nv
        theta_col = self.layout.location(self.contact.id).start + 2
        placement_a, placement_b = kin.frame(a.frame_id), kin.frame(b.frame_id)
        r_a, r_b = placement_a.rotation, placement_b.rotation
        mask_a, mask_b = self.mask_a[None], self.mask_b[None]
        # position rows: (R_B lambda) . (p_A - p_B), a direction of B times points of A and B
        c = r_b @ multipliers[:3]
        hessian[:nv, :nv] += curv.products((c[None], mask_b, False),
                                           (placement_a.translation[None], mask_a, True))
        hessian[:nv, :nv] += curv.products((-c[None], mask_b, False),
                                           (placement_b.translation[None], mask_b, True))
        self._add_orientation_hessian(curv, r_a, r_b, x[theta_col], multipliers[3:], hessian,
                                      theta_col)

    def _add_orientation_hessian(self, curv, r_a, r_b, theta, lam, hessian, theta_col):
        """lambda . log(E), E = T(theta)^T R_B^T R_A, each variable turning E on the right.

        Dof l turns E by e_l = R_A^T (w_l on A - w_l on B), theta by e_theta = E^T z, so
        D_m D_l = e_m^T M e_l + (R_A Jlog^T lambda) . R_A D_m e_l with M the derivative of
        lambda^T Jlog(E exp(u)) in u, taken by central differences of pinocchio's Jlog3.
        """
        nv = self.layout.nv
        target = rot_z(theta) @ FLIP_X
        error = target.T @ r_b.T @ r_a
        jlog = pin.Jlog3(error)
        turns = np.empty((nv + 1, 3))          # rows e_l (dofs), then e_theta
        relative = self.mask_a - self.mask_b
        world_turns = curv.ang * relative[:, None]                    # delta_l, world frame
        turns[:nv] = world_turns @ r_a
        turns[nv] = error.T @ np.array([0.0, 0.0, 1.0])
        step = 1e-5
        change = np.empty((3, 3))
        for k in range(3):
            offset = np.zeros(3)
            offset[k] = step
            change[k] = lam @ (pin.Jlog3(error @ pin.exp3(offset))
                               - pin.Jlog3(error @ pin.exp3(-offset))) / (2.0 * step)
        k_full = turns @ change @ turns.T                              # [m, l] over dofs+theta
        gamma = r_a @ jlog.T @ lam
        ang = curv.ang
        # R_A D_m e_l = -[A moves m] w_m x delta_l + (mask_a - mask_b)_l moves(l, m) w_m x w_l
        k_full[:nv, :nv] += (-self.mask_a[:, None] * (ang @ cross(world_turns, gamma).T)
                             + relative[None, :] * curv.moves_t
                             * (ang @ cross(ang, gamma).T))
        # D_m e_theta = -e_m x e_theta (E turned by dof m), D_theta of either is zero
        k_full[:nv, nv] += -(cross(turns[:nv], turns[nv][None])) @ (jlog.T @ lam)
        rows = np.r_[np.arange(nv), theta_col]
        hessian[np.ix_(rows, rows)] += k_full


class PatchInside:
    """A's four corners lie inside B's rectangle (8 inequalities on the location)."""

    def __init__(self, system, contact, layout):
        self.contact, self.layout = contact, layout
        self.size = 8
        hb = contact.b.half_extents
        self.upper = np.tile(hb, 4)
        self.lower = -self.upper
        self.corners = contact.a.corners[:, :2]

    def structure(self):
        s = np.zeros((8, self.layout.n), bool)
        s[:, self.layout.location(self.contact.id)] = True
        return s

    def calc(self, kin, x):
        loc_slice = self.layout.location(self.contact.id)
        px, py, theta = x[loc_slice]
        c, s = np.cos(theta), np.sin(theta)
        a, b = self.corners[:, 0], self.corners[:, 1]
        values = np.empty(8)
        values[0::2] = px + a * c + b * s
        values[1::2] = py + a * s - b * c
        jac = np.zeros((8, self.layout.n))
        start = loc_slice.start
        jac[0::2, start] = 1.0
        jac[1::2, start + 1] = 1.0
        jac[0::2, start + 2] = -a * s + b * c
        jac[1::2, start + 2] = a * c + b * s
        return values, jac

    def add_hessian(self, kin, curv, x, multipliers, hessian):
        col = self.layout.location(self.contact.id).start + 2
        theta = x[col]
        c, s = np.cos(theta), np.sin(theta)
        a, b = self.corners[:, 0], self.corners[:, 1]
        hessian[col, col] += (multipliers[0::2] @ (-a * c - b * s)
                              + multipliers[1::2] @ (-a * s + b * c))


class FrictionCones:
    """Each corner force in the (adhesive) cone around A's normal: mu (f_n + a) >= |f_t|."""

    def __init__(self, system, contact, layout):
        self.contact, self.layout, self.system = contact, layout, system
        self.size = 4
        self.lower = np.zeros(4)
        self.upper = np.full(4, INF)
        self.adhesion_per_point = contact.adhesion / 4.0

    def structure(self):
        s = np.zeros((4, self.layout.n), bool)
        s[:, :self.layout.nv] = self.system.support_mask[self.contact.a.joint_id]
        for k in range(4):
            s[k, self.layout.force(self.contact.id, k)] = True
        return s

    def calc(self, kin, x):
        mu, a = self.contact.mu, self.adhesion_per_point
        normal = kin.frame(self.contact.a.frame_id).rotation[:, 2]
        dnormal = -skew(normal) @ kin.angular_jacobian(self.contact.a.joint_id)
        force_cols = self.layout.forces(self.contact.id)
        forces = x[force_cols].reshape(4, 3)
        fn = forces @ normal
        tangential = forces - fn[:, None] * normal
        s = np.sqrt(np.einsum("kc,kc->k", tangential, tangential) + CONE_SMOOTHING ** 2)
        values = mu * (fn + a) - s + CONE_SMOOTHING
        jac = np.zeros((4, self.layout.n))
        # corner k's row depends on its own three force columns
        jac[CORNER_ROWS, np.arange(force_cols.start, force_cols.stop)] = \
            (mu * normal - tangential / s[:, None]).ravel()
        jac[:, :self.layout.nv] = ((mu + fn / s)[:, None] * forces) @ dnormal
        return values, jac

    def add_hessian(self, kin, curv, x, multipliers, hessian):
        """g = mu h - s(f, h) with h = n(q) . f: chain rule through (f, h), plus h's curvature."""
        mu, nv = self.contact.mu, self.layout.nv
        mask = self.system.support_mask[self.contact.a.joint_id].astype(float)[None]
        normal = kin.frame(self.contact.a.frame_id).rotation[:, 2]
        d_normal = curv.first(normal[None], mask, False)[0]           # nv x 3
        weight = np.zeros(3)
        for k in range(4):
            cols = self.layout.force(self.contact.id, k)
            f, lam = x[cols], multipliers[k]
            h = normal @ f
            s = np.sqrt(max(f @ f - h * h, 0.0) + CONE_SMOOTHING ** 2)
            g_h = mu + h / s
            g_ff = -np.eye(3) / s + np.outer(f, f) / s ** 3
            g_fh = -f * h / s ** 3
            g_hh = 1.0 / s + h * h / s ** 3
            dh_dq = d_normal @ f
            hessian[cols, cols] += lam * (g_ff + np.outer(g_fh, normal) + np.outer(normal, g_fh)
                                          + g_hh * np.outer(normal, normal))
            mixed = lam * (np.outer(g_fh + g_hh * normal, dh_dq) + g_h * d_normal.T)
            hessian[cols, :nv] += mixed
            hessian[:nv, cols] += mixed.T
            hessian[:nv, :nv] += lam * g_hh * np.outer(dh_dq, dh_dq)
            weight += lam * g_h * f
        hessian[:nv, :nv] += curv.weighted(normal[None], mask, weight[None], False)


class StaticTorques:
    """tau = G(q) - sum J^T f_received: zero on unactuated dofs, within effort on the others."""

    def __init__(self, system, contacts, layout):
        self.system, self.contacts, self.layout = system, contacts, layout
        nv = system.model.nv
        self.size = nv
        self.lower = np.zeros(nv)
        self.upper = np.zeros(nv)
        act = system.actuated_dofs
        self.lower[act] = -system.effort[act]
        self.upper[act] = system.effort[act]
        self.ancestor = system.dof_moves
        # per contact, as columns: the signed row selector (None when no dof moves either
        # surface), and the dofs that move A's corners
        self.signs, self.moves_a = {}, {}
        for contact in contacts:
            sign = self._sign(contact)
            self.signs[contact.id] = sign[:, None] if sign.any() else None
            self.moves_a[contact.id] = system.support_mask[contact.a.joint_id][:, None]

    def structure(self):
        s = np.zeros((self.size, self.layout.n), bool)
        s[:, :self.layout.nv] = True
        mask = self.system.support_mask
        for contact in self.contacts:
            rows = mask[contact.a.joint_id] | mask[contact.b.joint_id]
            s[np.ix_(rows, np.arange(self.layout.forces(contact.id).start,
                                     self.layout.forces(contact.id).stop))] = True
        return s

    def calc(self, kin, x):
        nv = self.layout.nv
        values = kin.gravity_torque.copy()
        jac = np.zeros((self.size, self.layout.n))
        jac[:, :nv] = kin.gravity_torque_dq
        lin, ang = kin.columns[:3].T, kin.columns[3:].T     # nv x 3: world twist of each dof
        for contact in self.contacts:
            # A receives -f and B +f at the same points: tau gains (J_A - J_B)^T f, so one signed
            # row selector covers both bodies (dofs moving both cancel, as they should).
            sign = self.signs[contact.id]
            if sign is None:
                continue  # environment against environment: no dofs
            points = contact_points(kin, contact)                        # 4 x 3
            forces = x[self.layout.forces(contact.id)].reshape(4, 3)
            # Dof i's column (v_i, w_i) sees the forces as one wrench (F, M) about the world
            # origin; M = sum_k p_k x f_k is the antisymmetric part of spread = sum_k p_k f_k^T.
            spread = points.T @ forces
            force = forces.sum(0)
            moment = np.array([spread[1, 2] - spread[2, 1], spread[2, 0] - spread[0, 2],
                               spread[0, 1] - spread[1, 0]])
            values += sign[:, 0] * (lin @ force + ang @ moment)
            # d/df_k: the velocity v_i + w_i x p_k of the point the force acts at
            point_columns = ang @ _skews(points)                         # nv x 12
            point_columns.reshape(nv, 4, 3)[:] += lin[:, None, :]
            jac[:, self.layout.forces(contact.id)] += sign * point_columns
            # The points are corners of A and move with it: dof j moves p_k by v_j + w_j x p_k,
            # which turns M by v_j x F + sum_k (w_j x p_k) x f_k = v_j x F + (spread - tr I) w_j.
            lin_force = lin @ skew(force)                                # row j: v_j x F
            trace = spread[0, 0] + spread[1, 1] + spread[2, 2]
            moment_motion = (lin_force + ang @ spread.T - trace * ang) * self.moves_a[contact.id]
            jac[:, :nv] += sign * (ang @ moment_motion.T
                                   + self._twist_turn(lin, ang, force, lin_force, moment))
        return values, jac

    def add_hessian(self, kin, curv, x, multipliers, hessian):
        """Contact forces analytically (curvature.wrench_on_twist), gravity by differencing
        Pinocchio's analytic gravity derivatives along each dof."""
        nv = self.layout.nv
        hessian[:nv, :nv] += self._gravity_hessian(kin, multipliers)
        mask = self.system.support_mask
        deeper = self.system.deeper_dof
        for contact in self.contacts:
            sign = self.signs[contact.id]
            if sign is None:
                continue
            points = contact_points(kin, contact)
            forces = x[self.layout.forces(contact.id)].reshape(4, 3)
            k, mixed = wrench_on_twist(curv, deeper, sign[:, 0] * multipliers, points, forces,
                                       mask[contact.a.joint_id].astype(float))
            hessian[:nv, :nv] += k
            for corner in range(4):
                cols = self.layout.force(contact.id, corner)
                hessian[:nv, cols] += mixed[corner]
                hessian[cols, :nv] += mixed[corner].T

    def _gravity_hessian(self, kin, multipliers):
        model = self.system.model
        data = self._spare_data()
        step = 1e-7
        base = multipliers @ kin.gravity_torque_dq
        rows = np.empty((model.nv, model.nv))
        tangent = np.zeros(model.nv)
        for dof in range(model.nv):
            tangent[dof] = step
            moved = pin.integrate(model, kin.q, tangent)
            tangent[dof] = 0.0
            rows[dof] = (multipliers @ pin.computeGeneralizedGravityDerivatives(model, data, moved)
                         - base) / step
        return rows

    def _spare_data(self):
        """A pinocchio Data of our own: the differencing must not move the evaluated kinematics."""
        if getattr(self, "_data", None) is None:
            self._data = self.system.model.createData()
        return self._data

    def _sign(self, contact):
        """+1 on dofs that move only A, -1 on those that move only B (A receives -f, B +f)."""
        mask = self.system.support_mask
        if contact.a.joint_id == 0:
            return -mask[contact.b.joint_id].astype(float)
        if contact.b.joint_id == 0:
            return mask[contact.a.joint_id].astype(float)
        return mask[contact.a.joint_id].astype(float) - mask[contact.b.joint_id]

    def _twist_turn(self, lin, ang, force, lin_force, torque):
        """[i, j] = d(S_i . W)/dv_j = (S_j x S_i) . W, where dof j moves dof i's joint.

        lin_force holds the rows v_j x F, which the caller has at hand."""
        x_lin = -ang @ skew(force)                           # -(w_j x f), row j
        x_ang = -lin_force - ang @ skew(torque)              # -(v_j x f) - (w_j x n), row j
        return (lin @ x_lin.T + ang @ x_ang.T) * self.ancestor


class CollisionMargins:
    """Signed distance (coal) of each geometry pair at least the margin."""

    def __init__(self, system, pairs, margin, layout):
        self.system, self.pairs, self.layout = system, pairs, layout
        self.size = len(pairs)
        self.lower = np.full(self.size, margin)
        self.upper = np.full(self.size, INF)
        geometries = system.geometries
        self.first = np.array([i for i, _ in pairs], int)
        self.second = np.array([k for _, k in pairs], int)
        self.mask_first = system.support_mask[[geometries[i].joint_id for i in self.first]] \
            if pairs else np.zeros((0, layout.nv), bool)
        self.mask_second = system.support_mask[[geometries[k].joint_id for k in self.second]] \
            if pairs else np.zeros((0, layout.nv), bool)
        self.distances = PairDistances(system)
        joints = np.array([g.joint_id for g in geometries], int)
        self.joint_first, self.joint_second = joints[self.first], joints[self.second]
        radii = np.array([_core_radius(g.shape) for g in geometries])
        self.radius_first = radii[self.first] if pairs else np.zeros(0)
        self.radius_second = radii[self.second] if pairs else np.zeros(0)

    def structure(self):
        s = np.zeros((self.size, self.layout.n), bool)
        s[:, :self.layout.nv] = self.mask_first | self.mask_second
        return s

    def calc(self, kin, x):
        jac = np.zeros((self.size, self.layout.n))
        if not self.size:
            return np.zeros(0), jac
        values, p1, p2, normals = self.distances.compute(kin, self.pairs)
        self.values, self.witnesses = values, (p1, p2, normals)
        # d(distance)/dv = n . (v(p2) - v(p1)); n . v(p) = n . S_lin + (p x n) . S_ang per dof
        lin, ang = kin.columns[:3], kin.columns[3:]
        along = normals @ lin
        jac[:, :self.layout.nv] = ((along + cross(p2, normals) @ ang) * self.mask_second
                                   - (along + cross(p1, normals) @ ang) * self.mask_first)
        return values, jac

    def near_cores(self, multipliers):
        """The pairs that enter the Hessian (see add_hessian): their multipliers, normals, core
        points, radii sums, and the rows' indices; None when there are none."""
        near = self.values < self.lower + CURVATURE_DISTANCE
        if not near.any():
            return None
        p1, p2, normals = (w[near] for w in self.witnesses)
        core1 = p1 - self.radius_first[near][:, None] * normals
        core2 = p2 + self.radius_second[near][:, None] * normals
        return (multipliers[near], normals, core1, core2,
                self.radius_first[near] + self.radius_second[near], np.flatnonzero(near))

    def add_hessian(self, kin, curv, x, multipliers, hessian):
        """The distance as |c2 - c1| - r1 - r2 between core points fixed on their bodies.

        Capsules and spheres are points or segments swept by a radius r: their witness points
        slide over the surface when a body turns, but the core points c = p -+ r n barely do,
        so treating those as fixed gives the distance's curvature, and the norm's own curvature
        |c2 - c1| adds the rest. Boxes (r = 0) get the flat-face value n . (p2 - p1). Only pairs
        within CURVATURE_DISTANCE of their margin count: the others' multipliers are ~0.
        """
        near = self.values < self.lower + CURVATURE_DISTANCE
        if not near.any():
            return
        p1, p2, normals = (w[near] for w in self.witnesses)
        multipliers = multipliers[near]
        radius_first, radius_second = self.radius_first[near], self.radius_second[near]
        core1 = p1 - radius_first[:, None] * normals
        core2 = p2 + radius_second[:, None] * normals
        weights = multipliers[:, None] * normals
        masks1, masks2 = self.mask_first[near].astype(float), self.mask_second[near].astype(float)
        nv = self.layout.nv
        hessian[:nv, :nv] += curv.weighted(np.vstack([core2, core1]), np.vstack([masks2, masks1]),
                                           np.vstack([weights, -weights]), True)
        rounded = (radius_first + radius_second) > 0.0
        if rounded.any():
            spread = (curv.first(core2[rounded], masks2[rounded], True)
                      - curv.first(core1[rounded], masks1[rounded], True))      # P x nv x 3
            along = np.einsum("plc,pc->pl", spread, normals[rounded])
            gap = np.linalg.norm(core2[rounded] - core1[rounded], axis=1)
            scale = multipliers[rounded] / np.maximum(gap, 1e-6)
            hessian[:nv, :nv] += (np.einsum("p,plc,pmc->lm", scale, spread, spread)
                                  - np.einsum("p,pl,pm->lm", scale, along, along))


class PairDistances:
    """coal distances of geometry pairs at one configuration (the items placed by Kinematics)."""

    # Bounding spheres rule a pair out only this far beyond a threshold, so that GJK's own
    # tolerance cannot make a pair the spheres ruled out come out closer than the threshold.
    SPHERE_SLACK = 1e-6

    def __init__(self, system):
        self.system = system
        self.request = coal.DistanceRequest()
        self.request.enable_signed_distance = True
        self.result = coal.DistanceResult()
        self.radii = np.array([g.radius for g in system.geometries])
        self._functors = system.distance_functors

    def compute(self, kin, pairs):
        """Signed distances, witness points and normals (from the first to the second)."""
        count = len(pairs)
        values, p1, p2, normals = np.empty(count), np.empty((count, 3)), np.empty((count, 3)), \
            np.empty((count, 3))
        result = self.result
        for row, distance in enumerate(self._distances(kin, pairs)):
            values[row] = distance
            p1[row] = result.getNearestPoint1()
            p2[row] = result.getNearestPoint2()
            normals[row] = result.normal
        return values, p1, p2, normals

    def distances(self, kin, pairs) -> np.ndarray:
        """The signed distances alone."""
        return np.fromiter(self._distances(kin, pairs), float, len(pairs))

    def closer_than(self, kin, pairs, threshold: float) -> list:
        """The pairs whose signed distance is below threshold.

        Most candidate pairs of a scenario are far apart: the bounding spheres around their
        placements settle those without coal (the shapes are at least as far apart as their
        spheres, and as deep in each other at most), coal the rest.
        """
        if not pairs:
            return []
        transforms = kin.geometry_placements
        centres = np.array([t.translation for t in transforms])
        index = np.asarray(pairs, int)
        first, second = index[:, 0], index[:, 1]
        gaps = np.linalg.norm(centres[first] - centres[second], axis=1) \
            - self.radii[first] - self.radii[second]
        maybe = [pairs[row] for row in np.flatnonzero(gaps < threshold + self.SPHERE_SLACK)]
        return [pair for pair, distance in zip(maybe, self._distances(kin, maybe))
                if distance < threshold]

    def _distances(self, kin, pairs):
        """Each pair's distance in turn, self.result holding its witnesses meanwhile."""
        transforms = kin.geometry_placements
        result, request = self.result, self.request
        for pair in pairs:
            functor = self._functors.get(pair)
            if functor is None:
                geometries = self.system.geometries
                functor = self._functors[pair] = coal.ComputeDistance(geometries[pair[0]].shape,
                                                                      geometries[pair[1]].shape)
            result.clear()
            yield functor(transforms[pair[0]], transforms[pair[1]], request, result)


def _skews(points) -> np.ndarray:
    """[skew(p_0) ... skew(p_3)] side by side (3 x 12): row vector w times it is the four
    w x p_k side by side, since (w x p)^T = w^T skew(p)."""
    out = np.zeros((3, 3 * len(points)))
    px, py, pz = points[:, 0], points[:, 1], points[:, 2]
    out[1, 0::3], out[2, 0::3] = pz, -py
    out[0, 1::3], out[2, 1::3] = -pz, px
    out[0, 2::3], out[1, 2::3] = py, -px
    return out


def _core_radius(shape) -> float:
    """The radius swept around a capsule's segment or a sphere's centre; 0 for other shapes."""
    if isinstance(shape, (coal.Capsule, coal.Sphere)):
        return float(shape.radius)
    return 0.0
