"""The suite's ROS domain: safe IDs only, never one that another ROS 2 process uses (issue 15).

An "intruder" here is what the issue met: another session's nodes, with the same names and
services as ours, on the domain this suite would pick first (the candidate order is made
reproducible with CONTACT_PLANNING_TEST_DOMAIN_SEED). The chooser must skip that domain, a
session told to use it must refuse to start, and a real end-to-end test must pass beside it
while the intruder receives nothing. scripts/check_isolation.sh does the same with the whole
suite from a fresh clone.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest

from contact_planning_interfaces.srv import PlanContacts, SolvePosture
from tests.support import ros_domain
from tests.support.ros_harness import (REPO, RosClient, contact_planner_process, node_env,
                                       posture_generator_process, test_domain_id)


def test_safe_ids_with_linux_default_ephemeral_ports():
    # Fast DDS ports 7400 + 250 id ... + 11 + 2 * 49 (50 participants) outside 32768-60999
    assert ros_domain.safe_domain_ids((32768, 60999)) == [*range(0, 102), *range(215, 233)]


def test_safe_ids_follow_the_machines_range():
    # IANA's range (49152-65535): only IDs whose ports end below 49152 are left
    assert ros_domain.safe_domain_ids((49152, 65535)) == list(range(0, 167))
    # ports 7400 + 250 * 101 + 109 = 32759 fit below 32760, not below 32700
    assert 101 in ros_domain.safe_domain_ids((32760, 60999))
    assert 101 not in ros_domain.safe_domain_ids((32700, 60999))


def test_session_domain_is_safe_private_and_not_the_default():
    domain = test_domain_id()
    assert os.environ["ROS_DOMAIN_ID"] == str(domain)
    assert ros_domain.LOCK_DIR.joinpath(f"{domain}.lock").is_file()
    forced = os.environ.get("CONTACT_PLANNING_TEST_DOMAIN_ID", "").strip()
    if forced:
        assert domain == int(forced)  # imposed: used as given (once checked empty)
    else:
        assert domain in ros_domain.safe_domain_ids() and domain != 0


def _seed_whose_first_pick_is_free() -> tuple:
    """A seed whose first candidate is none of this session's domains (so that what a chooser
    in another process skips it for is the intruder, not our lock)."""
    inherited = ros_domain._inherited_domain()
    for n in range(1000):
        seed = f"intruder-{os.getpid()}-{n}"
        first = ros_domain.candidates(seed, exclude=inherited)[0]
        if first not in ros_domain._held_locks:
            return seed, first
    raise AssertionError("no seed found")


def _run(args, seed, extra=None, timeout=600):
    env = node_env()
    env.pop("CONTACT_PLANNING_TEST_DOMAIN_ID", None)
    env["ROS_DOMAIN_ID"] = os.environ["ROS_DOMAIN_ID"]  # what candidates() excluded above
    env.update({"CONTACT_PLANNING_TEST_DOMAIN_SEED": seed, **(extra or {})})
    return subprocess.run([sys.executable, *args], env=env, cwd=str(REPO), capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def intruder(tmp_path_factory):
    """A generator and a planner, named as the suite's, on the domain the suite picks first."""
    seed, first = _seed_whose_first_pick_is_free()
    log_dir = tmp_path_factory.mktemp("intruder")
    processes = [posture_generator_process(log_dir), contact_planner_process(log_dir)]
    for process in processes:
        process.env["ROS_DOMAIN_ID"] = str(first)
        process.start()
    client = RosClient(domain_id=first)
    try:
        client.wait_for_service(SolvePosture, "/posture_generator/solve_posture", timeout=120,
                                processes=processes)
        client.wait_for_service(PlanContacts, "/contact_planner/plan_contacts", timeout=120,
                                processes=processes)
    finally:
        client.close()
    yield {"seed": seed, "domain": first, "processes": processes}
    for process in processes:
        process.stop()


def test_busy_domain_is_seen(intruder):
    seen = ros_domain.domain_activity(intruder["domain"])
    assert any("/posture_generator" in item or "/contact_planner" in item for item in seen), seen


def test_chooser_skips_the_busy_domain(intruder):
    out = _run(["-m", "tests.support.ros_domain", "--first"], intruder["seed"])
    assert out.stdout.split() == [str(intruder["domain"])], out.stdout + out.stderr
    out = _run(["-m", "tests.support.ros_domain", "--choose"], intruder["seed"])
    assert out.returncode == 0, out.stderr
    chosen = int(out.stdout.split()[-1])
    assert chosen != intruder["domain"] and chosen in ros_domain.safe_domain_ids()
    assert f"ROS domain {intruder['domain']} is in use" in out.stderr, out.stderr


def test_session_refuses_a_busy_forced_domain(intruder):
    out = _run(["-m", "pytest", "-p", "no:cacheprovider", "-q", "tests/unit/test_reach.py"],
               intruder["seed"], {"CONTACT_PLANNING_TEST_DOMAIN_ID": str(intruder["domain"])})
    assert out.returncode == 3, out.stdout[-2000:] + out.stderr[-2000:]
    assert f"ROS domain {intruder['domain']} is in use" in out.stdout + out.stderr


def test_end_to_end_test_passes_beside_the_intruder(intruder):
    test = "tests/e2e/test_planning.py::test_plan_has_expected_sequence[s1-greedy]"
    out = _run(["-m", "pytest", "-p", "no:cacheprovider", test], intruder["seed"], timeout=900)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    chosen = re.search(r"^ROS_DOMAIN_ID (\d+) \(private", out.stdout, re.M)
    assert chosen and int(chosen.group(1)) != intruder["domain"], out.stdout[:2000]
    # the intruder's planner was asked for nothing: it logs every plan it gets
    generator, planner = intruder["processes"]
    assert generator.alive() and planner.alive()
    assert not re.search(r"\]: plan \S+:", planner.log_text()), planner.log_tail()


def test_solve_on_the_intruder_domain_reaches_only_the_intruder(intruder):
    """Control: the intruder does serve on its domain (what the suite would have met)."""
    client = RosClient(domain_id=intruder["domain"])
    try:
        client.wait_for_service(SolvePosture, "/posture_generator/solve_posture", timeout=60)
        response = client.call(SolvePosture, "/posture_generator/solve_posture",
                               SolvePosture.Request(problem_json=json.dumps(
                                   {"scenario": "seed_s1_one_platform", "contacts": ["C1"]})),
                               timeout=600)
    finally:
        client.close()
    assert response.success and json.loads(response.result_json)["status"] == "solved"
