"""One FMU instance: extraction, instantiation with a capturing logger, guarded FMI calls.

Every FMI call goes through ``call``: a failing status becomes an ``FmuError`` naming the
component, the call and the time, with the messages the FMU logged; after ``fmi2Fatal`` (or an
exception the FMU raised) no further call reaches that instance, not even ``freeInstance``.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import tempfile
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Real,
    fmi2ValueReference,
)

from ..errors import FmuError, SspError
from ..ssp.archive import safe_extract

_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
_libc = ctypes.CDLL(None)
_libc.calloc.restype = ctypes.c_void_p
_libc.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
_libc.free.argtypes = [ctypes.c_void_p]


class Slave:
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
            self.variables = {v.name: v for v in self.md.modelVariables}
            return
        self.unzip_dir = Path(tempfile.mkdtemp(prefix=f"ftq_fmu_{name}_"))
        try:
            self.md = extract_and_read(self.fmu_path, self.unzip_dir, name, source_label)
            self.variables = {v.name: v for v in self.md.modelVariables}
        except BaseException:
            self.cleanup_files()
            raise

    # -- lifecycle -----------------------------------------------------------------------------
    def _record(self, status: int, message: bytes | None) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        self.log.append(f"[{label}] {text}")

    def instantiate(self) -> None:
        cwd = os.getcwd()
        try:
            self.fmu = FMU2Slave(
                guid=self.md.guid,
                unzipDirectory=str(self.unzip_dir),
                modelIdentifier=self.md.coSimulation.modelIdentifier,
                instanceName=self.name,
            )
        except Exception as exc:  # noqa: BLE001
            raise FmuError(self.name, "loading the shared library", None, str(exc)) from None
        finally:
            os.chdir(cwd)  # fmpy changes into binaries/ and does not change back when loading fails
        _ROUTES[self.name] = self
        self.call("fmi2Instantiate", lambda: self.fmu.instantiate(callbacks=_CALLBACKS, loggingOn=True))
        self.instantiated = True
        self.bind_fast_calls()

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
        self._raw = {f: getattr(self.fmu.dll, f) for f in ("fmi2GetReal", "fmi2SetReal", "fmi2DoStep")}

    def fast_call(self, fname: str, t, *args) -> None:
        """fmi2GetReal / fmi2SetReal / fmi2DoStep without fmpy's wrapper; errors as in ``call``."""
        status = self._raw[fname](self.fmu.component, *args) if not self.dead else 5
        if status > 1:
            self.call(fname, lambda: _raise_status(fname, status), t)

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
                self.fmu.freeInstance()
            except Exception:  # noqa: BLE001
                pass
        self.instantiated = self.initialized = False
        self.fmu = None
        self.cleanup_files()

    def cleanup_files(self) -> None:
        if self.cache is None:  # a cache owns (and later removes) its folders
            shutil.rmtree(self.unzip_dir, ignore_errors=True)

    # -- batched real access -------------------------------------------------------------------
    def real_access(self, vrs: list[int], buffer, offset: int):
        """(vr array, n, pointer into ``buffer`` at ``offset``) for repeated fmi2Get/SetReal."""
        arr = (fmi2ValueReference * len(vrs))(*vrs)
        ptr = ctypes.cast(ctypes.c_void_p(buffer.ctypes.data + 8 * offset), ctypes.POINTER(fmi2Real))
        return arr, len(vrs), ptr


def _raise_status(fname: str, status: int):
    raise FMICallException(fname, status)


def extract_and_read(fmu_path: Path, dest: Path, name: str, label: str):
    """Safely extract an FMU and read its model description (FMI 2.0 co-simulation only)."""
    safe_extract(fmu_path, dest, label)
    try:
        md = read_model_description(str(dest / "modelDescription.xml"))
    except Exception as exc:  # noqa: BLE001 - fmpy raises several types
        raise SspError(f"component {name!r}: invalid modelDescription.xml: {exc}", label) from None
    if md.coSimulation is None:
        raise SspError(f"component {name!r}: the FMU does not support co-simulation", label)
    if not md.fmiVersion.startswith("2."):
        raise SspError(f"component {name!r}: FMI {md.fmiVersion} is not supported (2.0 only)", label)
    return md


class FmuCache:
    """Extracted FMUs kept for repeated runs (one extraction per FMU file per process)."""

    def __init__(self) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="ftq_fmucache_"))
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
_ROUTES: dict[str, Slave] = {}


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
