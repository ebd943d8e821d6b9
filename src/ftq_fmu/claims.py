"""The paper's claims that its own figures do not test, as experiments of ``ftq-figures``.

Each runs through the FMUs with the certified gains, against the PID baseline (whose gains follow a
stated rule, ``core.pid.pole_matched_gains``):

- ``offset``: convergence from a tracking offset.  The plant starts 1 m off on X, Y, Z and 0.3 rad
  on psi, the estimates exact (so no hover hold).  Runs: FL on the estimates, FL on the true
  state, PID.
- ``tilt``: a fast lateral move, D m on X and on Y in 3 s (the paper's smoothstep, from t = 3 s,
  after T_max), which tilts the quadrotor far beyond the small-angle zone.  Runs: D = 6 m with FL,
  FL on the true state and PID; D = 20, 40, 80 m with FL on the estimates and on the true state
  (where the reconstruction's singularity stops it).

``claims`` states, for each claim of the paper, supported / contradicted / not addressed,
with the numbers measured in the runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .core.channels import CHANNELS
from .core.channels import NAMES as CH

POSITIONS = tuple(c.name for c in CHANNELS if c.unit == "m")
OFFSET = {"X": 1.0, "Y": 1.0, "Z": 1.0, "psi": 0.3}  # the initial tracking error (z down: Z = 1 is 1 m low)
CONVERGED = 0.02  # converged: |error| below 2 % of the initial offset from then on
MOVE_START, MOVE_DURATION = 3.0, 3.0  # the lateral move starts after T_max = 2.65 s
TILT_DISTANCES = (6.0, 20.0, 40.0, 80.0)  # m on X and on Y
SMALL_ANGLE = 30.0  # deg: "beyond the small-angle zone"


def offset_parameters(estimates: bool) -> dict:
    """The plant 1 m / 0.3 rad off the reference; with ``estimates``, the differentiator starts exact."""
    p = {f"plant.{ch}0": v for ch, v in OFFSET.items()}
    if estimates:
        from .core.differentiator import ESTIMATE_NAMES

        p.update({f"differentiator.{n}0": 0.0 for n in ESTIMATE_NAMES})
        p.update({f"differentiator.{ch}_hat0": v for ch, v in OFFSET.items()})
        p["controller.hold_for_convergence"] = False  # exact estimates: nothing to wait for
    return p


def tilt_parameters(distance: float) -> dict:
    """The paper's smoothstep, ``distance`` m on X and Y in MOVE_DURATION s from MOVE_START, Z and psi held."""
    return {
        "reference.X_end": distance,
        "reference.Y_end": distance,
        "reference.Z_end": 0.0,
        "reference.psi_end": 0.0,
        "reference.duration": MOVE_DURATION,
        "reference.t_begin": MOVE_START,
    }


def runs(Run, archive_path) -> list:
    """The claim scenarios as ``experiments.Run`` objects (the class and the archive finder passed in)."""
    out = [
        Run("offset_fl", archive_path("system"), 20.0, parameters=offset_parameters(True)),
        Run("offset_fl_true", archive_path("system_true"), 20.0, parameters=offset_parameters(False)),
        Run("offset_pid", archive_path("system_pid"), 20.0, parameters=offset_parameters(False)),
        Run("tilt6_pid", archive_path("system_pid"), 12.0, parameters=tilt_parameters(6.0)),
    ]
    for d in TILT_DISTANCES:
        out.append(Run(f"tilt{d:g}_fl", archive_path("system"), 12.0, parameters=tilt_parameters(d)))
        out.append(Run(f"tilt{d:g}_fl_true", archive_path("system_true"), 12.0, parameters=tilt_parameters(d)))
    return out


def convergence_times(ts) -> dict[str, float]:
    """Per channel: the time after which |error| stays below CONVERGED x its initial offset."""
    t = ts.time
    out = {}
    for ch, e0 in OFFSET.items():
        e = np.abs(ts[f"plant.{ch}"] - ts[f"reference.{ch}_d"])
        bad = np.nonzero(~(e <= CONVERGED * e0))[0]
        if not len(bad):
            out[ch] = float(t[0])
        else:
            out[ch] = float(t[bad[-1] + 1]) if bad[-1] + 1 < len(t) else math.inf
    return out


@dataclass
class TiltMetrics:
    tilt_deg: float  # max angle of the thrust axis from the vertical, acos(cos theta cos phi)
    max_angle_deg: float  # max of |theta|, |phi|
    max_position_error: float  # after the move starts [m]
    end_time: float
    status: str


def tilt_metrics(run) -> TiltMetrics:
    ts = run.result.results
    t = ts.time
    th, ph = ts["plant.theta"], ts["plant.phi"]
    tilt = np.degrees(np.arccos(np.clip(np.cos(th) * np.cos(ph), -1.0, 1.0)))
    e = np.sqrt(sum((ts[f"plant.{c}"] - ts[f"reference.{c}_d"]) ** 2 for c in POSITIONS))
    sel = t >= MOVE_START
    return TiltMetrics(
        float(np.max(tilt)),
        float(np.degrees(max(np.max(np.abs(th)), np.max(np.abs(ph))))),
        float(np.max(e[sel])) if np.any(sel) else math.nan,
        float(t[-1]),
        run.status if run.status == "ok" else run.error,
    )


def figures(res: dict, Figure) -> list:
    """claim_offset and claim_tilt (``experiments.Figure``): what each run did."""
    f = Figure(
        "claim_offset",
        "Convergence from a tracking offset (1 m on X, Y, Z, 0.3 rad on psi; estimates exact): FL vs PID",
        note=f"converged: |error| < {CONVERGED:.0%} of the offset from then on",
    )
    for ch in CH:
        f.ylabels[f"e_{ch}"] = f"{ch} - {ch}_d [{'rad' if ch == 'psi' else 'm'}]"
        f.lines[f"e_{ch}"] = {
            label: (res[name].result.results.time, _err(res[name].result.results, ch))
            for name, label in (
                ("offset_fl", "FL (differentiator)"),
                ("offset_fl_true", "FL (true state)"),
                ("offset_pid", "PID"),
            )
        }
    g = Figure(
        "claim_tilt",
        f"A lateral move of D m on X and Y in {MOVE_DURATION:g} s: tilt and position error, FL vs PID "
        "(commanded attitude clamped at 20 deg)",
    )
    tilt_panel, err_panel = {}, {}
    for name in [n for n in res if n.startswith("tilt")]:
        ts = res[name].result.results
        th, ph = ts["plant.theta"], ts["plant.phi"]
        label = (
            name.removeprefix("tilt")
            .replace("_fl_true", " m FL true")
            .replace("_fl", " m FL")
            .replace("_pid", " m PID")
        )
        tilt_panel[label] = (ts.time, np.degrees(np.arccos(np.clip(np.cos(th) * np.cos(ph), -1, 1))))
        err_panel[label] = (
            ts.time,
            np.sqrt(sum((ts[f"plant.{c}"] - ts[f"reference.{c}_d"]) ** 2 for c in POSITIONS)),
        )
    g.panel("tilt of the thrust axis", "tilt [deg]", tilt_panel)
    g.panel("position error", "|position error| [m]", err_panel)
    g.log_panels = ("position error",)
    return [f, g]


def _err(ts, ch):
    return ts[f"plant.{ch}"] - ts[f"reference.{ch}_d"]


def _split_verdict(better: list[str], worse: list[str]) -> str:
    """ "supported", "contradicted", or which channels support and which contradict."""
    if not worse:
        return "supported"
    if not better:
        return "contradicted"
    return f"supported on {', '.join(better)}; contradicted on {', '.join(worse)}"


def convergence_claim(res: dict) -> dict:
    """FL converges faster than the PID: time to 2 % of an offset, per channel."""
    conv = {k: convergence_times(res[k].result.results) for k in ("offset_fl", "offset_fl_true", "offset_pid")}
    fl, pid = conv["offset_fl"], conv["offset_pid"]
    conv_text = ", ".join(f"{ch} {fl[ch]:.2f} vs {pid[ch]:.2f} s" for ch in CH)
    return {
        "claim": "the FL controller converges faster than the PID (Sec. 5.1, Fig. 4)",
        "verdict": _split_verdict([ch for ch in CH if fl[ch] < pid[ch]], [ch for ch in CH if fl[ch] >= pid[ch]]),
        "numbers": f"convergence to 2 % of a 1 m / 0.3 rad offset, FL vs PID (poles at -2 for both): {conv_text}",
        "data": conv,
    }


def tilt_claim(res: dict) -> dict:
    """No small-angle limitation: the lateral moves, FL against the PID."""
    tilts = {n: tilt_metrics(res[n]) for n in res if n.startswith("tilt")}
    t6, p6 = tilts["tilt6_fl"], tilts["tilt6_pid"]
    ok = [d for d in TILT_DISTANCES if tilts[f"tilt{d:g}_fl"].status == "ok"]
    fail = [d for d in TILT_DISTANCES if d not in ok]
    last_ok = tilts[f"tilt{max(ok):g}_fl"] if ok else None
    limit = (
        f"; the reconstruction's singularity stops FL on the estimates at D = {fail[0]:g} m "
        f"(tilt {tilts[f'tilt{fail[0]:g}_fl'].tilt_deg:.0f} deg at t = {tilts[f'tilt{fail[0]:g}_fl'].end_time:.2f} s), "
        f"FL on the true state reaches {tilts[f'tilt{fail[0]:g}_fl_true'].tilt_deg:.0f} deg"
        if fail
        else ""
    )
    beyond = t6.tilt_deg > SMALL_ANGLE and t6.status == "ok" and t6.max_position_error < 0.1 * p6.max_position_error
    return {
        "claim": "no small-angle limitation: pitch and roll may leave the small-angle zone (Sec. 5.2, Fig. 7)",
        "verdict": "supported" if beyond else "contradicted",
        "numbers": (
            f"D = 6 m: FL tilts {t6.tilt_deg:.1f} deg (|theta|, |phi| up to {t6.max_angle_deg:.1f}) with a "
            f"position error of {t6.max_position_error:.3g} m; the PID, whose planner clamps the commanded "
            f"roll and pitch at 20 deg, lags by {p6.max_position_error:.3g} m. FL on the estimates tracks up to "
            f"D = {max(ok):g} m "
            f"({last_ok.tilt_deg:.0f} deg, error {last_ok.max_position_error:.3g} m){limit}"
            if last_ok
            else "FL did not complete any move"
        ),
        "data": {k: vars(v) for k, v in tilts.items()},
    }


def sampling_claim(sensitivity: dict) -> dict:
    """The observer's sensitivity to the sampling time: the sensitivity grid's cells."""
    cells, stable = sensitivity["stable"].size, int(sensitivity["stable"].sum())
    rho = float(np.max(sensitivity["radius"]))
    return {
        "claim": "the observer is very sensitive to the sampling time (Sec. 4.1)",
        "verdict": "not supported" if stable == cells else "supported",
        "numbers": f"{stable} of {cells} (scheme, sub-steps, h up to 4 ms) cells track, largest spectral "
        f"radius of the one-step map {rho:.5f}, once the sub-steps see the ramp between samples",
        "data": {"stable": stable, "cells": cells, "max_radius": rho},
    }


def settling_claim(res: dict) -> dict:
    """The estimates converge within T_max."""
    est = res["fl"].metrics
    within = [ch for ch in CH if est.settles(ch) and est.settling[ch] <= est.t_max]
    return {
        "claim": "the differentiator's estimates converge within the fixed time T_max (Theorem 4.1, Fig. 5)",
        "verdict": "supported" if len(within) == len(CH) else "contradicted",
        "numbers": "settling to 1e-3 on value and rate: "
        + ", ".join(f"{ch} {est.settling[ch]:.3f} s" for ch in CH)
        + f" against T_max = {est.t_max:.2f} s, from 1 m on X, Y and 0.1 rad on psi",
        "data": {"settling": est.settling, "t_max": est.t_max},
    }


def tracking_claim(res: dict) -> dict:
    """FL tracks better than the PID: the RMS errors after 10 s."""
    track = {k: res[k].metrics for k in ("fl", "fl_true", "pid")}
    better = [ch for ch in CH if track["fl"].rms[ch] < track["pid"].rms[ch]]
    return {
        "claim": "the FL controller tracks the paper's trajectory better than the PID (Fig. 4)",
        "verdict": _split_verdict(better, [ch for ch in CH if ch not in better]),
        "numbers": "RMS error after 10 s, FL on the estimates / FL on the true state / PID: "
        + ", ".join(
            f"{ch} {track['fl'].rms[ch]:.2e} / {track['fl_true'].rms[ch]:.2e} / {track['pid'].rms[ch]:.2e}" for ch in CH
        ),
        "data": {k: m.rms for k, m in track.items()},
    }


def noise_claim(res: dict) -> dict:
    """Tracking under measurement noise."""
    worst = max(res["noise"].metrics.max_error.values())
    status40 = res["noise_alpha40"].status
    return {
        "claim": "tracking is kept under measurement noise of 0.001 (Figs. 8-12)",
        "verdict": ("supported at a lower alpha" if worst < 1e-2 else "contradicted")
        + ("; at alpha = 40 the run stops" if status40 != "ok" else ""),
        "numbers": f"max tracking error after 10 s {worst:.2e} (criterion 1e-2) with gains certified at the "
        f"robustness map's alpha; at alpha = 40: {status40}",
        "data": {"max_error": res["noise"].metrics.max_error, "alpha40_status": status40},
    }


def impulse_claim(res: dict, impulse_window) -> dict:
    """Recovery from the impulsive perturbation."""
    ts = res["impulse"].result.results
    worst = np.max(np.abs(np.array([_err(ts, ch) for ch in CH])), axis=0)
    after = ts.time >= impulse_window[1]
    over = np.nonzero(after & (worst > 1e-2))[0]
    back = float(ts.time[over[-1] + 1] - impulse_window[1]) if len(over) and over[-1] + 1 < len(ts.time) else 0.0
    peak = float(np.max(worst[after])) if np.any(after) else math.nan
    return {
        "claim": "the closed loop recovers from an impulsive perturbation (Fig. 13)",
        "verdict": "supported" if len(over) == 0 or over[-1] + 1 < len(ts.time) else "contradicted",
        "numbers": f"peak tracking error {peak:.3g} after the kick, back below 1e-2 {back:.2f} s after it ends",
        "data": {"peak": peak, "recovery_s": back},
    }


SMOOTHNESS = {
    "claim": "the FL trajectory is smoother than the PID's (Sec. 5.1)",
    "verdict": "not addressed",
    "numbers": "the paper gives no measure of smoothness; not tested here",
    "data": None,
}


def claims(res: dict, sensitivity: dict | None, impulse_window=(15.0, 15.1)) -> list[dict]:
    """Each claim of the paper with its verdict and the numbers behind it."""
    out = [convergence_claim(res), tilt_claim(res)]
    if sensitivity is not None:
        out.append(sampling_claim(sensitivity))
    out += [settling_claim(res), tracking_claim(res), noise_claim(res)]
    if "impulse" in res:
        out.append(impulse_claim(res, impulse_window))
    return [*out, dict(SMOOTHNESS)]


def report_lines(items: list[dict]) -> list[str]:
    lines = ["### the paper's claims", "", "| claim | verdict | measured |", "|---|---|---|"]
    lines += [f"| {c['claim']} | {c['verdict']} | {c['numbers']} |" for c in items]
    return [*lines, ""]
