"""report.md and report.json: one entry per experiment (its configuration, metrics, exit status)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from ..core.channels import NAMES as CH
from ..core.differentiator import GAIN_GROUPS, settling_time_bound
from ..core.differentiator import VARIABLES as DIFFERENTIATOR
from ..fmu.declaration import gain_names
from ..systems import SSP_DIR, noise_alpha
from .figure_data import IMPULSE_NOTE, true_derivative
from .maps import SENSITIVITY_NOTE
from .registry import IMPULSE_WINDOW, NOISE_NOTE, TITLES, Run, repo_relative  # noqa: F401
from .table import claims_table


def _differentiator_config(run: Run, diff: dict | None, plant: dict) -> dict | None:
    """L, L_psi, mu, alpha, T_max, method and initial errors of the run's differentiator (None without one);
    ``diff``, ``plant``: the components' parameter values (``component_values``)."""
    if diff is None:
        return None
    p = dict(diff)
    p.update({k.split(".", 1)[1]: v for k, v in run.parameters.items() if k.startswith("differentiator.")})
    L, L_psi = ([p[n] for n in gain_names(DIFFERENTIATOR, GAIN_GROUPS[m])] for m in (4, 2))
    cfg = {
        "L": L,
        "L_psi": L_psi,
        "mu": p["mu"],
        "alpha": p["alpha"],
        "T_max": settling_time_bound(4, p["mu"], p["alpha"]),
        "method": p.get("method"),
        "initial_errors": {ch: p.get(f"{ch}_hat0", 0.0) - plant.get(f"{ch}0", 0.0) for ch in CH},
    }
    cfg["certificate"] = None
    for path in sorted((SSP_DIR / "parameters").glob("*.m4.cert.json")):
        c = json.loads(path.read_text())
        if np.allclose(c["L"], L, rtol=1e-9, atol=0) and c["alpha"] == p["alpha"]:
            cfg["certificate"] = repo_relative(path)
            break
    return cfg


def component_values(system, name: str) -> dict:
    """A component's parameter values in a run: its FMU's start values, with its bound sets over them."""
    from ..fmu.model_description import read_start_values

    comp = system.components[name]
    return {**read_start_values(comp.fmu_path), **{k: p.value for k, p in comp.parameters.items()}}


def report_entry(run: Run) -> dict:
    """One experiment of report.json."""
    from sspmaster.ssp.reader import load_system, open_package

    ts, m = run.result.results, run.metrics
    with open_package(run.ssp) as root:
        system = load_system(root, parameter_set=run.parameter_set)
        plant = component_values(system, "plant")
        diff = component_values(system, "differentiator") if "differentiator" in system.components else None
    amp = run.parameters.get("plant.noise_amplitude", plant["noise_amplitude"])
    seed = run.parameters.get("plant.noise_seed", plant["noise_seed"])
    fin = lambda v: None if v is None or not math.isfinite(v) else float(v)  # noqa: E731
    return {
        "name": run.name,
        "command": run.command(),
        "algorithm": run.algorithm,
        "differentiator": _differentiator_config(run, diff, plant),
        "noise_amplitude": amp,
        "noise_seed": seed,
        "max_error_after_10s": {ch: fin(m.max_error.get(ch)) for ch in CH},
        "rms_error_after_10s": {ch: fin(m.rms.get(ch)) for ch in CH},
        "settling_s": {ch: fin(m.settling.get(ch)) for ch in CH},
        "estimation_error_floor": {ch: fin(m.floor.get(ch)) for ch in CH},
        "end_time": float(ts.time[-1]) if len(ts.time) else None,
        "exit_status": run.status,
        "error": run.error,
    }


def experiment_table(name: str, run: Run) -> list[str]:
    m = run.metrics
    lines = [
        f"### {name}",
        "",
        f"`{run.command()}`" if not run.parameters else f"`{run.command()[:160]} ...`",
        "",
        "| channel | RMS error (t > 10 s) | max error (t > 10 s) | settling [s] | T_max [s] |",
        "|---|---|---|---|---|",
    ]
    for ch in CH:
        st = m.settling.get(ch)
        tm = f"{m.t_max:.3f}" if m.t_max is not None else "–"
        if st is None:
            settle = "–"
        elif not m.settles(ch):  # under noise the error never stays below the tolerance: say so, with its floor
            settle = f"n/a (error floor {m.floor.get(ch, math.nan):.2e} > {m.tol:g})"
        else:
            settle = f"{st:.3f}"
        lines.append(
            f"| {ch} | {m.rms.get(ch, math.nan):.3e} | {m.max_error.get(ch, math.nan):.3e} | {settle} | {tm} |"
        )
    if m.max_theta is not None:
        lines += ["", f"max |θ| = {math.degrees(m.max_theta):.3f}°, max |φ| = {math.degrees(m.max_phi):.3f}°"]
    lines += [
        "",
        f"exit status: {run.status}{(' - ' + run.error[:300]) if run.error else ''}; wall time {run.wall:.1f} s",
        "",
    ]
    return lines


def _jsonable(value):
    """JSON data: inf and nan as None, numpy numbers as floats."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


@dataclass
class Made:
    """What ``ftq-figures`` made: the runs by name (in the table's order), the figures, the sweeps'
    results, the claims and the evidence of the alpha = 40 noise run."""

    runs: dict
    figures: list
    sensitivity: dict
    sampling: dict
    robustness: dict | None
    claims: list
    evidence: dict
    study: dict | None = None  # the sampling study (``sampling.sampling_study``)


def alpha40_evidence(res: dict) -> dict:
    """Why the noise experiment does not use alpha = 40: where its run ended and how noisy its X'' was."""
    n40 = res["noise_alpha40"].result.results
    acc = n40["differentiator.d2X_hat"] - true_derivative(n40, "X", 2) if len(n40.time) > 2 else np.array([np.nan])
    return {
        "end_time": float(n40.time[-1]) if len(n40.time) else 0.0,
        "status": res["noise_alpha40"].status,
        "rms_d2X_hat_error": float(np.sqrt(np.mean(acc**2))),
    }


def sampling_lines(study: dict) -> list[str]:
    """report.md's section on the sampling study: where each scheme stays stable, and the FMUs."""
    from .sampling import HOLD_NAMES, HOLDS, SCHEMES
    from .sampling import step_text as _ms

    rows = [
        f"| {method} | {n} | {HOLD_NAMES[hold]} | {_ms(study['stable_up_to'][(hold, method, n)])} |"
        for hold in HOLDS
        for method, n in SCHEMES
    ]
    return [
        "### the sampling study",
        "",
        f"h from {_ms(study['steps'][0])} to {_ms(study['steps'][-1])}, mu in "
        f"{', '.join(f'{m:g}' for m in study['mus'])} at alpha = {study['alpha']:g} (certified gains for each mu). "
        "The linearised loop (``ftq_fmu.stability``) is stable at every mu up to:",
        "",
        "| integrator | sub-steps | input hold | stable up to |",
        "|---|---|---|---|",
        *rows,
        "",
        f"Through the FMUs, the certified scheme tracks (largest RMS after 10 s at most 1e-2) at every mu up to "
        f"h = {_ms(study['fmus_track_up_to'])}. See `sampling.png`.",
        "",
    ]


def sampling_data(study: dict) -> dict:
    """report.json's record of the sampling study: every radius with its decay rate, and the FMU runs."""
    from .sampling import decay_rate

    return {
        "steps": list(study["steps"]),
        "mus": list(study["mus"]),
        "alpha": study["alpha"],
        "radius": [
            {
                "hold": hold,
                "method": m,
                "substeps": n,
                "mu": mu,
                "h": h,
                "rho": _jsonable(r),
                "decay_rate": _jsonable(decay_rate(r, h)),
            }
            for (hold, m, n, mu, h), r in study["radius"].items()
        ],
        "stable_up_to": [
            {"hold": hold, "method": m, "substeps": n, "h": h} for (hold, m, n), h in study["stable_up_to"].items()
        ],
        "fmu_largest_rms": [[_jsonable(v) for v in row] for row in study["fmu_rms"]],
        "fmus_track_up_to": study["fmus_track_up_to"],
    }


def report_markdown(made: Made) -> str:
    """report.md: the claims table, a table per experiment, the notes and the figures."""
    res, figs, sens, sampling, rob = made.runs, made.figures, made.sensitivity, made.sampling, made.robustness
    report = [
        "# Reproduction of the paper's Sec. 5",
        "",
        "Generated by `ftq-figures`; every run goes through the FMUs and the master.",
        "",
    ]
    report += ["### the paper's claims", "", claims_table({"claims": made.claims}), ""]
    for name, run in res.items():
        if name in TITLES:
            report += experiment_table(TITLES[name].format(noise_alpha=noise_alpha()), run)
    evidence = made.evidence
    report += [
        "### why the noise experiment does not use alpha = 40",
        "",
        NOISE_NOTE,
        "",
        f"Measured: the alpha = 40 noise run ends at t = {evidence['end_time']:.3f} s "
        f"({evidence['status']}); the RMS error of its X'' estimate is {evidence['rms_d2X_hat_error']:.3g} m/s².",
        "",
    ]
    ok = int(sens["stable"].sum())
    report += [
        "### sampling-time sensitivity",
        "",
        f"{ok} of {sens['stable'].size} (scheme, h, sub-steps) combinations stable; see `sensitivity.png`. "
        + SENSITIVITY_NOTE,
        "",
    ]
    worst = {p: max(sampling["rms"][ch][i] for ch in sampling["rms"]) for i, p in enumerate(sampling["periods"])}
    report += [
        "### the controller's sampling time (multi-rate)",
        "",
        "The FL controller sampled every 1 to 100 ms while the plant and the differentiator step at 1 ms "
        "(`step_size.controller`, a multi-rate co-simulation as libcosim runs it); largest tracking RMS "
        "after the hold: "
        + ", ".join(
            f"{p * 1e3:g} ms: {'failed' if st != 'ok' else f'{worst[p]:.3g}'}"
            for p, st in zip(sampling["periods"], sampling["status"])
        )
        + ". See `controller_sampling.png`.",
        "",
    ]
    if made.study is not None:
        report += sampling_lines(made.study)
    if rob is not None:
        report += [
            "### robustness map (beyond the paper)",
            "",
            "Largest alpha meeting the criterion, by noise amplitude: "
            + ", ".join(f"{a:g}: {b if b is None else f'{b:g}'}" for a, b in rob["largest_passing_alpha"].items())
            + ". See `robustness.png`.",
            "",
        ]
    report += [f"![{f.name}]({f.path.name})" for f in figs] + ["![sensitivity](sensitivity.png)"]
    report += ["![controller sampling](controller_sampling.png)"]
    report += ["![sampling study](sampling.png)"] if made.study is not None else []
    report += ["![robustness](robustness.png)", ""] if rob is not None else [""]
    return "\n".join(report)


def report_data(made: Made) -> dict:
    """report.json: the claims, one entry per experiment, the evidence, the sweeps' figures."""
    res, sampling, rob, evidence = made.runs, made.sampling, made.robustness, made.evidence
    data = {
        "claims": [{k: _jsonable(v) for k, v in c.items()} for c in made.claims],
        "experiments": [report_entry(r) for r in res.values()],
        "noise_alpha40_evidence": evidence,
        "noise_note": NOISE_NOTE,
        "impulse_note": IMPULSE_NOTE,
        "controller_sampling": {
            "periods": sampling["periods"],
            "rms": {ch: [_jsonable(v) for v in vs] for ch, vs in sampling["rms"].items()},
            "status": sampling["status"],
        },
    }
    if made.study is not None:
        data["sampling_study"] = sampling_data(made.study)
    if rob is not None:
        data["robustness"] = {
            "alphas": rob["alphas"],
            "amplitudes": rob["amplitudes"],
            "max_error": [[None if not math.isfinite(v) else v for v in row] for row in rob["worst"]],
            "passed": rob["passed"].tolist(),
            "largest_passing_alpha": {str(k): v for k, v in rob["largest_passing_alpha"].items()},
        }
    return data
