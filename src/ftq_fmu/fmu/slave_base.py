"""Adapter layer shared by the ftq-fmu pythonfmu slaves.

Bundled into every FMU inside that FMU's own core package (``ftqcore_<fmu>._slave_base``), so two
FMUs never share a module name.  It holds no model equations: a slave declares its variables and
implements ``build`` (create the core objects from the parameters), ``publish_initial`` (the
outputs at the start time) and ``step``.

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
- ``_runtime`` (imported first) makes the interpreter find numpy; the slave logs which Python runs it.
"""

from __future__ import annotations

import json
import math
import os
import traceback
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from . import _runtime  # makes numpy importable, or fails with a clear message

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_CASTS = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
START_VALUES_FILE = "ftq_start_values.json"


def _start_values(resources) -> dict:
    """The start values recorded in ``resources/ftq_start_values.json`` (empty outside a built FMU)."""
    if not resources:
        return {}
    try:
        with open(os.path.join(resources, START_VALUES_FILE)) as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}


class AdapterSlave(Fmi2Slave):
    """Base class: declare variables with ``parameter``/``input``/``output``; override the hooks."""

    author = "ftq-fmu"
    license = "MIT"

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._x: list = []
        self._type: list[str] = []
        self._vr: dict[str, int] = {}
        self._units: dict[str, str] = {}
        self._outputs: list[int] = []
        self._real_outputs: list[int] = []
        self._real_vrs: set[int] = set()
        self._dirty = True
        self._initializing = False
        self._failed: str | None = None
        self.start_time = 0.0
        self.time = 0.0
        self._starts = _start_values(self.resources)
        self._spans: dict[int, tuple] = {}
        self.log(f"{self.instance_name}: {_runtime.describe()}", category="logAll")

    # -- declaration -------------------------------------------------------------------------
    def _declare(self, name, start, type_, unit, description, **kw) -> int:
        vr = len(self._x)
        self._x.append(_CASTS[type_](self._starts.get(name, start)))
        self._type.append(type_)
        if type_ == "Real":
            self._real_vrs.add(vr)
        self._vr[name] = vr
        if unit:
            self._units[name] = unit

        def getter(vr=vr):  # used by pythonfmu for start values; getReal goes through get_real
            return self._x[vr]

        def setter(value, vr=vr):
            self._x[vr] = value
            self._dirty = True

        var = _TYPES[type_](name, description=description, getter=getter, setter=setter, **kw)
        self.register_variable(var)
        assert var.value_reference == vr
        return vr

    def parameter(self, name, start, unit="", description="", type_="Real") -> int:
        return self._declare(
            name,
            start,
            type_,
            unit,
            description,
            causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.fixed,
        )

    def input(self, name, start=0.0, unit="", description="") -> int:
        return self._declare(
            name,
            start,
            "Real",
            unit,
            description,
            causality=Fmi2Causality.input,
            variability=Fmi2Variability.continuous,
        )

    def output(self, name, unit="", description="", type_="Real") -> int:
        vr = self._declare(
            name,
            0.0 if type_ == "Real" else 0,
            type_,
            unit,
            description,
            causality=Fmi2Causality.output,
            variability=Fmi2Variability.continuous if type_ == "Real" else Fmi2Variability.discrete,
            initial=Fmi2Initial.calculated,
        )
        self._outputs.append(vr)
        self._real_outputs = [i for i in self._outputs if self._type[i] == "Real"]
        return vr

    def model_parameters(self, info, defaults) -> None:
        """Declare the rigid-body parameters: ``info`` = (name, unit, description), ``defaults`` values."""
        self._model_names = [name for name, _, _ in info]
        for (name, unit, desc), start in zip(info, defaults):
            self.parameter(name, start, unit, desc)

    def model_values(self) -> list[float]:
        """The current values of the parameters declared by ``model_parameters``, in order."""
        return [self._x[self._vr[n]] for n in self._model_names]

    # -- value access for subclasses -----------------------------------------------------------
    def _span(self, vrs):
        """A slice for a group of consecutive value references (a group declared in one go), else
        None; computed once per group (the cache holds the list, so its id cannot be reused)."""
        entry = self._spans.get(id(vrs))
        if entry is None or entry[0] is not vrs:
            first = vrs[0] if len(vrs) else 0
            contiguous = list(vrs) == list(range(first, first + len(vrs)))
            entry = self._spans[id(vrs)] = (vrs, slice(first, first + len(vrs)) if contiguous else None)
        return entry[1]

    def values(self, vrs) -> list:
        span = self._span(vrs)
        x = self._x
        return x[span] if span is not None else [x[i] for i in vrs]

    def value(self, name: str):
        return self._x[self._vr[name]]

    def write(self, vrs, values) -> None:
        span = self._span(vrs)
        x = self._x
        if span is not None:
            if len(values) != span.stop - span.start:
                raise ValueError(f"{len(values)} values for {span.stop - span.start} variables")
            x[span] = values
            return
        for i, v in zip(vrs, values):
            x[i] = v

    def vrs(self, names) -> list[int]:
        return [self._vr[n] for n in names]

    # -- hooks ---------------------------------------------------------------------------------
    def build(self) -> None:
        """Create the core objects from the current parameter values."""

    def publish_initial(self) -> None:
        """Write the outputs at the start time (may use the current inputs)."""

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
            self.build()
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
            self.step(self.time, float(step_size))
            # one check in the common case: a NaN or an infinity makes the sum non-finite
            total = sum(self.values(self._real_outputs))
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
