"""What a refused posture says (issue 13): the verdict from why each start ended, and a message a
user can act on; the starts themselves (deterministic perturbed guesses)."""
from __future__ import annotations

import numpy as np
import pytest

from posture_generator.core import ModelLibrary, PostureGenerator, System
from posture_generator.core import verdict
from posture_generator.core.verdict import Attempt
from tests.support.ros_harness import REPO

CONFIG = REPO / "config"


def attempts(*reasons):
    return [Attempt(f"start {i}", reason, 10, 0.5) for i, reason in enumerate(reasons)]


@pytest.mark.parametrize("reasons, status", [
    (["feasible"], "solved"),
    (["iteration_budget", "feasible"], "solved"),
    (["local_infeasibility", "local_infeasibility"], "infeasible"),
    (["local_infeasibility", "iteration_budget"], "not_found"),   # one start proves nothing
    (["stall"], "not_found"),
    (["collision_rounds"], "not_found"),
    (["ipopt_gave_up", "local_infeasibility"], "not_found"),
    (["iteration_budget", "time_limit"], "time_limit"),
    (["ipopt_error"], "solver_error"),
    (["ipopt_error", "iteration_budget"], "not_found"),
])
def test_the_verdict_is_infeasible_only_when_every_start_says_so(reasons, status):
    assert verdict.status_of(attempts(*reasons)) == status


@pytest.mark.parametrize("code, stalled, late, reason", [
    (2, False, False, "local_infeasibility"),
    (-1, False, False, "iteration_budget"),
    (5, True, False, "stall"),         # our callback stopped it for the stall rule ...
    (5, False, True, "time_limit"),    # ... or at the deadline
    (-4, False, False, "time_limit"),
    (-2, False, False, "ipopt_gave_up"),
    (3, False, False, "ipopt_gave_up"),
    (-199, False, False, "ipopt_error"),
])
def test_why_a_start_ended(code, stalled, late, reason):
    assert verdict.stop_reason(code, stalled, late) == reason


def test_the_message_names_each_limit_and_its_option():
    options = {"max_iterations": 150, "stall_iterations": 20, "time_limit_s": 2.5}
    tried = [Attempt("request's guess", "stall", 41, 2.9, 5),
             Attempt("scenario's guess", "iteration_budget", 150, 0.1, -1),
             Attempt("perturbed guess 1", "ipopt_gave_up", 7, 0.2, -2),
             Attempt("perturbed guess 2", "time_limit", 12, 0.2, 5)]
    text = verdict.message("time_limit", tried, options, "contact C2: its surfaces 0.2 m apart", 4)
    for part in ("from the request's guess", "options.stall_iterations", "after 41 iterations",
                 "options.max_iterations = 150", "restoration failed",
                 "options.time_limit_s = 2.5 s of CPU time", "contact C2: its surfaces 0.2 m apart",
                 "Raise options.time_limit_s"):
        assert part in text, (part, text)
    assert verdict.message("solved", tried, options, "", 4) == ""


@pytest.fixture(scope="module")
def s1_generator():
    library = ModelLibrary([CONFIG], [CONFIG / "scenarios"])
    return PostureGenerator(System(library.load_scenario("seed_s1_one_platform"), library))


def test_perturbed_starts_are_within_limits_and_the_same_for_the_same_request(s1_generator):
    system = s1_generator.system
    q = system.q_default
    starts = list(s1_generator._strategy._starts(q, restarts=3))
    assert [label for label, _ in starts] == ["request's guess", "perturbed guess 1",
                                              "perturbed guess 2", "perturbed guess 3"]
    again = list(s1_generator._strategy._starts(q, restarts=3))
    model = system.model
    for (_, a), (_, b) in zip(starts, again):
        assert np.array_equal(a, b)
        assert np.all(a >= model.lowerPositionLimit - 1e-12)
        assert np.all(a <= model.upperPositionLimit + 1e-12)
    moved = [np.abs(b - q).max() for _, b in starts[1:]]
    assert all(m > 0.05 for m in moved)           # they do move the joints
    assert len({tuple(b) for _, b in starts}) == 4  # and differently each time


def test_a_guess_other_than_the_scenarios_restarts_from_the_scenarios_first(s1_generator):
    system = s1_generator.system
    q = system.q_default.copy()
    q[system.model.joints[system.model.getJointId("platform/left_a1")].idx_q] += 0.3
    labels = [label for label, _ in s1_generator._strategy._starts(q, restarts=2)]
    assert labels == ["request's guess", "scenario's guess", "perturbed guess 1"]
