"""The FMI 2.0 adapter (pythonfmu) over a core block: ``BlockSlave``.

Slaves import it, and the core, by their real names (``ftq_fmu.fmu.slave_base``,
``ftq_fmu.core.plant``); the build vendors both into the FMU under that FMU's own import root
(``ftqcore_<fmu>_<build tag>``), so two FMUs, or two builds of one, never share a module name.
It holds no model equations: a slave names its block's variable table (``variables``, from
``ftq_fmu.core``), which this class declares as FMI 2.0 variables by the rules of
``declaration.py`` (types, vector entries ``L[1]``..., Real inputs), and implements the hooks of
``block.Block`` (what both FMI versions share: values, signals, time on the grid, the error
discipline, the FMU state).  The FMI 3.0 adapter is ``slave_base3.py``; pythonfmu's package goes
into the FMU under a name of the build's too (``vendoring.exporter_package``).

FMI 2.0 specifics here:
- values live in one list indexed by value reference (the element order of ``Block``);
  ``get_real``/``set_real`` are overridden to index it directly (one Python call per batch), a
  list of value references is checked once (a host asks for the same list every step) and a run of
  consecutive ones is one slice;
- ``modelDescription.xml`` carries units, ``<UnitDefinitions>``, and ``<InitialUnknowns>``
  (pythonfmu writes neither);
- ``_runtime`` (imported first) checks the Python running it (3.10 or newer); the slave logs which one;
- pythonfmu 0.6.6 (the portable build's, for its binary's low platform floor): its ``__init__`` hides the class's
  description, author, licence, version and copyright (``_DESCRIBED``), and its binary reads a ``debug`` field
  of every log message, which a host's newer pythonfmu does not make (``log``);
- **FMU state** (``canGetAndSetFMUstate``, ``canSerializeFMUstate``): ``fmi2GetFMUstate`` saves the
  whole slave (``Block._get_fmu_state``), not only its registered variables (pythonfmu's default).
"""

from __future__ import annotations

import weakref
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu import fmi2slave as _exporter_slave
from pythonfmu.enums import Fmi2Status

from . import _runtime  # refuses a Python too old for this code, with a clear message
from .block import START_VALUES_FILE, Block, SampledController, _slice_or_list  # noqa: F401 - START_VALUES_FILE: API

_runtime.without_programs(_exporter_slave)  # no `ip link` (_runtime.py)

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}


class BlockSlave(Block, Fmi2Slave):
    """Base class of the FMI 2.0 slaves: ``variables`` is the core block's table
    (``ftq_fmu.core.variables.Table``); a slave implements ``build(p)``, ``publish()`` and
    ``step(t, h)`` (``block.Block``)."""

    author = "ftq-fmu"
    license = "MIT"
    _ERROR = Fmi2Status.error
    _OK = Fmi2Status.ok

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if cls.variables is not None:
            cls.description = cls.variables.description

    #: what the model description takes from the class; pythonfmu up to 0.6.6 (the portable build's) sets each
    #: to None on the instance, which hides the class's value (0.6.7 and newer read the class's first)
    _DESCRIBED = ("description", "author", "license", "version", "copyright")

    def __init__(self, **kwargs) -> None:
        Fmi2Slave.__init__(self, **kwargs)
        for attr in self._DESCRIBED:
            if getattr(type(self), attr, None) is not None:
                vars(self).pop(attr, None)  # the class's value shows through again
        self._units: dict[str, str] = {}
        self._real_vrs: set[int] = set()
        self._get_plan = self._set_plan = (None, [])  # the last value references asked for (get_real)
        for s in self._layout(self.resources):
            self._declare(s)
        described = _runtime.describe_once()
        if described:
            self.log(f"{self.instance_name}: {described}", category="logAll")
        self._freeze_config()

    def log(self, msg: str, status: Fmi2Status = Fmi2Status.ok, category: str | None = None, debug: bool = False):
        """pythonfmu's ``log``, and every message has a ``debug`` field: the FMU's binary (pythonfmu 0.6.6)
        reads it, and a host that imported pythonfmu 0.6.7 or newer before the FMU gives the slave that
        package, whose messages have none (the binary would crash on the first message)."""
        Fmi2Slave.log(self, msg, status, category)
        self.log_queue[-1].debug = debug

    # -- declaration -------------------------------------------------------------------------
    _KINDS = {
        "parameter": {"causality": Fmi2Causality.parameter, "variability": Fmi2Variability.fixed},
        "input": {"causality": Fmi2Causality.input, "variability": Fmi2Variability.continuous},
    }

    def _declare(self, s) -> None:
        """Register the FMI scalar ``s`` (``declaration.Scalar``) with its element's place as value reference."""
        vr = self._index[s.name]
        type_ = s.type
        if type_ == "Real":
            self._real_vrs.add(vr)
        if s.variable.unit:
            self._units[s.name] = s.variable.unit

        me = weakref.ref(self)  # no cycle through the instance: freed when the host frees it

        def getter(vr=vr):  # used by pythonfmu for start values; getReal goes through get_real
            return me()._x[vr]

        def setter(value, vr=vr):
            slave = me()
            slave._x[vr] = value
            slave._dirty = True

        kind_ = s.variable.kind
        if kind_ == "output":
            discrete = type_ != "Real"
            kind = {
                "causality": Fmi2Causality.output,
                "variability": Fmi2Variability.discrete if discrete else Fmi2Variability.continuous,
                "initial": Fmi2Initial.calculated,
            }
        else:
            kind = self._KINDS[kind_]
        var = _TYPES[type_](s.name, description=s.description, getter=getter, setter=setter, **kind)
        self.register_variable(var)
        assert var.value_reference == vr

    # -- FMI callbacks -------------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.start_time = self.time = float(start_time)
        self._next = None  # the grid moved: the next step is snapped afresh (``Block._step``)

    #: pythonfmu's fmi2DoStep calls do_step(current_time, step_size): the step itself, no wrapper
    do_step = Block._step

    def _real_plan(self, vrs) -> tuple[list, slice | list]:
        """(the value references, where they are in _x): checked once for each new list a host asks for."""
        if not self._real_vrs.issuperset(vrs):
            raise TypeError(f"valueReferences {sorted(set(vrs) - self._real_vrs)} are not of type Real")
        vrs = list(vrs)
        return vrs, _slice_or_list(vrs)

    def get_real(self, vrs):
        if self._initializing and self._dirty:
            self._refresh()
        plan = self._get_plan
        if vrs != plan[0]:  # a host asks for the same list every step: checked once
            plan = self._get_plan = self._real_plan(vrs)
        where, x = plan[1], self._x
        return x[where] if where.__class__ is slice else [x[vr] for vr in where]

    def set_real(self, vrs, values):
        plan = self._set_plan
        if vrs != plan[0]:
            plan = self._set_plan = self._real_plan(vrs)
        where, x = plan[1], self._x
        if where.__class__ is slice and len(values) == where.stop - where.start:
            x[where] = values
        else:
            for vr, v in zip(where, values):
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


class SampledControllerSlave(SampledController, BlockSlave):
    """A sampled-data controller (``block.SampledController``) as an FMI 2.0 slave."""
