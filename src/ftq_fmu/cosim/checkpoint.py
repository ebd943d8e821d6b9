"""Checkpoints: a run's whole state at a communication point, in a file a later run resumes from.

A checkpoint holds what the next step depends on, and nothing that can be rebuilt:

- every component's FMU state, serialized by the FMU (``fmi2GetFMUstate`` +
  ``fmi2SerializeFMUstate``), with the GUID of the FMU it came from;
- the master's value stores (every output, every fed input, every system input: what the next
  transfer reads), type by type;
- the time t_k, the step index k (the multi-rate schedule counts from it), and the run's frame
  (t0, the base step, the step factors), which a resumed run must share.

It is JSON (the FMU states in base64), readable; the master unpickles nothing.  It treats each FMU
state as opaque bytes: the FMU that reads them checks them (this project's FMUs: a checksum and
their GUID, and no pickle; docs/FMU_STATE.md) and refuses, with an error, a state that is not its own.
Written atomically (``outputs.OutputFile``): a checkpoint file is the last whole checkpoint or the
one before, never a torn one.  Resuming (``Execution(resume=...)``) initialises the FMUs as a fresh
run does, then sets each FMU's state and the stores, and steps on from t_k: with FMUs whose state is
whole (this project's, ``tests/test_fmu_state.py``) the rows from t_k on are the uninterrupted
run's, bit for bit.  An FMU that cannot get and serialize its state is refused by name.
"""

from __future__ import annotations

import base64
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SspError

FORMAT = "ftq-fmu checkpoint 1"


@dataclass
class Checkpoint:
    system: str
    time: float
    step: int
    t0: float
    h: float
    factors: dict[str, int]
    fmus: dict[str, dict]  # component -> {"guid": ..., "state": bytes}
    stores: dict[str, list]

    def to_json(self) -> str:
        fmus = {n: {"guid": f["guid"], "state": base64.b64encode(f["state"]).decode()} for n, f in self.fmus.items()}
        return json.dumps(
            {
                "format": FORMAT,
                "system": self.system,
                "time": self.time,
                "step": self.step,
                "t0": self.t0,
                "h": self.h,
                "factors": self.factors,
                "fmus": fmus,
                "stores": self.stores,
            }
        )

    @classmethod
    def read(cls, path: str | Path) -> Checkpoint:
        label = str(path)
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise SspError(f"cannot read the checkpoint: {exc}", label) from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise SspError(f"not a checkpoint of this master (format {FORMAT!r})", label)
        try:
            fmus = {n: {"guid": f["guid"], "state": base64.b64decode(f["state"])} for n, f in data["fmus"].items()}
            return cls(
                data["system"],
                float(data["time"]),
                int(data["step"]),
                float(data["t0"]),
                float(data["h"]),
                {k: int(v) for k, v in data["factors"].items()},
                fmus,
                data["stores"],
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise SspError(f"the checkpoint is incomplete or damaged ({type(exc).__name__}: {exc})", label) from None


def check_state_support(ex, what: str) -> None:
    """Refuse, naming them, the components whose FMUs cannot get, set and serialize their state."""
    missing = [
        f"{name} ({s.md.coSimulation.modelIdentifier})"
        for name, s in ex.simulators.items()
        if not (s.md.coSimulation.canGetAndSetFMUstate and s.md.coSimulation.canSerializeFMUstate)
    ]
    if missing:
        raise SspError(
            f"{what} needs every FMU to get and serialize its state (canGetAndSetFMUstate and "
            f"canSerializeFMUstate); these cannot: {', '.join(missing)}",
            ex.system.ssd_path.name,
        )


def capture(ex, k: int, t: float) -> Checkpoint:
    """The execution's state at the communication point t_k (before the step from it)."""
    fmus = {name: {"guid": s.md.guid, "state": s.serialized_state(t)} for name, s in ex.simulators.items()}
    stores = {kind: (v.tolist() if isinstance(v, np.ndarray) else list(v)) for kind, v in ex.stores.items()}
    return Checkpoint(ex.system.ssd_path.name, t, k, ex.t0, ex.h, dict(ex.step_factors), fmus, stores)


def check_compatible(ex, cp: Checkpoint, label: str) -> None:
    """The checkpoint was taken in a run of this system, in the same time frame."""
    problems = []
    if set(cp.fmus) != set(ex.simulators):
        problems.append(f"its components {sorted(cp.fmus)} are not the system's {sorted(ex.simulators)}")
    else:
        problems += [
            f"component {n!r} was FMU {cp.fmus[n]['guid']}, now {s.md.guid}"
            for n, s in ex.simulators.items()
            if cp.fmus[n]["guid"] != s.md.guid
        ]
    if not math.isclose(cp.t0, ex.t0, abs_tol=1e-12) or not math.isclose(cp.h, ex.h, rel_tol=1e-12):
        problems.append(f"it steps from t0 = {cp.t0!r} by {cp.h!r} s, this run from {ex.t0!r} by {ex.h!r} s")
    if cp.factors != dict(ex.step_factors):
        problems.append(f"its step factors {cp.factors} differ from this run's {dict(ex.step_factors)}")
    if not 0 <= cp.step < ex.n_steps:
        problems.append(f"its time {cp.time!r} s is not before this run's stop time {ex.t_end!r} s")
    if problems:
        raise SspError("cannot resume from this checkpoint: " + "; ".join(problems), label)


def restore(ex, cp: Checkpoint) -> None:
    """Set every FMU's state and the stores from ``cp`` (after ``ex.initialize``)."""
    for name, s in ex.simulators.items():
        s.restore_serialized_state(cp.fmus[name]["state"], cp.time)
    for kind, values in cp.stores.items():
        store = ex.stores[kind]
        if len(values) != len(store):
            raise SspError(f"the checkpoint's {kind} values ({len(values)}) do not fit this system ({len(store)})")
        store[:] = np.asarray(values, dtype=store.dtype) if isinstance(store, np.ndarray) else values
