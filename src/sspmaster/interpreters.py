"""Interpreters of their own: how an exporter's Python FMUs step beside one another on threads.

A Python FMU steps under its interpreter's lock, so FMUs that share the host's interpreter cannot
step at once.  An exporter whose FMUs can start an interpreter of their own (in a link namespace of
their own, with its own lock) describes how, in an ``InterpreterProtocol``: the file that marks
such an FMU, the environment variable that asks for it while the FMU is instantiated, and the
functions its binary exports to say which interpreter it runs in and to take that interpreter's
lock around a series of calls.  The master knows no exporter's protocol itself: a package
registers its own with ``register``, or names it under the entry-point group
``sspmaster.interpreter_protocols`` (found when the master first asks, ``protocols``).
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

ENTRY_POINTS = "sspmaster.interpreter_protocols"


@dataclass(frozen=True)
class InterpreterProtocol:
    """How the FMUs of one exporter give themselves an interpreter of their own."""

    #: who follows it (for messages)
    name: str
    #: a file, relative to the unpacked FMU, whose presence says the FMU can start one
    marker: str
    #: the environment variable set to ``"1"`` while such an FMU is instantiated to ask for one
    request: str
    #: ``long f(void)``: the link namespace of the FMU's own interpreter, 0 if it runs in the host's
    query: str
    #: ``int f(void)``: take that interpreter's lock for the calling thread (a token for ``leave``)
    enter: str
    #: ``void f(int token)``: drop it
    leave: str

    def follows(self, unzip_dir: str | Path) -> bool:
        """Whether the FMU unpacked in ``unzip_dir`` can start an interpreter of its own this way."""
        return (Path(unzip_dir) / self.marker).is_file()


_REGISTERED: list[InterpreterProtocol] = []
_DISCOVERED: list[bool] = []


def register(protocol: InterpreterProtocol) -> None:
    """Make ``protocol`` known to the master (again: no change)."""
    if protocol not in _REGISTERED:
        _REGISTERED.append(protocol)


def protocols() -> list[InterpreterProtocol]:
    """The registered protocols, with those named under ``ENTRY_POINTS`` (loaded once)."""
    if not _DISCOVERED:
        _DISCOVERED.append(True)
        from importlib.metadata import entry_points

        for entry in entry_points(group=ENTRY_POINTS):
            try:
                found = entry.load()
            except Exception:  # noqa: BLE001 - a broken plug-in costs its FMUs their threads, not the run
                continue
            if isinstance(found, InterpreterProtocol):
                register(found)
    return list(_REGISTERED)


def protocol_for(unzip_dir: str | Path) -> InterpreterProtocol | None:
    """The protocol the FMU unpacked in ``unzip_dir`` follows, if any."""
    return next((p for p in protocols() if p.follows(unzip_dir)), None)


@contextmanager
def requested(protocol: InterpreterProtocol | None, wanted: bool):
    """While an FMU is instantiated: ask it for an interpreter of its own (``protocol.request``)."""
    if protocol is None or not wanted or os.environ.get(protocol.request) is not None:
        yield
        return
    os.environ[protocol.request] = "1"
    try:
        yield
    finally:
        os.environ.pop(protocol.request, None)
