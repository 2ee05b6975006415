"""Scenario generators of config/scenario_families.py (issue 18): chains of K platforms and
S1 with M candidate pads per arm.

Each generated scenario must be valid against the scenario schema, load into a System, keep the
layout its docstring promises (K = 2 is seed_s2_two_platforms' layout, K = 1 seed_s1's), and
its YAML text must read back as the same scenario.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from posture_generator.core import ModelLibrary, System
from posture_generator.core.reach import ReachBounds
from tests.support.verify_posture import validate_json

CONFIG = Path(__file__).resolve().parents[2] / "config"
sys.path.insert(0, str(CONFIG))
import scenario_families  # noqa: E402


@pytest.fixture(scope="module")
def library():
    return ModelLibrary([CONFIG], [CONFIG / "scenarios"])


@pytest.mark.parametrize("k", [1, 2, 3, 8])
@pytest.mark.parametrize("waiting", ["ready", "upright"])
def test_chain_is_a_valid_scenario_with_4k_minus_1_postures_to_go(k, waiting):
    scenario = scenario_families.chain(k, waiting=waiting)
    validate_json(scenario, "scenario")
    platforms = [n for n, e in scenario["entities"].items() if e["kind"] == "fixed_robot"]
    assert len(platforms) == k
    assert sorted(scenario["contacts"]) == sorted(f"C{n}" for n in range(1, 2 * k + 1))
    assert scenario["initial_posture"] == ["C1"]
    assert scenario["final_posture"] == [f"C{2 * k}"]
    # the goal in front of the last arm of the row
    assert scenario["goal"]["position"][1] == pytest.approx(-3.2 * (k - 1) - 0.8)
    if waiting == "upright":   # only the arm that holds the stick starts loaded
        joints = [e.get("initial_joints", {}) for n, e in scenario["entities"].items()
                  if n in platforms]
        assert set(joints[0]) == {"left_a2", "left_a4", "left_a6"}
        assert all(not j for j in joints[1:])


def test_chain_2_is_the_seed_s2_layout(library):
    """Same entities at the same places, same surfaces, same contacts as the seed scenario."""
    seed = library.load_scenario("seed_s2_two_platforms")
    chain = scenario_families.chain(2)
    assert chain["entities"] == seed["entities"]
    assert chain["contacts"] == {cid: {"surfaces": c["surfaces"]}
                                 for cid, c in seed["contacts"].items()}
    assert chain["surfaces"] == seed["surfaces"]
    for key in ("initial_posture", "final_posture", "goal", "weights", "collision"):
        assert chain[key] == seed[key], key


def test_chain_hand_overs_only_between_neighbours(library):
    """Two arms of the row that are not neighbours (3.2 m apart and more) never hold the stick
    together: the reach bounds refuse every such pair, and allow every neighbour pair."""
    scenario = scenario_families.chain(3)
    reach = ReachBounds(System(scenario, library))
    contacts = System(scenario, library).contacts
    for i in range(1, 7):
        for j in range(i + 1, 7):
            pair = [contacts[f"C{i}"], contacts[f"C{j}"]]
            if (i % 2) == (j % 2):   # both on one half of the stick: the search never pairs them
                continue
            refused = reach.unreachable(pair) is not None
            assert refused == (j - i > 1), (i, j)


@pytest.mark.parametrize("m", [1, 2, 5, 20])
def test_pads_is_a_valid_scenario_with_2m_candidates(m, library):
    scenario = scenario_families.pads(m)
    validate_json(scenario, "scenario")
    assert len(scenario["contacts"]) == 2 * m
    system = System(scenario, library)
    centres, half = scenario_families.pad_centres(m)
    # every pad inside half a of the stick (x in [-0.5, 0]) and at least the arm's pad long
    assert half >= 0.02
    assert all(-0.5 - 1e-9 <= c - half and c + half <= 1e-9 for c in centres)
    # the plan's ends: the left pad nearest the middle of half a, its mirror on half b
    (start,), (end,) = scenario["initial_posture"], scenario["final_posture"]
    assert start.startswith("L") and end.startswith("R") and start[1:] == end[1:]
    middle = centres[int(start[1:]) - 1]
    assert abs(middle + 0.25) == pytest.approx(min(abs(c + 0.25) for c in centres))
    for j in range(1, m + 1):
        a = system.surfaces[f"stick_a{j}"].placement.translation
        b = system.surfaces[f"stick_b{j}"].placement.translation
        assert np.allclose(a * [-1, 1, 1], b)


@pytest.mark.parametrize("family,size", [("chain", 3), ("pads", 4)])
def test_the_yaml_text_reads_back_as_the_generated_scenario(family, size, capsys):
    assert scenario_families.main([family, str(size)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("# GENERATED")
    build = scenario_families.chain if family == "chain" else scenario_families.pads
    assert yaml.safe_load(text) == build(size)


def test_bad_sizes_are_refused():
    for call in (lambda: scenario_families.chain(0), lambda: scenario_families.pads(0),
                 lambda: scenario_families.chain(2, waiting="sitting")):
        with pytest.raises(ValueError):
            call()
