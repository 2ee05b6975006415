"""What a scenario entity may ask of its URDF beyond the file itself.

* ``locked_joints`` -- joints held at given values (a humanoid's fingers and head, a gripper
  kept open): Pinocchio's ``buildReducedModel`` turns them into fixed joints, so they are no
  longer variables and the links they carried join their parent's rigid body (collision
  elements of one rigid body are never checked against each other). A locked joint's torque is
  not a constraint of the posture: lock joints that carry little load.
* ``srdf`` -- a robot's SRDF (the MoveIt / example-robot-data semantic description): its
  ``<disable_collisions link1 link2/>`` pairs are never checked, as MoveIt does. These are the
  pairs that its setup assistant found adjacent, in collision at the default configuration, or
  never in collision over random configurations: e.g. a humanoid's hip meshes, which overlap the
  pelvis at every configuration although two joints apart.

Both are plain configuration (entities.<name>.locked_joints / srdf in a scenario); nothing here
knows a particular robot.
"""
from __future__ import annotations

import pinocchio as pin

from . import errors
from .errors import RequestError
from .limits import robot_xml


def lock_joints(model, geometry, locked: dict, field_name: str):
    """(reduced model, reduced geometry) with the joints of `locked` ({URDF joint name: value})
    fixed at their values; the model's own names, before any prefix. A name that is not a 1-dof
    joint of the model is UNKNOWN_JOINT, a value outside its limits INVALID_SCENARIO."""
    if not locked:
        return model, geometry
    reference = pin.neutral(model)
    joint_ids = []
    for name, value in locked.items():
        where = f"{field_name}/{name}"
        if not model.existJointName(name):
            movable = [model.names[j] for j in range(1, model.njoints)
                       if model.joints[j].nv == 1]
            raise RequestError(errors.UNKNOWN_JOINT, where,
                               f"the model has no joint {name!r} (its 1-dof joints: "
                               f"{', '.join(movable)})")
        joint_id = model.getJointId(name)
        joint = model.joints[joint_id]
        if joint.nq != 1 or joint.nv != 1:
            raise RequestError(errors.UNKNOWN_JOINT, where,
                               f"joint {name!r} ({joint.shortname()}) is not a revolute or "
                               "prismatic joint: only those can be locked")
        low = float(model.lowerPositionLimit[joint.idx_q])
        high = float(model.upperPositionLimit[joint.idx_q])
        if not low - 1e-9 <= float(value) <= high + 1e-9:
            raise RequestError(errors.INVALID_SCENARIO, where,
                               f"{float(value):g} is outside the joint's limits "
                               f"[{low:g}, {high:g}]")
        reference[joint.idx_q] = float(value)
        joint_ids.append(joint_id)
    reduced, (reduced_geometry,) = pin.buildReducedModel(model, [geometry], joint_ids, reference)
    return reduced, reduced_geometry


def srdf_disabled_pairs(xml: str, links: set, field_name: str) -> list[tuple[str, str]]:
    """The (link1, link2) pairs of an SRDF's <disable_collisions> elements whose links are both
    in `links` (pairs naming other links are left out: an SRDF often describes a larger model
    than the URDF used, e.g. a robot without its grippers). INVALID_MODEL if it is not XML."""
    root = robot_xml(xml, field_name, "SRDF")
    pairs = []
    for element in root.iter("disable_collisions"):
        first, second = element.get("link1"), element.get("link2")
        if first in links and second in links and first != second:
            pairs.append((first, second))
    return pairs

