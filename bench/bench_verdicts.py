"""Verdict benchmark: how often the posture generator refuses a posture that exists.

Every problem is solved with the default options, and again, when the default does not return a
verified posture, with the planner's retry options (what a plan does before it answers no_plan:
contact_planner.core.problem.DEFAULT_RETRY_OPTIONS) and with a thorough budget: 10x the
iterations, the stall rule off, and twice the default's starts (other perturbed guesses). A
*false negative* is a problem the default refuses (any status but `solved`, or a `solved` that
fails the independent verifier) for which the thorough solve finds a posture that verifies
(tests/support/verify_posture.py); it is one *after the retry* when the retry options do not find
one either (a plan could then end no_plan wrongly). A problem none finds is counted apart:
nothing shows that it is feasible.

Problems (over 300):
  * plan postures: every posture of each scenario's expected plan, warm-started along the plan as
    the planner does (the three thesis scenarios, the table pick-up, the Panda/UR5 hand-over);
  * random guesses: every two-contact posture of S1, S2, S3 and the table pick-up (and the
    Panda/UR5 hand-over), from initial guesses drawn uniformly within the joint limits;
  * heavy sticks: the plan postures of S1 and S2 with the stick's mass raised towards the arms'
    torque limits (its inertia scaled with it).

    python bench/bench_verdicts.py [--random 30] [--seed 2] [--name verdicts] [--options JSON]

--options: options given to every default solve (e.g. '{"stall_iterations": 20}' to measure a
stop rule); the retry and thorough solves add theirs over them.

Writes bench/results/verdicts.json: per group and scenario the default's success rate, the
false-negative rate, the statuses, and the time of the default solves.
"""
import argparse
import json
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from bench_posture import random_guess, warm_start
from common import CONFIG, heavy_config, summary, write
from contact_planner.core.problem import DEFAULT_RETRY_OPTIONS
from posture_generator.core import ModelLibrary, PostureGenerator, System
from tests.support.verify_posture import verify_posture

PLANS = {
    "seed_s1_one_platform": [["C1"], ["C1", "C2"], ["C2"]],
    "seed_s2_two_platforms": [["C1"], ["C1", "C2"], ["C2"], ["C2", "C3"], ["C3"], ["C3", "C4"],
                              ["C4"]],
    "seed_s3_swapped": [["C1"], ["C1", "C4"], ["C4"]],
    "table_pickup": [["C0"], ["C0", "C1"], ["C1"], ["C1", "C2"], ["C2"]],
    "panda_ur5_box_handover": [["C1"], ["C1", "C2"], ["C2"]],
}
RANDOM_SETS = {
    "seed_s1_one_platform": [["C1", "C2"]],
    "seed_s2_two_platforms": [["C1", "C2"], ["C2", "C3"], ["C3", "C4"]],
    "seed_s3_swapped": [["C1", "C4"]],
    "table_pickup": [["C0", "C1"], ["C1", "C2"]],
    "panda_ur5_box_handover": [["C1", "C2"]],
}
HEAVY_SCENARIOS = ("seed_s1_one_platform", "seed_s2_two_platforms")
HEAVY_MASSES = (2.0, 5.0, 10.0, 15.0, 20.0, 25.0)   # kg; the stick of the scenarios weighs 1 kg
# 10x the feasibility budget, twice the default's starts, other perturbed guesses (seed)
THOROUGH = {"max_iterations": 1500, "optimization_iterations": 60, "stall_iterations": 0,
            "restarts": 12, "seed": 2, "time_limit_s": 120.0}


def solve(generator, request, config):
    started = time.perf_counter()
    result = generator.solve(request)
    elapsed = time.perf_counter() - started
    verified = result["status"] == "solved" and not verify_posture(result, [str(config)])
    return result, elapsed, verified


DEFAULT_OVERRIDES = {}   # --options


def judge(generator, request, config, record):
    """Solve with the defaults; when that gives no verified posture, solve thoroughly."""
    request = {**request, "options": {**DEFAULT_OVERRIDES, **request.get("options", {})}}
    result, elapsed, verified = solve(generator, request, config)
    record.update(status=result["status"], verified=verified, time_s=elapsed,
                  iterations=result["solver"]["iterations"], message=result.get("message", ""))
    if not verified:
        for name, options in (("retry", DEFAULT_RETRY_OPTIONS), ("thorough", THOROUGH)):
            again = {**request, "options": {**request.get("options", {}), **options}}
            deep, deep_time, deep_verified = solve(generator, again, config)
            record.update({f"{name}_status": deep["status"], f"{name}_verified": deep_verified,
                           f"{name}_time_s": deep_time})
    record["false_negative"] = (not verified) and record.get("thorough_verified", False)
    record["false_negative_after_retry"] = record["false_negative"] and not record["retry_verified"]
    return result if verified else None


def plan_problems(library, config, scenarios, group, records, label=""):
    for scenario in scenarios:
        generator = PostureGenerator(System(library.load_scenario(scenario), library))
        previous = None
        for contacts in PLANS[scenario]:
            request = {"contacts": contacts, **(warm_start(previous, contacts) if previous else {})}
            record = {"group": group, "scenario": scenario + label, "contacts": contacts}
            solved = judge(generator, request, config, record)
            records.append(record)
            previous = solved or previous
            report(record)


def random_problems(library, config, count, rng, records):
    for scenario, sets in RANDOM_SETS.items():
        system = System(library.load_scenario(scenario), library)
        generator = PostureGenerator(system)
        for contacts in sets:
            for _ in range(count):
                request = {"contacts": contacts, "initial_guess": random_guess(system, rng)}
                record = {"group": "random_guess", "scenario": scenario, "contacts": contacts}
                judge(generator, request, config, record)
                records.append(record)
            fn = sum(r["false_negative"] for r in records[-count:])
            ok = sum(r["verified"] for r in records[-count:])
            print(f"{scenario:26s} {str(contacts):14s} random x{count}: {ok} verified, "
                  f"{fn} false negatives")


def report(record):
    extra = ""
    if "thorough_status" in record:
        extra = (f" -> retry {record['retry_status']} verified={record['retry_verified']}, "
                 f"thorough {record['thorough_status']} verified={record['thorough_verified']}")
    print(f"{record['group']:12s} {record['scenario']:30s} {str(record['contacts']):16s} "
          f"{record['status']:10s} {record['time_s'] * 1000:7.1f} ms{extra}")


def figures(records):
    def group(chosen):
        refused = [r for r in chosen if not r["verified"]]
        return {"problems": len(chosen),
                "verified": sum(r["verified"] for r in chosen),
                "success_rate": sum(r["verified"] for r in chosen) / max(len(chosen), 1),
                "false_negatives": sum(r["false_negative"] for r in chosen),
                "false_negative_rate": sum(r["false_negative"] for r in chosen) / max(len(chosen), 1),
                "false_negatives_after_retry": sum(r["false_negative_after_retry"] for r in chosen),
                "refused_and_not_found_thoroughly": sum(not r["false_negative"] for r in refused),
                "statuses": dict(Counter(r["status"] for r in chosen)),
                "time_s": summary([r["time_s"] for r in chosen]),
                "iterations": summary([r["iterations"] for r in chosen])}
    out = {"all": group(records)}
    for name in sorted({r["group"] for r in records}):
        out[name] = group([r for r in records if r["group"] == name])
    out["by_scenario"] = {s: group([r for r in records if r["scenario"] == s])
                          for s in sorted({r["scenario"] for r in records})}
    out["random_guess_by_scenario"] = {
        s: group([r for r in records if r["scenario"] == s and r["group"] == "random_guess"])
        for s in RANDOM_SETS}
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--random", type=int, default=30, help="random guesses per contact set")
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--name", default="verdicts", help="result file name (bench/results/)")
    parser.add_argument("--options", default="{}", help="options of every default solve (JSON)")
    args = parser.parse_args()
    DEFAULT_OVERRIDES.update(json.loads(args.options))
    records = []
    library = ModelLibrary([CONFIG], [CONFIG / "scenarios"])
    plan_problems(library, CONFIG, PLANS, "plan_posture", records)
    random_problems(library, CONFIG, args.random, np.random.default_rng(args.seed), records)
    with tempfile.TemporaryDirectory() as scratch:
        for mass in HEAVY_MASSES:
            config = heavy_config(mass, Path(scratch))
            heavy = ModelLibrary([config], [config / "scenarios"])
            plan_problems(heavy, config, HEAVY_SCENARIOS, "heavy_stick", records, f" {mass:g} kg")
    result = figures(records)
    a = result["all"]
    print(f"{a['problems']} problems: {a['verified']} verified, {a['false_negatives']} false "
          f"negatives ({100 * a['false_negative_rate']:.1f} %), "
          f"{a['false_negatives_after_retry']} after the planner's retry, "
          f"median {a['time_s']['median'] * 1000:.0f} ms")
    write(args.name, {"command": " ".join(["python bench/bench_verdicts.py"] + sys.argv[1:]),
                      "default_overrides": DEFAULT_OVERRIDES,
                      "retry_options": DEFAULT_RETRY_OPTIONS, "thorough_options": THOROUGH,
                      "figures": result, "records": records})


if __name__ == "__main__":
    main()
