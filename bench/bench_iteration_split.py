"""Where an Ipopt iteration's time goes: our callbacks, the linear solver, the rest of Ipopt.

Solves bench_posture's one-platform two-contact problems (the plan's posture and `--random`
random guesses) with Ipopt's timing statistics on (every Ipopt run writes them to a file of its
own, parsed here), and splits the wall time of all Ipopt runs into
  - callbacks: our NLP callbacks (f, grad f, g, Jacobian, Hessian), timed in Python around
    them, cyipopt's conversions of their arguments and results included;
  - linear solver: Ipopt's PDSystemSolverTotal (the KKT factorisations and solves, MUMPS, and
    Ipopt's assembly of the augmented system);
  - rest of Ipopt: everything else inside the runs (line search, barrier updates, cyipopt).
Figures are per iteration. BENCH_PACKAGES_FROM names another checkout to measure (bench/common.py,
bench_posture_ab.py's way), e.g. the base's, and PYTHONPATH the Ipopt build it was measured on:

    BENCH_PACKAGES_FROM=<base> PYTHONPATH=<site> python bench/bench_iteration_split.py --name split_base
    python bench/bench_iteration_split.py --name split_after

Writes bench/results/iteration_split.json (or <name>.json).
"""
import argparse
import copy
import os
import re
import sys
import tempfile
import time

import numpy as np

import cyipopt
from common import CONFIG, summary, write
from bench_posture import generator_of, random_guess, warm_start
from posture_generator.core import ModelLibrary
from posture_generator.core.nlp import PostureNLP

CALLBACKS = ("objective", "gradient", "constraints", "jacobian", "hessian")
TIMING = re.compile(r"^\s*(\w+)\.*:\s+[\d.]+ \(sys:\s+[\d.]+ wall:\s+([\d.]+)\)")


class Totals:
    def __init__(self):
        self.callbacks = self.runs = self.linear = self.ipopt_overall = 0.0
        self.iterations = 0
        self.files = []


TOTALS = Totals()


def instrument():
    for name in CALLBACKS:
        method = getattr(PostureNLP, name)

        def timed(self, *args, _method=method):
            started = time.perf_counter()
            try:
                return _method(self, *args)
            finally:
                TOTALS.callbacks += time.perf_counter() - started
        setattr(PostureNLP, name, timed)

    base = cyipopt.Problem

    class TimedProblem(base):
        def solve(self, *args, **kwargs):
            handle, path = tempfile.mkstemp(suffix=".ipopt.txt")
            os.close(handle)
            self.add_option("output_file", path)
            self.add_option("file_print_level", 3)
            self.add_option("print_timing_statistics", "yes")
            started = time.perf_counter()
            try:
                result = super().solve(*args, **kwargs)
            finally:
                TOTALS.runs += time.perf_counter() - started
                TOTALS.files.append(path)
            TOTALS.iterations += int(result[1].get("iter_count", 0)) if "iter_count" in result[1] \
                else _iterations(path)
            return result
    cyipopt.Problem = TimedProblem


def _iterations(path):
    with open(path) as stream:
        for line in stream:
            if line.startswith("Number of Iterations"):
                return int(line.split(":")[1])
    return 0


def parse_timings():
    for path in TOTALS.files:
        with open(path) as stream:
            for line in stream:
                match = TIMING.match(line)
                if match and match.group(1) == "PDSystemSolverTotal":
                    TOTALS.linear += float(match.group(2))
                elif match and match.group(1) == "OverallAlgorithm":
                    TOTALS.ipopt_overall += float(match.group(2))
        os.unlink(path)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--random", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--name", default="iteration_split")
    args = parser.parse_args()
    instrument()
    library = ModelLibrary([CONFIG], [CONFIG / "scenarios"])
    generator = generator_of(library, "seed_s1_one_platform")
    first = generator.solve({"contacts": ["C1"]})
    requests = [{"contacts": ["C1", "C2"], **warm_start(first, ["C1", "C2"])}]
    rng = np.random.default_rng(args.seed)
    requests += [{"contacts": ["C1", "C2"], "initial_guess": random_guess(generator.system, rng)}
                 for _ in range(args.random)]
    global TOTALS
    TOTALS = Totals()
    times = []
    for request in requests:
        started = time.perf_counter()
        generator.solve(copy.deepcopy(request))
        times.append(time.perf_counter() - started)
    parse_timings()
    per = 1000.0 / max(TOTALS.iterations, 1)
    split = {"iterations": TOTALS.iterations, "solves": len(requests),
             "per_iteration_ms": {
                 "all_ipopt_runs": TOTALS.runs * per,
                 "callbacks": TOTALS.callbacks * per,
                 "linear_solver": TOTALS.linear * per,
                 "rest_of_ipopt": (TOTALS.runs - TOTALS.callbacks - TOTALS.linear) * per},
             "ipopt_version": ".".join(map(str, cyipopt.IPOPT_VERSION)),
             "solve_time_s": summary(times)}
    print(split)
    write(args.name, {"command": " ".join(["python bench/bench_iteration_split.py"] + sys.argv[1:]),
                      "figures": split})


if __name__ == "__main__":
    main()
