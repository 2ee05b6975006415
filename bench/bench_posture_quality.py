"""How close the default solve gets to the best posture known, problem by problem.

For each of bench_posture.py's 133 problems: the objective of the default solve, and a reference
objective, the best verified one among several long solves with the exact Hessian in both
phases (budgets 3000 iterations, tolerance 1e-9) from several starts: the problem's own initial
guess and `--starts` random guesses within the joint limits (the problem's fixed contact
locations kept, so every start solves the same NLP). The default's result counts among the
candidates: the reference is the best posture known. Reports the ratio default / reference per
problem, the share within 1.05, and the same for the classes that matter in a plan: one
contact (one arm holds the object: every posture of a plan but the last has the goal out of
reach), one platform (s1) and two platforms (s2, s3).

    python bench/bench_posture_quality.py [--starts 3] [--random 40]
    python bench/bench_posture_quality.py --reuse-references bench/results/posture_quality.json

--reuse-references takes the long solves of an earlier run (the same problems: they depend on
the problems and the long options only) and solves only the defaults again, to score a change
of the default strategy in a minute instead of a quarter of an hour. The random-guess problems
are the same in both runs; the plan postures are warm-started from the default's own solves
along the plan, so once the default changes they are other NLPs than the stored references
solved (other guesses, other fixed locations): compare two defaults rescored against the same
file, and run in full for the figure itself.

`within_1_05_best_with_random_starts` counts, for k = 0, 1, ... random starts, the problems a
solve would have within 1.05 had it returned the best of the default's posture and the first k
random starts' long solves; `--refigure FILE` prints an earlier file's figures (no solves).

Writes bench/results/posture_quality.json.
"""
import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np

from common import CONFIG, summary, write
from bench_posture import PLANS, RANDOM_SETS, generator_of, random_guess, run_one, warm_start
from posture_generator.core import ModelLibrary

LONG = {"hessian": "exact", "max_iterations": 3000, "optimization_iterations": 3000,
        "tolerance": 1e-9, "time_limit_s": 120.0}


def problems(library, random_count, seed, plans=PLANS):
    """(scenario, contacts, start, request) of bench_posture's problems, in its order: the plans'
    postures warm-started along each plan, then random_count random guesses per one-platform set."""
    out = []
    for scenario, plan in plans.items():
        generator = generator_of(library, scenario)
        previous = None
        for contacts in plan:
            request = {"contacts": contacts, **(warm_start(previous, contacts) if previous else {})}
            result = generator.solve(copy.deepcopy(request))
            out.append((scenario, contacts, "plan", request))
            previous = result if result["status"] == "solved" else previous
    if not random_count:
        return out
    rng = np.random.default_rng(seed)
    generator = generator_of(library, "seed_s1_one_platform")
    for contacts in RANDOM_SETS:
        for _ in range(random_count):
            out.append(("seed_s1_one_platform", contacts, "random",
                        {"contacts": contacts, "initial_guess": random_guess(generator.system, rng)}))
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=3, help="random starts per reference")
    parser.add_argument("--random", type=int, default=40)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--name", default="posture_quality")
    parser.add_argument("--reuse-references", type=Path,
                        help="an earlier result file whose long solves are reused")
    parser.add_argument("--refigure", type=Path,
                        help="print the figures of an earlier result file and stop (no solves)")
    args = parser.parse_args()
    if args.refigure:
        print(json.dumps(figures(json.loads(args.refigure.read_text())["records"]), indent=1))
        return
    earlier = (json.loads(args.reuse_references.read_text())["records"]
               if args.reuse_references else None)
    library = ModelLibrary([CONFIG], [CONFIG / "scenarios"])
    generators = {}
    rng = np.random.default_rng(args.seed + 1000)
    records = []
    for index, (scenario, contacts, start, request) in enumerate(
            problems(library, args.random, args.seed)):
        generator = generators.get(scenario) or generators.setdefault(
            scenario, generator_of(library, scenario))
        default, default_time, default_ok = run_one(generator, copy.deepcopy(request))
        candidates = [default["objective"]["total"]] if default_ok else []
        starts = [request.get("initial_guess")] + [random_guess(generator.system, rng)
                                                   for _ in range(args.starts)]
        long_runs = []
        if earlier is not None:
            assert earlier[index]["contacts"] == contacts and earlier[index]["start"] == start
            long_runs = earlier[index]["long_runs"]
            candidates += [run["objective"] for run in long_runs if run["verified"]]
            starts = []
        for guess in starts:
            long_request = {**copy.deepcopy(request), "options": dict(LONG)}
            if guess is not None:
                long_request["initial_guess"] = {**long_request.get("initial_guess", {}),
                                                 **copy.deepcopy(guess)}
            result, elapsed, verified = run_one(generator, long_request)
            long_runs.append({"verified": verified, "objective": result["objective"]["total"],
                              "iterations": result["solver"]["iterations"], "time_s": elapsed})
            if verified:
                candidates.append(result["objective"]["total"])
        reference = min(candidates) if candidates else None
        ratio = (default["objective"]["total"] / reference) if default_ok and reference else None
        records.append({"scenario": scenario, "contacts": contacts, "start": start,
                        "default_verified": default_ok, "default_objective": default["objective"]["total"],
                        "default_time_s": default_time, "reference_objective": reference,
                        "ratio": ratio, "long_runs": long_runs})
        print(f"{scenario:24s} {str(contacts):14s} {start:6s} default "
              f"{default['objective']['total']:10.4g} reference {reference if reference else float('nan'):10.4g} "
              f"ratio {ratio if ratio else float('nan'):6.3f}", flush=True)
    write(args.name, {"command": " ".join(["python bench/bench_posture_quality.py"] + sys.argv[1:]),
                      "references_from": str(args.reuse_references) if earlier else None,
                      "long_options": LONG, "figures": figures(records), "records": records})


def figures(records):
    def group(predicate):
        chosen = [r for r in records if predicate(r)]
        ratios = [r["ratio"] for r in chosen if r["ratio"] is not None]
        return {"problems": len(chosen), "default_verified": sum(r["default_verified"] for r in chosen),
                "within_1_05": sum(x <= 1.05 for x in ratios),
                "share_within_1_05": sum(x <= 1.05 for x in ratios) / max(len(chosen), 1),
                "ratio": summary(ratios)}
    return {"all": group(lambda r: True),
            "one_contact": group(lambda r: len(r["contacts"]) == 1),
            "one_platform": group(lambda r: r["scenario"] == "seed_s1_one_platform"),
            "one_platform_one_contact": group(lambda r: r["scenario"] == "seed_s1_one_platform"
                                              and len(r["contacts"]) == 1),
            "two_platforms": group(lambda r: r["scenario"] != "seed_s1_one_platform"),
            "within_1_05_best_with_random_starts": best_of_starts(records)}


def best_of_starts(records):
    """[k] = problems within 1.05x of their reference if a solve returned the best of the
    default's posture and the first k random starts' (long) solves: how many starts the quality
    goal would take."""
    counts = []
    for k in range(1 + max((len(r["long_runs"]) - 1 for r in records), default=0)):
        within = 0
        for r in records:
            candidates = [r["default_objective"]] if r["default_verified"] else []
            candidates += [run["objective"] for run in r["long_runs"][1:1 + k] if run["verified"]]
            within += bool(candidates) and r["reference_objective"] is not None and \
                min(candidates) <= 1.05 * r["reference_objective"]
        counts.append(within)
    return counts


if __name__ == "__main__":
    main()
