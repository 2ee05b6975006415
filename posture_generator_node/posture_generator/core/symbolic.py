"""The posture NLP's smooth parts as CasADi expressions, built from the System's Pinocchio model.

The `pin` wheel has no `pinocchio.casadi`, so the kinematics are rebuilt here from the model's
own numbers: each joint's placement in its parent, its motion subspace and each body's inertia.
Joint kinds: the ones System accepts, i.e. every 1-dof joint whose motion subspace is constant
(revolute about any axis, prismatic along any axis, helical) and free flyers (objects, floating
bases). `SymbolicModel.check` compares the placements, joint columns and gravity torques with
Pinocchio's at random configurations and refuses a model it does not reproduce.

Variables are those of the NLP (nlp.py): the tangent increment dq of the configuration around
q_ref (q = integrate(q_ref, dq): q_ref + dq for 1-dof joints, M_ref exp6(dq) for free flyers),
then per contact its location (x, y, theta) and four corner forces. q_ref is an input of every
function, so one compiled model serves every NLP of the System. Torques are expressed as
Pinocchio's (in the tangent space at q), derivatives are taken with respect to dq directly, so
no dIntegrate chain rule is needed on top.
"""
import casadi as ca
import numpy as np
import pinocchio as pin

from .constraints import CONE_SMOOTHING
from .spatial import FLIP_X

# Below these, exp6 and log3 switch to their Taylor series (smooth through zero, twice
# differentiable): |w|^2 for exp6, 1 - cos(angle) for log3.
EXP_SERIES_BELOW = 1e-6
LOG_SERIES_BELOW = 1e-5


def _skew(v):
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]),
                      ca.horzcat(-v[1], v[0], 0))


def _rotation_about(axis, angle):
    """Rodrigues for a unit axis (numbers) and a symbolic angle: smooth everywhere."""
    k = _skew(ca.DM(axis))
    return ca.DM.eye(3) + ca.sin(angle) * k + (1 - ca.cos(angle)) * (k @ k)


def exp6(v):
    """SE3 exponential of a twist v = (linear, angular), as pinocchio.exp6: (R, t)."""
    lin, ang = v[:3], v[3:]
    t2 = ca.dot(ang, ang)
    small = t2 < EXP_SERIES_BELOW
    t2_safe = ca.if_else(small, 1.0, t2)
    theta = ca.sqrt(t2_safe)
    a = ca.if_else(small, 1 - t2 / 6 + t2 ** 2 / 120, ca.sin(theta) / theta)
    b = ca.if_else(small, 0.5 - t2 / 24 + t2 ** 2 / 720, (1 - ca.cos(theta)) / t2_safe)
    c = ca.if_else(small, 1.0 / 6 - t2 / 120 + t2 ** 2 / 5040, (1 - a) / t2_safe)
    w = _skew(ang)
    w2 = w @ w
    rotation = ca.DM.eye(3) + a * w + b * w2
    translation = (ca.DM.eye(3) + b * w + c * w2) @ lin
    return rotation, translation


def log3(rotation):
    """SO3 logarithm (axis times angle) as pinocchio.log3, for angles below pi."""
    cos_angle = ca.fmin(ca.fmax((ca.trace(rotation) - 1) / 2, -1 + 1e-12), 1.0)
    u = 1 - cos_angle
    small = u < LOG_SERIES_BELOW
    # angle / sin(angle) as a function of u = 1 - cos(angle), smooth through u = 0
    series = 1 + u / 3 + 2 * u ** 2 / 15 + 2 * u ** 3 / 35
    u_safe = ca.if_else(small, 1.0, u)
    exact = ca.acos(1 - u_safe) / ca.sqrt(u_safe * (2 - u_safe))
    ratio = ca.if_else(small, series, exact)
    skew_part = rotation - rotation.T
    return 0.5 * ratio * ca.vertcat(skew_part[2, 1], skew_part[0, 2], skew_part[1, 0])


def _quaternion_matrix(qx, qy, qz, qw):
    return ca.vertcat(
        ca.horzcat(1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)),
        ca.horzcat(2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)),
        ca.horzcat(2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)))


class SymbolicModel:
    """Placements and world joint columns of every joint as expressions of (dq, q_ref)."""

    def __init__(self, model: pin.Model):
        self.model = model
        self.dq = ca.SX.sym("dq", model.nv)
        self.q_ref = ca.SX.sym("q_ref", model.nq)
        self.subspaces = _motion_subspaces(model)
        self.rotations, self.translations = [ca.SX.eye(3)], [ca.SX.zeros(3)]
        self.lin, self.ang = [None] * model.nv, [None] * model.nv   # world column of each dof
        for joint_id in range(1, model.njoints):
            self._add_joint(joint_id)

    def _add_joint(self, joint_id):
        model = self.model
        joint = model.joints[joint_id]
        parent = model.parents[joint_id]
        placement = model.jointPlacements[joint_id]
        r_parent, t_parent = self.rotations[parent], self.translations[parent]
        r_fixed = r_parent @ ca.DM(placement.rotation)
        t_fixed = t_parent + r_parent @ ca.DM(placement.translation)
        if joint.shortname() == "JointModelFreeFlyer":
            q = self.q_ref[joint.idx_q:joint.idx_q + 7]
            r_ref = _quaternion_matrix(q[3], q[4], q[5], q[6])
            r_step, t_step = exp6(self.dq[joint.idx_v:joint.idx_v + 6])
            r_motion, t_motion = r_ref @ r_step, q[:3] + r_ref @ t_step
            local_columns = [(np.eye(3)[k], np.zeros(3)) for k in range(3)] + \
                            [(np.zeros(3), np.eye(3)[k]) for k in range(3)]
        elif joint.nq == 1 and joint.nv == 1:
            lin, ang = self.subspaces[joint_id]
            angle = self.q_ref[joint.idx_q] + self.dq[joint.idx_v]
            norm = float(np.linalg.norm(ang))
            if norm > 1e-12:   # revolute or helical: turn about the axis, slide along it
                axis = ang / norm
                r_motion = _rotation_about(axis, norm * angle)
                along = float(axis @ lin) / norm
                perpendicular = lin - along * norm * axis
                # the screw's translation: (I - R) (axis x v_perp) / |w| + axis * pitch * angle
                t_motion = ((ca.DM.eye(3) - r_motion) @ ca.DM(np.cross(axis, perpendicular))
                            / norm + ca.DM(axis) * along * norm * angle)
            else:              # prismatic
                r_motion, t_motion = ca.DM.eye(3), ca.DM(lin) * angle
            local_columns = [(lin, ang)]
        else:
            raise ValueError(f"joint {model.names[joint_id]!r} of type {joint.shortname()} has "
                             "no symbolic form")
        rotation = r_fixed @ r_motion
        translation = t_fixed + r_fixed @ t_motion
        self.rotations.append(rotation)
        self.translations.append(translation)
        for k, (lin, ang) in enumerate(local_columns):
            # Ad(oMi) (v, w) = (R v + t x R w, R w)
            w_world = rotation @ ca.DM(ang)
            self.ang[joint.idx_v + k] = w_world
            self.lin[joint.idx_v + k] = rotation @ ca.DM(lin) + ca.cross(translation, w_world)

    def frame(self, frame_id):
        """(R, t) of a frame in the world."""
        frame = self.model.frames[frame_id]
        r, t = self.rotations[frame.parentJoint], self.translations[frame.parentJoint]
        return r @ ca.DM(frame.placement.rotation), t + r @ ca.DM(frame.placement.translation)

    def point_velocity(self, dof, point):
        """The velocity column of a world point moved by dof (v + w x p)."""
        return self.lin[dof] + ca.cross(self.ang[dof], point)

    def wrench_torque(self, dof, force, moment):
        """The torque of dof for a wrench (force, moment about the world origin) on a body it
        moves: its column (v, w) . (F, M)."""
        return ca.dot(self.lin[dof], force) + ca.dot(self.ang[dof], moment)

    def gravity_torque(self, moves=None):
        """G(q) = -sum_b J_com_b^T m_b g, Pinocchio's generalised gravity: each joint's dofs see
        the weight of its subtree as one wrench about the world origin, summed leaves first."""
        model = self.model
        gravity = ca.DM(np.asarray(model.gravity.linear, float))
        force = [ca.SX.zeros(3) for _ in range(model.njoints)]
        moment = [ca.SX.zeros(3) for _ in range(model.njoints)]
        for joint_id in range(model.njoints - 1, 0, -1):
            inertia = model.inertias[joint_id]
            if inertia.mass != 0.0:
                centre = self.translations[joint_id] + self.rotations[joint_id] @ ca.DM(inertia.lever)
                weight = -inertia.mass * gravity
                force[joint_id] = force[joint_id] + weight
                moment[joint_id] = moment[joint_id] + ca.cross(centre, weight)
            parent = model.parents[joint_id]
            force[parent] = force[parent] + force[joint_id]
            moment[parent] = moment[parent] + moment[joint_id]
        torque = [ca.SX(0)] * model.nv
        for joint_id in range(1, model.njoints):
            joint = model.joints[joint_id]
            for dof in range(joint.idx_v, joint.idx_v + joint.nv):
                torque[dof] = self.wrench_torque(dof, force[joint_id], moment[joint_id])
        return ca.vertcat(*torque)

    def check(self, system, points=3, tolerance=1e-9, seed=0):
        """Placements, columns and gravity against Pinocchio at random configurations."""
        model = self.model
        data = model.createData()
        outputs = [ca.vertcat(*[ca.vec(r) for r in self.rotations[1:]],
                              *self.translations[1:]),
                   ca.vertcat(*[ca.vertcat(l, a) for l, a in zip(self.lin, self.ang)]),
                   self.gravity_torque()]
        evaluate = ca.Function("check", [self.dq, self.q_ref], outputs)
        rng = np.random.default_rng(seed)
        for _ in range(points):
            q_ref = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
            dq = rng.normal(0.0, 0.3, model.nv)
            placements, columns, gravity = (np.asarray(v).ravel() for v in evaluate(dq, q_ref))
            q = pin.integrate(model, q_ref, dq)
            pin.computeJointJacobians(model, data, q)
            expected = np.concatenate(
                [data.oMi[j].rotation.ravel(order="F") for j in range(1, model.njoints)]
                + [data.oMi[j].translation for j in range(1, model.njoints)])
            expected_columns = np.asarray(data.J).T.ravel()
            expected_gravity = pin.computeGeneralizedGravity(model, data, q)
            for name, got, want in (("placements", placements, expected),
                                    ("joint columns", columns, expected_columns),
                                    ("gravity torques", gravity, expected_gravity)):
                error = np.max(np.abs(got - want), initial=0.0) / (1.0 + np.max(np.abs(want), initial=0.0))
                if not error <= tolerance:
                    raise ValueError(f"symbolic {name} differ from Pinocchio's by {error:.2e}")


def _motion_subspaces(model):
    """(linear, angular) motion subspace of each 1-dof joint in its own frame, read from the
    world Jacobian at the neutral configuration (works for every joint kind Pinocchio has)."""
    data = model.createData()
    q = pin.neutral(model)
    pin.computeJointJacobians(model, data, q)
    subspaces = {}
    for joint_id in range(1, model.njoints):
        joint = model.joints[joint_id]
        if joint.nv != 1:
            continue
        column = pin.Motion(np.asarray(data.J)[:, joint.idx_v])
        local = data.oMi[joint_id].actInv(column)
        subspaces[joint_id] = (np.asarray(local.linear, float), np.asarray(local.angular, float))
    return subspaces


class SymbolicRows:
    """The smooth rows of the posture NLP for one System, as CasADi functions.

    base:       (dq, q_ref, goal_weights, goal_targets) -> gravity torques G (nv), goal term
    contact c:  (dq, q_ref, z_c) -> pose (6), inside (8), cones (4), torque share tau_c (nv);
                z_c = (x, y, theta, f_1, ..., f_4) as in constraints.Layout
    Each comes with its Jacobian (true sparsity) and the Hessian of a weighted sum of its
    outputs (lower triangle), the parts of the Lagrangian's Hessian.
    """

    def __init__(self, view, symbolic=None):
        """view: the model, its support masks and free joints (compiled.ModelView)."""
        self.system = view
        self.symbolic = symbolic or SymbolicModel(view.model)
        self.free_joints = list(view.free_joints)

    def base(self):
        sym = self.symbolic
        count = len(self.free_joints)
        weights = ca.SX.sym("goal_weights", count)
        targets = ca.SX.sym("goal_targets", 3 * count)
        goal = ca.SX(0)
        for k, joint_id in enumerate(self.free_joints):
            error = sym.translations[joint_id] - targets[3 * k:3 * k + 3]
            goal = goal + weights[k] * ca.dot(error, error)
        gravity = sym.gravity_torque()
        return [sym.dq, sym.q_ref, weights, targets], gravity, goal

    def placements(self):
        """Every joint's placement, (vec(R), t) for joints 1..njoints-1 (12 numbers each)."""
        sym = self.symbolic
        return ca.vertcat(*[ca.vertcat(ca.vec(r), t)
                            for r, t in zip(sym.rotations[1:], sym.translations[1:])])

    def bodies(self):
        """sum_j <R_j, M_j> + s_j . t_j over the joints: how weighted points fixed on the bodies
        (sum_k w_k . (R_j l_k + t_j), M_j = sum_k w_k l_k^T, s_j = sum_k w_k) move with dq."""
        sym = self.symbolic
        count = self.system.model.njoints - 1
        m = ca.SX.sym("body_m", 9 * count)
        s = ca.SX.sym("body_s", 3 * count)
        total = ca.SX(0)
        for k, (r, t) in enumerate(zip(sym.rotations[1:], sym.translations[1:])):
            total = total + ca.dot(ca.vec(r), m[9 * k:9 * k + 9]) + ca.dot(t, s[3 * k:3 * k + 3])
        return [sym.dq, sym.q_ref, m, s], total

    def contact(self, contact):
        system, sym = self.system, self.symbolic
        z = ca.SX.sym(f"z_{contact.id}", 15)
        x, y, theta = z[0], z[1], z[2]
        forces = [z[3 + 3 * k:6 + 3 * k] for k in range(4)]
        r_a, t_a = sym.frame(contact.a.frame_id)
        r_b, t_b = sym.frame(contact.b.frame_id)
        position = r_b.T @ (t_a - t_b) - ca.vertcat(x, y, 0)
        c, s = ca.cos(theta), ca.sin(theta)
        target = ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1)) \
            @ ca.DM(FLIP_X)
        orientation = log3(target.T @ r_b.T @ r_a)
        corners = contact.a.corners
        inside = []
        for a_k, b_k in contact.a.corners[:, :2]:
            inside += [x + a_k * c + b_k * s, y + a_k * s - b_k * c]
        normal = r_a[:, 2]
        cones = []
        for f in forces:
            fn = ca.dot(f, normal)
            tangential = f - fn * normal
            smooth = ca.sqrt(ca.dot(tangential, tangential) + CONE_SMOOTHING ** 2)
            cones.append(contact.mu * (fn + contact.adhesion / 4.0) - smooth + CONE_SMOOTHING)
        # tau += (J_A - J_B)^T f at A's corners (A receives -f, B +f)
        mask = system.support_mask
        sign = mask[contact.a.joint_id].astype(float) - mask[contact.b.joint_id]
        if contact.a.joint_id == 0:
            sign = -mask[contact.b.joint_id].astype(float)
        elif contact.b.joint_id == 0:
            sign = mask[contact.a.joint_id].astype(float)
        points = [t_a + r_a @ ca.DM(corner) for corner in corners]
        total_force = forces[0] + forces[1] + forces[2] + forces[3]
        moment = sum((ca.cross(p, f) for p, f in zip(points, forces)), ca.SX.zeros(3))
        torque = [ca.SX(0) if sign[dof] == 0.0 else sign[dof] * sym.wrench_torque(dof, total_force, moment)
                  for dof in range(system.model.nv)]
        rows = ca.vertcat(position, orientation, *inside, *cones)
        return [sym.dq, sym.q_ref, z], rows, ca.vertcat(*torque)
