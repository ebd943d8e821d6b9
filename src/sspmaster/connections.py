"""Links between variables, compiled into batched transfers over typed value stores.

A *store* holds every exchanged value of one type: ``Real`` (float64), ``Integer`` (int32;
Enumeration travels as Integer), ``Boolean`` (int32, FMI's fmi2Boolean) and ``String`` (a list).
A ``Link`` copies one slot to another, converting Integer -> Real and applying the connection's
SSP transformation.  ``Transfer`` groups the links of one algorithm step so that the common case,
Real to Real without a transformation, is one numpy fancy-index assignment.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .ssp.model import Transformation

DTYPES = {"Real": np.float64, "Integer": np.int32, "Boolean": np.int32, "Int64": np.int64}
#: the store types recorded as they are, not through a float array (a float would round a 64-bit integer)
EXACT = ("String", "Int64", "Binary")


class Slot(NamedTuple):
    """Where a value lives: its store (type) and its index there."""

    type: str
    index: int


@dataclass(frozen=True)
class Link:
    source: Slot
    target: Slot
    transformation: Transformation | None = None
    connection: object = None  # the SSD's connection, for messages
    #: multi-rate: the link carries a value every ``period`` base steps (libcosim's rule: the least
    #: common multiple of its source's and target's step factors)
    period: int = 1

    @property
    def label(self) -> str:
        return str(self.connection)


class Transfer:
    """``apply(stores)`` performs every link: target <- transformation(source)."""

    def __init__(self, links: list[Link]) -> None:
        plain: dict[tuple[str, str], tuple[list, list]] = {}
        linear: dict[str, tuple[list, list, list, list]] = {}
        self.scalar: list[Link] = []  # mappings and strings: one Python assignment each
        for ln in links:
            t = ln.transformation
            if ln.source.type in ("String", "Binary") or (t is not None and t.kind != "linear"):
                self.scalar.append(ln)
            elif t is None:
                src, dst = plain.setdefault((ln.source.type, ln.target.type), ([], []))
                src.append(ln.source.index)
                dst.append(ln.target.index)
            else:
                src, dst, fac, off = linear.setdefault(ln.source.type, ([], [], [], []))
                src.append(ln.source.index)
                dst.append(ln.target.index)
                fac.append(t.factor)
                off.append(t.offset)
        idx = np.intp
        self.plain = [(a, b, np.array(s, idx), np.array(d, idx)) for (a, b), (s, d) in plain.items()]
        self.linear = [
            (a, np.array(s, idx), np.array(d, idx), np.array(f), np.array(o)) for a, (s, d, f, o) in linear.items()
        ]
        self.empty = not (self.plain or self.linear or self.scalar)

    def real_copies(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(source, target) indices into the Real store when every link is a plain Real-to-Real copy
        and no link reads another's target (so copying them one after another, as the native step
        does, is this all-at-once assignment); else None."""
        if self.linear or self.scalar or any(a != "Real" or b != "Real" for a, b, _, _ in self.plain):
            return None
        none = np.zeros(0, np.int64)
        src = np.concatenate([s for _, _, s, _ in self.plain] or [none]).astype(np.int64)
        dst = np.concatenate([d for _, _, _, d in self.plain] or [none]).astype(np.int64)
        return None if set(src.tolist()) & set(dst.tolist()) else (src, dst)

    def apply(self, stores: dict) -> None:
        for a, b, src, dst in self.plain:
            stores[b][dst] = stores[a][src]
        for a, src, dst, fac, off in self.linear:
            stores["Real"][dst] = stores[a][src] * fac + off
        for ln in self.scalar:
            value = stores[ln.source.type][ln.source.index]
            if ln.transformation is not None:
                value = ln.transformation.apply(bool(value) if ln.source.type == "Boolean" else int(value))
            stores[ln.target.type][ln.target.index] = value
