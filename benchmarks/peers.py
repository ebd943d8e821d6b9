"""The same work in every host here: ``system.ssp`` (four pythonfmu FMUs, 40 s at 1 ms) in one run.

Each host runs in a process of its own, the whole run timed from outside (start-up, loading,
initialisation, 40 000 steps, its results written where it writes any): our master
(``python master/run.py system.ssp``, its default recording to CSV), fmpy's ``simulate_ssp``
(every output kept in memory; it cannot run the whole 40 s: it couples the components in sequence,
not as the Jacobi scheme the loop is designed for, and after the hover hold the controller's state
reconstruction leaves its domain (sin theta = -1.03: its doStep is discarded), so it runs the first
``FMPY_STOP`` s and its per-step cost is from those steps), libcosim through libcosimpy (no
observer), and the ecos command line (``ecos simulate``, every output to CSV).  Prints each one's
wall time and per-step cost; best of ``--repeat``, hosts alternating (the machine is noisy).

    python benchmarks/peers.py [--repeat 2]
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
STOP, H = 40.0, 1e-3
FMPY_STOP = 2.5  # fmpy's simulate_ssp: inside the hover hold (T_max = 2.65 s)

FMPY = """
import sys
from fmpy.ssp.simulation import simulate_ssp
simulate_ssp(sys.argv[1], stop_time=float(sys.argv[2]), step_size=float(sys.argv[3]))
"""
LIBCOSIM = """
import sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
log_output_level(CosimLogLevel.ERROR)
ex = CosimExecution.from_ssp_file(sys.argv[1], step_size=round(float(sys.argv[3]) * 1e9))  # integer nanoseconds
ex.simulate_until(round(float(sys.argv[2]) * 1e9))
"""


def timed(cmd: list[str], cwd: Path, env: dict | None = None) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[:3]} failed ({proc.returncode}): {proc.stderr[-1500:]}")
    return wall


def main() -> None:
    from ecos_host import ecos_env

    from ftq_fmu.systems import build_system

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    archive = build_system("system")
    with tempfile.TemporaryDirectory(prefix="ftq_peers_") as tmp:
        tmp = Path(tmp)
        hosts = {
            "ours (master/run.py)": (
                [sys.executable, str(ROOT / "master" / "run.py"), str(archive), "-q", "-o", str(tmp / "ours.csv")],
                None,
            ),
            "fmpy simulate_ssp": ([sys.executable, "-c", FMPY, str(archive), str(FMPY_STOP), str(H)], None),
            "libcosim (libcosimpy)": ([sys.executable, "-c", LIBCOSIM, str(archive), str(STOP), str(H)], None),
        }
        try:
            from ecos_host import ecos_package_dir

            exe = tmp / "ecos"
            exe.write_bytes((ecos_package_dir() / "binaries" / "ecos").read_bytes())
            exe.chmod(0o755)
            cmd = [str(exe), "simulate", "--path", str(archive), "--stepSize", str(H), "--stopTime", str(STOP)]
            hosts["ecos (command line)"] = (cmd, ecos_env(dict(os.environ)))
        except Exception as exc:  # noqa: BLE001 - reported, the others still run
            print(f"ecos: not run ({exc})")
        times: dict[str, list[float]] = {k: [] for k in hosts}
        for _ in range(a.repeat):
            for name, (cmd, env) in hosts.items():
                times[name].append(timed(cmd, tmp, env))
        steps = {k: round((FMPY_STOP if k.startswith("fmpy") else STOP) / H) for k in hosts}
        best = {k: min(v) for k, v in times.items()}
        cost = {k: best[k] / steps[k] * 1e6 for k in best}
        ours = cost["ours (master/run.py)"]
        print(f"system.ssp at 1 ms, whole process, best of {a.repeat}:")
        print(f"  {'host':24s} {'steps':>6s} {'wall [s]':>9s} {'per step [us]':>14s} {'vs ours':>8s}  runs [s]")
        for name in sorted(best, key=cost.get):
            runs = ", ".join(f"{x:.2f}" for x in times[name])
            ratio = cost[name] / ours
            print(f"  {name:24s} {steps[name]:6d} {best[name]:9.2f} {cost[name]:14.1f} {ratio:8.2f}  {runs}")
        print(f"fastest per step: {min(cost, key=cost.get)}")


if __name__ == "__main__":
    main()
