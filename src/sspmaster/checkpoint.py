"""Checkpoints: a run's whole state at a communication point, in a file a later run resumes from.

A checkpoint holds what the next step depends on, and nothing that can be rebuilt:

- every component's FMU state, serialized by the FMU (``fmi2GetFMUstate`` +
  ``fmi2SerializeFMUstate``), with the GUID of the FMU it came from;
- the master's value stores (every output, every fed input, every system input: what the next
  transfer reads), type by type;
- the time t_k, the step index k (the multi-rate schedule counts from it), and the run's frame
  (t0, the base step, the step factors), which a resumed run must share.

- the identity of the run (``run_identity``): the SHA-256 of the system's description and of each
  FMU, the parameter values the SSD's sets bind, the values set on the command line (``--set``),
  the scheduled overrides and scenarios, start, step, step factors, algorithm, decimation and the
  recorded variables.  A resumed run must be that run in all of these (it may stop elsewhere, step
  on other threads, write checkpoints at other intervals and its results to other paths);
- a SHA-256 over all of it: a file whose bytes were changed, or whose time is not its start plus
  its step times the base step, is refused before anything is set.

It is JSON (the FMU states in base64), readable; the master unpickles nothing.  It treats each FMU
state as opaque bytes: the FMU that reads them checks them (a careful FMU checks a checksum and its
GUID and unpickles nothing) and refuses, with an error, a state that is not its own.
Written atomically (``outputs.OutputFile``): a checkpoint file is the last whole checkpoint or the
one before, never a torn one.  Resuming (``Execution(resume=...)``) initialises the FMUs as a fresh
run does, then sets each FMU's state and the stores, and steps on from t_k: with FMUs whose state is
whole (every variable that shapes its future) the rows from t_k on are the uninterrupted
run's, bit for bit.  An FMU that cannot get and serialize its state is refused by name.
"""

from __future__ import annotations

import base64
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import SspError

FORMAT = "sspmaster checkpoint 2"
#: what a resumed run may do differently (options that change no result): not in the identity
FREE = ("--stop", "--threads", "--own-interpreter", "--checkpoint-every", "the output paths")


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def run_identity(ex, decimation: int = 1, variables=None) -> dict:
    """What makes the run of ``ex`` (an ``Execution``) the run it is (the module docstring): a dict of
    plain values, compared key by key when a run resumes."""
    system = ex.system
    bound = {f"{c.name}.{p.name}": repr(p.value) for c in system.components.values() for p in c.parameters.values()}
    return {
        "system description": _sha256_file(system.ssd_path) if system.ssd_path.is_file() else system.name,
        "FMUs": {c.name: _sha256_file(c.fmu_path) for c in system.components.values()},
        "parameter sets": bound,
        "--set": {k: repr(v) for k, v in sorted((ex.parameters or {}).items())},
        "overrides and scenarios": [_describe(m) for m in ex.manipulators],
        "start": ex.t0,
        "step": ex.h,
        "step factors": dict(sorted(ex.step_factors.items())),
        "algorithm": getattr(ex.algorithm, "name", type(ex.algorithm).__name__),
        "decimation": int(decimation),
        "recorded variables": _recorded(variables),
    }


def _recorded(variables):
    """The recorded variables as a run asked for them: None, "all", a list of names, or a chooser
    (a function, by its name)."""
    if variables is None or isinstance(variables, str):
        return variables
    if callable(variables):
        return f"{getattr(variables, '__module__', '')}.{getattr(variables, '__qualname__', type(variables).__name__)}"
    return list(variables)


def _describe(manipulator) -> str:
    """A manipulator as the same text in every run (a dataclass by its fields, not its address)."""
    import dataclasses

    if dataclasses.is_dataclass(manipulator):
        return f"{type(manipulator).__qualname__}{dataclasses.astuple(manipulator)!r}"
    return type(manipulator).__qualname__


def _checksum(fields: dict) -> str:
    return hashlib.sha256(json.dumps(fields, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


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
    run: dict  # run_identity
    observers: dict  # {name: state} of the run's checkpointed observers (a summary's running figures)

    def to_json(self) -> str:
        fmus = {n: {"guid": f["guid"], "state": base64.b64encode(f["state"]).decode()} for n, f in self.fmus.items()}
        fields = {
            "format": FORMAT,
            "system": self.system,
            "time": self.time,
            "step": self.step,
            "t0": self.t0,
            "h": self.h,
            "factors": self.factors,
            "fmus": fmus,
            "stores": self.stores,
            "run": self.run,
            "observers": self.observers,
        }
        return json.dumps({**fields, "sha256": _checksum(fields)})

    @classmethod
    def read(cls, path: str | Path) -> Checkpoint:
        label = str(path)
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise SspError(f"cannot read the checkpoint: {exc}", label) from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            found = data.get("format") if isinstance(data, dict) else None
            if isinstance(found, str) and " checkpoint " in found:
                raise SspError(
                    f"a checkpoint in another format ({found!r}); this master reads {FORMAT!r}: "
                    "run again from the start, or resume it with the version that wrote it",
                    label,
                )
            raise SspError(f"not a checkpoint of this master (format {FORMAT!r})", label)
        given = data.pop("sha256", None)
        if given != _checksum(data):
            raise SspError(
                "the checkpoint's checksum does not match its content: the file was changed after it was written",
                label,
            )
        try:
            fmus = {n: {"guid": f["guid"], "state": base64.b64decode(f["state"])} for n, f in data["fmus"].items()}
            cp = cls(
                data["system"],
                float(data["time"]),
                int(data["step"]),
                float(data["t0"]),
                float(data["h"]),
                {k: int(v) for k, v in data["factors"].items()},
                fmus,
                data["stores"],
                dict(data["run"]),
                dict(data["observers"]),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise SspError(f"the checkpoint is incomplete or damaged ({type(exc).__name__}: {exc})", label) from None
        if not math.isclose(cp.time, cp.t0 + cp.step * cp.h, rel_tol=1e-12, abs_tol=1e-12):
            raise SspError(
                f"the checkpoint's time {cp.time!r} s is not its start plus its step times the base step "
                f"({cp.t0!r} + {cp.step} x {cp.h!r} = {cp.t0 + cp.step * cp.h!r} s)",
                label,
            )
        return cp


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
    for ob in ex.observers:  # what the observers made of the rows before t_k, not of t_k's
        if hasattr(ob, "flush_before"):
            ob.flush_before(t)
    observers = {name: ob.state() for name, ob in ex.checkpointed.items()}
    return Checkpoint(
        ex.system.ssd_path.name, t, k, ex.t0, ex.h, dict(ex.step_factors), fmus, stores, ex.identity, observers
    )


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
    if cp.run != ex.identity:
        differ = []
        for key in sorted(set(cp.run) | set(ex.identity)):
            then, now = cp.run.get(key), ex.identity.get(key)
            if then == now:
                continue
            if isinstance(then, dict) and isinstance(now, dict):  # name the entries that differ
                for sub in sorted(set(then) | set(now)):
                    if then.get(sub) != now.get(sub):
                        differ.append(
                            f"{key} {sub}: {_short(then.get(sub))} in the checkpoint, {_short(now.get(sub))} now"
                        )
            else:
                differ.append(f"{key}: {_short(then)} in the checkpoint, {_short(now)} now")
        problems.append(
            f"its run differs from this command's ({'; '.join(differ)}); a resumed run may change only "
            + ", ".join(FREE)
        )
    if not 0 <= cp.step < ex.n_steps:
        problems.append(f"its time {cp.time!r} s is not before this run's stop time {ex.t_end!r} s")
    if problems:
        raise SspError("cannot resume from this checkpoint: " + "; ".join(problems), label)


def _short(value) -> str:
    """A value of the run's identity for a message: the entries that differ are named by the caller."""
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= 160 else text[:157] + "..."


def restore(ex, cp: Checkpoint) -> None:
    """Set every FMU's state, the stores and the checkpointed observers from ``cp`` (after
    ``ex.initialize``)."""
    for name, ob in ex.checkpointed.items():
        if name not in cp.observers:
            raise SspError(f"the checkpoint holds no state of the run's {name!r} (it has {sorted(cp.observers)})")
        try:
            ob.restore(cp.observers[name])
        except (ValueError, TypeError) as exc:
            raise SspError(f"the checkpoint's state of {name!r} does not fit: {exc}") from None
    for name, s in ex.simulators.items():
        s.restore_serialized_state(cp.fmus[name]["state"], cp.time)
    if set(cp.stores) != set(ex.stores):
        raise SspError(f"the checkpoint's stores {sorted(cp.stores)} are not this system's {sorted(ex.stores)}")
    for kind, values in cp.stores.items():
        store = ex.stores[kind]
        if not isinstance(values, list) or len(values) != len(store):
            n = len(values) if isinstance(values, list) else type(values).__name__
            raise SspError(f"the checkpoint's {kind} values ({n}) do not fit this system ({len(store)})")
        if isinstance(store, np.ndarray):
            numeric = all(type(v) in (int, float, bool) for v in values)
            if not numeric:
                bad = next(v for v in values if type(v) not in (int, float, bool))
                raise SspError(f"the checkpoint's {kind} values hold {bad!r}, which is not a number")
            store[:] = np.asarray(values, dtype=store.dtype)
        else:
            if any(type(v) is not type(w) for v, w in zip(values, store)):
                raise SspError(f"the checkpoint's {kind} values are not of this system's types")
            store[:] = values
