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
  outputs all components published at t_k; one batched set, doStep and get per FMU per step,
  made from C in one call (``stepper.NativeStepper``) where every component is an FMI 2.0 FMU
  exchanging no strings and a C compiler is there, else from Python.  ``threads`` > 1 (libcosim's
  worker threads): components step at once where their FMUs do not share a lock (``stepper``).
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

from .connections import Transfer
from .errors import FmuError, OptionError
from .grid import step_index
from .simulator import Simulator, Terminated


def no_manipulation(t: float) -> None:
    """The ``manipulate`` of an execution with no manipulators (an algorithm may skip the call)."""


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

    def close(self) -> None:
        """Release what ``setup`` made (threads); the simulators are the execution's."""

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
                sim = self.simulators[name]
                raise FmuError(name, sim.GET_REAL, t, f"non-finite output(s) {bad}", sim.log)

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

    def __init__(self, threads: int = 1, native: bool = True, isolate=None, step_costs=None) -> None:
        if not (isinstance(threads, int) and threads >= 1):
            raise OptionError(f"threads must be a whole number >= 1, not {threads!r}")
        self.threads = threads
        #: the components the user gives interpreters of their own (None: ``stepper.decide_isolated``)
        self.isolate = isolate
        #: {model identifier: seconds per step} the host knows of its FMUs (``stepper.decide_isolated``)
        self.step_costs = step_costs
        #: the components whose FMUs have interpreters of their own in this run, and why
        self.own: set[str] = set()
        self.own_reason = ""
        self.native_wanted = native
        self.native = None
        #: why the step is made from Python (None: from C); set by ``setup``
        self.native_unused: str | None = "not set up"

    def setup(self, simulators, wiring, stores, manipulate, t0, h, n_steps) -> None:
        from .stepper import NativeStepper, native_available, unsupported

        super().setup(simulators, wiring, stores, manipulate, t0, h, n_steps)
        self.native = None
        if not self.native_wanted:
            self.native_unused = "asked for the Python step"
        elif self.multi_rate:
            self.native_unused = "multi-rate steps are made from Python"
        else:
            self.native_unused = unsupported(list(simulators.values())) or native_available()
        if self.native_unused is None:
            # the links copied in C too, where no manipulator acts between them and the inputs
            links = self.all.real_copies() if manipulate is no_manipulation else None
            self.native_links = links is not None
            self.native = NativeStepper(list(simulators.values()), self.threads, stores["Real"], links)
        elif self.threads > 1:
            raise OptionError(f"stepping on {self.threads} threads needs the native step: {self.native_unused}")

    def own_interpreters(self, execution) -> set[str]:
        """The components whose FMUs are asked for an interpreter of their own when they are
        instantiated, decided once for the run: none on one thread; ``isolate`` where it was given;
        else ``stepper.decide_isolated`` (from ``step_costs``, else every FMU that can have one)."""
        names = list(execution.simulators)
        if self.threads == 1:
            self.own, self.own_reason = set(), ""
        elif self.isolate is not None:
            unknown = sorted(set(self.isolate) - set(names))
            if unknown:
                raise OptionError(f"no component {unknown} to give an interpreter of its own; components: {names}")
            self.own, self.own_reason = set(self.isolate), "as asked"
        else:
            from .stepper import decide_isolated

            self.own, self.own_reason = decide_isolated(execution.simulators, self.threads, self.step_costs)
        return set(self.own)

    @property
    def parallel(self) -> bool:
        """Whether components step at once (threads asked for, and FMUs that do not share a lock)."""
        return self.native is not None and self.native.parallel

    @property
    def lanes(self) -> dict[str, int] | str | None:
        """With threads: {component: lane} where components step at once, else why they do not."""
        if self.threads == 1 or self.native is None:
            return None
        if self.parallel:
            return dict(self.native.placement)
        refused = [m for sim in self.native.sims for m in sim.log if "no interpreter of its own" in m]
        if self.own and refused:  # glibc's link namespaces ran out, say
            return f"{self.threads} threads change nothing here: {refused[0].split('] ', 1)[-1]}"
        from .stepper import BY_STEP_COSTS

        if not self.own and self.own_reason == BY_STEP_COSTS:
            return (
                f"{self.threads} threads would not pay here: by the FMUs' step costs no FMU is given an "
                "interpreter of its own"
            )
        return (
            f"{self.threads} threads change nothing here: every FMU steps under one lock (the host's Python "
            "interpreter); only FMUs that follow an interpreter protocol (sspmaster.interpreters) can be given "
            "interpreters of their own"
        )

    def close(self) -> None:
        if self.native is not None:
            self.native.close()  # its threads; what it says about the lanes stays

    def do_step(self, t: float) -> float:
        if self.multi_rate:
            return self._do_step_multi_rate(t)
        h = self.h
        if self.native is not None:
            if not self.native_links:
                self.all.apply(self.stores)
                self.manipulate(t)
            nonfinite, stop = self.native.step(t, h)
            if nonfinite:
                self.check_finite(t + h)
            if stop is not None:
                raise stop
            return h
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
        k = step_index(t, self.t0, h)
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


def make_algorithm(name: str, threads: int = 1):
    """The algorithm of that name; ``threads`` > 1 (Jacobi only) steps components on threads."""
    try:
        cls = ALGORITHMS[name.lower()]
    except KeyError:
        raise OptionError(f"unknown algorithm {name!r}; choose one of {sorted(ALGORITHMS)}") from None
    if cls is JacobiAlgorithm:
        return cls(threads=threads)
    if threads != 1:
        raise OptionError(f"{cls.name} steps the components one after another: threads need the Jacobi algorithm")
    return cls()
