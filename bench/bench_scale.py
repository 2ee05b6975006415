"""Planning cost against the size of the scene (issue 18): chains of K platforms, S1 with M pads.

config/scenario_families.py's chain(K): K dual-arm platforms in a row pass the stick along
(4K - 1 postures); pads(M): S1 with the stick's top split into M candidate pads per arm (2M
candidate contacts), plan {Li} -> {Li,Rf} -> {Rf} with the final contact given. Each (family,
size, strategy, idle-entity mode) is planned in a process of its own (no ROS: the search calls
the posture library directly, as bench_plan_ab.py does), after a warm-up plan in another process
that leaves the compiled models in the machine's cache (each process waits for its models to be
built or loaded before it solves), so that the timed plans have compiled derivatives from their
first solve. The process plans twice: wall time of the first
(`first_wall_s`: the compiled models loaded, the sub-systems built) and of the second (`wall_s`,
what the figures below use). Per run: status, postures solved, time per solve (wall / solves;
and the mean time of the solves that ran Ipopt, those the reach bounds did not refuse at once),
the plan's cumulative cost, length and contact sequence, the largest NLP's variables, the
System's collision pairs, the plan's budgets (the service's default caps unless the request sets
them) and the process's resident memory after loading the scenario and at its peak (VmHWM).
Per family, strategy and mode: the growth exponent b of a least-squares fit value ~ a x^b
(1: linear), x = K for chains and x = 2M candidate contacts for pads; per size and mode: greedy's
cumulative cost over optimal's (the issue's goal: at most 1.2).

    python bench/bench_scale.py                          # both families, greedy and optimal
    python bench/bench_scale.py --family chain --ks 1 2 4 8 --modes fixed variables
    python bench/bench_scale.py --family pads --ms 2 4 8 12 --name scale_pads_before
    python bench/bench_scale.py --request '{"budgets": {"time_limit_s": 120}}' --name scale_b

`--modes variables` keeps every robot's joints in every NLP (options.idle_entities, the
formulation before issue 18), for comparison. `--request` is a planning request (JSON) merged
over every plan's default one ({"system", "strategy", "motions": false, "solver_options":
{"idle_entities"}}; objects are merged key by key, so `{"solver_options": {"restarts": 8}}`
keeps the idle-entity mode): to compare search options. Writes bench/results/scale.json (or
--name).
"""
import argparse
import json
import math
import subprocess
import sys

from common import ROOT, write

# One plan in a fresh process; prints its figures as one JSON line.
CHILD = r"""
import dataclasses, json, sys, time
root, family, size, strategy, mode = sys.argv[1:3] + [int(sys.argv[3])] + sys.argv[4:6]
extra = json.loads(sys.argv[6])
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


def merged(base, over):
    out = dict(base)
    for key, value in over.items():
        both = isinstance(value, dict) and isinstance(out.get(key), dict)
        out[key] = merged(out[key], value) if both else value
    return out


config = f"{root}/config"
library = ModelLibrary([config], [f"{config}/scenarios"])
scenario = getattr(scenario_families, family)(size)
generator = PostureGenerator(System(scenario, library))
# as a node that has served a few requests: the compiled models of the scene and of the
# sub-systems its postures are solved in are built (or loaded from the cache) before any solve
generator.compiled_model(wait=True)
loaded_mb = rss_mb("VmRSS:")
solve_s = []
iterations = []   # Ipopt iterations of each solve that ran it (both phases, every start)


class Library:
    def solve_many(self, requests):
        results = [generator.solve(request) for request in requests]
        # (seconds, Ipopt ran): a child the reach bounds refuse costs no Ipopt run
        solve_s.extend((r["solver"]["time_s"], r["status"] != "unreachable") for r in results)
        iterations.extend(r["solver"]["iterations"] for r in results if r["status"] != "unreachable")
        return results


service = PlanningService([config], [f"{config}/scenarios"])
problem = service.prepare(json.dumps(merged({
    "system": scenario, "strategy": strategy, "motions": False,
    "solver_options": {"idle_entities": mode}}, extra)))
walls = []
for _ in range(2):   # the first plan loads the compiled models and builds the sub-systems
    solve_s.clear()
    iterations.clear()
    started = time.perf_counter()
    result = plan(problem, Library())
    walls.append(time.perf_counter() - started)
postures = result["postures"]
print(json.dumps({
    "family": family, "size": size, "strategy": strategy, "mode": mode,
    "candidates": len(scenario["contacts"]), "status": result["status"],
    "first_wall_s": walls[0], "wall_s": walls[1],
    "postures_solved": result["statistics"]["postures_solved"], "plan_length": len(postures),
    "sequence": [p["contacts"] for p in postures],
    "cumulative_cost": postures[-1]["cumulative_cost"] if postures else None,
    "solve_s_total": sum(t for t, _ in solve_s), "ipopt_solves": sum(r for _, r in solve_s),
    "ipopt_solve_s_mean": (sum(t for t, r in solve_s if r) / max(sum(r for _, r in solve_s), 1)),
    # the Ipopt time split into how many iterations and how long each takes: the NLP's size
    # shows in the second, the problem's difficulty (a far goal) in the first
    "ipopt_iterations_mean": sum(iterations) / max(len(iterations), 1),
    "ms_per_iteration": (1e3 * sum(t for t, r in solve_s if r) / max(sum(iterations), 1)),
    "nlp_variables_max": max((p["result"]["solver"].get("nlp_variables", 0) for p in postures),
                             default=0),
    "collision_pairs": len(generator.system.collision_pairs([])),
    "nv": generator.system.model.nv, "budgets": dataclasses.asdict(problem.budgets),
    "rss_loaded_mb": loaded_mb, "peak_rss_mb": rss_mb("VmHWM:"),
    "derivatives": sorted({p["result"]["solver"].get("derivatives", "") for p in postures})}))
"""

# Per family: the size's name in the rows and the fits' abscissa (K platforms, 2M candidates).
SIZE_KEY = {"chain": "k", "pads": "m"}
ABSCISSA = {"chain": "k", "pads": "candidates"}
FITTED = ("wall_s", "postures_solved", "time_per_solve_s", "ipopt_solve_s_mean",
          "ipopt_iterations_mean", "ms_per_iteration", "peak_rss_mb", "collision_pairs")


def run(family: str, size: int, strategy: str, mode: str, request: dict) -> dict:
    """One plan in a fresh process; a crashed process gives a row with status "crashed"."""
    out = subprocess.run([sys.executable, "-c", CHILD, str(ROOT), family, str(size), strategy,
                          mode, json.dumps(request)], capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        return {"family": family, "size": size, "strategy": strategy, "mode": mode,
                SIZE_KEY[family]: size, "status": "crashed", "stderr": out.stderr[-2000:]}
    row = json.loads(out.stdout.strip().splitlines()[-1])
    row[SIZE_KEY[family]] = size
    row["time_per_solve_s"] = row["wall_s"] / max(row["postures_solved"], 1)
    return row


def describe(row: dict) -> str:
    name = f"{SIZE_KEY[row['family']].upper()}={row['size']} {row['strategy']} {row['mode']}"
    if row["status"] == "crashed":
        return f"{name}: crashed: {row['stderr'].strip().splitlines()[-1:]}"
    return (f"{name}: {row['status']}, {row['wall_s']:.2f} s (first plan "
            f"{row['first_wall_s']:.2f} s), {row['postures_solved']} solves, "
            f"{row['time_per_solve_s']:.3f} s/solve ({row['ipopt_solves']} with Ipopt, "
            f"{row['ipopt_solve_s_mean']:.3f} s each, {row['ipopt_iterations_mean']:.0f} "
            f"iterations of {row['ms_per_iteration']:.2f} ms), cost {row['cumulative_cost']}, "
            f"{row['plan_length']} postures, {row['collision_pairs']} pairs, "
            f"peak {row['peak_rss_mb']:.0f} MB")


def growth(rows, key, x="k") -> float | None:
    """b of the least-squares fit log(value) = log(a) + b log(x) over the rows."""
    points = [(math.log(r[x]), math.log(r[key])) for r in rows if r.get(key) and r[key] > 0]
    if len(points) < 2:
        return None
    mx = sum(p for p, _ in points) / len(points)
    my = sum(q for _, q in points) / len(points)
    sxx = sum((p - mx) ** 2 for p, _ in points)
    return sum((p - mx) * (q - my) for p, q in points) / sxx if sxx else None


def fits(rows, family, strategies, modes) -> dict:
    """Growth exponents per strategy/mode; the ratios last/first size of the per-solve times."""
    out = {}
    for strategy in strategies:
        for mode in modes:
            chosen = [r for r in rows if r["family"] == family and r["strategy"] == strategy
                      and r["mode"] == mode and r["status"] != "crashed"]
            fit = {key: growth(chosen, key, ABSCISSA[family]) for key in FITTED}
            if len(chosen) >= 2:
                first, last = min(chosen, key=lambda r: r["size"]), max(chosen, key=lambda r: r["size"])
                for key in ("time_per_solve_s", "ipopt_solve_s_mean", "ipopt_iterations_mean",
                            "ms_per_iteration"):
                    fit[f"{key}_ratio_last_first"] = last[key] / first[key]
            out[f"{strategy}/{mode}"] = fit
    return out


def cost_ratios(rows, family, modes) -> dict:
    """Per size and mode: greedy's cumulative cost / optimal's (None unless both have one)."""
    out = {}
    for mode in modes:
        for size in sorted({r["size"] for r in rows if r["family"] == family}):
            cost = {r["strategy"]: r.get("cumulative_cost") for r in rows
                    if r["family"] == family and r["size"] == size and r["mode"] == mode}
            greedy, optimal = cost.get("greedy"), cost.get("optimal")
            out[f"{size}/{mode}"] = greedy / optimal if greedy and optimal else None
    return out


def bench_family(family, sizes, args, request) -> list[dict]:
    rows = []
    for size in sizes:
        for mode in args.modes:   # warm-up: the compiled models of the scene's (sub-)systems
            run(family, size, "greedy", mode, request)
        for strategy in args.strategies:
            for mode in args.modes:
                rows.append(run(family, size, strategy, mode, request))
                print(describe(rows[-1]), flush=True)
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--family", choices=["chain", "pads", "both"], default="both")
    parser.add_argument("--ks", type=int, nargs="+", default=list(range(1, 9)),
                        help="chain sizes (platforms)")
    parser.add_argument("--ms", type=int, nargs="+", default=[2, 4, 8, 12, 16, 20],
                        help="pads sizes (candidate pads per arm)")
    parser.add_argument("--strategies", nargs="+", default=["greedy", "optimal"])
    parser.add_argument("--modes", nargs="+", default=["fixed"], choices=["fixed", "variables"])
    parser.add_argument("--request", type=json.loads, default={},
                        help="planning request JSON merged over every plan's default one")
    parser.add_argument("--name", default="scale", help="result file name (bench/results/)")
    args = parser.parse_args()
    families = ["chain", "pads"] if args.family == "both" else [args.family]
    sizes = {"chain": args.ks, "pads": args.ms}
    rows, growth_exponents, ratios = [], {}, {}
    for family in families:
        rows += bench_family(family, sizes[family], args, args.request)
        growth_exponents[family] = fits(rows, family, args.strategies, args.modes)
        ratios[family] = cost_ratios(rows, family, args.modes)
    print(json.dumps({"growth_exponents": growth_exponents,
                      "greedy_over_optimal_cost": ratios}, indent=2))
    write(args.name, {"command": " ".join(["python bench/bench_scale.py"] + sys.argv[1:]),
                      "families": families, "request": args.request, "rows": rows,
                      "growth_abscissa": {f: ABSCISSA[f] for f in families},
                      "growth_exponents": growth_exponents,
                      "greedy_over_optimal_cost": ratios})


if __name__ == "__main__":
    main()
