"""What the Python running an ftq-fmu FMU must offer; the first module every FMU's slave runs.

Bundled into each FMU as ``ftqcore_<fmu>_<build tag>.fmu._runtime``, which the vendored package's
``__init__`` imports before anything else.  The FMU's code is plain Python (its standard library
only: no numpy), so it runs in whatever CPython 3.10+ runs it: the host's own (fmpy, libcosimpy, a
stdlib-only host), or the interpreter the FMU carries, which its native loader starts in a host
with no Python (``resources/python``, see ``ftq_fmu.fmu.interpreter``).

An older Python fails the import with a message that says so; ``fmi2Instantiate`` then returns
NULL and the native loader passes the message to the host's logger, with logging on or off.
"""

from __future__ import annotations

import sys

OLDEST_PYTHON = (3, 10)
#: the FMU's start values, under resources/: written by the build (fmu/build.py), read by the slave
START_VALUES_FILE = "ftq_start_values.json"
#: the FMU's interface under resources/ (GUID, each variable's value reference, type, causality,
#: variability, size): written by the build (fmu/model_description.py), read by the native loader's
#: checks (native/ftq_guard.c) and by the slave (the GUID its FMU states carry)
INTERFACE_FILE = "ftq_interface.txt"

if sys.version_info < OLDEST_PYTHON:
    _message = (
        f"{__package__}: this FMU's Python code needs CPython >= {'.'.join(map(str, OLDEST_PYTHON))}, and the "
        f"host runs it in Python {sys.version.split()[0]} ({sys.prefix}). Run it in a host with a newer Python, "
        "or in a host with no Python at all (the FMU then starts the interpreter it carries)."
    )
    raise ImportError(_message)


def describe() -> str:
    """Which Python runs this FMU: its own (under the FMU's resources) or the host's."""
    return f"Python {sys.version.split()[0]} (prefix {sys.prefix})"


_described = False


def describe_once() -> str | None:
    """``describe()`` for the first instance of this FMU in the process, None after: pythonfmu
    keeps every message's text it passes on for the life of the process, so a host that
    instantiates an FMU thousands of times would pay for this line each time."""
    global _described
    if _described:
        return None
    _described = True
    return describe()


def without_programs(exporter_module) -> None:
    """Keep the exporter (pythonfmu's ``fmi2slave``, pythonfmu3's ``fmi3slave``) from starting a
    program in the host's process: it names every slave instance with ``uuid1()``, which, in an
    interpreter without the ``_uuid`` module (the one an FMU carries leaves it out), runs ``ip link``
    to find a MAC address.  That name is used for nothing (the FMU's GUID is its own, written at
    build), so a random UUID serves."""
    import uuid

    exporter_module.uuid1 = uuid.uuid4
