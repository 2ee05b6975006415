"""The posture NLP in Ipopt's TNLP shape: sizes, bounds, fixed sparsity, f, grad f, g, Jacobian
and the Hessian of the Lagrangian.

Kinematics, Jacobians and distances are computed once per x and shared by every callback.
"""
import time

import numpy as np
import pinocchio as pin

from .compiled_parts import CompiledParts
from .constraints import (INF, CollisionMargins, ContactPose, FrictionCones, Layout, PatchInside,
                          StaticTorques)
from .curvature import Curvature
from .kinematics import Kinematics

FEASIBILITY_TOLERANCE = 1e-5  # largest accepted violation of any constraint (m, rad, N, N m)


class PostureNLP:
    """compiled: the System's CompiledModel (compiled.py) evaluates the smooth rows, their
    derivatives and Hessian; without it the Python blocks of constraints.py do (same rows, same
    order, a declared sparsity that is a superset of the true one)."""

    def __init__(self, system, contacts, q_ref, fixed_locations, goal, weights, collision_pairs,
                 margin, compiled=None):
        self.system, self.contacts, self.q_ref = system, contacts, q_ref
        self.layout = Layout(system.model.nv, contacts)
        self.goal = goal
        self.w_object = float(weights.get("object_distance", 1.0))
        self.w_torque = float(weights.get("torque", 1e-4))
        # A small pull towards the initial guess: the thesis's objective leaves whole families of
        # configurations equally good (redundant arms), and Ipopt's quasi-Newton steps crawl
        # along such flat valleys. The pull makes the optimum unique and keeps the warm start.
        self.w_regularization = float(weights.get("regularization", 1e-3))
        self.keep_best, self.best_x, self.best_f = False, None, float("inf")
        self.stop_when_feasible = False   # the feasibility phase: the first valid posture will do
        self.stall_window, self.stalled, self._violations = None, False, []
        self.blocks = []
        for contact in contacts:
            self.blocks += [ContactPose(system, contact, self.layout),
                            PatchInside(system, contact, self.layout),
                            FrictionCones(system, contact, self.layout)]
        self.torques = StaticTorques(system, contacts, self.layout)
        self.collisions = CollisionMargins(system, collision_pairs, margin, self.layout)
        self.blocks += [self.torques, self.collisions]
        self.structure = np.vstack([b.structure() for b in self.blocks])
        self.rows, self.cols = np.nonzero(self.structure)
        self.cl = np.concatenate([b.lower for b in self.blocks])
        self.cu = np.concatenate([b.upper for b in self.blocks])
        self.lb, self.ub = self._variable_bounds(fixed_locations)
        self.regularized_dofs = np.ones(self.layout.nv)
        self.regularized_dofs[system.unactuated_dofs] = 0.0
        self.force_columns = np.concatenate(
            [np.arange(self.layout.forces(c.id).start, self.layout.forces(c.id).stop) for c in contacts]
        ).astype(int) if contacts else np.zeros(0, int)
        self.force_unit = self._force_unit()
        self.hessian_rows, self.hessian_cols = np.tril_indices(self.n)
        self.multi_dof_columns = _multi_dof_columns(system.model)
        self.parts = None
        if compiled is not None:
            self.parts = CompiledParts(compiled, system, contacts, self.layout, q_ref, goal,
                                       self.w_object)
            self._compiled_structures()
        self._cached_key = None   # the bytes of the x that g, f and their derivatives are at
        self.objective_scale = 1.0
        self.iterations = 0
        self.deadline = float("inf")

    @property
    def n(self):
        return self.layout.n

    @property
    def m(self):
        return len(self.cl)

    def _variable_bounds(self, fixed_locations):
        model = self.system.model
        lb, ub = np.full(self.n, -INF), np.full(self.n, INF)
        for joint_id in range(1, model.njoints):
            joint = model.joints[joint_id]
            if joint.nq == 1 and joint.nv == 1:  # revolute/prismatic: q = q_ref + dq
                lo, hi = model.lowerPositionLimit[joint.idx_q], model.upperPositionLimit[joint.idx_q]
                ref = self.q_ref[joint.idx_q]
                lb[joint.idx_v] = max(lo - ref, -INF)
                ub[joint.idx_v] = min(hi - ref, INF)
        for contact_id, location in fixed_locations.items():
            cols = self.layout.location(contact_id)
            lb[cols] = ub[cols] = location
        return lb, ub

    # --- evaluation, once per x ----------------------------------------------------------------
    def _evaluate(self, x):
        x = np.array(x, dtype=float)
        # Ipopt hands every callback a fresh copy of x: compare the bytes, 5x cheaper than
        # np.array_equal on these small vectors (a -0.0 for a 0.0 only costs a recomputation).
        key = x.tobytes()
        if key == self._cached_key:
            return
        nv = self.layout.nv
        kin = Kinematics(self.system, self.q_ref, x[:nv])
        if self.parts is not None:
            self._evaluate_compiled(kin, x)
            self.kin = kin
            self._cached_key = key
            if self.keep_best:
                self._remember_if_best(x)
            return
        values, jacs = [], []
        for block in self.blocks:
            v, j = block.calc(kin, x)
            values.append(v)
            jacs.append(j)
        self.g = np.concatenate(values)
        jac = np.vstack(jacs)
        jac[:, :nv] = jac[:, :nv] @ kin.dq_dx
        self.jac_values = jac[self.rows, self.cols]
        self.torque = values[-2]
        self.torque_jac = jacs[-2]
        self.torque_jac[:, :nv] = self.torque_jac[:, :nv] @ kin.dq_dx
        self.f, self.grad = self._objective(kin, x)
        self.kin = kin
        self._cached_key = key
        if self.keep_best:
            self._remember_if_best(x)

    def _compiled_structures(self):
        """Sparse Jacobian and Hessian structures of the compiled evaluation, and the index of
        each source value in them."""
        parts, n, nv = self.parts, self.n, self.layout.nv
        collision_rows, collision_cols = np.nonzero(self.collisions.structure())
        self._collision_entries = (collision_rows, collision_cols)
        rows = np.concatenate([parts.source_rows, parts.size + collision_rows])
        cols = np.concatenate([parts.source_cols, collision_cols])
        unique, self._jacobian_targets = np.unique(rows * n + cols, return_inverse=True)
        self.rows, self.cols = unique // n, unique % n
        self.structure = np.zeros((self.m, n), bool)
        self.structure[self.rows, self.cols] = True
        torque = (self.rows >= parts.torque_row) & (self.rows < parts.size)
        self._torque_entries = np.flatnonzero(torque)
        self._torque_entry_rows = self.rows[torque] - parts.torque_row
        act = self.system.actuated_dofs
        actuated = np.zeros(nv, bool)
        actuated[act] = True
        self._actuated_mask = actuated.astype(float)
        # Hessian: compiled sources, J^T J of the actuated torques, the regularisation's
        # diagonal, the collision rows' curvature among the dofs that move their bodies
        h_rows, h_cols = parts.hessian_sources()
        torque_pattern = self.structure[parts.torque_row + act]
        products = (torque_pattern.T.astype(int) @ torque_pattern.astype(int)) > 0
        self._gauss_newton = np.nonzero(np.tril(products))
        moved = self.collisions.mask_first | self.collisions.mask_second
        coupled = (moved.T.astype(int) @ moved.astype(int)) > 0 if len(moved) else \
            np.zeros((nv, nv), bool)
        self._collision_hessian_entries = np.nonzero(np.tril(coupled))
        diagonal = np.arange(n)
        all_rows = np.concatenate([h_rows, self._gauss_newton[0], diagonal,
                                   self._collision_hessian_entries[0]])
        all_cols = np.concatenate([h_cols, self._gauss_newton[1], diagonal,
                                   self._collision_hessian_entries[1]])
        unique, self._hessian_targets = np.unique(all_rows * n + all_cols, return_inverse=True)
        self.hessian_rows, self.hessian_cols = unique // n, unique % n
        self._regularization_diagonal = np.zeros(n)
        self._regularization_diagonal[:nv] = self.regularized_dofs
        self._regularization_diagonal[self.force_columns] = 1.0 / self.force_unit ** 2

    def _evaluate_compiled(self, kin, x):
        parts, nv = self.parts, self.layout.nv
        smooth, torque, jacobian, goal, goal_gradient = parts.evaluate(x)
        collision_values, collision_jac = self.collisions.calc(kin, x)
        collision_jac[:, :nv] = collision_jac[:, :nv] @ kin.dq_dx
        self.g = np.concatenate([smooth, collision_values])
        sources = np.concatenate([jacobian, collision_jac[self._collision_entries]])
        self.jac_values = np.bincount(self._jacobian_targets, weights=sources,
                                      minlength=len(self.rows))
        self.torque = torque
        # objective: goal term (compiled), torques of the actuated joints, regularisation
        act = self.system.actuated_dofs
        torque_term = float(torque[act] @ torque[act])
        grad = np.bincount(self.cols[self._torque_entries], minlength=self.n, weights=(
            2.0 * self.w_torque * (torque * self._actuated_mask)[self._torque_entry_rows]
            * self.jac_values[self._torque_entries]))
        grad[:nv] += goal_gradient
        dq = x[:nv] * self.regularized_dofs
        forces = x[self.force_columns] / self.force_unit
        regularization_term = float(dq @ dq + forces @ forces)
        grad[:nv] += 2.0 * self.w_regularization * dq
        grad[self.force_columns] += 2.0 * self.w_regularization * forces / self.force_unit
        distance_term = goal / self.w_object if self.w_object else 0.0
        self.terms = {"object_distance": distance_term, "torque": torque_term,
                      "regularization": regularization_term}
        self.f = goal + self.w_torque * torque_term + self.w_regularization * regularization_term
        self.grad = grad

    def _compiled_hessian(self, x, multipliers, objective_factor):
        """Hessian values on (hessian_rows, hessian_cols): the compiled smooth parts exact, the
        collision rows as constraints.CollisionMargins.add_hessian approximates them."""
        parts, nv = self.parts, self.layout.nv
        torque_weights = multipliers[parts.torque_row:parts.size] + (
            2.0 * objective_factor * self.w_torque * self.torque * self._actuated_mask)
        smooth = parts.hessian(x, multipliers, torque_weights, objective_factor)
        # J^T J of w_t |tau_act|^2
        jac_t = np.zeros((nv, self.n))
        jac_t[self._torque_entry_rows, self.cols[self._torque_entries]] = \
            self.jac_values[self._torque_entries]
        jac_t = jac_t[self.system.actuated_dofs]
        products = jac_t.T @ jac_t
        gauss_newton = 2.0 * objective_factor * self.w_torque * products[self._gauss_newton]
        regularization = 2.0 * objective_factor * self.w_regularization * self._regularization_diagonal
        collision = self._collision_hessian(x, multipliers[parts.size:])
        values = np.concatenate([smooth, gauss_newton, regularization,
                                 collision[self._collision_hessian_entries]])
        return np.bincount(self._hessian_targets, weights=values, minlength=len(self.hessian_rows))

    def _collision_hessian(self, x, multipliers):
        """The collision rows' curvature in the dq variables (nv x nv, lower triangle), with the
        approximation of constraints.CollisionMargins.add_hessian: the distance as
        |c2 - c1| - r1 - r2 between core points fixed on their bodies. The fixed points' own
        curvature is compiled (body_points_hessian), the norm's is J^T (I - n n^T) J / |c2 - c1|."""
        nv = self.layout.nv
        hessian = np.zeros((nv, nv))
        near = self.collisions.near_cores(multipliers) if self.collisions.size else None
        if near is None:
            return hessian
        lam, normals, core1, core2, radii, index = near
        collisions = self.collisions
        joints = np.concatenate([collisions.joint_second[index], collisions.joint_first[index]])
        weights = lam[:, None] * normals
        rows, cols, values = self.parts.body_points_hessian(
            x, joints, np.vstack([core2, core1]), np.vstack([weights, -weights]))
        hessian[rows, cols] = values
        rounded = radii > 0.0
        if rounded.any():
            hessian += np.tril(self._norm_curvature(
                lam[rounded], normals[rounded], core1[rounded], core2[rounded],
                collisions.mask_first[index][rounded], collisions.mask_second[index][rounded]))
        return hessian

    def _norm_curvature(self, lam, normals, core1, core2, masks1, masks2):
        """sum_p lam_p / |c2 - c1| D^T (I - n n^T) D with D = d(c2 - c1)/dq, the norm's own
        curvature (nv x nv), batched: one matrix product per step, whatever the pair count."""
        kin = self.kin
        lin, ang = kin.columns[:3], kin.columns[3:]                    # 3 x nv each

        def point_jacobians(points, masks):                            # P x 3 x nv, tangent
            skews = np.zeros((len(points), 3, 3))
            skews[:, 0, 1], skews[:, 0, 2] = -points[:, 2], points[:, 1]
            skews[:, 1, 0], skews[:, 1, 2] = points[:, 2], -points[:, 0]
            skews[:, 2, 0], skews[:, 2, 1] = -points[:, 1], points[:, 0]
            return (lin[None] - skews @ ang[None]) * masks[:, None, :]
        spread = (point_jacobians(core2, masks2) - point_jacobians(core1, masks1)) @ kin.dq_dx
        along = (normals[:, None, :] @ spread)[:, 0]                    # P x nv
        gap = np.linalg.norm(core2 - core1, axis=1)
        scale = lam / np.maximum(gap, 1e-6)
        nv = spread.shape[2]
        weighted = (spread * scale[:, None, None]).reshape(-1, nv)
        return weighted.T @ spread.reshape(-1, nv) - (along * scale[:, None]).T @ along

    def _integration_curvature(self, x, gradient_x):
        """sum_k (dL/dv_k) d2 v_k / dx_a dx_b for the multi-dof joints (dq_dx depends on dq)."""
        nv = self.layout.nv
        dq_dx = self.kin.dq_dx
        gradient_v = np.linalg.solve(dq_dx.T, gradient_x[:nv])
        model, step = self.system.model, 1e-7
        dq = x[:nv].copy()
        curvature = np.zeros((nv, nv))
        for col in self.multi_dof_columns:
            dq[col] += step
            moved = pin.dIntegrate(model, self.q_ref, dq, pin.ArgumentPosition.ARG1)
            dq[col] -= step
            curvature[:, col] += (moved - dq_dx).T @ gradient_v / step
        return curvature

    def _objective(self, kin, x):
        grad = np.zeros(self.n)
        act = self.system.actuated_dofs
        torque_term = float(self.torque[act] @ self.torque[act])
        grad += 2.0 * self.w_torque * self.torque[act] @ self.torque_jac[act]
        distance_term = 0.0
        if self.goal is not None:
            joint_id, target = self.goal
            position = kin.joint_placements[joint_id].translation
            error = position - target
            distance_term = float(error @ error)
            grad[:self.layout.nv] += 2.0 * self.w_object * error @ (
                kin.point_jacobian(joint_id, position) @ kin.dq_dx)
        # Regularisation: joint motion (robots only; the free bodies move as they must) and the
        # contact forces in units of their share of the carried weight, so that the internal
        # forces of a patch, which no other term sees, have a unique value.
        dq = x[:self.layout.nv] * self.regularized_dofs
        forces = x[self.force_columns] / self.force_unit
        regularization_term = float(dq @ dq + forces @ forces)
        grad[:self.layout.nv] += 2.0 * self.w_regularization * dq
        grad[self.force_columns] += 2.0 * self.w_regularization * forces / self.force_unit
        self.terms = {"object_distance": distance_term, "torque": torque_term,
                      "regularization": regularization_term}
        return (self.w_object * distance_term + self.w_torque * torque_term
                + self.w_regularization * regularization_term), grad

    # --- cyipopt callbacks ---------------------------------------------------------------------
    def objective(self, x):
        self._evaluate(x)
        return self.f

    def gradient(self, x):
        self._evaluate(x)
        return self.grad

    def constraints(self, x):
        self._evaluate(x)
        return self.g

    def jacobianstructure(self):
        return self.rows, self.cols

    def jacobian(self, x):
        self._evaluate(x)
        return self.jac_values

    def hessianstructure(self):
        return self.hessian_rows, self.hessian_cols

    def hessian(self, x, multipliers, objective_factor):
        self._evaluate(x)
        if self.parts is not None:
            return self._compiled_hessian(np.asarray(x, float), np.asarray(multipliers),
                                          float(objective_factor))
        full = self.lagrangian_hessian(x, np.asarray(multipliers), float(objective_factor))
        return full[self.hessian_rows, self.hessian_cols]

    def lagrangian_hessian(self, x, multipliers, objective_factor):
        """sigma * Hess f + sum_i lambda_i Hess g_i at x (dense n x n), exact but for collisions.

        The blocks and the kinematic objective terms give second derivatives along the joint
        columns (curvature.py); the chain rule through q = integrate(q_ref, dq) then maps them to
        the variables. Collision rows hold their witness points' cores fixed (an approximation).
        """
        self._evaluate(x)
        if self.parts is not None:
            full = np.zeros((self.n, self.n))
            values = self._compiled_hessian(np.asarray(x, float), np.asarray(multipliers),
                                            float(objective_factor))
            full[self.hessian_rows, self.hessian_cols] = values
            return full + np.tril(full, -1).T
        kin, nv = self.kin, self.layout.nv
        curv = Curvature(kin)
        tangent = np.zeros((self.n, self.n))   # q rows and columns along the joint columns
        start = 0
        torque_weights = None
        for block in self.blocks:
            lam = multipliers[start:start + block.size]
            start += block.size
            if block is self.torques:
                torque_weights = lam.copy()
                continue
            block.add_hessian(kin, curv, x, lam, tangent)
        # w_t |tau|^2 curves like the torque rows weighted by 2 w_t tau (plus J^T J, below)
        act = self.system.actuated_dofs
        torque_weights[act] += 2.0 * objective_factor * self.w_torque * self.torque[act]
        self.torques.add_hessian(kin, curv, x, torque_weights, tangent)
        if self.goal is not None and self.w_object:
            tangent[:nv, :nv] += objective_factor * self.w_object * self._distance_hessian(kin, curv)
        hessian = self._to_variables(kin, tangent, x, multipliers, objective_factor)
        # objective terms that are functions of x itself, or products of first derivatives
        torque_jac = self.torque_jac[act]
        hessian += 2.0 * objective_factor * self.w_torque * torque_jac.T @ torque_jac
        diagonal = np.zeros(self.n)
        diagonal[:nv] = self.regularized_dofs
        diagonal[self.force_columns] = 1.0 / self.force_unit ** 2
        hessian[np.diag_indices(self.n)] += 2.0 * objective_factor * self.w_regularization * diagonal
        return hessian

    def _distance_hessian(self, kin, curv):
        """|p - goal|^2 for the object's origin p."""
        joint_id, target = self.goal
        position = kin.joint_placements[joint_id].translation
        mask = self.system.support_mask[joint_id].astype(float)[None]
        d_position = curv.first(position[None], mask, True)[0]
        weight = 2.0 * (position - target)
        return 2.0 * d_position @ d_position.T + curv.weighted(position[None], mask, weight[None], True)

    def _to_variables(self, kin, tangent, x, multipliers, objective_factor):
        """Chain rule from joint-column derivatives to the variables (dq of the free flyers)."""
        nv = self.layout.nv
        dq_dx = kin.dq_dx
        hessian = tangent.copy()
        hessian[:nv, :] = dq_dx.T @ tangent[:nv, :]
        hessian[:, :nv] = hessian[:, :nv] @ dq_dx
        if len(self.multi_dof_columns):
            # + sum_k (dL/dv_k) d2 v_k / dx_a dx_b: how dIntegrate itself changes with dq
            gradient_x = objective_factor * self.grad + np.bincount(
                self.cols, weights=self.jac_values * multipliers[self.rows], minlength=self.n)
            hessian[:nv, :nv] += self._integration_curvature(x, gradient_x)
        return 0.5 * (hessian + hessian.T)

    def intermediate(self, alg_mod, iter_count, obj_value, inf_pr, *args):
        self.iterations = iter_count
        if self.stop_when_feasible and self.best_x is not None:
            return False
        if self.stall_window and self._stalling(inf_pr):
            self.stalled = True
            return False
        return time.thread_time() < self.deadline   # the solving thread's CPU time

    def _stalling(self, violation):
        """True when the best violation of the last stall_window iterations is not half the best
        before them."""
        self._violations.append(violation)
        window = self.stall_window
        if len(self._violations) <= 2 * window:
            return False
        earlier = min(self._violations[:-window])
        return min(self._violations[-window:]) > 0.5 * earlier

    def _remember_if_best(self, x):
        """Every point Ipopt evaluates that satisfies all constraints is a valid posture."""
        if self.f < self.best_f and self._violation_at_cache(x) <= FEASIBILITY_TOLERANCE:
            self.best_x, self.best_f = x.copy(), self.f

    def _force_unit(self):
        """The force one contact point carries if all points share the carried weight."""
        carried = sum(e.mass for e in self.system.entities.values() if e.root_joint_id)
        weight = max(carried * np.linalg.norm(self.system.model.gravity.linear), 1.0)
        return weight / (4.0 * max(len(self.contacts), 1))

    def scaling(self):
        """Units that make every variable and constraint of order one for Ipopt.

        Forces are scaled by the weight each contact point would carry, torques by the weight of
        the carried bodies times a metre (unactuated rows) or by the joint's effort limit.
        """
        system = self.system
        force_unit = self.force_unit
        weight = force_unit * 4.0 * max(len(self.contacts), 1)
        x_scale = np.ones(self.n)
        for contact in self.contacts:
            x_scale[self.layout.forces(contact.id)] = 1.0 / force_unit
        g_scale = []
        for block in self.blocks:
            if isinstance(block, FrictionCones):
                g_scale.append(np.full(block.size, 1.0 / force_unit))
            elif isinstance(block, StaticTorques):
                unit = np.full(block.size, weight)
                unit[system.actuated_dofs] = np.maximum(system.effort[system.actuated_dofs], 1.0) / 10.0
                g_scale.append(1.0 / unit)
            else:
                g_scale.append(np.full(block.size, 10.0))
        return self.objective_scale, x_scale, np.concatenate(g_scale) if g_scale else np.zeros(0)

    # --- checks --------------------------------------------------------------------------------
    def evaluate_again(self, x):
        """Recompute everything at x, cached or not: the System's Pinocchio data (which the
        kinematics' frame placements refer to) may hold another NLP's point since."""
        self._cached_key = None
        self._evaluate(x)

    def max_violation(self, x) -> float:
        """Largest violation of constraints and variable bounds at x, recomputed."""
        self._evaluate(x)
        return self._violation_at_cache(x)

    def _violation_at_cache(self, x) -> float:
        g_violation = np.maximum(self.cl - self.g, 0.0) + np.maximum(self.g - self.cu, 0.0)
        x_violation = np.maximum(self.lb - x, 0.0) + np.maximum(x - self.ub, 0.0)
        return float(max(g_violation.max(initial=0.0), x_violation.max(initial=0.0)))


def _multi_dof_columns(model):
    """The dofs whose joint is not a plain 1-dof joint: there dq_dx depends on dq."""
    columns = []
    for joint_id in range(1, model.njoints):
        joint = model.joints[joint_id]
        if joint.nv > 1 or joint.nq != joint.nv:
            columns.extend(range(joint.idx_v, joint.idx_v + joint.nv))
    return np.array(columns, int)
