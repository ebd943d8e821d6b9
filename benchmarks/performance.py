"""Issue 14's figures, each measured in this run and printed against its target.

1. **Floor.** A null system with the topology of ``system.ssp``: four pythonfmu FMUs with the same
   Real inputs and outputs (names included, so the SSD's connections are the same) and no math,
   with the adapter's list-indexed get/set.  Our system's stepping time as a ratio to it
   (target <= 1.5).
2. **Differentiator step** with the certified gains, per channel (target <= 3 us).
3. **Core loop**: ``closed_loop.simulate``, true state, 40 s at 1 ms, per step (target <= 25 us).
4. **Whole run**: ``python master/run.py system.ssp`` (FMUs built) in wall time (target <= 2.5 s),
   and as ratios to the monolithic loop (estimated state, same coupling) and to the floor.
5. **Recording**: the main job with its default recording against no recording (target <= 10 %
   of the run), and the CSV's size.

Every figure is the best of ``--repeat`` runs; the machine is shared, so ratios measured in one
run are what to compare.
"""

from __future__ import annotations

import argparse
import contextlib
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

NULL_SLAVE = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class {cls}(Fmi2Slave):
    """No math: {n_in} Real inputs and {n_out} Real outputs, list-indexed get/set."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._x = []
        for name, causality in {variables!r}:
            vr = len(self._x)
            self._x.append(0.0)
            self.register_variable(Real(name, causality=getattr(Fmi2Causality, causality),
                                        variability=Fmi2Variability.continuous,
                                        getter=lambda vr=vr: self._x[vr], setter=lambda v, vr=vr: None))

    def get_real(self, vrs):
        x = self._x
        return [x[i] for i in vrs]

    def set_real(self, vrs, values):
        x = self._x
        for i, v in zip(vrs, values):
            x[i] = v

    def do_step(self, t, h):
        return True
'''


@contextlib.contextmanager
def baseline_tree(rev: str):
    """The repository at git revision ``rev``, checked out into a temporary worktree (removed after):
    what the benchmarks that time a baseline in the same run run it from (``tree / "src"``)."""
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory(prefix="ftq_baseline_") as tmp:
        tree = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(root), "worktree", "add", "-q", "--detach", str(tree), rev], check=True)
        try:
            yield tree
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)], check=False)


def build_null_system(ssp: Path, dest: Path) -> Path:
    """``ssp`` with every FMU replaced by a null FMU of the same Real inputs and outputs."""
    from fmpy import read_model_description
    from lxml import etree

    from sspmaster.ssp.model import NS

    work = dest / "null"
    work.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(ssp) as zf:
        zf.extractall(work / "ssp")
    fmus = sorted((work / "ssp" / "resources").glob("*.fmu"))
    for fmu in fmus:
        md = read_model_description(str(fmu))
        variables = [
            (v.name, v.causality) for v in md.modelVariables if v.type == "Real" and v.causality in ("input", "output")
        ]
        n_in = sum(c == "input" for _, c in variables)
        cls = f"FtqNull{md.coSimulation.modelIdentifier.removeprefix('Ftq')}"
        script = work / f"ftq_null_{cls[7:].lower()}_slave.py"
        script.write_text(NULL_SLAVE.format(cls=cls, n_in=n_in, n_out=len(variables) - n_in, variables=variables))
        code = f"from pythonfmu.builder import FmuBuilder; FmuBuilder.build_FMU({str(script)!r}, dest={str(work)!r})"
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
        built = work / f"{cls}.fmu"
        built.replace(fmu)  # same file name: the SSD's components and connections stay as they are
    ssd = work / "ssp" / "SystemStructure.ssd"
    tree = etree.parse(str(ssd))
    for b in tree.iterfind(".//ssd:ParameterBindings", NS):
        b.getparent().remove(b)
    tree.write(str(ssd), xml_declaration=True, encoding="UTF-8")
    return work / "ssp"


def stepping(path, stop: float, repeat: int, **kw) -> float:
    """Best wall time of the co-simulation loop (initialisation excluded), s."""
    from sspmaster.execution import Execution
    from sspmaster.run import open_model

    best = float("inf")
    for _ in range(repeat):
        with open_model(path) as system:
            ex = Execution(system, stop=stop, **kw)
            ex.initialize()
            t0 = time.perf_counter()
            for k in range(ex.n_steps):
                ex.algorithm.do_step(ex.t0 + k * ex.h)
            best = min(best, time.perf_counter() - t0)
            ex.close()
    return best


def wall(cmd: list[str], repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stop", type=float, default=10.0, help="simulated time of the floor comparison")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    from ftq_fmu.closed_loop import LoopConfig, simulate
    from ftq_fmu.core.differentiator import FixedTimeDifferentiator
    from ftq_fmu.systems import REPO, build_system, tuned_differentiator

    ssp = build_system("system")
    gains, method = tuned_differentiator()
    with tempfile.TemporaryDirectory() as tmp:
        null = build_null_system(ssp, Path(tmp))
        ours = stepping(ssp, a.stop, a.repeat)
        floor = stepping(null, a.stop, a.repeat)
    n = round(a.stop / 1e-3)
    print(
        f"1. floor: null system {floor / n * 1e6:7.1f} us/step, ours {ours / n * 1e6:7.1f} us/step, "
        f"ratio {ours / floor:5.2f} (target <= 1.5)"
    )

    # the differentiator's inputs of a real run (10 s of the default system), replayed
    run10 = LoopConfig(t_end=10.0, diff_gains=gains, diff_method=method)
    res = simulate(run10)
    ys = list(zip(*(res[f"plant.{c}_meas"].tolist() for c in ("X", "Y", "Z", "psi"))))
    vs = list(zip(*(res[f"controller.v{i}"].tolist() for i in range(1, 5))))

    def replay():
        d = FixedTimeDifferentiator(gains, z0=run10.z0, method=method)
        for y, v in zip(ys, vs):
            d.step(y, v, 1e-3)

    per = min(_timed(replay) for _ in range(max(7, a.repeat))) / len(ys) / 4 * 1e6  # short: best of 7
    print(
        f"2. differentiator step (certified gains, {method}, a run's inputs): {per:5.2f} us per channel (target <= 3)"
    )

    cfg = LoopConfig(mode="true", t_end=40.0, h=1e-3)
    best = min(_timed(lambda: simulate(cfg)) for _ in range(a.repeat))
    print(f"3. core loop (true state, 40 s at 1 ms): {best / cfg.n_steps * 1e6:5.1f} us/step (target <= 25)")

    run = [sys.executable, str(REPO / "master" / "run.py"), str(ssp), "-q"]
    with tempfile.TemporaryDirectory() as tmp:
        whole = wall([*run, "-o", f"{tmp}/a.csv"], a.repeat)
    est = LoopConfig(t_end=40.0, diff_gains=gains, diff_method=method)
    mono = min(_timed(lambda: simulate(est)) for _ in range(a.repeat))
    print(
        f"4. whole run: {whole:5.2f} s wall (target <= 2.5); x{whole / mono:4.2f} the monolithic loop "
        f"({mono:4.2f} s), x{whole / (floor * 4.0e4 / n):4.2f} the floor's 40 s stepping"
    )

    import ftq_fmu

    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "run.csv"
        default, bare = [], []
        for _ in range(max(a.repeat, 3)):  # alternating, best of each: the machine is noisy
            default.append(_timed(lambda: ftq_fmu.run(ssp, output=csv, keep_results=False)))
            bare.append(_timed(lambda: ftq_fmu.run(ssp, variables=["plant.X"], decimation=40000, keep_results=False)))
        size = csv.stat().st_size
    cost = min(default) - min(bare)
    print(
        f"5. recording: default columns to CSV {size / 1e6:5.1f} MB, {cost:5.2f} s = {cost / min(default):5.1%} "
        "of the run (target <= 10 %); memory flat: the rows stream to the file"
    )


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
