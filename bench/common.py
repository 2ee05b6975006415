"""Shared by the benchmarks: where things are, what machine this is, how figures are written."""
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
RESULTS = ROOT / "bench" / "results"
# The packages a benchmark measures: this checkout's, or the checkout BENCH_PACKAGES_FROM names
# (bench_posture_ab's other tree), first on the path whatever else is there: with the check-out's
# packages only appended when absent, a tree whose packages env.sh did not put on the path won
# over the tree on PYTHONPATH, and an A/B run from that tree measured it twice.
PACKAGES = Path(os.environ.get("BENCH_PACKAGES_FROM") or ROOT)
for package in ("posture_generator_node", "contact_planner_node"):
    path = str(PACKAGES / package)
    if path in sys.path:
        sys.path.remove(path)
    sys.path.insert(0, path)
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def machine() -> dict:
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "system": platform.platform(), "commit": commit_of(ROOT),
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "speed": machine_speed()}


def machine_speed() -> dict:
    """Medians of two fixed workloads, taken when the figures are written: this VM's speed
    drifts (by up to 1.6x within minutes on the development machine), and the figures with it.
    `python_loop_s`: 10^6 Python additions; `small_numpy_s`: 20 000 rounds of a 34 x 34 by
    34 x 64 product and two element-wise operations, the size of a posture NLP's arrays."""
    import numpy as np
    left, right = np.ones((34, 34)), np.ones((34, 64))

    def python_loop():
        total = 0
        for i in range(1_000_000):
            total += i

    def small_numpy():
        for _ in range(20_000):
            ((left @ right) * 2.0 + 1.0).sum(0)

    def median_time(work):
        times = []
        for _ in range(5):
            started = time.perf_counter()
            work()
            times.append(time.perf_counter() - started)
        return statistics.median(times)
    return {"python_loop_s": median_time(python_loop), "small_numpy_s": median_time(small_numpy)}


def commit_of(tree: Path) -> str:
    """The short commit a checkout is at (benchmarks comparing two checkouts record both)."""
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tree, capture_output=True,
                          text=True).stdout.strip()


def summary(values) -> dict:
    """Median and spread of a list of seconds (or any numbers)."""
    values = sorted(values)
    if not values:
        return {"n": 0}
    def pct(p):
        k = (len(values) - 1) * p
        lo, hi = int(k), min(int(k) + 1, len(values) - 1)
        return values[lo] + (values[hi] - values[lo]) * (k - lo)
    return {"n": len(values), "median": statistics.median(values), "p10": pct(0.1),
            "p90": pct(0.9), "min": values[0], "max": values[-1],
            "stdev": statistics.stdev(values) if len(values) > 1 else 0.0}


def write(name: str, figures: dict) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps({"machine": machine(), **figures}, indent=2) + "\n")
    print(f"wrote {path.relative_to(ROOT)}")
    return path


def heavy_config(mass: float, into: Path) -> Path:
    """A copy of config/ whose stick weighs `mass` kg (inertia scaled by the same factor)."""
    target = into / f"config_{mass:g}kg"
    shutil.copytree(CONFIG, target, ignore=shutil.ignore_patterns("example-robot-data"))
    urdf = target / "objects" / "stick.urdf"
    text = urdf.read_text()
    text = text.replace('<mass value="1"/>', f'<mass value="{mass:g}"/>')
    text = re.sub(r'(i[xyz]{2})="([0-9.eE+-]+)"',
                  lambda m: f'{m.group(1)}="{float(m.group(2)) * mass:.9g}"', text)
    urdf.write_text(text)
    return target
