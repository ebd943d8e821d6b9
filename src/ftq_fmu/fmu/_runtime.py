"""Find the Python packages an ftq-fmu FMU needs; the first module every FMU's slave runs.

Bundled into each FMU as ``ftqcore_<fmu>.fmu._runtime``, which the vendored package's
``__init__`` imports before anything else.  The FMU runs in whatever CPython its host provides: the
host's own (fmpy, libcosimpy), or the one the FMU's native loader starts (a C or C++ host with no
Python).  That interpreter must import
numpy.  In order:

1. if ``$FTQ_FMU_PYTHONPATH`` is set, its folders (``os.pathsep``-separated) are added as site
   folders;
2. if numpy still cannot be imported, the site-packages folders of the environment the FMU was built
   in (recorded in ``resources/ftq_runtime.json``) are added;
3. if it still cannot, the import fails with a message that says what is missing and how to fix it.
   The message is also put in ``$FTQ_FMU_ERROR``, where the native loader reads it and passes it to
   the host's logger: ``fmi2Instantiate`` then returns NULL.

A process that already imports numpy gets nothing added to its ``sys.path``.
"""

from __future__ import annotations

import json
import os
import site
import sys
from pathlib import Path

RUNTIME_FILE = "ftq_runtime.json"
PATH_ENV = "FTQ_FMU_PYTHONPATH"
ERROR_ENV = "FTQ_FMU_ERROR"

_RESOURCES = Path(__file__).resolve().parents[2]  # resources/ftqcore_<fmu>/fmu/_runtime.py
try:
    BUILT_WITH: dict = json.loads((_RESOURCES / RUNTIME_FILE).read_text())
except (OSError, ValueError):
    BUILT_WITH = {}
ADDED: list[str] = []


def _add(folders) -> None:
    for folder in folders:
        if folder and os.path.isdir(folder) and folder not in sys.path:
            site.addsitedir(folder)
            ADDED.append(folder)


def _numpy():
    try:
        import numpy

        return numpy
    except ImportError:
        return None


if os.environ.get(PATH_ENV):
    _add(os.environ[PATH_ENV].split(os.pathsep))
numpy = _numpy()
if numpy is None:
    _add(BUILT_WITH.get("site_packages", []))
    numpy = _numpy()
if numpy is None:
    _message = (
        f"{__package__}: this FMU needs numpy, and the Python running it "
        f"({sys.version.split()[0]}, prefix {sys.prefix}) cannot import it (searched {sys.path}). "
        f"Install numpy for that Python, or set {PATH_ENV} to a site-packages folder that has numpy "
        f"(the FMU was built with {BUILT_WITH.get('site_packages', '?')})."
    )
    os.environ[ERROR_ENV] = _message
    raise ImportError(_message)


def describe() -> str:
    """Which Python and numpy this FMU runs on, and what was added to find them."""
    added = f"; added site folders {ADDED}" if ADDED else ""
    return (
        f"Python {sys.version.split()[0]} (prefix {sys.prefix}), numpy {numpy.__version__} from "
        f"{Path(numpy.__file__).parent}{added}"
    )
