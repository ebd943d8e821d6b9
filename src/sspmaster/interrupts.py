"""SIGINT and SIGTERM as a clean stop at a safe point, never in the middle of an FMU call.

The FMUs run Python inside this process: a ``KeyboardInterrupt`` raised in the middle of a
slave's ``do_step`` becomes ``fmi2Fatal`` and leaves the FMU unusable, and the default SIGTERM
kills the process before any file is committed or any temporary folder removed.  So:

* ``handled()`` installs handlers for a command's lifetime (the command lines call it).  Outside a
  ``deferred()`` block a signal raises ``Interrupted`` at once (exit code 128 + signal number).
* Inside ``deferred()`` (the co-simulation's stepping, a sweep's collection of rows) the signal is
  only recorded; the loop calls ``check(t)`` between communication steps, which raises
  ``Interrupted`` there.  Cleanup then runs as for any error: the recorded rows are committed, the
  FMUs terminated and freed, temporary folders removed.

A program that uses the library without ``handled()`` gets the same treatment for SIGINT while a
run steps (``Execution.run`` installs its handler when Python's default one is in place).
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

from .errors import Interrupted

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_pending: list[int] = []
_depth = [0]


def _handler(signum, frame) -> None:
    if _depth[0]:
        _pending.append(signum)
        return
    raise Interrupted(signum)


@contextmanager
def handled(signals=SIGNALS, only_default: bool = False):
    """Route ``signals`` to this module while the block runs (main thread only; else a no-op).

    ``only_default``: leave a signal alone whose handler is not Python's default (an application's own)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}
    for s in signals:
        current = signal.getsignal(s)
        if only_default and current not in (signal.default_int_handler, signal.SIG_DFL):
            continue
        old[s] = signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextmanager
def deferred():
    """Record signals instead of raising them; the block calls ``check`` at its safe points."""
    _depth[0] += 1
    try:
        yield
    except BaseException:
        _depth[0] -= 1
        if not _depth[0]:
            _pending.clear()  # the block is already ending with an error
        raise
    _depth[0] -= 1
    if not _depth[0]:
        check()  # a signal that came after the last safe point


def pending() -> bool:
    return bool(_pending)


def check(time: float | None = None) -> None:
    """Raise ``Interrupted`` for a signal recorded since the last check."""
    if _pending:
        signum = _pending[0]
        _pending.clear()
        raise Interrupted(signum, time)
