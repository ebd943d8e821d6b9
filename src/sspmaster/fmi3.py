"""FMI 3.0 co-simulation FMUs in the master, beside FMI 2.0 ones.

The master exchanges scalar values in typed stores (``connections``); an FMI 3.0 FMU joins them
through two adapters:

- **Elements** (``expand``): an FMI 3.0 variable may be an array (``<Dimension>``).  Each of its
  values becomes one *element* named ``x[1]``, ``x[2]``, ... (``x[1,2]`` for more dimensions,
  row-major), with the variable's causality, type and value reference: the wiring, ``--set``,
  parameter bindings, connections and the recording (one CSV column per element) see elements,
  as they see FMI 2.0 scalars.  A scalar keeps its name.
- **Types**: Float64 and Float32 travel as Real, Int8 ... Int32, UInt8, UInt16 and Enumeration as
  Integer (32 bits), Int64, UInt32 and UInt64 in a 64-bit store (``Int64``; a UInt64 above
  2**63 - 1 is refused when it is read), Boolean, String and Binary (byte strings; a command
  line's ``--set`` gives hexadecimal digits) as themselves.  Connections follow SSP's rules on
  these store types (Integer -> Real converts).

``Simulator3`` runs the FMI 3.0 lifecycle (instantiate with a logger of its own, initialisation
with the experiment's start and stop, ``fmi3DoStep``): ``terminateSimulation`` ends the run as an
FMI 2.0 terminate request does; an early return (not allowed: the master instantiates with
``earlyReturnAllowed = false``) that stops short of the step is an error naming the time it
reached.  What the master does not run is refused by name when the FMU is loaded: clocks (and so
scheduled execution) and FMUs without a co-simulation interface.
"""

from __future__ import annotations

import ctypes
import itertools
import math
from dataclasses import dataclass

import numpy as np

from .errors import FmuError, SspError
from .simulator import STORE_TYPE, Simulator, Terminated, _raise_status

#: the FMI 3.0 types and the store each travels in (simulator.STORE_TYPE)
STORE_TYPES = {
    t: STORE_TYPE[t]
    for t in ("Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "Enumeration")
    + ("UInt32", "Int64", "UInt64", "Boolean", "String", "Binary")
}
#: the fmpy accessor of each type (Enumeration values are Int64 in FMI 3.0)
_ACCESSOR = {t: t for t in STORE_TYPES} | {"Enumeration": "Int64"}
_REFUSED = {"Clock": "clocks"}
_INT64_MAX = 2**63 - 1


@dataclass
class Element:
    """One value of an FMI 3.0 variable: the variable itself, or one entry of an array."""

    name: str
    causality: str
    variability: str
    type: str
    valueReference: int  # noqa: N815 - fmpy's spelling, which the wiring reads
    start: object
    min: object
    max: object
    description: str | None
    variable: str  # the FMI 3.0 variable's own name
    index: int  # position within the variable (0 for a scalar)
    size: int  # values of the variable


def _dimensions(var, by_vr: dict) -> list[int]:
    sizes = []
    for d in var.dimensions:
        if d.start is not None:
            sizes.append(int(d.start))
        else:  # a structural parameter gives the size
            ref = d.variable if d.variable is not None else by_vr.get(d.valueReference)
            sizes.append(int(ref.start))
    return sizes


def _starts(var, n: int) -> list:
    start = var.start
    if start is None:
        return [None] * n
    if isinstance(start, str) and n > 1:
        start = start.split()
    if not isinstance(start, (list, tuple)):
        start = [start] * n if n == 1 else [start]
    if len(start) != n:
        return [start[0]] * n if len(start) == 1 else list(start) + [None] * (n - len(start))
    return list(start)


def expand(md, what: str, label: str) -> list[Element]:
    """The elements of every variable of an FMI 3.0 model description, in its order."""
    by_vr = {v.valueReference: v for v in md.modelVariables}
    out = []
    for v in md.modelVariables:
        if v.type in _REFUSED or getattr(v, "clocks", None):
            feature = _REFUSED.get(v.type, "clocked variables")
            raise SspError(f"{what}: variable {v.name!r} uses {feature}, which this master does not run", label)
        if v.type not in STORE_TYPES:
            raise SspError(f"{what}: variable {v.name!r} has type {v.type}, which this master does not run", label)
        sizes = _dimensions(v, by_vr) if v.dimensions else []
        n = math.prod(sizes) if sizes else 1
        names = (
            [v.name]
            if not sizes
            else [f"{v.name}[{','.join(str(i + 1) for i in idx)}]" for idx in itertools.product(*map(range, sizes))]
        )
        for i, (name, start) in enumerate(zip(names, _starts(v, n))):
            out.append(
                Element(
                    name,
                    v.causality,
                    v.variability,
                    v.type,
                    v.valueReference,
                    start,
                    v.min,
                    v.max,
                    v.description,
                    v.name,
                    i,
                    n,
                )  # fmt: skip
            )
    return out


def check_description(md, what: str, label: str) -> None:
    """An FMI 3.0 FMU this master runs: co-simulation, no clocks (so no scheduled execution)."""
    if md.coSimulation is None:
        kinds = [k for k in ("modelExchange", "scheduledExecution") if getattr(md, k, None) is not None]
        raise SspError(f"{what}: the FMU has no co-simulation interface (it offers {kinds or 'none'})", label)
    md.modelVariables = expand(md, what, label)


class Simulator3(Simulator):
    """An FMI 3.0 co-simulation FMU instance named after its SSP component."""

    GET_REAL = "fmi3GetFloat64"

    def instantiate(self) -> None:
        from fmpy.fmi3 import FMU3Slave

        self.load(FMU3Slave)

        def log(environment, status, category, message):  # FMI 3.0 gives every instance its own logger
            self._record(status, message)

        self.call("fmi3InstantiateCoSimulation", lambda: self.fmu.instantiate(loggingOn=True, logMessage=log))
        self.instantiated = True
        self._bind_step()
        self._by_vr = {}  # value reference -> the elements of the (first) variable that has it
        for e in self.md.modelVariables:
            first = self._by_vr.setdefault(e.valueReference, [e])[0]
            if e.variable == first.variable and e.index:
                self._by_vr[e.valueReference].append(e)

    def setup_experiment(self, t0: float, t_end: float | None) -> None:
        self._experiment = (t0, t_end)  # FMI 3.0 takes them when initialisation begins

    def enter_initialization_mode(self, t0: float) -> None:
        t_start, t_end = getattr(self, "_experiment", (t0, None))
        self.call(
            "fmi3EnterInitializationMode",
            lambda: self.fmu.enterInitializationMode(startTime=t_start, stopTime=t_end),
            t0,
        )

    def exit_initialization_mode(self, t0: float) -> None:
        self.call("fmi3ExitInitializationMode", self.fmu.exitInitializationMode, t0)
        self.initialized = True

    # -- values ------------------------------------------------------------------------------------
    def _get(self, type_: str, vrs: list[int], n: int, t) -> list:
        fn = getattr(self.fmu, f"get{_ACCESSOR[type_]}")
        values = self.call(f"fmi3Get{_ACCESSOR[type_]}", lambda: fn(vrs, n), t)
        if type_ == "String":
            return [v.decode() if isinstance(v, bytes) else v for v in values]
        if type_ == "Binary":
            return [bytes(v) for v in values]
        if type_ == "UInt64" and any(v > _INT64_MAX for v in values):
            raise FmuError(self.name, "fmi3GetUInt64", t, "a UInt64 value above 2**63 - 1: the master stores 64 bits")
        return values

    def _set(self, type_: str, vrs: list[int], values: list, t, what: str) -> None:
        fn = getattr(self.fmu, f"set{_ACCESSOR[type_]}")
        if type_ == "Float32":  # the FMU gets the float it would have had, rounded once
            values = [float(np.float32(v)) for v in values]
        self.call(f"fmi3Set{_ACCESSOR[type_]} ({what})", lambda: fn(vrs, values), t)

    def set_values(self, values: dict, t, what: str = "parameters") -> None:
        """Set elements by name: a whole array at a time (its other elements keep their values)."""
        arrays: dict[int, dict[int, object]] = {}
        for name, value in values.items():
            e = self.variables[name]
            arrays.setdefault(e.valueReference, {})[e.index] = value
        for vr, given in arrays.items():
            elements = self._by_vr[vr]
            type_ = elements[0].type
            current = self._get(type_, [vr], len(elements), t) if len(given) < len(elements) else [None] * len(elements)
            full = [given.get(i, current[i]) for i in range(len(elements))]
            self._set(type_, [vr], full, t, what)

    def bind_exchange(self, stores: dict, outputs: dict, inputs: dict) -> None:
        self.stores = stores
        self.get_ops = self._ops3(outputs, "Get")
        self.set_ops = self._ops3(inputs, "Set")

    def _ops3(self, groups: dict, op: str) -> list:
        """One call per FMI 3.0 type: (type, store, value references, number of values, slots), or for
        Float64 values in consecutive slots of the Real store, a raw call straight into the store
        (as FMI 2.0's ``fast_call``): ("raw", function, vr array, nvr, pointer, n, name)."""
        ops: dict[str, tuple] = {}
        for store_type, entries in groups.items():
            seen: dict[int, int] = {}  # value reference -> entries of it so far (arrays, aliases)
            for vr, slot in entries:
                elements = self._by_vr[vr]
                type_ = elements[0].type
                vrs, offsets, positions, idx, sizes = ops.setdefault(type_, ([], {}, [], [], store_type))[:5]
                if vr not in offsets:
                    offsets[vr] = sum(len(self._by_vr[r]) for r in vrs)
                    vrs.append(vr)
                k = seen.get(vr, 0)
                seen[vr] = k + 1
                positions.append(offsets[vr] + k % len(elements))  # an alias reads the same values again
                idx.append(slot.index)
        out = []
        for type_, (vrs, _, positions, idx, store_type) in ops.items():
            n = sum(len(self._by_vr[r]) for r in vrs)
            plain = positions == list(range(n)) and idx == list(range(idx[0], idx[0] + len(idx)))
            if type_ == "Float64" and plain:
                name = f"fmi3{op}Float64"
                arr, _, ptr = self.access("Real", vrs, self.stores["Real"], idx[0])
                out.append(("raw", getattr(self.fmu.dll, name), arr, len(vrs), ptr, n, name))
            else:
                out.append((type_, store_type, vrs, n, np.array(idx, np.intp), np.array(positions, np.intp)))
        return out

    def _raw(self, op: tuple, t) -> None:
        _, fn, arr, nvr, ptr, n, name = op
        status = fn(self.fmu.component, arr, nvr, ptr, n) if not self.dead else 5
        if status > 1:
            self.call(name, lambda: _raise_status(name, status), t)

    def read_outputs(self, t: float | None) -> None:
        for op in self.get_ops:
            if op[0] == "raw":
                self._raw(op, t)
                continue
            type_, store_type, vrs, n, idx, positions = op
            values = self._get(type_, vrs, n, t)
            store = self.stores[store_type]
            if store_type in ("String", "Binary"):
                for i, p in zip(idx, positions):
                    store[i] = values[p]
            else:
                store[idx] = np.asarray(values)[positions]

    def write_inputs(self, t: float | None) -> None:
        for op in self.set_ops:
            if op[0] == "raw":
                self._raw(op, t)
                continue
            type_, store_type, vrs, n, idx, positions = op
            store = self.stores[store_type]
            values = [None] * n  # each value once, from its first slot
            for i, p in zip(idx.tolist(), positions.tolist()):
                if values[p] is None:
                    values[p] = store[i] if store_type in ("String", "Binary") else store[i].item()
            self._set(type_, vrs, values, t, "inputs")

    # -- stepping and state ------------------------------------------------------------------------
    def _bind_step(self) -> None:
        """The raw fmi3DoStep and its four out-arguments, made once (fmpy's doStep makes them per call)."""
        from fmpy.fmi3 import fmi3Boolean, fmi3Float64

        self._flags = [fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64()]
        self._step_args = [ctypes.byref(f) for f in self._flags]
        self._do_step = self.fmu.dll.fmi3DoStep

    def do_step(self, t: float, h: float) -> None:
        """fmi3DoStep(t, h); ``Terminated`` for terminateSimulation, ``FmuError`` on failure."""
        if self.dead:
            self.call("fmi3DoStep", lambda: None, t)
        status = self._do_step(self.fmu.component, t, h, True, *self._step_args)
        if status > 1:
            self.call("fmi3DoStep", lambda: _raise_status("fmi3DoStep", status), t)
        terminate, early, reached = self._flags[1].value, self._flags[2].value, self._flags[3].value
        if terminate:
            raise Terminated(self.name, reached if t <= reached <= t + h else t)
        if early and reached < t + h - 1e-9 * max(1.0, abs(t + h)):
            detail = f"returned early at t = {reached:.9g} s, although the master did not allow early return"
            raise FmuError(self.name, "fmi3DoStep", t, detail, self.log)

    def serialized_state(self, t: float) -> bytes:
        state = self.call("fmi3GetFMUState", self.fmu.getFMUState, t)
        try:
            return bytes(self.call("fmi3SerializeFMUState", lambda: self.fmu.serializeFMUState(state), t))
        finally:
            self.call("fmi3FreeFMUState", lambda: self.fmu.freeFMUState(state), t)

    def restore_serialized_state(self, data: bytes, t: float) -> None:
        state = self.call("fmi3DeserializeFMUState", lambda: self.fmu.deserializeFMUState(data), t)
        try:
            self.call("fmi3SetFMUState", lambda: self.fmu.setFMUState(state), t)
        finally:
            self.call("fmi3FreeFMUState", lambda: self.fmu.freeFMUState(state), t)
