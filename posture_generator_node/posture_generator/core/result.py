"""The posture result JSON: every number a third party needs to verify the posture."""
import numpy as np

from .constraints import PairDistances, contact_points
from .spatial import se3_to_pose


def build_result(system, request, nlp, x, status, solver, goal, margin) -> dict:
    nlp.max_violation(x)  # evaluates at x, so nlp.kin / torques / terms describe x
    kin = nlp.kin
    result = {
        "status": status,
        "request_id": str(request.get("request_id", "")),
        "scenario": system.name,
        "contact_ids": [c.id for c in nlp.contacts],
        "gravity": [float(v) for v in system.model.gravity.linear],
        "entities": {name: _entity(system, kin, nlp.torque, entity)
                     for name, entity in system.entities.items()},
        "contacts": [_contact(kin, nlp, x, contact) for contact in nlp.contacts],
        "collision": _collision(system, kin, nlp.collisions.pairs, margin),
        "goal": _goal(system, goal),
        "objective": {"total": float(nlp.f), **{k: float(v) for k, v in nlp.terms.items()}},
        "weights": {"object_distance": nlp.w_object, "torque": nlp.w_torque,
                    "regularization": nlp.w_regularization},
        "solver": solver,
    }
    if result["goal"] is None:
        del result["goal"]
    return result


def _entity(system, kin, torque, entity):
    model = system.model
    base = kin.joint_placements[entity.root_joint_id] if entity.root_joint_id else entity.base
    out = {
        "kind": entity.kind,
        "model": entity.model_label,
        "base": se3_to_pose(base),
        "joints": {name: float(kin.q[model.joints[j].idx_q]) for name, j in entity.actuated_joints},
        "torques": {name: float(torque[model.joints[j].idx_v]) for name, j in entity.actuated_joints},
    }
    if entity.locked_joints:
        out["locked_joints"] = dict(entity.locked_joints)
    return out


def _surface(surface):
    return {"name": surface.name, "entity": surface.entity, "link": surface.link,
            "placement": se3_to_pose(surface.placement),
            "half_extents": [float(v) for v in surface.half_extents],
            "mu": surface.mu, "adhesion": surface.adhesion}


def _contact(kin, nlp, x, contact):
    location = x[nlp.layout.location(contact.id)]
    normal = kin.frame(contact.a.frame_id).rotation[:, 2]
    points = [{"position": [float(v) for v in point],
               "normal": [float(v) for v in normal],
               "force": [float(v) for v in x[nlp.layout.force(contact.id, k)]]}
              for k, point in enumerate(contact_points(kin, contact))]
    return {"id": contact.id, "mu": contact.mu, "adhesion": contact.adhesion,
            "surfaces": [_surface(contact.a), _surface(contact.b)],
            "location": {"x": float(location[0]), "y": float(location[1]),
                         "theta": float(np.arctan2(np.sin(location[2]), np.cos(location[2])))},
            "points": points}


def _collision(system, kin, pairs, margin):
    distances = PairDistances(system).distances(kin, pairs)
    listed = [{"a": _item(system.geometries[i]), "b": _item(system.geometries[k]),
               "distance": float(distance)} for (i, k), distance in zip(pairs, distances)]
    return {"margin": float(margin), "pairs": listed}


def _item(item):
    return {"entity": item.entity, "link": item.link, "geometry": item.index}


def _goal(system, goal):
    if goal is None:
        return None
    joint_id, position = goal
    name = next(n for n, e in system.entities.items() if e.root_joint_id == joint_id)
    return {"object": name, "position": [float(v) for v in position]}
