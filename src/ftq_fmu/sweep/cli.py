"""``python -m ftq_fmu.sweep SPEC --workers 2 --out DIR`` (``--executor serial|process|dask``,
``--scheduler tcp://...``); the project's ``ftq-sweep`` is the same with the quadrotor's study.

Checks the specification against the FMUs first (an unknown or mistyped parameter stops the sweep
before any case runs), then runs every case not yet in ``DIR/metrics.csv``, appending one row per
finished case, shows progress, prints a summary table and plots metrics against the swept
parameters (a heat map for two parameters).  ``DIR`` is keyed by the specification's hash: a folder
holding another specification's results is refused (``--fresh`` discards them).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sspmaster.errors import Interrupted
from sspmaster.interrupts import handled

from ..errors import FtqError
from ..options import MAX_WORKERS, add_version, folder, plain, workers
from .engine import plot, run_sweep, summary
from .spec import MAX_CASES, load_spec
from .study import GENERIC, Study

EXIT_CODES = (
    "exit codes: 0 every case ran and succeeded, 1 some cases failed (all rows are stored) or another "
    "error, 2 bad specification or a stale results folder, 4 the results folder is being written by "
    "another sweep or cannot be written, 130/143 interrupted by SIGINT/SIGTERM (the workers are "
    "stopped, every finished case is stored, and the same command continues where it stopped)"
)


def main(argv=None, study: Study = GENERIC, prog: str = "python -m ftq_fmu.sweep") -> int:
    """The sweep command line, measuring with ``study``."""
    ap = argparse.ArgumentParser(prog=prog, description=plain(__doc__), epilog=EXIT_CODES)
    ap.add_argument("spec", type=Path, help="sweep specification (TOML or JSON)")
    ap.add_argument("--out", type=folder, default=None, help="results folder (default results/<spec name>)")
    ap.add_argument("--workers", type=workers, default=2, help=f"worker processes, 1 to {MAX_WORKERS} (default 2)")
    ap.add_argument(
        "--executor",
        choices=["serial", "process", "dask"],
        default=None,
        help="default: process, or dask with --scheduler",
    )
    ap.add_argument("--scheduler", help="address of a dask.distributed scheduler, e.g. tcp://10.0.0.5:8786")
    ap.add_argument("--fresh", action="store_true", help="discard the results already in --out")
    ap.add_argument(
        "--max-cases",
        type=int,
        default=MAX_CASES,
        help="refuse a sweep of more cases than this before generating them (default %(default)s)",
    )
    ap.add_argument("--no-plot", action="store_true", help="draw no plots of the metrics")
    ap.add_argument("--quiet", action="store_true", help="print nothing but errors (no progress, no summary)")
    add_version(ap)
    a = ap.parse_args(argv)
    with handled():
        return _main(a, study)


def _main(a, study: Study) -> int:
    out = a.out
    try:
        spec = load_spec(a.spec, study.options, a.max_cases)
        out = a.out or Path("results") / spec.name
        executor = a.executor or ("dask" if a.scheduler else "process")
        store = run_sweep(spec, out, study, executor, a.workers, a.scheduler, progress=not a.quiet, fresh=a.fresh)
        params = list(spec.cases()[0].params) if spec.cases() else []
        if not a.quiet:
            print(summary(store, params, study.summary_columns))
            print(f"metrics: {store.path}")
        if not a.no_plot:
            for p in plot(store, params, study.plot_metrics):
                if not a.quiet:
                    print(f"plot: {p}")
    except Interrupted as exc:
        where = f"; the finished cases are in {out / 'metrics.csv'}, the same command continues" if out else ""
        print(f"error: {exc}{where}", file=sys.stderr)
        return exc.exit_code
    except FtqError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    failed = [r["case"] for r in store.rows() if r["status"] != "ok"]
    if failed:
        print(
            f"error: {len(failed)} of {len(store.rows())} cases failed: {', '.join(failed[:10])}"
            f"{' ...' if len(failed) > 10 else ''} (their errors are in {store.path})",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
