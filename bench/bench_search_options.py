"""The shipped scenarios' plans with the default search against a variant of the request.

For each scenario and strategy, one plan with the default request and one with `--variant`
merged over it (library calls in fresh processes, as bench_plan_ab.py's, motions as the scenario
says), in turns. Per plan: status, contact sequence, postures solved, backtracks, the sum of
the postures' metrics (w1 d^2 + w2 tau^2, without the contact-change cost, so that variants
with another weights.contact_change compare) and wall time. The default variant is the thesis's
search: no contact-change cost (uniform-cost optimal, greedy by metric alone) and no final
targets.

    python bench/bench_search_options.py [--variant JSON] [--scenarios a,b] [--name NAME]

Writes bench/results/search_options.json (or <name>.json).
"""
import argparse
import json
import subprocess
import sys

from bench_plan_ab import CHILD
from common import CONFIG, ROOT, commit_of, write

SCENARIOS = ["seed_s1_one_platform", "seed_s2_two_platforms", "seed_s3_swapped", "table_pickup",
             "panda_ur5_box_handover"]
THESIS = {"weights": {"contact_change": 0.0}, "place_final_contacts": False}
# bench_plan_ab's child prints the plan's figures; these add what a search comparison needs
FIGURES = ('"ipopt": ".".join(map(str, cyipopt.IPOPT_VERSION))',
           '"metric_sum": sum(p["metric"] for p in result["postures"][1:]), '
           '"backtracks": result["statistics"]["backtracks"]')


def plan_once(scenario: str, strategy: str, request: dict) -> dict:
    child = CHILD.replace(*FIGURES)
    out = subprocess.run([sys.executable, "-c", child, str(ROOT), scenario, strategy,
                          str(CONFIG), json.dumps(request)],
                         capture_output=True, text=True, check=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", default=json.dumps(THESIS),
                        help="request fields merged over the default (JSON)")
    parser.add_argument("--scenarios", default=",".join(SCENARIOS))
    parser.add_argument("--name", default="search_options")
    args = parser.parse_args()
    variants = {"default": {}, "variant": json.loads(args.variant)}
    rows = []
    for scenario in args.scenarios.split(","):
        for strategy in ("greedy", "optimal"):
            for name, request in variants.items():
                r = plan_once(scenario, strategy, request)
                row = {"scenario": scenario, "strategy": strategy, "variant": name,
                       **{k: r[k] for k in ("status", "sequence", "postures_solved",
                                            "backtracks", "metric_sum", "wall_s")}}
                rows.append(row)
                print(f"{scenario} {strategy} {name}: {row['status']}, "
                      f"{['+'.join(p) for p in row['sequence']]}, {row['postures_solved']} "
                      f"solves, metrics {row['metric_sum']:.6g}, {row['wall_s']:.2f} s",
                      flush=True)
    same = all(a["sequence"] == b["sequence"] and a["postures_solved"] == b["postures_solved"]
               and abs(a["metric_sum"] - b["metric_sum"]) <= 1e-9 * max(1.0, abs(b["metric_sum"]))
               for a, b in zip(rows[::2], rows[1::2]))
    print(f"same plans (sequences, solves, metrics): {same}")
    write(args.name, {"command": " ".join(["python bench/bench_search_options.py"] + sys.argv[1:]),
                      "commit": commit_of(ROOT), "variant": variants["variant"], "rows": rows,
                      "same_plans": same})


if __name__ == "__main__":
    main()
