"""Posture generator benchmark: solve time and success rate of the library.

Problems: every posture of the three seed scenarios' expected plans from the scenario's initial
guess (warm-started along the plan, as the planner does), and the one-platform problems from
random initial guesses within the joint limits. Each solved posture is re-verified independently
(tests/support/verify_posture.py); a posture counts as a success only if it verifies.

    python bench/bench_posture.py [--random 40] [--seed 1] [--hessian default limited-memory exact]
                                  [--heavy]

--heavy adds the plan postures of S1 with a 20 kg stick and of S2 with 10, 20 and 25 kg (24
problems, near the arms' torque limits; `start` "heavy <mass> kg"), verified against their own
models.

Each problem is solved with each Hessian mode: `default` sends no options.hessian (the
strategy's choice per phase: quasi-Newton for feasibility, exact Newton for the objective),
`limited-memory` and `exact` set it for both phases; the top-level figures are the first mode's,
`by_hessian` has all.

Each solve's time is also split into our NLP callbacks (`callbacks_s`) and the rest of Ipopt's
runs (`ipopt_s`: Ipopt itself, MUMPS, BLAS); the remainder is the generator's own work around
them (collision pairs, the result).

Writes bench/results/posture_generator.json. The ROS round trip is measured by
bench/bench_posture_service.py.
"""
import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import CONFIG, PACKAGES, ROOT, heavy_config, summary, write
from posture_generator.core import ModelLibrary, PostureGenerator, System
from posture_generator.core.nlp import PostureNLP
from tests.support.verify_posture import verify_posture

PLANS = {
    "seed_s1_one_platform": [["C1"], ["C1", "C2"], ["C2"]],
    "seed_s2_two_platforms": [["C1"], ["C1", "C2"], ["C2"], ["C2", "C3"], ["C3"], ["C3", "C4"], ["C4"]],
    "seed_s3_swapped": [["C1"], ["C1", "C4"], ["C4"]],
}
RANDOM_SETS = [["C1"], ["C1", "C2"], ["C2"]]
# --heavy: the plans of S1 and S2 with sticks near the arms' torque limits (bench_verdicts'
# heavy sticks), where the objective phase's Newton steps have wandered
HEAVY = [("seed_s1_one_platform", 20.0), ("seed_s2_two_platforms", 10.0),
         ("seed_s2_two_platforms", 20.0), ("seed_s2_two_platforms", 25.0)]
HESSIANS = ("default", "limited-memory", "exact")   # options.hessian ("default": not set)


def hessian_options(hessian):
    return {} if hessian == "default" else {"hessian": hessian}


def warm_start(previous, contacts):
    return {"initial_guess": {name: {"joints": e["joints"], "base": e["base"]}
                              for name, e in previous["entities"].items()},
            "fixed_locations": {c["id"]: c["location"] for c in previous["contacts"]
                                if c["id"] in contacts}}


class TimeSplit:
    """Where a solve's time goes: our NLP callbacks (Python), and the rest of Ipopt's runs
    (Ipopt itself, MUMPS, BLAS, cyipopt). Wraps the class methods while the benchmark runs."""

    CALLBACKS = ("objective", "gradient", "constraints", "jacobian", "hessian", "intermediate")

    def __init__(self):
        self.callbacks_s = self.ipopt_runs_s = 0.0
        for name in self.CALLBACKS:
            setattr(PostureNLP, name, self._timed(getattr(PostureNLP, name), "callbacks_s"))
        try:   # where the Ipopt runs are: strategy.py, or generator.py in older checkouts
            from posture_generator.core.strategy import SolveStrategy as runner
        except ImportError:
            runner = PostureGenerator
        runner._run_ipopt = self._timed(runner._run_ipopt, "ipopt_runs_s")

    def _timed(self, method, total):
        def timed(*args, **kwargs):
            started = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                setattr(self, total, getattr(self, total) + time.perf_counter() - started)
        return timed

    def reset(self):
        self.callbacks_s = self.ipopt_runs_s = 0.0
        self.last = {}


SPLIT = None   # main() installs a TimeSplit; other importers get the plain classes


def generator_of(library, scenario):
    """The scenario's generator, its compiled model built first (this checkout's generator
    offers one; an older checkout's has none: bench_posture_ab runs both with this file)."""
    generator = PostureGenerator(System(library.load_scenario(scenario), library))
    if hasattr(generator, "compiled_model"):
        generator.compiled_model(wait=True)
    return generator


def run_one(generator, request, model_dirs=(CONFIG,)):
    if SPLIT is not None:
        SPLIT.reset()
    started = time.perf_counter()
    result = generator.solve(request)
    elapsed = time.perf_counter() - started
    if SPLIT is not None:
        SPLIT.last = {"callbacks_s": SPLIT.callbacks_s,
                      "ipopt_s": SPLIT.ipopt_runs_s - SPLIT.callbacks_s}
    # Another checkout's results (bench_posture_ab's base) are checked for their physics only:
    # today's result schema has fields older results lack (`message`).
    verified = result["status"] == "solved" and not verify_posture(
        result, [str(d) for d in model_dirs], check_schema=PACKAGES.resolve() == ROOT)
    return result, elapsed, verified


def random_guess(system, rng):
    model, guess = system.model, {}
    for name, entity in system.entities.items():
        if entity.actuated_joints:
            guess[name] = {"joints": {
                joint: float(rng.uniform(model.lowerPositionLimit[model.joints[j].idx_q],
                                         model.upperPositionLimit[model.joints[j].idx_q]))
                for joint, j in entity.actuated_joints}}
    return guess


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--random", type=int, default=40, help="random-guess problems per set")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--hessian", nargs="*", default=list(HESSIANS),
                        help="Hessian modes to measure (the first is the default mode's figures)")
    parser.add_argument("--name", default="posture_generator", help="result file name (bench/results/)")
    parser.add_argument("--heavy", action="store_true",
                        help="also the plan postures of S1 and S2 with heavy sticks (HEAVY)")
    args = parser.parse_args()
    global SPLIT
    SPLIT = TimeSplit()
    library = ModelLibrary([CONFIG], [CONFIG / "scenarios"])
    records = []
    heavy = heavy_libraries(Path(tempfile.mkdtemp())) if args.heavy else {}
    for hessian in args.hessian:
        records += plan_problems(library, hessian) + random_problems(library, hessian, args)
        for (scenario, mass), (heavy_library, dirs) in heavy.items():
            records += plan_problems(heavy_library, hessian, {scenario: PLANS[scenario]},
                                     f"heavy {mass:g} kg", dirs)
    by_mode = {mode: figures([r for r in records if r["hessian"] == mode]) for mode in args.hessian}
    write(args.name, {"command": " ".join(["python bench/bench_posture.py"] + sys.argv[1:]),
                                "figures": by_mode[args.hessian[0]], "by_hessian": by_mode,
                                "records": records})


def plan_problems(library, hessian, plans=PLANS, start="plan", model_dirs=(CONFIG,)):
    """Every posture of the expected plans, warm-started along the plan as the planner does."""
    records = []
    for scenario, plan in plans.items():
        generator = generator_of(library, scenario)
        previous = None
        for contacts in plan:
            request = {"contacts": contacts, "options": hessian_options(hessian),
                       **(warm_start(previous, contacts) if previous else {})}
            result, elapsed, verified = run_one(generator, request, model_dirs)
            records.append(record(scenario, contacts, start, hessian, result, elapsed, verified))
            previous = result if result["status"] == "solved" else previous
            print(f"{hessian:14s} {scenario:24s} {str(contacts):18s} {start:12s} "
                  f"{result['status']:10s} {elapsed*1000:7.1f} ms")
    return records


def heavy_libraries(into: Path) -> dict:
    """(scenario, mass) -> (ModelLibrary of a config/ copy with that stick, its model dirs)."""
    configs = {mass: heavy_config(mass, into) for mass in sorted({m for _, m in HEAVY})}
    return {(scenario, mass): (ModelLibrary([configs[mass], CONFIG], [configs[mass] / "scenarios"]),
                               (configs[mass], CONFIG))
            for scenario, mass in HEAVY}


def random_problems(library, hessian, args):
    """The one-platform contact sets from random initial guesses within the joint limits."""
    records = []
    rng = np.random.default_rng(args.seed)   # the same guesses for every mode
    scenario = "seed_s1_one_platform"
    generator = generator_of(library, scenario)
    system = generator.system
    for contacts in RANDOM_SETS:
        for _ in range(args.random):
            request = {"contacts": contacts, "initial_guess": random_guess(system, rng),
                       "options": hessian_options(hessian)}
            result, elapsed, verified = run_one(generator, request)
            records.append(record(scenario, contacts, "random", hessian, result, elapsed, verified))
        print(f"{hessian:14s} {scenario:24s} {str(contacts):18s} random x{args.random} done")
    return records


def record(scenario, contacts, start, hessian, result, elapsed, verified):
    return {"scenario": scenario, "contacts": contacts, "start": start, "hessian": hessian,
            "status": result["status"], "verified": verified, "time_s": elapsed,
            **(SPLIT.last if SPLIT is not None else {}),   # the split of the solve just run
            "iterations": result["solver"]["iterations"], "objective": result["objective"]["total"]}


def figures(records):
    def group(predicate):
        chosen = [r for r in records if predicate(r)]
        return {"problems": len(chosen),
                "success_rate": sum(r["verified"] for r in chosen) / max(len(chosen), 1),
                "time_s": summary([r["time_s"] for r in chosen]),
                # of which in our NLP callbacks, and in Ipopt's runs outside them
                "callbacks_s": summary([r.get("callbacks_s", 0.0) for r in chosen]),
                "ipopt_s": summary([r.get("ipopt_s", 0.0) for r in chosen]),
                "objective": summary([r["objective"] for r in chosen if r["verified"]]),
                "iterations": summary([r["iterations"] for r in chosen])}
    return {
        "all": group(lambda r: True),
        "plan_postures": group(lambda r: r["start"] == "plan"),
        "heavy_sticks": group(lambda r: r["start"].startswith("heavy")),
        "random_guesses": group(lambda r: r["start"] == "random"),
        "one_platform_two_contacts": group(
            lambda r: r["scenario"] == "seed_s1_one_platform" and len(r["contacts"]) == 2),
        "one_platform_two_contacts_random": group(
            lambda r: r["scenario"] == "seed_s1_one_platform" and len(r["contacts"]) == 2
            and r["start"] == "random"),
    }


if __name__ == "__main__":
    main()
