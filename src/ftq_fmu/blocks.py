"""The project's blocks, found from what exists, and their tables printed.

A **block** is a module of ``ftq_fmu.core`` that defines a ``VARIABLES`` table (``core.variables``);
its FMU is the slave script in ``fmu/slaves/`` that names that table (``fmu.catalog``).  Nothing
lists them: a new ``core/<block>.py`` with a table is found here, a new slave script by the FMU
build.  ``python -m ftq_fmu.blocks [block ...]`` prints the tables as the FMUs declare them (vector
parameters as their FMI entries).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil

from . import core
from .core.variables import Table


def tables() -> dict[str, Table]:
    """{block name: table} of every core module that defines ``VARIABLES``, in module order."""
    out = {}
    for info in sorted(pkgutil.iter_modules(core.__path__), key=lambda m: m.name):
        table = getattr(importlib.import_module(f"{core.__name__}.{info.name}"), "VARIABLES", None)
        if isinstance(table, Table):
            out[table.block] = table
    return out


def table_of(fmu: str) -> Table:
    """The table the FMU ``fmu`` (a model identifier, ``fmu.catalog.SPECS``) declares."""
    from .fmu.catalog import SPECS

    return importlib.import_module(f"{core.__name__}.{SPECS[fmu].core}").VARIABLES


def markdown(table: Table) -> str:
    """The table as a Markdown table, one row per FMI variable."""
    from .fmu.declaration import scalars

    rows = [
        f"## {table.block}: {table.description}",
        "",
        "| name | kind | type | default | unit | description |",
        "|---|---|---|---|---|---|",
    ]
    for s in scalars(table):
        v = s.variable
        default = "" if v.kind == "output" else repr(s.default)
        rows.append(f"| `{s.name}` | {v.kind} | {s.type} | {default} | {v.unit} | {s.description} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    from .options import TOOL_EXIT_CODES

    found = tables()
    ap = argparse.ArgumentParser(
        prog="python -m ftq_fmu.blocks",
        epilog=TOOL_EXIT_CODES,
        description="Print the variable tables of the core blocks (names, units, defaults).",
    )
    ap.add_argument("blocks", nargs="*", help=f"blocks (default all: {', '.join(found)})")
    a = ap.parse_args(argv)
    unknown = [b for b in a.blocks if b not in found]
    if unknown:
        ap.error(f"unknown block(s) {unknown}; known: {', '.join(found)}")
    print("\n\n".join(markdown(found[b]) for b in (a.blocks or found)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
