"""Round trip through the posture service against the direct library call.

Starts a posture generator node and a bare echo service (bench/echo_service.py) in their own
processes, then for the one-platform two-contact problem alternates a direct library call and the
same request through /posture_generator/solve_posture; the echo service with a 10 KB payload gives
the floor of an rclpy round trip on this machine.

    python bench/bench_posture_service.py [--runs 30]

Writes bench/results/posture_service.json.
"""
import argparse
import sys
import json
import tempfile
import time
from pathlib import Path

from common import CONFIG, ROOT, summary, write
from posture_generator.core import ModelLibrary, PostureGenerator, System
from tests.support.ros_harness import NodeProcess, RosClient, posture_generator_process, started

class EchoProcess(NodeProcess):
    @property
    def command(self) -> list:
        return [sys.executable, str(ROOT / "bench" / "echo_service.py")]


REQUEST = {"scenario": "seed_s1_one_platform", "contacts": ["C1", "C2"]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30)
    args = parser.parse_args()
    from contact_planning_interfaces.srv import SolvePosture

    library = ModelLibrary([CONFIG], [CONFIG / "scenarios"])
    generator = PostureGenerator(System(library.load_scenario(REQUEST["scenario"]), library))
    log_dir = Path(tempfile.mkdtemp(prefix="bench_service_"))
    client = RosClient("bench_client")
    echo = EchoProcess("bench_echo", "bench_echo", (), log_dir)
    node = posture_generator_process(log_dir)
    processes = started([node, echo], client, [(SolvePosture, "/posture_generator/solve_posture"),
                                               (SolvePosture, "/bench/echo")])
    try:
        library_s, service_s, echo_s, inside_s = [], [], [], []
        payload = json.dumps({"padding": "x" * 10_000})
        for run in range(args.runs + 1):
            started_at = time.perf_counter()
            generator.solve(dict(REQUEST))
            lib = time.perf_counter() - started_at
            request = SolvePosture.Request(problem_json=json.dumps(REQUEST))
            started_at = time.perf_counter()
            response = client.call(SolvePosture, "/posture_generator/solve_posture", request)
            srv = time.perf_counter() - started_at
            assert response.success, response.message
            solve_in_node = json.loads(response.result_json)["solver"]["time_s"]
            started_at = time.perf_counter()
            client.call(SolvePosture, "/bench/echo", SolvePosture.Request(problem_json=payload))
            ech = time.perf_counter() - started_at
            if run:  # the first round warms caches (model loading in the node)
                library_s.append(lib)
                service_s.append(srv)
                echo_s.append(ech)
                inside_s.append(srv - solve_in_node)
        overhead = [s - l for s, l in zip(service_s, library_s)]
        figures = {"library_call_s": summary(library_s), "service_call_s": summary(service_s),
                   "service_overhead_s": summary(overhead),
                   # round trip minus the solve time the node measured around its library call:
                   # the cost of the service itself (transport, JSON, schema checks, result
                   # publication), free of the solve-time noise between two processes
                   "service_overhead_vs_node_solve_s": summary(inside_s),
                   "echo_10kB_round_trip_s": summary(echo_s),
                   "result_bytes": len(response.result_json),
                   "overhead_over_echo": summary(inside_s)["median"] / summary(echo_s)["median"]}
        write("posture_service", {"command": "python bench/bench_posture_service.py",
                                  "request": REQUEST, "figures": figures})
        print(json.dumps({k: v.get("median", v) if isinstance(v, dict) else v
                          for k, v in figures.items()}, indent=1))
    finally:
        for process in processes:
            process.stop()
        client.close()


if __name__ == "__main__":
    main()
