"""Planning time of two checkouts, alternated, as a ratio that the machine's drift cancels out of.

The speed of the development VM drifts by up to 1.6x within minutes (bench/common.py records
`speed` with every result), so comparing a figure with one measured at another time says little.
This benchmark plans one scenario with the planner and posture cores of checkout A and of
checkout B in turns (no ROS: the search calls the posture library directly, each checkout in its
own process), and reports the ratio of the medians.

    git worktree add /tmp/base <commit>
    python bench/bench_plan_ab.py /tmp/base . [--scenario seed_s2_two_platforms] [--runs 3]

Two request variants of one checkout compare the same way, e.g. a smaller objective-phase
budget for every posture against the default:

    python bench/bench_plan_ab.py . . --request-b '{"solver_options": {"optimization_iterations": 45}}'

Two builds of a dependency compare the same way: install the other build into a directory of its
own and put it first on checkout A's path, e.g. cyipopt against Debian's Ipopt 3.11 (apt:
coinor-libipopt-dev) against the pinned cyipopt-wheels (Ipopt 3.14):

    pip install --no-deps --target /tmp/cyipopt-debian cyipopt==1.7.0
    python bench/bench_plan_ab.py . . --site-a /tmp/cyipopt-debian --name ipopt_build_ab

Writes bench/results/plan_ab.json (or <name>.json).
"""
import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from common import commit_of, CONFIG, summary, write

# Run inside each checkout's own interpreter path: plan once, print the wall time and the plan.
CHILD = r"""
import json, sys, time
tree, scenario, strategy, config, extra = sys.argv[1:6]
for package in ("posture_generator_node", "contact_planner_node"):
    sys.path.insert(0, f"{tree}/{package}")
from posture_generator.core import ModelLibrary, PostureGenerator, System
from contact_planner.planning_service import PlanningService
from contact_planner.core.search import plan
import cyipopt

library = ModelLibrary([config], [f"{config}/scenarios"])
generators = {}

class Library:
    def solve_many(self, requests):
        results = []
        for request in requests:
            name = request["scenario"]
            if name not in generators:
                generators[name] = PostureGenerator(System(library.load_scenario(name), library))
            results.append(generators[name].solve(request))
        return results

service = PlanningService([config], [f"{config}/scenarios"])
problem = service.prepare(json.dumps({"scenario": scenario, "strategy": strategy,
                                      **json.loads(extra)}))
started = time.perf_counter()
result = plan(problem, Library())
print(json.dumps({"wall_s": time.perf_counter() - started, "status": result["status"],
                  "sequence": [p["contacts"] for p in result["postures"]],
                  "postures_solved": result["statistics"]["postures_solved"],
                  "cumulative_cost": (result["postures"][-1]["cumulative_cost"]
                                      if result["postures"] else None),
                  "ipopt": ".".join(map(str, cyipopt.IPOPT_VERSION))}))
"""


def plan_once(tree: Path, scenario: str, strategy: str, site: Path | None = None,
              request: dict | None = None) -> dict:
    env = dict(os.environ)
    if site is not None:   # another build of a dependency, ahead of the venv's
        env["PYTHONPATH"] = os.pathsep.join([str(site)] + [p for p in [env.get("PYTHONPATH")] if p])
    out = subprocess.run([sys.executable, "-c", CHILD, str(tree), scenario, strategy, str(CONFIG),
                          json.dumps(request or {})],
                         capture_output=True, text=True, check=True, cwd=tree, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tree_a", type=Path, help="checkout A (e.g. a worktree of the base)")
    parser.add_argument("tree_b", type=Path, help="checkout B (e.g. this one)")
    parser.add_argument("--scenario", default="seed_s2_two_platforms")
    parser.add_argument("--strategy", default="greedy")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--site-a", type=Path, help="a directory put first on A's Python path")
    parser.add_argument("--site-b", type=Path, help="a directory put first on B's Python path")
    parser.add_argument("--request-a", type=json.loads, default={},
                        help="JSON fields added to A's planning request, e.g. solver_options")
    parser.add_argument("--request-b", type=json.loads, default={},
                        help="JSON fields added to B's planning request")
    parser.add_argument("--name", default="plan_ab", help="result file name (bench/results/)")
    args = parser.parse_args()
    trees = {"a": args.tree_a.resolve(), "b": args.tree_b.resolve()}
    sites = {"a": args.site_a, "b": args.site_b}
    requests = {"a": args.request_a, "b": args.request_b}
    runs = {"a": [], "b": []}
    for _ in range(args.runs):
        for key, tree in trees.items():
            runs[key].append(plan_once(tree, args.scenario, args.strategy, sites[key],
                                       requests[key]))
            last = runs[key][-1]
            print(f"{key} {tree}: {last['wall_s']:.2f} s, {last['status']}, "
                  f"{last['postures_solved']} postures, cost {last['cumulative_cost']}, "
                  f"Ipopt {last['ipopt']}")
    figures = {key: {"tree": str(trees[key]), "commit": commit_of(trees[key]),
                     "site": str(sites[key]) if sites[key] else None,
                     "request": requests[key],
                     "wall_s": summary([r["wall_s"] for r in runs[key]]), "runs": runs[key]}
               for key in trees}
    ratio = figures["a"]["wall_s"]["median"] / figures["b"]["wall_s"]["median"]
    write(args.name, {"command": " ".join(["python bench/bench_plan_ab.py"] + sys.argv[1:]),
                      "scenario": args.scenario, "strategy": args.strategy, "figures": figures,
                      "a_over_b": ratio})
    print(f"median A / median B = {ratio:.2f}")


if __name__ == "__main__":
    main()
