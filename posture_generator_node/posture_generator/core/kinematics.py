"""Kinematics of one NLP point, computed once and shared by every constraint and the cost.

Derivatives are taken with respect to the tangent increment v of the configuration
(q = integrate(q_ref, v)); `dq_dx` maps them to the NLP's variables.
"""
import numpy as np
import pinocchio as pin

from .spatial import skew


class Kinematics:
    def __init__(self, system, q_ref: np.ndarray, dq: np.ndarray):
        model, data = system.model, system.data
        self.system = system
        self.q = pin.integrate(model, q_ref, dq)
        self.dq_dx = pin.dIntegrate(model, q_ref, dq, pin.ArgumentPosition.ARG1)
        pin.computeJointJacobians(model, data, self.q)
        pin.updateFramePlacements(model, data)
        # World-frame joint twists, one column per dof (linear rows first, as in pinocchio).
        self.columns = data.J.copy()
        self._gravity = None
        # The System's own items only: obstacles (System.add_obstacles, the idle entities of a
        # sub-system, core/active.py) stand still, their placements computed once per solve.
        geometry_model, geometry_data = system.kinematic_geometry
        pin.updateGeometryPlacements(model, data, geometry_model, geometry_data)
        # This point's placements outlive the next point's computation, which overwrites data:
        # one C++ copy of each vector (listed for quick indexing; the lists refer into the
        # copies), 10x cheaper than copying the placements one by one. coal takes pinocchio's
        # SE3 as a transform as it is.
        self._joint_vector = data.oMi.copy()
        self.joint_placements = self._joint_vector.tolist()
        self._geometry_vector = geometry_data.oMg.copy()
        # by System.geometries index (the obstacles last)
        self.geometry_placements = self._geometry_vector.tolist() + system.obstacle_placements
        self.frame_placements = data.oMf

    @property
    def gravity_torque(self) -> np.ndarray:
        """G(q) and its derivative along the joint columns, on first use: the compiled model
        (compiled_parts.py) has its own and never asks."""
        if self._gravity is None:
            model, data = self.system.model, self.system.data
            self._gravity = (pin.computeGeneralizedGravity(model, data, self.q).copy(),
                             pin.computeGeneralizedGravityDerivatives(model, data, self.q).copy())
        return self._gravity[0]

    @property
    def gravity_torque_dq(self) -> np.ndarray:
        self.gravity_torque
        return self._gravity[1]

    def frame(self, frame_id: int) -> pin.SE3:
        return self.frame_placements[frame_id]

    def point_jacobian(self, joint_id: int, point: np.ndarray) -> np.ndarray:
        """d(point)/dv for a point moving with the body of `joint_id` (3 x nv)."""
        mask = self.system.support_mask[joint_id]
        jac = self.columns[:3] - skew(point) @ self.columns[3:]
        return jac * mask

    def angular_jacobian(self, joint_id: int) -> np.ndarray:
        """World angular velocity of the body of `joint_id` per dof (3 x nv)."""
        return self.columns[3:] * self.system.support_mask[joint_id]
