"""The paper's experiments (Sec. 5) as named experiments, their figures (Figs. 4-13) and a report.

Every experiment runs through the real FMUs and master:

| experiment    | runs                                                                 | figures        |
|---------------|----------------------------------------------------------------------|----------------|
| fl_vs_pid     | ``system.ssp`` and ``ssp/system_pid.ssp``                             | fig04          |
| estimation    | ``system.ssp`` (initial errors 1 m on X, Y, 0.1 rad on psi; T_max 2.65 s) | fig05, 06, 07 |
| noise         | ``system.ssp --parameter-set noise`` (noise 0.001 on the differentiator's inputs) | fig08 ... fig12 |
| impulse       | ``system.ssp --scenario ssp/scenarios/impulse.toml``                  | fig13          |
| sensitivity   | a sweep of ``system.ssp`` over the step h and the differentiator sub-steps | sensitivity |
| claims        | ``claims.py``: convergence from an offset, a fast lateral move      | claim_offset, claim_tilt |

The figure numbers are the paper's (Figs. 9-12: one channel each); report.md opens with the
claims table (``claims.claims``).

The package, one job a module: ``registry`` (the experiments, their titles and criteria),
``isolation`` (the runs in worker processes of their own), ``figure_data`` (the arrays of Figs. 4-13
from the results; ``plots.draw`` draws them, in worker processes while the sweeps run: ``drawing``),
``maps`` (the sweeps behind the maps), ``report`` (report.md and report.json); this module runs them
in order (``build_all``) and is the command line.

``ftq-figures --out DIR`` runs them all and writes ``DIR/figNN.png`` (and ``.pdf``) and
``DIR/report.md``.  ``build_all`` returns, for each figure, the arrays it plotted, so tests can
compare them with the runs' results.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sspmaster.interrupts import handled
from sspmaster.outputs import OutputSet

from .. import claims
from ..core.channels import NAMES as CH  # noqa: F401 - the channels of every figure
from ..errors import FtqError
from ..options import MAX_WORKERS, add_version, folder, workers
from ..systems import archive_path
from .drawing import DrawnAside
from .figure_data import IMPULSE_NOTE, Figure, err, est_err, figures, true_derivative  # noqa: F401 - the figures' data
from .isolation import run_isolated
from .maps import SENSITIVITY_NOTE, controller_sampling, robustness_map, sensitivity  # noqa: F401
from .registry import CRITERION, IMPULSE_WINDOW, NOISE_NOTE, RECOVERY_S, TITLES, Run, runs  # noqa: F401
from .report import Made, alpha40_evidence, report_data, report_markdown
from .sampling import runs as sampling_runs
from .sampling import sampling_study


def build_all(out: Path, workers: int = 2, progress: bool = True, robustness: bool = True) -> dict:
    """Run every experiment, draw every figure, write report.md and report.json; return what was made."""
    out = Path(out)
    outs = OutputSet()  # the reports are checked and locked before the runs, written at the end
    outs.add(out / "report.md", "report")
    outs.add(out / "report.json", "report")
    try:
        return _build_all(out, workers, progress, robustness, outs)
    finally:
        outs.discard()


def _build_all(out: Path, workers: int, progress: bool, robustness: bool, outs: OutputSet) -> dict:
    from tqdm import tqdm

    res = {}
    todo = runs() + claims.runs(Run, archive_path) + sampling_runs()
    bar_off = not progress or not sys.stderr.isatty()  # a bar only on a terminal, never in a pipe
    with tqdm(total=len(todo) + 2 + robustness, desc="experiments", unit="run", disable=bar_off) as bar:
        for r in run_isolated(todo, workers):
            res[r.name] = r
            bar.update(1)
        res = {r.name: res[r.name] for r in todo}  # in the table's order (claim_tilt's lines too), not as they ended
        figs = figures(res) + claims.figures(res, Figure)
        aside = DrawnAside(figs, out, workers)  # drawn while the sweeps run
        try:
            sens = sensitivity(out, workers)
            bar.update(1)
            study = sampling_study(res, out)
            sampling = controller_sampling(out, workers)
            bar.update(1)
            rob = robustness_map(out, workers) if robustness else None
            bar.update(1)
            aside.wait()
        finally:
            aside.close()
    verdicts = claims.claims(res, sens, study, IMPULSE_WINDOW)
    made = Made(res, figs, sens, sampling, rob, verdicts, alpha40_evidence(res), study)
    outs.add(out / "report.md").write_text(report_markdown(made))
    outs.add(out / "report.json").write_text(json.dumps(report_data(made), indent=2) + "\n")
    outs.commit()
    return {
        "runs": res,
        "figures": {f.name: f for f in figs},
        "sensitivity": sens,
        "controller_sampling": sampling,
        "sampling_study": study,
        "robustness": rob,
        "report": out / "report.md",
        "report_json": out / "report.json",
        "evidence": made.evidence,
        "claims": made.claims,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="ftq-figures",
        description="Run the paper's experiments and draw Figs. 4-13.",
        epilog="exit codes: 0 every run and figure made, 1 a run failed or another error, 2 a bad option, "
        "4 an output cannot be written, 130/143 interrupted by SIGINT/SIGTERM (nothing half-written)",
    )
    ap.add_argument("--out", type=folder, default=Path("results/figures"), help="default: results/figures")
    ap.add_argument("--workers", type=workers, default=2, help=f"worker processes, 1 to {MAX_WORKERS} (default 2)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar and no list of what was made")
    add_version(ap)
    ap.add_argument("--no-robustness", action="store_true", help="skip the alpha x noise map (36 runs)")
    ap.add_argument(
        "--table",
        type=Path,
        metavar="REPORT_JSON",
        help="print the claims table of a report.json written before; run nothing",
    )
    a = ap.parse_args(argv)
    if a.table is not None:
        return print_table(a.table)

    try:
        with handled():
            done = build_all(a.out, a.workers, progress=not a.quiet, robustness=not a.no_robustness)
    except FtqError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    if not a.quiet:
        print(f"report: {done['report']}, {done['report_json']}")
        for f in done["figures"].values():
            print(f"figure: {f.path}")
    return 0


def print_table(path: Path) -> int:
    """``ftq-figures --table``: the claims table of the report.json at ``path``, in Markdown."""
    from .table import claims_table

    try:
        table = claims_table(json.loads(path.read_text()))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"error: {path}: not a report.json of ftq-figures ({exc})", file=sys.stderr)
        return 1
    try:
        print(table)
    except BrokenPipeError:  # | head: the reader has what it wanted; nothing more to flush at exit
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


if __name__ == "__main__":
    sys.exit(main())
