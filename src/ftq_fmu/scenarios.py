"""The paper's experiments (Sec. 5) as named scenarios, their figures (Figs. 4-13) and a report.

Every scenario runs through the real FMUs and master:

| scenario      | runs                                                                 | figures        |
|---------------|----------------------------------------------------------------------|----------------|
| fl_vs_pid     | ``system.ssp`` and ``ssp/system_pid.ssp``                             | fig04          |
| estimation    | ``system.ssp`` (initial errors 1 m on X, Y, 0.1 rad on psi; T_max 2.65 s) | fig05, 06, 07 |
| noise         | ``ssp/system_noise.ssp`` (noise 0.001 on the differentiator's inputs) | fig08 ... fig12 |
| impulse       | ``system.ssp --scenario ssp/scenarios/impulse.toml``                  | fig13          |
| sensitivity   | a sweep of ``system.ssp`` over the step h and the differentiator sub-steps | sensitivity |

``ftq-figures --out DIR`` runs them all and writes ``DIR/figNN.png`` (and ``.pdf``) and
``DIR/report.md``.  ``build_all`` returns, for each figure, the arrays it plotted, so tests can
compare them with the runs' results.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .metrics import run_metrics
from .systems import REPO, SSP_DIR

CH = ("X", "Y", "Z", "psi")
IMPULSE = SSP_DIR / "scenarios" / "impulse.toml"
IMPULSE_WINDOW = (15.0, 15.1)
RECOVERY_S = 8.0  # the impulse scenario must be back below 1e-2 within this many seconds


@dataclass
class Run:
    name: str
    ssp: Path
    stop: float
    scenario: Path | None = None
    result: object = None
    wall: float = 0.0


@dataclass
class Figure:
    name: str
    title: str
    lines: dict = field(default_factory=dict)  # panel -> label -> (x, y): exactly what was plotted
    path: Path | None = None


def runs() -> list[Run]:
    return [
        Run("fl", REPO / "system.ssp", 40.0),
        Run("pid", SSP_DIR / "system_pid.ssp", 40.0),
        Run("noise", SSP_DIR / "system_noise.ssp", 40.0),
        Run("impulse", REPO / "system.ssp", 30.0, IMPULSE),
    ]


def err(ts, ch):
    return ts[f"plant.{ch}"] - ts[f"reference.{ch}_d"]


def est_err(ts, ch):
    return ts[f"differentiator.{ch}_hat"] - ts[f"plant.{ch}"]


def figures(res: dict) -> list[Figure]:
    fl, pid, noise, imp = (res[k].result.results for k in ("fl", "pid", "noise", "impulse"))
    t = fl.time
    figs = []
    f = Figure("fig04", "Fig. 4: tracking error, FL controller vs hierarchical PID")
    for ch in CH:
        f.lines[f"e_{ch}"] = {"FL": (t, err(fl, ch)), "PID": (pid.time, err(pid, ch))}
    figs.append(f)
    f = Figure("fig05", "Fig. 5: estimation errors (first 5 s), mu = 0.02, alpha = 40, T_max = 2.65 s")
    zoom = t <= 5.0
    for ch in CH:
        f.lines[f"{ch}_hat - {ch}"] = {"error": (t[zoom], est_err(fl, ch)[zoom])}
    figs.append(f)
    f = Figure("fig06", "Fig. 6: closed-loop outputs and references")
    for ch in CH:
        f.lines[ch] = {ch: (t, fl[f"plant.{ch}"]), f"{ch}_d": (t, fl[f"reference.{ch}_d"])}
    figs.append(f)
    f = Figure("fig07", "Fig. 7: pitch and roll")
    f.lines["attitude [rad]"] = {"theta": (t, fl["plant.theta"]), "phi": (t, fl["plant.phi"])}
    figs.append(f)
    tn = noise.time
    f = Figure("fig08", "Fig. 8: estimation errors with measurement noise 0.001")
    for ch in CH:
        f.lines[f"{ch}_hat - {ch}"] = {"error": (tn, est_err(noise, ch))}
    figs.append(f)
    for name, chans in (("fig09", ("X", "Y")), ("fig10", ("Z", "psi"))):
        f = Figure(name, f"Fig. {name[-2:].lstrip('0')}: {' and '.join(chans)} with measurement noise 0.001")
        for ch in chans:
            f.lines[ch] = {ch: (tn, noise[f"plant.{ch}"]), f"{ch}_d": (tn, noise[f"reference.{ch}_d"])}
        figs.append(f)
    f = Figure("fig11", "Fig. 11: tracking errors with measurement noise 0.001")
    for ch in CH:
        f.lines[f"e_{ch}"] = {"error": (tn, err(noise, ch))}
    figs.append(f)
    f = Figure("fig12", "Fig. 12: pitch and roll with measurement noise 0.001")
    f.lines["attitude [rad]"] = {"theta": (tn, noise["plant.theta"]), "phi": (tn, noise["plant.phi"])}
    figs.append(f)
    ti = imp.time
    f = Figure("fig13", f"Fig. 13: impulsive perturbation during [{IMPULSE_WINDOW[0]}, {IMPULSE_WINDOW[1]}) s")
    for ch in CH:
        f.lines[f"e_{ch}"] = {"error": (ti, err(imp, ch))}
    figs.append(f)
    return figs


def draw(fig: Figure, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(fig.lines)
    cols = 2 if n > 1 else 1
    rows = math.ceil(n / cols)
    mfig, axes = plt.subplots(rows, cols, figsize=(6 * cols, 3.2 * rows), squeeze=False)
    for ax, (panel, lines) in zip(axes.flat, fig.lines.items()):
        for label, (x, y) in lines.items():
            ax.plot(x, y, label=label, lw=1.2)
        ax.set(title=panel, xlabel="t [s]")
        if fig.name == "fig05":
            ax.axvline(2.65, color="k", ls=":", lw=1)
        if fig.name == "fig13":
            ax.axvspan(*IMPULSE_WINDOW, color="r", alpha=0.2)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    mfig.suptitle(fig.title)
    mfig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{fig.name}.png"
    mfig.savefig(path, dpi=100)
    mfig.savefig(out / f"{fig.name}.pdf")
    plt.close(mfig)
    fig.path = path
    return path


def sensitivity(out: Path, workers: int = 2):
    """h x differentiator sub-steps on the default system: stable where the run completes and tracks."""
    from .sweep.cli import run_sweep
    from .sweep.spec import SweepSpec

    spec = SweepSpec(base="system.ssp", stop=12.0, root=str(REPO), name="sensitivity", pass_rms=1e-2,
                     parameters={"step": {"values": [0.0005, 0.001, 0.002, 0.004]},
                                 "differentiator.substeps": {"values": [1, 2, 4]}})  # fmt: skip
    store = run_sweep(spec, out / "sensitivity", "process" if workers > 1 else "serial", workers, progress=False)
    rows = store.rows()
    hs = sorted({float(r["step"]) for r in rows})
    ns = sorted({int(float(r["differentiator.substeps"])) for r in rows})
    stable = np.zeros((len(ns), len(hs)))
    for r in rows:
        stable[ns.index(int(float(r["differentiator.substeps"]))), hs.index(float(r["step"]))] = (
            1.0 if r["status"] == "ok" and r["passed"] == "True" else 0.0
        )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mfig, ax = plt.subplots(figsize=(6, 4))
    ax.imshow(stable, origin="lower", cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
    ax.set_xticks(range(len(hs)), [f"{h * 1e3:g}" for h in hs])
    ax.set_yticks(range(len(ns)), [str(n) for n in ns])
    for i in range(len(ns)):
        for j in range(len(hs)):
            ax.text(j, i, "stable" if stable[i, j] else "unstable", ha="center", va="center", fontsize=8)
    ax.set(xlabel="communication step h [ms]", ylabel="differentiator sub-steps",
           title="Sampling-time sensitivity (tuned gains, 12 s, RMS <= 1e-2)")  # fmt: skip
    mfig.tight_layout()
    path = out / "sensitivity.png"
    mfig.savefig(path, dpi=100)
    plt.close(mfig)
    return {"steps": hs, "substeps": ns, "stable": stable, "rows": rows, "path": path}


def scenario_table(name: str, run: Run) -> list[str]:
    m = run_metrics(run.result.results, t_from=10.0)
    lines = [f"### {name} (`{run.ssp.relative_to(REPO)}`" + (f", `--scenario {run.scenario.relative_to(REPO)}`)"
             if run.scenario else ")"), "",  # fmt: skip
             "| channel | RMS error (t > 10 s) | max error (t > 10 s) | settling [s] | T_max [s] |",
             "|---|---|---|---|---|"]  # fmt: skip
    for ch in CH:
        st = m.settling.get(ch)
        tm = f"{m.t_max:.3f}" if m.t_max is not None else "–"
        lines.append(f"| {ch} | {m.rms[ch]:.3e} | {m.max_error[ch]:.3e} | "
                     f"{'–' if st is None else f'{st:.3f}'} | {tm} |")  # fmt: skip
    lines += ["", f"max |θ| = {math.degrees(m.max_theta):.3f}°, max |φ| = {math.degrees(m.max_phi):.3f}°, "
              f"wall time {run.wall:.1f} s", ""]  # fmt: skip
    return lines


def build_all(out: Path, workers: int = 2, progress: bool = True) -> dict:
    """Run every scenario, draw every figure, write the report; return runs, figures, sensitivity."""
    from tqdm import tqdm

    import ftq_fmu

    out = Path(out)
    res = {}
    todo = runs()
    with tqdm(total=len(todo) + 1, desc="scenarios", unit="run", disable=not progress) as bar:
        for r in todo:
            t0 = time.perf_counter()
            r.result = ftq_fmu.run(r.ssp, stop=r.stop, scenario=r.scenario)
            r.wall = time.perf_counter() - t0
            res[r.name] = r
            bar.update(1)
        sens = sensitivity(out, workers)
        bar.update(1)
    figs = figures(res)
    for f in figs:
        draw(f, out)
    report = ["# Reproduction of the paper's Sec. 5", "",
              "Generated by `ftq-figures`; every run goes through the FMUs and the master.", ""]  # fmt: skip
    for name in ("fl", "pid", "noise", "impulse"):
        report += scenario_table({"fl": "FL controller (estimation, Figs. 4-7)", "pid": "PID baseline (Fig. 4)",
                                  "noise": "measurement noise 0.001 (Figs. 8-12)",
                                  "impulse": "impulsive perturbation (Fig. 13)"}[name], res[name])  # fmt: skip
    ok = int(sens["stable"].sum())
    report += [
        "### sampling-time sensitivity",
        "",
        f"{ok} of {sens['stable'].size} (h, sub-steps) combinations stable; see `sensitivity.png`.",
        "",
    ]
    report += [f"![{f.name}]({f.path.name})" for f in figs] + ["![sensitivity](sensitivity.png)", ""]
    (out / "report.md").write_text("\n".join(report))
    return {"runs": res, "figures": {f.name: f for f in figs}, "sensitivity": sens, "report": out / "report.md"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="ftq-figures", description="Run the paper's experiments and draw Figs. 4-13.")
    ap.add_argument("--out", type=Path, default=Path("results/figures"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    from .errors import FtqError

    try:
        done = build_all(a.out, a.workers, progress=not a.quiet)
    except FtqError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    if not a.quiet:
        print(f"report: {done['report']}")
        for f in done["figures"].values():
            print(f"figure: {f.path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
