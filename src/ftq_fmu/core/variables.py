"""Variable tables: the one home of each block's names, units, defaults and meanings.

Every block of the core (``plant``, ``differentiator``, ``controller``, ``trajectory``, ``pid``)
publishes a ``VARIABLES`` table: what the block reads (``input``), writes (``output``) and is
configured with (``parameter``), with units, defaults and descriptions.  It states the physics
only: how a table becomes FMI variables (types, the names of a vector's entries, which variables an
FMU may declare) is the FMU adapter's business (``ftq_fmu.fmu.declaration``); ``python -m
ftq_fmu.blocks`` prints the tables.  A variable's ``group`` is the named signal it belongs to (``u``,
``dist``, ``y``, ...): the vector the core reads or writes as one.  A **vector parameter** (the
gains ``L``, ``K``) is one variable whose default is a tuple; the core gets it as one tuple.

Parameters held in a dataclass (``QuadrotorParams``, ``PIDGains``) are declared on its fields with
``parameter_field``; ``dataclass_parameters`` reads them back, so adding a model parameter is one
line next to the equation that uses it.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields

KINDS = ("parameter", "input", "output")  # what the block does with the variable
_SCALARS = (bool, int, float, str)


@dataclass(frozen=True)
class Variable:
    """One variable of a block: a parameter, an input or an output, with its unit and meaning.

    A vector parameter has a tuple default; ``description`` may name its entry as ``{i}``."""

    name: str
    kind: str
    default: float | int | bool | str | tuple = 0.0
    unit: str = ""
    description: str = ""
    group: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"variable {self.name!r}: kind {self.kind!r} is not one of {KINDS}")
        values = self.default if isinstance(self.default, tuple) else (self.default,)
        if not values or not all(isinstance(v, _SCALARS) for v in values):
            raise ValueError(f"variable {self.name!r}: default {self.default!r} is not a number, flag or text")
        if isinstance(self.default, tuple) and self.kind != "parameter":
            raise ValueError(f"variable {self.name!r}: only parameters are vectors")

    @property
    def size(self) -> int | None:
        """The number of entries of a vector parameter; None for a scalar."""
        return len(self.default) if isinstance(self.default, tuple) else None


def family(names, kind: str, group: str, units=None, description: str = "{}", default=0.0) -> tuple:
    """Variables that form one named signal: ``description`` is formatted with each name."""
    units = units or ("",) * len(names)
    return tuple(Variable(n, kind, default, u, description.format(n), group) for n, u in zip(names, units, strict=True))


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


def vector_parameter(name: str, values, description: str, unit: str = "") -> Variable:
    """A vector parameter (its own signal): ``description`` names entry i as ``{i}``."""
    return Variable(name, "parameter", tuple(float(v) for v in values), unit, description, name)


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

    def of(self, kind: str) -> tuple[Variable, ...]:
        return tuple(v for v in self.variables if v.kind == kind)

    def group(self, group: str) -> tuple[str, ...]:
        """The names of one named signal, in order."""
        names = tuple(v.name for v in self.variables if v.group == group)
        if not names:
            raise KeyError(f"{self.block} has no signal {group!r}")
        return names

    def defaults(self) -> dict:
        """{parameter name: default value}."""
        return {v.name: v.default for v in self.of("parameter")}
