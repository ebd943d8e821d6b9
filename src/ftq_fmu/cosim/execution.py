"""The execution: owns the FMU instances of an SSP system, its time and its cleanup.

Life of a run (``simulate_system``):

1. **setup** - extract and load every component's FMU, check every connector and parameter
   against the model description (name, causality, type), lay out one output vector Y (all Real
   outputs of all components) and one input vector U (all connected or manipulated Real inputs).
2. **initialise** - ``setupExperiment``; ``enterInitializationMode``; parameters (SSV bindings,
   then ``--set`` overrides); then exchange initial outputs to inputs until U no longer changes
   (at most one round per component, enough for any chain of direct feedthrough);
   ``exitInitializationMode``.
3. **step** - the algorithm advances from t_k = t0 + k h to t_{k+1}; observers see every
   communication point, manipulators may overwrite inputs before they are set.
4. **close** - always: ``terminate``/``freeInstance`` where the FMI state allows it, temporary
   folders removed.  A failure keeps what the observers recorded up to the last good step.
"""

from __future__ import annotations

import math
import time as _time

import numpy as np

from ..errors import FmuError, SspError
from ..ssp.model import System
from .algorithm import make_algorithm
from .slave import Slave

# FMI 2.0 has no inout causality: an inout connector on an FMU component is always a mismatch
_KIND_TO_CAUSALITY = {"input": "input", "output": "output", "parameter": "parameter",
                      "calculatedParameter": "calculatedParameter", "inout": "inout"}  # fmt: skip


class Execution:
    """A co-simulation of one SSP system.  Use as a context manager, or call ``close``."""

    def __init__(
        self,
        system: System,
        start: float | None = None,
        stop: float | None = None,
        step: float | None = None,
        algorithm="jacobi",
        parameters: dict[str, object] | None = None,
        observers=(),
        manipulators=(),
        strict_inputs: bool = False,
        fmu_cache=None,
    ) -> None:
        self.system = system
        exp = system.experiment
        self.t0 = exp.start_time if start is None else float(start)
        self.t_end = exp.stop_time if stop is None else float(stop)
        self.h = exp.step_size if step is None else float(step)
        label = system.ssd_path.name
        if self.t_end is None:
            raise SspError("no stop time: give DefaultExperiment stopTime or --stop", label)
        if self.h is None:
            raise SspError("no communication step: give the OSP FixedStepAlgorithm baseStepSize or --step", label)
        if not (math.isfinite(self.h) and self.h > 0):
            raise SspError(f"communication step {self.h!r} must be a positive number", label)
        span = self.t_end - self.t0
        self.n_steps = round(span / self.h)
        if span <= 0 or abs(self.n_steps * self.h - span) > 1e-9 * max(1.0, abs(span)):
            raise SspError(f"step {self.h!r} does not divide [{self.t0!r}, {self.t_end!r}] into whole steps", label)
        self.algorithm = make_algorithm(algorithm) if isinstance(algorithm, str) else algorithm
        self.extra_parameters = dict(parameters or {})
        self.observers = list(observers)
        self.manipulators = list(manipulators)
        self.strict_inputs = strict_inputs
        self.fmu_cache = fmu_cache
        self.slaves: dict[str, Slave] = {}
        self.time = self.t0
        self.step_index = 0
        self.wall_time = 0.0
        try:
            self._setup()
        except BaseException:
            self.close()
            raise

    # -- setup ---------------------------------------------------------------------------------
    def _setup(self) -> None:
        sys_ = self.system
        label = sys_.ssd_path.name
        for comp in sys_.components.values():
            where = f"{label}:{comp.line} (component {comp.name!r}, {comp.source})"
            slave = Slave(comp.name, comp.fmu_path, where, self.fmu_cache)
            self.slaves[comp.name] = slave
            for conn in comp.connectors.values():
                var = slave.variables.get(conn.name)
                cwhere = f"{label}:{conn.line}"
                if var is None:
                    raise SspError(f"component {comp.name!r}: connector {conn.name!r} is not a variable of "
                                   f"{comp.source}", cwhere)  # fmt: skip
                want = _KIND_TO_CAUSALITY.get(conn.kind)
                if want and var.causality != want:
                    raise SspError(f"connector {comp.name}.{conn.name} is declared {conn.kind} but the FMU "
                                   f"variable has causality {var.causality}", cwhere)  # fmt: skip
                if conn.type and conn.type != var.type:
                    raise SspError(f"connector {comp.name}.{conn.name} is declared {conn.type} but the FMU "
                                   f"variable is {var.type}", cwhere)  # fmt: skip
            for pname, p in comp.parameters.items():
                self._check_parameter(slave, pname, p.type, p.value, p.source)
        for key, value in self.extra_parameters.items():
            cname, _, vname = key.partition(".")
            if cname not in self.slaves:
                raise SspError(f"--set {key}: no component {cname!r}; components are {sorted(self.slaves)}")
            var = self.slaves[cname].variables.get(vname)
            if var is None:
                raise SspError(f"--set {key}: component {cname!r} has no variable {vname!r}")
            self.extra_parameters[key] = coerce(var, value, f"--set {key}")
            self._check_parameter(self.slaves[cname], vname, var.type, self.extra_parameters[key], f"--set {key}")
        self._layout()
        self._check_inputs()

    @staticmethod
    def _check_parameter(slave: Slave, name: str, type_: str, value, where: str) -> None:
        var = slave.variables.get(name)
        if var is None:
            raise SspError(f"component {slave.name!r} has no variable {name!r} to bind", where)
        if var.causality not in ("parameter", "input") or var.variability == "constant":
            raise SspError(f"{slave.name}.{name} has causality {var.causality} / variability "
                           f"{var.variability}; only parameters and inputs can be set", where)  # fmt: skip
        compatible = {var.type} | ({"Integer"} if var.type == "Enumeration" else set())
        if type_ not in compatible:
            raise SspError(f"{slave.name}.{name} is {var.type} but the binding gives {type_}", where)
        if type_ == "Real" and not math.isfinite(value):
            raise SspError(f"{slave.name}.{name} = {value!r} is not finite", where)

    def _check_inputs(self) -> None:
        """Policy for inputs no connection or manipulator feeds: they keep their start values; with
        ``strict_inputs`` that is an error naming them."""
        if self.strict_inputs and self.unconnected_inputs:
            raise SspError(f"unconnected inputs (strict): {self.unconnected_inputs}", self.system.ssd_path.name)

    def _layout(self) -> None:
        """Y: every Real output of every component; U: connected and manipulated Real inputs."""
        self.out_index: dict[str, int] = {}
        self.out_slices: dict[str, tuple[int, int, list[int]]] = {}
        n = 0
        for name, s in self.slaves.items():
            vrs = [v.valueReference for v in s.md.modelVariables if v.causality == "output" and v.type == "Real"]
            names = [v.name for v in s.md.modelVariables if v.causality == "output" and v.type == "Real"]
            self.out_slices[name] = (n, n + len(vrs), vrs)
            for i, vn in enumerate(names):
                self.out_index[f"{name}.{vn}"] = n + i
            n += len(vrs)
        self.Y = np.zeros(n)
        wanted: dict[str, list[str]] = {name: [] for name in self.slaves}
        label = self.system.ssd_path.name
        for c in self.system.connections:
            var = self.slaves[c.end_element].variables[c.end_connector]
            if var.type != "Real":
                raise SspError(f"connection {c}: only Real connections are supported, not {var.type}",
                               f"{label}:{c.line}")  # fmt: skip
            wanted[c.end_element].append(c.end_connector)
        for m in self.manipulators:
            for target in m.targets():
                cname, _, vname = target.partition(".")
                var = self.slaves.get(cname, None) and self.slaves[cname].variables.get(vname)
                if not var or var.causality != "input" or var.type != "Real":
                    raise SspError(f"manipulator target {target!r} is not a Real input of a component")
                if vname not in wanted[cname]:
                    wanted[cname].append(vname)
        self.in_index: dict[str, int] = {}
        self.in_slices: dict[str, tuple[int, int, list[int]]] = {}
        m = 0
        for name, vnames in wanted.items():
            vrs = [self.slaves[name].variables[v].valueReference for v in vnames]
            self.in_slices[name] = (m, m + len(vrs), vrs)
            for i, vn in enumerate(vnames):
                self.in_index[f"{name}.{vn}"] = m + i
            m += len(vrs)
        self.U = np.zeros(m)
        # inputs that no connection feeds keep their start value (manipulated ones included)
        starts = {}
        for key, j in self.in_index.items():
            cname, _, vname = key.partition(".")
            start = self.slaves[cname].variables[vname].start
            starts[j] = float(start) if start is not None else 0.0
        # U[dst] = factor * Y[src] + offset, one entry per connection
        conns = self.system.connections
        self.src = np.array([self.out_index[f"{c.start_element}.{c.start_connector}"] for c in conns], dtype=np.intp)
        self.dst = np.array([self.in_index[f"{c.end_element}.{c.end_connector}"] for c in conns], dtype=np.intp)
        self.factor = np.array([c.factor for c in conns])
        self.offset = np.array([c.offset for c in conns])
        fed = np.zeros(m, dtype=bool)
        fed[self.dst] = True
        self.identity = bool(np.all(self.factor == 1.0) and np.all(self.offset == 0.0))
        for j, v in starts.items():
            self.U[j] = v
        self.unfed = ~fed
        self.unconnected_inputs = [
            f"{name}.{v.name}" for name, s in self.slaves.items() for v in s.md.modelVariables
            if v.causality == "input" and f"{name}.{v.name}" not in self.in_index
        ]  # fmt: skip

    # -- data movement -------------------------------------------------------------------------
    def transfer(self, dst_mask=None) -> None:
        """U <- factor * Y[src] + offset for every connection (optionally only some of them)."""
        if dst_mask is None:
            vals = self.Y[self.src]
            self.U[self.dst] = vals if self.identity else vals * self.factor + self.offset
        else:
            src, dst = self.src[dst_mask], self.dst[dst_mask]
            vals = self.Y[src]
            self.U[dst] = vals if self.identity else vals * self.factor[dst_mask] + self.offset[dst_mask]

    def _bind_access(self) -> None:
        self.get_ops, self.set_ops = {}, {}
        for name, s in self.slaves.items():
            a, _, vrs = self.out_slices[name]
            self.get_ops[name] = s.real_access(vrs, self.Y, a)
            a, _, vrs = self.in_slices[name]
            self.set_ops[name] = s.real_access(vrs, self.U, a)

    def get_outputs(self, name: str, t: float | None) -> None:
        arr, n, ptr = self.get_ops[name]
        if n:
            self.slaves[name].fast_call("fmi2GetReal", t, arr, n, ptr)

    def set_inputs(self, name: str, t: float | None) -> None:
        arr, n, ptr = self.set_ops[name]
        if n:
            self.slaves[name].fast_call("fmi2SetReal", t, arr, n, ptr)

    def do_step(self, name: str, t: float, h: float) -> None:
        self.slaves[name].fast_call("fmi2DoStep", t, t, h, 1)

    def check_finite(self, t: float) -> None:
        """Stop with an FmuError naming the component and outputs if any output is NaN or infinite."""
        if np.isfinite(self.Y.sum()) or np.all(np.isfinite(self.Y)):
            return
        for name, (a, b, _) in self.out_slices.items():
            bad = [k for k, i in self.out_index.items() if a <= i < b and not np.isfinite(self.Y[i])]
            if bad:
                raise FmuError(name, "fmi2GetReal", t, f"non-finite output(s) {bad}", self.slaves[name].log)

    def apply_manipulators(self, k: int, t: float) -> None:
        for m in self.manipulators:
            m.apply(self, k, t)

    # -- initialisation ------------------------------------------------------------------------
    def initialize(self) -> None:
        t0, t_end = self.t0, self.t_end
        for s in self.slaves.values():
            s.instantiate()
        self._bind_access()
        for name, s in self.slaves.items():
            s.call("fmi2SetupExperiment", lambda s=s: s.fmu.setupExperiment(startTime=t0, stopTime=t_end), t0)
            s.call("fmi2EnterInitializationMode", s.fmu.enterInitializationMode, t0)
            params = dict(self.system.components[name].parameters)
            values = {p: v.value for p, v in params.items()}
            values.update({k.partition(".")[2]: v for k, v in self.extra_parameters.items()
                           if k.partition(".")[0] == name})  # fmt: skip
            self._set_values(s, values, t0)
        for m in self.manipulators:
            m.bind(self)
        previous = None
        for _ in range(len(self.slaves) + 1):
            for name in self.slaves:
                self.get_outputs(name, t0)
            self.transfer()
            self.apply_manipulators(0, t0)
            if previous is not None and np.array_equal(previous, self.U):
                break
            previous = self.U.copy()
            for name in self.slaves:
                self.set_inputs(name, t0)
        for s in self.slaves.values():
            s.call("fmi2ExitInitializationMode", s.fmu.exitInitializationMode, t0)
            s.initialized = True
        for name in self.slaves:
            self.get_outputs(name, t0)

    @staticmethod
    def _set_values(s: Slave, values: dict, t) -> None:
        by_type: dict[str, tuple[list, list]] = {}
        for vname, value in values.items():
            var = s.variables[vname]
            vrs, vals = by_type.setdefault(var.type, ([], []))
            vrs.append(var.valueReference)
            vals.append(value)
        setters = {"Real": s.fmu.setReal, "Integer": s.fmu.setInteger, "Enumeration": s.fmu.setInteger,
                   "Boolean": s.fmu.setBoolean,
                   "String": s.fmu.setString}  # fmt: skip
        for type_, (vrs, vals) in by_type.items():
            s.call(f"fmi2Set{type_} (parameters)", lambda f=setters[type_], vrs=vrs, vals=vals: f(vrs, vals), t)

    # -- run -----------------------------------------------------------------------------------
    def run(self):
        """Initialise, step to the stop time, and return the recorder's results (if any)."""
        error: BaseException | None = None
        wall = _time.perf_counter()
        try:
            self.initialize()
            for ob in self.observers:
                ob.start(self)
            self.algorithm.prepare(self)
            h, t0 = self.h, self.t0
            observers = self.observers
            for k in range(self.n_steps + 1):
                t = t0 + k * h
                self.time, self.step_index = t, k
                for ob in observers:
                    ob.observe(self, k, t)
                if k == self.n_steps:
                    break
                self.algorithm.step(self, k, t, h)
        except BaseException as exc:
            error = exc
            raise
        finally:
            self.wall_time = _time.perf_counter() - wall
            for ob in self.observers:
                try:
                    ob.finish(self, error)
                except Exception:  # noqa: BLE001 - never mask the run's own error
                    if error is None:
                        raise
            self.close()
        return self

    def close(self) -> None:
        for s in self.slaves.values():
            s.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def simulate_system(system: System, **kwargs) -> Execution:
    """Build an Execution for ``system`` and run it; see ``Execution`` for the keyword arguments."""
    ex = Execution(system, **kwargs)
    return ex.run()


def coerce(var, value, where: str):
    """Convert a command-line string to the FMU variable's type."""
    if not isinstance(value, str):
        return value
    try:
        if var.type == "Real":
            return float(value)
        if var.type in ("Integer", "Enumeration"):
            return int(value)
        if var.type == "Boolean":
            if value.lower() in ("true", "1"):
                return True
            if value.lower() in ("false", "0"):
                return False
            raise ValueError(value)
        return value
    except ValueError:
        raise SspError(f"{value!r} is not a valid {var.type}", where) from None
