"""Large scenes (issue 18): a chain of three platforms whose last grasp must be where the final
posture needs it, a re-grasp, and greedy heading for the final contact among many pads.

Both nodes in separate processes over DDS (one posture generator, one planner given its
service); the scenarios come from config/scenario_families.py, sent inline (`system`). Every
posture of every plan is re-verified by tests/support/verify_posture.py.
"""
from __future__ import annotations

import math
import sys

import pytest

from tests.support.ros_harness import (REPO, event_collector, generator_and_planner,  # noqa: F401
                                       ros_client, ros_log_dir)
from tests.e2e.test_humanoids import plan, sequence, summary, verified

sys.path.insert(0, str(REPO / "config"))
import scenario_families  # noqa: E402

GENERATOR = "posture_generator_large"
PLANNER = "contact_planner_large"
STRATEGIES = ["greedy", "optimal"]
# the stick's goal at arm's length in front of the last arm: reached only with the last grasp
# near the stick's end, not where a hand-over's own objective puts it
ARMS_LENGTH = 1.35


@pytest.fixture(scope="module")
def nodes(ros_client, ros_log_dir):
    yield from generator_and_planner(ros_client, ros_log_dir, GENERATOR, PLANNER)


@pytest.fixture(scope="module")
def events(ros_client, nodes):
    yield from event_collector(ros_client, PLANNER)


def run(client, events, request, rid):
    return plan(client, events, {"motions": False, **request}, rid,
                service=f"/{PLANNER}/plan_contacts")


def goal_distance(result, system):
    goal = system["goal"]
    final = result["postures"][-1]["result"]["entities"][goal["object"]]["base"]["position"]
    return math.dist(final, goal["position"])


def location(posture, contact):
    return next(c["location"] for c in posture["result"]["contacts"] if c["id"] == contact)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_chain_of_three_reaches_a_goal_at_arms_length(ros_client, events, strategy):
    system = scenario_families.chain(3, goal_x=ARMS_LENGTH)
    result, own = run(ros_client, events, {"system": system, "strategy": strategy},
                      f"chain3-{strategy}")
    assert result["status"] == "goal_reached", summary(result)
    assert sequence(result) == [["C1"], ["C1", "C2"], ["C2"], ["C2", "C3"], ["C3"],
                                ["C3", "C4"], ["C4"], ["C4", "C5"], ["C5"], ["C5", "C6"], ["C6"]]
    verified(result, system, motions=False)
    assert goal_distance(result, system) <= system["goal"]["tolerance"]
    # With compiled derivatives the thesis's search ends with the stick 0.22 m from the goal
    # (the last grasp where the last hand-over put it) and the second search makes C6 at its
    # target; the first solves of an inline system run on the Python derivatives (the compiled
    # model comes after a few requests), and on those the first search's last grasp happens to
    # serve. Either way the plan reaches the goal; when the second search ran, the last
    # hand-over made C6 at the target and the last posture kept it there.
    targets = [e for e in own if e["kind"] == "final_targets"]
    if targets:
        assert targets[0]["reaches_goal"] and set(targets[0]["targets"]) == {"C6"}
        for posture in result["postures"][-2:]:
            made = location(posture, "C6")
            assert abs(made["x"] - targets[0]["targets"]["C6"]["x"]) < 1e-6


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_a_misplaced_grasp_is_released_and_made_again(ros_client, events, strategy):
    """One platform, both arms on the stick, the right one (C2) in the middle of its half: the
    right arm alone cannot hold the stick at arm's length from there, so the plan re-grasps."""
    system = scenario_families.chain(1, goal_x=ARMS_LENGTH)
    request = {"system": system, "strategy": strategy, "initial_posture": ["C1", "C2"],
               "initial_locations": {"C1": {"x": 0.0, "y": 0.0, "theta": -math.pi / 2},
                                     "C2": {"x": 0.0, "y": 0.0, "theta": -math.pi / 2}}}
    result, _ = run(ros_client, events, request, f"regrasp-{strategy}")
    assert result["status"] == "goal_reached", summary(result)
    assert sequence(result) == [["C1", "C2"], ["C1"], ["C1", "C2"], ["C2"]]
    verified(result, system, motions=False)
    assert goal_distance(result, system) <= system["goal"]["tolerance"]
    before, after = location(result["postures"][0], "C2"), location(result["postures"][2], "C2")
    assert math.hypot(after["x"] - before["x"], after["y"] - before["y"]) > 0.05


def test_greedy_takes_the_final_pad_among_twelve(ros_client, events):
    """pads(12): every hand-over costs about the same, the one onto the final pad is taken."""
    system = scenario_families.pads(12)
    result, _ = run(ros_client, events, {"system": system, "strategy": "greedy"}, "pads12")
    assert result["status"] == "goal_reached", summary(result)
    assert len(result["postures"]) == 3 and result["statistics"]["backtracks"] == 0
    assert result["postures"][-1]["contacts"] == system["final_posture"]
    verified(result, system, motions=False)
