"""What the FMI 2.0 and FMI 3.0 adapters share: one block's values, signals and discipline.

``Block`` holds no FMI: the values of a core block's table (``ftq_fmu.core``) in one list, by
element (a scalar, or one entry of a vector parameter, in the table's order), the named signals as
slices of it, the parameters ``build`` gets, host time on the communication grid (``on_grid``),
the step with its error discipline (``_step``), and the FMU state.  ``slave_base.py`` (pythonfmu,
FMI 2.0) and ``slave_base3.py`` (pythonfmu3, FMI 3.0) declare these values as FMI variables and
route the FMI calls to them; a slave script is written once, against either
(``from ftq_fmu.fmu.slave_base import BlockSlave``; the FMI 3.0 build carries ``slave_base3.py``
under that name).

Behaviour every slave inherits:
- in initialization mode, reading an output recomputes it from the current parameters and inputs,
  so a master can exchange initial values until they are consistent;
- every exception from the core is caught, logged with status error (naming the slave, the call
  and the time) and turned into a discard of the step; the slave never raises into the exporter's
  C layer, which would report a fatal error;
- start values: the build (and ``ftq-tune --fmu``) writes the FMU's start values into its model
  description and into ``resources/ftq_start_values.json``; a variable takes its start from that
  file where it has one, so the FMU runs with the start values it declares;
- **FMU state**: ``_get_fmu_state`` captures the whole slave, not only its registered variables
  (the exporters' default): every value, the time and flags, and the core objects ``build`` made
  (the plant's state and noise generator, the differentiator's chains and previous samples, the
  controller's dynamic extension), as deep copies; serialized with pickle.  Stepping on from a
  restored state, in the same process or in a new one from the serialized bytes, gives the
  outputs of the run that never stopped, bit for bit.  (Deserialize only states you serialized
  yourself: pickle runs what the bytes say.)
"""

from __future__ import annotations

import copy
import json
import math
import os
import pickle
import traceback

from . import _runtime  # refuses a Python too old for this code, with a clear message
from .declaration import scalars

START_VALUES_FILE = _runtime.START_VALUES_FILE
_CASTS = {"Real": float, "Integer": int, "Boolean": bool, "String": str}


def _start_values(resources) -> dict:
    """The start values recorded in ``resources/ftq_start_values.json`` (empty outside a built FMU)."""
    if not resources:
        return {}
    try:
        with open(os.path.join(resources, START_VALUES_FILE)) as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}


def _slice_or_list(indices: list[int]):
    """``indices`` as a slice when they are consecutive, else the list itself."""
    if indices and indices == list(range(indices[0], indices[0] + len(indices))):
        return slice(indices[0], indices[0] + len(indices))
    return indices


class Block:
    """The values and hooks of one block's slave (mixed into an exporter's slave class).

    A slave implements ``build(p)`` (create the core object from the parameter values ``p``),
    ``publish()`` (write the outputs) and ``step(t, h)``, reading and writing named signals."""

    variables = None  # the block's Table
    role: str | None = None  # how the project layer finds the component (``fmu.catalog``, ``api.ROLES``)
    _ERROR = None  # the exporter's error status (for ``log``)

    def _layout(self, resources) -> list:
        """Lay out the table's values by element; return its FMI scalars (``declaration.Scalar``)."""
        self._x: list = []
        self._index: dict[str, int] = {}  # FMI element name -> its place in _x
        self._real_outputs: list[int] = []
        self._parameters: dict[str, int | slice] = {}  # core name -> where it sits in _x
        self._dirty = True
        self._initializing = False
        self._failed: str | None = None
        self.start_time = 0.0
        self.time = 0.0
        self._now = self._next = self._h = self._k = None  # the step being made (``_step``)
        starts = _start_values(resources)
        signals: dict[str, list[int]] = {}
        found = scalars(self.variables)
        for s in found:
            i = len(self._x)
            self._x.append(_CASTS[s.type](starts.get(s.name, s.default)))
            self._index[s.name] = i
            v = s.variable
            if v.kind == "output" and s.type == "Real":
                self._real_outputs.append(i)
            if v.group:
                signals.setdefault(v.group, []).append(i)
            if v.kind == "parameter":
                self._parameters[v.name] = i if s.index is None else slice(i - s.index + 1, i + 1)
        # where each signal (and the set of Real outputs) sits in _x: a slice, as in our tables, or a list
        self._where = {g: _slice_or_list(idx) for g, idx in signals.items()}
        self._real_out = _slice_or_list(self._real_outputs)
        return found

    def _freeze_config(self) -> None:
        """What is configuration (the same in every state of this instance); the rest is state."""
        self._config = frozenset(vars(self)) - set(self._STATE) | {"_config"}

    # -- FMU state -----------------------------------------------------------------------------
    _STATE = ("_x", "_dirty", "_initializing", "_failed", "start_time", "time", "_now", "_next", "_h", "_k")

    def _get_fmu_state(self) -> dict:
        """The whole state (see the module docstring), as deep copies: later steps do not change it."""
        return {k: copy.deepcopy(v) for k, v in vars(self).items() if k not in self._config}

    def _set_fmu_state(self, state: dict) -> None:
        for k in [k for k in vars(self) if k not in self._config and k not in state]:
            delattr(self, k)  # made after the state was taken (e.g. by a later build)
        for k, v in state.items():
            setattr(self, k, copy.deepcopy(v))  # the state stays reusable

    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        return pickle.dumps(state, protocol=4)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict:
        return pickle.loads(data)  # noqa: S301 - the host's own serialized state

    # -- value access for subclasses -----------------------------------------------------------
    def parameters(self) -> dict:
        """{parameter name: current value} (a vector as one tuple): what ``build`` gets."""
        x = self._x
        return {n: tuple(x[i]) if i.__class__ is slice else x[i] for n, i in self._parameters.items()}

    def _gather(self, where) -> list:
        x = self._x
        return x[where] if where.__class__ is slice else [x[i] for i in where]

    def read(self, signal: str) -> list:
        """The current values of a named signal (an input group of the table)."""
        where, x = self._where[signal], self._x
        return x[where] if where.__class__ is slice else [x[i] for i in where]

    def write(self, signal: str, values) -> None:
        """Set a named signal (an output group of the table)."""
        where = self._where[signal]
        x = self._x
        if where.__class__ is slice:
            if len(values) != where.stop - where.start:
                raise ValueError(f"{len(values)} values for the {where.stop - where.start} variables of {signal!r}")
            x[where] = values
            return
        for i, v in zip(where, values, strict=True):
            x[i] = v

    def on_grid(self, t: float, h: float) -> float:
        """The host's time ``t`` as t0 + k h exactly, when that is what a fixed-step host means.

        The one place host time is snapped: a host that adds up its steps passes 2.6499999999998
        for t0 + 2650 h; the core always sees the grid instant (``do_step``'s time, and the end of
        the step through ``communication_point``)."""
        k = self._grid_index(t, h)
        return t if k is None else self.start_time + k * h

    def _grid_index(self, t: float, h: float) -> int | None:
        """k where ``t`` is t0 + k h to within 1e-6 of a step, else None.

        A host that adds up N steps of h drifts by about N^2 x 1e-16 steps (N t ulp): 1e-6 of a step
        keeps such a host on the grid for 334 586 steps of 1 ms (measured); 1e-9 lost it after 3 000."""
        n = (t - self.start_time) / h
        k = round(n)
        return k if abs(n - k) < 1e-6 else None

    def communication_point(self, t: float, h: float) -> float:
        """The end of the step from ``t``: t0 + (k + 1) h on a fixed-step grid (``on_grid``)."""
        if t == self._now and h == self._h and self._next is not None:
            return self._next  # the step being made: its end is known
        return self.on_grid(t + h, h)

    # -- hooks ---------------------------------------------------------------------------------
    def build(self, p: dict) -> None:
        """Create the core objects from the parameter values ``p``."""

    def publish(self) -> None:
        """Write the outputs from the core objects."""

    def publish_initial(self) -> None:
        """Write the outputs at the start time (may use the current inputs)."""
        self.publish()

    def step(self, t: float, h: float) -> None:
        """Advance the core objects from t to t + h and write the outputs."""
        raise NotImplementedError

    # -- the lifecycle, in both FMI versions -----------------------------------------------------
    def _fail(self, call: str, exc: BaseException) -> None:
        msg = f"{self.instance_name}: {call} at t = {self.time:.9g} s failed: {type(exc).__name__}: {exc}"
        if self._failed is None:
            self._failed = msg
        self.log(msg, self._ERROR)
        self.log("".join(traceback.format_exception(exc)), self._ERROR, "logAll")

    def _refresh(self) -> None:
        self._dirty = False
        try:
            self.build(self.parameters())
            self.publish_initial()
        except Exception as exc:  # noqa: BLE001 - reported through the FMI logger
            self._fail("initialisation", exc)

    def enter_initialization_mode(self):
        self._initializing = True
        self._dirty = True

    def exit_initialization_mode(self):
        self._initializing = False
        self._refresh()

    def _step(self, current_time, step_size) -> bool:
        """One communication step; False (the step is discarded) after any error, logged.

        A fixed-step host passes t0 + k h (our master), or close to it (a host that adds up its
        steps): the core sees the grid instant (``on_grid``).  The grid instant the next step
        starts at is known at the end of this one, so a host passing exactly it skips the snap."""
        if self._failed is not None:
            self.log(f"{self.instance_name}: refusing doStep after an earlier error: {self._failed}", self._ERROR)
            return False
        if current_time == self._next and step_size == self._h:
            t = t_grid = current_time  # exactly t0 + k h, what on_grid gives
            k = self._k + 1
        else:
            t, h = float(current_time), float(step_size)
            k = self._grid_index(t, h)
            t_grid = t if k is None else self.start_time + k * h
            self._h = h
        h = self._h
        self._now, self._k = t_grid, k
        self._next = None if k is None else self.start_time + (k + 1) * h
        try:
            self.step(t_grid, h)
            # one check in the common case: a NaN or an infinity makes the sum non-finite
            out = self._real_out
            if not math.isfinite(sum(self._x[out] if out.__class__ is slice else self._gather(out))):
                x = self._x
                bad = [n for n, i in self._index.items() if i in self._real_outputs and not math.isfinite(x[i])]
                if bad:
                    raise FloatingPointError(f"non-finite outputs {bad}")
        except Exception as exc:  # noqa: BLE001
            self.time = t
            self._fail(f"doStep({current_time:.9g}, {step_size:.9g})", exc)
            return False
        self.time = t + h
        return True


class SampledController:
    """A sampled-data controller core (``compute(t, measured, ref)``, then ``advance(h)``), as the FL
    controller and the PID are: ``build`` sets ``self.ctrl``; ``measured`` names the input signal
    it reads (a class attribute, or set in ``build``)."""

    measured = "x"

    def _compute(self, t: float) -> None:
        self.ctrl.compute(t, self.read(self.measured), self.read("ref"))

    def publish_initial(self):
        self._compute(self.start_time)
        self.publish()

    def step(self, t, h):
        self._compute(t)
        self.ctrl.advance(h)
        self.publish()
