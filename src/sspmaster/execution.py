"""The execution: a thin owner of one run - its simulators' lifecycle, the loop, observers, manipulators.

Life of a run (``Execution.run``), after libcosim's ``execution``:

1. **setup** - extract every component's FMU (``Simulator``) and check the system against their
   model descriptions (``Wiring``: connectors, parameters, stores, links); nothing instantiated.
2. **initialise** - instantiate, ``setupExperiment``, ``enterInitializationMode``, parameters (SSV
   bindings, then ``parameters``), the algorithm's initial exchange of outputs to inputs,
   ``exitInitializationMode``.
3. **step** - ``algorithm.do_step(t)`` advances from t and returns the step it took; observers see
   every communication point through a narrow ``View`` (time and the last step size);
   manipulators change inputs before they are set.  An FMU that asks to terminate ends the run
   cleanly at the time it reached (``stopped_by``).  With ``checkpoint`` the run's state is written
   every so often; with ``resume`` it starts from such a state (``checkpoint.py``).  On threads,
   which FMUs have interpreters of their own is decided before they are instantiated and kept
   (``algorithm.JacobiAlgorithm.own_interpreters``).
4. **close** - always: ``terminate``/``freeInstance`` where the FMI state allows it, temporary
   folders removed.  A failure keeps what the observers recorded up to the last good step.
"""

from __future__ import annotations

import math
import signal
import time as _time

import numpy as np

from . import interrupts
from .algorithm import make_algorithm, no_manipulation
from .connections import EXACT
from .errors import SspError
from .fmus import open_simulator
from .grid import step_count
from .interpreters import requested
from .simulator import Simulator, Terminated
from .ssp.bulk import paused_gc
from .ssp.model import System
from .wiring import Wiring


class View:
    """What observers and manipulators see of an execution: time, names, values, input handles."""

    def __init__(self, ex: Execution) -> None:
        self._ex = ex

    @property
    def time(self) -> float:
        return self._ex.time

    @property
    def step_size(self) -> float:
        """The last step the algorithm took (the base step before the first)."""
        return self._ex.step_size

    @property
    def base_step(self) -> float:
        return self._ex.h

    @property
    def start_time(self) -> float:
        return self._ex.t0

    @property
    def stop_time(self) -> float:
        return self._ex.t_end

    def names(self) -> list[str]:
        """Every recordable variable: component outputs, then the system's connectors."""
        return list(self._ex.wiring.recordable)

    def type_of(self, name: str) -> str:
        return self._ex.wiring.var_types[name]

    def store_type_of(self, name: str) -> str:
        return self._ex.wiring.slot(name, "record").type

    def get(self, name: str):
        slot = self._ex.wiring.slot(name, "read")
        return self._ex.stores[slot.type][slot.index]

    def input(self, name: str) -> InputHandle:
        """A handle on an input the execution feeds (a component input or a system input)."""
        return InputHandle(self._ex, name)

    def reader(self, names: list[str]):
        """A function that returns the current values of ``names``: (numeric values, exact values).

        The numeric values come as one float array in the order of the other names; strings and
        64-bit integers (FMI 3.0: a float would round them) come as they are (``EXACT``)."""
        ex = self._ex
        slots = [ex.wiring.slot(n, "record") for n in names]
        stores = ex.stores
        numeric = [(pos, s) for pos, s in enumerate(s for s in slots if s.type not in EXACT)]
        groups: dict[str, tuple[list, list]] = {}
        for pos, s in numeric:
            at, idx = groups.setdefault(s.type, ([], []))
            at.append(pos)
            idx.append(s.index)
        plan = [(t, np.array(at, np.intp), np.array(idx, np.intp)) for t, (at, idx) in groups.items()]
        text = [(stores[s.type], s.index) for s in slots if s.type in EXACT]
        only_real = len(plan) == 1 and plan[0][0] == "Real" and np.array_equal(plan[0][1], np.arange(len(numeric)))

        def read(out: np.ndarray) -> list:
            if only_real:
                out[:] = stores["Real"][plan[0][2]]
            else:
                for t, at, idx in plan:
                    out[at] = stores[t][idx]
            return [_exact(store[i]) for store, i in text] if text else []

        return read


def _exact(value):
    """A recorded exact value: a string, an int (64 bits), a byte string as its hexadecimal digits."""
    if isinstance(value, str):
        return value
    if isinstance(value, (bytes, bytearray)):
        return value.hex()
    return int(value)


class InputHandle:
    """Get and set one input's value before it reaches the FMU; ``fed``: a connection writes it."""

    def __init__(self, ex: Execution, name: str) -> None:
        wiring = ex.wiring
        if name not in wiring.input_names:
            raise SspError(f"{name!r} is not an input of a component or of the system")
        self.slot = wiring.slots[name]
        self.store = ex.stores[self.slot.type]
        self.index = self.slot.index
        self.fed = name in wiring.fed_inputs
        self.targets = [(ex.stores[s.type], s.index) for s in wiring.fanout.get(name, [])]

    def get(self):
        return self.store[self.index]

    def set(self, value) -> None:
        self.store[self.index] = value
        for store, i in self.targets:  # a system input also writes what it feeds
            store[i] = value


class Execution:
    """A co-simulation of one SSP system.  Use as a context manager, or call ``close``."""

    def __init__(
        self,
        system: System,
        start: float | None = None,
        stop: float | None = None,
        step: float | None = None,
        algorithm="jacobi",
        parameters: dict[str, object] | None = None,
        observers=(),
        manipulators=(),
        strict_inputs: bool = False,
        fmu_cache=None,
        override_connections: bool = False,
        step_sizes: dict[str, float] | None = None,
        checkpoint=None,
        resume=None,
        recording: dict | None = None,
        checkpointed: dict | None = None,
    ) -> None:
        self.system = system
        self.parameters = dict(parameters or {})
        # what the run records ({"decimation": n, "variables": ...}): part of a checkpoint's identity
        self.recording = dict(recording or {})
        self.identity: dict = {}  # checkpoint.run_identity, where the run writes or resumes a checkpoint
        # {name: object with state() and restore(state)}: running figures a checkpoint carries
        self.checkpointed = dict(checkpointed or {})
        self.t0, self.t_end, self.h, self.n_steps = experiment_frame(system, start, stop, step)
        self.algorithm = make_algorithm(algorithm) if isinstance(algorithm, str) else algorithm
        self.observers = list(observers)
        self.manipulators = list(manipulators)
        # checkpoint: (path, every seconds) - the run writes its state there every so often (checkpoint.py)
        self.checkpoint_path, self.checkpoint_every = checkpoint if checkpoint else (None, None)
        self.resume_from = None
        if resume is not None:
            from .checkpoint import Checkpoint

            self.resume_from = resume if isinstance(resume, Checkpoint) else Checkpoint.read(resume)
        self.simulators: dict[str, Simulator] = {}
        self.time = self.t0
        self.step_size = self.h  # the last step taken
        self.wall_time = 0.0
        self.stepping_time = 0.0  # the wall time of the run after its initialisation, s
        self.stopped_by: Terminated | None = None
        self.view = View(self)
        if getattr(self.algorithm, "threads", 1) > 1:
            fmu_cache = None  # an FMU given an interpreter of its own needs a copy of its own
        try:
            with paused_gc():  # a large system's load makes ~10 objects per variable (ssp/bulk.py)
                self._load(system, fmu_cache, parameters, step_sizes, strict_inputs, override_connections)
        except BaseException:
            self.close()
            raise

    def _load(self, system, fmu_cache, parameters, step_sizes, strict_inputs, override_connections) -> None:
        """Each component's model description, the wiring, the stores; the checks of the
        manipulators' schedules and of checkpointing."""
        label = system.ssd_path.name
        for comp in system.components.values():
            where = f"{label}:{comp.line} (component {comp.name!r}, {comp.source})"
            self.simulators[comp.name] = open_simulator(comp.name, comp.fmu_path, where, fmu_cache)
        targets = [t for m in self.manipulators for t in m.targets()]
        self.wiring = Wiring(
            system,
            {name: sim.md for name, sim in self.simulators.items()},
            self.h,
            parameters,
            targets,
            step_sizes,
            strict_inputs,
            override_connections,
        )
        self.stores = self.wiring.new_stores()
        for m in self.manipulators:
            if hasattr(m, "check_schedule"):
                m.check_schedule(self.t0, self.h, self.n_steps)
        self._check_checkpointing()

    # what the wiring knows, under the names observers, manipulators and results use
    @property
    def step_factors(self) -> dict[str, int]:
        return self.wiring.step_factors

    @property
    def unconnected_inputs(self) -> list[str]:
        return self.wiring.unconnected_inputs

    def _check_checkpointing(self) -> None:
        from .checkpoint import check_compatible, check_state_support, run_identity

        if self.checkpoint_path is not None or self.resume_from is not None:
            self.identity = run_identity(self, **self.recording)

        if self.checkpoint_path is not None:
            every = self.checkpoint_every if self.checkpoint_every is not None else (self.t_end - self.t0) / 10
            if not (isinstance(every, (int, float)) and math.isfinite(every) and every > 0):
                raise SspError(f"checkpoint interval {every!r} must be a positive number of seconds")
            self.checkpoint_steps = max(1, round(every / self.h))
            check_state_support(self, "writing checkpoints")
        if self.resume_from is not None:
            check_state_support(self, "resuming from a checkpoint")
            check_compatible(self, self.resume_from, "resume")

    def apply_manipulators(self, t: float) -> None:
        for m in self.manipulators:
            m.apply(self.view, t)

    # -- initialisation ------------------------------------------------------------------------
    def initialize(self) -> None:
        t0, wiring = self.t0, self.wiring
        own = getattr(self.algorithm, "own_interpreters", lambda ex: set())(self)
        for sim in self.simulators.values():
            self._instantiate(sim, sim.name in own)
        for sim in self.simulators.values():
            self._enter_initialization(sim)
        for m in self.manipulators:
            m.bind(self.view)
        self._manipulate = self.apply_manipulators if self.manipulators else no_manipulation
        self.algorithm.setup(self.simulators, wiring, self.stores, self._manipulate, t0, self.h, self.n_steps)
        self.algorithm.initialize(t0)
        for sim in self.simulators.values():
            sim.exit_initialization_mode(t0)
        for sim in self.simulators.values():
            sim.read_outputs(t0)

    def _instantiate(self, sim: Simulator, own: bool) -> None:
        with requested(sim.protocol, own):  # an interpreter of its own (interpreters.py)
            sim.instantiate()
        sim.bind_exchange(self.stores, self.wiring.outputs[sim.name], self.wiring.inputs[sim.name])

    def _enter_initialization(self, sim: Simulator) -> None:
        """setupExperiment, enterInitializationMode and the start values (SSV bindings, then ``parameters``)."""
        sim.setup_experiment(self.t0, self.t_end)
        sim.enter_initialization_mode(self.t0)
        values = {p: v.value for p, v in self.system.components[sim.name].parameters.items()}
        values.update(self.wiring.component_values[sim.name])
        sim.set_values(values, self.t0)

    # -- run -----------------------------------------------------------------------------------
    def run(self):
        """Initialise, step to the stop time (or a terminate request), return ``self``."""
        with interrupts.handled((signal.SIGINT,), only_default=True), interrupts.deferred():
            self._run()
        return self

    def _run(self) -> None:
        """The run, with SIGINT/SIGTERM deferred to the step boundaries (``interrupts``): a signal
        ends it with ``Interrupted`` after the last whole communication point, as any error does."""
        error: BaseException | None = None
        wall, stepping = _time.perf_counter(), None
        pending = interrupts.pending
        try:
            self.initialize()
            stepping = _time.perf_counter()
            k = 0
            if self.resume_from is not None:
                from .checkpoint import restore

                restore(self, self.resume_from)
                k = self.resume_from.step
            view, observers, algorithm = self.view, self.observers, self.algorithm
            for ob in observers:
                ob.start(view)
            h, t0, first = self.h, self.t0, k
            while True:
                t = t0 + k * h
                self.time = t
                for ob in observers:
                    ob.observe(view, t)
                if k >= self.n_steps:
                    break
                if pending():
                    interrupts.check(t)
                if self.checkpoint_path is not None and k > first and k % self.checkpoint_steps == 0:
                    self.write_checkpoint(k, t)
                try:
                    taken = algorithm.do_step(t)
                except Terminated as stop:
                    self.stopped_by = stop
                    self.time = stop.time
                    for ob in observers:
                        ob.observe(view, stop.time, force=True)
                    break
                self.step_size = taken
                k += step_count(0.0, taken, h)
        except BaseException as exc:
            error = exc
            raise
        finally:
            self.wall_time = _time.perf_counter() - wall
            if stepping is not None:
                self.stepping_time = _time.perf_counter() - stepping
            try:
                for ob in self.observers:
                    try:
                        ob.finish(self.view, error)
                    except Exception as exc:  # noqa: BLE001 - never mask the run's own error
                        if error is None:
                            error = exc
                            raise
            finally:
                self.close()  # the FMUs are terminated and freed, their folders removed, whatever happened

    def write_checkpoint(self, k: int, t: float) -> None:
        """The run's state at t_k into ``checkpoint_path``, atomically (the previous one stays until then)."""
        from .checkpoint import capture
        from .outputs import OutputFile

        data = capture(self, k, t).to_json().encode()
        with OutputFile(self.checkpoint_path, "checkpoint") as out:
            out.write_bytes(data)

    def close(self) -> None:
        close_algorithm = getattr(self.algorithm, "close", None)
        if close_algorithm is not None:
            close_algorithm()
        for sim in self.simulators.values():
            sim.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def experiment_frame(system: System, start, stop, step) -> tuple[float, float, float, int]:
    """(t0, t_end, h, n_steps) of a run: the arguments over the SSD's DefaultExperiment, checked."""
    exp = system.experiment
    t0 = exp.start_time if start is None else float(start)
    t_end = exp.stop_time if stop is None else float(stop)
    h = exp.step_size if step is None else float(step)
    label = system.ssd_path.name
    if t_end is None:
        raise SspError("no stop time: give DefaultExperiment stopTime or --stop", label)
    if h is None:
        raise SspError("no communication step: give the OSP FixedStepAlgorithm baseStepSize or --step", label)
    if not (math.isfinite(h) and h > 0):
        raise SspError(f"communication step {h!r} must be a positive number", label)
    span = t_end - t0
    if not span > 0:
        raise SspError(f"stop time {t_end!r} must come after the start time {t0!r}", label)
    if not span / h <= 1e12:  # also inf and nan: a stop time of 1e308 s, say
        raise SspError(f"[{t0!r}, {t_end!r}] in steps of {h!r} is {span / h:.3g} steps; at most 1e12", label)
    n_steps = step_count(t0, t_end, h)
    if n_steps < 1 or abs(n_steps * h - span) > 1e-9 * max(1.0, abs(span)):
        raise SspError(f"step {h!r} does not divide [{t0!r}, {t_end!r}] into whole steps", label)
    return t0, t_end, h, n_steps
