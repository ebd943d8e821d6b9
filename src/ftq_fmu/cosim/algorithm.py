"""Fixed-step co-simulation algorithms.  Time is t_k = t0 + k h (no accumulated drift).

As in libcosim (``cosim::algorithm``), an algorithm owns the simulators and the transfers between
them: ``setup`` hands it the simulators, the wiring's links and the stores; ``initialize(t0)``
exchanges initial values; ``do_step(t)`` advances every simulator that is due from t and returns
the step it took (the base step h).  It keeps no state of its own: the point's index, libcosim's
step counter, is k = (t - t0) / h, so a run resumed from a checkpoint needs nothing of it.
``manipulate(t)`` is called where the inputs are about to be set: the execution's manipulators
change them there.

To write an algorithm: subclass ``FixedStepAlgorithm``, implement ``do_step`` (and ``setup``
where it needs more than the links), and register it in ``ALGORITHMS``.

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

from ..errors import FmuError, OptionError
from .connections import Transfer
from .simulator import Simulator, Terminated


class FixedStepAlgorithm:
    """Shared parts: the simulators, the transfers, the initial exchange, the finiteness check."""

    name = "fixed-step"

    def setup(
        self, simulators: dict[str, Simulator], wiring, stores: dict, manipulate, t0: float, h: float, n_steps: int
    ):
        self.simulators = simulators
        self.names = list(simulators)
        self.wiring, self.stores, self.manipulate = wiring, stores, manipulate
        self.t0, self.h, self.n_steps = t0, h, n_steps
        self.links = list(wiring.links)
        self.all = Transfer(self.links)
        self.factors = {name: wiring.step_factors.get(name, 1) for name in self.names}
        self.multi_rate = any(f > 1 for f in self.factors.values())
        periods = sorted({ln.period for ln in self.links})
        self.by_period = [(p, Transfer([ln for ln in self.links if ln.period == p])) for p in periods]

    def initialize(self, t0: float) -> None:
        """Exchange outputs to inputs until the inputs no longer change (one round per component
        is enough for any chain of direct feedthrough)."""
        previous = None
        sims = self.simulators.values()
        for _ in range(len(self.names) + 1):
            for sim in sims:
                sim.read_outputs(t0)
            self.all.apply(self.stores)
            self.manipulate(t0)
            current = [np.copy(v) if isinstance(v, np.ndarray) else list(v) for v in self.stores.values()]
            if previous is not None and all(np.array_equal(a, b) for a, b in zip(previous, current)):
                break
            previous = current
            for sim in sims:
                sim.write_inputs(t0)

    def do_step(self, t: float) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def check_finite(self, t: float) -> None:
        """Stop with an FmuError naming the component and outputs if any Real value is NaN or infinite."""
        real = self.stores["Real"]
        if np.isfinite(real.sum()) or np.all(np.isfinite(real)):
            return
        for name in self.names:
            bad = [
                n
                for n, sl in self.wiring.slots.items()
                if n.partition(".")[0] == name and sl.type == "Real" and not np.isfinite(real[sl.index])
            ]
            if bad:
                raise FmuError(name, "fmi2GetReal", t, f"non-finite output(s) {bad}", self.simulators[name].log)

    def _finish(self, t1: float, stop: Terminated | None) -> float:
        """The end of every step: check the outputs, pass on a terminate request."""
        self.check_finite(t1)
        if stop is not None:
            raise stop
        return self.h

    @staticmethod
    def _step(sim, t: float, h: float, stop: Terminated | None) -> Terminated | None:
        """One simulator's step; a terminate request is kept (the first one) for the end of the step."""
        try:
            sim.do_step(t, h)
        except Terminated as exc:
            return stop or exc
        return stop


class JacobiAlgorithm(FixedStepAlgorithm):
    name = "jacobi"

    def do_step(self, t: float) -> float:
        if self.multi_rate:
            return self._do_step_multi_rate(t)
        h = self.h
        self.all.apply(self.stores)
        self.manipulate(t)
        sims = self.simulators.values()
        for sim in sims:
            sim.write_inputs(t)
        stop = None
        for sim in sims:
            stop = self._step(sim, t, h, stop)
        t1 = t + h
        for sim in sims:
            sim.read_outputs(t1)
        return self._finish(t1, stop)

    def _do_step_multi_rate(self, t: float) -> float:
        h = self.h
        k = round((t - self.t0) / h)
        for period, transfer in self.by_period:
            if k % period == 0:
                transfer.apply(self.stores)
        self.manipulate(t)
        factors, last = self.factors, self.n_steps
        stepping = [self.simulators[name] for name in self.names if k % factors[name] == 0]
        for sim in stepping:
            sim.write_inputs(t)
        stop = None
        for sim in stepping:
            n = min(factors[sim.name], last - k)  # the last step ends at the stop time
            stop = self._step(sim, t, n * h, stop)  # as libcosim: the base step times the factor
        t1 = t + h
        for name in self.names:
            if (k + 1) % factors[name] == 0 or k + 1 == last:
                self.simulators[name].read_outputs(t1)
        return self._finish(t1, stop)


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

    def setup(self, simulators, wiring, stores, manipulate, t0, h, n_steps) -> None:
        super().setup(simulators, wiring, stores, manipulate, t0, h, n_steps)
        if self.multi_rate:
            slow = {n: f for n, f in self.factors.items() if f > 1}
            raise OptionError(
                f"Gauss-Seidel steps every component at the base step; components {slow} ask for multiples "
                "of it (osp:StepSizeHint or --step-size): run them with the Jacobi algorithm"
            )
        if self.order is None:
            self.order = gauss_seidel_order(self.names, wiring.system.connections)
        into = {name: {slot for group in wiring.inputs[name].values() for _, slot in group} for name in self.names}
        self.transfers = {name: Transfer([ln for ln in self.links if ln.target in into[name]]) for name in self.order}

    def do_step(self, t: float) -> float:
        h = self.h
        t1 = t + h
        stop = None
        for name in self.order:
            transfer = self.transfers[name]
            if not transfer.empty:
                transfer.apply(self.stores)
            self.manipulate(t)
            sim = self.simulators[name]
            sim.write_inputs(t)
            stop = self._step(sim, t, h, stop)
            sim.read_outputs(t1)
        return self._finish(t1, stop)


ALGORITHMS = {"jacobi": JacobiAlgorithm, "gauss-seidel": GaussSeidelAlgorithm, "gauss_seidel": GaussSeidelAlgorithm}


def make_algorithm(name: str):
    try:
        return ALGORITHMS[name.lower()]()
    except KeyError:
        raise OptionError(f"unknown algorithm {name!r}; choose one of {sorted(ALGORITHMS)}") from None
