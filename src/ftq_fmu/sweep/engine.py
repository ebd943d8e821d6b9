"""The sweep engine: check a specification, run its missing cases on an executor, store every row.

``run_sweep(spec, out, study, ...)`` is the library's orchestration (``cli.py`` and the project's
scenarios call it).  The engine knows SSPs, FMUs and the generic master; what a case sets and what
its row records come from the ``Study`` it is given (``study.py``), so nothing here imports a model.
"""

from __future__ import annotations

import sys
from pathlib import Path

from sspmaster.errors import OptionError

from .executors import run_dask, run_processes, run_serial
from .spec import SweepSpec, is_experiment, step_sizes
from .store import ResultsStore, StaleStoreError, digest
from .study import GENERIC, Study


def check_spec(sd: dict, cases, study: Study = GENERIC) -> None:
    """Every swept name is a settable variable of the base system, and every one of its values is
    of its type and range; every (step, stop) divides the experiment (checked on the FMUs' model
    descriptions, nothing instantiated) - all before the first case runs; else SspError (exit 2)."""
    from sspmaster.execution import experiment_frame
    from sspmaster.fmus import FmuCache
    from sspmaster.run import check_wiring, open_model

    if not cases:
        return
    first = cases[0].params
    names = [n for n in first if not is_experiment(n)]
    distinct = {n: list({_key(c.params[n]): c.params[n] for c in cases}.values()) for n in names}
    experiments = {
        (p.get("step", sd.get("step")), p.get("stop", sd.get("stop")), tuple(step_sizes(p).items()))
        for p in (c.params for c in cases)
    }
    cache = FmuCache()
    try:
        with open_model(sd["base_path"], sd.get("parameter_set")) as system:
            params = study.case_parameters(sd.get("options", {}), first)
            for i, (step, stop, sizes) in enumerate(sorted(experiments, key=repr)):
                h = experiment_frame(system, None, stop, step)[2]
                wiring = check_wiring(system, cache, h, parameters=params, step_sizes=dict(sizes))
                for name, values in distinct.items() if i == 0 else ():
                    for value in values:
                        wiring.resolve_parameter(name, value)
    finally:
        cache.close()


def _key(value):
    return (type(value).__name__, repr(value))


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
    hashed = {k: v for k, v in spec.to_dict().items() if k not in ("root", "max_cases")}
    base_sha256 = content_sha256(base)  # the model itself: a changed SSP or FMU is another sweep
    spec_hash = digest({**hashed, "study": study.name, "base_sha256": base_sha256})
    if executor not in ("serial", "process", "dask"):
        raise OptionError(f"unknown executor {executor!r}; choose serial, process or dask")
    if not fresh:
        check_base(Path(out), base, base_sha256)
    store = ResultsStore(out, names, study.columns, spec_hash, fresh)  # locks the folder: one sweep at a time
    with store:
        store.expect(cases)  # rows of other cases, or of other values, are not this sweep's
        store.write_meta({**spec.to_dict(), "base_sha256": base_sha256})
        done = store.done(cases)
        todo = [c for c in cases if c.id not in done]
        params = {c.id: c.params for c in cases}
        if executor == "serial" or not todo:
            it = run_serial(sd, todo, str(out), study)
        elif executor == "process":
            it = run_processes(sd, todo, str(out), workers, study)
        else:
            it = run_dask(sd, todo, str(out), workers, scheduler, study)
        from tqdm import tqdm

        with tqdm(
            total=len(cases),
            initial=len(cases) - len(todo),
            unit="case",
            disable=not progress or not sys.stderr.isatty(),  # a bar only on a terminal, never in a pipe
            desc=spec.name,
        ) as bar:
            try:
                for row in it:
                    store.add(row, params[row["case"]])
                    bar.update(1)
                    if row["status"] != "ok":
                        bar.write(f"{row['case']} failed: {row['error'][:200]}")
            finally:
                it.close()  # an interrupt: the workers are stopped before the store is released
    return store


def content_sha256(path: Path) -> str:
    """The SHA-256 of a model: an archive's or FMU's bytes, or every file of an SSP folder (by name)."""
    import hashlib

    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        h.update(str(f.relative_to(path) if path.is_dir() else f.name).encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def check_base(out: Path, base: Path, sha256: str) -> None:
    """Refuse a folder whose results were measured on another version of the base model."""
    import json

    meta, metrics = out / "sweep.json", out / "metrics.csv"
    if not (meta.is_file() and metrics.is_file() and metrics.stat().st_size):
        return
    try:
        held = json.loads(meta.read_text()).get("base_sha256")
    except ValueError:
        return  # the store says what is wrong with it
    if held is not None and held != sha256:
        raise StaleStoreError(
            f"{out} holds results of another version of the base model {base} (SHA-256 {held[:12]}... then, "
            f"{sha256[:12]}... now): its rows are not this model's; use another --out, or --fresh to discard them"
        )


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
    """One PNG per metric against the swept parameters (``sspmaster.plotting.plot_metric``)."""
    from sspmaster.plotting import plot_metric

    rows = store.rows()
    return [plot_metric(rows, params, metric, store.dir / f"{metric}.png") for metric in metrics]
