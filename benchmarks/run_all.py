"""Run the benchmarks in one go, within a time budget, and write ``docs/benchmarks.md`` from that run.

    python benchmarks/run_all.py [--out docs/benchmarks.md] [--budget 900] [--baseline REV] [--list]

Each script runs in a process of its own with options chosen so that the whole run fits the budget
on a 2-core machine; its output is captured and shown in the page, with the ratios it measured
against a baseline in the same run (this master / a baseline revision's, two threads / one,
FMI 3.0 / 2.0, self-contained / light, ...).  What cannot run here (a tool missing, no ``--baseline``
given, too slow for the budget) is skipped, and the page says why.  The page is written whole at the
end (a temporary file renamed over the old one), so an interrupted or failed run leaves the old page.
``--list`` prints what would run and what would be skipped, and exits without running anything.

The page names no revision: a ``--baseline`` is shown as ``REV`` wherever it appears.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _has_module(name: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(name) is not None


def _ecos_missing() -> str | None:
    try:
        sys.path.insert(0, str(ROOT / "tests"))
        from ecos_host import ecos_package_dir

        return None if (ecos_package_dir() / "binaries" / "ecos").exists() else "no ecos binary"
    except Exception as exc:  # noqa: BLE001 - any failure means: not here
        return f"ecos not found ({type(exc).__name__})"
    finally:
        sys.path.remove(str(ROOT / "tests"))


@dataclass
class Bench:
    """One script: what it measures, the options of this run, its target, how to read its ratios."""

    name: str
    what: str
    args: list[str]
    estimate: float  # s, measured on the project's 2-core machine with ``args`` (baseline excluded)
    target: str = "–"
    baseline: str = "none"  # "none": takes no baseline; "optional": --baseline adds one; "required"
    baseline_estimate: float = 0.0  # extra s with a baseline
    baseline_args: list[str] = field(default_factory=list)
    no_baseline_args: list[str] = field(default_factory=list)
    reduced: str = ""  # what the quick options leave out of the script's full run
    notes: str = ""
    needs: object = None  # callable -> reason it cannot run here, or None
    skip: str = ""  # always skipped, with this reason


def _needs_cosim() -> str | None:
    missing = [m for m in ("fmpy", "libcosimpy") if not _has_module(m)]
    return f"missing {', '.join(missing)}" if missing else None


def _needs_peers() -> str | None:
    if not _has_module("libcosimpy"):
        return "libcosimpy is not installed"
    return None


def _needs_dask() -> str | None:
    return None if _has_module("distributed") else "dask.distributed is not installed (pip install 'ftq-fmu[cluster]')"


def _needs_cc() -> str | None:
    return None if (shutil.which("cc") or shutil.which("gcc")) else "no C compiler (the C host is compiled)"


#: the order is the order of the page, and the order of the run: the budget is spent from the top
BENCHES = [
    Bench(
        "monolithic.py",
        "The monolithic closed loop (the blocks' numerics, no FMI): cost per 1 ms macro step of the "
        "true-state and estimated-state loops, and one differentiator sub-step.",
        ["--t-end", "20", "--repeat", "2"],
        10,
        "true-state loop ≤ 60 µs/step",
        reduced="20 s of simulated time instead of 40 s",
    ),
    Bench(
        "performance.py",
        "Our system's stepping against a null system of the same topology (the floor: four pythonfmu "
        "FMUs, same I/O, no math), the differentiator step, the core loop, the whole run "
        "`python master/run.py system.ssp` against the monolithic loop, and the cost of recording.",
        ["--stop", "5", "--repeat", "2"],
        60,
        "floor ratio ≤ 1.5; differentiator ≤ 3 µs/channel; core loop ≤ 25 µs/step; whole run ≤ 2.5 s; "
        "recording ≤ 10 % of the run",
        reduced="the floor comparison over 5 s of simulated time, best of 2",
        notes="Why the floor ratio and the whole run miss their targets: the numerical work alone costs "
        "about as much as the null system's whole step, and inside the co-simulation every FMU call also "
        "crosses pythonfmu's C++ ↔ Python bridge, so the ratio cannot come down to 1.5 while the blocks' "
        "math runs in Python. The CSV is formatted in a process of its own (`sspmaster/csvwriter.py`) fed "
        "through a pipe, and the summary's metrics are computed block by block, so the main job keeps no "
        "time series in memory.",
    ),
    Bench(
        "split.py",
        "Where a co-simulation step of `system.ssp` goes: bridge (null system), adapter (`BlockSlave` "
        "over the bridge), math (monolithic loop), and our step with the native (C) and the Python step.",
        ["--stop", "5", "--repeat", "2"],
        15,
        "adapter ≤ 2 µs per FMU and step; ours ≤ 1.15 × (bridge + math)",
        reduced="5 s of simulated time, best of 2; the py-spy profile (`--profile`) is not run",
        notes="Why the stepping stays above 1.15 × (bridge + math): the target leaves about 11 µs a step "
        "for all that is neither the bridge nor the math. The adapter's tables and checks take a few µs "
        "of it, the master's loop and ctypes a few more, and the slaves moving the signals between the FMI "
        "value table and the cores (each `read` of an input or `write` of an output a slice of the table, "
        "about twelve a step, plus the Python half of `set_real`/`get_real`) take the rest and more. The "
        "monolithic loop hands the same lists from block to block and does none of it; closing the gap "
        "would take cores that compute in the FMI value table in place, while pythonfmu's bridge still "
        "passes every value through a Python list per call.",
    ),
    Bench(
        "cosim.py",
        "The co-simulation of `system.ssp` against the monolithic loop with the same coupling, and each "
        "master's own overhead per macro step (ours, fmpy's `simulate_ssp`, libcosim).",
        ["--t-end", "10", "--t-overhead", "2", "--repeat", "1"],
        15,
        "co-simulation / monolithic ≤ 1.3; overhead ours / fmpy ≤ 0.5, ours / libcosim ≤ 0.2",
        reduced="10 s (main comparison) and 2 s (overheads) of simulated time, one run each",
        needs=_needs_cosim,
    ),
    Bench(
        "multirate.py",
        "The stepping of `system.ssp` by this master against a baseline revision's master on the same "
        "archive, the controller at 5 ms against single-rate, and the cost of one checkpoint.",
        ["--stop", "10", "--repeat", "3"],
        40,
        "this master / baseline ≤ 1.03",
        baseline="optional",
        baseline_estimate=25,
        no_baseline_args=["--baseline", ""],
        reduced="10 s of simulated time, best of 3",
    ),
    Bench(
        "parallel.py",
        "`system.ssp` stepping on two threads against one (the master's choice of FMUs with interpreters "
        "of their own, every FMU its own, the best of every choice), N FMU instances, and the main job's "
        "peak memory for growing run lengths.",
        ["--stop", "5", "--repeat", "3", "--memory", "10,100"],
        130,
        "two threads (master's choice) ≤ 0.65 × one thread, paired in one process; results bit-identical; memory flat",
        reduced="5 s of simulated time per stepping, the best of 3 rounds; memory runs of 10 s and 100 s (not 40, "
        "400 and 4000 s: the 4000 s run alone takes longer than the whole budget)",
        notes="On a 2-core machine with the other core busy a second thread has nowhere to run: the "
        "two-thread ratios are only meaningful on an idle machine (see the load average above).",
    ),
    Bench(
        "travel.py",
        "Self-contained FMUs (carrying their interpreter) against light ones (using an installed "
        "Python): size, start-up of FtqPlant in the C host as a whole process, and the stepping of "
        "`system.ssp` with either kind.",
        ["--repeat", "1"],
        55,
        "≤ 8 MB per FMU; start-up ≤ 0.5 s",
        reduced="one run of each figure (best of 1)",
        needs=_needs_cc,
    ),
    Bench(
        "fmi3.py",
        "FMI 3.0 builds against FMI 2.0 builds: the largest difference of any output (fmpy, 1 s), the "
        "stepping of `system.ssp` with either, and whether the two CSVs are equal.",
        ["--repeat", "1"],
        75,
        "differences 0; CSVs identical",
        reduced="one stepping run of each build",
    ),
    Bench(
        "tuner.py",
        "Wall time of the LMI tuner (m = 4 and m = 2, final dense check included), each timing in a fresh "
        "interpreter; with a baseline, its tuner alternating with this one.",
        [],
        25,
        "m = 4 ≤ 15 s; m = 2 ≤ 30 s",
        baseline="optional",
        baseline_estimate=25,
    ),
    Bench(
        "wide.py",
        "Loading a system of 10^5 connections (archive, SSD, model descriptions, wiring and stores), in a "
        "fresh interpreter.",
        ["--repeat", "2"],
        25,
        "≤ 10 s",
        reduced="best of 2 loads",
    ),
    Bench(
        "sweep.py",
        "Throughput of a 16-case sweep: serial, 2 local processes, a Dask cluster of 2 workers, 2 threads.",
        [],
        30,
        "speed-up ≥ 1.8 × with 2 workers",
        needs=_needs_dask,
        notes="The speed-ups need the second core free; on a loaded machine they measure the load.",
    ),
    Bench(
        "sweep_cluster.py",
        "Throughput of `sweeps/noise_mc.toml` (16 cases of 15 s) on 2 local processes and on 2 Dask "
        "workers, and the Dask scheduler's overhead per case.",
        [],
        90,
        "–",
        needs=_needs_dask,
        notes='A Dask worker machine needs the package installed (`pip install "ftq-fmu[cluster]"`), '
        "nothing else: the client sends the base model once to every worker as bytes named by their "
        "SHA-256, each worker writes and extracts it once, and the time series of each case come back to "
        "the client's results folder. The scheduler's overhead is a difference of two sweeps' wall times "
        "less their cases' own time: on a loaded machine it is within the noise and can come out negative.",
    ),
    Bench(
        "peers.py",
        "The same work (`system.ssp`, 40 s at 1 ms) in every host here, each a whole process: our master, "
        "fmpy's `simulate_ssp` (first 2.5 s only: its sequential coupling drives the controller out of its "
        "domain), libcosim (libcosimpy) and the ecos command line.",
        ["--repeat", "1"],
        70,
        "–",
        needs=_needs_peers,
        reduced="one run of each host",
    ),
    Bench(
        "guard.py",
        "What the FMUs' call checks cost: this tree's FMUs against a baseline revision's FMUs, in "
        "instructions per step (callgrind) and in stepping time.",
        ["--stop", "10", "--repeat", "2", "--no-callgrind"],
        20,
        "this tree's FMUs / baseline's ≤ 1.03",
        baseline="required",
        baseline_estimate=30,
        reduced="the stepping comparison only (10 s, best of 2); the callgrind counts are not run",
    ),
]


def _callgrind_note() -> str:
    if shutil.which("valgrind") is None:
        return "valgrind is not installed, so the instruction counts of `guard.py` are not measured"
    return (
        "the instruction counts of `guard.py` (callgrind) are not measured: every FMU of both trees runs "
        "twice under valgrind (200 and 1200 steps), each run starting a Python interpreter, about 4 minutes "
        "in all on this machine, more than the budget leaves after the other scripts"
    )


def plan(benches: list[Bench], budget: float, baseline: str | None) -> list[tuple[Bench, str, list[str], float]]:
    """(bench, reason it is skipped or "", its arguments, its estimated time) for every script of
    ``benchmarks/``, in run order; the scripts the runner does not know come last, skipped."""
    out = []
    spent = 15.0  # building the FMUs and the system archive once, before the scripts
    for b in benches:
        args = list(b.args)
        est = b.estimate
        reason = b.skip
        if not reason and b.needs is not None:
            reason = b.needs() or ""
        if not reason and b.baseline == "required" and not baseline:
            reason = "it measures against a baseline revision only: run with --baseline REV"
        if baseline and b.baseline != "none":
            args += ["--baseline", baseline, *b.baseline_args]
            est += b.baseline_estimate
        elif b.baseline == "optional":
            args += b.no_baseline_args
        if not reason and spent + est > budget:
            reason = f"it would not fit the {budget:.0f} s budget (about {est:.0f} s, {spent:.0f} s already planned)"
        if not reason:
            spent += est
        out.append((b, reason, args, est))
    known = {b.name for b in benches}
    for path in sorted(HERE.glob("*.py")):
        if path.name not in known and path.name != Path(__file__).name:
            out.append((Bench(path.name, "", [], 0), "not in the runner's list of benchmarks", [], 0.0))
    return out


def machine() -> dict[str, str]:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = "unknown"
    try:
        kb = int(re.search(r"MemTotal:\s+(\d+)", Path("/proc/meminfo").read_text()).group(1))
        mem = f"{kb / 1024**2:.1f} GiB"
    except (OSError, AttributeError):
        pass
    osname = platform.system()
    try:
        pretty = re.search(r'PRETTY_NAME="([^"]+)"', Path("/etc/os-release").read_text())
        if pretty:
            osname = pretty.group(1)
    except OSError:
        pass
    load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    return {
        "CPU": cpu,
        "cores": str(os.cpu_count()),
        "memory": mem,
        "Python": f"{platform.python_implementation()} {platform.python_version()}",
        "OS": f"{osname}, {platform.system()} {platform.release()} {platform.machine()}",
        "load average at start (1 / 5 / 15 min)": load,
    }


def run_one(args: list[str], timeout: float) -> tuple[int | None, str, str, float]:
    """(exit code or None if stopped at the timeout, stdout, stderr, wall time) of one script."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its children too are stopped at the timeout
    )
    try:
        out, err = proc.communicate(timeout=max(timeout, 1.0))
        code: int | None = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            out, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate()
        code = None
    return code, out, err, time.perf_counter() - t0


# -- reading the ratios out of each script's output ---------------------------------------------------
def _f(pattern: str, text: str, group: int = 1) -> str | None:
    m = re.search(pattern, text, flags=re.M)
    return m.group(group) if m else None


def _row(rows: list, figure: str, value: str | None, target: str = "–") -> None:
    if value is not None:
        rows.append((figure, value, target))


def ratios(name: str, out: str) -> list[tuple[str, str, str]]:
    """(figure, ratio measured in this run, target) rows parsed from a script's output."""
    rows: list[tuple[str, str, str]] = []
    if name == "monolithic.py":
        _row(rows, "estimated-state loop / true-state loop", _f(r"ratio estimated / true\s*:\s*(\S+)", out))
    elif name == "performance.py":
        _row(rows, "our stepping / null system (the floor)", _f(r"1\. floor:.*ratio\s+(\S+)", out), "≤ 1.5")
        _row(rows, "whole run / monolithic loop", _f(r"4\. whole run:.*?x\s*(\S+) the monolithic", out))
        _row(rows, "whole run / the floor's 40 s stepping", _f(r"x\s*(\S+) the floor's", out))
        rec = _f(r"5\. recording:.*= *(\S+ ?%) of the run", out)
        _row(rows, "cost of the default recording / the run", rec, "≤ 10 %")
    elif name == "split.py":
        _row(rows, "native step / Python step", _f(r"native / Python: (\S+)\)", out))
        _row(rows, "ours / (bridge + math)", _f(r"ours / \(bridge \+ math\) = (\S+)", out), "≤ 1.15")
    elif name == "cosim.py":
        _row(rows, "co-simulation whole run / monolithic loop", _f(r"whole run\s*:.*ratio\s+(\S+)", out), "≤ 1.3")
        _row(rows, "co-simulation init + stepping / monolithic loop", _f(r"init \+ stepping\s*:.*ratio\s+(\S+)", out))
        _row(rows, "master overhead ours / fmpy", _f(r"ratio ours/fmpy\s+(\S+)", out), "≤ 0.5")
        _row(rows, "master overhead ours / libcosim", _f(r"ratio ours/libcosim\s+(\S+)", out), "≤ 0.2")
    elif name == "multirate.py":
        _row(rows, "this master / baseline master", _f(r"baseline \S+ .*ratio (\S+)", out), "≤ 1.03")
        _row(rows, "controller at 5 ms / single-rate", _f(r"\((\S+)x the single-rate", out))
    elif name == "parallel.py":
        paired = _f(r"paired, .* the master's choice\s+\S+\s+x\s*(\S+) \(chunk", out)
        _row(rows, "two threads (master's choice) / one, paired in one process", paired, "≤ 0.65")
        rounds = _f(r"two threads, the master's choice\s+\S+\s+x\s*(\S+)", out)
        _row(rows, "two threads (master's choice) / one, best of rounds", rounds)
        _row(rows, "two threads (every FMU its own) / one", _f(r"every FMU its own\s+\S+\s+x\s*(\S+)", out))
        _row(rows, "two threads (best of all choices) / one", _f(r"best of all choices\s+\S+\s+x\s*(\S+)", out))
        for n in (4, 8, 16):
            _row(rows, f"N = {n} instances, two threads / one", _f(rf"N =\s*{n}:.*\(x\s*(\S+?),", out))
        _row(rows, "2 s, every output, two threads vs one", _f(r"two threads vs one: (\S+)", out), "bit-identical")
        peaks = re.findall(r"peak RSS\s+(\S+) MB", out)
        if len(peaks) >= 2:
            _row(rows, "peak memory, longest run / shortest", f"{float(peaks[-1]) / float(peaks[0]):.2f}", "flat (1.0)")
    elif name == "travel.py":
        _row(rows, "stepping self-contained / light", _f(r"3\. system\.ssp, stepping.*ratio (\S+)", out))
        _row(rows, "whole run self-contained / light", _f(r"3\. system\.ssp, whole run.*ratio (\S+)", out))
    elif name == "fmi3.py":
        _row(rows, "stepping FMI 3.0 / FMI 2.0", _f(r"FMI 2\.0 \S+ s, ratio (\S+)", out))
        diffs = re.findall(r"largest difference (\S+)$", out, flags=re.M)
        if diffs:
            _row(rows, "largest difference of any output, 3.0 vs 2.0", str(max(float(d) for d in diffs)), "0")
        _row(rows, "CSVs, 3.0 vs 2.0", _f(r"the two CSVs are (\S+)", out), "byte-identical")
    elif name == "tuner.py":
        for m, target in ((4, 15), (2, 30)):
            _row(rows, f"m = {m}: wall time / the {target} s target", _f(rf"^m={m} this: .*ratio (\S+)\)", out), "≤ 1")
            _row(rows, f"m = {m}: this tuner / baseline's", _f(rf"^m={m} this / \S+: (\S+)", out))
    elif name == "wide.py":
        _row(rows, "median load / the 10 s target", _f(r"ratio to the 10 s target: (\S+)", out), "≤ 1")
    elif name == "sweep.py":
        for label in ("2 processes", "dask 2 workers", "2 threads"):
            _row(
                rows,
                f"{label} / serial",
                _f(rf"speed-up {label}\s*: (\S+)x", out),
                "≥ 1.8" if label != "2 threads" else "–",
            )
    elif name == "sweep_cluster.py":
        rates = re.findall(r"2 (?:local processes|Dask workers)\s*:\s*(\S+) cases/min", out)
        if len(rates) == 2:
            _row(
                rows,
                "2 Dask workers / 2 local processes (cases per minute)",
                f"{float(rates[1]) / float(rates[0]):.2f}",
            )
    elif name == "peers.py":
        for line in out.splitlines():
            m = re.match(r"\s+(\S.*?\S)\s+(\d+)\s+(\S+)\s+(\S+)\s+(\S+)\s\s", line)
            if m and not m.group(1).startswith(("host", "ours")):
                _row(rows, f"per step, {m.group(1)} / ours (`master/run.py`)", m.group(5))
    elif name == "guard.py":
        for fmu, r in re.findall(r"^\s+(\w+): this tree .*ratio (\S+)", out, flags=re.M):
            _row(rows, f"instructions per step, {fmu}: this tree / baseline", r, "≤ 1.03")
        _row(rows, "stepping, this tree's FMUs / baseline's", _f(r"'s FMUs .*ratio (\S+)", out), "≤ 1.03")
    return rows


#: what development history looks like (the docs' test): a page generated here must show none of it
_HEX = re.compile(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*\d)[0-9a-f]{7,40}\b", re.I)


def resolve(rev: str) -> str | None:
    """The commit ``rev`` names, resolved once: every script of the run measures against the same
    commit, even if the branch moves while the run goes on."""
    proc = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
        capture_output=True,
        text=True,
    )
    return proc.stdout.strip() if proc.returncode == 0 else None


def scrub(text: str, names: set[str]) -> str:
    """``text`` with the baseline revision (as given and as resolved, in ``names``) and anything like
    a commit hash shown as ``REV``, and issue numbers left out."""
    for n in sorted(names, key=len, reverse=True):
        text = re.sub(rf"(?<![\w.-]){re.escape(n)}(?![\w.-])", "REV", text)
    text = _HEX.sub("REV", text)
    return re.sub(r"\bissue \d+", "the issue", text, flags=re.I)


def render(cmd: str, info: dict, total: float, results: list, budget: float, extra_skips: list[str]) -> str:
    lines = ["# Benchmarks", ""]
    lines += [
        "Generated by one run of `benchmarks/run_all.py`; every figure below comes from that run. The machine's",
        "cores are shared, so absolute times move with its load; the ratios, each measured against its baseline",
        "in the same run, are what compare between machines and runs.",
        "",
        "| | |",
        "|---|---|",
        f"| command | `{cmd}` |",
        f"| date | {datetime.date.today().isoformat()} |",
    ]
    lines += [f"| {k} | {v} |" for k, v in info.items()]
    lines += [f"| total time | {total:.0f} s (budget {budget:.0f} s) |", ""]
    lines += ["| script | status | time | options |", "|---|---|---|---|"]
    for b, reason, args, _est, res in results:
        if reason:
            lines.append(f"| `{b.name}` | skipped: {reason} | – | – |")
        else:
            code, _out, _err, wall = res
            status = "ran" if code == 0 else ("stopped at the budget" if code is None else f"failed (exit {code})")
            lines.append(f"| `{b.name}` | {status} | {wall:.0f} s | `{shlex.join(args[1:]) or '(defaults)'}` |")
    lines.append("")
    notes = [f"`{b.name}`: {b.reduced}" for b, reason, *_ in results if not reason and b.reduced]
    if notes or extra_skips:
        lines += ["What the quick options leave out of the scripts' full runs:", ""]
        lines += [f"- {n}" for n in notes + extra_skips]
        lines.append("")
    for b, reason, args, _est, res in results:
        if reason:
            continue
        code, out, err, wall = res
        lines += [f"## `benchmarks/{b.name}`", "", b.what, ""]
        lines += [f"`python benchmarks/{shlex.join(args)}` — {wall:.0f} s. Target: {b.target}.", ""]
        rows = ratios(b.name, out) if code == 0 else []
        if rows:
            lines += ["| ratio (measured in this run) | value | target |", "|---|---|---|"]
            lines += [f"| {f} | {v} | {t} |" for f, v, t in rows]
            lines.append("")
        if code != 0:
            why = "stopped at the budget" if code is None else f"failed with exit code {code}"
            lines += [f"The script {why}; the end of its error output:", "", "```", err.strip()[-1500:], "```", ""]
        if out.strip():
            lines += ["```", out.rstrip(), "```", ""]
        if b.notes:
            lines += [b.notes, ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python benchmarks/run_all.py",
        description=__doc__.split("\n\n")[0],
        epilog="exit codes: 0 the page was written (or --list), 1 a script failed (the page is still written), "
        "2 bad options",
    )
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks.md", help="the page to write")
    ap.add_argument("--budget", type=float, default=900.0, help="seconds the whole run may take (default 900)")
    ap.add_argument("--baseline", metavar="REV", help="git revision to measure against, where a script takes one")
    ap.add_argument("--list", "--dry-run", action="store_true", help="print what would run and exit")
    a = ap.parse_args(argv)

    names: set[str] = set()
    if a.baseline:
        commit = resolve(a.baseline)
        if commit is None:
            ap.error(f"--baseline {a.baseline}: not a revision of this repository")
        names = {a.baseline, commit, commit[:7]}
        a.baseline = commit
    planned = plan(BENCHES, a.budget, a.baseline)
    extra = [_callgrind_note()] if a.baseline else []
    if not a.baseline:
        with_baseline = [b.name for b, *_ in planned if b.baseline != "none"]
        extra.append(f"no --baseline given: the baseline comparisons of {', '.join(with_baseline)} are not measured")
    if a.list:
        total = 15.0
        for b, reason, args, est in planned:
            if reason:
                print(f"skip {b.name:18s} {reason}")
            else:
                total += est
                print(scrub(f"run  {b.name:18s} ~{est:4.0f} s  {shlex.join(args) or '(defaults)'}", names))
        print(f"estimated total: ~{total:.0f} s of a {a.budget:.0f} s budget")
        for n in extra:
            print(f"note: {n}")
        return 0

    shown = ["python benchmarks/run_all.py", *(argv if argv is not None else sys.argv[1:])]
    cmd = scrub(" ".join(shown), names)
    info = machine()
    t0 = time.perf_counter()
    prep = subprocess.run(
        [sys.executable, "-c", "from ftq_fmu.systems import build_system; build_system('system')"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    if prep.returncode != 0:
        print(prep.stderr, file=sys.stderr)
        raise SystemExit("building the FMUs and system.ssp failed: nothing measured, the page is left as it was")
    results = []
    failed = False
    for b, reason, args, est in planned:
        if not reason:
            left = a.budget - (time.perf_counter() - t0) - 5.0
            if left < min(est, 30.0):
                reason = f"the budget was spent before it (about {est:.0f} s needed, {max(left, 0):.0f} s left)"
        if reason:
            results.append((b, reason, args, est, None))
            print(f"skip {b.name}: {reason}", flush=True)
            continue
        print(scrub(f"run  {b.name} {shlex.join(args)} (~{est:.0f} s) ...", names), end=" ", flush=True)
        code, out, err, wall = run_one([str(HERE / b.name), *args], left)
        print(f"{wall:.0f} s, exit {code}", flush=True)
        failed |= code != 0
        results.append((b, "", [b.name, *args], est, (code, scrub(out, names), scrub(err, names), wall)))
    total = time.perf_counter() - t0
    page = scrub(render(cmd, info, total, results, a.budget, extra), names)
    out = a.out.resolve()
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    tmp.write_text(page)
    os.replace(tmp, out)
    print(f"wrote {a.out} ({total:.0f} s)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
