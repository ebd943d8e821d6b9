"""Figures of merit of a quadrotor run, from its named time series (monolithic or co-simulated).

- RMS and max tracking error of X, Y, Z, psi from a given time on;
- the differentiator's measured settling time per channel: the last time the estimate of the output
  or of its first derivative is farther than ``tol`` from the plant's true value (0 if never);
- max |theta|, |phi|.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .timeseries import TimeSeries

CHANNELS = (("X", "Vx"), ("Y", "Vy"), ("Z", "Vz"), ("psi", None))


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

    def lines(self) -> list[str]:
        out = []
        if self.rms:
            out.append(f"tracking error after t = {self.t_from:.3g} s (RMS / max):")
            out += [f"  {ch:>3}: {self.rms[ch]:.3e} / {self.max_error[ch]:.3e}" for ch in self.rms]
        if self.settling:
            tm = f"{self.t_max:.3f} s" if self.t_max is not None else "n/a"
            out.append(f"differentiator settling time (|error| < 1e-3 on value and rate) vs T_max = {tm}:")
            for ch, ts in self.settling.items():
                verdict = "" if self.t_max is None else ("  within T_max" if ts <= self.t_max else "  > T_max")
                out.append(f"  {ch:>3}: {ts:.3f} s{verdict}")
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


def run_metrics(ts: TimeSeries, t_from: float | None = None, tol: float = 1e-3) -> RunMetrics:
    t = ts.time
    t_max_col = _col(ts, "differentiator.T_max")
    t_max = float(t_max_col[-1]) if t_max_col is not None and len(t_max_col) else None
    if t_from is None:
        t_from = (t_max or 0.0) + 5.0
    m = RunMetrics(t_max=t_max, t_from=t_from)
    sel = t >= t_from
    for ch, rate in CHANNELS:
        y, ref = _col(ts, f"plant.{ch}"), _col(ts, f"reference.{ch}_d")
        if y is not None and ref is not None and np.any(sel):
            e = (y - ref)[sel]
            m.rms[ch] = float(np.sqrt(np.mean(e**2)))
            m.max_error[ch] = float(np.max(np.abs(e)))
        est = _col(ts, f"differentiator.{ch}_hat")
        if est is not None and y is not None:
            err = np.abs(est - y)
            dest, dtrue = _col(ts, f"differentiator.d{ch}_hat"), _col(ts, f"plant.{rate}") if rate else None
            if dest is not None and dtrue is not None:
                err = np.maximum(err, np.abs(dest - dtrue))
            m.settling[ch] = settling_time(t, err, tol)
    th, ph = _col(ts, "plant.theta"), _col(ts, "plant.phi")
    if th is not None and ph is not None:
        m.max_theta, m.max_phi = float(np.max(np.abs(th))), float(np.max(np.abs(ph)))
    return m
