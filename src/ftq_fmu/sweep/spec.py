"""Sweep specification: a base SSP, parameters to vary, what to keep per case.

TOML (or JSON) file, e.g. ``sweeps/smoke.toml``::

    base = "system.ssp"          # relative to the spec file (a study may know more, e.g. the project's systems)
    parameter_set = "noise"      # optional: the base SSD's parameter sets of this name
    stop = 5.0                   # optional overrides of the DefaultExperiment
    step = 0.001
    combine = "grid"             # grid: cartesian product; zip: parameters side by side
    seed = 1                     # for random parameters
    timeseries = false           # also keep each case's time series (DIR/cases/<id>.csv)
    # the study's own options (the quadrotor study, ``ftq_fmu.studies``):
    t_from = 7.65                # metrics window start (default T_max + 5 s)
    pass_rms = 1e-3              # pass/fail: every RMS tracking error <= pass_rms
    tune_gains = false           # true: differentiator gains from the LMI tuner for each (mu, alpha)

    [parameters]
    "plant.noise_seed" = { random = { low = 0, high = 1000, n = 8, integer = true } }
    "differentiator.substeps" = { values = [1, 2] }
    "step" = { grid = { start = 0.001, stop = 0.004, num = 4 } }   # "step": the communication step

Case ids are stable: ``c0000``, ``c0001``, ... in the order the cases are generated.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import load_mapping
from ..errors import FtqError

SPECIAL = ("step", "stop")  # swept names that vary the experiment, not an FMU parameter


class SweepSpecError(FtqError):
    exit_code = 2


@dataclass(frozen=True)
class Case:
    id: str
    params: dict


@dataclass
class SweepSpec:
    base: str
    parameters: dict = field(default_factory=dict)
    parameter_set: str | None = None  # the base SSD's parameter sets of this name (default: the first)
    combine: str = "grid"
    seed: int = 0
    stop: float | None = None
    step: float | None = None
    timeseries: bool = False
    options: dict = field(default_factory=dict)  # the study's own keys (sweep.study.Study.options)
    name: str = "sweep"
    root: str = "."

    def base_path(self) -> Path:
        """The base model: absolute, or relative to ``root`` (the spec file's folder)."""
        p = Path(self.base)
        return p if p.is_absolute() else Path(self.root) / p

    def values(self) -> dict[str, list]:
        rng = np.random.default_rng(self.seed)
        out = {}
        for name, desc in self.parameters.items():
            if not isinstance(desc, dict) or len(desc) != 1:
                raise SweepSpecError(f"parameter {name!r}: give exactly one of values/grid/random")
            kind, arg = next(iter(desc.items()))
            if kind == "values":
                vals = list(arg)
            elif kind == "grid":
                num = int(arg["num"])
                space = np.geomspace if arg.get("log") else np.linspace
                vals = [float(v) for v in space(float(arg["start"]), float(arg["stop"]), num)]
            elif kind == "random":
                n, lo, hi = int(arg["n"]), arg["low"], arg["high"]
                if arg.get("integer"):
                    vals = [int(v) for v in rng.integers(int(lo), int(hi), n)]
                else:
                    vals = [float(v) for v in rng.uniform(float(lo), float(hi), n)]
            else:
                raise SweepSpecError(f"parameter {name!r}: unknown kind {kind!r} (values, grid, random)")
            if not vals:
                raise SweepSpecError(f"parameter {name!r} has no values")
            # component.variable, a system input connector, step or stop: checked against the FMUs
            # before the first case runs (sweep.cli.check_spec)
            out[name] = vals
        return out

    def cases(self) -> list[Case]:
        vals = self.values()
        names = list(vals)
        if self.combine == "grid":
            combos = list(itertools.product(*(vals[n] for n in names))) if names else [()]
        elif self.combine == "zip":
            lengths = {len(v) for v in vals.values()}
            if len(lengths) > 1:
                raise SweepSpecError(f"combine = 'zip' needs equally long value lists, got {sorted(lengths)}")
            combos = list(zip(*(vals[n] for n in names)))
        else:
            raise SweepSpecError(f"combine must be 'grid' or 'zip', got {self.combine!r}")
        return [Case(f"c{i:04d}", dict(zip(names, c))) for i, c in enumerate(combos)]

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)


def load_spec(path: str | Path, options: dict | None = None) -> SweepSpec:
    """Read a spec file; ``options``: the study's own keys and their defaults (``Study.options``)."""
    path = Path(path)
    options = options or {}
    try:
        data = load_mapping(path)
    except (OSError, ValueError) as exc:
        raise SweepSpecError(f"{path}: cannot read sweep specification: {exc}") from None
    known = set(SweepSpec.__dataclass_fields__) - {"root", "options"}
    unknown = set(data) - known - set(options)
    if unknown or "base" not in data:
        raise SweepSpecError(f"{path}: unknown keys {sorted(unknown)}" if unknown else f"{path}: 'base' is required")
    own = {**options, **{k: data.pop(k) for k in list(data) if k in options and k not in known}}
    spec = SweepSpec(**data, options=own, root=str(path.parent))
    if spec.name == "sweep":
        spec.name = path.stem
    spec.cases()  # validate now
    return spec
