"""Placements and Jacobians at one configuration, for the motion's many small evaluations.

The posture NLP's Kinematics also computes gravity derivatives for Ipopt; a waypoint projection
only needs frames and joint Jacobians, and the collision checks the geometry placements, so
each is computed when first asked for. Same conventions as core.kinematics: world-frame joint
twists, one column per dof, linear rows first.
"""
import numpy as np
import pinocchio as pin

from ..core.spatial import skew


class Frames:
    def __init__(self, system, q: np.ndarray):
        self.system = system
        self.q = q
        model, data = system.model, system.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        self.columns = data.J.copy()
        self._frames = data.oMf.copy()
        self.frame_placements = self._frames.tolist()
        self._geometry = None
        self._centres = self._rotations = None

    def frame(self, frame_id: int) -> pin.SE3:
        return self.frame_placements[frame_id]

    def point_jacobian(self, joint_id: int, point: np.ndarray) -> np.ndarray:
        jac = self.columns[:3] - skew(point) @ self.columns[3:]
        return jac * self.system.support_mask[joint_id]

    def angular_jacobian(self, joint_id: int) -> np.ndarray:
        return self.columns[3:] * self.system.support_mask[joint_id]

    @property
    def geometry_placements(self) -> list:
        """Every collision item's world placement, by System.geometries index."""
        if self._geometry is None:
            system = self.system
            pin.updateGeometryPlacements(system.model, system.data, system.geometry_model,
                                         system.geometry_data, self.q)
            self._vector = system.geometry_data.oMg.copy()
            self._geometry = self._vector.tolist()
        return self._geometry

    @property
    def centres(self) -> np.ndarray:
        """Every collision item's world position (n x 3), by System.geometries index."""
        if self._centres is None:
            self._centres = np.array([t.translation for t in self.geometry_placements])
        return self._centres

    @property
    def rotations(self) -> np.ndarray:
        """Every collision item's world orientation (n x 3 x 3)."""
        if self._rotations is None:
            self._rotations = np.array([t.rotation for t in self.geometry_placements])
        return self._rotations

    def gravity_torque(self) -> np.ndarray:
        system = self.system
        return pin.computeGeneralizedGravity(system.model, system.data, self.q).copy()
