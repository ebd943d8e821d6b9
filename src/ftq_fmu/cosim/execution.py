"""The execution: owns the FMU instances of an SSP system, its values, its time and its cleanup.

Life of a run (``Execution.run``):

1. **setup** - extract and load every component's FMU; check every connector and parameter against
   the model description (name, causality, type; a connector the SSD leaves untyped takes the FMU
   variable's type); give every exchanged value a slot in a typed store (``connections``): all
   outputs of all components, the inputs that connections or manipulators feed, the system's own
   input connectors; compile the connections into links (Integer -> Real converts, SSP
   transformations apply, any other type mismatch is an ``SspError``).
2. **initialise** - ``setupExperiment``, ``enterInitializationMode``, parameters (SSV bindings,
   then ``parameters``), the algorithm's initial exchange of outputs to inputs,
   ``exitInitializationMode``.
3. **step** - the algorithm advances from t_k = t0 + k h to t_{k+1}; observers see every
   communication point through a narrow ``View``; manipulators change inputs before they are set.
   An FMU that asks to terminate ends the run cleanly at the time it reached (``stopped_by``).
4. **close** - always: ``terminate``/``freeInstance`` where the FMI state allows it, temporary
   folders removed.  A failure keeps what the observers recorded up to the last good step.

Names: a component's variable is ``component.variable``; a connector of the system itself is its
bare name (system outputs are recorded under it, system inputs are set like component inputs).
"""

from __future__ import annotations

import math
import signal
import time as _time

import numpy as np

from .. import interrupts
from ..errors import FmuError, SspError, did_you_mean
from ..ssp.model import System
from ..ssp.reader import INT_MAX, INT_MIN, check_connection_types
from .algorithm import make_algorithm
from .connections import DTYPES, Link, Slot
from .slave import STORE_TYPE, Slave, Terminated

# FMI 2.0 has no inout causality: an inout connector on an FMU component is always a mismatch
_KIND_TO_CAUSALITY = {
    "input": "input",
    "output": "output",
    "parameter": "parameter",
    "calculatedParameter": "calculatedParameter",
    "inout": "inout",
}
_DEFAULT = {"Real": 0.0, "Integer": 0, "Boolean": False, "String": ""}


class View:
    """What observers and manipulators see of an execution: time, names, values, input handles."""

    def __init__(self, ex: Execution) -> None:
        self._ex = ex

    @property
    def time(self) -> float:
        return self._ex.time

    @property
    def n_steps(self) -> int:
        return self._ex.n_steps

    def names(self) -> list[str]:
        """Every recordable variable: component outputs, then the system's connectors."""
        return list(self._ex.recordable)

    def type_of(self, name: str) -> str:
        return self._ex.var_types[name]

    def get(self, name: str):
        slot = self._ex.slot(name, "read")
        return self._ex.stores[slot.type][slot.index]

    def input(self, name: str) -> InputHandle:
        """A handle on an input the execution feeds (a component input or a system input)."""
        return InputHandle(self._ex, name)

    def reader(self, names: list[str]):
        """A function that returns the current values of ``names``: (numeric values, strings).

        The numeric values come as one float array in the order of the non-String names."""
        ex = self._ex
        slots = [ex.slot(n, "record") for n in names]
        stores = ex.stores
        numeric = [(pos, s) for pos, s in enumerate(s for s in slots if s.type != "String")]
        groups: dict[str, tuple[list, list]] = {}
        for pos, s in numeric:
            at, idx = groups.setdefault(s.type, ([], []))
            at.append(pos)
            idx.append(s.index)
        plan = [(t, np.array(at, np.intp), np.array(idx, np.intp)) for t, (at, idx) in groups.items()]
        text = [s.index for s in slots if s.type == "String"]
        only_real = len(plan) == 1 and plan[0][0] == "Real" and np.array_equal(plan[0][1], np.arange(len(numeric)))

        def read(out: np.ndarray) -> list:
            if only_real:
                out[:] = stores["Real"][plan[0][2]]
            else:
                for t, at, idx in plan:
                    out[at] = stores[t][idx]
            return [stores["String"][i] for i in text] if text else []

        return read


class InputHandle:
    """Get and set one input's value before it reaches the FMU; ``fed``: a connection writes it."""

    def __init__(self, ex: Execution, name: str) -> None:
        if name not in ex.input_names:
            raise SspError(f"{name!r} is not an input of a component or of the system")
        self.slot = ex.slots[name]
        self.store = ex.stores[self.slot.type]
        self.index = self.slot.index
        self.fed = name in ex.fed_inputs
        self.targets = [(ex.stores[s.type], s.index) for s in ex.fanout.get(name, [])]

    def get(self):
        return self.store[self.index]

    def set(self, value) -> None:
        self.store[self.index] = value
        for store, i in self.targets:  # a system input also writes what it feeds
            store[i] = value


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
        override_connections: bool = False,
        step_sizes: dict[str, float] | None = None,
        checkpoint=None,
        resume=None,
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
        if not span > 0:
            raise SspError(f"stop time {self.t_end!r} must come after the start time {self.t0!r}", label)
        if not span / self.h <= 1e12:  # also inf and nan: a stop time of 1e308 s, say
            raise SspError(
                f"[{self.t0!r}, {self.t_end!r}] in steps of {self.h!r} is {span / self.h:.3g} steps; at most 1e12",
                label,
            )
        self.n_steps = round(span / self.h)
        if self.n_steps < 1 or abs(self.n_steps * self.h - span) > 1e-9 * max(1.0, abs(span)):
            raise SspError(f"step {self.h!r} does not divide [{self.t0!r}, {self.t_end!r}] into whole steps", label)
        self.algorithm = make_algorithm(algorithm) if isinstance(algorithm, str) else algorithm
        self.extra_parameters = dict(parameters or {})
        self.observers = list(observers)
        self.manipulators = list(manipulators)
        self.strict_inputs = strict_inputs
        self.override_connections = override_connections
        self.fmu_cache = fmu_cache
        self.step_factors = self._step_factors(dict(step_sizes or {}))
        # checkpoint: (path, every seconds) - the run writes its state there every so often (checkpoint.py)
        self.checkpoint_path, self.checkpoint_every = checkpoint if checkpoint else (None, None)
        self.resume_from = None
        if resume is not None:
            from .checkpoint import Checkpoint

            self.resume_from = resume if isinstance(resume, Checkpoint) else Checkpoint.read(resume)
        self.checkpoints_written = 0
        self.slaves: dict[str, Slave] = {}
        self.time = self.t0
        self.step_index = 0
        self.wall_time = 0.0
        self.stopped_by: Terminated | None = None
        self.view = View(self)
        try:
            self._setup()
        except BaseException:
            self.close()
            raise

    def _step_factors(self, step_sizes: dict[str, float]) -> dict[str, int]:
        """Each component's step as a multiple of the base step (multi-rate, ``algorithm``): its SSD
        ``osp:StepSizeHint``, or ``step_sizes[name]`` for this run.  As libcosim, a step that is not
        a whole multiple is rounded down to one (at least the base step), with a warning."""
        import warnings

        label = self.system.ssd_path.name
        unknown = [n for n in step_sizes if n not in self.system.components]
        if unknown:
            raise SspError(
                f"step size for {unknown[0]!r}: no such component (components: {sorted(self.system.components)})"
                f"{did_you_mean(unknown[0], self.system.components)}",
                label,
            )
        factors = {}
        for name, comp in self.system.components.items():
            size = step_sizes.get(name, comp.step_size_hint)
            if size is None:
                continue
            size = float(size)
            if not (math.isfinite(size) and size > 0):
                raise SspError(f"step size of {name!r}: {size!r} is not a positive number", label)
            n = max(1, math.floor(size / self.h + 1e-9))
            if abs(n * self.h - size) > 1e-9 * size:
                warnings.warn(
                    f"{label}: component {name!r} steps at {n * self.h!r} s, the multiple of the base step "
                    f"{self.h!r} s below its step size {size!r} s",
                    stacklevel=3,
                )
            if n > 1:
                factors[name] = n
        return factors

    # -- setup ---------------------------------------------------------------------------------
    def _setup(self) -> None:
        sys_ = self.system
        label = sys_.ssd_path.name
        self.connector_types: dict[str, str] = {}  # "comp.conn" or system connector -> store type
        for comp in sys_.components.values():
            where = f"{label}:{comp.line} (component {comp.name!r}, {comp.source})"
            slave = Slave(comp.name, comp.fmu_path, where, self.fmu_cache)
            self.slaves[comp.name] = slave
            for conn in comp.connectors.values():
                var = slave.variables.get(conn.name)
                cwhere = f"{label}:{conn.line}"
                if var is None:
                    raise SspError(
                        f"component {comp.name!r}: connector {conn.name!r} is not a variable of {comp.source}"
                        f"{did_you_mean(conn.name, slave.variables)}",
                        cwhere,
                    )
                want = _KIND_TO_CAUSALITY.get(conn.kind)
                if want and var.causality != want:
                    raise SspError(
                        f"connector {comp.name}.{conn.name} is declared {conn.kind} but the FMU "
                        f"variable has causality {var.causality}",
                        cwhere,
                    )
                if conn.type and STORE_TYPE[conn.type] != STORE_TYPE[var.type]:
                    raise SspError(
                        f"connector {comp.name}.{conn.name} is declared {conn.type} but the FMU variable is {var.type}",
                        cwhere,
                    )
                self.connector_types[f"{comp.name}.{conn.name}"] = STORE_TYPE[var.type]
            for pname, p in comp.parameters.items():
                self._check_parameter(slave, pname, p.type, p.value, p.source)
        self._layout()
        for m in self.manipulators:
            if hasattr(m, "check_schedule"):
                m.check_schedule(self.t0, self.h, self.n_steps)
        self._apply_parameters()
        self._check_inputs()
        self._check_checkpointing()

    def _check_checkpointing(self) -> None:
        from .checkpoint import check_compatible, check_state_support

        if self.checkpoint_path is not None:
            every = self.checkpoint_every if self.checkpoint_every is not None else (self.t_end - self.t0) / 10
            if not (isinstance(every, (int, float)) and math.isfinite(every) and every > 0):
                raise SspError(f"checkpoint interval {every!r} must be a positive number of seconds")
            self.checkpoint_steps = max(1, round(every / self.h))
            check_state_support(self, "writing checkpoints")
        if self.resume_from is not None:
            check_state_support(self, "resuming from a checkpoint")
            check_compatible(self, self.resume_from, "resume")

    @staticmethod
    def _check_parameter(slave: Slave, name: str, type_: str, value, where: str) -> None:
        var = slave.variables.get(name)
        if var is None:
            raise SspError(
                f"component {slave.name!r} has no variable {name!r} to bind{did_you_mean(name, slave.variables)}",
                where,
            )
        if var.causality not in ("parameter", "input") or var.variability == "constant":
            raise SspError(
                f"{slave.name}.{name} has causality {var.causality} / variability "
                f"{var.variability}; only parameters and inputs can be set",
                where,
            )
        if STORE_TYPE[type_] != STORE_TYPE[var.type]:  # a binding's type is the variable's (Enumeration: Integer)
            raise SspError(f"{slave.name}.{name} is {var.type} but the binding gives {type_}", where)
        if type_ == "Real" and not math.isfinite(value):
            raise SspError(f"{slave.name}.{name} = {value!r} is not finite", where)
        if type_ in ("Real", "Integer"):  # the model description's declared range
            low, high = _bound(var.min), _bound(var.max)
            if (low is not None and value < low) or (high is not None and value > high):
                raise SspError(
                    f"{slave.name}.{name} = {value!r} is outside its declared range [{var.min}, {var.max}]", where
                )

    def _check_inputs(self) -> None:
        """Inputs nothing declares or feeds keep their start values; with ``strict_inputs`` that is an error."""
        if self.strict_inputs and self.unconnected_inputs:
            raise SspError(f"unconnected inputs (strict): {self.unconnected_inputs}", self.system.ssd_path.name)

    def _layout(self) -> None:
        label = self.system.ssd_path.name
        values: dict[str, list] = {t: [] for t in ("Real", "Integer", "Boolean", "String")}
        self.slots: dict[str, Slot] = {}
        self.var_types: dict[str, str] = {}  # FMI type of every recordable name

        def alloc(name: str, type_: str, value) -> Slot:
            slot = Slot(type_, len(values[type_]))
            values[type_].append(value)
            self.slots[name] = slot
            return slot

        # outputs of every component, per type, in model-description order
        self.out_ops: dict[str, list] = {}
        for name, s in self.slaves.items():
            groups: dict[str, list] = {}
            for v in s.md.modelVariables:
                if v.causality == "output":
                    t = STORE_TYPE[v.type]
                    groups.setdefault(t, []).append((v.valueReference, alloc(f"{name}.{v.name}", t, _DEFAULT[t])))
                    self.var_types[f"{name}.{v.name}"] = v.type
            self.out_ops[name] = groups
        self.recordable = list(self.var_types)
        # the system's own connectors: inputs and parameters are sources, outputs alias their source
        feeds: dict[str, list] = {}
        for c in self.system.connections:
            feeds.setdefault(c.start, []).append(c)
        self.system_inputs: list[str] = []
        for cname, conn in self.system.connectors.items():
            if conn.kind == "output":
                continue
            targets = [c for c in feeds.get(cname, []) if c.end_element is not None]
            first = self.slaves[targets[0].end_element].variables[targets[0].end_connector] if targets else None
            type_ = STORE_TYPE[conn.type] if conn.type else (STORE_TYPE[first.type] if first else "Real")
            start = _start_value(first, type_) if first is not None else _DEFAULT[type_]
            alloc(cname, type_, start)
            self.connector_types[cname] = type_
            self.var_types[cname] = type_
            self.system_inputs.append(cname)
        # component inputs that connections or manipulators feed
        wanted = [c.end for c in self.system.connections if c.end_element is not None]
        for m in self.manipulators:
            for target in m.targets():
                if target in self.system.connectors:
                    if target not in self.system_inputs:
                        raise SspError(f"manipulator target {target!r} is a system output, not an input")
                    continue
                cname, _, vname = target.partition(".")
                var = cname in self.slaves and self.slaves[cname].variables.get(vname)
                if not var or var.causality != "input":
                    raise SspError(f"manipulator target {target!r} is not an input of a component or of the system")
                if target not in wanted:
                    wanted.append(target)
        self.in_ops: dict[str, dict] = {name: {} for name in self.slaves}
        for cname, s in self.slaves.items():  # per component and type, so each batch is contiguous
            mine = [s.variables[t.partition(".")[2]] for t in wanted if t.partition(".")[0] == cname]
            for t in ("Real", "Integer", "Boolean", "String"):
                for var in (v for v in mine if STORE_TYPE[v.type] == t):
                    slot = alloc(f"{cname}.{var.name}", t, _start_value(var, t))
                    self.in_ops[cname].setdefault(t, []).append((var.valueReference, slot))
        self.input_names = set(wanted) | set(self.system_inputs)
        # links, and the system's outputs (recorded under their own names)
        self.links: list[Link] = []
        self.fanout: dict[str, list[Slot]] = {}
        for c in self.system.connections:
            where = f"{label}:{c.line} (connection {c})"
            src_t, dst_t = self.connector_types[c.start], self._end_type(c)
            check_connection_types(c, src_t, dst_t, where)
            if c.end_element is None:
                self.slots[c.end] = self.slots[c.start]
                self.var_types[c.end] = self.var_types.get(c.start, src_t)
                self.recordable.append(c.end)
                continue
            period = math.lcm(self.step_factors.get(c.start_element, 1), self.step_factors.get(c.end_element, 1))
            self.links.append(Link(self.slots[c.start], self.slots[c.end], c.transformation, str(c), period))
            if c.start_element is None:
                self.fanout.setdefault(c.start, []).append(self.slots[c.end])
        self.recordable += [n for n in self.system_inputs if n not in self.recordable]
        self.fed_by = {c.end: c for c in self.system.connections if c.end_element is not None}
        self.fed_inputs = set(self.fed_by)
        self.stores = {t: (np.array(v, dtype=DTYPES[t]) if t in DTYPES else list(v)) for t, v in values.items()}
        # inputs nothing feeds and the SSD does not declare (a bare FMU's inputs are open by nature);
        # an input the SSD declares as a connector and leaves unconnected is open on purpose
        declared = {f"{c.name}.{k}" for c in self.system.components.values() for k in c.connectors}
        self.unconnected_inputs = (
            []
            if self.system.kind == "fmu"
            else [
                f"{name}.{v.name}"
                for name, s in self.slaves.items()
                for v in s.md.modelVariables
                if v.causality == "input"
                and f"{name}.{v.name}" not in self.slots
                and f"{name}.{v.name}" not in declared
            ]
        )

    def _end_type(self, c) -> str:
        if c.end_element is None:
            conn = self.system.connectors[c.end_connector]
            return STORE_TYPE[conn.type] if conn.type else self.connector_types[c.start]
        return self.connector_types[c.end]

    def slot(self, name: str, what: str) -> Slot:
        try:
            return self.slots[name]
        except KeyError:
            raise SspError(
                f"cannot {what} {name!r}: no such output, input or system connector (known: e.g. {self.recordable[:5]})"
            ) from None

    def resolve_parameter(self, key: str, value):
        """``(component or None, variable, value)`` of a ``parameters`` entry, the value converted to
        the variable's type and checked (settable, finite, in range); else ``SspError``."""
        where = f"parameter {key}"
        if "." not in key:
            conn = self.system.connectors.get(key)
            if conn is None or conn.kind == "output":
                raise SspError(
                    f"{where}: no component.variable and no system input {key!r} (system inputs: "
                    f"{self.system_inputs}){did_you_mean(key, self.system_inputs)}"
                )
            return None, key, coerce_to(self.slots[key].type, value, where)
        cname, _, vname = key.partition(".")
        if cname not in self.slaves:
            raise SspError(
                f"{where}: no component {cname!r}; components are {sorted(self.slaves)}"
                f"{did_you_mean(cname, self.slaves)}"
            )
        var = self.slaves[cname].variables.get(vname)
        if var is None:
            raise SspError(
                f"{where}: component {cname!r} has no variable {vname!r}"
                f"{did_you_mean(vname, self.slaves[cname].variables)}"
            )
        value = coerce(var, value, where)
        self._check_parameter(self.slaves[cname], vname, STORE_TYPE[var.type], value, where)
        return cname, vname, value

    def _apply_parameters(self) -> None:
        """Sort ``parameters`` into component variables (set in initialisation) and system inputs."""
        self.component_values: dict[str, dict] = {name: {} for name in self.slaves}
        for key, value in self.extra_parameters.items():
            cname, vname, value = self.resolve_parameter(key, value)
            if cname is None:
                slot = self.slots[key]
                self.stores[slot.type][slot.index] = value
                continue
            if key in self.fed_inputs:
                if not self.override_connections:
                    raise SspError(
                        f"parameter {key}: {key} is connected (from {self.fed_by[key].start}); setting it "
                        "would be overwritten at every step. Set the source, or pass --override-connections "
                        "to cut the connection and hold this value"
                    )
                self.links = [ln for ln in self.links if ln.target != self.slots[key]]
                self.fed_inputs.discard(key)
            if key in self.slots:  # an input the execution feeds: hold the value in its slot
                slot = self.slots[key]
                self.stores[slot.type][slot.index] = value
            self.component_values[cname][vname] = value

    # -- data movement (used by the algorithm) ---------------------------------------------------
    def _bind_access(self) -> None:
        """Batched fmi2Get/Set calls per component and type, straight into the stores."""
        self.get_ops, self.set_ops = {}, {}
        for name, s in self.slaves.items():
            self.get_ops[name] = self._ops(s, self.out_ops[name], "Get")
            self.set_ops[name] = self._ops(s, self.in_ops[name], "Set")

    def _ops(self, s: Slave, groups: dict, op: str) -> list:
        ops = []
        for t, entries in groups.items():
            vrs = [vr for vr, _ in entries]
            idx = [slot.index for _, slot in entries]
            if t == "String":
                ops.append(("String", vrs, idx))
                continue
            first = idx[0]
            if idx == list(range(first, first + len(idx))):  # contiguous: one pointer into the store
                arr, n, ptr = s.access(t, vrs, self.stores[t], first)
                ops.append((f"fmi2{op}{t}", arr, n, ptr))
            else:  # pragma: no cover - the layout allocates each group contiguously
                raise AssertionError("non-contiguous slots")
        return ops

    def get_outputs(self, name: str, t: float | None) -> None:
        s = self.slaves[name]
        for op in self.get_ops[name]:
            if op[0] == "String":
                store = self.stores["String"]
                for i, v in zip(op[2], s.get_strings(op[1], t)):
                    store[i] = v
            else:
                s.fast_call(op[0], t, op[1], op[2], op[3])

    def set_inputs(self, name: str, t: float | None) -> None:
        s = self.slaves[name]
        for op in self.set_ops[name]:
            if op[0] == "String":
                store = self.stores["String"]
                s.set_strings(op[1], [store[i] for i in op[2]], t)
            else:
                s.fast_call(op[0], t, op[1], op[2], op[3])

    def do_step(self, name: str, t: float, h: float) -> None:
        self.slaves[name].do_step(t, h)

    def check_finite(self, t: float) -> None:
        """Stop with an FmuError naming the component and outputs if any Real value is NaN or infinite."""
        real = self.stores["Real"]
        if np.isfinite(real.sum()) or np.all(np.isfinite(real)):
            return
        for name in self.slaves:
            bad = [
                n
                for n, sl in self.slots.items()
                if n.partition(".")[0] == name and sl.type == "Real" and not np.isfinite(real[sl.index])
            ]
            if bad:
                raise FmuError(name, "fmi2GetReal", t, f"non-finite output(s) {bad}", self.slaves[name].log)

    def apply_manipulators(self, k: int, t: float) -> None:
        for m in self.manipulators:
            m.apply(self.view, k, t)

    # -- initialisation ------------------------------------------------------------------------
    def initialize(self) -> None:
        t0 = self.t0
        for s in self.slaves.values():
            s.instantiate()
        self._bind_access()
        for name, s in self.slaves.items():
            s.setup_experiment(t0, self.t_end)
            s.enter_initialization_mode(t0)
            values = {p: v.value for p, v in self.system.components[name].parameters.items()}
            values.update(self.component_values[name])
            s.set_values(values, t0)
        for m in self.manipulators:
            m.bind(self.view)
        self.algorithm.prepare(self, self.links)
        self.algorithm.initialize(self, t0)
        for s in self.slaves.values():
            s.exit_initialization_mode(t0)
        for name in self.slaves:
            self.get_outputs(name, t0)

    # -- run -----------------------------------------------------------------------------------
    def run(self):
        """Initialise, step to the stop time (or a terminate request), return ``self``."""
        with interrupts.handled((signal.SIGINT,), only_default=True), interrupts.deferred():
            self._run()
        return self

    def _run(self) -> None:
        """The run, with SIGINT/SIGTERM deferred to the step boundaries (``interrupts``): a signal
        ends it with ``Interrupted`` after the last whole communication point, as any error does."""
        error: BaseException | None = None
        wall = _time.perf_counter()
        pending = interrupts.pending
        try:
            self.initialize()
            view, observers = self.view, self.observers
            first = 0
            if self.resume_from is not None:
                from .checkpoint import restore

                restore(self, self.resume_from)
                first = self.resume_from.step
            for ob in observers:
                ob.start(view)
            h, t0 = self.h, self.t0
            for k in range(first, self.n_steps + 1):
                t = t0 + k * h
                self.time, self.step_index = t, k
                for ob in observers:
                    ob.observe(view, k, t)
                if k == self.n_steps:
                    break
                if self.checkpoint_path is not None and k > first and k % self.checkpoint_steps == 0:
                    self.write_checkpoint(k, t)
                if pending():
                    interrupts.check(t)
                try:
                    self.algorithm.step(self, k, t, h)
                except Terminated as stop:
                    self.stopped_by = stop
                    self.time, self.step_index = stop.time, k + 1
                    for ob in observers:
                        ob.observe(view, k + 1, stop.time, force=True)
                    break
        except BaseException as exc:
            error = exc
            raise
        finally:
            self.wall_time = _time.perf_counter() - wall
            try:
                for ob in self.observers:
                    try:
                        ob.finish(self.view, error)
                    except Exception as exc:  # noqa: BLE001 - never mask the run's own error
                        if error is None:
                            error = exc
                            raise
            finally:
                self.close()  # the FMUs are terminated and freed, their folders removed, whatever happened

    def write_checkpoint(self, k: int, t: float) -> None:
        """The run's state at t_k into ``checkpoint_path``, atomically (the previous one stays until then)."""
        from ..outputs import OutputFile
        from .checkpoint import capture

        data = capture(self, k, t).to_json().encode()
        with OutputFile(self.checkpoint_path, "checkpoint") as out:
            out.write_bytes(data)
        self.checkpoints_written += 1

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


def _start_value(var, type_: str):
    if var is None or var.start is None:
        return _DEFAULT[type_]
    return coerce_to(type_, var.start, f"start value of {var.name}")


def _bound(text) -> float | None:
    try:
        return float(text) if text is not None else None
    except ValueError:
        return None


def coerce_to(type_: str, value, where: str):
    """Convert a value (or a command-line string) to a store type."""
    try:
        if type_ == "Real":
            return float(value)
        if type_ == "Integer":
            if isinstance(value, str):
                number = int(value.strip())
            elif isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            else:
                number = int(value)
            if not INT_MIN <= number <= INT_MAX:
                raise SspError(
                    f"{value!r} is outside the range of an FMI Integer (32 bits: {INT_MIN} to {INT_MAX})", where
                )
            return number
        if type_ == "Boolean":
            if isinstance(value, str):
                if value.lower() in ("true", "1"):
                    return True
                if value.lower() in ("false", "0"):
                    return False
                raise ValueError(value)
            return bool(value)
        return str(value)
    except (TypeError, ValueError, OverflowError):
        raise SspError(f"{value!r} is not a valid {type_}", where) from None


def coerce(var, value, where: str):
    """Convert a value (or a command-line string) to the FMU variable's type."""
    return coerce_to(STORE_TYPE[var.type], value, where)
