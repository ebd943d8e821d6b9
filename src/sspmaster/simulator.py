"""The master's handle on one FMU instance (``Simulator``): extraction, instantiation with a
capturing logger, the FMI 2.0 lifecycle, the batched exchange of its values with the master's
stores, and its FMU state.

Every FMI call goes through ``call``: a failing status becomes an ``FmuError`` naming the
component, the call and the time, with the messages the FMU logged; after ``fmi2Fatal`` (or an
exception the FMU raised) no further call reaches that instance, not even ``freeInstance``.

Status semantics of ``do_step``: ``fmi2Discard`` with ``fmi2GetBooleanStatus(fmi2Terminated)``
true is a request to end the simulation (``Terminated``), unless the FMU logged an error during
that call (pythonfmu reports every discarded step as a terminate request, so the log decides);
any other discard, error or fatal status is an ``FmuError``; ``fmi2Pending`` (asynchronous
doStep) is refused by name.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import tempfile
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Integer,
    fmi2LastSuccessfulTime,
    fmi2Real,
    fmi2Terminated,
    fmi2ValueReference,
)

from .errors import FmuError, SspError
from .quirks import quirks_for
from .ssp.archive import check_model_description, safe_extract


def _folder_word(name: str) -> str:
    """A component's name as part of a folder's name: a '/' (or any other character a file name may
    not hold or a shell would trip on) becomes '_'; a name is the SSD's to choose, a folder is ours."""
    return "".join(c if c.isalnum() or c in "-_.," else "_" for c in name)[:40] or "component"


_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
#: how each FMI type is stored and exchanged (Enumeration travels as Integer); FMI 3.0's types: fmi3.py
STORE_TYPE = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean", "String": "String"}
STORE_TYPE.update(
    {t: "Real" for t in ("Float64", "Float32")}
    | {t: "Integer" for t in ("Int8", "UInt8", "Int16", "UInt16", "Int32")}
    | {t: "Int64" for t in ("UInt32", "Int64", "UInt64")}
    | {"Binary": "Binary"}
)
_CTYPE = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}
_FAST = [f"fmi2{op}{t}" for op in ("Get", "Set") for t in _CTYPE] + ["fmi2DoStep"]


class Terminated(Exception):  # noqa: N818 - a request, not an error
    """An FMU asked to end the simulation (fmi2Discard + fmi2Terminated); not an error."""

    def __init__(self, component: str, time: float) -> None:
        super().__init__(f"FMU '{component}' asked to terminate the simulation at t = {time:.9g} s")
        self.component = component
        self.time = time


#: messages logged by any instance so far (the native step looks at the logs only when it moves)
_LOGGED = [0]

_libc = ctypes.CDLL(None)
_libc.calloc.restype = ctypes.c_void_p
_libc.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
_libc.free.argtypes = [ctypes.c_void_p]


class Simulator:
    """An FMI 2.0 co-simulation FMU instance named after its SSP component."""

    def __init__(self, name: str, fmu_path: Path, source_label: str, cache: FmuCache | None = None) -> None:
        self.name = name
        self.fmu_path = Path(fmu_path)
        self.source_label = source_label
        self.log: list[str] = []
        self.fmu: FMU2Slave | None = None
        self.instantiated = False
        self.initialized = False
        self.dead = False  # fatal: no further calls
        self.errored = False
        self.time: float | None = None
        self.cache = cache
        if cache is not None:
            self.unzip_dir, self.md = cache.get(self.fmu_path, name, source_label)
        else:
            self.unzip_dir = Path(tempfile.mkdtemp(prefix=f"sspmaster_{_folder_word(name)}_"))
            try:
                self.md = extract_and_read(self.fmu_path, self.unzip_dir, name, source_label)
            except BaseException:
                self.cleanup_files()
                raise
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.quirks = quirks_for(self.md)

    def _record(self, status: int, message: bytes | None) -> None:
        _LOGGED[0] += 1
        text = message.decode("utf-8", "replace") if message else ""
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        self.log.append(f"[{label}] {text}")

    def load(self, slave_class) -> None:
        """Load the FMU's shared library as fmpy's ``slave_class`` (FMU2Slave, FMU3Slave)."""
        self.quirks.before_load()
        cwd = os.getcwd()
        try:
            self.fmu = slave_class(
                guid=self.md.guid,
                unzipDirectory=str(self.unzip_dir),
                modelIdentifier=self.md.coSimulation.modelIdentifier,
                instanceName=self.name,
            )
        except Exception as exc:  # noqa: BLE001
            raise FmuError(self.name, "loading the shared library", None, str(exc)) from None
        finally:
            os.chdir(cwd)  # fmpy changes into binaries/ and does not change back when loading fails

    def instantiate(self) -> None:
        self.load(FMU2Slave)
        self.route_logs()
        self.call("fmi2Instantiate", lambda: self.fmu.instantiate(callbacks=_CALLBACKS, loggingOn=True))
        self.instantiated = True
        self.bind_fast_calls()

    def route_logs(self) -> None:
        """The FMU log messages of this component's name go to this instance (the one stepping)."""
        _ROUTES[self.name] = self

    def call(self, what: str, fn, time: float | None = None):
        """Run one FMI call; turn a failing status or exception into FmuError."""
        if self.dead:
            raise FmuError(self.name, what, time, "refused: the FMU reported a fatal error earlier", self.log)
        try:
            return fn()
        except FMICallException as exc:
            if exc.status >= 4:
                self.dead = True  # fmi2Fatal: no further call, not even freeInstance
            elif exc.status == 3:
                self.errored = True  # fmi2Error: only freeInstance is allowed
            detail = f"status {_STATUS[exc.status] if exc.status < len(_STATUS) else exc.status}"
        except Exception as exc:  # noqa: BLE001 - fmpy raises plain Exception on instantiate
            self.dead = True
            detail = f"{type(exc).__name__}: {exc}"
        errors = [m for m in self.log if not m.startswith("[ok]") and "Traceback (most recent call last)" not in m]
        if errors:  # the first complaint names the cause; later ones are consequences
            detail += f"; the FMU said: {errors[0]}"
        raise FmuError(self.name, what, time, detail, self.log)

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
        """terminate + freeInstance where allowed; never raises."""
        if _ROUTES.get(self.name) is self:
            _ROUTES.pop(self.name, None)
        if self.fmu is not None and self.instantiated and not self.dead:
            try:
                if self.initialized and not self.errored:
                    self.fmu.terminate()
            except Exception:  # noqa: BLE001
                pass
            try:
                if self.initialized or self.quirks.free_before_initialization:
                    self.fmu.freeInstance()  # (else left to the process exit: quirks.py)
            except Exception:  # noqa: BLE001
                pass
        self.instantiated = self.initialized = False
        self.fmu = None
        self.cleanup_files()

    def cleanup_files(self) -> None:
        if self.cache is None:  # a cache owns (and later removes) its folders
            shutil.rmtree(self.unzip_dir, ignore_errors=True)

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

    def access(self, type_: str, vrs: list[int], buffer, offset: int):
        """(vr array, n, pointer into ``buffer`` at ``offset``) for repeated fmi2Get/Set<type_>."""
        arr = (fmi2ValueReference * len(vrs))(*vrs)
        ctype = _CTYPE[type_]
        address = buffer.ctypes.data + buffer.itemsize * offset
        return arr, len(vrs), ctypes.cast(ctypes.c_void_p(address), ctypes.POINTER(ctype))


def _raise_status(fname: str, status: int):
    raise FMICallException(fname, status)


def extract_and_read(fmu_path: Path, dest: Path, name: str, label: str):
    """Safely extract an FMU and read its model description (FMI 2.0 co-simulation only), within
    the run's limits (``ssp.archive``); the binary it names must be a file inside the FMU."""
    safe_extract(fmu_path, dest, label)
    md_path = dest / "modelDescription.xml"
    try:
        data = md_path.read_bytes()
    except OSError:
        raise SspError(f"component {name!r}: the FMU has no modelDescription.xml", label) from None
    check_model_description(data, f"{label}: modelDescription.xml")
    try:
        md = read_model_description(str(md_path))
    except Exception as exc:  # noqa: BLE001 - fmpy raises several types
        raise SspError(f"component {name!r}: invalid modelDescription.xml: {exc}", label) from None
    check_fmu_description(md, f"component {name!r}", label)
    return md


#: FMI 2.0: the modelIdentifier is a C name (it names the binary and prefixes its functions)
_C_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def check_fmu_description(md, what: str, label: str) -> None:
    """Co-simulation, FMI 2.0 or 3.0 (``fmi3.check_description``), and a modelIdentifier that is a C
    name (never a path out of the FMU)."""
    if md.fmiVersion.startswith("3."):
        from .fmi3 import check_description

        check_description(md, what, label)
    elif not md.fmiVersion.startswith("2."):
        raise SspError(f"{what}: FMI {md.fmiVersion} is not supported (2.0 and 3.0 are)", label)
    if md.coSimulation is None:
        raise SspError(f"{what}: the FMU does not support co-simulation", label)
    identifier = md.coSimulation.modelIdentifier or ""
    if not _C_NAME.fullmatch(identifier):
        raise SspError(
            f"{what}: modelIdentifier {identifier!r} is not a C identifier (FMI 2.0, 2.2.1); it names the FMU's "
            "binary, so it could point outside the FMU",
            label,
        )


def open_simulator(name: str, fmu_path: Path, source_label: str, cache: FmuCache | None = None) -> Simulator:
    """A ``Simulator`` for an FMI 2.0 FMU, a ``fmi3.Simulator3`` for an FMI 3.0 one."""
    sim = Simulator(name, fmu_path, source_label, cache)
    if sim.md.fmiVersion.startswith("3."):
        from .fmi3 import Simulator3

        sim.__class__ = Simulator3  # the same handle; the FMI 3.0 calls
    return sim


class FmuCache:
    """Extracted FMUs kept for repeated runs (one extraction per FMU file per process)."""

    def __init__(self) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="sspmaster_cache_"))
        self.entries: dict[tuple, tuple[Path, object]] = {}

    def get(self, fmu_path: Path, name: str, label: str):
        st = fmu_path.stat()
        key = (str(fmu_path.resolve()), st.st_size, st.st_mtime_ns)
        if key not in self.entries:
            dest = self.root / f"{len(self.entries)}_{fmu_path.stem}"
            self.entries[key] = (dest, extract_and_read(fmu_path, dest, name, label))
        return self.entries[key]

    def close(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)
        self.entries.clear()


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
