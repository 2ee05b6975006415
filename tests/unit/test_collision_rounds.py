"""The objective phase's way out of a collision it ran into: back to its newest improving
iterate at which no pair it did not constrain collides (generator._newest_collision_free)."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from posture_generator.core import ModelLibrary, PostureGenerator, System
from posture_generator.core.constraints import PairDistances
from posture_generator.core.nlp import PostureNLP

CONFIG = Path(__file__).resolve().parents[2] / "config"
MARGIN = 0.02


@pytest.fixture(scope="module")
def s1():
    library = ModelLibrary([CONFIG], [CONFIG / "scenarios"])
    system = System(library.load_scenario("seed_s1_one_platform"), library)
    contacts = [system.contacts["C1"]]
    # No pair constrained: every candidate pair counts for the walk back.
    nlp = PostureNLP(system, contacts, system.q_default, {}, None, {}, [], MARGIN)
    problem = SimpleNamespace(candidates=system.collision_pairs(contacts), margin=MARGIN)
    return SimpleNamespace(system=system, generator=PostureGenerator(system), nlp=nlp,
                           problem=problem)


def _colliding(s1, x):
    """The candidate pairs closer than the margin at x, from distances taken afresh."""
    system, nlp = s1.system, s1.nlp
    nlp.max_violation(x)
    distances = PairDistances(system).distances(nlp.kin, s1.problem.candidates)
    return [p for p, d in zip(s1.problem.candidates, distances) if d < MARGIN]


def _colliding_points(s1, count):
    """Points whose arm configuration, drawn within the joint limits, collides."""
    model, rng = s1.system.model, np.random.default_rng(7)
    points = []
    while len(points) < count:
        x = np.zeros(s1.nlp.n)
        for joint in model.joints[1:]:
            if joint.nq == 1:   # the arms' joints; the stick's free flyer stays where it is
                lo, hi = model.lowerPositionLimit[joint.idx_q], model.upperPositionLimit[joint.idx_q]
                x[joint.idx_v] = rng.uniform(lo, hi) - s1.system.q_default[joint.idx_q]
        if _colliding(s1, x):
            points.append(x)
    return points


def test_walk_back_takes_the_newest_collision_free_iterate(s1):
    start = np.zeros(s1.nlp.n)
    assert not _colliding(s1, start), "the scenario's own initial posture must be collision-free"
    older = start.copy()
    older[s1.system.actuated_dofs] = 0.01   # every arm joint turned a little: also a valid posture
    assert not _colliding(s1, older)
    early_hit, late_hit, final = _colliding_points(s1, 3)
    s1.nlp.improvements = [older, early_hit, start, late_hit, final]
    chosen = s1.generator._newest_collision_free(s1.nlp, final, s1.problem, [])
    assert chosen is start
    assert not _colliding(s1, chosen)


def test_walk_back_leaves_the_nlp_evaluated_at_its_answer(s1):
    start = np.zeros(s1.nlp.n)
    hit, final = _colliding_points(s1, 2)
    s1.nlp.improvements = [start, hit, final]
    chosen = s1.generator._newest_collision_free(s1.nlp, final, s1.problem, [])
    expected_q = pin.integrate(s1.system.model, s1.system.q_default, chosen[:s1.system.model.nv])
    assert np.allclose(s1.nlp.kin.q, expected_q)


def test_walk_back_keeps_the_solution_when_every_iterate_collides(s1):
    early, late, final = _colliding_points(s1, 3)
    s1.nlp.improvements = [early, late, final]
    chosen = s1.generator._newest_collision_free(s1.nlp, final, s1.problem, [])
    assert chosen is final
    expected_q = pin.integrate(s1.system.model, s1.system.q_default, final[:s1.system.model.nv])
    assert np.allclose(s1.nlp.kin.q, expected_q)
