"""What the FMUs' call checks cost (``native/ftq_guard.c``), measured in one run against a baseline.

The same master (this tree's) steps ``system.ssp`` (40 s at 1 ms, initialisation excluded) twice
over, alternating: with this tree's FMUs, and with the FMUs the ``--baseline`` revision builds
(checked out into a temporary worktree, built there with its own sources).  Both archives hold the
same SSD and parameter sets; only the FMUs differ.  Target: within 3 % (ratio <= 1.03).

Wall time on a noisy machine moves by more than 3 % between runs, so the script also counts
instructions, which do not move (valgrind's callgrind, where it is installed): each FMU of the
system alone in the tests' C host (``tests/hosts/fmi2_host.c``, no Python in the host), stepped
200 and 1200 steps; the difference is the cost of 1000 steps, loader, checks and slave together.

    python benchmarks/guard.py [--baseline ab4d115] [--stop 40] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from multirate import stepping  # noqa: E402
from performance import baseline_tree  # noqa: E402

#: run with the baseline's sources on the path: its FMUs, then the system archive of them
BUILD = """
import sys
from pathlib import Path
from ftq_fmu.systems import build_system
print(build_system("system", dest=Path(sys.argv[1]) / "system.ssp", fmu_dir=Path(sys.argv[1]) / "fmus"))
"""


def instructions_per_step(fmu: Path, work: Path, label: str) -> float:
    """Instructions one step of ``fmu`` costs in the C host (callgrind: 1200 steps less 200)."""
    import fmpy
    from fmpy import read_model_description

    host = work / "fmi2_host"
    if not host.exists():
        headers = Path(fmpy.__file__).parent / "c-code"
        src = ROOT / "tests" / "hosts" / "fmi2_host.c"
        subprocess.run(["cc", "-O2", f"-I{headers}", "-o", str(host), str(src), "-ldl"], check=True)
    md = read_model_description(str(fmu))
    folder = work / f"{label}-{fmu.stem}"
    shutil.unpack_archive(str(fmu), folder, "zip")
    outs = ",".join(str(v.valueReference) for v in md.modelVariables if v.causality == "output")
    counts = []
    for steps in (200, 1200):
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={work / 'callgrind.out'}", str(host)]
        cmd += [str(folder), md.coSimulation.modelIdentifier, md.guid, "0.001", str(steps * 1e-3), outs]
        proc = subprocess.run(cmd, capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"}, timeout=1200)
        counts.append(int(re.search(r"Collected : (\d+)", proc.stderr).group(1)))
    return (counts[1] - counts[0]) / 1000


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default="ab4d115", help="git revision whose FMUs are the baseline")
    ap.add_argument("--stop", type=float, default=40.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--callgrind",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="count instructions with valgrind's callgrind (default: where valgrind is installed)",
    )
    a = ap.parse_args()
    from ftq_fmu.fmu.build import default_fmu_dir
    from ftq_fmu.systems import build_system

    ours_archive = build_system("system")
    with baseline_tree(a.baseline) as base, tempfile.TemporaryDirectory(prefix="ftq_guard_") as tmp:
        env = {**os.environ, "PYTHONPATH": str(base / "src"), "FTQ_BUILD_DIR": tmp}
        proc = subprocess.run([sys.executable, "-c", BUILD, tmp], capture_output=True, text=True, env=env, cwd=base)
        if proc.returncode != 0:
            raise SystemExit(f"building the baseline's FMUs failed:\n{proc.stderr[-3000:]}")
        theirs_archive = Path(proc.stdout.split()[-1])
        if a.callgrind if a.callgrind is not None else shutil.which("valgrind"):
            print("instructions per step, each FMU alone in the C host (callgrind):")
            for fmu in sorted(Path(tmp, "fmus").glob("*.fmu")):
                mine = default_fmu_dir() / fmu.name
                o = instructions_per_step(mine, Path(tmp), "ours")
                t = instructions_per_step(fmu, Path(tmp), "theirs")
                print(f"  {fmu.stem}: this tree {o:,.0f}, {a.baseline} {t:,.0f}, ratio {o / t:.4f}")
        ours, theirs = [], []
        for _ in range(a.repeat):  # alternating: the machine is noisy
            ours.append(stepping(ROOT / "src", ours_archive, a.stop))
            theirs.append(stepping(ROOT / "src", theirs_archive, a.stop))
    n = round(a.stop / 1e-3)
    o, t = min(ours), min(theirs)
    print(
        f"stepping of system.ssp ({n} steps) by this master: this tree's FMUs {o:.2f} s ({o / n * 1e6:.1f} us/step), "
        f"{a.baseline}'s FMUs {t:.2f} s ({t / n * 1e6:.1f} us/step), ratio {o / t:.3f} (target <= 1.03)"
    )


if __name__ == "__main__":
    main()
