"""Wall time of the LMI tuner for m = 4 and m = 2 (mu = 0.02, alpha = 40), final dense check included.

Targets: <= 30 s each on this machine (issue 3); <= 15 s for m = 4 (issue 24).  Prints the time, the
grids, the margin and the gains.  ``--baseline REV`` also times the tuner of git revision REV (checked
out into a temporary worktree) in the same run, alternating with this one, and prints the ratio.
Each timing runs in a fresh interpreter, so neither version warms the other's caches.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
from performance import baseline_tree  # noqa: E402

TARGETS = {4: 15.0, 2: 30.0}

ONE = """
import json, sys, time
sys.path.insert(0, sys.argv[1])
from ftq_fmu.tuning.tuner import tune
t0 = time.perf_counter()
r = tune(m=int(sys.argv[2]), mu=0.02, alpha=40.0)
print(json.dumps({"wall": time.perf_counter() - t0, "points": r.solve_points, "check": r.check_grid,
                  "margin": r.margin, "T_max": r.T_max, "L": r.L, "omega": r.omega, "noise_rms": r.noise_rms}))
"""


def timed(src: Path, m: int) -> dict:
    out = subprocess.run([sys.executable, "-c", ONE, str(src), str(m)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", metavar="REV", help="also time the tuner of this git revision, in the same run")
    ap.add_argument("--repeat", type=int, default=1, help="timings per version (the median is printed)")
    ap.add_argument("--m", type=int, action="append", choices=(4, 2), help="chain lengths (default: 4 and 2)")
    args = ap.parse_args()
    with contextlib.ExitStack() as stack:
        versions = {"this": REPO / "src"}
        if args.baseline:
            versions[args.baseline] = stack.enter_context(baseline_tree(args.baseline)) / "src"
        for m in args.m or (4, 2):
            runs: dict[str, list[dict]] = {name: [] for name in versions}
            for _ in range(args.repeat):
                for name, src in versions.items():  # alternating: a slow minute hits both
                    runs[name].append(timed(src, m))
            walls = {name: statistics.median(r["wall"] for r in rs) for name, rs in runs.items()}
            for name, rs in runs.items():
                r = rs[-1]
                spread = ", ".join(f"{x['wall']:.1f}" for x in rs)
                print(
                    f"m={m} {name}: {walls[name]:6.1f} s wall (runs: {spread}; target <= {TARGETS[m]:.0f} s, "
                    f"ratio {walls[name] / TARGETS[m]:4.2f}); {r['points']} solve points, check grid "
                    f"{r['check']} x2 pieces; check margin {r['margin']:.3g}; omega {r['omega']:.6g}; "
                    f"L = {[float(f'{v:.4g}') for v in r['L']]}; noise: RMS of the top estimate "
                    f"{r['noise_rms']:.4g}" + (" (target <= 110 m/s^3)" if m == 4 else "")
                )
            if args.baseline:
                print(f"m={m} this / {args.baseline}: {walls['this'] / walls[args.baseline]:.2f}")


if __name__ == "__main__":
    main()
