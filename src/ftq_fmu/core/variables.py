"""Variable tables: the one home of each block's names, units, causalities, defaults and descriptions.

Every block of the core (``plant``, ``differentiator``, ``controller``, ``trajectory``, ``pid``)
publishes a ``VARIABLES`` table.  The FMU adapter (``ftq_fmu.fmu.slave_base``) turns it into FMI
variables, the FMU build takes the start values from it (overlaid with the paper's parameter set),
the SSP parameter sets state only what differs from it, and ``python -m ftq_fmu.core.variables``
prints it.  A variable's ``group`` is the named signal it belongs to (``u``, ``dist``, ``y``, ...):
the vector the core reads or writes as one.

Parameters held in a dataclass (``QuadrotorParams``, ``PIDGains``) are declared on its fields with
``parameter_field``; ``dataclass_parameters`` reads them back, so adding a model parameter is one
line next to the equation that uses it.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields

CAUSALITIES = ("parameter", "input", "output")
_TYPES = ((bool, "Boolean"), (int, "Integer"), (str, "String"), (float, "Real"))


@dataclass(frozen=True)
class Variable:
    """One variable of a block: what its FMU declares and its SSP parameter sets may set."""

    name: str
    causality: str
    default: float | int | bool | str = 0.0
    unit: str = ""
    description: str = ""
    group: str = ""

    def __post_init__(self) -> None:
        if self.causality not in CAUSALITIES:
            raise ValueError(f"variable {self.name!r}: causality {self.causality!r} is not one of {CAUSALITIES}")
        if self.causality == "input" and self.type != "Real":
            raise ValueError(f"variable {self.name!r}: inputs are Real, not {self.type}")

    @property
    def type(self) -> str:
        """The FMI type, from the default's Python type (bool before int: a bool is an int)."""
        return next(t for py, t in _TYPES if isinstance(self.default, py))


def family(names, causality: str, group: str, units=None, description: str = "{}", default=0.0) -> tuple:
    """Variables that form one named signal: ``description`` is formatted with each name."""
    units = units or ("",) * len(names)
    return tuple(
        Variable(n, causality, default, u, description.format(n), group) for n, u in zip(names, units, strict=True)
    )


def parameter_field(default, unit: str = "", description: str = ""):
    """A dataclass field that is also a block parameter (read back by ``dataclass_parameters``)."""
    return field(default=default, metadata={"unit": unit, "description": description})


def dataclass_parameters(cls, group: str) -> tuple[Variable, ...]:
    """The parameters declared with ``parameter_field`` on the dataclass ``cls``, in field order."""
    out = []
    for f in fields(cls):
        if f.default is MISSING:
            raise TypeError(f"{cls.__name__}.{f.name} has no default")
        meta = f.metadata
        out.append(Variable(f.name, "parameter", f.default, meta.get("unit", ""), meta.get("description", ""), group))
    return tuple(out)


def vector_parameters(base: str, values, group: str, description: str, unit: str = "") -> tuple[Variable, ...]:
    """``base[1]``, ``base[2]``, ... for the entries of a vector parameter (FMI array naming)."""
    return tuple(
        Variable(f"{base}[{i}]", "parameter", float(v), unit, description.format(i=i), group)
        for i, v in enumerate(values, 1)
    )


class Index:
    """Index constants generated once from a name table: ``Index(EXTENDED_STATE_NAMES).zeta == 9``."""

    def __init__(self, names) -> None:
        self.__dict__.update({n: i for i, n in enumerate(names)})


def signal_slice(names, wanted) -> slice:
    """The slice of a vector laid out as ``names`` that holds ``wanted`` (contiguous, in order)."""
    first = list(names).index(wanted[0])
    if tuple(names[first : first + len(wanted)]) != tuple(wanted):
        raise ValueError(f"{list(wanted)} are not contiguous in {list(names)}")
    return slice(first, first + len(wanted))


class Table:
    """An ordered, checked collection of a block's variables."""

    def __init__(self, block: str, description: str, variables) -> None:
        self.block = block
        self.description = description
        self.variables = tuple(variables)
        seen: set[str] = set()
        for v in self.variables:
            if v.name in seen:
                raise ValueError(f"{block}: variable {v.name!r} is declared twice")
            seen.add(v.name)
        self._by_name = {v.name: v for v in self.variables}

    def __iter__(self):
        return iter(self.variables)

    def __getitem__(self, name: str) -> Variable:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"{self.block} has no variable {name!r}; known: {sorted(self._by_name)}") from None

    def of(self, causality: str) -> tuple[Variable, ...]:
        return tuple(v for v in self.variables if v.causality == causality)

    def group(self, group: str) -> tuple[str, ...]:
        """The names of one named signal, in order."""
        names = tuple(v.name for v in self.variables if v.group == group)
        if not names:
            raise KeyError(f"{self.block} has no signal {group!r}")
        return names

    def defaults(self) -> dict:
        """{parameter name: default value}."""
        return {v.name: v.default for v in self.of("parameter")}

    def markdown(self) -> str:
        """The table as a Markdown table (``python -m ftq_fmu.core.variables`` prints it)."""
        rows = [
            f"## {self.block}: {self.description}",
            "",
            "| name | causality | type | default | unit | description |",
        ]
        rows.append("|---|---|---|---|---|---|")
        for v in self.variables:
            default = "" if v.causality == "output" else repr(v.default)
            rows.append(f"| `{v.name}` | {v.causality} | {v.type} | {default} | {v.unit} | {v.description} |")
        return "\n".join(rows)


def all_tables() -> dict[str, Table]:
    """Every block's table, by block name."""
    from . import controller, differentiator, pid, plant, trajectory

    return {m.VARIABLES.block: m.VARIABLES for m in (plant, differentiator, controller, trajectory, pid)}


def main(argv=None) -> int:
    import argparse

    tables = all_tables()
    ap = argparse.ArgumentParser(description="Print the variable tables of the core blocks (names, units, defaults).")
    ap.add_argument("blocks", nargs="*", help=f"blocks (default all: {', '.join(tables)})")
    a = ap.parse_args(argv)
    unknown = [b for b in a.blocks if b not in tables]
    if unknown:
        ap.error(f"unknown block(s) {unknown}; known: {', '.join(tables)}")
    print("\n\n".join(tables[b].markdown() for b in (a.blocks or tables)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
