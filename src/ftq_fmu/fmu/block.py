"""What the FMI 2.0 and FMI 3.0 adapters share: one block's values, signals and discipline.

``Block`` holds no FMI: the values of a core block's table (``ftq_fmu.core``) in one list, by
element (a scalar, or one entry of a vector parameter, in the table's order), the named signals as
slices of it, the parameters ``build`` gets, host time on the communication grid (``on_grid``),
the step with its error discipline (``_step``), and the FMU state.  ``slave_base.py`` (pythonfmu,
FMI 2.0) and ``slave_base3.py`` (pythonfmu3, FMI 3.0) declare these values as FMI variables and
route the FMI calls to them; a slave script is written once, against either
(``from ftq_fmu.fmu.slave_base import BlockSlave``; the FMI 3.0 build carries ``slave_base3.py``
under that name).

Behaviour every slave inherits:
- in initialization mode, reading an output recomputes it from the current parameters and inputs,
  so a master can exchange initial values until they are consistent;
- every exception from the core is caught, logged with status error (naming the slave, the call
  and the time) and turned into a discard of the step; the slave never raises into the exporter's
  C layer, which would report a fatal error;
- start values: the build (and ``ftq-tune --fmu``) writes the FMU's start values into its model
  description and into ``resources/ftq_start_values.json``; a variable takes its start from that
  file where it has one, so the FMU runs with the start values it declares;
- **FMU state**: ``_get_fmu_state`` captures the whole slave, not only its registered variables
  (the exporters' default), as plain data: every value, the time and flags, the plain values
  ``build`` made, and the state of each core object ``build`` made (its ``state()``: the plant's
  state and noise generator, the differentiator's chains and previous samples, the controller's
  dynamic extension); the rest (the reference's trajectory) is rebuilt from the parameters.
  Serialized (``_fmu_state_to_bytes``) as a checked frame: magic, format version, the FMU's GUID,
  the state as JSON, CRC-32 (docs/FMU_STATE.md).  Deserializing parses that frame and nothing else
  (no pickle, no object named by the bytes is made) and refuses, with the reason logged at
  ``_set_fmu_state``, a state that is damaged, another FMU's, or not of this format; setting a state
  checks every field against freshly built cores (``core.snapshot``) and leaves the instance as it
  was if any is wrong.  Stepping on from a restored state, in the same process or in a new one from
  the serialized bytes, gives the outputs of the run that never stopped, bit for bit.
"""

from __future__ import annotations

import json
import math
import os
import struct
import traceback

from ftq_fmu.core.snapshot import conform, is_plain, plain

from . import _runtime  # refuses a Python too old for this code, with a clear message
from .declaration import scalars

START_VALUES_FILE = _runtime.START_VALUES_FILE
#: written by the build under resources/: its first line ``ftq-fmu interface 1``, a line ``guid <GUID>``
INTERFACE_FILE = _runtime.INTERFACE_FILE
_CASTS = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
_INT32 = (-(2**31), 2**31 - 1)  # the range of an FMI Integer (FMI 3.0: Int32) value


def _start_values(resources) -> dict:
    """The start values recorded in ``resources/ftq_start_values.json`` (empty outside a built FMU)."""
    if not resources:
        return {}
    try:
        with open(os.path.join(resources, START_VALUES_FILE)) as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}


def _interface_guid(resources) -> str:
    """The FMU's GUID (FMI 3.0: instantiation token) from ``resources/ftq_interface.txt``; "" without it."""
    if not resources:
        return ""
    try:
        with open(os.path.join(resources, INTERFACE_FILE), encoding="utf-8") as f:
            lines = f.read().splitlines()
    except (OSError, ValueError):
        return ""
    if not lines or not lines[0].startswith("ftq-fmu interface"):
        return ""
    return next((line[5:].strip() for line in lines[1:] if line.startswith("guid ")), "")


# -- the serialized FMU state (docs/FMU_STATE.md) -------------------------------------------------
STATE_MAGIC = b"FTQSTATE"
STATE_VERSION = 1
_HEAD = struct.Struct("<8sII")  # magic, format version, length of the GUID
_U64 = struct.Struct("<Q")  # length of the payload
_U32 = struct.Struct("<I")  # CRC-32
#: the keys of the payload, the state dict (``Block._get_fmu_state``)
STATE_KEYS = frozenset({"block", "attributes", "cores", "rebuilt"})


def _crc_table() -> tuple[int, ...]:
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
        table.append(c)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc32(data, crc: int = 0) -> int:
    """CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320): the value of ``zlib.crc32``, in pure
    Python (the interpreter an FMU carries has no zlib)."""
    table = _CRC_TABLE
    crc ^= 0xFFFFFFFF
    for b in data:
        crc = table[(crc ^ b) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


class InvalidState:
    """What deserializing gives for bytes that are not a state of this FMU: the reason, no data.

    Serializing it gives no bytes (``b""``: a loader reads a size of 0 as invalid); setting it logs
    the reason with status error and changes nothing."""

    __slots__ = ("reason",)

    def __init__(self, reason: str) -> None:
        self.reason = reason

    def __repr__(self) -> str:
        return f"InvalidState({self.reason!r})"


def _payload_problem(state) -> str | None:
    """What is wrong with the shape of a state dict (its fields are checked when it is set), or None."""
    if type(state) is not dict:
        return f"a state is a dict, got {type(state).__name__}"
    if set(state) != STATE_KEYS:
        return f"the keys {sorted(state)} are not {sorted(STATE_KEYS)}"
    block, attributes, cores, rebuilt = (state[k] for k in ("block", "attributes", "cores", "rebuilt"))
    if type(block) is not dict or set(block) != set(Block._STATE):
        return f"'block' must hold the fields {list(Block._STATE)}"
    x = block["_x"]
    if type(x) is not list or not all(type(v) in (float, int, bool, str) for v in x):
        return "'block._x' must be a list of numbers, booleans and strings"
    if type(attributes) is not dict or not is_plain(attributes):
        return "'attributes' must be a dict of plain values"
    if type(cores) is not dict or not all(type(v) is dict for v in cores.values()) or not is_plain(cores):
        return "'cores' must be a dict of plain dicts"
    if type(rebuilt) is not list or not all(type(v) is str for v in rebuilt):
        return "'rebuilt' must be a list of names"
    return None


def encode_state(state: dict, guid: str) -> bytes:
    """The frame of docs/FMU_STATE.md: ``FTQSTATE`` | uint32 version | uint32 G | GUID | uint64 P |
    JSON payload | uint32 CRC-32 of everything before it (little-endian)."""
    payload = json.dumps(state, sort_keys=True, separators=(",", ":"), allow_nan=True).encode("utf-8")
    g = guid.encode("utf-8")
    body = b"".join((_HEAD.pack(STATE_MAGIC, STATE_VERSION, len(g)), g, _U64.pack(len(payload)), payload))
    return body + _U32.pack(crc32(body))


def decode_state(data, guid: str):
    """The state dict a frame of this FMU (``guid``) holds, else an ``InvalidState`` with the reason.

    Never raises, and reads the bytes with ``struct`` and ``json`` only: nothing in them names an
    object to make or code to run."""
    try:
        return _decode(bytes(data), guid)
    except Exception as exc:  # noqa: BLE001 - whatever the bytes are, the answer is a refusal
        return InvalidState(f"FMU state: unreadable ({type(exc).__name__}: {exc})")


def _decode(data: bytes, guid: str):
    if data[:1] == b"\x80":
        return InvalidState("FMU state: an FMU state in the old pickle format of earlier ftq-fmu FMUs: refused")
    n = len(data)
    if n < len(STATE_MAGIC) and STATE_MAGIC.startswith(data):
        return InvalidState(f"FMU state: truncated ({n} bytes)")
    if data[: len(STATE_MAGIC)] != STATE_MAGIC:
        return InvalidState(f"FMU state: not an ftq-fmu FMU state (no {STATE_MAGIC.decode()} header)")
    if n < _HEAD.size:
        return InvalidState(f"FMU state: truncated ({n} bytes)")
    _, version, g = _HEAD.unpack_from(data)
    if version != STATE_VERSION:
        return InvalidState(f"FMU state: format version {version}; this FMU reads version {STATE_VERSION}")
    at = _HEAD.size + g
    if n < at + _U64.size:
        return InvalidState(f"FMU state: truncated ({n} bytes)")
    (p,) = _U64.unpack_from(data, at)
    end = at + _U64.size + p
    if n < end + _U32.size:
        return InvalidState(f"FMU state: truncated ({n} bytes, the frame says {end + _U32.size})")
    if n > end + _U32.size:
        return InvalidState(f"FMU state: {n - end - _U32.size} bytes after the end of the frame")
    if _U32.unpack_from(data, end)[0] != crc32(memoryview(data)[:end]):
        return InvalidState("FMU state: checksum mismatch")
    try:
        theirs = data[_HEAD.size : at].decode("utf-8")
    except UnicodeDecodeError:
        return InvalidState("FMU state: its GUID is not UTF-8")
    if theirs != guid:
        return InvalidState(f"FMU state written by another FMU (GUID {theirs!r}; this FMU's is {guid!r})")
    try:
        state = json.loads(data[at + _U64.size : end].decode("utf-8"))
    except (ValueError, RecursionError) as exc:
        return InvalidState(f"FMU state: the payload is not JSON ({exc})")
    problem = _payload_problem(state)
    if problem:
        return InvalidState(f"FMU state: not a state of an ftq-fmu FMU: {problem}")
    return state


def _is_core(value) -> bool:
    """An object whose state travels as its ``state()`` data (restored with ``restore``)."""
    return callable(getattr(value, "state", None)) and callable(getattr(value, "restore", None))


class StateError(ValueError):
    """An FMU state that cannot be taken or set (the message says why)."""


def _slice_or_list(indices: list[int]):
    """``indices`` as a slice when they are consecutive, else the list itself."""
    if indices and indices == list(range(indices[0], indices[0] + len(indices))):
        return slice(indices[0], indices[0] + len(indices))
    return indices


class Block:
    """The values and hooks of one block's slave (mixed into an exporter's slave class).

    A slave implements ``build(p)`` (create the core object from the parameter values ``p``),
    ``publish()`` (write the outputs) and ``step(t, h)``, reading and writing named signals."""

    variables = None  # the block's Table
    role: str | None = None  # how the project layer finds the component (``fmu.catalog``, ``api.ROLES``)
    _ERROR = None  # the exporter's error status (for ``log``)
    _OK = None  # and its OK status: details (a traceback) that only a host asking for logAll wants

    def _layout(self, resources) -> list:
        """Lay out the table's values by element; return its FMI scalars (``declaration.Scalar``)."""
        cls = type(self)
        if "_guid" not in vars(cls):  # once per class: the (de)serializers run on the class
            cls._guid = _interface_guid(resources)
        self._x: list = []
        self._types: list[type] = []  # the Python type of each value (an FMU state is checked against it)
        self._index: dict[str, int] = {}  # FMI element name -> its place in _x
        self._real_outputs: list[int] = []
        self._parameters: dict[str, int | slice] = {}  # core name -> where it sits in _x
        self._dirty = True
        self._initializing = False
        self._failed: str | None = None
        self.start_time = 0.0
        self.time = 0.0
        self._now = self._next = self._h = self._k = None  # the step being made (``_step``)
        starts = _start_values(resources)
        signals: dict[str, list[int]] = {}
        found = scalars(self.variables)
        for s in found:
            i = len(self._x)
            self._x.append(_CASTS[s.type](starts.get(s.name, s.default)))
            self._types.append(_CASTS[s.type])
            self._index[s.name] = i
            v = s.variable
            if v.kind == "output" and s.type == "Real":
                self._real_outputs.append(i)
            if v.group:
                signals.setdefault(v.group, []).append(i)
            if v.kind == "parameter":
                self._parameters[v.name] = i if s.index is None else slice(i - s.index + 1, i + 1)
        # where each signal (and the set of Real outputs) sits in _x: a slice, as in our tables, or a list
        self._where = {g: _slice_or_list(idx) for g, idx in signals.items()}
        self._real_out = _slice_or_list(self._real_outputs)
        return found

    def _freeze_config(self) -> None:
        """What is configuration (the same in every state of this instance); the rest is state."""
        self._config = frozenset(vars(self)) - set(self._STATE) | {"_config"}

    # -- FMU state (module docstring, docs/FMU_STATE.md) ---------------------------------------
    _STATE = ("_x", "_dirty", "_initializing", "_failed", "start_time", "time", "_now", "_next", "_h", "_k")
    #: the types the Block's own fields may hold in a state (``_x``: the types of the layout)
    _FIELD_TYPES = {
        "_dirty": (bool,),
        "_initializing": (bool,),
        "_failed": (str, type(None)),
        "start_time": (float,),
        "time": (float,),
        "_now": (float, type(None)),
        "_next": (float, type(None)),
        "_h": (float, type(None)),
        "_k": (int, type(None)),
    }
    _guid = ""  # the FMU's GUID, read per slave class from resources/ftq_interface.txt (``_layout``)

    def _get_fmu_state(self):
        """The whole state as plain data (later steps do not change it); an ``InvalidState`` after
        a logged error (an attribute of ``build``'s that cannot be saved).  Never raises."""
        try:
            return self._capture()
        except Exception as exc:  # noqa: BLE001 - never into the exporter's C layer
            msg = f"{self.instance_name}: getting the FMU state at t = {self.time!r} s failed: {exc}"
            self.log(msg, self._ERROR)
            return InvalidState(msg)

    def _capture(self) -> dict:
        block = {k: getattr(self, k) for k in self._STATE}
        block["_x"] = list(self._x)
        attributes, cores, rebuilt = {}, {}, []
        for name, value in sorted(vars(self).items()):
            if name in self._config or name in block:
                continue
            if is_plain(value):
                attributes[name] = plain(value, name)
            elif _is_core(value):
                cores[name] = plain(value.state(), name)
                if type(cores[name]) is not dict:
                    raise StateError(f"the state() of {name!r} ({type(value).__name__}) is not a dict")
            elif callable(value):
                rebuilt.append(name)  # rebuilt from the parameters (the reference's trajectory)
            else:
                raise StateError(
                    f"the attribute {name!r} ({type(value).__name__}, made by build) is not plain data, has no "
                    "state() and is not callable: it cannot be saved"
                )
        return {"block": block, "attributes": attributes, "cores": cores, "rebuilt": rebuilt}

    def _set_fmu_state(self, state) -> None:
        """Become ``state`` (``_get_fmu_state``'s, or ``_fmu_state_from_bytes``'s); the state stays
        reusable.  A refused state (``InvalidState``), or one a field of which does not fit this
        FMU, is logged with status error and the instance left as it was.  Never raises."""
        try:
            if isinstance(state, InvalidState):
                raise StateError(state.reason)
            new = self._restored(state)
        except Exception as exc:  # noqa: BLE001 - never into the exporter's C layer
            self.log(f"{self.instance_name}: setting the FMU state failed, nothing changed: {exc}", self._ERROR)
            return
        for k in [k for k in vars(self) if k not in self._config and k not in new]:
            delattr(self, k)  # made after the state was taken (e.g. by a later build)
        for k, v in new.items():
            setattr(self, k, v)

    def _restored(self, state) -> dict:
        """{attribute: value} of the instance in ``state``, made afresh and checked; raises if it does not fit.

        Core objects come from ``build`` with the state's parameters, run on a scratch twin of the
        instance (its configuration, the state's values), and then ``restore`` their data: the
        instance itself is not touched."""
        problem = _payload_problem(state)
        if problem:
            raise StateError(f"FMU state: not a state of an ftq-fmu FMU: {problem}")
        new = self._checked_block(state["block"])
        attributes, cores, rebuilt = state["attributes"], state["cores"], state["rebuilt"]
        names = {*attributes, *cores, *rebuilt}
        if len(names) != len(attributes) + len(cores) + len(rebuilt):
            raise StateError("FMU state: an attribute is named twice")
        if not names:
            return new  # taken before build
        twin = object.__new__(type(self))
        twin.__dict__.update({k: v for k, v in vars(self).items() if k in self._config})
        twin.__dict__.update(new)
        twin.build(twin.parameters())
        made = {k: v for k, v in vars(twin).items() if k not in self._config and k not in self._STATE}
        if set(made) != names:
            raise StateError(f"FMU state: it holds the attributes {sorted(names)}; build makes {sorted(made)}")
        for name, value in made.items():
            if name in cores:
                if not _is_core(value):
                    raise StateError(f"FMU state: {name!r} is a {type(value).__name__}, which has no state")
                try:
                    value.restore(cores[name])
                except ValueError as exc:
                    raise StateError(f"FMU state of {name!r}: {exc}") from None
            elif name in attributes:
                if not is_plain(value):
                    raise StateError(f"FMU state: {name!r} is a {type(value).__name__}, not a plain value")
                value = conform(attributes[name], value, name)
            elif not callable(value) or is_plain(value) or _is_core(value):
                raise StateError(f"FMU state: {name!r} ({type(value).__name__}) is not rebuilt from the parameters")
            new[name] = value
        return new

    def _checked_block(self, block: dict) -> dict:
        """The Block's own fields of a state, checked against this instance's layout, as copies."""
        x = block["_x"]
        if len(x) != len(self._x):
            raise StateError(f"FMU state: '_x' holds {len(x)} values; this FMU has {len(self._x)}")
        for i, (v, t) in enumerate(zip(x, self._types)):
            if type(v) is not t or (t is int and not _INT32[0] <= v <= _INT32[1]):
                name = next((n for n, j in self._index.items() if j == i), f"_x[{i}]")
                what = f"{type(v).__name__}" if type(v) is not t else f"{v}, outside a 32-bit integer"
                raise StateError(f"FMU state: the value of {name!r} is {what}; it must be {t.__name__}")
        out = {"_x": list(x)}
        for k, types in self._FIELD_TYPES.items():
            if type(block[k]) not in types:
                allowed = " or ".join("None" if t is type(None) else t.__name__ for t in types)
                raise StateError(f"FMU state: the field {k!r} is {type(block[k]).__name__}; it must be {allowed}")
            out[k] = block[k]
        return out

    @classmethod
    def _fmu_state_to_bytes(cls, state) -> bytes:
        """The frame of docs/FMU_STATE.md with this FMU's GUID; ``b""`` for an ``InvalidState`` (or
        anything else that is not a state).  Called on the class; never raises."""
        try:
            if isinstance(state, InvalidState) or _payload_problem(state):
                return b""
            return encode_state(state, cls._guid)
        except Exception:  # noqa: BLE001 - never into the exporter's C layer
            return b""

    @classmethod
    def _fmu_state_from_bytes(cls, data):
        """The state in the frame ``data``, or an ``InvalidState`` saying why not (``decode_state``).
        Called on the class; never raises."""
        return decode_state(data, cls._guid)

    # -- value access for subclasses -----------------------------------------------------------
    def parameters(self) -> dict:
        """{parameter name: current value} (a vector as one tuple): what ``build`` gets."""
        x = self._x
        return {n: tuple(x[i]) if i.__class__ is slice else x[i] for n, i in self._parameters.items()}

    def _gather(self, where) -> list:
        x = self._x
        return x[where] if where.__class__ is slice else [x[i] for i in where]

    def read(self, signal: str) -> list:
        """The current values of a named signal (an input group of the table)."""
        where, x = self._where[signal], self._x
        return x[where] if where.__class__ is slice else [x[i] for i in where]

    def write(self, signal: str, values) -> None:
        """Set a named signal (an output group of the table)."""
        where = self._where[signal]
        x = self._x
        if where.__class__ is slice:
            if len(values) != where.stop - where.start:
                raise ValueError(f"{len(values)} values for the {where.stop - where.start} variables of {signal!r}")
            x[where] = values
            return
        for i, v in zip(where, values, strict=True):
            x[i] = v

    def on_grid(self, t: float, h: float) -> float:
        """The host's time ``t`` as t0 + k h exactly, when that is what a fixed-step host means.

        The one place host time is snapped: a host that adds up its steps passes 2.6499999999998
        for t0 + 2650 h; the core always sees the grid instant (``do_step``'s time, and the end of
        the step through ``communication_point``)."""
        k = self._grid_index(t, h)
        return t if k is None else self.start_time + k * h

    def _grid_index(self, t: float, h: float) -> int | None:
        """k where ``t`` is t0 + k h to within 1e-6 of a step, else None.

        A host that adds up N steps of h drifts by about N^2 x 1e-16 steps (N t ulp): 1e-6 of a step
        keeps such a host on the grid for 334 586 steps of 1 ms (measured); 1e-9 lost it after 3 000."""
        n = (t - self.start_time) / h
        k = round(n)
        return k if abs(n - k) < 1e-6 else None

    def communication_point(self, t: float, h: float) -> float:
        """The end of the step from ``t``: t0 + (k + 1) h on a fixed-step grid (``on_grid``)."""
        if t == self._now and h == self._h and self._next is not None:
            return self._next  # the step being made: its end is known
        return self.on_grid(t + h, h)

    # -- hooks ---------------------------------------------------------------------------------
    def build(self, p: dict) -> None:
        """Create the core objects from the parameter values ``p``."""

    def publish(self) -> None:
        """Write the outputs from the core objects."""

    def publish_initial(self) -> None:
        """Write the outputs at the start time (may use the current inputs)."""
        self.publish()

    def step(self, t: float, h: float) -> None:
        """Advance the core objects from t to t + h and write the outputs."""
        raise NotImplementedError

    # -- the lifecycle, in both FMI versions -----------------------------------------------------
    def _fail(self, call: str, exc: BaseException) -> None:
        msg = f"{self.instance_name}: {call} at t = {self.time:.9g} s failed: {type(exc).__name__}: {exc}"
        if self._failed is None:
            self._failed = msg
        self.log(msg, self._ERROR)
        self.log("".join(traceback.format_exception(exc)), self._OK, "logAll")

    def _refresh(self) -> None:
        self._dirty = False
        try:
            self.build(self.parameters())
            self.publish_initial()
        except Exception as exc:  # noqa: BLE001 - reported through the FMI logger
            self._fail("initialisation", exc)

    def enter_initialization_mode(self):
        self._initializing = True
        self._dirty = True

    def exit_initialization_mode(self):
        self._initializing = False
        self._refresh()

    def _step(self, current_time, step_size) -> bool:
        """One communication step; False (the step is discarded) after any error, logged.

        A fixed-step host passes t0 + k h (our master), or close to it (a host that adds up its
        steps): the core sees the grid instant (``on_grid``).  The grid instant the next step
        starts at is known at the end of this one, so a host passing exactly it skips the snap."""
        if self._failed is not None:
            self.log(f"{self.instance_name}: refusing doStep after an earlier error: {self._failed}", self._ERROR)
            return False
        if current_time == self._next and step_size == self._h:
            t = t_grid = current_time  # exactly t0 + k h, what on_grid gives
            k = self._k + 1
        else:
            t, h = float(current_time), float(step_size)
            k = self._grid_index(t, h)
            t_grid = t if k is None else self.start_time + k * h
            self._h = h
        h = self._h
        self._now, self._k = t_grid, k
        self._next = None if k is None else self.start_time + (k + 1) * h
        try:
            self.step(t_grid, h)
            # one check in the common case: a NaN or an infinity makes the sum non-finite
            out = self._real_out
            if not math.isfinite(sum(self._x[out] if out.__class__ is slice else self._gather(out))):
                x = self._x
                bad = [n for n, i in self._index.items() if i in self._real_outputs and not math.isfinite(x[i])]
                if bad:
                    raise FloatingPointError(f"non-finite outputs {bad}")
        except Exception as exc:  # noqa: BLE001
            self.time = t
            self._fail(f"doStep({current_time:.9g}, {step_size:.9g})", exc)
            return False
        self.time = t + h
        return True


class SampledController:
    """A sampled-data controller core (``compute(t, measured, ref)``, then ``advance(h)``), as the FL
    controller and the PID are: ``build`` sets ``self.ctrl``; ``measured`` names the input signal
    it reads (a class attribute, or set in ``build``)."""

    measured = "x"

    def _compute(self, t: float) -> None:
        self.ctrl.compute(t, self.read(self.measured), self.read("ref"))

    def publish_initial(self):
        self._compute(self.start_time)
        self.publish()

    def step(self, t, h):
        self._compute(t)
        self.ctrl.advance(h)
        self.publish()
