"""Scale-out benchmark: planning with 1 and with 2 posture generator processes.

Starts N posture generators (N = 1, then 2) and a planner that finds them by type, all in their
own processes, and plans with an rclpy client:

* throughput workload (``wide``): the two-platform scene of seed_s2_two_platforms with the
  stick's top face split into four quarter surfaces Q1..Q4 instead of two halves, and one
  candidate contact per (pad, quarter): 16 contacts, so that an expansion has up to 9 children
  (from a one-contact posture: 3 free pads x 3 free quarters). Strategy optimal, budget
  ``--postures`` posture solves (the search itself is deterministic, so every run does the
  same work). Figure: postures solved per second of planning = postures_solved / wall time of
  the PlanContacts call, and how the solves were shared between the generators;
* seed_s2_two_platforms as it is, greedy and optimal: the planning time.

Every figure is the median over ``--runs`` runs with its spread (bench/common.py). The ratio
is median(2 generators) / median(1 generator). Before timing, each generator solves the root
posture of each workload once (the model cache is warm, as in a long-running deployment).

The machine may be shared: each run also records the CPU time that processes other than the
benchmark's used meanwhile (``foreign_cores``: /proc/stat busy time minus the benchmark's own
processes, per second of the run). A run with foreign load is not representative of the
machine; ``--max-foreign-cores`` makes the benchmark wait for a quiet machine before each run
and do a run again when others used more than that during it.

    python bench/bench_scale_out.py [--runs 3] [--postures 46]

Writes bench/results/scale_out.json.
"""
import argparse
import copy
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import yaml

from common import CONFIG, summary, write
from tests.support.ros_harness import (RosClient, contact_planner_process,
                                       posture_generator_process, qos, started)

S2 = "seed_s2_two_platforms"
PADS = {"P1L": "platform1_left_pad", "P1R": "platform1_right_pad",
        "P2L": "platform2_left_pad", "P2R": "platform2_right_pad"}
QUARTERS = {"Q1": -0.375, "Q2": -0.125, "Q3": 0.125, "Q4": 0.375}
PLANNER_PARAMS = {"max_concurrent_plans": 1, "posture_call_timeout_s": 120.0}


def wide_system() -> dict:
    """seed_s2_two_platforms with four quarter surfaces on the stick and 16 contacts."""
    system = yaml.safe_load((CONFIG / "scenarios" / f"{S2}.yaml").read_text(encoding="utf-8"))
    system["name"] = "s2_wide_bench"
    half = system["surfaces"].pop("stick_top_a")
    system["surfaces"].pop("stick_top_b")
    for q, x in QUARTERS.items():
        surface = copy.deepcopy(half)
        surface["placement"]["position"] = [x, 0.0, 0.025]
        surface["half_extents"] = [0.125, 0.025]
        system["surfaces"][f"stick_{q}"] = surface
    system["contacts"] = {f"{p}_{q}": {"surfaces": [pad, f"stick_{q}"]}
                          for p, pad in PADS.items() for q in QUARTERS}
    system["initial_posture"] = ["P1L_Q2"]
    system["final_posture"] = ["P2R_Q3"]
    return system


_CLK = os.sysconf("SC_CLK_TCK")


def _busy_jiffies() -> int:
    fields = [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    return sum(fields) - fields[3] - fields[4]  # all but idle and iowait


def _process_jiffies(pids) -> int:
    total = 0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += sum(int(v) for v in fields[11:15])  # utime stime cutime cstime
        except (OSError, IndexError, ValueError):
            pass
    return total


class ForeignLoad:
    """CPU used by processes other than `pids` between start() and stop() (cores)."""

    def __init__(self, pids):
        self.pids = list(pids) + [os.getpid()]

    def start(self):
        self._t, self._busy, self._ours = (time.monotonic(), _busy_jiffies(),
                                           _process_jiffies(self.pids))
        return self

    def stop(self) -> float:
        wall = time.monotonic() - self._t
        foreign = (_busy_jiffies() - self._busy) - (_process_jiffies(self.pids) - self._ours)
        return max(0.0, foreign / _CLK / max(wall, 1e-9))


def wait_for_quiet(pids, max_cores, timeout=1800.0):
    """Wait (up to timeout) until others use less than max_cores over a 3 s window."""
    deadline = time.monotonic() + timeout
    while True:
        probe = ForeignLoad(pids).start()
        time.sleep(3.0)
        load = probe.stop()
        if load <= max_cores or time.monotonic() > deadline:
            return load
        print(f"waiting for a quiet machine: others use {load:.2f} cores", flush=True)


def generator_names(n):
    return ["posture_generator"] + [f"posture_generator_{i + 1}" for i in range(1, n)]


class Bench:
    def __init__(self, client, log_dir, n):
        from contact_planning_interfaces.srv import PlanContacts, SolvePosture
        self.client = client
        self.names = generator_names(n)
        self.generators = [posture_generator_process(log_dir, name=g) for g in self.names]
        self.planner = contact_planner_process(log_dir, overrides=PLANNER_PARAMS)
        services = [(SolvePosture, f"/{g}/solve_posture") for g in self.names]
        services.append((PlanContacts, "/contact_planner/plan_contacts"))
        started(self.generators + [self.planner], client, services)
        self.discarded = 0
        self.solutions = {g: client.subscribe(f"/{g}/solutions", qos(depth=1000))
                          for g in self.names}
        for collector in self.solutions.values():
            collector.wait_matched(1)

    def warm_up(self, system):
        from contact_planning_interfaces.srv import SolvePosture
        for g in self.names:
            for request in ({"scenario": S2, "contacts": ["C1"]},
                            {"system": system, "contacts": system["initial_posture"]}):
                response = self.client.call(SolvePosture, f"/{g}/solve_posture",
                                            SolvePosture.Request(
                                                problem_json=json.dumps(request)), timeout=120)
                assert response.success, response.message

    @property
    def pids(self):
        return [p.pid for p in self.generators + [self.planner]]

    def plan(self, request, max_foreign, attempts=5):
        """(wall time, plan, shares) of one run; with max_foreign, a run during which other
        processes used more than that is discarded and done again (up to `attempts`)."""
        for attempt in range(attempts):
            if max_foreign is not None:
                wait_for_quiet(self.pids, max_foreign)
            result = self._plan_once(dict(request, request_id=f"{request['request_id']}"
                                                              f"-a{attempt}"))
            if max_foreign is None or self.last_foreign_cores <= max_foreign:
                break
            self.discarded += 1
            print(f"run discarded: others used {self.last_foreign_cores:.2f} cores", flush=True)
        return result

    def _plan_once(self, request):
        from contact_planning_interfaces.srv import PlanContacts
        for collector in self.solutions.values():
            collector.clear()
        load = ForeignLoad(self.pids).start()
        started_at = time.perf_counter()
        response = self.client.call(PlanContacts, "/contact_planner/plan_contacts",
                                    PlanContacts.Request(request_json=json.dumps(request)),
                                    timeout=1800)
        elapsed = time.perf_counter() - started_at
        self.last_foreign_cores = load.stop()
        plan = json.loads(response.plan_json) if response.plan_json else {}
        if not response.success:
            raise RuntimeError(f"{request['request_id']}: {response.error_code} "
                               f"{response.message}")
        rid = request["request_id"]
        time.sleep(0.2)  # the last results on the solutions topics (best effort, for shares)
        shares = {g: sum(1 for m in c.snapshot()
                         if str(m.get("request_id", "")).startswith(rid + "/"))
                  for g, c in self.solutions.items()}
        return elapsed, plan, shares

    def stop(self):
        for collector in self.solutions.values():
            self.client.unsubscribe(collector)
        for process in self.generators + [self.planner]:
            process.stop()


def run(client, log_dir, n, args, system):
    bench = Bench(client, log_dir, n)
    out = {}
    try:
        bench.warm_up(system)
        rows = []
        for i in range(args.runs):
            elapsed, plan, shares = bench.plan({
                "system": system, "strategy": "optimal", "request_id": f"wide-{n}-{i}",
                "budgets": {"max_postures": args.postures}}, args.max_foreign_cores)
            stats = plan["statistics"]
            rows.append({"wall_s": elapsed, "postures_solved": stats["postures_solved"],
                         "postures_per_s": stats["postures_solved"] / elapsed,
                         "nodes_expanded": stats["nodes_expanded"], "status": plan["status"],
                         "solved_by": shares, "foreign_cores": bench.last_foreign_cores})
            print(f"{n} generator(s) wide run {i}: {stats['postures_solved']} postures in "
                  f"{elapsed:.2f} s = {rows[-1]['postures_per_s']:.2f}/s, by {shares}",
                  flush=True)
        out["wide"] = {"postures_per_s": summary([r["postures_per_s"] for r in rows]),
                       "wall_s": summary([r["wall_s"] for r in rows]),
                       "foreign_cores": summary([r["foreign_cores"] for r in rows]),
                       "runs": rows}
        for strategy in ("greedy", "optimal"):
            rows = []
            for i in range(args.runs):
                elapsed, plan, shares = bench.plan({"scenario": S2, "strategy": strategy,
                                                    "request_id": f"s2-{strategy}-{n}-{i}"},
                                                   args.max_foreign_cores)
                rows.append({"wall_s": elapsed, "status": plan["status"],
                             "postures_solved": plan["statistics"]["postures_solved"],
                             "sequence": [p["contacts"] for p in plan["postures"]],
                             "solved_by": shares, "foreign_cores": bench.last_foreign_cores})
                print(f"{n} generator(s) {S2} {strategy} run {i}: {plan['status']} in "
                      f"{elapsed:.2f} s ({rows[-1]['postures_solved']} postures, by {shares})",
                      flush=True)
            out[f"{S2}/{strategy}"] = {
                "planning_time_s": summary([r["wall_s"] for r in rows]),
                "foreign_cores": summary([r["foreign_cores"] for r in rows]), "runs": rows}
        out["runs_discarded_for_foreign_load"] = bench.discarded
    finally:
        bench.stop()
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--postures", type=int, default=46,
                        help="posture budget of the wide workload")
    parser.add_argument("--max-foreign-cores", type=float, default=None,
                        help="before each run, wait until other processes use less than this")
    args = parser.parse_args()
    system = wide_system()
    log_dir = Path(tempfile.mkdtemp(prefix="bench_scale_out_"))
    client = RosClient("bench_scale_out_client")
    figures = {}
    try:
        for n in (1, 2):
            figures[f"{n}_generators"] = run(client, log_dir, n, args, system)
    finally:
        client.close()
    one, two = figures["1_generators"], figures["2_generators"]
    ratios = {"wide_postures_per_s": two["wide"]["postures_per_s"]["median"]
              / one["wide"]["postures_per_s"]["median"]}
    for strategy in ("greedy", "optimal"):
        key = f"{S2}/{strategy}"
        ratios[f"{key}_speedup"] = (one[key]["planning_time_s"]["median"]
                                    / two[key]["planning_time_s"]["median"])
    write("scale_out", {
        "command": " ".join(["python bench/bench_scale_out.py"] + sys.argv[1:]),
        "runs": args.runs,
        "workload": {
            "wide": "seed_s2_two_platforms with the stick's top split into quarters Q1..Q4 and "
                    "a candidate contact per (pad, quarter), 16 contacts; initial {P1L_Q2}, "
                    f"final {{P2R_Q3}}, strategy optimal, budget {args.postures} posture "
                    "solves; an expansion has up to 9 children",
            S2: "the scenario as it is, greedy and optimal, default budgets",
            "planner": PLANNER_PARAMS,
            "generators": "posture_generator processes with config/params/posture_generator"
                          ".yaml, found by type, one request in flight each"},
        "max_foreign_cores": args.max_foreign_cores,
        "figures": figures, "ratios_2_over_1": ratios,
        "goal": "wide_postures_per_s ratio >= 1.7 on 2 cores"})
    print(json.dumps(ratios, indent=2))


if __name__ == "__main__":
    main()
