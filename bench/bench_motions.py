"""Motions: time per transition (direct against sampling), the fraction found directly, and
what motions add to a plan's time.

Each scenario is planned (greedy, library calls: the planner core over the posture service
core, as the node runs them, no ROS) with motions and without, in turns (A, B, A, B ...: this
VM's speed drifts, bench/common.py), in fresh processes (OMPL's seed is fixed per process).
For every motion of the plans with motions: its method, the time to compute it, its duration
and waypoints. Goal (issue 16): motions add at most 50 % to a plan's time; 100 % of the thesis
scenarios' transitions are found.

    python bench/bench_motions.py [--scenarios s1,s2,...] [--runs 3]

Writes bench/results/motions.json.
"""
import argparse
import json
import subprocess
import sys

from common import CONFIG, ROOT, summary, write

SCENARIOS = ["seed_s1_one_platform", "seed_s2_two_platforms", "seed_s3_swapped",
             "panda_ur5_box_handover"]

CHILD = r"""
import json, sys, time
root, config, scenario, motions = sys.argv[1:5]
for package in ("posture_generator_node", "contact_planner_node"):
    sys.path.insert(0, f"{root}/{package}")
from posture_generator.service_core import PostureService
from contact_planner.planning_service import PlanningService
from contact_planner.core.search import plan

service = PostureService([config], [f"{config}/scenarios"])

class Solver:
    def solve_many(self, requests):
        out = []
        for request in requests:
            ok, code, message, text = service.handle(json.dumps(request))
            assert ok, (code, message)
            out.append(json.loads(text))
        return out

planning = PlanningService([config], [f"{config}/scenarios"])
problem = planning.prepare(json.dumps({"scenario": scenario, "strategy": "greedy",
                                       "motions": motions == "1"}))
started = time.perf_counter()
result = plan(problem, Solver())
wall = time.perf_counter() - started
found = []
for posture in result["postures"][1:]:
    m = posture["result"].get("motion")
    if m is not None:
        found.append({"to": posture["contacts"], "status": m["status"], "method": m["method"],
                      "compute_s": m["compute_time_s"], "duration_s": m.get("duration_s"),
                      "waypoints": len(m.get("waypoints") or [])})
print(json.dumps({"wall_s": wall, "status": result["status"],
                  "sequence": [p["contacts"] for p in result["postures"]],
                  "postures_solved": result["statistics"]["postures_solved"],
                  "motions_not_found": result["statistics"].get("motions_not_found", 0),
                  "motions": found}))
"""


def plan_once(scenario: str, motions: bool) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(ROOT), str(CONFIG), scenario,
                          "1" if motions else "0"], capture_output=True, text=True, check=True,
                         cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default=",".join(SCENARIOS))
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    figures = {}
    for scenario in args.scenarios.split(","):
        runs = {"with": [], "without": []}
        for _ in range(args.runs):
            for key in ("with", "without"):
                runs[key].append(plan_once(scenario, key == "with"))
                last = runs[key][-1]
                print(f"{scenario} {key:7} motions: {last['wall_s']:.2f} s, {last['status']}, "
                      f"{last['postures_solved']} postures, "
                      f"{last['motions_not_found']} refused for their motion")
        motions = [m for r in runs["with"] for m in r["motions"]]
        direct = [m["compute_s"] for m in motions if m["method"] == "direct"]
        sampling = [m["compute_s"] for m in motions if m["method"] == "sampling"]
        with_s = summary([r["wall_s"] for r in runs["with"]])
        without_s = summary([r["wall_s"] for r in runs["without"]])
        figures[scenario] = {
            "plan_with_motions_s": with_s, "plan_without_motions_s": without_s,
            "added_by_motions": with_s["median"] / without_s["median"] - 1.0,
            "goal_reached_with_motions": sum(r["status"] == "goal_reached" for r in runs["with"]),
            "transitions": len(motions),
            "found": sum(m["status"] == "found" for m in motions),
            "found_directly": len(direct),
            "fraction_direct": len(direct) / len(motions) if motions else None,
            "direct_s": summary(direct), "sampling_s": summary(sampling),
            "motion_duration_s": summary([m["duration_s"] for m in motions if m["duration_s"]]),
            "runs": runs}
        f = figures[scenario]
        print(f"{scenario}: +{100 * f['added_by_motions']:.0f} % plan time with motions; "
              f"{f['found']}/{f['transitions']} found, {f['found_directly']} directly; "
              f"direct {f['direct_s'].get('median', float('nan')):.2f} s, sampling "
              f"{f['sampling_s'].get('median', float('nan')):.2f} s (medians)")
    write("motions", {"command": " ".join(["python bench/bench_motions.py"] + sys.argv[1:]),
                      "figures": figures})


if __name__ == "__main__":
    main()
