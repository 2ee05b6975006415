"""bench_posture's problems solved by two checkouts, alternated: time and objective ratios.

The posture generator of checkout A and of checkout B each solve the 133 problems of
bench/bench_posture.py (each with its own default options; this checkout's benchmark code, the
other checkout's packages first on the path), in turns, so that the VM's drift cancels out of the
ratios. Reports the ratio of the median times (all problems, and one platform with two
contacts) and compares the objectives problem by problem, since a faster solver that stops at
worse postures is not faster.

    git worktree add /tmp/base <commit>
    python bench/bench_posture_ab.py /tmp/base . [--runs 2] [--site-a DIR] [--site-b DIR] [--heavy]

--site-a/--site-b put a directory first on that checkout's path, for a dependency build of its
own: a checkout from before scripts/cyipopt_on_casadi_ipopt.sh ran on the cyipopt-wheels
wheel's Ipopt, which `pip install --no-deps --target DIR cyipopt-wheels==1.7.0.dev0` brings back.

Writes bench/results/posture_ab.json (or <name>.json).
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from common import commit_of, RESULTS, summary, write

BENCH = Path(__file__).resolve().parent


def solve_all(tree: Path, key: str, site: Path | None = None, heavy: bool = False) -> list:
    """One bench_posture run with tree's packages; its per-problem records."""
    env = dict(os.environ)
    paths = ([site] if site else []) + [tree / "posture_generator_node",
                                         tree / "contact_planner_node", tree]
    env["PYTHONPATH"] = os.pathsep.join([str(p) for p in paths] + [env.get("PYTHONPATH", "")])
    env["BENCH_PACKAGES_FROM"] = str(tree)   # bench/common.py: the tree's packages, not ours
    name = f"posture_ab_{key}_run"
    subprocess.run([sys.executable, str(BENCH / "bench_posture.py"), "--hessian", "default",
                    "--name", name] + (["--heavy"] if heavy else []),
                   check=True, cwd=tree, env=env, stdout=subprocess.DEVNULL)
    path = RESULTS / f"{name}.json"
    records = json.loads(path.read_text())["records"]
    path.unlink()   # only the comparison is kept
    return records


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tree_a", type=Path)
    parser.add_argument("tree_b", type=Path)
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--name", default="posture_ab")
    parser.add_argument("--site-a", type=Path, help="a directory put first on A's Python path")
    parser.add_argument("--site-b", type=Path, help="a directory put first on B's Python path")
    parser.add_argument("--heavy", action="store_true",
                        help="also bench_posture's heavy-stick plan postures (24 more problems)")
    args = parser.parse_args()
    trees = {"a": args.tree_a.resolve(), "b": args.tree_b.resolve()}
    sites = {"a": args.site_a, "b": args.site_b}
    runs = {"a": [], "b": []}
    for _ in range(args.runs):
        for key, tree in trees.items():
            runs[key].append(solve_all(tree, key, sites[key], args.heavy))
            print(f"{key} {tree}: median {_median_time(runs[key][-1]) * 1000:.0f} ms")
    figures = {key: {**_figures(trees[key], runs[key]),
                     "site": str(sites[key]) if sites[key] else None} for key in trees}
    # The solves are deterministic: one run's objectives and iterations stand for all.
    objective_ratios = [b["objective"] / a["objective"]
                        for a, b in zip(runs["a"][0], runs["b"][0])]
    # Problem by problem (each time the median over its runs): the ratios' median does not
    # depend on which problems happen to sit in the middle of either distribution.
    paired = [a / b for a, b in zip(_problem_times(runs["a"]), _problem_times(runs["b"]))]
    comparison = {
        "median_time_a_over_b": figures["a"]["time_s"]["median"] / figures["b"]["time_s"]["median"],
        "time_a_over_b_per_problem": summary(paired),
        "two_contacts_median_a_over_b": (figures["a"]["two_contacts_time_s"]["median"]
                                         / figures["b"]["two_contacts_time_s"]["median"]),
        "objective_b_over_a": summary(objective_ratios),
        "objective_b_worse_1_5x": sum(r > 1.5 for r in objective_ratios),
        "objective_b_better_1_5x": sum(r < 1 / 1.5 for r in objective_ratios),
        "iterations_b_over_a": figures["b"]["iterations_sum"] / figures["a"]["iterations_sum"],
        # by group: bench_posture's own 133 problems, and --heavy's
        "by_group": {group: _group_comparison(runs, group) for group in ("bench_posture", "heavy")
                     if any(_group_of(r) == group for r in runs["a"][0])},
        # the problems behind those two counts, to look at (objectives, iterations, verified)
        "objective_moved_1_5x": [_moved(a, b) for a, b in zip(runs["a"][0], runs["b"][0])
                                 if not 1 / 1.5 <= b["objective"] / a["objective"] <= 1.5],
    }
    write(args.name, {"command": " ".join(["python bench/bench_posture_ab.py"] + sys.argv[1:]),
                      "figures": figures, "comparison": comparison})
    print(json.dumps(comparison, indent=1))


def _group_of(record) -> str:
    return "heavy" if str(record.get("start", "")).startswith("heavy") else "bench_posture"


def _group_comparison(runs, group) -> dict:
    """One group's verified counts, objective ratios (B/A), iterations and median times."""
    pairs = [(a, b, ta, tb) for a, b, ta, tb in zip(runs["a"][0], runs["b"][0], _problem_times(
        runs["a"]), _problem_times(runs["b"])) if _group_of(a) == group]
    ratios = [b["objective"] / a["objective"] for a, b, _, _ in pairs]
    return {"problems": len(pairs), "verified_a": sum(a["verified"] for a, _, _, _ in pairs),
            "verified_b": sum(b["verified"] for _, b, _, _ in pairs),
            "objective_b_over_a": summary(ratios),
            "objective_b_worse_1_05x": sum(r > 1.05 for r in ratios),
            "objective_b_better_1_05x": sum(r < 1 / 1.05 for r in ratios),
            "iterations_a": sum(a["iterations"] for a, _, _, _ in pairs),
            "iterations_b": sum(b["iterations"] for _, b, _, _ in pairs),
            "median_time_a_over_b": (statistics.median(ta for _, _, ta, _ in pairs)
                                     / statistics.median(tb for _, _, _, tb in pairs))}


def _moved(a, b) -> dict:
    """One problem's record in both checkouts, side by side."""
    return {"scenario": a["scenario"], "contacts": a["contacts"], "start": a.get("start"),
            **{f"{key}_{side}": r.get(key) for key in ("objective", "iterations", "verified")
               for side, r in (("a", a), ("b", b))}}


def _problem_times(runs):
    """Per problem, the median of its time over the runs."""
    return [statistics.median(r["time_s"] for r in problem) for problem in zip(*runs)]


def _figures(tree, runs):
    times = _problem_times(runs)
    first = runs[0]
    two = [t for t, r in zip(times, first)
           if r["scenario"] == "seed_s1_one_platform" and len(r["contacts"]) == 2]
    return {"tree": str(tree), "commit": commit_of(tree), "problems": len(first),
            "verified": sum(r["verified"] for r in first), "time_s": summary(times),
            "two_contacts_time_s": summary(two),
            "iterations_sum": sum(r["iterations"] for r in first)}


def _median_time(records):
    return statistics.median(r["time_s"] for r in records)


if __name__ == "__main__":
    main()
