"""Motions between the postures of a plan (issue 16, "What it must show").

Plans are made with the planner core and the posture service core (no ROS: the node's code
path for a SolvePosture request, motion included), and every motion is checked by
tests/support/verify_motion.py, which shares no code with the product and resamples each motion
at 1 cm of body-point motion: held contacts within 1 mm, a force LP at every sample, distances
at least the margin, joint and velocity limits, the approach and retreat along the normal.
"""
from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from contact_planner.core.search import plan
from contact_planner.planning_service import PlanningService
from posture_generator.service_core import PostureService
from tests.support.verify_motion import verify_motion
from tests.support.verify_posture import validate_json

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
SCENARIOS = CONFIG / "scenarios"
DATA = Path(__file__).resolve().parent / "data"
THESIS_AND_HANDOVER = ["seed_s1_one_platform", "seed_s2_two_platforms", "seed_s3_swapped",
                       "panda_ur5_box_handover"]
WALL_URDF = """<?xml version="1.0"?>
<robot name="wall">
  <link name="wall">
    <collision><geometry><box size="{x} {y} {z}"/></geometry></collision>
  </link>
</robot>
"""


class ServiceSolver:
    """The planner's PostureSolver over the posture service core (JSON in, JSON out)."""

    def __init__(self, model_dirs, scenario_dirs=(SCENARIOS,)):
        self.service = PostureService([str(d) for d in model_dirs], [str(d) for d in scenario_dirs])
        self.requests = []

    def solve_many(self, requests):
        results = []
        for request in requests:
            self.requests.append(request)
            ok, code, message, text = self.service.handle(json.dumps(request))
            assert ok, f"{code}: {message}"
            results.append(json.loads(text))
        return results


def make_plan(request: dict, model_dirs=(CONFIG,), events=None):
    service = PlanningService([str(d) for d in model_dirs], [str(SCENARIOS)])
    solver = ServiceSolver(model_dirs)
    problem = service.prepare(json.dumps(request))
    return plan(problem, solver, events), solver


def scenario_of(name):
    return yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())


def assert_motions_valid(result_plan, scenario, model_dirs=(CONFIG,)):
    postures = result_plan["postures"]
    for parent, child in zip(postures, postures[1:]):
        motion = child["result"].get("motion")
        assert motion is not None, f"no motion to {child['contacts']}"
        assert motion["status"] == "found", motion["message"]
        violations = verify_motion(motion, parent["result"], child["result"], scenario,
                                   model_dirs)
        assert not violations, (f"motion {parent['contacts']} -> {child['contacts']}:\n  "
                                + "\n  ".join(violations))


_PLANS: dict = {}


def planned(name):
    if name not in _PLANS:
        _PLANS[name] = make_plan({"scenario": name, "strategy": "greedy"})[0]
    return _PLANS[name]


@pytest.mark.parametrize("name", THESIS_AND_HANDOVER)
def test_every_motion_of_the_plan_is_verified(name):
    result = planned(name)
    assert result["status"] == "goal_reached", result["message"]
    validate_json(result, "plan")
    assert_motions_valid(result, scenario_of(name))
    for posture in result["postures"][1:]:
        motion = posture["result"]["motion"]
        # per robot, the shape of trajectory_msgs/JointTrajectory; the ends are the postures
        for trajectory in motion["trajectories"]:
            entity = posture["result"]["entities"][trajectory["entity"]]
            assert trajectory["joint_names"] == list(entity["joints"])
            assert trajectory["points"][-1]["positions"] == pytest.approx(
                list(entity["joints"].values()), abs=1e-9)
            assert trajectory["points"][0]["velocities"] == [0.0] * len(trajectory["joint_names"])
        assert motion["checks"]["max_contact_drift"] <= 1e-3
        assert motion["checks"]["min_stability_margin"] >= 0.0


def test_transfer_approaches_and_transit_retreats_along_the_normal():
    result = planned("seed_s1_one_platform")
    phases = [[w["phase"] for w in p["result"]["motion"]["waypoints"]]
              for p in result["postures"][1:]]
    transfer, transit = phases
    assert transfer[-1] == "approach" and "approach" not in transfer[:transfer.index("approach")]
    assert transit[0] == "retreat" and "transit" in transit
    # the made contact carries the load only at the end, the broken one only at the start
    made = result["postures"][1]["result"]["motion"]
    assert made["waypoints"][-1]["contacts"] == ["C1", "C2"]
    assert all(w["contacts"] == ["C1"] for w in made["waypoints"][:-1])
    broken = result["postures"][2]["result"]["motion"]
    assert broken["waypoints"][0]["contacts"] == ["C1", "C2"]
    assert all(w["contacts"] == ["C2"] for w in broken["waypoints"][1:])


def test_the_verifier_finds_tampered_motions():
    result = planned("seed_s1_one_platform")
    parent, child = result["postures"][0]["result"], result["postures"][1]["result"]
    scenario = scenario_of("seed_s1_one_platform")
    motion = child["motion"]
    middle = len(motion["waypoints"]) // 2

    bent = copy.deepcopy(motion)   # a held arm's joint moved, the object left where it was
    points = next(t for t in bent["trajectories"] if t["entity"] == "platform")["points"]
    points[middle]["positions"][1] += 0.05
    assert any(v.startswith("[contact]") for v in verify_motion(bent, parent, child, scenario,
                                                                 [CONFIG]))

    hurried = copy.deepcopy(motion)   # ten times faster than the velocity limits allow
    for trajectory in hurried["trajectories"]:
        for point in trajectory["points"]:
            t = point["time_from_start"]["sec"] + 1e-9 * point["time_from_start"]["nanosec"]
            t /= 10.0
            point["time_from_start"] = {"sec": int(t), "nanosec": int((t - int(t)) * 1e9)}
    assert any(v.startswith("[velocity]") for v in verify_motion(hurried, parent, child,
                                                                 scenario, [CONFIG]))

    dropped = copy.deepcopy(motion)   # nothing holds the stick in the middle of the motion
    for waypoint in dropped["waypoints"][middle - 1:middle + 2]:
        waypoint["contacts"] = []
    assert any(v.startswith("[stability]") for v in verify_motion(dropped, parent, child,
                                                                  scenario, [CONFIG]))


WALL_SIZE = 0.2
NLP_REACH = 0.17   # m: beyond the posture NLP's reach for collision pairs (0.15 m plus the
                   # margin), so that postures away from a wall solve as without it


def _system(scenario, model_dirs=(CONFIG,)):
    from posture_generator.core import ModelLibrary, System
    return System(scenario, ModelLibrary(list(model_dirs), [SCENARIOS]))


def _configurations(system, motion, rows, base):
    """The configurations of a motion's waypoints `rows` (from its trajectories and poses; the
    robots without a trajectory as in the posture result `base`)."""
    from posture_generator.motion import PostureState
    out = []
    for w in rows:
        entities = {n: {"joints": dict(e.get("joints") or {})}
                    for n, e in base["entities"].items()}
        for t in motion["trajectories"]:
            entities[t["entity"]] = {"joints": dict(zip(t["joint_names"],
                                                        t["points"][w]["positions"]))}
        for body in motion["free_bodies"]:
            entities.setdefault(body["entity"], {})["base"] = body["poses"][w]
        out.append(PostureState.from_result(system, {"entities": entities, "contacts": []}).q)
    return out


def _wall_place(system, keep_clear, passing, clearance):
    """Where a WALL_SIZE cube is at least `clearance` from every movable item in the
    configurations `keep_clear`, at the place of a movable item in one of `passing` (the
    farthest such place), or None."""
    import coal
    from posture_generator.motion.frames import Frames

    def _transform(placement):   # a copy: the placements live in the Frames' own storage
        return coal.Transform3s(np.array(placement.rotation), np.array(placement.translation))

    placed = []
    for q in keep_clear:   # world-fixed items never meet a wall: their pairs are not checked
        frames = Frames(system, q)
        placed += [(g.shape, _transform(frames.geometry_placements[n]))
                   for n, g in enumerate(system.geometries) if g.joint_id]
    cube = coal.Box(WALL_SIZE, WALL_SIZE, WALL_SIZE)
    request = coal.DistanceRequest()

    def distance(at, shape, other):   # a fresh result: coal keeps the smallest one it saw
        return coal.distance(cube, at, shape, other, request, coal.DistanceResult())

    best, where = -np.inf, None
    for q in passing:
        frames = Frames(system, q)
        for n, g in enumerate(system.geometries):
            if not g.joint_id:
                continue
            placement = frames.geometry_placements[n]
            for offset in _inner_points(g.shape):
                point = placement.translation + placement.rotation @ offset
                at = coal.Transform3s(np.eye(3), point)
                gap = min(distance(at, shape, other) for shape, other in placed)
                if gap > best:
                    best, where = gap, point
    return where if best >= clearance else None


def _inner_points(shape):
    """Points inside a collision shape, in its frame: its centre and towards its ends along
    each axis (a stick's ends, a capsule's caps)."""
    import coal
    if isinstance(shape, coal.Box):
        half = 0.8 * np.asarray(shape.halfSide)
        return [np.zeros(3)] + [sign * half[i] * np.eye(3)[i] for i in range(3) for sign in (1, -1)]
    if isinstance(shape, coal.Capsule):
        return [np.zeros(3), np.array([0, 0, shape.halfLength]), np.array([0, 0, -shape.halfLength])]
    return [np.zeros(3)]


def _with_wall(tmp_path, name, position):
    (tmp_path / "environment").mkdir(exist_ok=True)
    (tmp_path / "environment" / "wall.urdf").write_text(
        WALL_URDF.format(x=WALL_SIZE, y=WALL_SIZE, z=WALL_SIZE))
    scenario = scenario_of(name)
    scenario["name"] = f"{name}_walled"
    scenario["entities"]["wall"] = {"kind": "environment", "model": "environment/wall.urdf",
                                    "base": {"position": [float(v) for v in position],
                                             "quaternion": [0.0, 0.0, 0.0, 1.0]}}
    return scenario


def test_a_wall_across_the_direct_path_is_not_gone_through(tmp_path):
    """Two configurations holding the stick (waypoints of a planned motion) joined by the
    direct path; a wall put across that path, clear of both: the direct path now fails on the
    wall, and with sampling any motion found goes around it (verified with the wall)."""
    from posture_generator.motion import MotionOptions, MotionPlanner, PostureState

    name = "seed_s1_one_platform"
    free_plan = planned(name)
    child = free_plan["postures"][1]["result"]
    motion = child["motion"]
    system = _system(scenario_of(name))
    rows = [len(motion["waypoints"]) // 5, 3 * len(motion["waypoints"]) // 5]
    ends = _configurations(system, motion, rows, child)
    held = [c for c in free_plan["postures"][0]["result"]["contacts"]]
    posture = lambda q: {"entities": _entities(system, q), "contacts": held}   # noqa: E731
    start, goal = (PostureState.from_result(system, posture(q)) for q in ends)
    free = MotionPlanner(system).plan(start, goal, MotionOptions(sampling=False))
    assert free["status"] == "found", free["message"]
    passing = _configurations(system, free, range(1, len(free["waypoints"]) - 1), child)
    position = _wall_place(system, ends, passing, system.margin + 0.01)
    assert position is not None, "no place for a wall"
    scenario = _with_wall(tmp_path, name, position)
    walled = _system(scenario, (CONFIG, tmp_path))
    planner = MotionPlanner(walled)
    start, goal = (PostureState.from_result(walled, posture(q)) for q in ends)
    results = [_result_with_wall(child, posture(q), scenario) for q in ends]
    blocked = planner.plan(start, goal, MotionOptions(sampling=False))
    if blocked["status"] == "found":   # the other straight path (free bodies led) went around
        assert not verify_motion(blocked, *results, scenario, [CONFIG, tmp_path],
                                 check_schema=False)
        assert any("wall/wall" in a["message"] for a in blocked["attempts"]) or \
            blocked["waypoints"] != free["waypoints"]
    else:
        assert any("wall/wall" in a["message"] for a in blocked["attempts"]), blocked["attempts"]
    around = planner.plan(start, goal, MotionOptions(time_limit_s=10.0))
    if around["status"] == "found":
        assert not verify_motion(around, *results, scenario, [CONFIG, tmp_path],
                                 check_schema=False)


def _result_with_wall(child, posture, scenario):
    """A result-like posture (what verify_motion reads) of `posture`, the wall among its
    entities."""
    entities = {n: {**child["entities"][n], **e} for n, e in posture["entities"].items()}
    entities["wall"] = {"kind": "environment", "model": "environment/wall.urdf",
                        "base": scenario["entities"]["wall"]["base"], "joints": {},
                        "torques": {}}
    return {**posture, "gravity": child["gravity"], "collision": child["collision"],
            "entities": entities}


def _entities(system, q):
    from posture_generator.core.spatial import se3_to_pose
    import pinocchio as pin
    out = {}
    for name, entity in system.entities.items():
        spec = {"joints": {j: float(q[system.model.joints[i].idx_q])
                           for j, i in entity.actuated_joints}}
        if entity.root_joint_id:
            idx = system.model.joints[entity.root_joint_id].idx_q
            spec["base"] = se3_to_pose(pin.XYZQUATToSE3(q[idx:idx + 7]))
        out[name] = spec
    return out


def test_a_transition_without_a_motion_makes_the_planner_look_elsewhere(tmp_path):
    """The planner with a wall across the path of one transition's motion (clear of the
    postures): every motion it keeps is clear of the wall (verified), and either it went
    around the wall or the child was refused (counted) and the plan ended no_plan."""
    name = "seed_s1_one_platform"
    free_plan = planned(name)
    system = _system(scenario_of(name))
    postures = free_plan["postures"]
    keep = [PostureState_q(system, p["result"]) for p in postures]
    passing = []
    for p in postures[1:]:
        motion = p["result"]["motion"]
        passing += _configurations(system, motion, range(1, len(motion["waypoints"]) - 1, 3),
                                   p["result"])
    position = _wall_place(system, keep, passing, NLP_REACH)
    assert position is not None, "no place for a wall"
    scenario = _with_wall(tmp_path, name, position)
    model_dirs = (CONFIG, tmp_path)
    events = []
    walled, _ = make_plan({"system": scenario, "strategy": "greedy",
                           "motion_options": {"time_limit_s": 6.0}}, model_dirs, events.append)
    assert [p["contacts"] for p in walled["postures"][:1]] == [["C1"]]
    assert_motions_valid(walled, scenario, model_dirs)
    refused = [e for e in events if e["kind"] == "motion_planned" and e["status"] == "not_found"]
    assert walled["statistics"]["motions_not_found"] == len(refused)
    if walled["status"] != "goal_reached":
        assert walled["status"] == "no_plan" and refused, walled["message"]


def PostureState_q(system, result):
    from posture_generator.motion import PostureState
    return PostureState.from_result(system, result).q


def test_an_approach_that_folds_the_wrist_onto_itself_uses_the_arms_redundancy():
    """S2's {C3} -> {C3,C4} (the postures the default solve returned at b024986, in
    tests/unit/data): the C4 pad lifted 5 cm along its normal by the held contacts' projection
    alone folds platform2's right wrist, link5 and link7 within the margin; the planner pushes
    them apart in the null space of the held contacts (the 7-dof arm's self-motion), and the
    motion is found by the direct path and verified."""
    import coal
    from posture_generator.motion import MotionOptions, MotionPlanner, PostureState
    from posture_generator.motion.held import HeldContacts

    data = json.loads((DATA / "s2_approach_grazing_the_wrist.json").read_text())
    scenario = scenario_of("seed_s2_two_platforms")
    system = _system(scenario)
    planner = MotionPlanner(system)
    start = PostureState.from_result(system, data["parent"])
    goal = PostureState.from_result(system, data["child"])
    margin = data["child"]["collision"]["margin"]
    lifted = HeldContacts(system, [system.contacts[c] for c in ("C3", "C4")], goal.locations,
                          {"C4": 0.05})
    q, frames = planner.projector.project(goal.q, lifted)
    assert q is not None
    items = {(g.entity, g.link): n for n, g in enumerate(system.geometries)}
    a, b = items[("platform2", "right_link5")], items[("platform2", "right_link7")]
    placements = frames.geometry_placements
    folded = coal.distance(system.geometries[a].shape, placements[a],
                           system.geometries[b].shape, placements[b],
                           coal.DistanceRequest(), coal.DistanceResult())
    assert folded < margin - 1e-3, "the case no longer grazes: the test would prove nothing"

    motion = planner.plan(start, goal, MotionOptions(sampling=False), margin=margin)
    assert motion["status"] == "found" and motion["method"] == "direct", motion["attempts"]
    phases = [w["phase"] for w in motion["waypoints"]]
    assert phases[-1] == "approach" and phases.count("approach") >= 5
    assert not verify_motion(motion, data["parent"], data["child"], scenario, [CONFIG])


def _motion_between(data_file, name, options):
    from posture_generator.motion import MotionPlanner, PostureState
    data = json.loads((DATA / data_file).read_text())
    scenario = scenario_of(name)
    system = _system(scenario)
    start = PostureState.from_result(system, data["parent"])
    goal = PostureState.from_result(system, data["child"])
    motion = MotionPlanner(system).plan(start, goal, options,
                                        margin=data["child"]["collision"]["margin"])
    return motion, data, scenario


def test_an_approach_that_cannot_be_done_refuses_the_transition_before_any_main_segment():
    """S1's first {C1} -> {C1,C2} child (tests/unit/data) with a 3 m approach: the C2 pad cannot
    be backed off that far (the stick would go through the floor), whatever path the main
    segment takes (it ends at the approach's start exactly), so the transition is refused once
    the approach fails, before the direct variants and OMPL's three searches."""
    from posture_generator.motion import MotionOptions
    motion, _, _ = _motion_between("s1_approach_wrist_at_its_limit.json", "seed_s1_one_platform",
                                   MotionOptions(approach_distance=3.0))
    assert motion["status"] == "not_found"
    assert [a["method"] for a in motion["attempts"]] == ["direct"]
    assert motion["attempts"][0]["message"].startswith("approach:")
    assert not any(stage.startswith(("direct", "sampling")) for stage in motion["profile"]["stages"])


def test_an_approach_the_pads_arm_alone_cannot_follow_moves_every_dof_where_it_must():
    """The same child with the default 5 cm approach: halfway along it the C2 arm's wrist is at
    its joint limit, and that arm alone cannot keep the pad on the normal (the projection stalls
    0.3 mm off; refused until 2026-12, the child was then solved again and its motion sampled);
    those waypoints move every dof (the other arm carries the stick along), the direct path
    does it, and the verifier accepts the motion."""
    from posture_generator.motion import MotionOptions
    motion, data, scenario = _motion_between("s1_approach_wrist_at_its_limit.json",
                                             "seed_s1_one_platform", MotionOptions(sampling=False))
    assert motion["status"] == "found" and motion["method"] == "direct", motion["attempts"]
    phases = [w["phase"] for w in motion["waypoints"]]
    assert phases[-1] == "approach" and phases.count("approach") >= 3
    assert not verify_motion(motion, data["parent"], data["child"], scenario, [CONFIG])


def test_a_transfer_whose_straight_paths_hit_the_object_comes_in_from_farther_out():
    """S3's {C1} -> {C1,C4} (tests/unit/data): both straight paths bring platform2's right pad
    within the margin of the stick on the way to the approach's start; through the posture
    with the pad 15 cm off along the normal, the direct path does it (OMPL did at c4526eb), and
    the verifier accepts the motion."""
    from posture_generator.motion import MotionOptions
    motion, data, scenario = _motion_between("s3_handover_via_the_far_pad.json",
                                             "seed_s3_swapped", MotionOptions(sampling=False))
    assert motion["status"] == "found" and motion["method"] == "direct", motion["attempts"]
    assert "direct 2" in motion["profile"]["stages"] and \
        "direct 3" not in motion["profile"]["stages"]
    assert not verify_motion(motion, data["parent"], data["child"], scenario, [CONFIG])


def test_without_sampling_a_transition_the_direct_path_cannot_do_is_refused():
    """With the direct path alone, a transition it cannot do (S3's hand-over: the straight
    path takes the stick through the floor, deeper than a push off the floor can mend) makes
    the child refused, counted, and the plan ends no_plan."""
    events = []
    result, _ = make_plan({"scenario": "seed_s3_swapped",
                           "motion_options": {"sampling": False}}, events=events.append)
    refused = [e for e in events if e["kind"] == "motion_planned" and e["status"] == "not_found"]
    if result["status"] == "goal_reached":   # the direct path sufficed after all: all verified
        assert_motions_valid(result, scenario_of("seed_s3_swapped"))
        return
    assert result["status"] == "no_plan" and refused
    assert result["statistics"]["motions_not_found"] == len(refused)
    assert all(e["reason"].startswith("no motion found") for e in refused)


def test_motions_can_be_switched_off():
    result, solver = make_plan({"scenario": "seed_s1_one_platform", "motions": False})
    assert result["status"] == "goal_reached"
    assert all("motion" not in r for r in solver.requests)
    assert all("motion" not in p["result"] for p in result["postures"])
    assert result["statistics"]["motions_not_found"] == 0


def test_child_requests_carry_the_parent_posture_and_the_options():
    _, solver = make_plan({"scenario": "seed_s1_one_platform", "budgets": {"max_postures": 3},
                           "motion_options": {"approach_distance": 0.03}})
    # lazy motions: a child's posture first, its motion when the search enters it (the same
    # request again, with the motion)
    children = [r for r in solver.requests[1:] if not r["request_id"].endswith("/motion")]
    motions = [r for r in solver.requests if r["request_id"].endswith("/motion")]
    assert children and not any("motion" in r for r in children)
    assert motions and all(r["motion"]["options"] == {"approach_distance": 0.03}
                           for r in motions)
    by_id = {r["request_id"]: r for r in children}
    for r in motions:
        asked = {k: v for k, v in r.items() if k not in ("motion", "request_id")}
        assert asked == {k: v for k, v in by_id[r["request_id"][:-len("/motion")]].items()
                         if k != "request_id"}
    first = motions[0]["motion"]["from"]
    assert [c["id"] for c in first["contacts"]] == ["C1"]
    assert set(first["entities"]) == {"platform", "stick", "floor"}


@pytest.mark.parametrize("options, field", [
    ({"approach_distance": -1}, "motion_options/approach_distance"),
    ({"warp": 1}, "motion_options"),
])
def test_bad_motion_options_are_refused(options, field):
    from posture_generator.core import RequestError
    service = PlanningService([str(CONFIG)], [str(SCENARIOS)])
    with pytest.raises(RequestError) as caught:
        service.prepare(json.dumps({"scenario": "seed_s1_one_platform",
                                    "motion_options": options}))
    assert caught.value.field.startswith(field)


def test_a_childs_motion_asked_later_comes_with_the_posture_solved_for_it():
    """Lazy motions: the planner sends a child's request again, with its motion, when it enters
    the child; the posture service answers with the posture it solved for that request (its
    result cache), not a second solve, and the motion ends there (verified)."""
    _, solver = make_plan({"scenario": "seed_s1_one_platform", "budgets": {"max_postures": 2}})
    root, child = solver.requests[0], solver.requests[1]
    assert "motion" not in child
    service = PostureService([str(CONFIG)], [str(SCENARIOS)])
    _, _, _, text = service.handle(json.dumps(root))
    parent = json.loads(text)
    ok, _, _, text = service.handle(json.dumps(child))
    posture = json.loads(text)
    assert ok and posture["status"] == "solved"
    asked = dict(child, request_id="again/motion",
                 motion={"from": {"entities": parent["entities"],
                                  "contacts": parent["contacts"]}})
    ok, _, _, text = service.handle(json.dumps(asked))
    again = json.loads(text)
    assert service.stats["result_cache_hits"] == 1
    assert again["request_id"] == "again/motion"
    for field in ("entities", "contacts", "objective", "solver"):
        assert again[field] == posture[field]
    assert again["motion"]["status"] in ("found", "not_found")
    if again["motion"]["status"] == "found":
        assert not verify_motion(again["motion"], parent, again,
                                 scenario_of("seed_s1_one_platform"), [CONFIG])
    # another request (other options) is solved, not taken from the cache
    other = dict(child, options=dict(child["options"], max_iterations=77))
    service.handle(json.dumps(other))
    assert service.stats["result_cache_hits"] == 1
    # result_cache_size 0 (the node's parameter): the same request is solved again
    uncached = PostureService([str(CONFIG)], [str(SCENARIOS)], result_cache_size=0)
    for _ in range(2):
        uncached.handle(json.dumps(child))
    assert uncached.stats["result_cache_hits"] == 0 and uncached.stats["solved"] == 2


def test_a_motion_on_request_between_two_postures():
    """The PlanMotion service's core: the motion between two given postures (here a plan's
    hand-over and its last posture), verified; bad requests are refused naming the field."""
    result = planned("seed_s1_one_platform")
    parent, child = result["postures"][1]["result"], result["postures"][2]["result"]
    service = PostureService([str(CONFIG)], [str(SCENARIOS)])
    ok, code, message, text = service.handle_motion(json.dumps(
        {"scenario": "seed_s1_one_platform", "from": parent, "to": child,
         "options": {"approach_distance": 0.04}}))
    assert ok, (code, message)
    motion = json.loads(text)
    assert message.startswith("motion found")
    validate_json(motion, "motion")
    assert motion["options"]["approach_distance"] == 0.04
    assert not verify_motion(motion, parent, child, scenario_of("seed_s1_one_platform"), [CONFIG])
    # the same posture twice: a motion that stays put
    ok, code, message, text = service.handle_motion(json.dumps(
        {"scenario": "seed_s1_one_platform", "from": child, "to": child}))
    assert ok and json.loads(text)["transition"] == "move"
    # two contacts changed at once
    first = result["postures"][0]["result"]
    ok, code, message, _ = service.handle_motion(json.dumps(
        {"scenario": "seed_s1_one_platform", "from": first, "to": child}))
    assert not ok and code == "SCHEMA_VIOLATION" and message.startswith("to/contacts")
    # a held contact at another place
    moved = copy.deepcopy(child)
    moved["contacts"][0]["location"]["x"] += 0.05
    ok, code, message, _ = service.handle_motion(json.dumps(
        {"scenario": "seed_s1_one_platform", "from": parent, "to": moved}))
    assert not ok and "cannot slide" in message
    ok, code, message, _ = service.handle_motion(json.dumps({"scenario": "seed_s1_one_platform",
                                                             "from": parent}))
    assert not ok and code == "SCHEMA_VIOLATION"


def test_a_sampled_segment_whose_end_lies_a_hair_beyond_a_joint_limit_does_not_wait_forever():
    """A posture's joint at its limit may lie beyond it by Ipopt's bound relaxation (1e-8); OMPL
    takes such an end as an invalid goal, and RRT-Connect then waits for a valid one, asleep,
    so that a budget counted in CPU time never ran out (a generator held a motion request for
    minutes). S1's hand-over backwards (a transit from {C1,C2} to {C1}), the joint that moves
    most given an upper limit 1e-9 below the goal's value, the direct path skipped: sampling
    starts from inside the bounds and the motion is answered within its budget."""
    import threading

    from posture_generator.motion import MotionOptions, MotionPlanner, PostureState
    from posture_generator.motion.path import SegmentFailed
    data = json.loads((DATA / "s1_approach_wrist_at_its_limit.json").read_text())
    system = _system(scenario_of("seed_s1_one_platform"))
    start = PostureState.from_result(system, data["child"])
    goal = PostureState.from_result(system, data["parent"])
    model = system.model
    actuated = [model.joints[j].idx_q for e in system.entities.values()
                for _, j in e.actuated_joints]
    idx = max(actuated, key=lambda i: goal.q[i] - start.q[i])
    assert goal.q[idx] - start.q[idx] > 0.05
    upper = model.upperPositionLimit.copy()
    upper[idx] = goal.q[idx] - 1e-9
    model.upperPositionLimit = upper
    planner = MotionPlanner(system)

    def no_direct(*_args):
        raise SegmentFailed("direct path skipped by the test")

    planner._direct = no_direct
    answer = {}
    worker = threading.Thread(target=lambda: answer.update(planner.plan(
        start, goal, MotionOptions(time_limit_s=1.0),
        margin=data["child"]["collision"]["margin"])), daemon=True)
    worker.start()
    worker.join(timeout=60)
    assert not worker.is_alive(), "the sampled motion did not come back"
    assert answer["status"] in ("found", "not_found")
    assert answer["compute_time_s"] < 10
    assert any(stage.startswith("sampling") for stage in answer["profile"]["stages"])
