"""Adapter layer shared by the ftq-fmu pythonfmu slaves.

Slaves import it, and the core, by their real names (``ftq_fmu.fmu.slave_base``,
``ftq_fmu.core.plant``); the build vendors both into the FMU under that FMU's own import root
(``ftqcore_<fmu>``), so two FMUs never share a module name.  It holds no model equations: a slave
names its block's variable table (``variables``, from ``ftq_fmu.core``), which this class turns into
FMI variables by the rules of ``declaration.py`` (types, vector entries, Real inputs), and
implements ``build(p)`` (create the core object from the parameter values), ``publish`` (write the
outputs) and ``step``, reading and writing the table's named signals.

Behaviour every slave inherits:
- values live in one list indexed by value reference; ``get_real``/``set_real`` are overridden to
  index it directly (one Python call per batch);
- in initialization mode, reading an output recomputes it from the current parameters and inputs,
  so a master can exchange initial values until they are consistent;
- every exception from the core is caught, logged with status error (naming the slave, the call
  and the time) and turned into a discard of the step; the slave never raises into pythonfmu,
  whose C layer would report fmi2Fatal.
- ``modelDescription.xml`` carries units, ``<UnitDefinitions>``, and ``<InitialUnknowns>``
  (pythonfmu writes neither);
- start values: the build (and ``ftq-tune --fmu``) writes the FMU's start values into its
  ``modelDescription.xml`` and into ``resources/ftq_start_values.json``; a declared variable takes
  its start from that file where it has one, so the FMU runs with the start values it declares;
- ``_runtime`` (imported first) checks the Python running it (3.10 or newer); the slave logs which one;
- **FMU state** (``canGetAndSetFMUstate``, ``canSerializeFMUstate``): ``fmi2GetFMUstate`` captures the
  whole slave, not only its registered variables (pythonfmu's default): every value, the time and
  flags, and the core objects ``build`` made (the plant's state and noise generator, the
  differentiator's chains and previous samples, the controller's dynamic extension), as deep
  copies; serialized with pickle.  Stepping on from a restored state, in the same process or in a
  new one from the serialized bytes, gives the outputs of the run that never stopped, bit for bit.
  (Deserialize only states you serialized yourself: pickle runs what the bytes say.)
"""

from __future__ import annotations

import copy
import json
import math
import os
import pickle
import traceback
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from . import _runtime  # refuses a Python too old for this code, with a clear message
from .declaration import scalars

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_CASTS = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
START_VALUES_FILE = _runtime.START_VALUES_FILE


def _start_values(resources) -> dict:
    """The start values recorded in ``resources/ftq_start_values.json`` (empty outside a built FMU)."""
    if not resources:
        return {}
    try:
        with open(os.path.join(resources, START_VALUES_FILE)) as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}


def _slice_or_list(vrs: list[int]):
    """``vrs`` as a slice when they are consecutive, else the list itself."""
    if vrs and vrs == list(range(vrs[0], vrs[0] + len(vrs))):
        return slice(vrs[0], vrs[0] + len(vrs))
    return vrs


class BlockSlave(Fmi2Slave):
    """Base class: ``variables`` is the core block's table (``ftq_fmu.core.variables.Table``); a slave
    implements ``build(p)`` (create the core object from the parameter values ``p``), ``publish()``
    (write the outputs) and ``step(t, h)``, reading and writing named signals."""

    author = "ftq-fmu"
    license = "MIT"
    variables = None  # the block's Table
    role: str | None = None  # how the project layer finds the component (``fmu.catalog``, ``api.ROLES``)

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if cls.variables is not None:
            cls.description = cls.variables.description

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._x: list = []
        self._vr: dict[str, int] = {}
        self._units: dict[str, str] = {}
        self._real_outputs: list[int] = []
        self._real_vrs: set[int] = set()
        self._parameters: dict[str, int | slice] = {}  # core name -> where it sits in _x
        self._dirty = True
        self._initializing = False
        self._failed: str | None = None
        self.start_time = 0.0
        self.time = 0.0
        self._starts = _start_values(self.resources)
        signals: dict[str, list[int]] = {}
        for s in scalars(self.variables):
            vr = self._declare(s)
            v = s.variable
            if v.group:
                signals.setdefault(v.group, []).append(vr)
            if v.kind == "parameter":
                self._parameters[v.name] = vr if s.index is None else slice(vr - s.index + 1, vr + 1)
        # where each signal (and the set of Real outputs) sits in _x: a slice, as in our tables, or a list
        self._where = {g: _slice_or_list(vrs) for g, vrs in signals.items()}
        self._real_out = _slice_or_list(self._real_outputs)
        self.log(f"{self.instance_name}: {_runtime.describe()}", category="logAll")
        # what is configuration (the same in every state of this instance); the rest is state
        self._config = frozenset(vars(self)) - set(self._STATE) | {"_config"}

    # -- FMU state -----------------------------------------------------------------------------
    _STATE = ("_x", "_dirty", "_initializing", "_failed", "start_time", "time")

    def _get_fmu_state(self) -> dict:
        """The whole state (see the module docstring), as deep copies: later steps do not change it."""
        return {k: copy.deepcopy(v) for k, v in vars(self).items() if k not in self._config}

    def _set_fmu_state(self, state: dict) -> None:
        for k in [k for k in vars(self) if k not in self._config and k not in state]:
            delattr(self, k)  # made after the state was taken (e.g. by a later build)
        for k, v in state.items():
            setattr(self, k, copy.deepcopy(v))  # the state stays reusable

    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        return pickle.dumps(state, protocol=4)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict:
        return pickle.loads(data)  # noqa: S301 - the host's own serialized state

    # -- declaration -------------------------------------------------------------------------
    _KINDS = {
        "parameter": {"causality": Fmi2Causality.parameter, "variability": Fmi2Variability.fixed},
        "input": {"causality": Fmi2Causality.input, "variability": Fmi2Variability.continuous},
    }

    def _declare(self, s) -> int:
        """Register the FMI scalar ``s`` (``declaration.Scalar``); its start is the built FMU's start
        value, else the table's default."""
        vr = len(self._x)
        type_ = s.type
        self._x.append(_CASTS[type_](self._starts.get(s.name, s.default)))
        if type_ == "Real":
            self._real_vrs.add(vr)
        self._vr[s.name] = vr
        if s.variable.unit:
            self._units[s.name] = s.variable.unit

        def getter(vr=vr):  # used by pythonfmu for start values; getReal goes through get_real
            return self._x[vr]

        def setter(value, vr=vr):
            self._x[vr] = value
            self._dirty = True

        kind_ = s.variable.kind
        if kind_ == "output":
            discrete = type_ != "Real"
            kind = {
                "causality": Fmi2Causality.output,
                "variability": Fmi2Variability.discrete if discrete else Fmi2Variability.continuous,
                "initial": Fmi2Initial.calculated,
            }
            if not discrete:
                self._real_outputs.append(vr)
        else:
            kind = self._KINDS[kind_]
        var = _TYPES[type_](s.name, description=s.description, getter=getter, setter=setter, **kind)
        self.register_variable(var)
        assert var.value_reference == vr
        return vr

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
        return self._gather(self._where[signal])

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
        n = (t - self.start_time) / h
        k = round(n)
        return self.start_time + k * h if abs(n - k) < 1e-9 else t

    def communication_point(self, t: float, h: float) -> float:
        """The end of the step from ``t``: t0 + (k + 1) h on a fixed-step grid (``on_grid``)."""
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

    # -- FMI callbacks -------------------------------------------------------------------------
    def _fail(self, call: str, exc: BaseException) -> None:
        msg = f"{self.instance_name}: {call} at t = {self.time:.9g} s failed: {type(exc).__name__}: {exc}"
        if self._failed is None:
            self._failed = msg
        self.log(msg, Fmi2Status.error)
        self.log("".join(traceback.format_exception(exc)), Fmi2Status.error, "logAll")

    def _refresh(self) -> None:
        self._dirty = False
        try:
            self.build(self.parameters())
            self.publish_initial()
        except Exception as exc:  # noqa: BLE001 - reported through the FMI logger
            self._fail("initialisation", exc)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.start_time = self.time = float(start_time)

    def enter_initialization_mode(self):
        self._initializing = True
        self._dirty = True

    def exit_initialization_mode(self):
        self._initializing = False
        self._refresh()

    def do_step(self, current_time, step_size):
        if self._failed is not None:
            self.log(f"{self.instance_name}: refusing doStep after an earlier error: {self._failed}", Fmi2Status.error)
            return False
        self.time = float(current_time)
        try:
            self.step(self.on_grid(self.time, float(step_size)), float(step_size))
            # one check in the common case: a NaN or an infinity makes the sum non-finite
            total = sum(self._gather(self._real_out))
            if not math.isfinite(total):
                x = self._x
                bad = [n for n, i in self._vr.items() if i in self._real_outputs and not math.isfinite(x[i])]
                if bad:
                    raise FloatingPointError(f"non-finite outputs {bad}")
        except Exception as exc:  # noqa: BLE001
            self._fail(f"doStep({current_time:.9g}, {step_size:.9g})", exc)
            return False
        self.time = float(current_time) + float(step_size)
        return True

    def get_real(self, vrs):
        if self._initializing and self._dirty:
            self._refresh()
        if not self._real_vrs.issuperset(vrs):
            raise TypeError(f"valueReferences {sorted(set(vrs) - self._real_vrs)} are not of type Real")
        x = self._x
        return [x[vr] for vr in vrs]

    def set_real(self, vrs, values):
        if not self._real_vrs.issuperset(vrs):
            raise TypeError(f"valueReferences {sorted(set(vrs) - self._real_vrs)} are not of type Real")
        x = self._x
        for vr, v in zip(vrs, values):
            x[vr] = v
        self._dirty = True

    # -- model description ------------------------------------------------------------------------
    def to_xml(self, model_options=None) -> Element:
        root = super().to_xml(model_options or {})
        if self._units:
            units = Element("UnitDefinitions")
            for u in sorted(set(self._units.values())):
                SubElement(units, "Unit", name=u)
            root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
        for sv in root.find("ModelVariables"):
            name = sv.get("name")
            real = sv.find("Real")
            if real is not None and name in self._units:
                real.set("unit", self._units[name])
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        if outputs is not None:
            # outputs are computed in doStep from the state: no direct feedthrough from inputs
            for unknown in outputs:
                unknown.set("dependencies", "")
            initial = SubElement(structure, "InitialUnknowns")
            for unknown in outputs:
                SubElement(initial, "Unknown", index=unknown.get("index"))
        return root


class SampledControllerSlave(BlockSlave):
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
