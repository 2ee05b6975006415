"""Placements and Jacobians at one configuration, for the motion's many small evaluations.

The posture NLP's Kinematics also computes gravity derivatives for Ipopt; a waypoint projection
only needs frames and joint Jacobians, and the collision checks the geometry placements, so
each is computed when first asked for (a Gauss-Newton step never needs the geometry, a point
inside a gap never needs the Jacobians). Same conventions as core.kinematics: world-frame
joint twists, one column per dof, linear rows first.
"""
import numpy as np
import pinocchio as pin

from ..core.spatial import skew


class Frames:
    def __init__(self, system, q: np.ndarray):
        self.system = system
        self.q = q
        self._columns = self._frames = self._geometry = None
        self._centres = self._rotations = None
        self._boxes = None

    def _kinematics(self):
        """Joint Jacobians and frame placements (copies: the shared data is overwritten by
        the next configuration's computation)."""
        model, data = self.system.model, self.system.data
        pin.computeJointJacobians(model, data, self.q)
        pin.updateFramePlacements(model, data)
        self._columns = data.J.copy()
        self._frames = data.oMf.copy()

    @property
    def columns(self) -> np.ndarray:
        if self._columns is None:
            self._kinematics()
        return self._columns

    def frame(self, frame_id: int) -> pin.SE3:
        if self._frames is None:
            self._kinematics()
        return self._frames[frame_id]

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

    def _homogeneous(self):
        # one 4 x 4 array per item: a single conversion per item, a quarter of the cost of
        # reading translation and rotation apart
        stacked = np.array([t.np for t in self.geometry_placements]).reshape(-1, 4, 4)
        self._centres = stacked[:, :3, 3]
        self._rotations = stacked[:, :3, :3]

    @property
    def centres(self) -> np.ndarray:
        """Every collision item's world position (n x 3), by System.geometries index."""
        if self._centres is None:
            self._homogeneous()
        return self._centres

    @property
    def rotations(self) -> np.ndarray:
        """Every collision item's world orientation (n x 3 x 3)."""
        if self._rotations is None:
            self._homogeneous()
        return self._rotations

    def boxes(self, local_centres: np.ndarray, local_halves: np.ndarray):
        """Every collision item's world axis-aligned bounding box (centres, half extents),
        from the boxes in the items' own frames."""
        if self._boxes is None:
            rotations = self.rotations
            centres = self.centres + np.einsum("nij,nj->ni", rotations, local_centres)
            halves = np.einsum("nij,nj->ni", np.abs(rotations), local_halves)
            self._boxes = centres, halves
        return self._boxes

    def gravity_torque(self) -> np.ndarray:
        system = self.system
        return pin.computeGeneralizedGravity(system.model, system.data, self.q).copy()
