"""The FMI 3.0 adapter (pythonfmu3) over a core block: ``BlockSlave``, as ``slave_base.py`` is for 2.0.

The same slave scripts, the same tables and cores: the FMI 3.0 build carries this module under
the name ``fmu/slave_base.py`` of the FMU's private package, so a script's
``from ftq_fmu.fmu.slave_base import BlockSlave`` gets this class.  ``block.Block`` holds the
values, signals, time, error discipline and FMU state; this class declares them in FMI 3.0's own
terms:

- a **vector parameter** (the differentiator's gains ``L`` and ``L_psi``, the controller's ``K``)
  is one array variable with a ``<Dimension>``, its entries in one value reference (a master
  reaches ``L[2]`` as the second value of ``L``); every other variable is a scalar with the name
  its FMI 2.0 twin has, so the SSDs connect either build;
- Real -> ``Float64`` (with its unit), Integer -> ``Int32``, Boolean and String as themselves;
  inputs are continuous Float64 (``declaration.py``), outputs ``initial="calculated"``;
- in initialization mode a read recomputes the outputs (``get_float64``), as in FMI 2.0;
- **FMU state**: ``canGetAndSetFMUState`` / ``canSerializeFMUState``, the whole slave (pythonfmu3's
  default saves the registered variables only).

Arrays are declared without numpy (pythonfmu3 asks for numpy only when a variable is made with
dimensions; the dimension is added after), so the FMU needs the standard library only.
"""

from __future__ import annotations

import weakref
from xml.etree.ElementTree import Element, SubElement

from pythonfmu3 import (
    Boolean,
    Dimension,
    Float64,
    Fmi3Causality,
    Fmi3Initial,
    Fmi3Slave,
    Fmi3Status,
    Fmi3Variability,
    Int32,
    String,
)
from pythonfmu3 import fmi3slave as _exporter_slave

from . import _runtime  # refuses a Python too old for this code, with a clear message
from .block import Block, SampledController

_runtime.without_programs(_exporter_slave)  # no `ip link` (_runtime.py)

_TYPES = {"Real": Float64, "Integer": Int32, "Boolean": Boolean, "String": String}
C, V = Fmi3Causality, Fmi3Variability


class BlockSlave(Block, Fmi3Slave):
    """Base class of the FMI 3.0 slaves (``block.Block``'s hooks: ``build``, ``publish``, ``step``)."""

    _ERROR = Fmi3Status.error
    _OK = Fmi3Status.ok

    def __init__(self, **kwargs) -> None:
        Fmi3Slave.__init__(self, **kwargs)
        self.author, self.license = "ftq-fmu", "MIT"
        self.description = self.variables.description
        self._units: set[str] = set()
        self._float64: dict[int, slice] = {}  # value reference -> its values in _x (Float64 variables)
        found = self._layout(self.resources)
        me = weakref.ref(self)  # pythonfmu3's own accessors would hold the instance in a cycle
        time = Float64(
            "time",
            causality=C.independent,
            variability=V.continuous,
            getter=lambda: me().time,
            setter=lambda value: setattr(me(), "time", value),
        )
        self.register_variable(time)
        for v in self.variables:
            entries = [s for s in found if s.variable is v]
            self._declare(v, self._index[entries[0].name], len(entries), entries[0].type)
        described = _runtime.describe_once()
        if described:
            self.log(f"{self.instance_name}: {described}", category="logAll")
        self._freeze_config()

    def _declare(self, v, first: int, n: int, type_: str) -> None:
        """Register the table's variable ``v``: its values are ``_x[first : first + n]``."""
        # _x looked up at each call: restoring an FMU state replaces the list; the instance through a
        # weak reference: no cycle through it, so it is freed when the host frees it
        me = weakref.ref(self)
        if v.size is None:

            def getter(i=first):
                return me()._x[i]

            def setter(value, i=first):
                slave = me()
                slave._x[i] = value
                slave._dirty = True
        else:

            def getter(a=first, b=first + n):
                return me()._x[a:b]

            def setter(values, a=first, b=first + n):
                slave = me()
                slave._x[a:b] = list(values)
                slave._dirty = True

        if v.kind == "output":
            kind = {
                "causality": C.output,
                "variability": V.continuous if type_ == "Real" else V.discrete,
                "initial": Fmi3Initial.calculated,
            }
        elif v.kind == "input":
            kind = {"causality": C.input, "variability": V.continuous}
        else:
            kind = {"causality": C.parameter, "variability": V.fixed}
        extra = {"unit": v.unit} if type_ == "Real" and v.unit else {}
        description = v.description.replace("{i}", "i")
        var = _TYPES[type_](v.name, description=description, getter=getter, setter=setter, **kind, **extra)
        if v.size is not None:
            var._dimensions = [Dimension(start=str(n))]  # after construction: no numpy needed
        if extra:
            self._units.add(v.unit)
        self.register_variable(var)
        if type_ == "Real":
            self._float64[var.value_reference] = slice(first, first + n)

    # -- FMI callbacks -------------------------------------------------------------------------
    def setup_experiment(self, start_time):
        self.start_time = self.time = float(start_time)
        self._next = None  # the grid moved: the next step is snapped afresh (``Block._step``)

    def do_step(self, current_time, step_size):
        return self._step(current_time, step_size)

    def get_float64(self, vrs):
        """Straight from the value list (one Python call per batch, as FMI 2.0's ``get_real``)."""
        if self._initializing and self._dirty:
            self._refresh()
        spans, x = self._float64, self._x
        if len(vrs) == 1 and vrs[0] in spans:
            return x[spans[vrs[0]]]
        out = []
        for vr in vrs:
            span = spans.get(vr)
            if span is None:
                return super().get_float64(vrs)  # the independent variable time, or a wrong type
            out += x[span]
        return out

    def set_float64(self, vrs, values):
        spans, x = self._float64, self._x
        if not all(vr in spans for vr in vrs):
            return super().set_float64(vrs, values)
        at = 0
        for vr in vrs:
            span = spans[vr]
            n = span.stop - span.start
            x[span] = values[at : at + n]
            at += n
        self._dirty = True

    # -- model description ------------------------------------------------------------------------
    def to_xml(self, model_options=None) -> Element:
        root = super().to_xml(model_options or {})
        if self._units:
            units = Element("UnitDefinitions")
            for u in sorted(self._units):
                SubElement(units, "Unit", name=u)
            root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
        return root


class SampledControllerSlave(SampledController, BlockSlave):
    """A sampled-data controller (``block.SampledController``) as an FMI 3.0 slave."""
