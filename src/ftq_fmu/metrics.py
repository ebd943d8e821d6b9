"""Figures of merit of a quadrotor run, from its named time series (monolithic or co-simulated).

- RMS and max tracking error of X, Y, Z, psi from a given time on;
- the differentiator's measured settling time per channel: the last time the estimate of the output
  or of its first derivative is farther than ``tol`` from the plant's true value (0 if never); inf
  when it never stays within ``tol`` (under measurement noise, say), reported as "n/a" with the
  estimation error's floor (its largest value after ``t_from``) beside it;
- max |theta|, |phi|.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sspmaster.timeseries import TimeSeries

from .core.channels import CHANNELS as _CHANNELS

#: each output with the plant state that is its rate (psi's rate is not a state: none)
CHANNELS = tuple((c.name, c.rate) for c in _CHANNELS)


def _col(ts: TimeSeries, *names):
    for n in names:
        if n in ts:
            return ts[n]
    return None


@dataclass
class RunMetrics:
    rms: dict[str, float] = field(default_factory=dict)
    max_error: dict[str, float] = field(default_factory=dict)
    settling: dict[str, float] = field(default_factory=dict)
    t_max: float | None = None
    max_theta: float | None = None
    max_phi: float | None = None
    t_from: float = 0.0
    floor: dict[str, float] = field(default_factory=dict)  # largest estimation error after t_from
    tol: float = 1e-3
    t_end: float | None = None  # the last time seen
    tracked: bool = False  # whether the run recorded the position and its reference

    def settling_text(self, ch: str) -> str:
        """The settling time of ``ch`` as a person reads it: a time, or n/a with the error's floor."""
        ts = self.settling[ch]
        if not self.settles(ch):
            floor = self.floor.get(ch)
            where = f"its floor after {self.t_from:.3g} s is {floor:.2e}" if floor is not None else "to the end"
            return f"n/a: the estimation error does not stay below {self.tol:g} ({where})"
        verdict = "" if self.t_max is None else ("  within T_max" if ts <= self.t_max else "  > T_max")
        return f"{ts:.3f} s{verdict}"

    def settles(self, ch: str) -> bool:
        """Whether a settling time means something: the error stays within ``tol`` after ``t_from``
        (under noise it may dip below the tolerance at the last sample and still not settle)."""
        return self.settling[ch] != float("inf") and self.floor.get(ch, 0.0) <= self.tol

    def lines(self) -> list[str]:
        out = []
        if self.rms:
            out.append(f"tracking error after t = {self.t_from:.3g} s (RMS / max):")
            out += [f"  {ch:>3}: {self.rms[ch]:.3e} / {self.max_error[ch]:.3e}" for ch in self.rms]
        elif self.tracked and self.t_end is not None:
            out.append(
                f"tracking error: not measured: the run ends at t = {self.t_end:.3g} s, before its window starts "
                f"(T_max + 5 s = {self.t_from:.3g} s)"
            )
        if self.settling:
            tm = f"{self.t_max:.3f} s" if self.t_max is not None else "n/a"
            out.append(f"differentiator settling time (|error| < {self.tol:g} on value and rate) vs T_max = {tm}:")
            out += [f"  {ch:>3}: {self.settling_text(ch)}" for ch in self.settling]
        if self.max_theta is not None:
            out.append(
                f"max |theta| = {np.degrees(self.max_theta):.3f} deg, max |phi| = {np.degrees(self.max_phi):.3f} deg"
            )
        return out


def settling_time(t: np.ndarray, err: np.ndarray, tol: float) -> float:
    """Last time |err| > tol (t[0] if it never is); inf if still above tol at the end."""
    bad = np.nonzero(~(np.abs(err) <= tol))[0]
    if len(bad) == 0:
        return float(t[0])
    if bad[-1] == len(t) - 1:
        return float("inf")
    return float(t[bad[-1] + 1])


class MetricsAccumulator:
    """``RunMetrics`` from a run seen block by block (memory flat in run length); ``run_metrics`` is
    the one-block case.  The window start ``t_from`` is fixed by the first block: T_max + 5 s by
    default (T_max is an output computed from parameters, constant over a run)."""

    def __init__(self, t_from: float | None = None, tol: float = 1e-3) -> None:
        self.t_from, self.tol = t_from, tol
        self.t_max: float | None = None
        self.sq: dict[str, float] = {}
        self.n: dict[str, int] = {}
        self.peak: dict[str, float] = {}
        self.first_t: float | None = None
        self.last_bad_next: dict[str, float | None] = {}  # time of the sample after the last bad one
        self.ends_bad: dict[str, bool] = {}
        self.floor: dict[str, float] = {}
        self.max_theta = self.max_phi = None
        # not in a checkpoint's state: the first block after a resume sets them again
        self.last_t: float | None = None
        self.tracked = False

    def update(self, ts: TimeSeries) -> None:
        t = ts.time
        if not len(t):
            return
        t_max_col = _col(ts, "differentiator.T_max")
        if t_max_col is not None:
            self.t_max = float(t_max_col[-1])
        if self.first_t is None:
            self.first_t = float(t[0])
            if self.t_from is None:
                self.t_from = (self.t_max or 0.0) + 5.0
        self.last_t = float(t[-1])
        sel = t >= self.t_from
        for ch, rate in CHANNELS:
            y, ref = _col(ts, f"plant.{ch}"), _col(ts, f"reference.{ch}_d")
            self.tracked = self.tracked or (y is not None and ref is not None)
            if y is not None and ref is not None and np.any(sel):
                e = (y - ref)[sel]
                with np.errstate(over="ignore"):  # a diverged run's error squares to inf: an infinite RMS
                    self.sq[ch] = self.sq.get(ch, 0.0) + float(np.sum(e**2))
                self.n[ch] = self.n.get(ch, 0) + len(e)
                self.peak[ch] = max(self.peak.get(ch, 0.0), float(np.max(np.abs(e))))
            est = _col(ts, f"differentiator.{ch}_hat")
            if est is not None and y is not None:
                err = np.abs(est - y)
                dest, dtrue = _col(ts, f"differentiator.d{ch}_hat"), _col(ts, f"plant.{rate}") if rate else None
                if dest is not None and dtrue is not None:
                    err = np.maximum(err, np.abs(dest - dtrue))
                if np.any(sel):
                    self.floor[ch] = max(self.floor.get(ch, 0.0), float(np.max(err[sel])))
                bad = np.nonzero(~(err <= self.tol))[0]
                self.last_bad_next.setdefault(ch, None)
                if len(bad):
                    last = bad[-1]
                    self.ends_bad[ch] = last == len(t) - 1
                    self.last_bad_next[ch] = None if self.ends_bad[ch] else float(t[last + 1])
                elif self.ends_bad.get(ch):  # the previous block ended bad; this one starts good
                    self.ends_bad[ch] = False
                    self.last_bad_next[ch] = float(t[0])
        th, ph = _col(ts, "plant.theta"), _col(ts, "plant.phi")
        if th is not None and ph is not None:
            self.max_theta = max(self.max_theta or 0.0, float(np.max(np.abs(th))))
            self.max_phi = max(self.max_phi or 0.0, float(np.max(np.abs(ph))))

    #: the running state (plain data): a checkpoint carries it, so that a resumed run's figures are
    #: the whole run's (``sspmaster.checkpoint``)
    _STATE = (
        "t_from", "tol", "t_max", "sq", "n", "peak", "first_t", "last_bad_next", "ends_bad", "floor",
        "max_theta", "max_phi",
    )  # fmt: skip

    def state(self) -> dict:
        return {k: _plain(getattr(self, k)) for k in self._STATE}

    def restore(self, state: dict) -> None:
        """Become the accumulator whose ``state()`` this is; a ``ValueError`` names what does not fit."""
        if not isinstance(state, dict) or set(state) != set(self._STATE):
            raise ValueError(f"a metrics state holds the fields {list(self._STATE)}")
        for key in ("sq", "n", "peak", "last_bad_next", "ends_bad", "floor"):
            if not isinstance(state[key], dict):
                raise ValueError(f"the metrics state's {key!r} is not a mapping")
        for key in ("t_from", "tol", "t_max", "first_t", "max_theta", "max_phi"):
            if state[key] is not None and type(state[key]) not in (int, float):
                raise ValueError(f"the metrics state's {key!r} is not a number")
        for key in self._STATE:
            value = state[key]
            setattr(self, key, dict(value) if isinstance(value, dict) else value)

    def result(self) -> RunMetrics:
        t_from = self.t_from if self.t_from is not None else 0.0
        m = RunMetrics(t_max=self.t_max, t_from=t_from, floor=dict(self.floor), tol=self.tol)
        m.t_end, m.tracked = self.last_t, self.tracked
        for ch, _ in CHANNELS:
            if ch in self.n:
                m.rms[ch] = float(np.sqrt(self.sq[ch] / self.n[ch]))
                m.max_error[ch] = self.peak[ch]
            if ch in self.last_bad_next:
                if self.ends_bad.get(ch):
                    m.settling[ch] = float("inf")
                else:
                    nxt = self.last_bad_next[ch]
                    m.settling[ch] = self.first_t if nxt is None else nxt
        m.max_theta, m.max_phi = self.max_theta, self.max_phi
        return m


def _plain(value):
    """``value`` with numpy's scalars as Python's (a metrics state goes into JSON)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value.item() if isinstance(value, np.generic) else value


def run_metrics(ts: TimeSeries, t_from: float | None = None, tol: float = 1e-3) -> RunMetrics:
    """The figures of merit of a whole run (``MetricsAccumulator`` over one block)."""
    acc = MetricsAccumulator(t_from, tol)
    acc.update(ts)
    return acc.result()
