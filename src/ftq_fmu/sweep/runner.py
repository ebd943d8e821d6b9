"""Run one case of a sweep: the function every executor calls (picklable, top level).

What a case sets and records comes from its ``Study`` (``study.py``); nothing here knows a model.

Each worker process keeps, for its lifetime, the extracted SSP package, the parsed system and the
extracted FMUs (``FmuCache``), so a case costs instantiation and stepping only.  FMU instances are
not reused through ``fmi2Reset``: pythonfmu slaves do not implement a reset that restores their
initial state, so a fresh instance per case is the safe choice.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
import time
from pathlib import Path

from ..errors import FtqError
from .spec import step_sizes
from .study import GENERIC, Study

_WORKER: dict = {}
MODEL_KEY = "model_sha256"  # in a shipped spec: the base model's content hash (no path)
TIMESERIES_KEY = "_timeseries_csv"  # in a shipped case's row: its time series as CSV text


def model_bytes(path: str | Path) -> tuple[bytes, str]:
    """The base model as bytes (an SSP folder zipped in memory) and their SHA-256."""
    import hashlib
    import io
    import zipfile

    path = Path(path)
    if path.is_dir():
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
            for f in sorted(path.rglob("*")):
                if f.is_file():
                    zf.write(f, f.relative_to(path).as_posix())
        data = buf.getvalue()
    else:
        data = path.read_bytes()
    return data, hashlib.sha256(data).hexdigest()


def shipped_model(data: bytes, digest: str, fmu: bool) -> Path:
    """The shipped model, written once per worker under the temporary folder, named by its hash."""
    import hashlib
    import os

    folder = Path(tempfile.gettempdir()) / f"ftq_model_{digest[:16]}"
    path = folder / ("model.fmu" if fmu else "model.ssp")
    if not path.is_file():
        if hashlib.sha256(data).hexdigest() != digest:
            raise FtqError(f"the shipped model does not match its hash {digest[:16]}")
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f".model.{os.getpid()}.tmp"
        tmp.write_bytes(data)
        os.replace(tmp, path)
    return path


def _worker_state(ssp: str, parameter_set: str | None = None):
    """(system, fmu cache) of this process for ``ssp`` with its parameter sets ``parameter_set``;
    extracted once."""
    from sspmaster.fmus import FmuCache
    from sspmaster.ssp.archive import safe_extract
    from sspmaster.ssp.reader import load_system

    key = (str(Path(ssp).resolve()), parameter_set)
    if key not in _WORKER:
        path = Path(ssp)
        cache = FmuCache()
        atexit.register(cache.close)
        if path.suffix.lower() == ".fmu":
            from sspmaster.run import fmu_system

            _WORKER[key] = (fmu_system(path), cache)
            return _WORKER[key]
        if path.is_dir():
            root = path
        else:
            root = Path(tempfile.mkdtemp(prefix="ftq_sweep_"))
            safe_extract(path, root)
            atexit.register(shutil.rmtree, root, True)
        _WORKER[key] = (load_system(root, parameter_set=parameter_set), cache)
    return _WORKER[key]


def run_shipped_case(
    spec: dict, case_id: str, params: dict, data: bytes, keep_timeseries: bool, study: Study = GENERIC
) -> dict:
    """``run_case`` on a worker that has the model only as bytes; the time series comes back in the row."""
    fmu = spec.get("base_kind") == "fmu"
    local = {**spec, "base_path": str(shipped_model(data, spec[MODEL_KEY], fmu))}
    if not keep_timeseries:
        return run_case(local, case_id, params, None, study)
    with tempfile.TemporaryDirectory(prefix="ftq_case_") as tmp:
        row = run_case(local, case_id, params, tmp, study)
        csv = Path(tmp) / "cases" / f"{case_id}.csv"
        if csv.is_file():
            row[TIMESERIES_KEY] = csv.read_text()
    return row


def run_case(spec: dict, case_id: str, params: dict, out_dir: str | None = None, study: Study = GENERIC) -> dict:
    """Run one case and return its row: status, error, wall time, the parameters and the study's metrics."""
    from sspmaster.run import run_system

    t0 = time.perf_counter()
    row: dict = {"case": case_id, **params}
    options = spec.get("options", {})
    try:
        system, cache = _worker_state(spec["base_path"], spec.get("parameter_set"))
        step = params.get("step", spec.get("step"))
        stop = params.get("stop", spec.get("stop"))
        path = Path(out_dir) / "cases" / f"{case_id}.csv" if out_dir and spec.get("timeseries") else None
        parameters = study.case_parameters(options, params)
        sizes = step_sizes(params)
        res = run_system(
            system, stop=stop, step=step, parameters=parameters, output=path, fmu_cache=cache, step_sizes=sizes
        )
        row.update(study.metrics(res.results, options))
        row["sim_time"] = float(res.results.time[-1])
        row["status"] = "ok"
        row["error"] = ""
    except FtqError as exc:
        row.update(study.failed, status="failed", error=str(exc).replace("\n", " ")[:500])
    except Exception as exc:  # noqa: BLE001 - a case never stops the sweep
        row.update(study.failed, status="failed", error=f"{type(exc).__name__}: {exc}"[:500])
    row["wall_s"] = round(time.perf_counter() - t0, 4)
    return row
