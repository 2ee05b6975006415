"""Small conversions between poses as JSON ({position, quaternion [x, y, z, w]}) and pinocchio."""
import numpy as np
import pinocchio as pin


def pose_to_se3(pose: dict | None) -> pin.SE3:
    if not pose:
        return pin.SE3.Identity()
    position = np.asarray(pose.get("position", [0.0, 0.0, 0.0]), dtype=float)
    x, y, z, w = pose.get("quaternion", [0.0, 0.0, 0.0, 1.0])
    quaternion = pin.Quaternion(w, x, y, z)  # pinocchio's constructor takes w first
    if quaternion.norm() < 1e-9:
        raise ValueError("quaternion has zero norm")
    quaternion.normalize()
    return pin.SE3(quaternion.matrix(), position)


def se3_to_pose(placement: pin.SE3) -> dict:
    quaternion = pin.Quaternion(placement.rotation)
    quaternion.normalize()
    return {"position": [float(v) for v in placement.translation],
            "quaternion": [float(quaternion.x), float(quaternion.y),
                           float(quaternion.z), float(quaternion.w)]}


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rot_z(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# Turning a surface frame by pi about its x axis makes its normal point the other way.
FLIP_X = np.diag([1.0, -1.0, -1.0])
