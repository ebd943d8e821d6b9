"""Loading a system of 10^5 connections (target: at most 10 s), measured in one run.

The system (``tests/wide_system.py``): component ``a`` with n Real outputs feeds component ``b`` with
n Real inputs, one connection each; the FMUs hold only their model descriptions.  "Loading" is what
a run does before it instantiates anything: open the archive, read and check the SSD, extract and
read each FMU's model description, check the wiring and lay out its stores (``open_model`` and
``Execution``).  Each repeat runs in a fresh interpreter, as a user's run does; the best and the
median are printed with their ratio to the 10 s target.

    python benchmarks/wide.py [--n 100000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from wide_system import description_fmu, write_ssp  # noqa: E402

TARGET = 10.0  # s, issue: 10^5 connections load in at most 10 s

#: in a child: the time from the first import to a loaded ``Execution``, and its size
LOAD = """
import sys, time
t0 = time.perf_counter()
from sspmaster.execution import Execution
from sspmaster.run import open_model
with open_model(sys.argv[1]) as system:
    ex = Execution(system, stop=1.0, step=0.1)
    links = len(ex.wiring.links)
    ex.close()
print(time.perf_counter() - t0, links)
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000, help="connections (default 10^5)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="ftq_wide_") as tmp:
        tmp = Path(tmp)
        ssp = write_ssp(
            tmp / "wide.ssp",
            args.n,
            description_fmu(tmp / "Source.fmu", args.n, "output"),
            description_fmu(tmp / "Sink.fmu", args.n, "input"),
        )
        print(f"system: {args.n:,} connections, {ssp.stat().st_size / 1e6:.1f} MB archive")
        times = []
        for i in range(args.repeat):
            out = subprocess.run([sys.executable, "-c", LOAD, str(ssp)], check=True, capture_output=True, text=True)
            seconds, links = out.stdout.split()
            assert int(links) == args.n, out.stdout
            times.append(float(seconds))
            print(f"  load {i + 1}: {float(seconds):6.2f} s")
    best, median = min(times), statistics.median(times)
    print(f"best {best:.2f} s, median {median:.2f} s; ratio to the {TARGET:.0f} s target: {median / TARGET:.2f}")
    return 0 if median <= TARGET else 1


if __name__ == "__main__":
    sys.exit(main())
