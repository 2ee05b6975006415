"""Scale-out (issue 4, item 4): the planner finds posture generators by type, spreads a batch
over them, and uses a generator that joins in the middle of a plan (it looks the services up
again while each batch runs). Leaving generators are covered by test_faults.py.
"""
from __future__ import annotations

import signal
import time

from tests.robustness.helpers import PlanCall
from tests.support.ros_harness import SOLVE_POSTURE_TYPE, qos

S2 = "seed_s2_two_platforms"


def _wait_until_it_takes_work(ros_client, generator, rid, timeout=120.0):
    """Until the generator's health says it solves (or has solved) a request of plan `rid`."""
    from contact_planning_interfaces.srv import GeneratorHealth
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = ros_client.call(GeneratorHealth, f"/{generator}/solve_posture/health",
                                 GeneratorHealth.Request(), timeout=10.0)
        if status.answered or status.solving.startswith(rid + "/"):
            return
        time.sleep(0.05)
    raise TimeoutError(f"{generator} was given no request of plan {rid}")


def test_a_generator_joining_during_a_plan_is_used(ros_client, nodes, ros_log_dir):
    from contact_planning_interfaces.srv import SolvePosture
    from tests.support.ros_harness import posture_generator_process, started
    name = "contact_planner_join"
    gens, planner = nodes(generators=("posture_generator_join1",), planner=name,
                          planner_overrides={"max_solve_time_s": 20.0,
                                             "posture_call_timeout_s": 120.0})
    events = ros_client.subscribe(f"/{name}/events", qos(depth=1000))
    events.wait_matched(1)
    late = ros_client.subscribe("/posture_generator_join2/solutions", qos(depth=1000))
    rid = "join"
    # The first generator is stopped (SIGSTOP) once the plan has begun, so that the plan is
    # still running when the second one has started and been discovered, however fast the
    # machine: its call then goes to the newcomer (the stopped one leaves its health requests
    # unanswered), and it takes part again once it runs.
    call = PlanCall(ros_client, f"/{name}/plan_contacts",
                    {"scenario": S2, "strategy": "optimal", "request_id": rid})
    events.wait_for(lambda ms: any(m.get("request_id") == rid and m.get("kind") == "child_solved"
                                   for m in ms), timeout=120)
    gens[0].signal_group(signal.SIGSTOP)
    joined = posture_generator_process(ros_log_dir, name="posture_generator_join2")
    try:
        try:
            started([joined], ros_client,
                    [(SolvePosture, "/posture_generator_join2/solve_posture")])
            _wait_until_it_takes_work(ros_client, "posture_generator_join2", rid)
        finally:
            gens[0].signal_group(signal.SIGCONT)
        assert "/posture_generator_join2/solve_posture" in \
            ros_client.services_of_type(SOLVE_POSTURE_TYPE)
        late.wait_matched(1)
        response, plan_dict = call.wait()
        assert response.success and plan_dict["status"] == "goal_reached", response.message
        solved_late = [m for m in late.snapshot()
                       if str(m.get("request_id", "")).startswith(rid + "/")]
        assert solved_late, "the generator that joined solved none of the plan's postures"
        solved = plan_dict["statistics"]["postures_solved"]
        assert len(solved_late) < solved  # the first generator solved the others
    finally:
        joined.stop()
        ros_client.unsubscribe(late)
        ros_client.unsubscribe(events)
