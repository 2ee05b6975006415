"""Planning cost against the size of the scene (issue 18): chains of K platforms.

config/scenario_families.py's chain(K): K dual-arm platforms in a row pass the stick along
(4K - 1 postures). Each (K, strategy, idle-entity mode) is planned in a process of its own (no
ROS: the search calls the posture library directly, as bench_plan_ab.py does), after a warm-up
plan in another process that leaves the compiled models in the machine's cache, so that the
timed plans have compiled derivatives from their first solve. The process plans twice: wall time
of the first (`first_wall_s`: the compiled models loaded, the sub-systems built) and of the
second (`wall_s`, what the figures below use). Per run: postures solved, time per solve (wall /
solves; and the mean time of the solves that ran Ipopt, those the reach bounds did not refuse
at once), the plan's cumulative cost, the largest NLP's variables, the System's collision pairs and the process's resident
memory after loading the scenario and at its peak (VmHWM). Per strategy
and mode: the growth exponent b of a least-squares fit value ~ a K^b (1: linear).

    python bench/bench_scale.py                       # K = 1..8, greedy and optimal, fixed
    python bench/bench_scale.py --ks 1 2 4 8 --modes fixed variables

`--modes variables` keeps every robot's joints in every NLP (options.idle_entities, the
formulation before issue 18), for comparison. Writes bench/results/scale.json (or --name).
"""
import argparse
import json
import math
import subprocess
import sys

from common import ROOT, write

# One plan in a fresh process; prints its figures as one JSON line.
CHILD = r"""
import json, sys, time
root, k, strategy, mode = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
for path in ("posture_generator_node", "contact_planner_node", "config"):
    sys.path.insert(0, f"{root}/{path}")
from posture_generator.core import ModelLibrary, PostureGenerator, System
from contact_planner.planning_service import PlanningService
from contact_planner.core.search import plan
import scenario_families


def rss_mb(field):
    for line in open("/proc/self/status"):
        if line.startswith(field):
            return int(line.split()[1]) / 1024.0


config = f"{root}/config"
library = ModelLibrary([config], [f"{config}/scenarios"])
scenario = scenario_families.chain(k)
generator = PostureGenerator(System(scenario, library))
loaded_mb = rss_mb("VmRSS:")
solve_s = []


class Library:
    def solve_many(self, requests):
        results = [generator.solve(request) for request in requests]
        # (seconds, Ipopt ran): a child the reach bounds refuse costs no Ipopt run
        solve_s.extend((r["solver"]["time_s"], r["status"] != "unreachable") for r in results)
        return results


service = PlanningService([config], [f"{config}/scenarios"])
problem = service.prepare(json.dumps({
    "system": scenario, "strategy": strategy, "motions": False,
    "solver_options": {"idle_entities": mode}}))
walls = []
for _ in range(2):   # the first plan loads the compiled models and builds the sub-systems
    solve_s.clear()
    started = time.perf_counter()
    result = plan(problem, Library())
    walls.append(time.perf_counter() - started)
postures = result["postures"]
print(json.dumps({
    "k": k, "strategy": strategy, "mode": mode, "status": result["status"],
    "first_wall_s": walls[0], "wall_s": walls[1],
    "postures_solved": result["statistics"]["postures_solved"], "plan_length": len(postures),
    "cumulative_cost": postures[-1]["cumulative_cost"] if postures else None,
    "solve_s_total": sum(t for t, _ in solve_s), "ipopt_solves": sum(r for _, r in solve_s),
    "ipopt_solve_s_mean": (sum(t for t, r in solve_s if r) / max(sum(r for _, r in solve_s), 1)),
    "nlp_variables_max": max(p["result"]["solver"].get("nlp_variables", 0) for p in postures),
    "collision_pairs": len(generator.system.collision_pairs([])),
    "nv": generator.system.model.nv, "rss_loaded_mb": loaded_mb,
    "peak_rss_mb": rss_mb("VmHWM:"),
    "derivatives": sorted({p["result"]["solver"].get("derivatives", "") for p in postures})}))
"""


def run(k: int, strategy: str, mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(ROOT), str(k), strategy, mode],
                         capture_output=True, text=True, check=True, cwd=ROOT)
    row = json.loads(out.stdout.strip().splitlines()[-1])
    row["time_per_solve_s"] = row["wall_s"] / max(row["postures_solved"], 1)
    return row


def growth(rows, key) -> float | None:
    """b of the least-squares fit log(value) = log(a) + b log(K) over the rows."""
    points = [(math.log(r["k"]), math.log(r[key])) for r in rows if r[key] and r[key] > 0]
    if len(points) < 2:
        return None
    mx = sum(x for x, _ in points) / len(points)
    my = sum(y for _, y in points) / len(points)
    sxx = sum((x - mx) ** 2 for x, _ in points)
    return sum((x - mx) * (y - my) for x, y in points) / sxx if sxx else None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ks", type=int, nargs="+", default=list(range(1, 9)))
    parser.add_argument("--strategies", nargs="+", default=["greedy", "optimal"])
    parser.add_argument("--modes", nargs="+", default=["fixed"], choices=["fixed", "variables"])
    parser.add_argument("--name", default="scale", help="result file name (bench/results/)")
    args = parser.parse_args()
    rows = []
    for k in args.ks:
        for mode in args.modes:   # warm-up: the compiled models of the chain's (sub-)systems
            run(k, "greedy", mode)
        for strategy in args.strategies:
            for mode in args.modes:
                row = run(k, strategy, mode)
                rows.append(row)
                print(f"K={k} {strategy} {mode}: {row['status']}, {row['wall_s']:.2f} s "
                      f"(first plan {row['first_wall_s']:.2f} s), "
                      f"{row['postures_solved']} solves, {row['time_per_solve_s']:.3f} s/solve "
                      f"({row['ipopt_solves']} with Ipopt, {row['ipopt_solve_s_mean']:.3f} s each), "
                      f"cost {row['cumulative_cost']}, {row['collision_pairs']} pairs, "
                      f"peak {row['peak_rss_mb']:.0f} MB", flush=True)
    fits = {}
    for strategy in args.strategies:
        for mode in args.modes:
            chosen = [r for r in rows if r["strategy"] == strategy and r["mode"] == mode]
            fits[f"{strategy}/{mode}"] = {key: growth(chosen, key) for key in (
                "wall_s", "postures_solved", "time_per_solve_s", "ipopt_solve_s_mean",
                "peak_rss_mb", "collision_pairs")}
            ends = [r for r in chosen if r["k"] in (min(args.ks), max(args.ks))]
            if len(ends) == 2:
                for key in ("time_per_solve_s", "ipopt_solve_s_mean"):
                    fits[f"{strategy}/{mode}"][f"{key}_ratio_last_first"] = (
                        ends[1][key] / ends[0][key])
    print(json.dumps(fits, indent=2))
    write(args.name, {"command": " ".join(["python bench/bench_scale.py"] + sys.argv[1:]),
                      "family": "chain", "rows": rows, "growth_exponents": fits})


if __name__ == "__main__":
    main()
