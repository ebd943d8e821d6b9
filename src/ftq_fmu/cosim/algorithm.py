"""Fixed-step co-simulation algorithms.  Time is t_k = t0 + k h (no accumulated drift).

As in libcosim, the algorithm owns the connections: ``prepare`` receives the execution's links and
compiles them into transfers; ``initialize`` exchanges initial values; ``step`` advances.

- ``JacobiAlgorithm`` (default): every component advances from t_k with inputs taken from the
  outputs all components published at t_k; one batched set, doStep and get per FMU per step.
- ``GaussSeidelAlgorithm``: components advance one after another in an order taken from the
  connection graph (sources first; a cycle is broken at the component with the fewest inputs still
  waiting, ties in SSD order), each reading the outputs its predecessors just produced for t_{k+1}.

A component that asks to terminate during a step (``Terminated``) lets the others finish that
step; the request is raised once all have stepped and their outputs are read.

**Multi-rate** (Jacobi only), as libcosim's ``fixed_step_algorithm``: a component with step factor
n (its step is n base steps: ``osp:StepSizeHint`` in the SSD, or ``step_sizes`` for a run) steps at
every n-th communication point from t_k over n h, with the inputs it was given then, held over its
whole step; its outputs are read when that step ends (they are held in between, for the others
and for the recording); a link carries a value at the points that are multiples of the least
common multiple of its source's and target's factors.  A last step that would pass the stop time is
shortened to end there.
"""

from __future__ import annotations

import numpy as np

from ..errors import OptionError
from .connections import Transfer
from .slave import Terminated


class FixedStepAlgorithm:
    """Shared parts: the links, the initial exchange, stepping one component."""

    name = "fixed-step"

    def prepare(self, ex, links) -> None:
        self.links = list(links)
        self.names = list(ex.slaves)
        self.all = Transfer(self.links)
        self.factors = {name: ex.step_factors.get(name, 1) for name in self.names}
        self.multi_rate = any(f > 1 for f in self.factors.values())
        periods = sorted({ln.period for ln in self.links})
        self.by_period = [(p, Transfer([ln for ln in self.links if ln.period == p])) for p in periods]
        self.n_steps = ex.n_steps

    def initialize(self, ex, t0: float) -> None:
        """Exchange outputs to inputs until the inputs no longer change (one round per component
        is enough for any chain of direct feedthrough)."""
        previous = None
        for _ in range(len(self.names) + 1):
            for name in self.names:
                ex.get_outputs(name, t0)
            self.all.apply(ex.stores)
            ex.apply_manipulators(0, t0)
            current = [np.copy(v) if isinstance(v, np.ndarray) else list(v) for v in ex.stores.values()]
            if previous is not None and all(np.array_equal(a, b) for a, b in zip(previous, current)):
                break
            previous = current
            for name in self.names:
                ex.set_inputs(name, t0)

    @staticmethod
    def _step_all(ex, names, t: float, h: float) -> None:
        stop = None
        for name in names:
            try:
                ex.do_step(name, t, h)
            except Terminated as exc:
                stop = stop or exc
        if stop is not None:
            raise stop


class JacobiAlgorithm(FixedStepAlgorithm):
    name = "jacobi"

    def step(self, ex, k: int, t: float, h: float) -> None:
        if self.multi_rate:
            return self._step_multi_rate(ex, k, t, h)
        self.all.apply(ex.stores)
        ex.apply_manipulators(k, t)
        names = self.names
        for name in names:
            ex.set_inputs(name, t)
        stop = None
        try:
            self._step_all(ex, names, t, h)
        except Terminated as exc:
            stop = exc
        t1 = t + h
        for name in names:
            ex.get_outputs(name, t1)
        ex.check_finite(t1)
        if stop is not None:
            raise stop

    def _step_multi_rate(self, ex, k: int, t: float, h: float) -> None:
        for period, transfer in self.by_period:
            if k % period == 0:
                transfer.apply(ex.stores)
        ex.apply_manipulators(k, t)
        factors, last = self.factors, self.n_steps
        stepping = [name for name in self.names if k % factors[name] == 0]
        for name in stepping:
            ex.set_inputs(name, t)
        stop = None
        for name in stepping:
            n = min(factors[name], last - k)  # the last step ends at the stop time
            try:
                ex.do_step(name, t, n * h)  # as libcosim: the base step times the factor
            except Terminated as exc:
                stop = stop or exc
        t1 = t + h
        for name in self.names:
            if (k + 1) % factors[name] == 0 or k + 1 == last:
                ex.get_outputs(name, t1)
        ex.check_finite(t1)
        if stop is not None:
            raise stop


def gauss_seidel_order(components: list[str], connections) -> list[str]:
    """Topological order of the components along connections, breaking cycles deterministically."""
    preds = {c: set() for c in components}
    for c in connections:
        if c.start_element is not None and c.end_element is not None and c.start_element != c.end_element:
            preds[c.end_element].add(c.start_element)
    order: list[str] = []
    remaining = list(components)
    while remaining:
        waiting = {c: len(preds[c] - set(order)) for c in remaining}
        best = min(remaining, key=lambda c: (waiting[c], remaining.index(c)))
        order.append(best)
        remaining.remove(best)
    return order


class GaussSeidelAlgorithm(FixedStepAlgorithm):
    name = "gauss-seidel"

    def __init__(self, order: list[str] | None = None) -> None:
        self.order = order

    def prepare(self, ex, links) -> None:
        super().prepare(ex, links)
        if self.multi_rate:
            slow = {n: f for n, f in self.factors.items() if f > 1}
            raise OptionError(
                f"Gauss-Seidel steps every component at the base step; components {slow} ask for multiples "
                "of it (osp:StepSizeHint or --step-size): run them with the Jacobi algorithm"
            )
        if self.order is None:
            self.order = gauss_seidel_order(list(ex.slaves), ex.system.connections)
        into = {name: {slot for group in ex.in_ops[name].values() for _, slot in group} for name in ex.slaves}
        self.transfers = {name: Transfer([ln for ln in self.links if ln.target in into[name]]) for name in self.order}

    def step(self, ex, k: int, t: float, h: float) -> None:
        t1 = t + h
        stop = None
        for name in self.order:
            transfer = self.transfers[name]
            if not transfer.empty:
                transfer.apply(ex.stores)
            ex.apply_manipulators(k, t)
            ex.set_inputs(name, t)
            try:
                ex.do_step(name, t, h)
            except Terminated as exc:
                stop = stop or exc
            ex.get_outputs(name, t1)
        ex.check_finite(t1)
        if stop is not None:
            raise stop


ALGORITHMS = {"jacobi": JacobiAlgorithm, "gauss-seidel": GaussSeidelAlgorithm, "gauss_seidel": GaussSeidelAlgorithm}


def make_algorithm(name: str):
    try:
        return ALGORITHMS[name.lower()]()
    except KeyError:
        raise OptionError(f"unknown algorithm {name!r}; choose jacobi or gauss-seidel") from None
