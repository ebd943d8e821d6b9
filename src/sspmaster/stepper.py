"""The Jacobi step's FMI calls in C (``native/stepper.c``), serial or on threads.

The Python loop makes one ctypes call per batched fmi2Set/fmi2Get and per fmi2DoStep, twelve a
step for ``system.ssp``, and each converts its arguments and drops and retakes the interpreter's
lock (measured: ctypes and the master's Python were 31 % of the stepping, ``benchmarks/split.py``).
``NativeStepper`` hands the same calls, described once, to one C call per step, and turns a
failing status back into exactly the error or terminate request the Python path gives
(``fmi2.Simulator2.step_failed``).

**Lanes** (``lanes`` > 1, libcosim's worker threads): the units run on a team of threads, the
caller's (lane 0) and ``lanes - 1`` workers.  A Python FMU runs under its interpreter's lock, so
two FMUs on one interpreter cannot step at once: the FMUs are grouped by the lock they hold (the
answer of their interpreter protocol's ``query``, ``interpreters.py``: the link namespace of an
interpreter of the FMU's own, 0 for the host's) and a group goes whole onto one lane; FMUs that
follow no protocol stay on lane 0 with the host's group.  The lanes are balanced by each
component's measured step cost (every call is timed; the groups are placed again after every
``BALANCE_STEPS`` steps, from that window's costs).  When every FMU shares one lock, lanes change nothing and say so
(``parallel``).  Results are bit-identical whatever the lanes: every unit makes the same calls on
the same values.
"""

from __future__ import annotations

import ctypes
import itertools
import threading
from pathlib import Path

from .fmi2 import Simulator2
from .simulator import _LOGGED, Simulator, Terminated

HERE = Path(__file__).resolve().parent
#: the lanes are placed again from the costs measured over each window of this many steps
BALANCE_STEPS = 500
#: how long an idle lane spins before it sleeps on a futex, s (a step of system.ssp takes ~0.1 ms)
SPIN = 50e-6
#: the units are moved only where that cuts the busiest lane's work of the window by more than this
#: share: one noisy window (a unit slowed for a while by the machine) does not move them back and forth
SETTLE = 0.1


def _busiest(n_lanes: int, weight: list[float], lanes: list[int]) -> float:
    load = [0.0] * n_lanes
    for w, lane in zip(weight, lanes):
        load[lane] += w
    return max(load)


class _Op(ctypes.Structure):
    _fields_ = [("fn", ctypes.c_void_p), ("vr", ctypes.c_void_p), ("n", ctypes.c_size_t), ("values", ctypes.c_void_p)]


class _Plan(ctypes.Structure):
    pass


class _Unit(ctypes.Structure):
    _fields_ = [
        ("component", ctypes.c_void_p),
        ("do_step", ctypes.c_void_p),
        ("enter", ctypes.c_void_p),
        ("leave", ctypes.c_void_p),
        ("set", ctypes.POINTER(_Op)),
        ("n_set", ctypes.c_int),
        ("get", ctypes.POINTER(_Op)),
        ("n_get", ctypes.c_int),
        ("lane", ctypes.c_int),
        ("phase", ctypes.c_int),
        ("op", ctypes.c_int),
        ("status", ctypes.c_int),
        ("ns", ctypes.c_int64),
        ("spent", ctypes.c_int64),
    ]


_Plan._fields_ = [
    ("units", ctypes.POINTER(_Unit)),
    ("n", ctypes.c_int),
    ("timed", ctypes.c_int),
    ("t", ctypes.c_double),
    ("h", ctypes.c_double),
    ("real", ctypes.c_void_p),
    ("n_real", ctypes.c_long),
    ("src", ctypes.c_void_p),
    ("dst", ctypes.c_void_p),
    ("n_links", ctypes.c_long),
    ("team", ctypes.c_void_p),
]

_LIBRARIES: dict[str, ctypes.CDLL] = {}


def _library(kind: type[ctypes.CDLL]):
    """The compiled stepper (``cache.cached_library``) as ``kind``: PyDLL keeps the
    interpreter's lock over the call (serial: the FMUs then take it without waiting), CDLL drops it
    (lanes: workers call FMUs that may need it); None where it cannot be compiled."""
    if kind.__name__ not in _LIBRARIES:
        from .cache import cache_dir, cached_library

        path = cached_library(HERE / "native" / "stepper.c", cache_dir() / "native", flags=("-pthread",))
        if path is None:
            return None
        lib = kind(str(path))
        lib.sm_run.argtypes = None  # one pointer, passed as a prepared byref: no conversion per call
        lib.sm_run.restype = ctypes.c_int
        lib.sm_team_new.argtypes = [ctypes.c_int, ctypes.c_double]
        lib.sm_team_new.restype = ctypes.c_void_p
        _LIBRARIES[kind.__name__] = lib
    return _LIBRARIES[kind.__name__]


#: with n FMUs in interpreters of their own each costs 1 + n^2 x this more per step than in the host's
#: (each interpreter is another copy of libpython's code and data in the caches; measured on
#: system.ssp and its 8-FMU copies: 2 interpreters at most ~1.27x, 3 ~1.7x, 4 ~1.9x)
ISOLATION_SQUARE = 0.06
#: at most this many FMUs are given interpreters of their own in one run: glibc's static TLS has room
#: for about 10 more link namespaces in a process started without GLIBC_TUNABLES=glibc.rtld.nns=16
OWN_LIMIT = 10


def isolation_cost(n: int) -> float:
    """How much costlier an FMU steps in an interpreter of its own, with ``n`` such interpreters."""
    return 1.0 + ISOLATION_SQUARE * n * n


def can_isolate(sim: Simulator) -> bool:
    """Whether ``sim``'s FMU can start an interpreter of its own (``interpreters.protocol_for``)."""
    return sim.protocol is not None


def _lanes_needed(costs: list[float], lanes: int) -> float:
    """The busiest of ``lanes`` lanes with ``costs`` placed the costliest first onto the least loaded."""
    load = [0.0] * max(1, lanes)
    for c in sorted(costs, reverse=True):
        load[load.index(min(load))] += c
    return max(load)


def predicted_step(costs: dict[str, float], chosen, threads: int) -> float:
    """The step ``costs`` (s per step in the host's interpreter) predict with ``chosen`` in
    interpreters of their own on ``threads`` lanes: the host's interpreter on one lane, the others,
    each ``isolation_cost(len(chosen))`` times costlier, on the rest (on every lane where none stays)."""
    stay = sum(c for name, c in costs.items() if name not in chosen)
    factor = isolation_cost(len(chosen))
    moved = [costs[n] * factor for n in chosen]
    if stay == 0:
        return _lanes_needed(moved, threads)
    return max(stay, _lanes_needed(moved, threads - 1)) if threads > 1 else stay + sum(moved)


def choose_isolated(costs: dict[str, float], able: set[str], threads: int) -> set[str]:
    """Which of the FMUs that can (``able``) get interpreters of their own: the set with the
    shortest ``predicted_step``.  Every subset of at most ``OWN_LIMIT`` where there are at most 12,
    else greedily (the costliest that shortens the step, one at a time); none without costs
    (nothing measured) or with one thread."""
    able = sorted(able & set(costs))
    if threads < 2 or not able:
        return set()
    if len(able) > 12:
        chosen: list[str] = []
        for name in sorted(able, key=lambda n: -costs[n]):
            if len(chosen) < OWN_LIMIT and predicted_step(costs, [*chosen, name], threads) < predicted_step(
                costs, chosen, threads
            ):
                chosen.append(name)
        return set(chosen)
    subsets = (c for k in range(min(len(able), OWN_LIMIT) + 1) for c in itertools.combinations(able, k))
    return set(min(subsets, key=lambda c: (predicted_step(costs, c, threads), len(c))))


#: ``decide_isolated``'s reason where the host's step costs chose
BY_STEP_COSTS = "by the FMUs' step costs"


def decide_isolated(
    sims: dict[str, Simulator], threads: int, step_costs: dict[str, float] | None
) -> tuple[set[str], str]:
    """Which components' FMUs get interpreters of their own for a run on ``threads`` lanes, decided
    once, before they are instantiated, and why (a few words for the run's report).

    With ``step_costs`` ({model identifier: seconds per step}, what the host knows of its FMUs, e.g.
    from a benchmark) covering every component: ``choose_isolated``'s set, the one with the
    shortest predicted step.  Without: every FMU that can have one (``can_isolate``), at most
    ``OWN_LIMIT``, in the system's order."""
    able = [name for name, sim in sims.items() if can_isolate(sim)]
    if threads < 2 or not able:
        return set(), "none can have one" if threads > 1 else "one thread"
    ids = {name: sim.md.coSimulation.modelIdentifier for name, sim in sims.items()}
    if step_costs and all(i in step_costs for i in ids.values()):
        costs = {name: float(step_costs[i]) for name, i in ids.items()}
        return choose_isolated(costs, set(able), threads), BY_STEP_COSTS
    return set(able[:OWN_LIMIT]), "every FMU that can have one"


_IDLE_TEAMS: dict[int, list[int]] = {}
_TEAMS_LOCK = threading.Lock()


def _take_team(lanes: int) -> int:
    """A team of ``lanes`` lanes for one run: an idle one of this process, else a new one.  Teams are
    kept and their worker threads never exit (idle, they sleep on a futex): a thread that has
    called an interpreter in another link namespace holds a thread-specific block that namespace's
    libc allocated, which the host's libc would free when the thread exits."""
    with _TEAMS_LOCK:
        idle = _IDLE_TEAMS.setdefault(lanes, [])
        if idle:
            return idle.pop()
    team = _library(ctypes.CDLL).sm_team_new(lanes, SPIN)
    if not team:
        raise OSError("the stepper could not start its worker threads")
    return team


def _give_back_team(lanes: int, team: int) -> None:
    with _TEAMS_LOCK:
        _IDLE_TEAMS.setdefault(lanes, []).append(team)


def native_available() -> str | None:
    """Why the native step cannot be made here (None: it can): no C compiler to build it."""
    return None if _library(ctypes.PyDLL) is not None else "no C compiler to build the native step"


def unsupported(simulators: list) -> str | None:
    """Why these simulators cannot use the native step (None: they can): FMI 2.0 only, and no
    String exchanged (strings are Python objects)."""
    for sim in simulators:
        if not isinstance(sim, Simulator2):
            return f"component {sim.name!r} is not an FMI 2.0 FMU"
        if any(op[0] == "String" for op in (*sim.get_ops, *sim.set_ops)):
            return f"component {sim.name!r} exchanges String values"
    return None


def lock_of(sim: Simulator) -> int:
    """The lock ``sim``'s FMU steps under: its interpreter's link namespace where it has one of its
    own (its protocol's ``query``, ``interpreters.py``), else 0 (the host's, or unknown)."""
    protocol = sim.protocol
    try:
        query = getattr(sim.fmu.dll, protocol.query) if protocol is not None else None
    except AttributeError:
        query = None
    if query is None:
        return 0
    query.restype = ctypes.c_long
    query.argtypes = []
    return max(0, int(query()))


class NativeStepper:
    """One C call per Jacobi step for ``simulators`` (``unsupported`` must be None), on ``lanes``.

    ``links``: (Real store, source indices, target indices) the C call copies before the step (the
    plain Real links, where nothing else happens between the transfer and the inputs), else None
    (the algorithm transfers); ``real``: the Real store, checked for NaN and infinities after it."""

    def __init__(self, simulators: list[Simulator], lanes: int = 1, real=None, links=None) -> None:
        self.sims = simulators
        self.n = len(simulators)
        self.units = (_Unit * self.n)()
        self._keep: list = [real, links]  # what the plan points to stays alive
        for unit, sim in zip(self.units, simulators):
            unit.component = sim.fmu.component
            unit.do_step = ctypes.cast(sim._raw["fmi2DoStep"], ctypes.c_void_p).value
            for side, ops in (("set", sim.set_ops), ("get", sim.get_ops)):
                arr = (_Op * max(1, len(ops)))()
                for o, (fname, vrs, n, ptr) in zip(arr, ops):
                    o.fn = ctypes.cast(sim._raw[fname], ctypes.c_void_p).value
                    o.vr = ctypes.addressof(vrs)
                    o.n = n
                    o.values = ctypes.cast(ptr, ctypes.c_void_p).value
                self._keep.append(arr)
                setattr(unit, side, arr)
                setattr(unit, f"n_{side}", len(ops))
        self.plan = plan = _Plan(units=self.units, n=self.n)
        if real is not None:
            plan.real, plan.n_real = real.ctypes.data, real.size
        if links is not None:
            src, dst = links
            plan.src, plan.dst, plan.n_links = src.ctypes.data, dst.ctypes.data, src.size
        self._plan_ref = ctypes.byref(plan)
        self.locks = [lock_of(sim) for sim in simulators]
        for unit, sim, lock in zip(self.units, simulators, self.locks):
            # its interpreter's lock once around the unit's calls, not on each (the host's: on threads,
            # where the call into C drops it)
            if lock:
                protocol = sim.protocol
                enter, leave = getattr(sim.fmu.dll, protocol.enter), getattr(sim.fmu.dll, protocol.leave)
            else:
                enter, leave = ctypes.pythonapi.PyGILState_Ensure, ctypes.pythonapi.PyGILState_Release
            unit.enter = ctypes.cast(enter, ctypes.c_void_p).value
            unit.leave = ctypes.cast(leave, ctypes.c_void_p).value
        groups = {lock for lock in self.locks if lock}
        #: lanes that can run at once: one per lock (the host's, if any FMU is on it, is one)
        self.lanes = max(1, min(lanes, len(groups) + (0 in self.locks)))
        self.parallel = self.lanes > 1
        self._steps = 0  # timed steps (each unit's ``spent`` adds up its time in them, in C)
        self._window = [0] * self.n  # each unit's ``spent`` where this placement window began
        self._logs = [sim.log for sim in simulators]
        self._seen = [len(log) for log in self._logs]
        self._logged = -1
        if self.parallel:
            lib = _library(ctypes.CDLL)
            plan.team = _take_team(self.lanes)
            plan.timed = 1
            self._place({i: 1 for i in range(self.n)})  # until the costs are measured
        else:
            lib = _library(ctypes.PyDLL)
        self._run = lib.sm_run

    # -- lanes ---------------------------------------------------------------------------------
    def _place(self, cost: dict[int, float], settle: float = 0.0) -> None:
        """Each lock group onto one lane (the host's on lane 0) so that the busiest lane has the least
        work: every assignment where there are few (lanes ** groups <= 4096), else the costliest
        group first onto the least loaded lane; the lanes stay as they are where that would cut the
        busiest lane's work by ``settle`` (a share) or less."""
        groups: dict[int, list[int]] = {}
        for i, lock in enumerate(self.locks):
            groups.setdefault(lock, []).append(i)
        keys = sorted(groups, key=lambda g: (g != 0, -sum(cost[i] for i in groups[g])))
        weight = [sum(cost[i] for i in groups[g]) for g in keys]
        free = [g for g in keys if g != 0]
        fixed = [0] if 0 in groups else []
        if self.lanes ** len(free) <= 4096:
            best = min(
                itertools.product(range(self.lanes), repeat=len(free)),
                key=lambda lanes: _busiest(self.lanes, weight, fixed + list(lanes)),
            )
            chosen = fixed + list(best)
        else:
            load = [0.0] * self.lanes
            chosen = []
            for g, w in zip(keys, weight):
                lane = 0 if g == 0 else min(range(self.lanes), key=lambda k: (load[k], k))
                load[lane] += w
                chosen.append(lane)
        now = [self.units[groups[g][0]].lane for g in keys]
        if settle and _busiest(self.lanes, weight, now) <= (1 + settle) * _busiest(self.lanes, weight, chosen):
            return
        for g, lane in zip(keys, chosen):
            for i in groups[g]:
                self.units[i].lane = lane
        self.placement = {self.sims[i].name: self.units[i].lane for i in range(self.n)}

    # -- the step ------------------------------------------------------------------------------
    def step(self, t: float, h: float) -> tuple[int, Terminated | None]:
        """Copy the links, set, step and get every unit: (2 if a Real value is not finite, else 0;
        the terminate request, if any); an error is raised."""
        if _LOGGED[0] != self._logged:  # where each log stood before this step (for step_failed)
            self._seen = [len(log) for log in self._logs]
            self._logged = _LOGGED[0]
        plan = self.plan
        plan.t, plan.h = t, h
        flags = self._run(self._plan_ref)
        if plan.timed:
            self._steps += 1
            if self.parallel and self._steps % BALANCE_STEPS == 0:
                self._balance()
        return flags & 2, (self._failure(t, h) if flags & 1 else None)

    def _balance(self) -> None:
        """Place the units again by the costs of the window of steps that ends here."""
        spent = [unit.spent for unit in self.units]
        self._place({i: s - w for i, (s, w) in enumerate(zip(spent, self._window))}, SETTLE)
        self._window = spent

    def time_units(self) -> None:
        """Time every unit's calls from the next step on (on lanes they always are)."""
        self.plan.timed = 1

    def step_costs(self) -> dict[str, float]:
        """{component: seconds per step in its FMU's calls} over the timed steps so far."""
        return {sim.name: unit.spent * 1e-9 / max(1, self._steps) for sim, unit in zip(self.sims, self.units)}

    def _failure(self, t: float, h: float) -> Terminated | None:
        """The Python path's outcome of the statuses the units recorded."""
        from .simulator import _raise_status

        stop = None
        for unit, sim, before in zip(self.units, self.sims, self._seen):
            if unit.phase in (1, 3):
                fname = (sim.set_ops if unit.phase == 1 else sim.get_ops)[unit.op][0]
                sim.call(fname, lambda f=fname, s=unit.status: _raise_status(f, s), t if unit.phase == 1 else t + h)
            elif unit.phase == 2:
                try:
                    sim.step_failed(unit.status, t, h, before)
                except Terminated as exc:
                    stop = stop or exc
        return stop

    def close(self) -> None:
        if self.plan.team:
            _give_back_team(self.lanes, self.plan.team)  # kept for the next run (``_take_team``)
            self.plan.team = None
