"""The same posture requests solved in chains of K platforms (issue 18): what one solve costs as
the scene grows, the problem held fixed.

bench_scale.py's mean time per Ipopt solve mixes two things: the machinery's cost per solve
(idle entities, obstacles, pairs, result assembly), which the scene's size may drive, and the
iterations each posture takes, which depend on the request (its goal: chain(K)'s is in front
of the last arm, 20 m away at K = 8; its guesses: the parent postures). This benchmark holds the
request fixed: it records the requests of a greedy plan of chain(--source) (those that ran
Ipopt), then solves each of them in chain(K) for every K (an entity the request does not guess
keeps the scenario's configuration), so that the NLP, the iterates and the iterations are the
same at every K and only the scene differs.

Per checkout (this one, and --compare ROOT for another, e.g. a worktree at an older commit), in
processes of their own, alternated (--rounds): every request once per K in turn, --repeats
times, after a warm-up solve of each (compiled derivatives loaded: `derivatives` says so).
Figures: per K and request the CPU time of the solving thread (the machine is shared; wall
time too), its median and spread; per K the sum of the medians, iterations, time per
iteration; the split of one more pass with timers around Ipopt's run and our callbacks
(before Ipopt: active entities, sub-system, starting point; Ipopt's own; callbacks; after:
verdict, result). The sums and the split count the requests whose NLP is the same at every K
(same variables, same iterations: near the chain's end a posture may have a neighbour in reach
in a longer chain). The K/first-K ratio of each is what issue 18 asks to be flat (<= 1.2).

    python bench/bench_solve_scale.py                                  # K = 2, 8; source 2
    python bench/bench_solve_scale.py --ks 2 4 8 --compare /tmp/base --name flat_per_solve
"""
import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from common import ROOT, commit_of, summary, write

RECORD = r"""
import json, sys
root, k, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
for path in ("posture_generator_node", "contact_planner_node", "config"):
    sys.path.insert(0, f"{root}/{path}")
from posture_generator.core import ModelLibrary, PostureGenerator, System
from contact_planner.planning_service import PlanningService
from contact_planner.core.search import plan
import scenario_families
config = f"{root}/config"
scenario = scenario_families.chain(k)
generator = PostureGenerator(System(scenario, ModelLibrary([config], [f"{config}/scenarios"])))
generator.compiled_model(wait=True)
log = []
class Library:
    def solve_many(self, requests):
        results = [generator.solve(r) for r in requests]
        log.extend((r, res["status"]) for r, res in zip(requests, results))
        return results
service = PlanningService([config], [f"{config}/scenarios"])
problem = service.prepare(json.dumps({"system": scenario, "strategy": "greedy", "motions": False}))
result = plan(problem, Library())
requests = [r for r, status in log if status != "unreachable"]
json.dump({"plan_status": result["status"], "requests": requests}, open(out, "w"))
"""

# Solves the recorded requests in chain(K) for each K: prints one JSON line.
SOLVE = r"""
import copy, json, sys, time
root, ks, repeats, path = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
for where in ("posture_generator_node", "contact_planner_node", "config"):
    sys.path.insert(0, f"{root}/{where}")
from posture_generator.core import ModelLibrary, PostureGenerator, System
from posture_generator.core import nlp as nlp_module, strategy as strategy_module
import scenario_families
config = f"{root}/config"
library = ModelLibrary([config], [f"{config}/scenarios"])
requests = json.load(open(path))["requests"]
generators = {}
for k in ks:
    generator = PostureGenerator(System(scenario_families.chain(k), library))
    generator.compiled_model(wait=True)
    generators[k] = generator


def fitted(request, generator):
    request = copy.deepcopy(request)
    request["initial_guess"] = {name: guess for name, guess in
                                (request.get("initial_guess") or {}).items()
                                if name in generator.system.entities}
    return request


facts = {}
for k in ks:   # warm-up: sub-systems built, compiled models loaded
    for i, request in enumerate(requests):
        result = generators[k].solve(fitted(request, generators[k]))
        solver = result["solver"]
        facts[f"{k}/{i}"] = {"contacts": request["contacts"], "status": result["status"],
                             "iterations": solver["iterations"], "derivatives": solver["derivatives"],
                             "nlp_variables": solver["nlp_variables"], "variables": solver["variables"],
                             "collision_pairs_checked": solver["collision_pairs_checked"],
                             "collision_pairs_constrained": solver["collision_pairs_constrained"]}
cpu = {key: [] for key in facts}
wall = {key: [] for key in facts}
for _ in range(repeats):
    for i, request in enumerate(requests):
        for k in ks:
            request_k = fitted(request, generators[k])
            started, started_cpu = time.perf_counter(), time.thread_time()
            generators[k].solve(request_k)
            cpu[f"{k}/{i}"].append(time.thread_time() - started_cpu)
            wall[f"{k}/{i}"].append(time.perf_counter() - started)

# one more pass with timers: Ipopt's run, our callbacks inside it
spent = {"ipopt_run": 0.0, "callbacks": 0.0}
def timed(function, bucket):
    def wrapper(*args, **kwargs):
        started = time.thread_time()
        try:
            return function(*args, **kwargs)
        finally:
            spent[bucket] += time.thread_time() - started
    return wrapper
strategy_module.SolveStrategy._run_ipopt = timed(strategy_module.SolveStrategy._run_ipopt, "ipopt_run")
for name in ("objective", "gradient", "constraints", "jacobian", "hessian", "intermediate"):
    setattr(nlp_module.PostureNLP, name, timed(getattr(nlp_module.PostureNLP, name), "callbacks"))
split = {}
same = [i for i in range(len(requests))
        if len({(tuple(facts[f"{k}/{i}"]["variables"]), facts[f"{k}/{i}"]["iterations"])
                for k in ks}) == 1]
for k in ks:
    spent.update(ipopt_run=0.0, callbacks=0.0)
    started = time.thread_time()
    for i in same:
        generators[k].solve(fitted(requests[i], generators[k]))
    total = time.thread_time() - started
    split[str(k)] = {"total_s": total, "outside_ipopt_s": total - spent["ipopt_run"],
                     "ipopt_own_s": spent["ipopt_run"] - spent["callbacks"],
                     "callbacks_s": spent["callbacks"]}
print(json.dumps({"facts": facts, "cpu": cpu, "wall": wall, "split": split}))
"""


def child(code, *args) -> str:
    out = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                         text=True, cwd=ROOT)
    if out.returncode:
        raise SystemExit(out.stderr[-3000:])
    return out.stdout.strip().splitlines()[-1] if out.stdout.strip() else ""


def figures(runs, ks, count) -> dict:
    """Per K: per request (median, spread over every round), their sums, ratios to the first K."""
    merged = {"cpu": {}, "wall": {}}
    for run in runs:
        for what in merged:
            for key, values in run[what].items():
                merged[what].setdefault(key, []).extend(values)
    facts = runs[0]["facts"]
    # the requests whose NLP is the same at every K (the same entities variables, the same
    # iterations): at the chain's end a request's posture may have a neighbour in reach in a
    # longer chain, which makes it another NLP
    same = [i for i in range(count)
            if len({(tuple(facts[f"{k}/{i}"]["variables"]), facts[f"{k}/{i}"]["iterations"])
                    for k in ks}) == 1]
    out = {"per_request": {}, "same_nlp_requests": same, "per_k": {}}
    for key in facts:
        out["per_request"][key] = {**facts[key], "cpu_s": summary(merged["cpu"][key]),
                                   "wall_s": summary(merged["wall"][key])}
    for k in ks:
        keys = [f"{k}/{i}" for i in same]
        iterations = sum(facts[key]["iterations"] for key in keys)
        cpu = sum(statistics.median(merged["cpu"][key]) for key in keys)
        wall = sum(statistics.median(merged["wall"][key]) for key in keys)
        splits = [run["split"][str(k)] for run in runs]
        out["per_k"][str(k)] = {
            "solves": len(same), "iterations": iterations,
            "cpu_s_sum_of_medians": cpu, "wall_s_sum_of_medians": wall,
            "cpu_ms_per_iteration": 1000.0 * cpu / max(iterations, 1),
            "split_s": {part: statistics.median(s[part] for s in splits) for part in splits[0]},
            "derivatives": sorted({facts[key]["derivatives"] for key in keys})}
    first = out["per_k"][str(ks[0])]
    for k in ks:
        row = out["per_k"][str(k)]
        row["ratio_to_first_k"] = {
            "cpu": row["cpu_s_sum_of_medians"] / first["cpu_s_sum_of_medians"],
            "wall": row["wall_s_sum_of_medians"] / first["wall_s_sum_of_medians"],
            **{part: row["split_s"][part] / first["split_s"][part]
               for part in row["split_s"] if first["split_s"][part] > 0}}
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ks", type=int, nargs="+", default=[2, 8])
    parser.add_argument("--source", type=int, default=2, help="chain whose plan gives the requests")
    parser.add_argument("--repeats", type=int, default=3, help="solves per request and K per round")
    parser.add_argument("--rounds", type=int, default=2, help="processes per checkout, alternated")
    parser.add_argument("--compare", type=Path, help="another checkout to measure the same way")
    parser.add_argument("--name", default="solve_scale", help="result file name (bench/results/)")
    args = parser.parse_args()
    roots = [ROOT] + ([args.compare.resolve()] if args.compare else [])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "requests.json"
        child(RECORD, ROOT, args.source, path)
        recorded = json.loads(path.read_text())
        count = len(recorded["requests"])
        print(f"chain({args.source}) greedy plan: {recorded['plan_status']}, "
              f"{count} requests that ran Ipopt", flush=True)
        runs = {str(root): [] for root in roots}
        for round_index in range(args.rounds):
            for root in (roots if round_index % 2 == 0 else roots[::-1]):
                runs[str(root)].append(json.loads(child(SOLVE, root, json.dumps(args.ks),
                                                        args.repeats, path)))
                print(f"round {round_index + 1}: {root} done", flush=True)
    checkouts = {}
    for root in roots:
        result = figures(runs[str(root)], args.ks, count)
        label = commit_of(root) or root.name   # a checkout without git (git archive): its name
        checkouts[label] = {"root": str(root), **result}
        for k in args.ks:
            row = result["per_k"][str(k)]
            print(f"{label} K={k}: {row['iterations']} iterations, "
                  f"CPU {row['cpu_s_sum_of_medians']:.3f} s "
                  f"({row['cpu_ms_per_iteration']:.2f} ms/iteration, "
                  f"x{row['ratio_to_first_k']['cpu']:.3f} of K={args.ks[0]}), split "
                  + ", ".join(f"{part} {value:.3f}" for part, value in row["split_s"].items()))
    write(args.name, {"command": " ".join(["python bench/bench_solve_scale.py"] + sys.argv[1:]),
                      "source_chain": args.source, "ks": args.ks,
                      "requests": [r["contacts"] for r in recorded["requests"]],
                      "checkouts": checkouts})


if __name__ == "__main__":
    main()
