"""FMI 3.0 builds against FMI 2.0 builds, in one run (issue: FMI 3.0).

1. **Same numbers**: each of the five FMUs simulated by fmpy for 1 s in both builds: the largest
   difference of any output (expected 0).
2. **Stepping** of ``system.ssp`` (40 s at 1 ms, initialisation excluded) with 3.0 FMUs and with
   2.0 FMUs in our master, alternating, best of ``--repeat``; and whether the two CSVs are equal.

    python benchmarks/fmi3.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: the stepping of a system archive (40 s at 1 ms) in a child process, initialisation excluded
STEPPING = """
import sys, time
from sspmaster.execution import Execution
from sspmaster.run import open_model
with open_model(sys.argv[1]) as system:
    ex = Execution(system, stop=40.0)
    ex.initialize()
    t0 = time.perf_counter()
    for k in range(ex.n_steps):
        ex.algorithm.do_step(ex.t0 + k * ex.h)
    print(time.perf_counter() - t0)
    ex.close()
"""


def main() -> None:
    from fmpy import simulate_fmu

    from ftq_fmu.fmu.build import SPECS, build
    from ftq_fmu.systems import build_system

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="ftq_bench_fmi3_") as tmp:
        tmp = Path(tmp)
        two = {p.stem: p for p in build(dest=tmp / "fmi2")}
        three = {p.stem: p for p in build(dest=tmp / "fmi3", fmi=3)}
        print("1. largest difference of any output, FMI 3.0 build against FMI 2.0 build (fmpy, 1 s at 1 ms):")
        for name in sorted(SPECS):
            r2 = simulate_fmu(str(two[name]), stop_time=1.0, output_interval=1e-3)
            r3 = simulate_fmu(str(three[name]), stop_time=1.0, output_interval=1e-3)
            names = [n for n in r2.dtype.names if n != "time"]
            worst = max(float(np.max(np.abs(r2[n] - r3[n]))) for n in names)
            print(f"   {name:18s} {len(names):3d} outputs, largest difference {worst:.3g}")
        archives = {
            "2.0": build_system("system", dest=tmp / "system2.ssp", fmu_dir=tmp / "fmi2"),
            "3.0": build_system("system", dest=tmp / "system3.ssp", fmu_dir=tmp / "fmi3", fmi=3),
        }
        times: dict[str, list[float]] = {k: [] for k in archives}
        for _ in range(a.repeat):  # alternating: the machine is noisy
            for kind, archive in archives.items():
                out = subprocess.run([sys.executable, "-c", STEPPING, str(archive)], capture_output=True, text=True)
                out.check_returncode()
                times[kind].append(float(out.stdout.split()[-1]))
        t2, t3 = min(times["2.0"]), min(times["3.0"])
        print(
            f"2. system.ssp stepping (40 000 steps): FMI 3.0 {t3:.2f} s, FMI 2.0 {t2:.2f} s, ratio {t3 / t2:.2f} "
            f"(best of {a.repeat}; ranges {min(times['3.0']):.2f}-{max(times['3.0']):.2f} and "
            f"{min(times['2.0']):.2f}-{max(times['2.0']):.2f} s)"
        )
        csvs = {}
        for kind, archive in archives.items():
            csvs[kind] = tmp / f"run{kind}.csv"
            cmd = [sys.executable, str(ROOT / "master" / "run.py"), str(archive), "-q", "--variables", "all"]
            subprocess.run([*cmd, "-o", str(csvs[kind])], check=True, capture_output=True)
        same = csvs["2.0"].read_bytes() == csvs["3.0"].read_bytes()
        print(f"3. system.ssp, every output recorded: the two CSVs are {'byte-identical' if same else 'DIFFERENT'}")


if __name__ == "__main__":
    main()
