"""The motion JSON: time stamps within the velocity limits, one JointTrajectory per robot.

Timing: consecutive waypoints are joined at constant joint speed, each gap taking the time its
slowest joint needs at `velocity_scale` times its URDF velocity limit (quasi-static: the motion
is slow enough for the static checks to describe it). Velocities at the waypoints are the
average of the two gaps' (zero at both ends), so a joint_trajectory_controller's cubic splines
pass through every waypoint at no more than the gaps' speeds.
"""
import numpy as np

from .state import entity_poses

MIN_GAP_S = 1e-3


def time_stamps(system, waypoints, velocity_scale: float) -> np.ndarray:
    model = system.model
    actuated_q = np.array([model.joints[j].idx_q for e in system.entities.values()
                           for _, j in e.actuated_joints], int)
    actuated_v = np.array([model.joints[j].idx_v for e in system.entities.values()
                           for _, j in e.actuated_joints], int)
    limits = np.asarray(model.velocityLimit, float)[actuated_v] * velocity_scale
    limits = np.where(limits > 0, limits, np.inf)
    times = [0.0]
    for prev, nxt in zip(waypoints, waypoints[1:]):
        change = np.abs(nxt.q[actuated_q] - prev.q[actuated_q]) if len(actuated_q) else np.zeros(0)
        gap = float(np.max(change / limits, initial=0.0))
        times.append(times[-1] + max(gap, MIN_GAP_S))
    return np.array(times)


def _duration(seconds: float) -> dict:
    sec = int(np.floor(seconds))
    return {"sec": sec, "nanosec": int(round((seconds - sec) * 1e9)) % 1_000_000_000}


def robot_trajectories(system, waypoints, times) -> list:
    """One trajectory_msgs/JointTrajectory-shaped dict per robot entity whose joints move
    (a robot left out keeps its joints as they are in both postures)."""
    model = system.model
    order = {int(v): k for k, v in enumerate(system.actuated_dofs)}
    out = []
    for name, entity in system.entities.items():
        if entity.kind not in ("fixed_robot", "floating_robot") or not entity.actuated_joints:
            continue
        idx_q = np.array([model.joints[j].idx_q for _, j in entity.actuated_joints], int)
        idx_v = np.array([model.joints[j].idx_v for _, j in entity.actuated_joints], int)
        torque_rows = np.array([order[int(v)] for v in idx_v], int)   # in the LP's torques
        positions = np.array([w.q[idx_q] for w in waypoints])
        if np.all(positions == positions[0]):
            continue
        velocities = np.zeros_like(positions)
        for k in range(1, len(waypoints) - 1):
            before = (positions[k] - positions[k - 1]) / max(times[k] - times[k - 1], MIN_GAP_S)
            after = (positions[k + 1] - positions[k]) / max(times[k + 1] - times[k], MIN_GAP_S)
            velocities[k] = 0.5 * (before + after)
        points = []
        for k, w in enumerate(waypoints):
            point = {"positions": positions[k].tolist(), "velocities": velocities[k].tolist(),
                     "time_from_start": _duration(times[k])}
            if w.torques is not None:
                point["effort"] = w.torques[torque_rows].tolist()
            points.append(point)
        out.append({"entity": name, "joint_names": [short for short, _ in entity.actuated_joints],
                    "points": points})
    return out


def motion_json(system, start, goal, transition, waypoints, method, attempts, options, margin,
                elapsed) -> dict:
    base = {"from_contacts": list(start.contacts), "to_contacts": list(goal.contacts),
            "transition": transition["kind"], "held": transition["held"],
            "made": transition["made"], "broken": transition["broken"],
            "options": options.as_dict(), "collision_margin": margin, "attempts": attempts,
            "compute_time_s": elapsed}
    if waypoints is None:
        last = attempts[-1]["message"] if attempts else "no method was tried"
        return {"status": "not_found", "method": None,
                "message": f"no motion found: {last}", **base}
    times = time_stamps(system, waypoints, options.velocity_scale)
    pair_names = {}
    for w in waypoints:
        if w.pair is not None and w.pair not in pair_names:
            a, b = system.geometries[w.pair[0]], system.geometries[w.pair[1]]
            pair_names[w.pair] = f"{a.entity}/{a.link} - {b.entity}/{b.link}"
    closest = min(waypoints, key=lambda w: w.distance)
    checks = {
        "min_distance": _finite(closest.distance),
        "min_distance_pair": pair_names.get(closest.pair),
        "max_contact_drift": max(max(w.drift, w.gap_drift) for w in waypoints),
        "min_stability_margin": min(w.margin for w in waypoints),
        "swept_collision_check": "conservative advancement: every gap between two waypoints "
                                 "proven to keep the margin (less 0.5 mm) from distances at its "
                                 "ends and bounds on how far the two bodies' points move "
                                 "relative to each other",
    }
    free_bodies = [n for n, e in system.entities.items() if e.root_joint_id]
    poses = [entity_poses(system, w.frames) for w in waypoints]
    return {"status": "found", "method": method,
            "message": f"{method} path, {len(waypoints)} waypoints, {times[-1]:.2f} s",
            **base,
            "duration_s": float(times[-1]),
            "trajectories": robot_trajectories(system, waypoints, times),
            "free_bodies": [{"entity": n, "poses": [p[n] for p in poses]} for n in free_bodies],
            "waypoints": [{"time_from_start": float(t), "phase": w.phase,
                           "contacts": sorted(w.load),
                           "forces": {cid: f.tolist() for cid, f in w.forces.items()},
                           "stability_margin": w.margin,
                           "min_distance": _finite(w.distance),
                           "contact_drift": w.drift}
                          for t, w in zip(times, waypoints)],
            "checks": checks}


def _finite(value):
    return float(value) if np.isfinite(value) else None
