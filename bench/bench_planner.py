"""Planning benchmark: both nodes in their own processes, an rclpy client calling the planner.

For each seed scenario and strategy, plans `--runs` times end to end and records the client's
wall time, postures solved per second and the peak resident memory (VmHWM) of each node. The
runs' requests differ by a millisecond of their posture time limit, so that no run is answered
from the generators' result caches (`result_cache_size`) filled by the runs before it.

    python bench/bench_planner.py [--runs 5] [--generators 1] [--no-motions]
        [--scenarios s1 s2 ...] [--strategies greedy optimal]

Writes bench/results/planner.json (planner_<n>gen.json with --generators n > 1; _no_motions
with --no-motions; _<scenarios> when --scenarios or --strategies is given).
"""
import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from common import summary, write
from tests.support.ros_harness import (RosClient, contact_planner_process, posture_generator_process,
                                       started)

SCENARIOS = ("seed_s1_one_platform", "seed_s2_two_platforms", "seed_s3_swapped")
STRATEGIES = ("greedy", "optimal")


def peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--generators", type=int, default=1)
    parser.add_argument("--scenarios", nargs="*", default=list(SCENARIOS))
    parser.add_argument("--strategies", nargs="*", default=list(STRATEGIES))
    parser.add_argument("--no-motions", action="store_true",
                        help='plan postures only ("motions": false)')
    args = parser.parse_args()
    from contact_planning_interfaces.srv import PlanContacts, SolvePosture

    log_dir = Path(tempfile.mkdtemp(prefix="bench_planner_"))
    client = RosClient("bench_planner_client")
    generators = [posture_generator_process(log_dir, name=f"posture_generator_{i}" if i else
                                            "posture_generator") for i in range(args.generators)]
    planner = contact_planner_process(log_dir)
    services = [(SolvePosture, f"/{g.name}/solve_posture") for g in generators]
    services.append((PlanContacts, "/contact_planner/plan_contacts"))
    processes = started(generators + [planner], client, services)
    rows = {}
    try:
        for scenario in args.scenarios:
            for strategy in args.strategies:
                times, rates, sequences = [], [], set()
                for run in range(args.runs):
                    request = {"scenario": scenario, "strategy": strategy,
                               "request_id": f"bench-{scenario}-{strategy}-{run}"}
                    if args.no_motions:
                        request["motions"] = False
                    # each run's posture requests differ from the last run's (by a millisecond
                    # of their solves' time limit, 10 s by default): the generators' result
                    # caches, keyed by the request, would answer a repeated plan at once
                    request["solver_options"] = {"time_limit_s": 10.0 + 0.001 * run}
                    started_at = time.perf_counter()
                    response = client.call(PlanContacts, "/contact_planner/plan_contacts",
                                           PlanContacts.Request(request_json=json.dumps(request)),
                                           timeout=600)
                    elapsed = time.perf_counter() - started_at
                    plan = json.loads(response.plan_json) if response.plan_json else {}
                    if plan.get("status") != "goal_reached":
                        print(f"{scenario} {strategy}: {plan.get('status')} {response.message}",
                              file=sys.stderr)
                    solved = plan.get("statistics", {}).get("postures_solved", 0)
                    times.append(elapsed)
                    rates.append(solved / elapsed)
                    sequences.add(" -> ".join("{" + ",".join(p["contacts"]) + "}"
                                              for p in plan.get("postures", [])))
                rows[f"{scenario}/{strategy}"] = {
                    "planning_time_s": summary(times), "postures_per_s": summary(rates),
                    "postures_solved": solved, "sequences": sorted(sequences)}
                print(f"{scenario:24s} {strategy:8s} median {summary(times)['median']:.2f} s "
                      f"({min(times):.2f}..{max(times):.2f}) {summary(rates)['median']:.1f} postures/s")
        memory = {p.name: peak_rss_mb(p.pid) for p in processes}
        suffix = "" if args.generators == 1 else f"_{args.generators}gen"
        suffix += "_no_motions" if args.no_motions else ""
        if args.scenarios != list(SCENARIOS) or args.strategies != list(STRATEGIES):
            suffix += "_" + "_".join(args.scenarios + args.strategies)
        write(f"planner{suffix}", {"command": " ".join(["python bench/bench_planner.py"] + sys.argv[1:]),
                                   "generators": args.generators, "runs": args.runs,
                                   "motions": not args.no_motions,
                                   "figures": rows, "peak_rss_mb": memory})
        print("peak RSS (MB):", json.dumps(memory))
    finally:
        for process in processes:
            process.stop()
        client.close()


if __name__ == "__main__":
    main()
