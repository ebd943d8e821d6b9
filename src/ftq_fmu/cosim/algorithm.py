"""Fixed-step co-simulation algorithms.  Time is t_k = t0 + k h (no accumulated drift).

- ``JacobiAlgorithm`` (default): every component advances from t_k with inputs taken from the
  outputs all components published at t_k; one batched setReal, doStep and getReal per FMU per step.
- ``GaussSeidelAlgorithm``: components advance one after another in an order taken from the
  connection graph (sources first; a cycle is broken at the component with the fewest inputs still
  waiting, ties in SSD order), each reading the outputs its predecessors just produced for t_{k+1}.
"""

from __future__ import annotations

import numpy as np


class JacobiAlgorithm:
    name = "jacobi"

    def prepare(self, ex) -> None:
        self.names = list(ex.slaves)

    def step(self, ex, k: int, t: float, h: float) -> None:
        ex.transfer()
        ex.apply_manipulators(k, t)
        for name in self.names:
            ex.set_inputs(name, t)
        for name in self.names:
            ex.do_step(name, t, h)
        t1 = t + h
        for name in self.names:
            ex.get_outputs(name, t1)
        ex.check_finite(t1)


def gauss_seidel_order(components: list[str], connections) -> list[str]:
    """Topological order of the components along connections, breaking cycles deterministically."""
    preds = {c: set() for c in components}
    for c in connections:
        if c.start_element != c.end_element:
            preds[c.end_element].add(c.start_element)
    order: list[str] = []
    remaining = list(components)
    while remaining:
        waiting = {c: len(preds[c] - set(order)) for c in remaining}
        best = min(remaining, key=lambda c: (waiting[c], remaining.index(c)))
        order.append(best)
        remaining.remove(best)
    return order


class GaussSeidelAlgorithm:
    name = "gauss-seidel"

    def __init__(self, order: list[str] | None = None) -> None:
        self.order = order

    def prepare(self, ex) -> None:
        if self.order is None:
            self.order = gauss_seidel_order(list(ex.slaves), ex.system.connections)
        self.masks = {}
        for name in self.order:
            a, b, _ = ex.in_slices[name]
            self.masks[name] = (ex.dst >= a) & (ex.dst < b)

    def step(self, ex, k: int, t: float, h: float) -> None:
        t1 = t + h
        for name in self.order:
            mask = self.masks[name]
            if np.any(mask):
                ex.transfer(mask)
            ex.apply_manipulators(k, t)
            ex.set_inputs(name, t)
            ex.do_step(name, t, h)
            ex.get_outputs(name, t1)
        ex.check_finite(t1)


ALGORITHMS = {"jacobi": JacobiAlgorithm, "gauss-seidel": GaussSeidelAlgorithm, "gauss_seidel": GaussSeidelAlgorithm}


def make_algorithm(name: str):
    try:
        return ALGORITHMS[name.lower()]()
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r}; choose jacobi or gauss-seidel") from None
