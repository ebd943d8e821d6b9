"""The sweep engine: check a specification, run its missing cases on an executor, store every row.

``run_sweep(spec, out, study, ...)`` is the library's orchestration (``cli.py`` and the project's
scenarios call it).  The engine knows SSPs, FMUs and the generic master; what a case sets and what
its row records come from the ``Study`` it is given (``study.py``), so nothing here imports a model.
"""

from __future__ import annotations

from pathlib import Path

from .executors import run_dask, run_processes, run_serial
from .spec import SweepSpec
from .store import ResultsStore, digest
from .study import GENERIC, Study


def check_spec(sd: dict, cases, study: Study = GENERIC) -> None:
    """Every swept name is a settable variable of the base system, with a value of its type
    (checked on the FMUs' model descriptions, nothing instantiated); else SspError (exit 2)."""
    from ..cosim.execution import Execution
    from ..cosim.run import open_model

    with open_model(sd["base_path"], sd.get("parameter_set")) as system:
        for case in cases[:1] or [None]:
            params = study.case_parameters(sd.get("options", {}), case.params) if case else {}
            ex = Execution(system, stop=sd.get("stop"), step=sd.get("step"), parameters=params)
            ex.close()


def run_sweep(
    spec: SweepSpec,
    out: Path,
    study: Study = GENERIC,
    executor: str = "process",
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = True,
    fresh: bool = False,
) -> ResultsStore:
    """Run every case of ``spec`` not yet in the store ``out``, measured by ``study``."""
    base = Path(study.resolve(spec))
    cases = spec.cases()
    names = list(cases[0].params) if cases else []
    sd = {**spec.to_dict(), "base_path": str(base), "base_kind": "fmu" if base.suffix.lower() == ".fmu" else "ssp"}
    check_spec(sd, cases, study)
    spec_hash = digest({**{k: v for k, v in spec.to_dict().items() if k != "root"}, "study": study.name})
    store = ResultsStore(out, names, study.columns, spec_hash, fresh)
    store.write_meta(spec.to_dict())
    done = store.done(cases)
    todo = [c for c in cases if c.id not in done]
    params = {c.id: c.params for c in cases}
    if executor == "serial" or not todo:
        it = run_serial(sd, todo, str(out), study)
    elif executor == "process":
        it = run_processes(sd, todo, str(out), workers, study)
    elif executor == "dask":
        it = run_dask(sd, todo, str(out), workers, scheduler, study)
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


def summary(store: ResultsStore, params: list[str], columns=()) -> str:
    """A table of the stored rows: case, swept values, status, ``columns`` (metrics), wall time."""
    rows = store.rows()
    cols = ["case", *params, "status", *columns, "wall_s"]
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
    passed = f", {sum(r.get('passed') == 'True' for r in rows)} passed" if "passed" in store.columns else ""
    lines.append(f"{len(rows)} cases: {ok} ok, {len(rows) - ok} failed{passed}")
    return "\n".join(lines)


def plot(store: ResultsStore, params: list[str], metrics=("sim_time",)) -> list[Path]:
    """One PNG per metric against the swept parameters (a heat map for two)."""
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
