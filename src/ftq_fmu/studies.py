"""The quadrotor's sweeps: what a case of ``ftq-sweep`` sets and measures (a ``sweep.Study``).

The generic engine (``ftq_fmu.sweep``) runs the cases; this module gives it the project's part:
the base model (a bare ``system.ssp`` is this project's system, built if stale), certified
differentiator gains for each (mu, alpha) with ``tune_gains = true``, and the tracking metrics of
``metrics.run_metrics`` per row.  ``run_sweep``, ``load_spec`` and ``main`` (``ftq-sweep``) are
the engine's with this study.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

from .core.channels import NAMES as CHANNEL_NAMES
from .sweep import cli, engine
from .sweep import load_spec as _load_spec
from .sweep.study import Study, swept_parameters

METRICS = (
    "rms_X",
    "rms_Y",
    "rms_Z",
    "rms_psi",
    "max_X",
    "max_Y",
    "max_Z",
    "max_psi",
    "settle_X",
    "settle_Y",
    "settle_Z",
    "settle_psi",
    "T_max",
    "settle_ratio",
    "max_theta_deg",
    "max_phi_deg",
    "passed",
)
OPTIONS = {"t_from": None, "pass_rms": 1e-3, "tune_gains": False}


@lru_cache(maxsize=64)
def _unit_gains(m: int, mu: float) -> tuple[float, ...]:
    """Certified gains at alpha = 1: the committed certificate where its mu matches, else one LMI solve."""
    from .systems import SSP_DIR, TUNED_SSV
    from .tuning import certificate
    from .tuning.lmi import scale
    from .tuning.tuner import tune

    path = certificate.path_for(SSP_DIR / "parameters" / TUNED_SSV, m)
    if path.is_file():
        c = certificate.read(path)
        if c["mu"] == mu:
            return tuple(scale(c["L"], None, 1.0 / c["alpha"])[0].tolist())
    return tuple(tune(m=m, mu=mu, alpha=1.0).L)


def tuned_parameters(mu: float, alpha: float) -> dict:
    """Certified differentiator gains for (mu, alpha): one certificate per mu, scaled to alpha."""
    from .core.differentiator import GAIN_GROUPS, VARIABLES
    from .fmu.declaration import gain_names
    from .tuning.certificate import TUNED_METHOD
    from .tuning.lmi import scale

    out = {"differentiator.mu": mu, "differentiator.alpha": alpha, "differentiator.method": TUNED_METHOD}
    for m, key in GAIN_GROUPS.items():
        for name, v in zip(gain_names(VARIABLES, key), scale(_unit_gains(m, float(mu)), None, alpha)[0], strict=True):
            out[f"differentiator.{name}"] = float(v)
    return out


def case_parameters(options: dict, params: dict) -> dict:
    """A case's FMU parameters: its swept values, with certified gains when ``tune_gains``."""
    fmu_params = swept_parameters(options, params)
    if options.get("tune_gains"):
        from .core.differentiator import VARIABLES as DIFFERENTIATOR

        mu = fmu_params.get("differentiator.mu", DIFFERENTIATOR["mu"].default)
        alpha = fmu_params.get("differentiator.alpha", DIFFERENTIATOR["alpha"].default)
        fmu_params = {**tuned_parameters(mu, alpha), **fmu_params}
    return fmu_params


def quadrotor_metrics(results, options: dict) -> dict:
    """The row of a finished run: RMS, max and settling per channel, T_max, tilt, pass/fail."""
    from .metrics import run_metrics

    m = run_metrics(results, options.get("t_from"))
    row = {}
    for ch in CHANNEL_NAMES:
        row[f"rms_{ch}"] = m.rms.get(ch, math.nan)
        row[f"max_{ch}"] = m.max_error.get(ch, math.nan)
        row[f"settle_{ch}"] = m.settling.get(ch, math.nan)
    row["T_max"] = m.t_max if m.t_max is not None else math.nan
    settles = [v for v in m.settling.values() if math.isfinite(v)]
    row["settle_ratio"] = max(settles) / m.t_max if settles and m.t_max else math.nan
    row["max_theta_deg"] = math.degrees(m.max_theta) if m.max_theta is not None else math.nan
    row["max_phi_deg"] = math.degrees(m.max_phi) if m.max_phi is not None else math.nan
    rms = list(m.rms.values())
    row["passed"] = bool(rms) and all(math.isfinite(v) and v <= options.get("pass_rms", 1e-3) for v in rms)
    return row


def resolve_base(spec) -> Path:
    """The base model: as the spec says, or (a bare ``system.ssp``) this project's system; built if stale."""
    from .systems import archive_path, ensure_system, known_system

    path = spec.base_path()
    if not path.exists() and known_system(Path(Path(spec.base).name)):
        path = archive_path(Path(spec.base).stem)
    return ensure_system(path)


QUADROTOR = Study(
    name="quadrotor",
    metric_names=METRICS,
    metrics=quadrotor_metrics,
    case_parameters=case_parameters,
    resolve=resolve_base,
    options=OPTIONS,
    summary_columns=("rms_X", "settle_ratio", "passed"),
    plot_metrics=("rms_X", "settle_ratio"),
    failed={"passed": False},
)


def load_spec(path):
    """A sweep specification with the quadrotor study's options (``t_from``, ``pass_rms``, ``tune_gains``)."""
    return _load_spec(path, OPTIONS)


def run_sweep(spec, out, executor: str = "process", workers: int = 2, **kwargs):
    """``sweep.engine.run_sweep`` with the quadrotor study."""
    return engine.run_sweep(spec, out, QUADROTOR, executor, workers, **kwargs)


def main(argv=None) -> int:
    """``ftq-sweep``."""
    return cli.main(argv, QUADROTOR, prog="ftq-sweep")


if __name__ == "__main__":
    raise SystemExit(main())
