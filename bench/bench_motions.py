"""Motions: time per transition (direct against sampling), the fraction found directly, where
the motions' time goes, and what motions add to a plan's time.

Each scenario is planned (greedy, or --strategy optimal; library calls: the planner core over
the posture service core, as the node runs them, no ROS) with motions and without, in turns
(A, B, A, B ...: this VM's speed drifts, bench/common.py), in fresh processes (OMPL's seed is
fixed per process).
For every motion of the plans with motions (the plan's transitions, and the children the
search solved but did not keep): its method, the time to compute it, its duration and
waypoints, and its profile (the motion JSON's `profile`: seconds per stage -- each direct
attempt, the sampling search, shortcut and rebuild -- and per part -- projection, push off
near pairs, force checks, collision checks at and between waypoints, OMPL's work -- and the
force LPs solved). Goal (issue 16): motions add at most 50 % to a plan's time; 100 % of the
thesis scenarios' transitions are found.

    python bench/bench_motions.py [--scenarios s1,s2,...] [--runs 3] [--strategy greedy]
        [--generators 2]                   # generator processes (0: in the plan's process)
        [--tree DIR]                       # the checkout to measure (default: this one)
        [--tree-b DIR] [--motion-options-b JSON] [--name motions_ab]

The posture generators are warm processes of their own (models built, OMPL imported, as a
generator node is after its first plan), as many as --generators, dispatched as the node's
posture client does (one request in flight per generator, a motion request to the generator
that solved the child it repeats); with two, an entered child's motion is planned beside its
children's postures (run.py, SearchRun.enter_expanding). --generators 0: the service core in
the plan's process, cold (its first request builds the models), as this benchmark measured
before 2026-12-24.

With --tree-b or --motion-options-b, a third variant (B: another checkout, or other
motion_options) is planned with motions in the same turns, and its plan time is compared with
A's (ratio of medians).

Writes bench/results/motions.json (or <name>.json).
"""
import argparse
import json
import re
import subprocess
import sys
from collections import defaultdict

from common import CONFIG, ROOT, commit_of, summary, write

SCENARIOS = ["seed_s1_one_platform", "seed_s2_two_platforms", "seed_s3_swapped",
             "panda_ur5_box_handover"]

CHILD = r"""
import json, sys, time
root, config, scenario, motions, motion_options, strategy, generators = sys.argv[1:8]
for package in ("posture_generator_node", "contact_planner_node"):
    sys.path.insert(0, f"{root}/{package}")
from posture_generator.service_core import PostureService
from contact_planner.planning_service import PlanningService
from contact_planner.core.search import plan

solved = []

class Solver:
    # the posture service core in this process, cold: its first request builds the models
    def __init__(self):
        self.service = PostureService([config], [f"{config}/scenarios"])

    def solve_many(self, requests):
        out = []
        for request in requests:
            ok, code, message, text = self.service.handle(json.dumps(request))
            assert ok, (code, message)
            out.append(json.loads(text))
            solved.append((request, out[-1]))
        return out

if int(generators):
    import multiprocessing as mp
    from collections import deque
    from multiprocessing.connection import wait
    from contact_planner.core.solver_interface import repeated_request_id

    def generator(conn):
        service = PostureService([config], [f"{config}/scenarios"])
        # warm, as a generator node is after its first plan: models built, OMPL imported
        system = service._generator_for({"scenario": scenario, "contacts": []}).system
        service._motion_planner(system)
        from ompl import base, geometric  # noqa: F401
        conn.send("ready")
        while True:
            ok, code, message, text = service.handle(conn.recv())
            assert ok, (code, message)
            conn.send(text)

    class Solver:
        # N posture service cores in processes of their own, warm, dispatched as the node's
        # posture client does with one request in flight per generator: the next request to
        # the free generator used longest ago, a motion request to the one that solved the
        # request it repeats if that one is free; abandon_if as the client's (an abandoned
        # request keeps its generator busy until it answers, its answer ignored)
        def __init__(self):
            context = mp.get_context("fork")
            self.conns = []
            for _ in range(int(generators)):
                mine, theirs = context.Pipe()
                context.Process(target=generator, args=(theirs,), daemon=True).start()
                self.conns.append(mine)
            for conn in self.conns:
                assert conn.recv() == "ready"
            self.solved_at, self.batch = {}, 0
            self.free, self.busy = list(range(len(self.conns))), {}  # worker -> (batch, index)

        def concurrency(self):
            return len(self.conns)

        def solve_many(self, requests, abandon_if=None):
            self.batch += 1
            results, pending = [None] * len(requests), deque(range(len(requests)))
            while pending or any(b == self.batch for b, _ in self.busy.values()):
                while pending and self.free:
                    index = pending.popleft()
                    preferred = self.solved_at.get(
                        repeated_request_id(requests[index]["request_id"]))
                    worker = preferred if preferred in self.free else self.free[0]
                    self.free.remove(worker)
                    self.busy[worker] = (self.batch, index)
                    self.conns[worker].send(json.dumps(requests[index]))
                for conn in wait([self.conns[w] for w in self.busy]):
                    worker = self.conns.index(conn)
                    batch, index = self.busy.pop(worker)
                    text = conn.recv()
                    self.free.append(worker)
                    if batch != self.batch:
                        continue   # an abandoned request's answer
                    results[index] = json.loads(text)
                    self.solved_at[requests[index]["request_id"]] = worker
                    if index == 0 and abandon_if is not None and abandon_if(results[0]):
                        pending.clear()
                        self.batch += 1   # the others' answers are ignored
                        break
            solved.extend((q, r) for q, r in zip(requests, results) if r is not None)
            return results

solver = Solver()
planning = PlanningService([config], [f"{config}/scenarios"])
request = {"scenario": scenario, "strategy": strategy, "motions": motions == "1"}
if json.loads(motion_options):
    request["motion_options"] = json.loads(motion_options)
problem = planning.prepare(json.dumps(request))
started = time.perf_counter()
result = plan(problem, solver)
wall = time.perf_counter() - started
kept = {id(p["result"]) for p in result["postures"]}
motions = []
posture_s = 0.0
for request, answer in solved:
    if not request["request_id"].endswith("/motion"):  # (lazy motions: a solved posture again)
        posture_s += answer.get("solver", {}).get("time_s", 0.0)
    m = answer.get("motion")
    if m is None:
        continue
    parent = sorted(c["id"] for c in request["motion"]["from"]["contacts"])
    motions.append({"from": parent, "to": request["contacts"], "in_plan": id(answer) in kept,
                    "status": m["status"], "method": m["method"],
                    "compute_s": m["compute_time_s"], "duration_s": m.get("duration_s"),
                    "waypoints": len(m.get("waypoints") or []),
                    "attempts": [a["message"] for a in m["attempts"]],
                    "profile": m.get("profile")})
print(json.dumps({"wall_s": wall, "status": result["status"], "posture_solve_s": posture_s,
                  "sequence": [p["contacts"] for p in result["postures"]],
                  "postures_solved": result["statistics"]["postures_solved"],
                  "motions_not_found": result["statistics"].get("motions_not_found", 0),
                  "speculative_solves": result["statistics"].get("speculative_solves", 0),
                  "solver_calls": result["statistics"]["solver_calls"],
                  "motions": motions}))
"""


def plan_once(tree: str, scenario: str, motions: bool, motion_options: dict,
              strategy: str = "greedy", generators: int = 0) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, tree, str(CONFIG), scenario,
                          "1" if motions else "0", json.dumps(motion_options), strategy,
                          str(generators)],
                         capture_output=True, text=True, cwd=ROOT)
    if out.returncode:
        sys.exit(f"{scenario}: the planning process failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def profile_totals(runs) -> dict:
    """Per stage and part (and count), the median over the runs of the plan's total: where a
    plan's motion time went."""
    totals = {"stages": defaultdict(list), "parts": defaultdict(list),
              "counts": defaultdict(list)}
    for run in runs:
        per_run = {key: defaultdict(float) for key in totals}
        for motion in run["motions"]:
            for key in totals:
                for name, value in ((motion.get("profile") or {}).get(key) or {}).items():
                    # "direct 2" and "sampling 1: search" are counted under their kind
                    kind = re.sub(r" \d+", "", name) if key == "stages" else name
                    per_run[key][kind] += value
        for key in totals:
            for name, value in per_run[key].items():
                totals[key][name].append(value)
    return {key: {name: sorted(values)[len(values) // 2] for name, values in sorted(d.items())}
            for key, d in totals.items()}


def scenario_figures(runs: dict, with_key: str) -> dict:
    motions = [m for r in runs[with_key] for m in r["motions"]]
    planned = [m for m in motions if m["in_plan"]]
    direct = [m["compute_s"] for m in planned if m["method"] == "direct"]
    sampling = [m["compute_s"] for m in planned if m["method"] == "sampling"]
    with_s = summary([r["wall_s"] for r in runs[with_key]])
    without_s = summary([r["wall_s"] for r in runs["without"]])
    motion_s = [sum(m["compute_s"] for m in r["motions"]) for r in runs[with_key]]
    return {
        "plan_with_motions_s": with_s, "plan_without_motions_s": without_s,
        "added_by_motions": with_s["median"] / without_s["median"] - 1.0,
        "motion_compute_per_plan_s": summary(motion_s),
        "goal_reached_with_motions": sum(r["status"] == "goal_reached" for r in runs[with_key]),
        "transitions": len(planned),
        "found": sum(m["status"] == "found" for m in planned),
        "found_directly": len(direct),
        "fraction_direct": len(direct) / len(planned) if planned else None,
        "motions_outside_the_plan": len(motions) - len(planned),
        "direct_s": summary(direct), "sampling_s": summary(sampling),
        "motion_duration_s": summary([m["duration_s"] for m in planned if m["duration_s"]]),
        "profile_per_plan_s": profile_totals(runs[with_key]),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default=",".join(SCENARIOS))
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--tree", default=str(ROOT), help="checkout to measure")
    parser.add_argument("--tree-b", help="another checkout, planned with motions in turns")
    parser.add_argument("--motion-options-b", help="motion_options (JSON) of variant B")
    parser.add_argument("--strategy", default="greedy", choices=("greedy", "optimal"))
    parser.add_argument("--generators", type=int, default=2,
                        help="posture generators, each a warm process of its own (default 2, as "
                             "the launch file and the demo start; 0: the service core in the "
                             "plan's process, cold)")
    parser.add_argument("--name", default="motions")
    parser.add_argument("--verbose", action="store_true",
                        help="print every motion's method, time and failed attempts")
    args = parser.parse_args()
    variants = {"with": (args.tree, True, {}), "without": (args.tree, False, {})}
    if args.tree_b or args.motion_options_b:
        variants["with_b"] = (args.tree_b or args.tree, True,
                              json.loads(args.motion_options_b or "{}"))
    figures = {}
    for scenario in args.scenarios.split(","):
        runs = {key: [] for key in variants}
        for _ in range(args.runs):
            for key, (tree, motions, options) in variants.items():
                runs[key].append(plan_once(tree, scenario, motions, options, args.strategy,
                                           args.generators))
                last = runs[key][-1]
                print(f"{scenario} {key:7}: {last['wall_s']:.2f} s, {last['status']}, "
                      f"{last['postures_solved']} postures, "
                      f"{last['motions_not_found']} refused for their motion")
                if args.verbose and motions:
                    for m in last["motions"]:
                        print(f"    {'plan ' if m['in_plan'] else 'aside'} {m['from']} -> "
                              f"{m['to']}: {m['status']} {m['method']} {m['compute_s']:.3f} s, "
                              f"{m['waypoints']} waypoints")
                        for message in m["attempts"]:
                            print(f"        {message[:300]}")
        figures[scenario] = scenario_figures(runs, "with")
        if "with_b" in runs:
            b = figures[scenario]["b"] = scenario_figures(runs, "with_b")
            figures[scenario]["b_over_a_plan_time"] = (b["plan_with_motions_s"]["median"]
                                                       / figures[scenario]["plan_with_motions_s"]
                                                       ["median"])
        figures[scenario]["runs"] = runs
        f = figures[scenario]
        print(f"{scenario}: +{100 * f['added_by_motions']:.0f} % plan time with motions; "
              f"{f['found']}/{f['transitions']} found, {f['found_directly']} directly; "
              f"direct {f['direct_s'].get('median', float('nan')):.2f} s, sampling "
              f"{f['sampling_s'].get('median', float('nan')):.2f} s (medians)"
              + (f"; B/A plan time {f['b_over_a_plan_time']:.3f}" if "b" in f else ""))
    write(args.name, {"command": " ".join(["python bench/bench_motions.py"] + sys.argv[1:]),
                      "trees": {"a": {"path": args.tree, "commit": commit_of(args.tree)},
                                **({"b": {"path": args.tree_b, "commit": commit_of(args.tree_b)}}
                                   if args.tree_b else {})},
                      "figures": figures})


if __name__ == "__main__":
    main()
