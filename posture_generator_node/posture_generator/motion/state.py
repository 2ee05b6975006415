"""A posture as the motion planner sees it: a configuration, its contacts and their locations."""
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..core import errors
from ..core.errors import RequestError
from ..core.spatial import pose_to_se3, se3_to_pose
from ..core.system import set_joints


@dataclass
class PostureState:
    q: np.ndarray
    contacts: tuple                                   # contact ids, sorted
    locations: dict = field(default_factory=dict)     # id -> np.array([x, y, theta])

    @classmethod
    def from_result(cls, system, result: dict, where: str = "posture") -> "PostureState":
        """From a posture result (or anything with its `entities` and `contacts`)."""
        q = configuration(system, result.get("entities") or {}, f"{where}/entities")
        locations = {}
        for index, contact in enumerate(result.get("contacts") or []):
            cid = contact.get("id") if isinstance(contact, dict) else None
            if cid not in system.contacts:
                raise RequestError(errors.UNKNOWN_CONTACT, f"{where}/contacts/{index}",
                                   f"unknown contact {cid!r} (known: {', '.join(system.contacts)})")
            loc = contact.get("location") or {}
            try:
                locations[cid] = np.array([loc["x"], loc["y"], loc["theta"]], float)
            except (KeyError, TypeError, ValueError):
                raise RequestError(errors.SCHEMA_VIOLATION, f"{where}/contacts/{index}/location",
                                   "needs x, y and theta") from None
        system.check_posture(list(locations), f"{where}/contacts")
        return cls(q, tuple(sorted(locations)), locations)


def configuration(system, entities: dict, where: str) -> np.ndarray:
    """q of the combined model from a result's entities (joint values by name, base poses)."""
    q = system.q_default.copy()
    for name, spec in entities.items():
        entity = system.entities.get(name)
        if entity is None:
            raise RequestError(errors.UNKNOWN_ENTITY, f"{where}/{name}",
                               f"unknown entity {name!r} (known: {', '.join(system.entities)})")
        set_joints(system, q, name, (spec or {}).get("joints") or {}, f"{where}/{name}/joints")
        if entity.root_joint_id and (spec or {}).get("base"):
            idx = system.model.joints[entity.root_joint_id].idx_q
            q[idx:idx + 7] = pin.SE3ToXYZQUAT(pose_to_se3(spec["base"]))
    return q


def entity_poses(system, frames) -> dict:
    """Base pose of every free body (objects, floating robots) at a configuration."""
    model = system.model
    out = {}
    for name, entity in system.entities.items():
        if entity.root_joint_id:
            idx = model.joints[entity.root_joint_id].idx_q
            q = frames.q[idx:idx + 7]
            out[name] = se3_to_pose(pin.XYZQUATToSE3(q))
    return out
