"""``ftq-sweep SPEC --workers 2 --out DIR`` (``--executor serial|process|dask``, ``--scheduler tcp://...``).

Checks the specification against the FMUs first (an unknown or mistyped parameter stops the sweep
before any case runs), then runs every case not yet in ``DIR/metrics.csv``, appending one row per
finished case, shows progress, prints a summary table and plots metrics against the swept
parameters (a heat map for two parameters).  ``DIR`` is keyed by the specification's hash: a folder
holding another specification's results is refused (``--fresh`` discards them).  Exit codes: 0
every case ran and succeeded, 1 some cases failed (all rows are stored) or another error, 2 bad
specification or a stale results folder.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import FtqError
from .executors import run_dask, run_processes, run_serial
from .runner import METRICS, case_parameters
from .spec import load_spec
from .store import ResultsStore, digest


def check_spec(sd: dict, cases) -> None:
    """Every swept name is a settable variable of the base system, with a value of its type
    (checked on the FMUs' model descriptions, nothing instantiated); else SspError (exit 2)."""
    from ..cosim.execution import Execution
    from ..cosim.run import open_model

    with open_model(sd["base_path"], sd.get("parameter_set")) as system:
        for case in cases[:1] or [None]:
            params = case_parameters(sd, case.params) if case else {}
            ex = Execution(system, stop=sd.get("stop"), step=sd.get("step"), parameters=params)
            ex.close()


def run_sweep(
    spec,
    out: Path,
    executor: str = "process",
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = True,
    fresh: bool = False,
) -> ResultsStore:
    from ..systems import ensure_system

    base = ensure_system(spec.base_path())
    cases = spec.cases()
    names = list(cases[0].params) if cases else []
    sd = {**spec.to_dict(), "base_path": str(base), "base_kind": "fmu" if base.suffix.lower() == ".fmu" else "ssp"}
    check_spec(sd, cases)
    store = ResultsStore(out, names, METRICS, digest({k: v for k, v in spec.to_dict().items() if k != "root"}), fresh)
    store.write_meta(spec.to_dict())
    done = store.done(cases)
    todo = [c for c in cases if c.id not in done]
    params = {c.id: c.params for c in cases}
    if executor == "serial" or not todo:
        it = run_serial(sd, todo, str(out))
    elif executor == "process":
        it = run_processes(sd, todo, str(out), workers)
    elif executor == "dask":
        it = run_dask(sd, todo, str(out), workers, scheduler)
    else:
        raise ValueError(f"unknown executor {executor!r}")
    from tqdm import tqdm

    with tqdm(
        total=len(cases), initial=len(cases) - len(todo), unit="case", disable=not progress, desc=spec.name
    ) as bar:
        for row in it:
            store.add(row, params[row["case"]])
            bar.update(1)
            if row["status"] != "ok":
                bar.write(f"{row['case']} failed: {row['error'][:200]}")
    return store


def summary(store: ResultsStore, params: list[str]) -> str:
    rows = store.rows()
    cols = ["case", *params, "status", "rms_X", "settle_ratio", "passed", "wall_s"]
    lines = ["  ".join(f"{c:>14.14}" for c in cols)]
    for r in sorted(rows, key=lambda r: r["case"]):
        cells = []
        for c in cols:
            v = r.get(c, "")
            try:
                v = f"{float(v):.4g}" if c not in ("case", "status", "passed") else v
            except ValueError:
                pass
            cells.append(f"{v:>14.14}")
        lines.append("  ".join(cells))
    ok = sum(r["status"] == "ok" for r in rows)
    lines.append(
        f"{len(rows)} cases: {ok} ok, {len(rows) - ok} failed, {sum(r.get('passed') == 'True' for r in rows)} passed"
    )
    return "\n".join(lines)


def plot(store: ResultsStore, params: list[str], metrics=("rms_X", "settle_ratio")) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = [r for r in store.rows()]
    out = []
    num = [p for p in params if all(_is_num(r[p]) for r in rows)]
    for metric in metrics:
        vals = np.array([float(r[metric]) if r[metric] not in ("", None) else np.nan for r in rows])
        fig, ax = plt.subplots(figsize=(6, 4.5))
        if len(num) >= 2:
            xs = sorted({float(r[num[0]]) for r in rows})
            ys = sorted({float(r[num[1]]) for r in rows})
            grid = np.full((len(ys), len(xs)), np.nan)
            for r, v in zip(rows, vals):
                grid[ys.index(float(r[num[1]])), xs.index(float(r[num[0]]))] = v
            im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{x:.3g}" for x in xs])
            ax.set_yticks(range(len(ys)), [f"{y:.3g}" for y in ys])
            ax.set(xlabel=num[0], ylabel=num[1], title=f"{metric} (blank: failed)")
            fig.colorbar(im, ax=ax)
        elif len(num) == 1:
            x = np.array([float(r[num[0]]) for r in rows])
            order = np.argsort(x)
            ax.plot(x[order], vals[order], "o-")
            ax.set(xlabel=num[0], ylabel=metric, title=metric)
        else:
            ax.bar(range(len(vals)), vals)
            ax.set(xlabel="case", ylabel=metric)
        fig.tight_layout()
        path = store.dir / f"{metric}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        out.append(path)
    return out


def _is_num(v) -> bool:
    try:
        float(v)
        return True
    except (TypeError, ValueError):
        return False


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="ftq-sweep", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("spec", type=Path, help="sweep specification (TOML or JSON)")
    ap.add_argument("--out", type=Path, default=None, help="results folder (default results/<spec name>)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--executor",
        choices=["serial", "process", "dask"],
        default=None,
        help="default: process, or dask with --scheduler",
    )
    ap.add_argument("--scheduler", help="address of a dask.distributed scheduler, e.g. tcp://10.0.0.5:8786")
    ap.add_argument("--fresh", action="store_true", help="discard the results already in --out")
    ap.add_argument("--no-plot", action="store_true")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    try:
        spec = load_spec(a.spec)
        out = a.out or Path("results") / spec.name
        executor = a.executor or ("dask" if a.scheduler else "process")
        store = run_sweep(spec, out, executor, a.workers, a.scheduler, progress=not a.quiet, fresh=a.fresh)
        params = list(spec.cases()[0].params) if spec.cases() else []
        if not a.quiet:
            print(summary(store, params))
            print(f"metrics: {store.path}")
        if not a.no_plot:
            for p in plot(store, params):
                if not a.quiet:
                    print(f"plot: {p}")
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
