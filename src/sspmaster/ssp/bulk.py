"""Building many objects at once with Python's cyclic garbage collector paused.

Loading a system of 10^5 connections makes about a million small objects (fmpy's variables, the
SSD's connectors and connections, the wiring's slots and links), none of them garbage.  Each of
them counts towards the collector's thresholds, and each full collection walks every object alive:
the collector took 4 of the 13 s such a load needed.  ``paused_gc()`` holds it off for the block
(reentrant and thread-safe: it runs again when the last block ends, if it was running before the
first); reference counting frees everything as usual, and the next collection finds any cycle.
"""

from __future__ import annotations

import gc
import threading
from contextlib import contextmanager

_lock = threading.Lock()
_depth = 0
_was_enabled = False


@contextmanager
def paused_gc():
    global _depth, _was_enabled
    with _lock:
        if _depth == 0:
            _was_enabled = gc.isenabled()
            gc.disable()
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0 and _was_enabled:
                gc.enable()
