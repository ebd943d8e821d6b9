"""Issue 24, item 1 and 2: where a co-simulation step of ``system.ssp`` goes, measured in one run.

The step is split into parts, each measured as a stepping time (initialisation excluded, best of
``--repeat``), on the same system, SSD connections and 1 ms grid:

- **bridge** (the floor): a null system of the same topology, four pythonfmu FMUs with the same
  Real inputs and outputs and no math (``performance.build_null_system``);
- **adapter**: the null system built with the project's ``BlockSlave`` (the same variable tables,
  start values and checks, a ``step`` that does nothing), minus the bridge; per FMU and step;
- **math**: the four blocks' core numerics with no FMI at all: the monolithic loop
  (``closed_loop.simulate``, estimated state, the certified gains, the co-simulation's coupling);
- **ours**: the real system, with the master's native step (``sspmaster/stepper.py``) and, for
  comparison, with its Python step (``native=False``);
- the rest: ours - (bridge + adapter + math): the master and the slaves' own glue.

Targets (the issue's): the adapter <= 2 us per FMU and step over the bridge; ours <= 1.15 x
(bridge + math).

``--profile`` also samples the real co-simulation with ``py-spy record --native`` (C and Python
frames; ``pip install py-spy``) and prints each part's share of the samples of the stepping loop,
and the leaf frames that cost most in each: the tool's evidence for the split.
"""

from __future__ import annotations

import argparse
import collections
import re
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
import zipfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from performance import build_null_system  # noqa: E402

NULL_ADAPTER = '''
"""No math: the real {name}'s variable table over BlockSlave, a step that does nothing."""

from ftq_fmu.core.{core} import VARIABLES
from ftq_fmu.fmu.slave_base import BlockSlave


class {cls}(BlockSlave):
    variables = VARIABLES

    def step(self, t, h):
        pass
'''


def build_null_adapter_system(ssp: Path, dest: Path) -> Path:
    """``ssp`` with every FMU replaced by a BlockSlave with its table and no math (same file names)."""
    from ftq_fmu.fmu.catalog import SPECS

    work = dest / "null_adapter"
    slaves = work / "slaves"
    slaves.mkdir(parents=True)
    with zipfile.ZipFile(ssp) as zf:
        zf.extractall(work / "ssp")
    fmus = sorted((work / "ssp" / "resources").glob("*.fmu"))
    for fmu in fmus:
        spec = SPECS[fmu.stem]
        block = spec.script.removeprefix("ftq_").removesuffix("_slave.py")
        cls = f"FtqNullAdapter{fmu.stem.removeprefix('Ftq')}"
        text = NULL_ADAPTER.format(name=fmu.stem, core=spec.core, cls=cls)
        (slaves / f"ftq_nulladapter{block}_slave.py").write_text(text)
    code = textwrap.dedent(f"""
        from pathlib import Path
        from ftq_fmu.fmu.catalog import find_specs
        from ftq_fmu.fmu.model_description import finish
        from ftq_fmu.fmu.toolchain import python_runtime
        from ftq_fmu.fmu.vendoring import package
        for spec in find_specs(Path({str(slaves)!r})).values():
            finish(package(spec, Path({str(work)!r}), "null-adapter", python_runtime()), {{}}, None, spec.name)
    """)
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)  # the builder imports the slave
    for fmu in fmus:
        (work / f"FtqNullAdapter{fmu.stem.removeprefix('Ftq')}.fmu").replace(fmu)
    return work / "ssp"


def stepping(path, stop: float, repeat: int = 1, **algorithm) -> tuple[float, object]:
    """(best wall time per step of the co-simulation loop of ``path`` up to ``stop``, initialisation
    excluded; the algorithm of the last run)."""
    from sspmaster.algorithm import JacobiAlgorithm
    from sspmaster.execution import Execution
    from sspmaster.run import open_model

    best, alg = float("inf"), None
    for _ in range(repeat):
        with open_model(path) as system:
            alg = JacobiAlgorithm(**algorithm)
            with Execution(system, stop=stop, algorithm=alg) as ex:
                ex.run()  # no observers: the loop and the algorithm's steps
                best = min(best, ex.stepping_time / ex.n_steps)
    return best, alg


def math_per_step(stop: float, repeat: int) -> float:
    """The monolithic loop's time per step (the blocks' numerics, no FMI), s."""
    from ftq_fmu.closed_loop import LoopConfig, simulate
    from ftq_fmu.systems import tuned_differentiator

    gains, method = tuned_differentiator()
    cfg = LoopConfig(t_end=stop, diff_gains=gains, diff_method=method)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        simulate(cfg)
        best = min(best, time.perf_counter() - t0)
    return best / cfg.n_steps


# -- the profile ------------------------------------------------------------------------------------
PARTS = ("math", "adapter", "bridge", "master", "ctypes")
_FMU_PY = re.compile(r"\((ftqcore\w*/|ftq\w*_slave\.py|pythonfmu\w*/)")


def classify(stack: str) -> str:
    """The part of the step a sampled stack (root first, ';'-separated) is in: inside an FMU, its
    innermost Python frame decides (the core: math; the rest: the adapter); in the FMU's binary with
    no Python frame of the FMU below: the bridge; ctypes' and libffi's frames: ctypes; else the master."""
    frames = stack.split(";")
    inside = [f for f in frames if _FMU_PY.search(f)]
    if inside:
        return "math" if "/core/" in inside[-1] else "adapter"
    if any(".pythonfmu" in f for f in frames):
        return "bridge"
    if any(k in f for f in frames for k in ("_ctypes", "callproc", "ffi_call", "libffi")):
        return "ctypes"
    return "master"


def profile(ssp: Path, stop: float, out: Path) -> tuple[collections.Counter, dict]:
    """Sample the real co-simulation's stepping with ``py-spy --native``: samples per part, top leaves."""
    script = out / "step.py"
    script.write_text(
        textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})
        from split import stepping
        stepping({str(ssp)!r}, {stop!r}, 1)
    """)
    )
    raw = out / "raw.txt"
    cmd = ["py-spy", "record", "--native", "-r", "500", "-f", "raw", "-o", str(raw), "--", sys.executable, str(script)]
    subprocess.run(cmd, check=True, capture_output=True)
    parts: collections.Counter = collections.Counter()
    leaves: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for line in raw.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        if "JacobiAlgorithm.do_step" not in stack:
            continue  # start-up, initialisation, shut-down
        part = classify(stack)
        parts[part] += int(n)
        leaves[part][stack.split(";")[-1][:90]] += int(n)
    return parts, leaves


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stop", type=float, default=10.0, help="simulated time of each stepping, s")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="also sample the real system with py-spy --native")
    a = ap.parse_args()
    from ftq_fmu.systems import build_system

    ssp = build_system("system")
    with tempfile.TemporaryDirectory() as tmp:
        bridge_ssp = build_null_system(ssp, Path(tmp))
        adapter_ssp = build_null_adapter_system(ssp, Path(tmp))
        bridge = stepping(bridge_ssp, a.stop, a.repeat)[0] * 1e6
        adapter = stepping(adapter_ssp, a.stop, a.repeat)[0] * 1e6 - bridge
        ours = stepping(ssp, a.stop, a.repeat)[0] * 1e6
        python = stepping(ssp, a.stop, a.repeat, native=False)[0] * 1e6
    math = math_per_step(a.stop, a.repeat) * 1e6
    rest = ours - bridge - adapter - math
    print(f"stepping of system.ssp, {a.stop:g} s at 1 ms, best of {a.repeat}, us per step:")
    print(f"  bridge (null system, 4 pythonfmu FMUs)     {bridge:7.1f}")
    print(f"  adapter (BlockSlave over the bridge)       {adapter:7.1f}  = {adapter / 4:5.2f} per FMU (target <= 2)")
    print(f"  math (monolithic loop, no FMI)             {math:7.1f}")
    print(f"  rest (master, slaves' glue)                {rest:7.1f}")
    print(f"  ours, native step                          {ours:7.1f}")
    print(f"  ours, Python step                          {python:7.1f}  (native / Python: {ours / python:4.2f})")
    limit = bridge + math
    print(f"ours / (bridge + math) = {ours / limit:4.2f} (target <= 1.15)")
    if a.profile:
        if shutil.which("py-spy") is None:
            sys.exit("--profile needs py-spy (pip install py-spy)")
        with tempfile.TemporaryDirectory() as tmp:
            parts, leaves = profile(ssp, a.stop, Path(tmp))
        total = sum(parts.values())
        print(f"py-spy --native, {total} samples in the stepping loop:")
        for part in PARTS:
            share = parts[part] / total
            top = ", ".join(f"{leaf} {m / total:.1%}" for leaf, m in leaves[part].most_common(3))
            print(f"  {part:8s} {share:6.1%}  ~{share * ours:6.1f} us/step   {top}")


if __name__ == "__main__":
    main()
