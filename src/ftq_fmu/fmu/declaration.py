"""How a core block's table (``ftq_fmu.core.variables``) becomes FMI variables.

The core states names, kinds, units, defaults and meanings; the FMI rules live here:

- **types**: a variable's FMI type follows its default's Python type (``bool`` -> Boolean, ``int``
  -> Integer, ``str`` -> String, ``float`` -> Real; bool first, since a bool is an int);
- **kinds** map to FMI causalities one to one (parameter, input, output);
- **inputs are Real**: FMI 2.0 co-simulation inputs of these FMUs are continuous Reals (a table
  that declares another input is refused when the FMU is made);
- **vectors**: FMI 2.0 has scalar variables only, so a vector parameter ``L`` is declared as
  ``L[1]``, ``L[2]``, ... (the structured naming convention of FMI 2.0, section 2.2.9), each
  with its entry's description; ``core_parameters`` gathers them back into the one tuple the core
  reads.  SSP parameter sets and ``--set`` name the entries the FMU's way (``L[2]``).
"""

from __future__ import annotations

from dataclasses import dataclass

from ftq_fmu.core.variables import Table, Variable

_TYPES = ((bool, "Boolean"), (int, "Integer"), (str, "String"), (float, "Real"))


def fmi_type(v: Variable) -> str:
    """The FMI type of ``v`` (of its entries, for a vector)."""
    value = v.default[0] if v.size else v.default
    return next(t for py, t in _TYPES if isinstance(value, py))


@dataclass(frozen=True)
class Scalar:
    """One FMI scalar variable: a table's variable, or one entry (``index``, from 1) of a vector."""

    name: str
    variable: Variable
    index: int | None = None

    @property
    def default(self):
        v = self.variable
        return v.default if self.index is None else v.default[self.index - 1]

    @property
    def description(self) -> str:
        return self.variable.description.replace("{i}", str(self.index if self.index is not None else "i"))

    @property
    def type(self) -> str:
        return fmi_type(self.variable)


def element_names(v: Variable) -> list[str]:
    """The FMI names of ``v``: ``[name]``, or ``[name[1], name[2], ...]`` for a vector."""
    return [v.name] if v.size is None else [f"{v.name}[{i}]" for i in range(1, v.size + 1)]


def scalars(table: Table) -> list[Scalar]:
    """The FMI scalar variables of a table, in its order (inputs checked to be Real)."""
    out = []
    for v in table:
        if v.kind == "input" and fmi_type(v) != "Real":
            raise ValueError(f"{table.block}: input {v.name!r} is {fmi_type(v)}; FMU inputs here are Real")
        names = element_names(v)
        out += [Scalar(n, v, None if v.size is None else i) for i, n in enumerate(names, 1)]
    return out


def flat_defaults(table: Table) -> dict:
    """{FMI name: default} of the table's parameters (vector entries by their FMI names)."""
    return {s.name: s.default for s in scalars(table) if s.variable.kind == "parameter"}


def gain_names(table: Table, name: str) -> list[str]:
    """The FMI names of the vector parameter ``name`` (``L`` -> ``L[1]`` ... ``L[4]``)."""
    return element_names(table[name])


def core_parameters(table: Table, values: dict) -> dict:
    """The core's parameter dict from values by FMI name (missing ones at their defaults): each
    vector's entries gathered into one tuple."""
    out = {}
    for v in table.of("parameter"):
        if v.size is None:
            out[v.name] = values.get(v.name, v.default)
        else:
            names = element_names(v)
            out[v.name] = tuple(values.get(n, d) for n, d in zip(names, v.default))
    return out
