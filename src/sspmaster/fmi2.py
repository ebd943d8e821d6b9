"""FMI 2.0 co-simulation FMUs in the master (``Simulator2``): instantiation with the process's one
capturing logger (messages routed by instance name), the FMI 2.0 lifecycle, the batched exchange
of its values with the master's stores through raw ctypes calls, and its FMU state.

Status semantics of ``do_step``: ``fmi2Discard`` with ``fmi2GetBooleanStatus(fmi2Terminated)``
true is a request to end the simulation (``Terminated``), unless the FMU logged an error during
that call (pythonfmu reports every discarded step as a terminate request, so the log decides);
any other discard, error or fatal status is an ``FmuError``; ``fmi2Pending`` (asynchronous
doStep) is refused by name.
"""

from __future__ import annotations

import ctypes

from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2LastSuccessfulTime,
    fmi2Terminated,
)

from .errors import FmuError
from .simulator import _CTYPE, STORE_TYPE, Simulator, Terminated, _raise_status

_FAST = [f"fmi2{op}{t}" for op in ("Get", "Set") for t in _CTYPE] + ["fmi2DoStep"]

_libc = ctypes.CDLL(None)
_libc.calloc.restype = ctypes.c_void_p
_libc.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
_libc.free.argtypes = [ctypes.c_void_p]


class Simulator2(Simulator):
    """An FMI 2.0 co-simulation FMU instance named after its SSP component."""

    GET_REAL = "fmi2GetReal"

    def instantiate(self) -> None:
        self.load(FMU2Slave)
        self.route_logs()
        self.call("fmi2Instantiate", lambda: self.fmu.instantiate(callbacks=_CALLBACKS, loggingOn=True))
        self.instantiated = True
        self.bind_fast_calls()

    def route_logs(self) -> None:
        """The FMU log messages of this component's name go to this instance (the one stepping)."""
        _ROUTES[self.name] = self

    def bind_fast_calls(self) -> None:
        """Raw ctypes entry points for the per-step calls (status checked here, not by fmpy)."""
        # the function objects fmpy typed (argtypes, restype) when it loaded the library
        self._raw = {f: getattr(self.fmu.dll, f) for f in _FAST}

    def fast_call(self, fname: str, t, *args) -> None:
        """fmi2Get/Set{Real,Integer,Boolean} without fmpy's wrapper; errors as in ``call``."""
        status = self._raw[fname](self.fmu.component, *args) if not self.dead else 5
        if status > 1:
            self.call(fname, lambda: _raise_status(fname, status), t)

    # -- the FMI 2.0 lifecycle ---------------------------------------------------------------------
    def setup_experiment(self, t0: float, t_end: float | None) -> None:
        self.call("fmi2SetupExperiment", lambda: self.fmu.setupExperiment(startTime=t0, stopTime=t_end), t0)

    def enter_initialization_mode(self, t0: float) -> None:
        self.call("fmi2EnterInitializationMode", self.fmu.enterInitializationMode, t0)

    def exit_initialization_mode(self, t0: float) -> None:
        self.call("fmi2ExitInitializationMode", self.fmu.exitInitializationMode, t0)
        self.initialized = True

    def set_values(self, values: dict, t, what: str = "parameters") -> None:
        """Set variables by name, one batched fmi2Set<Type> call per type."""
        by_type: dict[str, tuple[list, list]] = {}
        for vname, value in values.items():
            var = self.variables[vname]
            vrs, vals = by_type.setdefault(STORE_TYPE[var.type], ([], []))
            vrs.append(var.valueReference)
            vals.append(value)
        fmu = self.fmu
        setters = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean, "String": fmu.setString}
        for type_, (vrs, vals) in by_type.items():
            self.call(f"fmi2Set{type_} ({what})", lambda f=setters[type_], vrs=vrs, vals=vals: f(vrs, vals), t)

    def get_strings(self, vrs: list[int], t) -> list[str]:
        values = self.call("fmi2GetString", lambda: self.fmu.getString(vrs), t)
        return [v.decode() if isinstance(v, bytes) else v for v in values]

    def set_strings(self, vrs: list[int], values: list[str], t) -> None:
        self.call("fmi2SetString", lambda: self.fmu.setString(vrs, values), t)

    def do_step(self, t: float, h: float) -> None:
        """fmi2DoStep(t, h); raises ``Terminated`` for a terminate request, ``FmuError`` on failure."""
        if self.dead:
            status, seen = 5, len(self.log)
        else:
            seen = len(self.log)
            status = self._raw["fmi2DoStep"](self.fmu.component, t, h, 1)
        if status > 1:
            self.step_failed(status, t, h, seen)

    def step_failed(self, status: int, t: float, h: float, seen: int) -> None:
        """The outcome of fmi2DoStep(t, h) returning ``status`` > fmi2Warning, ``seen`` the length of
        the log before the call: ``Terminated`` for a terminate request, else ``FmuError``."""
        if status == 5 and not self.dead:
            self.errored = True
            detail = "returned fmi2Pending: asynchronous doStep is not supported by this master"
            raise FmuError(self.name, "fmi2DoStep", t, detail, self.log)
        if status == 2 and not any(m.startswith(("[error]", "[fatal]")) for m in self.log[seen:]):
            try:
                terminated = self.fmu.getBooleanStatus(fmi2Terminated)
            except Exception:  # noqa: BLE001 - the FMU does not answer: a plain discard
                terminated = False
            if terminated:
                try:
                    stopped = float(self.fmu.getRealStatus(fmi2LastSuccessfulTime))
                except Exception:  # noqa: BLE001
                    stopped = t
                raise Terminated(self.name, stopped if t <= stopped <= t + h else t)
        self.call("fmi2DoStep", lambda: _raise_status("fmi2DoStep", status), t)

    # -- FMU state (checkpoints) ------------------------------------------------------------------
    def serialized_state(self, t: float) -> bytes:
        """The FMU's state now, serialized (fmi2GetFMUstate, fmi2SerializeFMUstate, fmi2FreeFMUstate)."""
        state = self.call("fmi2GetFMUstate", self.fmu.getFMUState, t)
        try:
            return self.call("fmi2SerializeFMUstate", lambda: self.fmu.serializeFMUState(state), t)
        finally:
            self.call("fmi2FreeFMUstate", lambda: self.fmu.freeFMUState(state), t)

    def restore_serialized_state(self, data: bytes, t: float) -> None:
        """Set the FMU's state from bytes ``serialized_state`` gave (fmi2DeSerializeFMUstate, fmi2SetFMUstate)."""
        state = self.call("fmi2DeSerializeFMUstate", lambda: self.fmu.deSerializeFMUstate(data), t)
        try:
            self.call("fmi2SetFMUstate", lambda: self.fmu.setFMUState(state), t)
        finally:
            self.call("fmi2FreeFMUstate", lambda: self.fmu.freeFMUState(state), t)

    def close(self) -> None:
        if _ROUTES.get(self.name) is self:
            _ROUTES.pop(self.name, None)
        super().close()

    # -- batched exchange with the master's stores ----------------------------------------------
    def bind_exchange(self, stores: dict, outputs: dict, inputs: dict) -> None:
        """Bind one batched fmi2Get/Set call per type, straight into ``stores``: ``outputs`` and
        ``inputs`` map a store type to [(value reference, Slot), ...] (contiguous slots)."""
        self.stores = stores
        self.get_ops = self._ops(outputs, "Get")
        self.set_ops = self._ops(inputs, "Set")

    def _ops(self, groups: dict, op: str) -> list:
        ops = []
        for t, entries in groups.items():
            vrs = [vr for vr, _ in entries]
            idx = [slot.index for _, slot in entries]
            if t == "String":
                ops.append(("String", vrs, idx))
                continue
            first = idx[0]
            if idx != list(range(first, first + len(idx))):  # pragma: no cover - the wiring makes them contiguous
                raise AssertionError("non-contiguous slots")
            arr, n, ptr = self.access(t, vrs, self.stores[t], first)
            ops.append((f"fmi2{op}{t}", arr, n, ptr))
        return ops

    def read_outputs(self, t: float | None) -> None:
        """The FMU's outputs into their slots."""
        for op in self.get_ops:
            if op[0] == "String":
                store = self.stores["String"]
                for i, v in zip(op[2], self.get_strings(op[1], t)):
                    store[i] = v
            else:
                self.fast_call(op[0], t, op[1], op[2], op[3])

    def write_inputs(self, t: float | None) -> None:
        """The values in the input slots into the FMU."""
        for op in self.set_ops:
            if op[0] == "String":
                store = self.stores["String"]
                self.set_strings(op[1], [store[i] for i in op[2]], t)
            else:
                self.fast_call(op[0], t, op[1], op[2], op[3])


# One logger for every instance: fmpy's printf-formatting proxy keeps a single Python callback per
# process, and the FMI 2 logger receives the componentEnvironment, not the instance, so messages are
# routed by instance name (the SSP component name; one live instance per name in a process).
_ROUTES: dict[str, Simulator] = {}


def _route(environment, instance_name, status, category, message):
    slave = _ROUTES.get(instance_name.decode("utf-8", "replace")) if instance_name else None
    if slave is not None:
        slave._record(status, message)


_CALLBACKS = fmi2CallbackFunctions()
_CALLBACKS.logger = fmi2CallbackLoggerTYPE(_route)
_CALLBACKS.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_libc.calloc)
_CALLBACKS.freeMemory = fmi2CallbackFreeMemoryTYPE(_libc.free)
try:
    from fmpy.logging import addLoggerProxy

    addLoggerProxy(ctypes.byref(_CALLBACKS))
except Exception:  # noqa: BLE001 - without the proxy, messages arrive unformatted
    pass
