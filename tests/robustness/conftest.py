"""Robustness tests (issue 4): bad input, path escapes, limits, faults, cancellation, concurrency,
restart, fuzzing. Nodes run in their own processes (tests/support/ros_harness.py); each module
starts the nodes it needs, with the small timeouts it needs. Helpers: helpers.py.
"""
from __future__ import annotations

import signal

import pytest

from tests.support.ros_harness import (contact_planner_process, posture_generator_process,
                                       ros_client, ros_log_dir, started)  # noqa: F401


def pytest_configure(config):
    config.addinivalue_line("markers", "fuzz: hypothesis fuzzing of a running node")


@pytest.fixture
def nodes(ros_client, ros_log_dir, request):
    """Start nodes for one test: call nodes(generators=[names], planner=name, gen_overrides,
    planner_overrides); everything started is stopped after the test (SIGCONT first, in case a
    test froze a process)."""
    from contact_planning_interfaces.srv import PlanContacts, SolvePosture
    processes = []

    def start(generators=("posture_generator",), planner="contact_planner",
              gen_overrides=None, planner_overrides=None):
        gens = [posture_generator_process(ros_log_dir, name=g, overrides=gen_overrides)
                for g in generators]
        plan_proc = (contact_planner_process(ros_log_dir, name=planner,
                                             overrides=planner_overrides)
                     if planner else None)
        procs = gens + ([plan_proc] if plan_proc else [])
        services = [(SolvePosture, f"/{g}/solve_posture") for g in generators]
        if planner:
            services.append((PlanContacts, f"/{planner}/plan_contacts"))
        processes.extend(procs)
        started(procs, ros_client, services)
        return gens, plan_proc

    yield start
    for process in processes:
        if process.alive():
            process.signal_group(signal.SIGCONT)
    for process in processes:
        process.stop(grace_int=5.0, grace_term=3.0, grace_kill=3.0)
