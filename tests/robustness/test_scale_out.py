"""Scale-out (issue 4, item 4): the planner finds posture generators by type, spreads a batch
over them, and uses a generator that joins in the middle of a plan (it looks the services up
again while each batch runs). Leaving generators are covered by test_faults.py.
"""
from __future__ import annotations

import signal

from tests.robustness.helpers import PlanCall
from tests.support.ros_harness import SOLVE_POSTURE_TYPE, qos

S2 = "seed_s2_two_platforms"


def test_a_generator_joining_during_a_plan_is_used(ros_client, nodes, ros_log_dir):
    """The plan is kept running, whatever the machine's speed, by freezing the only generator
    (SIGSTOP) once it has solved the first posture; a second generator starts, is discovered
    during the plan, and solves part of it; the first is then resumed and finishes its solve."""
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
    first = gens[0]
    first.signal_group(signal.SIGSTOP)
    joined = posture_generator_process(ros_log_dir, name="posture_generator_join2")
    try:
        started([joined], ros_client, [(SolvePosture, "/posture_generator_join2/solve_posture")])
        assert "/posture_generator_join2/solve_posture" in \
            ros_client.services_of_type(SOLVE_POSTURE_TYPE)
        late.wait_matched(1)
        late.wait_for(lambda ms: any(str(m.get("request_id", "")).startswith(rid + "/")
                                     for m in ms), timeout=120)
        first.signal_group(signal.SIGCONT)
        response, plan_dict = call.wait()
        assert response.success and plan_dict["status"] == "goal_reached", response.message
        solved_late = [m for m in late.snapshot()
                       if str(m.get("request_id", "")).startswith(rid + "/")]
        solved = plan_dict["statistics"]["postures_solved"]
        assert 0 < len(solved_late) < solved  # the first generator solved the others
    finally:
        first.signal_group(signal.SIGCONT)
        joined.stop()
        ros_client.unsubscribe(late)
        ros_client.unsubscribe(events)
