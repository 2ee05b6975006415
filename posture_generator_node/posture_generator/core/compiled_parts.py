"""The smooth parts of one posture NLP evaluated by a System's compiled model (compiled.py).

The rows are those of the Python blocks (constraints.py), in the same order: per contact its
pose (6), inside (8) and cone (4) rows, then the static torques (nv); the collision rows stay
with constraints.CollisionMargins (coal). Derivatives come with respect to the NLP's variables
directly (dq, not the tangent at q), with their true sparsity. Each output of a compiled
function lands in the NLP's sparse Jacobian or Hessian through one index array, built when the
NLP is, so an evaluation is a few ctypes calls and one np.bincount per matrix.
"""
import numpy as np

from .compiled import contact_names

CONTACT_ROWS = 18   # pose 6, inside 8, cones 4


class CompiledParts:
    def __init__(self, compiled, system, contacts, layout, q_ref, goal, w_object):
        self.layout, self.contacts = layout, contacts
        nv, n = layout.nv, layout.n
        self.nv = nv
        self.torque_row = CONTACT_ROWS * len(contacts)
        self.size = self.torque_row + nv
        self.base = compiled.functions["base_eval"]
        self.base_hessian = compiled.functions["base_hess"]
        self.bodies = compiled.functions["bodies_hess"]
        self.q_ref = q_ref
        names = contact_names(system)
        self.evals = [compiled.contact(names[c.id], "eval") for c in contacts]
        self.hessians = [compiled.contact(names[c.id], "hess") for c in contacts]
        self.z_slices = [slice(layout.offsets[c.id], layout.offsets[c.id] + 15) for c in contacts]
        # the goal term: w_object |p - target|^2 for the goal's free joint, zero for the others
        free = compiled.listing["base"]["free_joints"]
        weights, targets = np.zeros(len(free)), np.zeros(3 * len(free))
        if goal is not None and w_object:
            k = free.index(goal[0])
            weights[k], targets[3 * k:3 * k + 3] = w_object, goal[1]
        self.goal_weights, self.goal_targets = weights, targets
        self._jacobian_entries(nv, n)

    # --- where each output goes ----------------------------------------------------------------
    def _variable_map(self, index):
        """Local variable indices (dq, then the contact's 15) to the NLP's."""
        nv = self.nv
        local = np.arange(nv + 15)
        return np.where(local < nv, local, self.z_slices[index].start + local - nv)

    def _jacobian_entries(self, nv, n):
        """(row, col) of every smooth Jacobian source, in source order."""
        rows, cols, _ = self.base.sparsity[1]
        self.source_rows = [self.torque_row + rows]
        self.source_cols = [cols]
        for index, function in enumerate(self.evals):
            rows, cols, _ = function.sparsity[1]
            to_row = np.where(rows < CONTACT_ROWS, CONTACT_ROWS * index + rows,
                              self.torque_row + rows - CONTACT_ROWS)
            self.source_rows.append(to_row)
            self.source_cols.append(self._variable_map(index)[cols])
        self.source_rows = np.concatenate(self.source_rows)
        self.source_cols = np.concatenate(self.source_cols)

    def hessian_sources(self):
        """(row, col) of each compiled Hessian output entry (lower triangle, NLP indices)."""
        rows, cols, _ = self.base_hessian.sparsity[0]
        all_rows, all_cols = [rows], [cols]
        for index, function in enumerate(self.hessians):
            rows, cols, _ = function.sparsity[0]
            mapping = self._variable_map(index)
            all_rows.append(mapping[rows])
            all_cols.append(mapping[cols])
        return np.concatenate(all_rows), np.concatenate(all_cols)

    # --- evaluation ----------------------------------------------------------------------------
    def evaluate(self, x):
        """Values of the smooth rows, the Jacobian sources' values, the goal term, its gradient."""
        # The functions' buffers are shared by every NLP of the System: set every input.
        dq = x[:self.nv]
        base = self.base
        base.inputs[0][:] = dq
        base.inputs[1][:] = self.q_ref
        base.inputs[2][:], base.inputs[3][:] = self.goal_weights, self.goal_targets
        base.call()
        self.placements = base.outputs[4].reshape(-1, 12).copy()
        values = [None] * len(self.evals)
        torque = base.outputs[0].copy()
        jacobians = [base.outputs[1]]
        for index, function in enumerate(self.evals):
            function.inputs[0][:] = dq
            function.inputs[1][:] = self.q_ref
            function.inputs[2][:] = x[self.z_slices[index]]
            function.call()
            out = function.outputs[0]
            values[index] = out[:CONTACT_ROWS]
            torque += out[CONTACT_ROWS:]
            jacobians.append(function.outputs[1])
        g = np.concatenate(values + [torque]) if values else torque
        return g, torque, np.concatenate(jacobians), float(base.outputs[2][0]), base.outputs[3]

    def hessian(self, x, multipliers, torque_weights, objective_factor):
        """Values of the Hessian sources (hessian_sources order) of
        multipliers . contact rows + torque_weights . torques + objective_factor * goal term."""
        dq = x[:self.nv]
        base = self.base_hessian
        base.inputs[0][:] = dq
        base.inputs[1][:] = self.q_ref
        base.inputs[2][:], base.inputs[3][:] = self.goal_weights, self.goal_targets
        base.inputs[4][:] = torque_weights
        base.inputs[5][0] = objective_factor
        base.call()
        parts = [base.outputs[0]]
        for index, function in enumerate(self.hessians):
            function.inputs[0][:] = dq
            function.inputs[1][:] = self.q_ref
            function.inputs[2][:] = x[self.z_slices[index]]
            weights = function.inputs[3]
            weights[:CONTACT_ROWS] = multipliers[CONTACT_ROWS * index:CONTACT_ROWS * (index + 1)]
            weights[CONTACT_ROWS:] = torque_weights
            function.call()
            parts.append(function.outputs[0])
        return np.concatenate(parts)

    def body_points_hessian(self, x, joints, points, weights):
        """Hessian (nv x nv, lower triangle as the compiled sparsity) of sum_k weights_k . p_k
        for world points p_k fixed on the bodies of `joints` (0: the world, no dofs) at x, as
        (rows, cols, values); placements from the last evaluate(x)."""
        bodies = self.bodies
        count = len(self.placements)
        moving = joints > 0
        joints, points, weights = joints[moving] - 1, points[moving], weights[moving]
        rotations = self.placements[joints, :9].reshape(-1, 3, 3).transpose(0, 2, 1)  # vec(R)
        local = np.einsum("kba,kb->ka", rotations, points - self.placements[joints, 9:])
        m = np.zeros((count, 3, 3))
        np.add.at(m, joints, weights[:, :, None] * local[:, None, :])   # w l^T
        s = np.zeros((count, 3))
        np.add.at(s, joints, weights)
        bodies.inputs[0][:] = x[:self.nv]
        bodies.inputs[1][:] = self.q_ref
        bodies.inputs[2][:] = m.transpose(0, 2, 1).reshape(-1)   # vec(M_j), column-major
        bodies.inputs[3][:] = s.reshape(-1)
        bodies.call()
        return bodies.sparsity[0][0], bodies.sparsity[0][1], bodies.outputs[0]
