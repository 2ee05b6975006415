"""A plan's motions as ROS messages and as postures in time (for replay, GIFs and storyboards).

Plain Python (the message classes are imported where messages are built). A plan's posture k+1
carries, in its result's ``motion``, the motion from posture k (docs/contracts.md, "Motions").
Between two waypoints joints move linearly, free bodies' positions linearly and their
orientations along the shortest arc (the contract's interpolation).
"""
from __future__ import annotations

import copy
import math

import numpy as np

TRAJECTORY_FRAME = "world"


def transitions(plan: dict) -> list:
    """[(k, parent posture entry, child posture entry, motion)] for every found motion."""
    postures = plan.get("postures") or []
    out = []
    for k in range(1, len(postures)):
        motion = (postures[k].get("result") or {}).get("motion")
        if isinstance(motion, dict) and motion.get("status") == "found":
            out.append((k, postures[k - 1], postures[k], motion))
    return out


def waypoint_times(motion: dict) -> np.ndarray:
    return np.array([w["time_from_start"] for w in motion.get("waypoints") or []], float)


def state_at(motion: dict, t: float):
    """(joints {entity: {joint: value}}, bases {entity: pose}) at time t of the motion."""
    times = waypoint_times(motion)
    if not len(times):
        return {}, {}
    t = min(max(t, 0.0), float(times[-1]))
    k = int(np.searchsorted(times, t, side="right")) - 1
    k = min(max(k, 0), len(times) - 2) if len(times) > 1 else 0
    span = times[k + 1] - times[k] if len(times) > 1 else 1.0
    s = 0.0 if len(times) == 1 or span <= 0 else (t - times[k]) / span
    k1 = min(k + 1, len(times) - 1)
    joints = {}
    for trajectory in motion.get("trajectories") or []:
        a = trajectory["points"][k]["positions"]
        b = trajectory["points"][k1]["positions"]
        joints[trajectory["entity"]] = {name: (1 - s) * x + s * y
                                        for name, x, y in zip(trajectory["joint_names"], a, b)}
    bases = {}
    for body in motion.get("free_bodies") or []:
        a, b = body["poses"][k], body["poses"][k1]
        position = [(1 - s) * x + s * y for x, y in zip(a["position"], b["position"])]
        bases[body["entity"]] = {"position": position,
                                 "quaternion": _slerp(a["quaternion"], b["quaternion"], s)}
    return joints, bases


def _slerp(a, b, s):
    a, b = np.asarray(a, float), np.asarray(b, float)
    dot = float(a @ b)
    if dot < 0:
        b, dot = -b, -dot
    if dot > 0.9995:
        q = a + s * (b - a)
    else:
        angle = math.acos(dot)
        q = (math.sin((1 - s) * angle) * a + math.sin(s * angle) * b) / math.sin(angle)
    return (q / np.linalg.norm(q)).tolist()


def posed_result(child_result: dict, motion: dict, joints: dict, bases: dict) -> dict:
    """The child's result with the entities at a motion's instant, to draw: the contacts held
    along the motion only, without forces (the forces of each waypoint are in the motion)."""
    result = copy.copy(child_result)
    entities = {}
    for name, entity in (child_result.get("entities") or {}).items():
        entity = dict(entity)
        if name in joints:
            entity["joints"] = {**(entity.get("joints") or {}), **joints[name]}
            entity.pop("torques", None)
        if name in bases:
            entity["base"] = bases[name]
        entities[name] = entity
    result["entities"] = entities
    held = set(motion.get("held") or [])
    result["contacts"] = [dict(c, points=[]) for c in child_result.get("contacts") or []
                          if c.get("id") in held]
    result.pop("motion", None)
    return result


def frames(plan: dict, per_second: float, max_frames_per_motion: int = 400):
    """(k, t, posed result, caption) along every motion, `per_second` frames per second of
    motion time (at most max_frames_per_motion per motion, both ends included)."""
    for k, parent, child, motion in transitions(plan):
        duration = float(motion.get("duration_s") or 0.0)
        count = int(min(max(2, math.ceil(duration * per_second) + 1), max_frames_per_motion))
        for i in range(count):
            t = duration * i / (count - 1)
            joints, bases = state_at(motion, t)
            caption = (f"{k}→{k + 1}: {{{','.join(parent['contacts'])}}} → "
                       f"{{{','.join(child['contacts'])}}}  {motion.get('method')} {t:.1f} s")
            yield k, t, posed_result(child["result"], motion, joints, bases), caption


# --- ROS messages -----------------------------------------------------------------------------
def joint_trajectories(plan: dict) -> list:
    """trajectory_msgs/JointTrajectory per robot and transition, in plan order: joint names
    ``<entity>/<joint>`` (as on /contact_planner/joint_states: unique when several robots share
    joint names), header stamp zero (start when received), frame ``world``."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    messages = []
    for _k, _parent, _child, motion in transitions(plan):
        for trajectory in motion.get("trajectories") or []:
            msg = JointTrajectory()
            msg.header.frame_id = TRAJECTORY_FRAME
            msg.joint_names = [f"{trajectory['entity']}/{j}" for j in trajectory["joint_names"]]
            for point in trajectory["points"]:
                p = JointTrajectoryPoint()
                p.positions = [float(v) for v in point["positions"]]
                p.velocities = [float(v) for v in point.get("velocities") or []]
                p.effort = [float(v) for v in point.get("effort") or []]
                stamp = point["time_from_start"]
                p.time_from_start = Duration(sec=int(stamp["sec"]), nanosec=int(stamp["nanosec"]))
                msg.points.append(p)
            messages.append(msg)
    return messages


def object_path_markers(plan: dict, *, stamp=None):
    """visualization_msgs/MarkerArray: per transition and free body, the path of its origin
    (a line strip through the waypoints) and its waypoints (a sphere list)."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    array = MarkerArray()
    clear = Marker()
    clear.header.frame_id = TRAJECTORY_FRAME
    clear.action = Marker.DELETEALL
    array.markers.append(clear)
    for k, _parent, _child, motion in transitions(plan):
        for body in motion.get("free_bodies") or []:
            points = [Point(x=float(p["position"][0]), y=float(p["position"][1]),
                            z=float(p["position"][2])) for p in body["poses"]]
            for mid, (kind, width) in enumerate(((Marker.LINE_STRIP, 0.008),
                                                 (Marker.SPHERE_LIST, 0.02))):
                m = Marker()
                m.header.frame_id = TRAJECTORY_FRAME
                if stamp is not None:
                    m.header.stamp = stamp
                m.ns = f"motion/{k}/{body['entity']}"
                m.id, m.type, m.action = mid, kind, Marker.ADD
                m.pose.orientation.w = 1.0
                m.scale.x = m.scale.y = m.scale.z = width
                m.color.r, m.color.g, m.color.b, m.color.a = 1.0, 0.55, 0.0, 0.9
                m.points = points
                array.markers.append(m)
    return array
