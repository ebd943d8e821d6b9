"""Native helpers of the FMUs, compiled with the system C compiler into each FMU (``toolchain``):
the loader (``ftq_loader.c``, ``ftq_loader3.c``, each linked with the Python start ``ftq_python.c``
and the checks ``ftq_guard.c``), the pythonfmu exit fix and process lock (``ftq_exitfix.c``)."""

from __future__ import annotations

from pathlib import Path

HERE = Path(__file__).resolve().parent
