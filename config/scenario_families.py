#!/usr/bin/env python3
"""Scenario generators for two families of larger scenes (issue 18), built on the seed scenarios.

    chain(K)   K dual-arm platforms in a line pass the stick from the first platform's left arm
               to the last one's right arm (K = 1 is seed_s1_one_platform's layout, K = 2
               seed_s2_two_platforms'): platform i's base at y = -3.2 (i - 1), its arms at
               y +- 0.8 of it, every arm 1.6 m from its neighbours in the row. Contacts
               C(2i-1) = platform i's left pad on the stick's half a, C(2i) = its right pad on
               half b, so each hand-over uses both halves and only neighbours in the row can hand
               over (arms 3.2 m apart never reach the stick together). Plan:
               {C1} -> {C1,C2} -> {C2} -> {C2,C3} -> ... -> {C(2K)}: 4K - 1 postures.
    pads(M)    seed_s1_one_platform with the stick's top face split into M candidate pads per arm:
               L1..LM on half a (left arm), R1..RM on half b (right arm), 2M candidate contacts.
               The plan starts on the left pad nearest the middle of half a and must end on the
               right pad nearest the middle of half b: {Li} -> {Li,Rf} -> {Rf}.

Each returns the scenario as a dict (the YAML structure of docs/contracts.md, valid against
msgs_schemas/schemas/scenario.schema.json): a planning request takes it inline as `system`, or
write it to a scenario directory:

    python config/scenario_families.py chain 3 > config/scenarios/chain_3_platforms.yaml
    python config/scenario_families.py pads 8 --name pads_8

The YAML text reads back as the same scenario (tests/unit/test_scenario_families.py); no
generated file is shipped in config/scenarios, so that the suite's per-scenario tests and
setup.sh's compiled models stay those of the hand-written scenarios. Plain Python (standard
library only).
"""
import argparse
import json
import re
import sys

PLATFORM_SPACING = 3.2   # m between two platforms' bases along -y (S2's)
ARM_OFFSET = 0.8         # m from a platform's base to each arm's base along y
READY = {"a2": 0.3, "a4": -1.7, "a6": 1.14}   # the seed scenarios' starting pose of every arm
STICK_LENGTH, STICK_WIDTH, STICK_TOP = 1.0, 0.05, 0.025
GOAL_X, GOAL_Z, GOAL_TOLERANCE = 0.5, 0.45, 0.15
IDENTITY = [0.0, 0.0, 0.0, 1.0]
PAD = {"placement": {"position": [0.0, 0.0, 0.02], "quaternion": IDENTITY},
       "half_extents": [0.02, 0.02], "mu": 0.8, "adhesion": 300.0}


def _platform(y: float, sides=("left", "right")) -> dict:
    """A platform whose arms in `sides` start in the seed scenarios' ready pose (over the
    stick's height), the others upright (all joints 0, where gravity loads no joint)."""
    joints = {f"{side}_{joint}": value for side in sides for joint, value in READY.items()}
    return {"kind": "fixed_robot", "model": "robots/iiwa_platform.urdf",
            "base": {"position": [0.0, round(y, 9), 0.0], "quaternion": IDENTITY},
            "initial_joints": joints}


def _common(name: str, description: str, platforms: dict) -> dict:
    entities = dict(platforms)
    entities["stick"] = {"kind": "object", "model": "objects/stick.urdf",
                         "base": {"position": [0.5, 0.55, 0.42],
                                  "quaternion": [0.0, 0.0, -0.7071068, 0.7071068]}}
    entities["floor"] = {"kind": "environment", "model": "environment/floor.urdf",
                         "base": {"position": [0.0, 0.0, 0.0], "quaternion": IDENTITY}}
    return {"name": name, "description": description, "entities": entities, "surfaces": {},
            "contacts": {}, "collision": {"margin": 0.01},
            "weights": {"object_distance": 100.0, "torque": 1.0e-5}}


def _stick_surface(x: float, half_length: float) -> dict:
    return {"entity": "stick", "link": "stick",
            "placement": {"position": [round(x, 9), 0.0, STICK_TOP], "quaternion": IDENTITY},
            "half_extents": [round(half_length, 9), STICK_WIDTH / 2], "mu": 0.8}


def chain(k: int, name: str | None = None, waiting: str = "ready",
          goal_x: float = GOAL_X) -> dict:
    """waiting: the pose of every arm but the first one's, which holds the stick: "ready" (the
    seed scenarios') or "upright" (joints 0: no joint loaded by gravity, so an idle arm has no
    reason to move: the plan then has the same contact sequence whether idle platforms are
    variables or not, though not the same costs: tests/unit/test_idle_entities_plan.py).
    goal_x: how far in front of the last arm the goal is (m; 1.35: at arm's length, which the
    last grasp must be at the stick's end to reach)."""
    if k < 1:
        raise ValueError("a chain has at least one platform")
    if waiting not in ("ready", "upright"):
        raise ValueError("waiting is ready or upright")
    platforms = {}
    for i in range(1, k + 1):
        sides = ("left", "right") if waiting == "ready" else ("left",) if i == 1 else ()
        platforms[f"platform{i}"] = _platform(-PLATFORM_SPACING * (i - 1), sides)
    last_arm = -PLATFORM_SPACING * (k - 1) - ARM_OFFSET
    scenario = _common(name or f"chain_{k}_platforms", (
        f"{k} dual-arm platforms in a line along -y, {PLATFORM_SPACING} m apart (generated by "
        f"config/scenario_families.py, chain({k})): the stick goes from platform 1's left arm "
        f"(C1) to platform {k}'s right arm (C{2 * k}) through every arm of the row, each "
        "hand-over between neighbours 1.6 m apart: {C1} -> {C1,C2} -> {C2} -> {C2,C3} -> ... "
        f"-> {{C{2 * k}}} ({4 * k - 1} postures). The goal puts the stick's centre in front of "
        f"the last arm (y = {last_arm:g}), where only that arm alone can bring it."), platforms)
    quarter = STICK_LENGTH / 4
    scenario["surfaces"]["stick_top_a"] = _stick_surface(-quarter, quarter)
    scenario["surfaces"]["stick_top_b"] = _stick_surface(quarter, quarter)
    for i in range(1, k + 1):
        for side, half, number in (("left", "a", 2 * i - 1), ("right", "b", 2 * i)):
            pad = f"platform{i}_{side}_pad"
            scenario["surfaces"][pad] = {"entity": f"platform{i}", "link": f"{side}_pad", **PAD}
            scenario["contacts"][f"C{number}"] = {"surfaces": [pad, f"stick_top_{half}"]}
    scenario["initial_posture"] = ["C1"]
    scenario["final_posture"] = [f"C{2 * k}"]
    scenario["goal"] = {"object": "stick", "position": [goal_x, round(last_arm, 9), GOAL_Z],
                        "tolerance": GOAL_TOLERANCE}
    return scenario


def pad_centres(m: int) -> tuple[list[float], float]:
    """Centres (x on the stick, half a: x < 0) and half length of M pads covering half a:
    each at least 0.03 m long on either side of its centre (the arm's pad is 0.04 m square),
    overlapping when M is large."""
    half_length = max(STICK_LENGTH / 4 / m, 0.03)
    low, high = -STICK_LENGTH / 2 + half_length, -half_length
    if m == 1:
        return [(low + high) / 2], half_length
    return [low + (high - low) * j / (m - 1) for j in range(m)], half_length


def pads(m: int, name: str | None = None) -> dict:
    if m < 1:
        raise ValueError("at least one pad per arm")
    scenario = _common(name or f"pads_{m}", (
        f"seed_s1_one_platform with the stick's top face split into {m} candidate pads per arm "
        f"(generated by config/scenario_families.py, pads({m})): the left arm may hold the "
        f"stick on L1..L{m} (half a), the right arm on R1..R{m} (half b). The plan starts on "
        "the left pad nearest the middle of half a and must end on the right pad nearest the "
        "middle of half b, with the stick in front of the right arm: {Li} -> {Li,Rf} -> {Rf}."),
        {"platform": _platform(0.0)})
    for side in ("left", "right"):
        scenario["surfaces"][f"{side}_pad"] = {"entity": "platform", "link": f"{side}_pad", **PAD}
    centres, half_length = pad_centres(m)
    for j, x in enumerate(centres, start=1):
        scenario["surfaces"][f"stick_a{j}"] = _stick_surface(x, half_length)
        scenario["surfaces"][f"stick_b{j}"] = _stick_surface(-x, half_length)
        scenario["contacts"][f"L{j}"] = {"surfaces": ["left_pad", f"stick_a{j}"]}
        # R1 is the mirror of L1 (nearest the stick's right end): the right pads count inwards
        scenario["contacts"][f"R{j}"] = {"surfaces": ["right_pad", f"stick_b{j}"]}
    middle = min(range(m), key=lambda j: abs(centres[j] + STICK_LENGTH / 4)) + 1
    scenario["initial_posture"] = [f"L{middle}"]
    scenario["final_posture"] = [f"R{middle}"]
    scenario["goal"] = {"object": "stick", "position": [GOAL_X, -ARM_OFFSET, GOAL_Z],
                        "tolerance": GOAL_TOLERANCE}
    return scenario


def to_yaml(scenario: dict) -> str:
    """YAML text of a scenario (JSON is YAML; one key per line, as a reader would write it)."""
    lines = [f"# GENERATED by config/scenario_families.py: do not edit by hand.",
             f"name: {scenario['name']}", "description: >-"]
    words, line = scenario["description"].split(), "  "
    for word in words:
        if len(line) + len(word) > 98:
            lines.append(line.rstrip())
            line = "  "
        line += word + " "
    lines.append(line.rstrip())
    for key, value in scenario.items():
        if key in ("name", "description"):
            continue
        if isinstance(value, dict) and key in ("entities", "surfaces", "contacts"):
            lines.append(f"{key}:")
            lines += [f"  {item}: {_flow(spec)}" for item, spec in value.items()]
        else:
            lines.append(f"{key}: {_flow(value)}")
    return "\n".join(lines) + "\n"


def _flow(value) -> str:
    """JSON text that YAML reads back as the same value: YAML 1.1 (PyYAML) reads 1e-05 as a
    string, 1.0e-05 as a number."""
    return re.sub(r"(?<![\w.])(-?\d+)e", r"\1.0e", json.dumps(value))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("family", choices=("chain", "pads"))
    parser.add_argument("size", type=int, help="K platforms (chain) or M pads per arm (pads)")
    parser.add_argument("--name", help="the scenario's name (default chain_<K>_platforms, pads_<M>)")
    args = parser.parse_args(argv)
    build = chain if args.family == "chain" else pads
    sys.stdout.write(to_yaml(build(args.size, args.name)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
