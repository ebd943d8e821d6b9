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
    "step_size.controller" = { values = [0.002, 0.005] }          # a component's own step (multi-rate)

Case ids are stable: ``c0000``, ``c0001``, ... in the order the cases are generated.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sspmaster.config import load_mapping
from sspmaster.errors import did_you_mean

from ..errors import FtqError

SPECIAL = ("step", "stop")  # swept names that vary the experiment, not an FMU parameter
STEP_SIZE = "step_size."  # "step_size.<component>": that component's step (multi-rate), not a parameter


def is_experiment(name: str) -> bool:
    """Whether a swept name varies the experiment (step, stop, a component's step size)."""
    return name in SPECIAL or name.startswith(STEP_SIZE)


def step_sizes(params: dict) -> dict[str, float]:
    """{component: seconds} of a case's ``step_size.<component>`` entries."""
    return {k[len(STEP_SIZE) :]: float(v) for k, v in params.items() if k.startswith(STEP_SIZE)}


MAX_CASES = 100_000  # default limit of a sweep's size (``--max-cases``)
#: the kinds of a swept parameter and the keys of each (None: a plain list)
KINDS = {"values": None, "grid": ("start", "stop", "num", "log"), "random": ("low", "high", "n", "integer")}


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
    max_cases: int = MAX_CASES  # a documented limit: a typo in a grid must not exhaust memory

    def base_path(self) -> Path:
        """The base model: absolute, or relative to ``root`` (the spec file's folder)."""
        p = Path(self.base)
        return p if p.is_absolute() else Path(self.root) / p

    def _kinds(self) -> dict[str, tuple[str, dict | list]]:
        """Each swept name's (kind, argument), the argument's keys checked."""
        out = {}
        for name, desc in self.parameters.items():
            if not isinstance(desc, dict) or len(desc) != 1:
                raise SweepSpecError(f"parameter {name!r}: give exactly one of values/grid/random")
            kind, arg = next(iter(desc.items()))
            if kind not in KINDS:
                raise SweepSpecError(
                    f"parameter {name!r}: unknown kind {kind!r} (values, grid, random){did_you_mean(kind, KINDS)}"
                )
            keys = KINDS[kind]
            if keys is None:
                if not isinstance(arg, list):
                    raise SweepSpecError(f"parameter {name!r}: 'values' must be a list")
            else:
                if not isinstance(arg, dict):
                    raise SweepSpecError(f"parameter {name!r}: {kind!r} must be a table of {', '.join(keys)}")
                for key in arg:
                    if key not in keys:
                        raise SweepSpecError(
                            f"parameter {name!r}: unknown key {key!r} of {kind!r}{did_you_mean(key, keys)} "
                            f"(known: {', '.join(keys)})"
                        )
            out[name] = (kind, arg)
        return out

    def counts(self) -> dict[str, int]:
        """How many values each swept name takes (without generating them)."""
        out = {}
        for name, (kind, arg) in self._kinds().items():
            try:
                n = len(arg) if kind == "values" else int(arg["num" if kind == "grid" else "n"])
            except (KeyError, TypeError, ValueError) as exc:
                raise SweepSpecError(f"parameter {name!r}: {kind} needs {exc}") from None
            if n < 1:
                raise SweepSpecError(f"parameter {name!r} has no values")
            out[name] = n
        return out

    def n_cases(self) -> int:
        counts = list(self.counts().values())
        if self.combine == "zip":
            return counts[0] if counts else 1
        return math.prod(counts)

    def values(self) -> dict[str, list]:
        rng = np.random.default_rng(self.seed)
        self._check_size()
        out = {}
        for name, (kind, arg) in self._kinds().items():
            try:
                if kind == "values":
                    vals = list(arg)
                elif kind == "grid":
                    num = int(arg["num"])
                    space = np.geomspace if arg.get("log") else np.linspace
                    vals = [float(v) for v in space(float(arg["start"]), float(arg["stop"]), num)]
                else:
                    n, lo, hi = int(arg["n"]), arg["low"], arg["high"]
                    if arg.get("integer"):
                        vals = [int(v) for v in rng.integers(int(lo), int(hi), n)]
                    else:
                        vals = [float(v) for v in rng.uniform(float(lo), float(hi), n)]
            except KeyError as exc:
                raise SweepSpecError(f"parameter {name!r}: {kind} needs {exc}") from None
            except (TypeError, ValueError) as exc:
                raise SweepSpecError(f"parameter {name!r}: {kind}: {exc}") from None
            if not vals:
                raise SweepSpecError(f"parameter {name!r} has no values")
            # component.variable, a system input connector, step or stop: every value is checked
            # against the FMUs before the first case runs (sweep.engine.check_spec)
            out[name] = vals
        return out

    def _check_size(self) -> None:
        counts = self.counts()
        if self.combine == "zip" and len(set(counts.values())) > 1:
            raise SweepSpecError(f"combine = 'zip' needs equally long value lists, got {sorted(set(counts.values()))}")
        limit = self.max_cases
        n = self.n_cases()
        if n > limit or any(c > limit for c in counts.values()):
            raise SweepSpecError(
                f"the sweep has {n:,} cases ({' x '.join(f'{k}: {v:,}' for k, v in counts.items())}), more than "
                f"the limit of {limit:,}; raise it with --max-cases (max_cases in Python) if you mean it"
            )

    def cases(self) -> list[Case]:
        vals = self.values()
        names = list(vals)
        if self.combine == "grid":
            combos = list(itertools.product(*(vals[n] for n in names))) if names else [()]
        elif self.combine == "zip":
            combos = list(zip(*(vals[n] for n in names)))
        else:
            raise SweepSpecError(f"combine must be 'grid' or 'zip', got {self.combine!r}")
        return [Case(f"c{i:04d}", dict(zip(names, c))) for i, c in enumerate(combos)]

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)


def load_spec(path: str | Path, options: dict | None = None, max_cases: int = MAX_CASES) -> SweepSpec:
    """Read a spec file; ``options``: the study's own keys and their defaults (``Study.options``)."""
    path = Path(path)
    options = options or {}
    try:
        data = load_mapping(path)
    except (OSError, ValueError) as exc:
        raise SweepSpecError(f"{path}: cannot read sweep specification: {exc}") from None
    known = set(SweepSpec.__dataclass_fields__) - {"root", "options", "max_cases"}
    unknown = sorted(set(data) - known - set(options))
    if unknown:
        key = unknown[0]
        raise SweepSpecError(
            f"{path}: unknown key {key!r}{did_you_mean(key, sorted(known | set(options)))} "
            f"(known: {', '.join(sorted(known | set(options)))})"
        )
    if "base" not in data:
        raise SweepSpecError(f"{path}: 'base' is required")
    own = {**options, **{k: data.pop(k) for k in list(data) if k in options and k not in known}}
    spec = SweepSpec(**data, options=own, root=str(path.parent), max_cases=max_cases)
    if spec.name == "sweep":
        spec.name = path.stem
    spec.cases()  # validate now
    return spec
