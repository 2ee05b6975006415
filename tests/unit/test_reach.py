"""Reach bounds (posture_generator.core.reach): bounds that hold, verdicts that follow from them.

The bounds are checked against Pinocchio's forward kinematics at random configurations: every
corner of every surface against the origin of every joint of its chain and against its fixed
point. The verdicts: the hand-overs the seed layouts put out of reach are refused without Ipopt,
every posture of the expected plans is left to the solver, and moving the platforms together
lifts the verdict.
"""
from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from posture_generator.core import ModelLibrary, PostureGenerator, System
from posture_generator.core.reach import ReachBounds
from posture_generator.core.schemas import validate

CONFIG = Path(__file__).resolve().parents[2] / "config"
ALL_SCENARIOS = ("seed_s1_one_platform", "seed_s2_two_platforms", "seed_s3_swapped",
                 "biped_standing", "panda_ur5_box_handover")
EXPECTED_PLANS = {
    "seed_s1_one_platform": [["C1"], ["C1", "C2"], ["C2"]],
    "seed_s2_two_platforms": [["C1"], ["C1", "C2"], ["C2"], ["C2", "C3"], ["C3"], ["C3", "C4"],
                              ["C4"]],
    "seed_s3_swapped": [["C1"], ["C1", "C4"], ["C4"]],
    "panda_ur5_box_handover": [["C1"], ["C1", "C2"], ["C2"]],
}


@pytest.fixture(scope="module")
def library():
    return ModelLibrary([CONFIG], [CONFIG / "scenarios"])


def system_of(library, scenario):
    return System(scenario if isinstance(scenario, dict) else library.load_scenario(scenario),
                  library)


def random_configuration(model, rng):
    lower = np.maximum(model.lowerPositionLimit, -3.0)   # free flyers: anywhere within 3 m
    upper = np.minimum(model.upperPositionLimit, 3.0)
    return pin.randomConfiguration(model, lower, upper)


LIFT_URDF = """<robot name="lift">
  <link name="base"><collision><geometry><box size="0.2 0.2 0.2"/></geometry></collision></link>
  <link name="carriage"><inertial><mass value="2"/><inertia ixx="0.01" iyy="0.01" izz="0.01"
    ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <link name="arm"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"
    ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.3 0 0"/><geometry><box size="0.6 0.05 0.05"/></geometry></collision>
  </link>
  <joint name="lift" type="prismatic"><parent link="base"/><child link="carriage"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-0.2" upper="0.8" effort="500"
    velocity="1"/></joint>
  <joint name="swing" type="revolute"><parent link="carriage"/><child link="arm"/>
    <origin xyz="0 0 0.05"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="100"
    velocity="1"/></joint>
</robot>"""


def lift_scenario():
    """seed_s1 with a prismatic lift beside the platform, carrying a pad at the end of its arm."""
    with open(CONFIG / "scenarios" / "seed_s1_one_platform.yaml", encoding="utf-8") as stream:
        spec = yaml.safe_load(stream)
    spec["name"] = "s1_with_lift"
    spec["entities"]["lift"] = {"kind": "fixed_robot", "model": {"urdf": LIFT_URDF},
                                "base": {"position": [1.5, 0.0, 0.0],
                                         "quaternion": [0.0, 0.0, 0.0, 1.0]}}
    spec["surfaces"]["lift_pad"] = {
        "entity": "lift", "link": "arm", "half_extents": [0.02, 0.02], "mu": 0.8,
        "placement": {"position": [0.6, 0.0, 0.025], "quaternion": [0.0, 0.0, 0.0, 1.0]}}
    return spec


@pytest.mark.parametrize("scenario", ALL_SCENARIOS + ("lift",))
def test_bounds_hold_at_random_configurations(library, scenario):
    system = system_of(library, lift_scenario() if scenario == "lift" else scenario)
    reach = ReachBounds(system)
    model, data = system.model, system.model.createData()
    rng = np.random.default_rng(11)
    np.random.seed(11)   # pin.randomConfiguration draws from numpy's global generator
    tightest = 0.0
    for _ in range(40):
        pin.forwardKinematics(model, data, random_configuration(model, rng))
        pin.updateFramePlacements(model, data)
        for name, surface in system.surfaces.items():
            chain, anchor = reach.bounds(name)
            hx, hy = surface.half_extents
            placement = data.oMf[surface.frame_id]
            corners = [placement.act(np.array([sx * hx, sy * hy, 0.0]))
                       for sx in (-1, 1) for sy in (-1, 1)]
            assert chain or anchor, f"{name}: no bound at all"
            for corner in corners:
                for joint, bound in chain.items():
                    distance = np.linalg.norm(corner - data.oMi[joint].translation)
                    assert distance <= bound + 1e-9, (
                        f"{scenario}/{name}: {distance:.4f} m from joint {model.names[joint]}, "
                        f"bound {bound:.4f} m")
                    tightest = max(tightest, distance / bound)
                if anchor is not None:
                    _key, label, point, bound = anchor
                    distance = np.linalg.norm(corner - point)
                    assert distance <= bound + 1e-9, f"{scenario}/{name}: {distance} from {label}"
    assert tightest > 0.5, "the bounds are so loose that they would never decide anything"


@pytest.mark.parametrize("scenario, contacts, anchors", [
    ("seed_s2_two_platforms", ["C1", "C4"], ("platform1/left_a1", "platform2/right_a1")),
    ("seed_s3_swapped", ["C2", "C3"], ("platform1/right_a1", "platform2/left_a1")),
])
def test_out_of_reach_hand_overs_are_refused(library, scenario, contacts, anchors):
    system = system_of(library, scenario)
    reason = ReachBounds(system).unreachable([system.contacts[c] for c in contacts])
    assert reason is not None and all(name in reason for name in anchors), reason
    assert "4.800 m apart" in reason   # the scenario files put those arms 4.8 m apart


@pytest.mark.parametrize("scenario", sorted(EXPECTED_PLANS))
def test_every_posture_of_the_expected_plans_is_left_to_the_solver(library, scenario):
    system = system_of(library, scenario)
    reach = ReachBounds(system)
    for contacts in EXPECTED_PLANS[scenario]:
        assert reach.unreachable([system.contacts[c] for c in contacts]) is None, contacts


def test_platforms_moved_together_lift_the_verdict(library):
    with open(CONFIG / "scenarios" / "seed_s2_two_platforms.yaml", encoding="utf-8") as stream:
        spec = yaml.safe_load(stream)
    near = copy.deepcopy(spec)
    near["entities"]["platform2"]["base"]["position"] = [0.0, -1.6, 0.0]  # arms 3.2 m apart
    contacts = ["C1", "C4"]
    far_system, near_system = system_of(library, spec), system_of(library, near)
    assert ReachBounds(far_system).unreachable([far_system.contacts[c] for c in contacts])
    assert ReachBounds(near_system).unreachable([near_system.contacts[c] for c in contacts]) is None


def test_generator_reports_an_unreachable_set_without_ipopt(library):
    generator = PostureGenerator(system_of(library, "seed_s2_two_platforms"))
    result = generator.solve({"contacts": ["C1", "C4"]})
    validate(result, "posture_result")
    assert result["status"] == "unreachable"
    assert result["solver"]["iterations"] == 0
    assert "platform1/left_a1" in result["solver"]["unreachable"]
    assert result["contact_ids"] == ["C1", "C4"]


def test_planner_event_says_why_a_child_is_out_of_reach(library):
    """The s2 search's child {C1, C4}: its child_solved event carries the generator's reason."""
    from contact_planner.core.search import plan
    from contact_planner.planning_service import PlanningService
    from tests.support.verify_posture import validate_json

    generator = PostureGenerator(system_of(library, "seed_s2_two_platforms"))

    class Library:
        def solve_many(self, requests):
            return [generator.solve(request) for request in requests]

    service = PlanningService([CONFIG], [CONFIG / "scenarios"])
    problem = service.prepare('{"scenario": "seed_s2_two_platforms", "strategy": "greedy", '
                              '"budgets": {"max_nodes": 1}}')
    events = []
    plan(problem, Library(), events.append)
    for event in events:
        validate_json(event, "planner_event")
    far = [e for e in events if e["kind"] == "child_solved" and e["contacts"] == ["C1", "C4"]]
    assert len(far) == 1 and far[0]["status"] == "unreachable"
    assert "platform2/right_a1" in far[0]["reason"]
    assert all("reason" not in e for e in events
               if e["kind"] == "child_solved" and e["contacts"] != ["C1", "C4"])
