"""Robots benchmark: Talos and Baxter scenarios, postures and plans (library calls, no ROS).

Per scenario: the model's size (dofs, of which a floating base's, collision elements, the
collision pairs left to check), the postures of its plan re-solved warm-started as the planner
solves them and from random initial guesses within the joint limits (time, Ipopt iterations,
success = solved and verified by tests/support/verify_posture.py), and the plan's wall time
with each strategy, alternated (greedy, optimal, greedy, ...), each plan by a PostureGenerator
whose System is built beforehand (as a running node has it). Robustness (greedy): the plan with
the goal moved by k micrometres, k = 1..--chaos (a last-bit change, which sends the solves
along other paths, as another machine or another history of the process does), and with the
goal moved by 3 cm along +-x and +-y. Baxter's plan time is put beside
HPP-manipulation's published Baxter benchmark (HPP_BAXTER below; a different problem, see its
note).

    python bench/bench_robots.py [--runs 3] [--random 5] [--chaos 10] [--seed 1] [--scenarios ...]

Writes bench/results/robots.json.
"""
import argparse
import copy
import json
import sys
import time

import numpy as np

from bench_posture import random_guess
from common import CONFIG, summary, write
from contact_planner.core.search import plan
from contact_planner.planning_service import PlanningService
from posture_generator.core import ModelLibrary, PostureGenerator, System
from tests.support.verify_posture import verify_posture

SCENARIOS = ("talos_box_handover", "talos_lean_and_reach", "talos_one_step",
             "baxter_box_handover", "panda_ur5_box_handover")
STRATEGIES = ("greedy", "optimal")

# HPP-manipulation's Baxter benchmark, as published in github.com/humanoid-path-planner/
# hpp_benchmark, folder 2024/11-28 (commit 3952d8d, "New set of benchmarks", 2024-11-28; HPP on
# coal and Pinocchio 3.3 development branches): baxter-manipulation-boxes/benchmark and
# baxter-manipulation-boxes-spf/benchmark, 20 rounds each. Their cpuinfo file of that folder
# holds no CPU description, so the machine is unknown.
HPP_BAXTER = {
    "source": "https://github.com/humanoid-path-planner/hpp_benchmark, 2024/11-28/"
              "baxter-manipulation-boxes/benchmark and baxter-manipulation-boxes-spf/benchmark "
              "(commit 3952d8d)",
    "task": "Baxter, both grippers, swaps two boxes lying on a table (goal: each box where the "
            "other was): a manipulation RRT in the constraint graph of grasps and placements, "
            "continuous collision-free paths, path optimisation",
    "rounds": 20,
    "success_rate": 1.0,
    "average_time_per_success_s": 4.41516915,
    "average_nodes_per_success": 121.95,
    "states_path_finder": {"average_time_per_success_s": 1.57243545,
                           "average_nodes_per_success": 120.5, "success_rate": 1.0},
    "note": "not the same problem: HPP plans motions (paths between configurations) for two "
            "boxes with kinematic constraints only; this planner plans a sequence of "
            "statically balanced postures (contact forces, torque limits, no paths) for one box "
            "handed over between the grippers",
}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="plans per strategy and scenario")
    parser.add_argument("--random", type=int, default=5, help="random guesses per plan posture")
    parser.add_argument("--chaos", type=int, default=10,
                        help="plans with the goal moved by 1..N micrometres (0: none)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--scenarios", nargs="*", default=list(SCENARIOS))
    args = parser.parse_args()
    library = ModelLibrary([CONFIG], [CONFIG / "scenarios"])
    service = PlanningService([CONFIG], [CONFIG / "scenarios"])
    rng = np.random.default_rng(args.seed)
    rows = {name: scenario_figures(library, service, name, args, rng) for name in args.scenarios}
    write("robots", {"command": " ".join(["python bench/bench_robots.py"] + sys.argv[1:]),
                     "scenarios": rows, "hpp_manipulation_baxter": HPP_BAXTER})


def scenario_figures(library, service, name, args, rng):
    started = time.perf_counter()
    system = System(library.load_scenario(name), library)
    build_s = time.perf_counter() - started
    generator = PostureGenerator(system)
    # as a node that has served a few requests: its compiled model built (bench_posture's rule)
    generator.compiled_model(wait=True)
    plans = {strategy: [] for strategy in STRATEGIES}
    for run in range(args.runs):
        for strategy in STRATEGIES:
            plans[strategy].append(plan_once(service, generator, name, strategy))
            last = plans[strategy][-1]
            print(f"{name:24s} {strategy:8s} run {run}: {last['status']} {last['wall_s']:.2f} s, "
                  f"{last['postures_solved']} postures", flush=True)
    reference = next((p for p in plans["greedy"] if p["status"] == "goal_reached"), None)
    postures = posture_records(generator, system, reference, args.random, rng) if reference else []
    return {"model": model_size(system), "system_build_s": build_s,
            "plans": {s: plan_summary(runs) for s, runs in plans.items()},
            "robustness": robustness(library, service, name, args.chaos),
            "postures": posture_summary(postures), "records": postures,
            "sequence": reference["sequence"] if reference else None}


def robustness(library, service, name, chaos):
    """Greedy plans of the scenario with its goal moved: by k micrometres (k = 1..chaos), and
    by 3 cm along +-x, +-y. Counts of goal_reached."""
    def reached(offset):
        scenario = library.load_scenario(name)
        scenario["goal"]["position"] = [v + d for v, d in zip(scenario["goal"]["position"], offset)]
        generator = PostureGenerator(System(scenario, library))
        generator.compiled_model(wait=True)
        run = plan_once(service, generator, name, "greedy", system=scenario)
        return run["status"] == "goal_reached"

    last_bit = [reached((1e-6 * k, 0.0, 0.0)) for k in range(1, chaos + 1)]
    moved = [reached(offset) for offset in ((0.03, 0, 0), (-0.03, 0, 0), (0, 0.03, 0),
                                            (0, -0.03, 0))]
    print(f"{name:24s} robustness: goal moved by micrometres {sum(last_bit)}/{len(last_bit)}, "
          f"by 3 cm {sum(moved)}/{len(moved)}", flush=True)
    return {"goal_moved_by_micrometres": {"plans": len(last_bit), "goal_reached": sum(last_bit)},
            "goal_moved_by_3cm": {"plans": len(moved), "goal_reached": sum(moved)}}


def model_size(system):
    free = len(system.unactuated_dofs)
    return {"dofs": int(system.model.nv), "floating_dofs": free,
            "actuated_dofs": int(len(system.actuated_dofs)),
            "locked_joints": sum(len(e.locked_joints) for e in system.entities.values()),
            "collision_elements": len(system.geometries),
            "collision_pairs": len(system.collision_pairs([]))}


def plan_once(service, generator, name, strategy, system=None):
    """One plan of the named scenario (or of `system`, a variant of it, sent inline)."""
    class Library:
        def solve_many(self, requests):
            return [generator.solve(request) for request in requests]

    where = {"system": system} if system is not None else {"scenario": name}
    problem = service.prepare(json.dumps({**where, "strategy": strategy}))
    started = time.perf_counter()
    result = plan(problem, Library())
    wall = time.perf_counter() - started
    return {"status": result["status"], "wall_s": wall,
            "postures_solved": result["statistics"]["postures_solved"],
            "sequence": [p["contacts"] for p in result["postures"]],
            "results": [p["result"] for p in result["postures"]]}


def plan_summary(runs):
    reached = [r for r in runs if r["status"] == "goal_reached"]
    return {"runs": len(runs), "goal_reached": len(reached),
            "wall_s": summary([r["wall_s"] for r in reached]),
            "postures_solved": summary([r["postures_solved"] for r in reached]),
            "sequences": sorted({json.dumps(r["sequence"]) for r in runs})}


def posture_records(generator, system, reference, random_count, rng):
    """Each posture of the reference plan: warm-started from the plan's previous posture (as
    the planner sends it), then from random guesses with the contacts the task fixes
    (initial_locations) at their places."""
    fixed_by_task = system.scenario.get("initial_locations") or {}
    records, previous = [], None
    for index, planned in enumerate(reference["results"]):
        contacts = planned["contact_ids"]
        if previous is None:
            warm = {"fixed_locations": {c: fixed_by_task[c] for c in contacts if c in fixed_by_task}}
        else:
            warm = {"initial_guess": {n: {"joints": e["joints"], "base": e["base"]}
                                      for n, e in previous["entities"].items()},
                    "fixed_locations": {c["id"]: c["location"] for c in previous["contacts"]
                                        if c["id"] in contacts}}
        records.append(solve_record(generator, {"contacts": contacts, **warm}, index, "plan"))
        for _ in range(random_count):
            request = {"contacts": contacts, "initial_guess": random_guess(system, rng),
                       "fixed_locations": {c: fixed_by_task[c] for c in contacts
                                           if c in fixed_by_task}}
            records.append(solve_record(generator, request, index, "random"))
        print(f"  posture {index} {contacts}: plan {records[-1 - random_count]['status']}, "
              f"random {sum(r['verified'] for r in records[-random_count:])}/{random_count} "
              "verified" if random_count else "", flush=True)
        previous = planned
    return records


def solve_record(generator, request, index, start):
    started = time.perf_counter()
    result = generator.solve(copy.deepcopy(request))
    elapsed = time.perf_counter() - started
    verified = result["status"] == "solved" and not verify_posture(result, [str(CONFIG)])
    return {"posture": index, "contacts": result["contact_ids"], "start": start,
            "status": result["status"], "verified": verified, "time_s": elapsed,
            "iterations": result["solver"]["iterations"],
            "collision_pairs_constrained": result["solver"]["collision_pairs_constrained"]}


def posture_summary(records):
    def group(start):
        chosen = [r for r in records if r["start"] == start]
        return {"problems": len(chosen),
                "success_rate": sum(r["verified"] for r in chosen) / max(len(chosen), 1),
                "time_s": summary([r["time_s"] for r in chosen]),
                "iterations": summary([r["iterations"] for r in chosen]),
                "collision_pairs_constrained": summary(
                    [r["collision_pairs_constrained"] for r in chosen]),
                "statuses": {s: sum(r["status"] == s for r in chosen)
                             for s in sorted({r["status"] for r in chosen})}}
    return {"plan_postures": group("plan"), "random_guesses": group("random")}


if __name__ == "__main__":
    main()
