"""The paper's claims that its own figures do not test, as experiments of ``ftq-figures``.

Each runs through the FMUs with the certified gains, against the PID baseline (whose gains follow a
stated rule, ``core.pid.pole_matched_gains``):

- ``offset``: convergence from a tracking offset.  The plant starts 1 m off on X, Y, Z and 0.3 rad
  on psi, the estimates exact (so no hover hold).  Runs: FL on the estimates, FL on the true
  state, PID, and FL with its poles at FAST_POLE (a tuning that still spends less than the PID).
  Each run's effort (``effort``: peak tilt, peak thrust deviation, control energy) stands beside
  its times.
- ``pairing``: tracking, like with like.  FL and PID each on the true state (the paper's Sec. 5.1)
  and each on the differentiator's estimates (``ssp/system_pid_est.ssp``: the PID's position,
  yaw and their rates from the differentiator, its attitude and body rates measured), under the
  Jacobi coupling (every FMU sees its inputs one step late) and Gauss-Seidel (in order, no lag).
- ``tilt``: a fast lateral move, D m on X and on Y in 3 s (the paper's smoothstep, from t = 3 s,
  after T_max), which tilts the quadrotor far beyond the small-angle zone.  Runs: D = 6 m with FL,
  FL on the true state and PID; D = 20, 40, 80 m with FL on the estimates and on the true state
  (where the reconstruction's singularity stops it).

- ``output_hold`` (``output_hold_runs``, ``output_hold_claim``): the
  paper's suggestion of an output-based controller on [0, T_max] (Sec. 4.1).  From the same offsets,
  the differentiator at its default initial estimates (so the hold lasts until T_max): the open-loop
  hover hold (``system.ssp``) against the controller's ``hold_mode = "pd"``, a PD on the measured
  outputs (``ssp/system_output_hold.ssp``).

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
FAST_POLE = -3.2  # rad/s: FL's outer-loop poles in the faster tuning of the offset claim
PAIRINGS = {  # run -> (system, what the controller sees)
    "fl": ("system", "FL, estimates"),
    "fl_true": ("system_true", "FL, true state"),
    "pid": ("system_pid", "PID, true state"),
    "pid_est": ("system_pid_est", "PID, estimates"),
}
COUPLINGS = {"jacobi": "", "gauss-seidel": "_gs"}  # the master's algorithm -> the run name's suffix
T_FROM = 10.0  # s: tracking and smoothness are measured from here (after every transient)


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


def fast_gains() -> dict:
    """The FL controller's K1..K6 with every outer-loop pole at FAST_POLE, as ``--set`` parameters."""
    from .core.controller import FLGains

    gains = FLGains.from_poles((FAST_POLE,) * 4, (FAST_POLE,) * 2).K
    return {f"controller.K[{i}]": k for i, k in enumerate(gains, 1)}


def runs(Run, archive_path) -> list:
    """The claims' runs as ``experiments.Run`` objects (the class and the archive finder passed in); the
    Jacobi runs of the pairing are the experiments' own (fl, fl_true, pid) but pid_est."""
    fast = {**offset_parameters(True), **fast_gains()}
    out = [
        Run("offset_fl", archive_path("system"), 20.0, parameters=offset_parameters(True)),
        Run("offset_fl_fast", archive_path("system"), 20.0, parameters=fast),
        Run("offset_fl_true", archive_path("system_true"), 20.0, parameters=offset_parameters(False)),
        Run("offset_pid", archive_path("system_pid"), 20.0, parameters=offset_parameters(False)),
        Run("tilt6_pid", archive_path("system_pid"), 12.0, parameters=tilt_parameters(6.0)),
    ]
    for d in TILT_DISTANCES:
        out.append(Run(f"tilt{d:g}_fl", archive_path("system"), 12.0, parameters=tilt_parameters(d)))
        out.append(Run(f"tilt{d:g}_fl_true", archive_path("system_true"), 12.0, parameters=tilt_parameters(d)))
    out.append(Run("pid_est", archive_path("system_pid_est"), 40.0))
    for name, (system, _) in PAIRINGS.items():
        out.append(Run(f"{name}_gs", archive_path(system), 40.0, algorithm="gauss-seidel"))
    return out + output_hold_runs(Run, archive_path) + disturbance_runs(Run, archive_path)


@dataclass
class Effort:
    """What a controller spent on a run: the peak tilt of the thrust axis [deg], the peak deviation of
    the thrust u1 from its final (hover) value [N], the peak of |u2|, |u3|, |u4| [N], and the control
    energy, the integral of (u1 - u1_final)^2 + u2^2 + u3^2 + u4^2 [N^2 s]."""

    tilt_deg: float
    thrust_deviation: float
    peak_moment_force: float
    energy: float

    def at_most(self, other: Effort) -> bool:
        """No more of any kind of effort than ``other``."""
        return all(a <= b for a, b in zip(vars(self).values(), vars(other).values()))


def effort(ts) -> Effort:
    """The ``Effort`` of a run from its recorded plant attitude and controller outputs."""
    du1 = ts["controller.u1"] - ts["controller.u1"][-1]
    moments = [ts[f"controller.u{i}"] for i in (2, 3, 4)]
    power = du1**2 + sum(u**2 for u in moments)
    return Effort(
        float(np.max(tilt_deg(ts))),
        float(np.max(np.abs(du1))),
        float(max(np.max(np.abs(u)) for u in moments)),
        float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(ts.time))),
    )


def smoothness(ts, t_from: float = T_FROM) -> dict[str, float]:
    """Per control input u1..u4: the RMS of du/dt [N/s] from ``t_from`` (finite differences of the
    recorded samples), the smaller the smoother."""
    after = ts.time >= t_from
    t = ts.time[after]
    return {
        f"u{i}": float(np.sqrt(np.mean((np.diff(ts[f"controller.u{i}"][after]) / np.diff(t)) ** 2)))
        for i in range(1, 5)
    }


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
    tilt, e = tilt_deg(ts), position_error(ts)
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
        note=f"converged: |error| < {CONVERGED:.0%} of the offset from then on; FL on the estimates and on the "
        "true state coincide (the estimates start exact)",
    )
    for ch in CH:
        f.ylabels[f"e_{ch}"] = f"{ch} - {ch}_d [{'rad' if ch == 'psi' else 'm'}]"
        f.lines[f"e_{ch}"] = {
            label: (res[name].result.results.time, _err(res[name].result.results, ch))
            for name, label in (
                ("offset_fl", "FL (differentiator)"),
                ("offset_fl_true", "FL (true state)"),
                ("offset_pid", "PID"),
                ("offset_fl_fast", f"FL, poles at {FAST_POLE:g}"),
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
        label = (
            name.removeprefix("tilt")
            .replace("_fl_true", " m FL true")
            .replace("_fl", " m FL")
            .replace("_pid", " m PID")
        )
        tilt_panel[label] = (ts.time, tilt_deg(ts))
        err_panel[label] = (ts.time, position_error(ts))
    g.panel("tilt of the thrust axis", "tilt [deg]", tilt_panel)
    g.panel("position error", "|position error| [m]", err_panel)
    g.log_panels = ("position error",)
    return [f, g, output_hold_figure(res, Figure), disturbance_figure(res, Figure)]


def disturbance_figure(res: dict, Figure):
    """claim_disturbance: the tracking errors without, with a constant and with a slowly varying disturbance."""
    f = Figure(
        "claim_disturbance",
        "Persistent bounded disturbances (Sec. 3.2.2, Cor. 4.1): tracking errors of the FL loop on the estimates",
        note="constant: ssp/scenarios/constant_disturbance.toml from 5 s; slowly varying: ssp/system_disturbance.ssp "
        "(the FtqDisturbance block, ssp/parameters/disturbance_slow.ssv)",
        log_panels=("position error", "yaw error"),
    )
    runs = {name.removeprefix("disturbance_"): res[name].result.results for name in DISTURBANCE_CASES}
    f.panel(
        "position error",
        "|position error| [m]",
        {k: (ts.time, position_error(ts)) for k, ts in runs.items()},
    )
    f.panel("yaw error", "|psi - psi_d| [rad]", {k: (ts.time, np.abs(_err(ts, "psi"))) for k, ts in runs.items()})
    return f


def output_hold_figure(res: dict, Figure):
    """claim_output_hold: the open-loop hold against the PD hold from the same offsets."""
    f = Figure(
        "claim_output_hold",
        "The convergence phase [0, T_max]: open-loop hover hold vs a PD on the measured outputs (Sec. 4.1), "
        "from 1 m on X, Y, Z and 0.3 rad on psi, the estimates not exact",
        log_panels=("position error", "yaw error"),
    )
    runs = {label: res[name].result.results for name, label in OUTPUT_HOLDS.items()}
    f.vlines = {"T_max": hold_end(runs["PD hold"])}
    f.panel(
        "position error",
        "|position error| [m]",
        {k: (ts.time, position_error(ts)) for k, ts in runs.items()},
    )
    f.panel("yaw error", "|psi - psi_d| [rad]", {k: (ts.time, np.abs(_err(ts, "psi"))) for k, ts in runs.items()})
    tilt = {k: (ts.time, tilt_deg(ts)) for k, ts in runs.items()}
    f.panel("tilt of the thrust axis", "tilt [deg]", tilt)
    f.panel("thrust", "u1 [N]", {k: (ts.time, ts["controller.u1"]) for k, ts in runs.items()})
    return f


def _err(ts, ch):
    return ts[f"plant.{ch}"] - ts[f"reference.{ch}_d"]


def tilt_deg(ts):
    """The tilt of the thrust axis from the vertical over time [deg]: acos(cos theta cos phi)."""
    return np.degrees(np.arccos(np.clip(np.cos(ts["plant.theta"]) * np.cos(ts["plant.phi"]), -1.0, 1.0)))


def position_error(ts):
    """The norm of the X, Y, Z tracking error over time [m]."""
    return np.sqrt(sum(_err(ts, c) ** 2 for c in POSITIONS))


def _split_verdict(better: list[str], worse: list[str]) -> str:
    """ "supported", "contradicted", or which channels support and which contradict."""
    if not worse:
        return "supported"
    if not better:
        return "contradicted"
    return f"supported on {', '.join(better)}; contradicted on {', '.join(worse)}"


def _effort_text(e: Effort) -> str:
    return f"tilt {e.tilt_deg:.1f} deg, thrust {e.thrust_deviation:.2f} N, energy {e.energy:.3g} N^2 s"


def convergence_claim(res: dict) -> dict:
    """FL converges faster than the PID: time to 2 % of an offset per channel, and the effort it took.
    The PID's attitude loop is placed at -8 rad/s, FL's poles at -2: at those tunings the verdict depends
    on the tuning, so FL at FAST_POLE (still no more effort than the PID) is compared too."""
    names = ("offset_fl", "offset_fl_true", "offset_pid", "offset_fl_fast")
    conv = {k: convergence_times(res[k].result.results) for k in names}
    spent = {k: effort(res[k].result.results) for k in names}
    fl, pid, fast = conv["offset_fl"], conv["offset_pid"], conv["offset_fl_fast"]
    faster = [ch for ch in CH if fl[ch] < pid[ch]]
    fast_wins = all(fast[ch] < pid[ch] for ch in CH) and spent["offset_fl_fast"].at_most(spent["offset_pid"])
    if len(faster) == len(CH):
        verdict = "supported"
    elif fast_wins:
        verdict = (
            "depends on the tuning: with its poles at -2 FL is slower than the PID on "
            f"{', '.join(ch for ch in CH if ch not in faster)} at far less effort; with its poles at "
            f"{FAST_POLE:g} it is faster on every channel and still spends less"
        )
    else:
        verdict = _split_verdict(faster, [ch for ch in CH if ch not in faster])

    def times(c):
        return ", ".join(f"{ch} {c[ch]:.2f}" for ch in CH)

    return {
        "claim": "the FL controller converges faster than the PID (Sec. 5.1, Fig. 4)",
        "verdict": verdict,
        "numbers": f"time to 2 % of a 1 m / 0.3 rad offset [s], and the effort: FL (poles -2) {times(fl)} "
        f"({_effort_text(spent['offset_fl'])}); PID (outer loops -2, attitude -8) {times(pid)} "
        f"({_effort_text(spent['offset_pid'])}); FL (poles {FAST_POLE:g}) {times(fast)} "
        f"({_effort_text(spent['offset_fl_fast'])})",
        "data": {"times": conv, "effort": {k: vars(v) for k, v in spent.items()}},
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


def sampling_claim(sensitivity: dict, study: dict | None) -> dict:
    """The observer's sensitivity to the sampling time (and mu): the sensitivity grid through the FMUs
    (h up to 4 ms), and the sampling study (``experiments.sampling``: h to 100 ms, mu, both holds and
    both integrators); the verdict names the scheme and the range."""
    cells, stable = sensitivity["stable"].size, int(sensitivity["stable"].sum())
    rho = float(np.max(sensitivity["radius"]))
    numbers = (
        f"{stable} of {cells} (scheme, sub-steps, h up to 4 ms) cells track through the FMUs, largest spectral "
        f"radius of the one-step map {rho:.5f}"
    )
    data = {"stable": stable, "cells": cells, "max_radius": rho}
    if study is None:
        verdict = "not supported up to h = 4 ms" if stable == cells else "supported"
        return {"claim": SAMPLING, "verdict": verdict, "numbers": numbers, "data": data}
    from .experiments.sampling import HOLD_NAMES

    up_to = study["stable_up_to"]
    certified = up_to[("first", "implicit_euler", 1)]
    worst = {k: v for k, v in up_to.items() if k != ("first", "implicit_euler", 1)}
    ms = lambda h: "none of the steps" if h is None else f"{h * 1e3:g} ms"  # noqa: E731
    mus = ", ".join(f"{m:g}" for m in study["mus"])
    ramp = [h for (hold, _, _), h in worst.items() if hold == "first"]
    flat = [h for (hold, m, n), h in worst.items() if hold == "zero" and (m, n) != ("implicit_euler", 1)]
    rms = np.asarray(study["fmu_rms"], dtype=float)
    both = np.all(np.isfinite(rms), axis=0)
    spread = float(np.max(np.ptp(rms[:, both], axis=0) / np.min(rms[:, both], axis=0))) if both.any() else math.nan
    verdict = (
        f"depends on the scheme and the step: the certified scheme (implicit Euler, one sub-step) is stable at "
        f"every mu tried ({mus}) up to h = {ms(certified)} linearised and tracks through the FMUs up to "
        f"{ms(study['fmus_track_up_to'])}; RK4 and sub-steps lose stability from "
        f"{ms(min((h for h in ramp if h is not None), default=None))}, the flat input hold with sub-steps or RK4 "
        f"{'at every step tried' if all(h is None for h in flat) else 'sooner'}; mu changes the tracking RMS by at "
        f"most {spread:.1%} where every mu tracks"
    )
    numbers += (
        f"; the linearised loop at alpha = {study['alpha']:g}, mu in {{{mus}}}, is stable up to: certified scheme "
        f"(implicit Euler, 1 sub-step, ramp hold) {ms(certified)}, "
        + ", ".join(f"{m} x{n} {HOLD_NAMES[hold]} {ms(h)}" for (hold, m, n), h in worst.items())
        + f"; through the FMUs the certified scheme tracks at every mu up to {ms(study['fmus_track_up_to'])}"
    )
    data.update({"stable_up_to": {f"{hold} {m} x{n}": h for (hold, m, n), h in up_to.items()}})
    data["fmus_track_up_to"] = study["fmus_track_up_to"]
    return {"claim": SAMPLING, "verdict": verdict, "numbers": numbers, "data": data}


SAMPLING = "the observer is very sensitive to the sampling time and to mu (Sec. 5)"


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


def _paired(res: dict, measure) -> dict:
    """{coupling: {pairing run: measure(its results)}} over PAIRINGS and COUPLINGS."""
    return {
        coupling: {name: measure(res[f"{name}{suffix}"]) for name in PAIRINGS} for coupling, suffix in COUPLINGS.items()
    }


def tracking_claim(res: dict) -> dict:
    """FL tracks better than the PID, like with like: the RMS errors after T_FROM of FL and PID on the
    true state (the paper's comparison, which gives the verdict) and on the same estimates, under both
    couplings; how much of FL's error on the estimates is the Jacobi coupling's one-step lag."""
    rms = _paired(res, lambda run: run.metrics.rms)
    true_better = {c: [ch for ch in CH if r["fl_true"][ch] < r["pid"][ch]] for c, r in rms.items()}
    est_better = {c: [ch for ch in CH if r["fl"][ch] < r["pid_est"][ch]] for c, r in rms.items()}
    both = [ch for ch in CH if all(ch in b for b in true_better.values())]
    verdict = _split_verdict(both, [ch for ch in CH if ch not in both]) + " (true state, as the paper compares)"

    def row(c, a, b):
        return ", ".join(f"{ch} {rms[c][a][ch]:.2e} / {rms[c][b][ch]:.2e}" for ch in CH)

    lag = {ch: 1.0 - rms["gauss-seidel"]["fl"][ch] / rms["jacobi"]["fl"][ch] for ch in CH}
    est = {c: (", ".join(b) or "no channel") for c, b in est_better.items()}
    return {
        "claim": "the FL controller tracks the paper's trajectory better than the PID (Fig. 4)",
        "verdict": verdict,
        "numbers": f"RMS error after {T_FROM:g} s, FL / PID. True state: Jacobi {row('jacobi', 'fl_true', 'pid')}; "
        f"Gauss-Seidel {row('gauss-seidel', 'fl_true', 'pid')}. Both on the estimates: Jacobi "
        f"{row('jacobi', 'fl', 'pid_est')} (FL better on {est['jacobi']}); Gauss-Seidel "
        f"{row('gauss-seidel', 'fl', 'pid_est')} (FL better on {est['gauss-seidel']}). Of FL's error on the "
        "estimates under Jacobi, the coupling's one-step lag is "
        + ", ".join(f"{ch} {lag[ch]:.0%}" for ch in CH)
        + " (what Gauss-Seidel removes)",
        "data": {"rms": rms, "lag_share": lag},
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


def smoothness_claim(res: dict) -> dict:
    """The paper's remark that FL's trajectory is smoother (Sec. 5.1, of Fig. 4): the RMS of du/dt of each
    control input, FL against the PID, over the whole convergence from the offset (true state; FL also at
    FAST_POLE) and on the paper's trajectory after T_FROM (true state and estimates)."""
    converging = {name: smoothness(res[name].result.results, 0.0) for name in ("offset_fl_true", "offset_pid")}
    converging["offset_fl_fast"] = smoothness(res["offset_fl_fast"].result.results, 0.0)
    tracking = {name: smoothness(res[name].result.results) for name in PAIRINGS}
    inputs = list(tracking["fl"])
    smoother = [u for u in inputs if converging["offset_fl_true"][u] < converging["offset_pid"][u]]

    def row(table, a, b):
        return ", ".join(f"{u} {table[a][u]:.3g} / {table[b][u]:.3g}" for u in inputs)

    return {
        "claim": "the FL trajectory is smoother than the PID's (Sec. 5.1)",
        "verdict": _split_verdict(smoother, [u for u in inputs if u not in smoother]) + " (converging from the offset)",
        "numbers": "RMS of du/dt [N/s], FL / PID (the paper gives no measure; this one is the project's). "
        f"Converging from the offset: {row(converging, 'offset_fl_true', 'offset_pid')}; FL at poles "
        f"{FAST_POLE:g} / PID {row(converging, 'offset_fl_fast', 'offset_pid')}. On the trajectory after "
        f"{T_FROM:g} s, where the reference's own motion sets du/dt: true state {row(tracking, 'fl_true', 'pid')}; "
        f"estimates {row(tracking, 'fl', 'pid_est')}",
        "data": {"converging": converging, "tracking": tracking},
    }


#: the disturbance claim's runs (``disturbance_runs``): name -> (system, scenario file or None)
DISTURBANCE_CASES = {
    "disturbance_none": ("system", None),  # the undisturbed loop: the floor of the measured errors
    "disturbance_constant": ("system", "constant_disturbance.toml"),
    "disturbance_slow": ("system_disturbance", None),  # ssp/parameters/disturbance_slow.ssv
}
DISTURBANCE_STOP = 40.0
PRACTICAL = 0.05  # m / rad: the "acceptable neighbourhood" of practical tracking (the paper gives no number)


def disturbance_runs(Run, archive_path) -> list:
    """The runs of ``disturbance_claim``, 40 s each: the undisturbed loop (the error floor), a constant
    disturbance (``ssp/scenarios/constant_disturbance.toml`` on system.ssp) and the slowly varying one
    (``ssp/system_disturbance.ssp``, the FtqDisturbance block)."""
    from .paths import SSP_DIR

    return [
        Run(name, archive_path(system), DISTURBANCE_STOP, SSP_DIR / "scenarios" / scenario if scenario else None)
        for name, (system, scenario) in DISTURBANCE_CASES.items()
    ]


def disturbance_sizes(name: str) -> tuple[dict, float]:
    """({axis: (sup|d|, sup|d'|, sup|d''|)}, t_on) of a disturbance case, from its own description: the
    scenario's constant overrides (starting at their start), or the block's parameter set
    (``core.disturbance``: |b| + |a|, (2 pi f)^k |a|)."""
    import tomllib

    from .core.disturbance import VARIABLES as DISTURBANCE
    from .core.disturbance import Disturbance
    from .core.plant import DISTURBANCE_NAMES
    from .paths import SSP_DIR

    system, scenario = DISTURBANCE_CASES[name]
    sizes = {n: (0.0, 0.0, 0.0) for n in DISTURBANCE_NAMES}
    if scenario:
        entries = tomllib.loads((SSP_DIR / "scenarios" / scenario).read_text())["override"]
        for e in entries:
            sizes[e["target"].split(".", 1)[1]] = (abs(float(e["value"])), 0.0, 0.0)
        return sizes, min((float(e.get("start", 0.0)) for e in entries), default=0.0)
    if system != "system_disturbance":
        return sizes, math.inf
    from sspmaster.ssp.reader import read_ssv

    from .fmu.declaration import core_parameters

    path = SSP_DIR / "parameters" / "disturbance_slow.ssv"
    d = Disturbance.from_parameters(core_parameters(DISTURBANCE, {p.name: p.value for p in read_ssv(path, str(path))}))
    bounds = [d.derivative_bound(k) for k in range(3)]
    return {n: tuple(b[i] for b in bounds) for i, n in enumerate(DISTURBANCE_NAMES)}, d.t_on


def disturbance_errors(ts, name: str, gains, t_max: float, mass: float) -> dict:
    """Per channel: the measured estimation errors after T_max (orders 0..m-1), the linear part's bound
    (``disturbance_bound.bound``) with the measured top-row input, and that input's sup."""
    from . import disturbance_bound as db
    from .core.channels import BY_NAME

    sizes, t_on = disturbance_sizes(name)
    switches = (t_on,) if math.isfinite(t_on) else ()
    out = {}
    for i, ch in enumerate(CH, 1):
        channel = BY_NAME[ch]
        m = channel.order
        estimates = [channel.names("_hat", k)[k] for k in range(m)]
        measured = db.estimation_errors(ts, ch, estimates, t_max, switches)
        top = db.top_input(ts, ch, m, f"controller.v{i}", t_max, switches)
        axis = db.FORCE_OF[ch]
        force, rate, accel = sizes[axis] if axis else (0.0, 0.0, 0.0)
        # y^(m) - v measured is w + F''/m: sup|w| <= it + sup|F''| / m
        bound = db.bound(gains.L4 if m == 4 else gains.L2, force, rate, top + accel / mass, mass)
        out[ch] = {"measured": measured, "bound": bound, "top_input": top}
    return out


def disturbance_claim(res: dict) -> dict:
    """Under persistent bounded disturbances the estimation error stays bounded after T_max (ISS, Cor. 4.1)
    and the quadrotor practically tracks (Sec. 3.2.2).  Criterion: in each disturbed run, every estimate's
    error after T_max is at most the linear part's bound (``disturbance_bound``) plus the floor the
    undisturbed run shows at that estimate (the observer's and the differences' discretisation at 1 ms,
    which no continuous-time bound holds); the run ends, and each tracking error after the disturbance
    starts stays below PRACTICAL and is no larger over the last 10 s than before (bounded, not growing)."""
    from .core.params import QuadrotorParams
    from .systems import tuned_differentiator

    gains, _ = tuned_differentiator()
    mass = QuadrotorParams().m
    base = res["disturbance_none"].result.results
    t_max = float(base["differentiator.T_max"][-1])
    floor = {ch: v["measured"] for ch, v in disturbance_errors(base, "disturbance_none", gains, t_max, mass).items()}
    data, failures, texts = {}, [], []
    for name in ("disturbance_constant", "disturbance_slow"):
        run = res[name]
        ts = run.result.results
        _, t_on = disturbance_sizes(name)
        errors = disturbance_errors(ts, name, gains, t_max, mass)
        t = ts.time
        after, last = t >= t_on, t >= t[-1] - 10.0
        tracking = {ch: float(np.max(np.abs(_err(ts, ch))[after])) for ch in CH}
        earlier = {ch: float(np.max(np.abs(_err(ts, ch))[after & ~last])) for ch in CH}
        final = {ch: float(np.max(np.abs(_err(ts, ch))[last])) for ch in CH}
        for ch, e in errors.items():
            e["within"] = [m <= b + f for m, b, f in zip(e["measured"], e["bound"], floor[ch])]
            if not all(e["within"]):
                failures.append(f"{name} {ch} orders {[k for k, w in enumerate(e['within']) if not w]}")
        practical = run.status == "ok" and all(tracking[ch] < PRACTICAL and final[ch] <= earlier[ch] for ch in CH)
        if not practical:
            failures.append(f"{name} tracking")
        data[name] = {"errors": errors, "tracking": tracking, "tracking_last_10s": final, "practical": practical}
        est = "; ".join(
            f"{ch} " + ", ".join(f"{m:.2e}/{b:.2e}" for m, b in zip(e["measured"], e["bound"]))
            for ch, e in errors.items()
        )
        texts.append(
            f"{name.removeprefix('disturbance_')}: estimation error after T_max, measured/bound per order, {est}; "
            "max tracking error after the disturbance starts " + ", ".join(f"{ch} {tracking[ch]:.2e}" for ch in CH)
        )
    data["floor"] = floor
    return {
        "claim": "under persistent bounded disturbances the estimation error stays bounded after T_max (ISS, "
        "Cor. 4.1) and the quadrotor practically tracks the trajectory (Sec. 3.2.2)",
        "verdict": "supported" if not failures else "contradicted on " + ", ".join(failures),
        "numbers": ". ".join(texts)
        + f" (bound: the linear part's L1 gain x sup|d| and x the measured top-row input, plus the undisturbed "
        f"floor; practical: below {PRACTICAL:g} and not growing over the last 10 s)",
        "data": data,
    }


def claims(res: dict, sensitivity: dict | None, study: dict | None = None, impulse_window=(15.0, 15.1)) -> list[dict]:
    """Each claim of the paper with its verdict and the numbers behind it."""
    out = [convergence_claim(res), tilt_claim(res)]
    if sensitivity is not None:
        out.append(sampling_claim(sensitivity, study))
    out += [settling_claim(res), tracking_claim(res), noise_claim(res)]
    if "impulse" in res:
        out.append(impulse_claim(res, impulse_window))
    return [*out, smoothness_claim(res), output_hold_claim(res), disturbance_claim(res)]


OUTPUT_HOLDS = {"output_hold_open": "open-loop hold", "output_hold_pd": "PD hold"}  # run -> what holds


def output_hold_runs(Run, archive_path) -> list:
    """The two holds from the same offsets (the estimates not exact: the hold lasts until T_max): the
    open-loop hover hold (``system``) and the PD on the measured outputs (``system_output_hold``)."""
    p = offset_parameters(False)
    return [
        Run("output_hold_open", archive_path("system"), 20.0, parameters=dict(p)),
        Run("output_hold_pd", archive_path("system_output_hold"), 20.0, parameters=dict(p)),
    ]


def hold_end(ts) -> float:
    """When the controller's hold ended: the first sample at which ``controller.holding`` reads 0."""
    done = np.nonzero(ts["controller.holding"] < 0.5)[0]
    return float(ts.time[done[0]]) if len(done) else math.inf


def errors_at(ts, t: float) -> dict[str, float]:
    """|error| per channel at the sample nearest t, and the position error's norm (``position``)."""
    k = int(np.argmin(np.abs(ts.time - t)))
    out = {ch: float(abs(_err(ts, ch)[k])) for ch in CH}
    out["position"] = float(math.sqrt(sum(out[c] ** 2 for c in POSITIONS)))
    return out


def output_hold_claim(res: dict) -> dict:
    """The paper's suggestion (Sec. 4.1): an output-based controller on [0, T_max] instead of the open-loop
    hold.  Measured for both holds from the same offsets: the error at T_max, the peak tilt, the time
    to 2 % of the offset per channel.  Supported if the PD hold ends with the smaller error, converges
    on every channel and no later than the open-loop hold on any."""
    measured = {}
    for name in OUTPUT_HOLDS:
        run = res[name]
        ts = run.result.results
        t_end = hold_end(ts)
        measured[name] = {
            "status": run.status if run.status == "ok" else run.error,
            "t_max": t_end,
            "error_at_t_max": errors_at(ts, t_end) if math.isfinite(t_end) else {},
            "tilt_deg": effort(ts).tilt_deg,
            "times": convergence_times(ts),
        }
    o, d = measured["output_hold_open"], measured["output_hold_pd"]
    ok = o["status"] == "ok" and d["status"] == "ok"
    smaller = ok and d["error_at_t_max"]["position"] < o["error_at_t_max"]["position"]
    sooner = [ch for ch in CH if d["times"][ch] <= o["times"][ch]]
    if not ok:
        verdict = "contradicted: a run stopped" if d["status"] != "ok" else "not measured: the open-loop run stopped"
    elif smaller and len(sooner) == len(CH) and all(math.isfinite(v) for v in d["times"].values()):
        verdict = "supported"
    elif smaller:
        verdict = "supported on the error at T_max; " + _split_verdict(sooner, [c for c in CH if c not in sooner])
        verdict += " on the time to 2 %"
    else:
        verdict = "contradicted"

    def row(m):
        e, t = m["error_at_t_max"], m["times"]
        return (
            f"error at T_max = {m['t_max']:.3f} s: position {e.get('position', math.nan):.3g} m, psi "
            f"{e.get('psi', math.nan):.3g} rad; peak tilt {m['tilt_deg']:.1f} deg; time to 2 % "
            + ", ".join(f"{ch} {t[ch]:.2f}" for ch in CH)
            + " s"
        )

    return {
        "claim": "an output-based controller can be used during the convergence phase [0, T_max] (Sec. 4.1)",
        "verdict": verdict,
        "numbers": f"from 1 m on X, Y, Z and 0.3 rad on psi, the estimates not exact: open-loop hold: {row(o)}; "
        f"PD on the measured outputs (poles -2, attitude from the controller's model): {row(d)}",
        "data": measured,
    }
