"""The experiments of the paper's Sec. 5: what each runs (``runs``), its title and the project's criteria."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..systems import NOISE_SET, REPO, SSP_DIR, archive_path

IMPULSE = SSP_DIR / "scenarios" / "impulse.toml"

IMPULSE_WINDOW = (15.0, 15.1)

RECOVERY_S = 8.0  # the impulse experiment must be back below 1e-2 within this many seconds

CRITERION = 1e-2  # the project's criterion: max tracking error after 10 s below this, on every channel

ALPHAS = (2.0, 4.0, 6.0, 8.0, 9.0, 10.0, 15.0, 20.0, 40.0)  # the robustness map's alpha axis

AMPLITUDES = (0.0, 1e-5, 1e-4, 1e-3)  # and its noise axis

NOISE_NOTE = (
    "Why not alpha = 40 with noise: the certificate holds at every alpha (L_j scales as alpha^j), but the "
    "noise that reaches the estimates grows with the gains. At alpha = 40 the acceleration estimates the "
    "state reconstruction needs (sin theta, sin phi from X'', Y'' over zeta) carry so much noise that the "
    "arcsin argument leaves (-1, 1) and the controller stops (run noise_alpha40 below: its exit status, "
    "stop time and the RMS of the X'' estimate). The noise experiment uses the largest alpha that passes at "
    "noise 0.001 on the robustness map (its figures below)."
)


@dataclass
class Run:
    name: str
    ssp: Path
    stop: float
    scenario: Path | None = None
    parameter_set: str | None = None  # the SSD's parameter sets of this name (default: the first)
    parameters: dict = field(default_factory=dict)
    step: float | None = None  # the communication step [s] (default: the SSD's)
    algorithm: str = "jacobi"  # the coupling: "jacobi" (inputs one step late) or "gauss-seidel"
    result: object = None  # the RunResult; for a failed run, a namespace holding the partial results
    wall: float = 0.0
    status: str = "ok"
    error: str = ""
    metrics: object = None  # run_metrics after 10 s, computed once when the run ends

    def command(self) -> str:
        cmd = f"python master/run.py {repo_relative(self.ssp)} --stop {self.stop:g}"
        if self.parameter_set:
            cmd += f" --parameter-set {self.parameter_set}"
        if self.scenario:
            cmd += f" --scenario {repo_relative(self.scenario)}"
        if self.step is not None:
            cmd += f" --step {self.step:g}"
        if self.algorithm != "jacobi":
            cmd += f" --algorithm {self.algorithm}"
        return cmd + "".join(f" --set {k}={v!r}" for k, v in self.parameters.items())


def repo_relative(p: Path) -> str:
    try:
        return str(Path(p).resolve().relative_to(REPO))
    except (TypeError, ValueError):
        return str(p)


def runs() -> list[Run]:
    from ..studies import tuned_parameters

    return [
        Run("fl", archive_path("system"), 40.0),
        Run("fl_true", archive_path("system_true"), 40.0),
        Run("pid", archive_path("system_pid"), 40.0),
        Run("noise", archive_path("system"), 40.0, parameter_set=NOISE_SET),
        Run(
            "noise_alpha40",
            archive_path("system"),
            40.0,
            parameter_set=NOISE_SET,
            parameters=tuned_parameters(0.02, 40.0),
        ),
        Run("impulse", archive_path("system"), 30.0, IMPULSE),
        Run("impulse_true", archive_path("system_true"), 30.0, IMPULSE),
    ]


TITLES = {
    "fl": "FL controller (estimation, Figs. 4-7)",
    "fl_true": "FL controller on the true state (Fig. 4)",
    "pid": "PID baseline (Fig. 4)",
    "noise": "measurement noise 0.001, certified gains at alpha = {noise_alpha:g} (Figs. 8-12)",
    "noise_alpha40": "measurement noise 0.001, certified gains at alpha = 40 (evidence: it cannot meet the criterion)",
    "impulse": "impulsive perturbation (Fig. 13)",
    "impulse_true": "impulsive perturbation, true state (Fig. 13)",
}
