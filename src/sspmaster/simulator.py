"""The master's handle on one FMU instance, whatever its FMI version: ``Simulator``, the interface
the algorithms, the stepper and the execution use, with what FMI 2.0 and 3.0 share (loading the
binary, guarded calls, the log, freeing, raw access to the stores).  ``fmi2.Simulator2`` and
``fmi3.Simulator3`` implement it, siblings; ``fmus.open_simulator`` gives an FMU the one it needs.

Every FMI call goes through ``call``: a failing status becomes an ``FmuError`` naming the
component, the call and the time, with the messages the FMU logged; after a fatal status (or an
exception the FMU raised) no further call reaches that instance, not even ``freeInstance``.
"""

from __future__ import annotations

import ctypes
import os
import shutil
from pathlib import Path

from fmpy.fmi1 import FMICallException

from .errors import FmuError
from .interpreters import protocol_for
from .quirks import quirks_for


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
#: the C type of each store's values (the raw access of the batched exchange)
_CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}


class Terminated(Exception):  # noqa: N818 - a request, not an error
    """An FMU asked to end the simulation (fmi2Discard + fmi2Terminated); not an error."""

    def __init__(self, component: str, time: float) -> None:
        super().__init__(f"FMU '{component}' asked to terminate the simulation at t = {time:.9g} s")
        self.component = component
        self.time = time


#: messages logged by any instance so far (the native step looks at the logs only when it moves)
_LOGGED = [0]


class Simulator:
    """One FMU instance named after its SSP component (see the module docstring)."""

    #: the FMI call that reads Real outputs, as errors name it (each FMI version sets its own)
    GET_REAL = ""

    def __init__(self, name: str, fmu_path: Path, source_label: str, unzip_dir: Path, md, cache=None) -> None:
        """The FMU ``fmu_path`` of component ``name``, unpacked in ``unzip_dir`` with its model
        description ``md`` (``fmus.open_simulator``); ``cache`` (an ``fmus.FmuCache``) owns the
        folder where it is given."""
        self.name = name
        self.fmu_path = Path(fmu_path)
        self.source_label = source_label
        self.log: list[str] = []
        self.fmu = None  # fmpy's FMU2Slave or FMU3Slave once loaded
        self.instantiated = False
        self.initialized = False
        self.dead = False  # fatal: no further calls
        self.errored = False
        self.time: float | None = None
        self.cache = cache
        self.unzip_dir, self.md = Path(unzip_dir), md
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.quirks = quirks_for(self.md)
        self.protocol = protocol_for(self.unzip_dir)  # the interpreter protocol it follows, if any

    # -- what each FMI version implements (fmi2.Simulator2, fmi3.Simulator3) ---------------------
    def instantiate(self) -> None:
        """Load the binary and instantiate the FMU (co-simulation, logging on)."""
        raise NotImplementedError

    def setup_experiment(self, t0: float, t_end: float | None) -> None:
        """The experiment's start and stop (FMI 3.0 takes them when initialisation begins)."""
        raise NotImplementedError

    def enter_initialization_mode(self, t0: float) -> None:
        raise NotImplementedError

    def exit_initialization_mode(self, t0: float) -> None:
        raise NotImplementedError

    def set_values(self, values: dict, t, what: str = "parameters") -> None:
        """Set variables by name ({name: value}), batched by type; ``what`` names them in errors."""
        raise NotImplementedError

    def bind_exchange(self, stores: dict, outputs: dict, inputs: dict) -> None:
        """Bind the batched exchange with the master's ``stores``: ``outputs`` and ``inputs`` map a
        store type to [(value reference, Slot), ...] (``wiring.Wiring``)."""
        raise NotImplementedError

    def read_outputs(self, t: float | None) -> None:
        """The FMU's outputs into their slots."""
        raise NotImplementedError

    def write_inputs(self, t: float | None) -> None:
        """The values in the input slots into the FMU."""
        raise NotImplementedError

    def do_step(self, t: float, h: float) -> None:
        """One step from t of h; ``Terminated`` for a terminate request, ``FmuError`` on failure."""
        raise NotImplementedError

    def serialized_state(self, t: float) -> bytes:
        """The FMU's state now, serialized (checkpoints)."""
        raise NotImplementedError

    def restore_serialized_state(self, data: bytes, t: float) -> None:
        """Set the FMU's state from bytes ``serialized_state`` gave."""
        raise NotImplementedError

    # -- shared -------------------------------------------------------------------------------------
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

    def close(self) -> None:
        """terminate + freeInstance where allowed; never raises."""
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

    def access(self, type_: str, vrs: list[int], buffer, offset: int):
        """(vr array, n, pointer into ``buffer`` at ``offset``) for repeated fmi2Get/Set<type_>."""
        arr = (ctypes.c_uint32 * len(vrs))(*vrs)
        ctype = _CTYPE[type_]
        address = buffer.ctypes.data + buffer.itemsize * offset
        return arr, len(vrs), ctypes.cast(ctypes.c_void_p(address), ctypes.POINTER(ctype))


def _raise_status(fname: str, status: int):
    raise FMICallException(fname, status)
