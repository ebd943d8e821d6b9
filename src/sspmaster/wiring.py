"""The system's wiring: checked and laid out from the FMUs' model descriptions, nothing instantiated.

``Wiring(system, descriptions, ...)`` is what a run knows before any FMU is loaded:

- every component's connectors against its FMU's variables (name, causality, type; a connector the
  SSD leaves untyped takes the FMU variable's type), every bound parameter (settable, type, finite,
  within its declared range), every manipulator target (an input), every step size (multi-rate);
- a slot in a typed store (``connections``) for every exchanged value: all outputs of all
  components, the inputs that connections or manipulators feed, the system's own input connectors;
- the links compiled from the connections (Integer -> Real converts, SSP transformations apply, any
  other type mismatch is an ``SspError``), each with the period at which it carries a value;
- the run's own parameter values (``parameters``: ``--set``), sorted into component values and
  system inputs.

It is also "check this system": ``cosim.run.check_system`` and the sweep engine build a ``Wiring``
per parameter set or case and never instantiate an FMU.  ``new_stores()`` gives a run its stores.

Names: a component's variable is ``component.variable``; a connector of the system itself is its
bare name (system outputs are recorded under it, system inputs are set like component inputs).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .connections import DTYPES, Link, Slot
from .errors import SspError, did_you_mean
from .simulator import STORE_TYPE
from .ssp.model import System
from .ssp.reader import INT_MAX, INT_MIN, check_connection_types

# FMI 2.0 has no inout causality: an inout connector on an FMU component is always a mismatch
_KIND_TO_CAUSALITY = {
    "input": "input",
    "output": "output",
    "parameter": "parameter",
    "calculatedParameter": "calculatedParameter",
    "inout": "inout",
}
_DEFAULT = {"Real": 0.0, "Integer": 0, "Boolean": False, "String": "", "Int64": 0, "Binary": b""}
#: Int64: FMI 3.0's 64-bit integers, Binary: its byte strings (fmi3.py)
STORES = ("Real", "Integer", "Boolean", "String", "Int64", "Binary")
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


class Wiring:
    def __init__(
        self,
        system: System,
        descriptions: dict,
        base_step: float,
        parameters: dict | None = None,
        manipulator_targets=(),
        step_sizes: dict[str, float] | None = None,
        strict_inputs: bool = False,
        override_connections: bool = False,
    ) -> None:
        self.system = system
        self.label = system.ssd_path.name
        self.descriptions = dict(descriptions)
        self.variables = {name: {v.name: v for v in md.modelVariables} for name, md in self.descriptions.items()}
        self.h = base_step
        self.override_connections = override_connections
        self.step_factors = self._step_factors(dict(step_sizes or {}))
        self._check_components()
        self._layout(list(manipulator_targets))
        self._apply_parameters(dict(parameters or {}))
        if strict_inputs and self.unconnected_inputs:
            raise SspError(f"unconnected inputs (strict): {self.unconnected_inputs}", self.label)

    # -- checks ----------------------------------------------------------------------------------
    def _step_factors(self, step_sizes: dict[str, float]) -> dict[str, int]:
        """Each component's step as a multiple of the base step (multi-rate, ``algorithm``): its SSD
        ``osp:StepSizeHint``, or ``step_sizes[name]`` for this run.  As libcosim, a step that is not
        a whole multiple is rounded down to one (at least the base step), with a warning."""
        unknown = [n for n in step_sizes if n not in self.system.components]
        if unknown:
            raise SspError(
                f"step size for {unknown[0]!r}: no such component (components: {sorted(self.system.components)})"
                f"{did_you_mean(unknown[0], self.system.components)}",
                self.label,
            )
        factors = {}
        for name, comp in self.system.components.items():
            size = step_sizes.get(name, comp.step_size_hint)
            if size is None:
                continue
            size = float(size)
            if not (math.isfinite(size) and size > 0):
                raise SspError(f"step size of {name!r}: {size!r} is not a positive number", self.label)
            n = max(1, math.floor(size / self.h + 1e-9))
            if abs(n * self.h - size) > 1e-9 * size:
                warnings.warn(
                    f"{self.label}: component {name!r} steps at {n * self.h!r} s, the multiple of the base step "
                    f"{self.h!r} s below its step size {size!r} s",
                    stacklevel=4,
                )
            if n > 1:
                factors[name] = n
        return factors

    def _check_components(self) -> None:
        self.connector_types: dict[str, str] = {}  # "comp.conn" or system connector -> store type
        for comp in self.system.components.values():
            variables = self.variables[comp.name]
            prefix = f"{comp.name}."
            for conn in comp.connectors.values():
                var = variables.get(conn.name)
                if var is None:
                    raise SspError(
                        f"component {comp.name!r}: connector {conn.name!r} is not a variable of {comp.source}"
                        f"{did_you_mean(conn.name, variables)}",
                        f"{self.label}:{conn.line}",
                    )
                want = _KIND_TO_CAUSALITY.get(conn.kind)
                if want and var.causality != want:
                    raise SspError(
                        f"connector {comp.name}.{conn.name} is declared {conn.kind} but the FMU "
                        f"variable has causality {var.causality}",
                        f"{self.label}:{conn.line}",
                    )
                if conn.type and STORE_TYPE[conn.type] != STORE_TYPE[var.type]:
                    raise SspError(
                        f"connector {comp.name}.{conn.name} is declared {conn.type} but the FMU variable is {var.type}",
                        f"{self.label}:{conn.line}",
                    )
                self.connector_types[prefix + conn.name] = STORE_TYPE[var.type]
            for pname, p in comp.parameters.items():
                self.check_parameter(comp.name, pname, p.type, p.value, p.source)

    def check_parameter(self, component: str, name: str, type_: str, value, where: str) -> None:
        var = self.variables[component].get(name)
        if var is None:
            raise SspError(
                f"component {component!r} has no variable {name!r} to bind"
                f"{did_you_mean(name, self.variables[component])}",
                where,
            )
        if var.causality not in ("parameter", "input") or var.variability == "constant":
            raise SspError(
                f"{component}.{name} has causality {var.causality} / variability "
                f"{var.variability}; only parameters and inputs can be set",
                where,
            )
        if STORE_TYPE[type_] != STORE_TYPE[var.type]:  # a binding's type is the variable's (Enumeration: Integer)
            raise SspError(f"{component}.{name} is {var.type} but the binding gives {type_}", where)
        if type_ == "Real" and not math.isfinite(value):
            raise SspError(f"{component}.{name} = {value!r} is not finite", where)
        if type_ in ("Real", "Integer", "Int64"):  # the model description's declared range
            low, high = _bound(var.min), _bound(var.max)
            if (low is not None and value < low) or (high is not None and value > high):
                raise SspError(
                    f"{component}.{name} = {value!r} is outside its declared range [{var.min}, {var.max}]", where
                )

    # -- layout ----------------------------------------------------------------------------------
    def _layout(self, manipulator_targets: list[str]) -> None:
        """Slots for every output, system connector and fed input, then the links between them."""
        self.initial_values: dict[str, list] = {t: [] for t in STORES}
        self.slots: dict[str, Slot] = {}
        self.var_types: dict[str, str] = {}  # FMI type of every recordable name
        self._layout_outputs()
        self._layout_system_inputs()
        self._layout_inputs(manipulator_targets)
        self._layout_links()
        self.unconnected_inputs = self._unconnected_inputs()

    def _alloc(self, name: str, type_: str, value) -> Slot:
        values = self.initial_values[type_]
        slot = Slot(type_, len(values))
        values.append(value)
        self.slots[name] = slot
        return slot

    def _layout_outputs(self) -> None:
        """The outputs of every component, per type, in model-description order."""
        alloc = self._alloc
        self.outputs: dict[str, dict] = {}
        for name, md in self.descriptions.items():
            groups: dict[str, list] = {}
            for v in md.modelVariables:
                if v.causality == "output":
                    t = STORE_TYPE[v.type]
                    groups.setdefault(t, []).append((v.valueReference, alloc(f"{name}.{v.name}", t, _DEFAULT[t])))
                    self.var_types[f"{name}.{v.name}"] = v.type
            self.outputs[name] = groups
        self.recordable = list(self.var_types)

    def _layout_system_inputs(self) -> None:
        """The system's own connectors: inputs and parameters are sources, outputs alias their source."""
        feeds: dict[str, list] = {}
        for c in self.system.connections:
            feeds.setdefault(c.start, []).append(c)
        self.system_inputs: list[str] = []
        for cname, conn in self.system.connectors.items():
            if conn.kind == "output":
                continue
            targets = [c for c in feeds.get(cname, []) if c.end_element is not None]
            first = self.variables[targets[0].end_element][targets[0].end_connector] if targets else None
            type_ = STORE_TYPE[conn.type] if conn.type else (STORE_TYPE[first.type] if first else "Real")
            start = _start_value(first, type_) if first is not None else _DEFAULT[type_]
            self._alloc(cname, type_, start)
            self.connector_types[cname] = type_
            self.var_types[cname] = type_
            self.system_inputs.append(cname)

    def _layout_inputs(self, manipulator_targets: list[str]) -> None:
        """The component inputs that connections or manipulators feed (per component and type: each
        batch is contiguous)."""
        wanted = [c.end for c in self.system.connections if c.end_element is not None]
        for target in manipulator_targets:
            if target in self.system.connectors:
                if target not in self.system_inputs:
                    raise SspError(f"manipulator target {target!r} is a system output, not an input")
                continue
            cname, _, vname = target.partition(".")
            var = cname in self.variables and self.variables[cname].get(vname)
            if not var or var.causality != "input":
                raise SspError(f"manipulator target {target!r} is not an input of a component or of the system")
            if target not in wanted:
                wanted.append(target)
        self.inputs: dict[str, dict] = {name: {} for name in self.descriptions}
        by_component: dict[str, dict[str, list]] = {name: {t: [] for t in STORES} for name in self.variables}
        for target in wanted:
            cname, _, vname = target.partition(".")
            var = self.variables[cname][vname]
            by_component[cname][STORE_TYPE[var.type]].append(var)
        for cname, by_type in by_component.items():  # per component and type: each batch is contiguous
            for t, variables in by_type.items():
                for var in variables:
                    slot = self._alloc(f"{cname}.{var.name}", t, _start_value(var, t))
                    self.inputs[cname].setdefault(t, []).append((var.valueReference, slot))
        self.input_names = set(wanted) | set(self.system_inputs)

    def _layout_links(self) -> None:
        """The links of the connections, and the system's outputs (recorded under their own names)."""
        self.links: list[Link] = []
        self.fanout: dict[str, list[Slot]] = {}
        slots, factors, types = self.slots, self.step_factors, self.connector_types
        for c in self.system.connections:
            start, end = c.start, c.end
            src_t, dst_t = types[start], self._end_type(c)
            if src_t != dst_t or c.transformation is not None:
                check_connection_types(c, src_t, dst_t, f"{self.label}:{c.line} (connection {c})")
            if c.end_element is None:
                slots[end] = slots[start]
                self.var_types[end] = self.var_types.get(start, src_t)
                self.recordable.append(end)
                continue
            period = math.lcm(factors.get(c.start_element, 1), factors.get(c.end_element, 1)) if factors else 1
            self.links.append(Link(slots[start], slots[end], c.transformation, c, period))
            if c.start_element is None:
                self.fanout.setdefault(start, []).append(slots[end])
        self.recordable += [n for n in self.system_inputs if n not in self.recordable]
        self.fed_by = {c.end: c for c in self.system.connections if c.end_element is not None}
        self.fed_inputs = set(self.fed_by)

    def _unconnected_inputs(self) -> list[str]:
        """Inputs nothing feeds and the SSD does not declare (a bare FMU's inputs are open by nature);
        an input the SSD declares as a connector and leaves unconnected is open on purpose."""
        declared = {f"{c.name}.{k}" for c in self.system.components.values() for k in c.connectors}
        return (
            []
            if self.system.kind == "fmu"
            else [
                f"{name}.{v.name}"
                for name, md in self.descriptions.items()
                for v in md.modelVariables
                if v.causality == "input"
                and f"{name}.{v.name}" not in self.slots
                and f"{name}.{v.name}" not in declared
            ]
        )

    def _end_type(self, c) -> str:
        if c.end_element is None:
            conn = self.system.connectors[c.end_connector]
            return STORE_TYPE[conn.type] if conn.type else self.connector_types[c.start]
        return self.connector_types[c.end]

    def new_stores(self) -> dict:
        """Fresh stores with every slot at its initial value (and the run's held values)."""
        stores = {t: (np.array(v, dtype=DTYPES[t]) if t in DTYPES else list(v)) for t, v in self.initial_values.items()}
        for slot, value in self.held:
            stores[slot.type][slot.index] = value
        return stores

    def slot(self, name: str, what: str) -> Slot:
        try:
            return self.slots[name]
        except KeyError:
            raise SspError(
                f"cannot {what} {name!r}: no such output, input or system connector (known: e.g. {self.recordable[:5]})"
            ) from None

    # -- the run's own values --------------------------------------------------------------------
    def resolve_parameter(self, key: str, value):
        """``(component or None, variable, value)`` of a ``parameters`` entry, the value converted to
        the variable's type and checked (settable, finite, in range); else ``SspError``."""
        where = f"parameter {key}"
        if "." not in key:
            conn = self.system.connectors.get(key)
            if conn is None or conn.kind == "output":
                raise SspError(
                    f"{where}: no component.variable and no system input {key!r} (system inputs: "
                    f"{self.system_inputs}){did_you_mean(key, self.system_inputs)}"
                )
            return None, key, coerce_to(self.slots[key].type, value, where)
        cname, _, vname = key.partition(".")
        if cname not in self.variables:
            raise SspError(
                f"{where}: no component {cname!r}; components are {sorted(self.variables)}"
                f"{did_you_mean(cname, self.variables)}"
            )
        var = self.variables[cname].get(vname)
        if var is None:
            raise SspError(
                f"{where}: component {cname!r} has no variable {vname!r}{did_you_mean(vname, self.variables[cname])}"
            )
        value = coerce(var, value, where)
        self.check_parameter(cname, vname, STORE_TYPE[var.type], value, where)
        return cname, vname, value

    def _apply_parameters(self, parameters: dict) -> None:
        """Sort ``parameters`` into component variables (set in initialisation) and held slot values."""
        self.component_values: dict[str, dict] = {name: {} for name in self.descriptions}
        self.held: list[tuple[Slot, object]] = []
        for key, value in parameters.items():
            cname, vname, value = self.resolve_parameter(key, value)
            if cname is None:
                self.held.append((self.slots[key], value))
                continue
            if key in self.fed_inputs:
                if not self.override_connections:
                    raise SspError(
                        f"parameter {key}: {key} is connected (from {self.fed_by[key].start}); setting it "
                        "would be overwritten at every step. Set the source, or pass --override-connections "
                        "to cut the connection and hold this value"
                    )
                self.links = [ln for ln in self.links if ln.target != self.slots[key]]
                self.fed_inputs.discard(key)
            if key in self.slots:  # an input the execution feeds: hold the value in its slot
                self.held.append((self.slots[key], value))
            self.component_values[cname][vname] = value


def _start_value(var, type_: str):
    if var is None or var.start is None:
        return _DEFAULT[type_]
    return coerce_to(type_, var.start, f"start value of {var.name}")


def _bound(text) -> float | None:
    try:
        return float(text) if text is not None else None
    except ValueError:
        return None


def coerce_to(type_: str, value, where: str):
    """Convert a value (or a command-line string) to a store type."""
    try:
        if type_ == "Real":
            return float(value)
        if type_ in ("Integer", "Int64"):
            low, high, bits = (INT_MIN, INT_MAX, 32) if type_ == "Integer" else (INT64_MIN, INT64_MAX, 64)
            if isinstance(value, str):
                number = int(value.strip())
            elif isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            else:
                number = int(value)
            if not low <= number <= high:
                raise SspError(
                    f"{value!r} is outside the range of an FMI Integer ({bits} bits: {low} to {high})", where
                )
            return number
        if type_ == "Boolean":
            if isinstance(value, str):
                if value.lower() in ("true", "1"):
                    return True
                if value.lower() in ("false", "0"):
                    return False
                raise ValueError(value)
            return bool(value)
        if type_ == "Binary":  # bytes, or their hexadecimal digits (a command line's --set)
            return bytes(value) if isinstance(value, (bytes, bytearray)) else bytes.fromhex(str(value))
        return str(value)
    except (TypeError, ValueError, OverflowError):
        raise SspError(f"{value!r} is not a valid {type_}", where) from None


def coerce(var, value, where: str):
    """Convert a value (or a command-line string) to the FMU variable's type."""
    return coerce_to(STORE_TYPE[var.type], value, where)
