"""Screen a change of the solve strategy on 188 postures: iterations and objectives, both ways.

Before a strategy change is measured properly (bench_posture_ab.py, bench_posture_quality.py),
this tells in a few minutes whether it takes fewer Ipopt iterations without worse postures.
Problems: bench_posture's 133 (the seed plans' postures warm-started along the plan, and the
one-platform random guesses), the 24 heavy-stick plan postures of `bench_posture.py --heavy`,
and the postures that chain(8)'s greedy plan (config/scenario_families.py) solves with Ipopt,
recorded from a plan made with the default strategy so that both sides solve the same requests.
Each problem is solved with the default strategy, then with the variant; every result is
re-verified (tests/support/verify_posture.py). Figures per group ("seed 133", "heavy",
"chain8"): verified counts, Ipopt iterations (all, and in restoration), objective-phase runs
that ended at their budget, and objectives worse / better than the default's by more than 5 %.
Iterations and objectives repeat from run to run (the default's: 14825, 10084 and 5968
iterations on 2026-12-24, as in issue 14's screens). The plan postures' warm starts are the
default's solves, so a variant is scored on the default's requests: the monotone variant below
took 16104 iterations on the 133 here, 16202 where its own solves warm-started the plans. The
times are a screen's, not a benchmark's (bench_posture_ab.py alternates trees).

The variant: `--newton JSON` updates strategy.NEWTON (the objective phase's Ipopt options),
`--quasi-newton JSON` strategy.QUASI_NEWTON (the feasibility phase's), `--strategy JSON` sets
module constants of posture_generator/core/strategy.py (e.g. {"WARM_START": false}).

    python bench/bench_strategy_screen.py --newton '{"mu_strategy": "monotone", "mu_init": 1e-5}' \
        --name screen_monotone

Writes bench/results/<name>.json (default strategy_screen.json).
"""
import argparse
import contextlib
import copy
import json
import statistics
import sys
import tempfile
from pathlib import Path

from common import CONFIG, write
from bench_posture import PLANS, generator_of, heavy_libraries, run_one
from bench_posture_quality import problems   # bench_posture's 133, in its order
from contact_planner.core.search import plan
from contact_planner.planning_service import PlanningService
from posture_generator.core import ModelLibrary, PostureGenerator, System
from posture_generator.core import strategy
from posture_generator.core.nlp import PostureNLP

sys.path.insert(0, str(CONFIG))
import scenario_families  # noqa: E402

WORSE = 1.05   # an objective this much above the other side's counts as worse


class Counters:
    """Restoration iterations and objective-phase runs at their budget, of the solves since
    reset(): PostureNLP.intermediate and SolveStrategy._run_ipopt, wrapped once."""

    def __init__(self):
        self.reset()
        intermediate, run_ipopt = PostureNLP.intermediate, strategy.SolveStrategy._run_ipopt
        counters = self

        def counted_intermediate(nlp, alg_mod, *args):
            counters.restoration += alg_mod == 1   # Ipopt's alg_mod 1: restoration phase
            return intermediate(nlp, alg_mod, *args)

        def counted_run(solver, nlp, x0, max_iterations, options, time_limit, phase, duals=None):
            x, info = run_ipopt(solver, nlp, x0, max_iterations, options, time_limit, phase, duals)
            counters.at_budget += phase == "objective" and nlp.iterations >= max_iterations
            return x, info
        PostureNLP.intermediate = counted_intermediate
        strategy.SolveStrategy._run_ipopt = counted_run

    def reset(self):
        self.restoration = self.at_budget = 0


@contextlib.contextmanager
def variant(newton, quasi_newton, constants):
    """The strategy with the variant's options and constants, restored afterwards."""
    for name in constants:
        if not hasattr(strategy, name):
            raise SystemExit(f"strategy has no constant {name!r}")
    saved = (dict(strategy.NEWTON), dict(strategy.QUASI_NEWTON),
             {name: getattr(strategy, name) for name in constants})
    strategy.NEWTON.update(newton)
    strategy.QUASI_NEWTON.update(quasi_newton)
    for name, value in constants.items():
        setattr(strategy, name, value)
    try:
        yield
    finally:
        strategy.NEWTON.clear()
        strategy.NEWTON.update(saved[0])
        strategy.QUASI_NEWTON.clear()
        strategy.QUASI_NEWTON.update(saved[1])
        for name, value in saved[2].items():
            setattr(strategy, name, value)


def seed_problems(library):
    """("seed 133", label, generator, request, model dirs) for bench_posture's problems."""
    generators = {}
    for scenario, contacts, start, request in problems(library, 40, 1):
        generator = generators.get(scenario) or generators.setdefault(
            scenario, generator_of(library, scenario))
        yield "seed 133", f"{scenario} {contacts} {start}", generator, request, (CONFIG,)


def heavy_problems(into):
    """The heavy-stick plan postures, warm-started along the plan with the default strategy."""
    for (scenario, mass), (library, dirs) in heavy_libraries(into).items():
        generator = generator_of(library, scenario)
        for _, contacts, _, request in problems(library, 0, 1, {scenario: PLANS[scenario]}):
            yield "heavy", f"{scenario} {mass:g} kg {contacts}", generator, request, dirs


def chain_problems(k=8):
    """The postures chain(k)'s greedy plan (no motions) solves with Ipopt, as it asked them."""
    library = ModelLibrary([CONFIG], [CONFIG / "scenarios"])
    scenario = scenario_families.chain(k)
    generator = PostureGenerator(System(scenario, library))
    generator.compiled_model(wait=True)
    asked = []

    class Recording:
        def solve_many(self, requests):
            results = [generator.solve(copy.deepcopy(request)) for request in requests]
            asked.extend(zip(requests, results))
            return results
    service = PlanningService([CONFIG], [CONFIG / "scenarios"])
    plan(service.prepare(json.dumps({"system": scenario, "strategy": "greedy", "motions": False})),
         Recording())
    for request, result in asked:
        if result["status"] != "unreachable":   # refused by the reach bounds, no Ipopt run
            contacts = [c if isinstance(c, str) else c.get("id") for c in request["contacts"]]
            yield f"chain{k}", f"chain({k}) {contacts}", generator, request, (CONFIG,)


def solve(counters, generator, request, dirs):
    counters.reset()
    result, elapsed, verified = run_one(generator, copy.deepcopy(request), dirs)
    return {"status": result["status"], "verified": bool(verified), "time_s": elapsed,
            "iterations": result["solver"]["iterations"], "objective": result["objective"]["total"],
            "restoration_iterations": counters.restoration, "objective_runs_at_budget": counters.at_budget}


def group_figures(records):
    figures = {}
    for group in dict.fromkeys(r["group"] for r in records):
        rows = [r for r in records if r["group"] == group]
        ratios = [r["variant"]["objective"] / r["default"]["objective"] for r in rows
                  if r["default"]["verified"] and r["variant"]["verified"] and r["default"]["objective"] > 0]
        side = {s: {"verified": sum(r[s]["verified"] for r in rows),
                    "iterations": sum(r[s]["iterations"] for r in rows),
                    "restoration_iterations": sum(r[s]["restoration_iterations"] for r in rows),
                    "objective_runs_at_budget": sum(r[s]["objective_runs_at_budget"] for r in rows),
                    "time_median_s": statistics.median(r[s]["time_s"] for r in rows)}
                for s in ("default", "variant")}
        figures[group] = {"problems": len(rows), **side,
                          "objectives_worse": sorted((q for q in ratios if q > WORSE), reverse=True),
                          "objectives_better": sorted(q for q in ratios if q < 1 / WORSE)}
    return figures


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--newton", type=json.loads, default={}, help="strategy.NEWTON updates")
    parser.add_argument("--quasi-newton", type=json.loads, default={},
                        help="strategy.QUASI_NEWTON updates")
    parser.add_argument("--strategy", type=json.loads, default={},
                        help="strategy module constants")
    parser.add_argument("--name", default="strategy_screen")
    args = parser.parse_args()
    counters = Counters()
    library = ModelLibrary([CONFIG], [CONFIG / "scenarios"])
    records = []
    with tempfile.TemporaryDirectory() as heavy_dir:
        # the problems first, all with the default strategy (the warm starts and the chain's
        # requests come from its solves), then each solved by both sides
        todo = [*seed_problems(library), *heavy_problems(Path(heavy_dir)), *chain_problems()]
        for group, label, generator, request, dirs in todo:
            default = solve(counters, generator, request, dirs)
            with variant(args.newton, args.quasi_newton, args.strategy):
                changed = solve(counters, generator, request, dirs)
            records.append({"group": group, "problem": label, "default": default, "variant": changed})
            print(f"{label:64s} its {default['iterations']:4d} -> {changed['iterations']:4d}  "
                  f"objective x{changed['objective'] / max(default['objective'], 1e-12):.3f}", flush=True)
    figures = group_figures(records)
    for group, f in figures.items():
        print(f"{group:9s} verified {f['default']['verified']}->{f['variant']['verified']} of "
              f"{f['problems']}, iterations {f['default']['iterations']}->{f['variant']['iterations']}"
              f" (restoration {f['default']['restoration_iterations']}->"
              f"{f['variant']['restoration_iterations']}), objectives worse "
              f"{len(f['objectives_worse'])}, better {len(f['objectives_better'])}")
    write(args.name, {"command": " ".join(["python bench/bench_strategy_screen.py"] + sys.argv[1:]),
                      "variant": {"newton": args.newton, "quasi_newton": args.quasi_newton,
                                  "strategy": args.strategy},
                      "figures": figures, "records": records})


if __name__ == "__main__":
    main()
