"""The floor of a posture solve: Ipopt alone, every callback replayed from a recording.

Issue 14 asks for posture solves 3x faster than eaebd9e's. This benchmark measures how fast
today's solves could be if our side cost nothing: each of bench_posture's 133 problems (the
seed plans' postures warm-started along the plan, and the one-platform random guesses) is
  1. solved as the generator does (timed: the whole solve, its Ipopt runs, our callbacks in
     them, as bench_posture's TimeSplit splits them);
  2. solved again with every callback of every Ipopt run recorded (inputs and outputs, in
     order: objective, gradient, constraints, Jacobian, Hessian, intermediate, and the
     structure and scaling queries);
  3. each recorded Ipopt run repeated through the strategy's own `_run_ipopt` (same options,
     starting point, warm-start multipliers, budgets) on a replaying NLP whose callbacks hand
     back the recorded arrays: Ipopt (with cyipopt, MUMPS, BLAS) takes the same iterates, and
     our callbacks cost a lookup each. A replay whose iterate differs from the recording's is
     counted (`diverged`); it would mean the run is not reproducible.
Figures per problem (medians over --runs): `solve_s`, `ipopt_runs_s` (Ipopt and our callbacks),
`callbacks_s`, `replay_s` (the floor: Ipopt alone), iterations; `floor_ratio` = solve_s /
replay_s, how much faster the solve could get at today's iterations with free callbacks and a
free generator around Ipopt.

    python bench/bench_ipopt_floor.py [--runs 2] [--random 40] [--name ipopt_floor]

Writes bench/results/ipopt_floor.json (or <name>.json).
"""
import argparse
import statistics
import sys
import time

import numpy as np

from common import CONFIG, summary, write
import bench_posture
from bench_posture import TimeSplit, generator_of
from bench_posture_quality import problems   # bench_posture's problems, in its order
from posture_generator.core import ModelLibrary
from posture_generator.core import strategy

CALLBACKS = ("objective", "gradient", "constraints", "jacobian", "hessian", "intermediate",
             "jacobianstructure", "hessianstructure", "scaling")
STATIC = ("n", "m", "lb", "ub", "cl", "cu")
RUN_IPOPT = strategy.SolveStrategy._run_ipopt   # before TimeSplit wraps it


class RecordingNLP:
    """Stands for a PostureNLP in one Ipopt run: forwards everything, records every callback."""

    def __init__(self, nlp):
        object.__setattr__(self, "_nlp", nlp)
        object.__setattr__(self, "calls", [])

    def __getattr__(self, name):
        value = getattr(self._nlp, name)
        if name not in CALLBACKS:
            return value

        def recorded(*args):
            out = value(*args)
            key = np.asarray(args[0], float).tobytes() if args and name != "intermediate" else None
            self.calls.append((name, key, _copy(out)))
            return out
        return recorded

    def __setattr__(self, name, value):
        setattr(self._nlp, name, value)


class ReplayNLP:
    """Hands back one recorded run's callback outputs in their order."""

    def __init__(self, static, calls):
        for name, value in static.items():
            setattr(self, name, value)
        self._calls, self._next, self.diverged = calls, 0, False
        for name in CALLBACKS:
            setattr(self, name, self._replay)

    def _replay(self, *args):
        name, key, out = self._calls[self._next]
        self._next += 1
        if key is not None and not self.diverged and args and \
                np.asarray(args[0], float).tobytes() != key:
            self.diverged = True
        return out


def _copy(out):
    if isinstance(out, tuple):
        return tuple(np.array(o, copy=True) for o in out)
    if isinstance(out, np.ndarray):
        return out.copy()
    return out


class Recorder:
    """While installed, every Ipopt run of the strategy is recorded (its arguments, its NLP's
    sizes and bounds, the callbacks)."""

    def __init__(self):
        self.runs = []

    def __enter__(self):
        recorder = self

        def recording_run(strategy_self, nlp, x0, *args):
            proxy = RecordingNLP(nlp)
            static = {name: _copy(getattr(nlp, name)) for name in STATIC}
            x0 = np.array(x0, copy=True)
            x, info = RUN_IPOPT(strategy_self, proxy, x0, *args)
            recorder.runs.append((strategy_self, static, x0, args, proxy.calls))
            return x, info
        self._saved = strategy.SolveStrategy._run_ipopt
        strategy.SolveStrategy._run_ipopt = recording_run
        return self

    def __exit__(self, *exc):
        strategy.SolveStrategy._run_ipopt = self._saved


def replay(runs):
    """Seconds of Ipopt on the recorded runs, and whether any replay left the recorded path."""
    total, diverged = 0.0, False
    for strategy_self, static, x0, args, calls in runs:
        nlp = ReplayNLP(static, calls)
        started = time.perf_counter()
        RUN_IPOPT(strategy_self, nlp, x0.copy(), *args)
        total += time.perf_counter() - started
        diverged |= nlp.diverged or nlp._next != len(calls)
    return total, diverged


def measure(generator, request, runs):
    timings = {"solve_s": [], "ipopt_runs_s": [], "callbacks_s": [], "replay_s": []}
    diverged, iterations, verified = False, None, None
    for _ in range(runs):
        result, elapsed, verified = bench_posture.run_one(generator, request)
        split = bench_posture.SPLIT.last
        timings["solve_s"].append(elapsed)
        timings["callbacks_s"].append(split["callbacks_s"])
        timings["ipopt_runs_s"].append(split["callbacks_s"] + split["ipopt_s"])
        iterations = result["solver"]["iterations"]
        with Recorder() as recorder:
            generator.solve(request)
        seconds, off_path = replay(recorder.runs)
        timings["replay_s"].append(seconds)
        diverged |= off_path
    figures = {name: statistics.median(values) for name, values in timings.items()}
    figures["floor_ratio"] = figures["solve_s"] / max(figures["replay_s"], 1e-9)
    figures["replay_per_iteration_s"] = figures["replay_s"] / max(iterations, 1)
    return {**figures, "iterations": iterations, "verified": verified, "diverged": diverged}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--random", type=int, default=40, help="random-guess problems per set")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--name", default="ipopt_floor")
    args = parser.parse_args()
    bench_posture.SPLIT = TimeSplit()
    library = ModelLibrary([CONFIG], [CONFIG / "scenarios"])
    records, generators = [], {}
    for scenario, contacts, start, request in problems(library, args.random, args.seed):
        generator = generators.get(scenario) or generators.setdefault(
            scenario, generator_of(library, scenario))
        label = f"{scenario} {contacts} {start}"
        records.append({"problem": label, **measure(generator, request, args.runs)})
        r = records[-1]
        print(f"{label:60s} solve {r['solve_s'] * 1e3:6.1f} ms  replay {r['replay_s'] * 1e3:6.1f} ms"
              f"  x{r['floor_ratio']:.2f}  {r['iterations']} its", flush=True)
    figures = {name: summary([r[name] for r in records]) for name in
               ("solve_s", "ipopt_runs_s", "callbacks_s", "replay_s", "floor_ratio",
                "replay_per_iteration_s")}
    figures["iterations_total"] = sum(r["iterations"] for r in records)
    figures["verified"] = sum(bool(r["verified"]) for r in records)
    figures["diverged"] = sum(r["diverged"] for r in records)
    write(args.name, {"command": " ".join(["python bench/bench_ipopt_floor.py"] + sys.argv[1:]),
                      "problems": len(records), "figures": figures, "records": records})


if __name__ == "__main__":
    main()
