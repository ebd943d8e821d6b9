"""Issue 20's figures: self-contained FMUs against light ones, measured in this run.

1. **Size** of each FMU, self-contained (it carries its interpreter) and light (it uses an
   installed Python), and what the carried interpreter adds (target <= 8 MB per FMU).
2. **Start-up**: a 1 s run of FtqPlant in the C host (``tests/hosts/fmi2_host.c``) as a whole
   process (load, start the interpreter, 1000 steps, exit): the self-contained FMU on a machine
   with no Python (a mount namespace hiding every Python, where this runs as root), the light FMU
   with the installed Python (target <= 0.5 s).
3. **Stepping**: ``system.ssp`` (40 s at 1 ms) with either kind of FMU, alternating: the stepping
   alone (initialisation excluded) and ``python master/run.py system.ssp`` in wall time.  In a
   Python host both kinds run in the host's interpreter, so the stepping should agree; the whole
   run also unpacks the bigger archive.

Every figure is the best of ``--repeat`` runs; the machine is shared, so compare the ratios.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def best(cmd: list[str], repeat: int, env: dict | None = None) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        times.append(time.perf_counter() - t0)
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(cmd[:3])} ... failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    from c_host import BARE_ENV, can_hide_python, compile_c_host, host_args, no_python_command, unzip
    from fmpy import read_model_description

    from ftq_fmu.fmu.build import SPECS, build, c_compiler

    with tempfile.TemporaryDirectory(prefix="ftq_travel_") as tmp:
        tmp = Path(tmp)
        kinds = {"self-contained": False, "light": True}
        built = {
            k: {p.stem: p for p in build(dest=tmp / k / "fmus", light=light, quiet=True)} for k, light in kinds.items()
        }
        sizes = {k: {n: p.stat().st_size / 1e6 for n, p in fmus.items()} for k, fmus in built.items()}
        listed = ", ".join(f"{n} {sizes['self-contained'][n]:.2f} (light {sizes['light'][n]:.2f})" for n in SPECS)
        print(f"1. size per FMU (MB): {listed} (target <= 8)")

        host = compile_c_host(tmp / "fmi2_host", c_compiler())
        plant = {}
        for kind in kinds:
            md = read_model_description(str(built[kind]["FtqPlant"]))
            plant[kind] = [str(host), *host_args(unzip(built[kind]["FtqPlant"], tmp / kind / "plant"), md, 1.0)]
        light = best(plant["light"], a.repeat, BARE_ENV)
        if can_hide_python():
            carried = best(no_python_command(plant["self-contained"]), a.repeat, BARE_ENV)
            where = "no Python on the machine"
        else:
            carried = best(plant["self-contained"], a.repeat, BARE_ENV)
            where = "Pythons present (not root: cannot hide them)"
        print(
            f"2. start-up, FtqPlant 1 s in the C host, whole process: self-contained {carried:.3f} s ({where}), "
            f"light {light:.3f} s with the installed Python (target <= 0.5 s)"
        )

        run = [sys.executable, str(ROOT / "master" / "run.py"), "system.ssp", "-q"]
        step = [sys.executable, "-c", STEPPING]
        times = {k: {"wall": [], "stepping": []} for k in kinds}
        for _ in range(a.repeat):  # alternating: the machine is noisy
            for kind in kinds:
                env = {**os.environ, "FTQ_BUILD_DIR": str(tmp / kind)}
                times[kind]["wall"].append(best([*run, "-o", str(tmp / kind / "run.csv")], 1, env))
                out = subprocess.run(step, capture_output=True, text=True, env=env, check=True).stdout
                times[kind]["stepping"].append(float(out.split()[-1]))
        for what in ("stepping", "wall"):
            s, lt = min(times["self-contained"][what]), min(times["light"][what])
            label = "stepping (40 000 steps, initialisation excluded)" if what == "stepping" else "whole run"
            print(f"3. system.ssp, {label}: self-contained {s:.2f} s, light {lt:.2f} s, ratio {s / lt:.3f}")


#: the stepping of system.ssp (40 s at 1 ms) in a child process, initialisation excluded
STEPPING = """
import time
from sspmaster.execution import Execution
from sspmaster.run import open_model
from ftq_fmu.systems import build_system
with open_model(build_system("system")) as system:
    ex = Execution(system, stop=40.0)
    ex.initialize()
    t0 = time.perf_counter()
    for k in range(ex.n_steps):
        ex.algorithm.do_step(ex.t0 + k * ex.h)
    print(time.perf_counter() - t0)
    ex.close()
"""

if __name__ == "__main__":
    main()
