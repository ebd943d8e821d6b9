"""Run one case of a sweep: the function every executor calls (picklable, top level).

Each worker process keeps, for its lifetime, the extracted SSP package, the parsed system and the
extracted FMUs (``FmuCache``), so a case costs instantiation and stepping only.  FMU instances are
not reused through ``fmi2Reset``: pythonfmu slaves do not implement a reset that restores their
initial state, so a fresh instance per case is the safe choice.
"""

from __future__ import annotations

import atexit
import math
import shutil
import tempfile
import time
from functools import lru_cache
from pathlib import Path

from ..errors import FtqError

METRICS = (
    ["rms_X", "rms_Y", "rms_Z", "rms_psi", "max_X", "max_Y", "max_Z", "max_psi"]
    + ["settle_X", "settle_Y", "settle_Z", "settle_psi", "T_max", "settle_ratio", "max_theta_deg", "max_phi_deg"]
    + ["passed", "sim_time"]
)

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
    from ..cosim.slave import FmuCache
    from ..ssp.archive import safe_extract
    from ..ssp.reader import load_system

    key = (str(Path(ssp).resolve()), parameter_set)
    if key not in _WORKER:
        path = Path(ssp)
        cache = FmuCache()
        atexit.register(cache.close)
        if path.suffix.lower() == ".fmu":
            from ..cosim.run import fmu_system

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


@lru_cache(maxsize=64)
def _unit_gains(m: int, mu: float) -> tuple[float, ...]:
    """Certified gains at alpha = 1: the committed certificate where its mu matches, else one LMI solve."""
    from ..systems import SSP_DIR, TUNED_SSV
    from ..tuning import certificate
    from ..tuning.lmi import scale
    from ..tuning.tuner import tune

    path = certificate.path_for(SSP_DIR / "parameters" / TUNED_SSV, m)
    if path.is_file():
        c = certificate.read(path)
        if c["mu"] == mu:
            return tuple(scale(c["L"], None, 1.0 / c["alpha"])[0].tolist())
    return tuple(tune(m=m, mu=mu, alpha=1.0).L)


def tuned_parameters(mu: float, alpha: float) -> dict:
    """Certified differentiator gains for (mu, alpha): one certificate per mu, scaled to alpha."""
    from ..tuning.certificate import TUNED_METHOD
    from ..tuning.lmi import scale

    out = {"differentiator.mu": mu, "differentiator.alpha": alpha, "differentiator.method": TUNED_METHOD}
    for m, key in ((4, "L"), (2, "L_psi")):
        for j, v in enumerate(scale(_unit_gains(m, float(mu)), None, alpha)[0], 1):
            out[f"differentiator.{key}[{j}]"] = float(v)
    return out


def case_parameters(spec: dict, params: dict) -> dict:
    """The FMU parameters of one case: its swept values (not step/stop), with tuned gains if asked."""
    fmu_params = {k: v for k, v in params.items() if k not in ("step", "stop")}
    if spec.get("tune_gains"):
        mu = fmu_params.get("differentiator.mu", 0.02)
        alpha = fmu_params.get("differentiator.alpha", 40.0)
        fmu_params = {**tuned_parameters(mu, alpha), **fmu_params}
    return fmu_params


def run_shipped_case(spec: dict, case_id: str, params: dict, data: bytes, keep_timeseries: bool) -> dict:
    """``run_case`` on a worker that has the model only as bytes; the time series comes back in the row."""
    fmu = spec.get("base_kind") == "fmu"
    local = {**spec, "base_path": str(shipped_model(data, spec[MODEL_KEY], fmu))}
    if not keep_timeseries:
        return run_case(local, case_id, params, None)
    with tempfile.TemporaryDirectory(prefix="ftq_case_") as tmp:
        row = run_case(local, case_id, params, tmp)
        csv = Path(tmp) / "cases" / f"{case_id}.csv"
        if csv.is_file():
            row[TIMESERIES_KEY] = csv.read_text()
    return row


def run_case(spec: dict, case_id: str, params: dict, out_dir: str | None = None) -> dict:
    """Run one case and return its row: status, error, wall time, the parameters and the metrics."""
    from ..cosim.run import run_system
    from ..metrics import run_metrics

    t0 = time.perf_counter()
    row: dict = {"case": case_id, **params}
    try:
        system, cache = _worker_state(spec["base_path"], spec.get("parameter_set"))
        step = params.get("step", spec.get("step"))
        stop = params.get("stop", spec.get("stop"))
        path = Path(out_dir) / "cases" / f"{case_id}.csv" if out_dir and spec.get("timeseries") else None
        res = run_system(
            system, stop=stop, step=step, parameters=case_parameters(spec, params), output=path, fmu_cache=cache
        )
        m = run_metrics(res.results, spec.get("t_from"))
        for ch in ("X", "Y", "Z", "psi"):
            row[f"rms_{ch}"] = m.rms.get(ch, math.nan)
            row[f"max_{ch}"] = m.max_error.get(ch, math.nan)
            row[f"settle_{ch}"] = m.settling.get(ch, math.nan)
        row["T_max"] = m.t_max if m.t_max is not None else math.nan
        settles = [v for v in m.settling.values() if math.isfinite(v)]
        row["settle_ratio"] = max(settles) / m.t_max if settles and m.t_max else math.nan
        row["max_theta_deg"] = math.degrees(m.max_theta) if m.max_theta is not None else math.nan
        row["max_phi_deg"] = math.degrees(m.max_phi) if m.max_phi is not None else math.nan
        rms = [v for v in m.rms.values()]
        row["passed"] = bool(rms) and all(math.isfinite(v) and v <= spec.get("pass_rms", 1e-3) for v in rms)
        row["sim_time"] = float(res.results.time[-1])
        row["status"] = "ok"
        row["error"] = ""
    except FtqError as exc:
        row.update(status="failed", error=str(exc).replace("\n", " ")[:500], passed=False)
    except Exception as exc:  # noqa: BLE001 - a case never stops the sweep
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}"[:500], passed=False)
    row["wall_s"] = round(time.perf_counter() - t0, 4)
    return row
