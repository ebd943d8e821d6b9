"""What the FMUs' call checks cost (``native/ftq_guard.h``), measured in one run against a baseline.

The same master (this tree's) steps ``system.ssp`` (40 s at 1 ms, initialisation excluded) twice
over, alternating: with this tree's FMUs, and with the FMUs the ``--baseline`` revision builds
(checked out into a temporary worktree, built there with its own sources).  Both archives hold the
same SSD and parameter sets; only the FMUs differ.  Target: within 3 % (ratio <= 1.03).

    python benchmarks/guard.py [--baseline ab4d115] [--stop 40] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default="ab4d115", help="git revision whose FMUs are the baseline")
    ap.add_argument("--stop", type=float, default=40.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    from ftq_fmu.systems import build_system

    ours_archive = build_system("system")
    with baseline_tree(a.baseline) as base, tempfile.TemporaryDirectory(prefix="ftq_guard_") as tmp:
        env = {**os.environ, "PYTHONPATH": str(base / "src"), "FTQ_BUILD_DIR": tmp}
        proc = subprocess.run([sys.executable, "-c", BUILD, tmp], capture_output=True, text=True, env=env, cwd=base)
        if proc.returncode != 0:
            raise SystemExit(f"building the baseline's FMUs failed:\n{proc.stderr[-3000:]}")
        theirs_archive = Path(proc.stdout.split()[-1])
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
