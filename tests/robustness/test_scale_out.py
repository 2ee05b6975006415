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
        solved_late = [m for m in late.snapshot()   # postures, not lazy motions' requests
                       if str(m.get("request_id", "")).startswith(rid + "/")
                       and not str(m["request_id"]).endswith("/motion")]
        solved = plan_dict["statistics"]["postures_solved"]
        assert 0 < len(solved_late) < solved  # the first generator solved the others
    finally:
        first.signal_group(signal.SIGCONT)
        joined.stop()
        ros_client.unsubscribe(late)
        ros_client.unsubscribe(events)


def test_a_childs_motion_is_asked_of_the_generator_that_solved_the_child(ros_client, nodes):
    """Lazy motions over two generators: the planner asks for an entered child's motion with the
    child's request again (request_id + "/motion"), and sends it to the generator that solved
    the child (whose result cache has the posture), not to the less loaded one, in the batch
    of that child's own children (the other generator solves them meanwhile); the plan's
    every transition has its motion."""
    names = ("posture_generator_lazy1", "posture_generator_lazy2")
    name = "contact_planner_lazy"
    nodes(generators=names, planner=name)
    topics = {g: ros_client.subscribe(f"/{g}/solutions", qos(depth=1000)) for g in names}
    for topic in topics.values():
        topic.wait_matched(1)
    rid = "lazy-affinity"
    try:
        response, plan_dict = PlanCall(ros_client, f"/{name}/plan_contacts",
                                       {"scenario": S2, "strategy": "greedy",
                                        "request_id": rid}).wait()
        assert response.success and plan_dict["status"] == "goal_reached", response.message
        expected = len(plan_dict["postures"]) - 1   # the plan's transitions: all entered

        def publishers():   # request_id -> the generators that published its result
            out = {}
            for g, topic in topics.items():
                for m in topic.snapshot():
                    out.setdefault(str(m.get("request_id", "")), set()).add(g)
            return out

        deadline = time.monotonic() + 30.0   # the results' messages may trail the response
        while True:
            answered = publishers()
            motions = [r for r in answered if r.startswith(rid + "/") and r.endswith("/motion")]
            if len(motions) >= expected or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        assert len(motions) == expected
        for r in motions:
            assert answered[r] == answered[r[:-len("/motion")]], r
        postures = [r for r in answered if r.startswith(rid + "/") and r not in motions]
        assert {g for r in postures for g in answered[r]} == set(names)   # both solved some
        for entry in plan_dict["postures"][1:]:
            assert entry["result"]["motion"]["status"] == "found", entry["contacts"]
        # one call per motion and one per expansion (and the root's) with one generator; here
        # the motions of the expanded children share their expansion's call
        stats = plan_dict["statistics"]
        expanded_children = stats["nodes_expanded"] - 1
        assert stats["solver_calls"] == 1 + stats["nodes_expanded"] + expected - expanded_children
        assert stats["speculative_solves"] == 0
    finally:
        for topic in topics.values():
            ros_client.unsubscribe(topic)
