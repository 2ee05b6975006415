"""What recording costs: planning time of seed_s2_two_platforms with and without the MCAP bag.

One posture generator and two planners (one recording, one with record:=false) sharing it; the
two are called in alternation so that both see the same machine load.

    python bench/bench_recording.py [--runs 5]

Writes bench/results/recording.json.
"""
import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from common import summary, write
from tests.support.ros_harness import (RosClient, contact_planner_process, posture_generator_process,
                                       started)

REQUEST = {"scenario": "seed_s2_two_platforms", "strategy": "greedy"}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    from contact_planning_interfaces.srv import PlanContacts, SolvePosture

    log_dir = Path(tempfile.mkdtemp(prefix="bench_recording_"))
    bags = log_dir / "bags"
    client = RosClient("bench_recording_client")
    generator = posture_generator_process(log_dir)
    services = ["/posture_generator/solve_posture"]
    recording = contact_planner_process(log_dir, name="planner_recording",
                                        overrides={"recording_dir": str(bags), "record": True,
                                                   "posture_services": services})
    silent = contact_planner_process(log_dir, name="planner_silent",
                                     overrides={"record": False, "posture_services": services})
    processes = started([generator, recording, silent], client,
                        [(SolvePosture, services[0]),
                         (PlanContacts, "/planner_recording/plan_contacts"),
                         (PlanContacts, "/planner_silent/plan_contacts")])
    try:
        times = {"recording": [], "silent": []}
        sizes = []
        for run in range(args.runs):
            for name in ("recording", "silent"):
                request = dict(REQUEST, request_id=f"bench-{name}-{run}")
                started_at = time.perf_counter()
                response = client.call(PlanContacts, f"/planner_{name}/plan_contacts",
                                       PlanContacts.Request(request_json=json.dumps(request)),
                                       timeout=600)
                times[name].append(time.perf_counter() - started_at)
                plan = json.loads(response.plan_json)
                assert plan["status"] == "goal_reached", response.message
                if name == "recording":
                    sizes.append(Path(plan["recording"]["path"]).stat().st_size)
        with_rec, without = summary(times["recording"]), summary(times["silent"])
        figures = {"with_recording_s": with_rec, "without_recording_s": without,
                   "slowdown": with_rec["median"] / without["median"],
                   "bag_bytes": summary(sizes)}
        write("recording", {"command": " ".join(["python bench/bench_recording.py"] + sys.argv[1:]),
                            "request": REQUEST, "figures": figures})
        print(json.dumps({"with": with_rec["median"], "without": without["median"],
                          "slowdown": figures["slowdown"], "bag_bytes": sizes[-1]}, indent=1))
    finally:
        for process in processes:
            process.stop()
        client.close()


if __name__ == "__main__":
    main()
