"""The generic master's command line: ``python -m sspmaster MODEL [options]`` runs any SSP or FMU
(nothing built, no model metrics).  A project builds its own command on it with a ``Host``: the
same options and those the host adds, its own summary lines and figure.  Nothing here imports a
project.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .errors import Interrupted, MasterError, OutputError, SspError
from .outputs import OutputFile, check_paths
from .ssp.archive import DEFAULT_LIMITS, Limits


def _pairs(items, option: str, expected: str, convert=str.strip) -> dict:
    """``KEY=VALUE`` options (repeatable) as {key: convert(value)}; a malformed one is an ``SspError``."""
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        try:
            if not sep or not key.strip():
                raise ValueError(item)
            out[key.strip()] = convert(value)
        except ValueError:
            raise SspError(f"{option} {item!r}: expected {expected}") from None
    return out


def _parse_set(items) -> dict[str, str]:
    return _pairs(items, "--set", "component.variable=value (or system_input=value)")


def _parse_step_sizes(items) -> dict[str, float]:
    return _pairs(items, "--step-size", "component=seconds (a multiple of the base step)", float)


def _parse_override(item: str):
    from .manipulators import ScheduledOverride

    try:
        target, _, rest = item.partition("=")
        value, _, window = rest.partition("@")
        start, _, end = window.partition(":")
        return ScheduledOverride(target.strip(), _literal(value), float(start or 0.0), float(end) if end else math.inf)
    except ValueError:
        raise SspError(f"--override {item!r}: expected component.input=value[@start[:end]]") from None


def say(text: str) -> None:
    """Print a line of the run's report on stdout.  A closed stdout (``| head -1``) only stops the
    printing: stdout is pointed at /dev/null (so the interpreter's last flush finds no broken pipe
    either) and the run goes on to write its files."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def _variables(text: str | None):
    if text is None or text.strip() == "all":
        return "all" if text else None
    return [v.strip() for v in text.split(",")]


def _literal(text: str):
    """A command-line value: a number where it reads as one (coerced to the input's type later)."""
    text = text.strip()
    try:
        return float(text)
    except ValueError:
        return text


def build_parser(prog: str | None = None, host: Host | None = None) -> argparse.ArgumentParser:
    """The run command's options, with those ``host`` adds; ``prog``: its name in the usage
    (default: as it was invoked)."""
    host = host or Host()
    ap = argparse.ArgumentParser(
        prog=prog,
        description="Co-simulate an SSP system or one FMU (FMI 2.0 or 3.0 CS) with a fixed communication step.",
        epilog="exit codes: 0 success (also when an FMU asked to terminate), 1 other error, 2 bad "
        "SSP/SSD/SSV/FMU/option, 3 an FMU failed, 4 the output cannot be written (nothing left under its "
        "name), 130/143 interrupted by SIGINT/SIGTERM (the rows up to the last communication point in place)",
    )
    ap.add_argument("ssp", type=Path, help="an .ssp archive, a folder with SystemStructure.ssd, or an .fmu")
    ap.add_argument("--start", type=float, help="start time [s] (default: DefaultExperiment)")
    ap.add_argument("--stop", type=float, help="stop time [s] (default: DefaultExperiment)")
    ap.add_argument("--step", type=float, help="communication step [s] (default: OSP baseStepSize)")
    ap.add_argument(
        "--step-size",
        action="append",
        metavar="COMP=SECONDS",
        help="step a component at a multiple of the base step (Jacobi; repeatable; default: the SSD's "
        "osp:StepSizeHint)",
    )
    from .algorithm import ALGORITHMS

    ap.add_argument(
        "--algorithm",
        default="jacobi",
        choices=sorted({a.name for a in ALGORITHMS.values()}),
        help="jacobi: every component steps from the values of the last communication point; gauss-seidel: "
        "in the SSD's order, each from the newest values (default jacobi)",
    )
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        metavar="N",
        help="step components at once on N threads (Jacobi) where their FMUs do not share a lock: "
        "self-contained FMUs that can start an interpreter of their own are given one before the run, "
        "chosen from their step costs where those are known (default 1)",
    )
    ap.add_argument(
        "--own-interpreter",
        action="append",
        metavar="COMP",
        help="with --threads: give this component's FMU an interpreter of its own (repeatable; instead of "
        "the choice from the FMUs' step costs, or of every FMU that can have one)",
    )
    ap.add_argument(
        "--parameter-set",
        metavar="NAME",
        help="apply the SSD's parameter sets of this name (default: each component's first set)",
    )
    ap.add_argument(
        "--output", "-o", type=Path, help="CSV of the recorded outputs (default results/<name>[-<set>].csv)"
    )
    ap.add_argument(
        "--variables",
        help="comma-separated component.variable list to record, or 'all' (default: "
        "every output; a host may choose its own, as the project's command does)",
    )
    ap.add_argument("--decimation", type=int, default=1, help="record every N-th communication point")
    ap.add_argument(
        "--set",
        action="append",
        metavar="COMP.VAR=VALUE",
        help="set a parameter, an unconnected input or a system input (repeatable)",
    )
    ap.add_argument(
        "--override-connections",
        action="store_true",
        help="let --set on a connected input cut that connection and hold the value",
    )
    ap.add_argument("--scenario", type=Path, help="JSON/TOML file of scheduled input overrides")
    ap.add_argument(
        "--override",
        action="append",
        metavar="COMP.IN=V@T0:T1",
        help="hold an input at V for T0 <= t < T1 (repeatable)",
    )
    ap.add_argument("--plot", type=Path, help=host.plot_help)
    ap.add_argument(
        "--limit",
        action="append",
        metavar="NAME=VALUE",
        help="raise a limit of what a run may extract and parse (repeatable): "
        + ", ".join(f"{n} (default {DEFAULT_LIMITS.shown(n)})" for n in Limits.names())
        + "; a size may carry a unit (512MiB, 2G)",
    )
    ap.add_argument(
        "--checkpoint",
        type=Path,
        metavar="FILE",
        help="write the run's whole state to FILE every --checkpoint-every seconds (replaced atomically)",
    )
    ap.add_argument(
        "--checkpoint-every",
        type=float,
        metavar="SECONDS",
        help="simulated seconds between checkpoints (default: a tenth of the run)",
    )
    ap.add_argument(
        "--resume",
        type=Path,
        metavar="FILE",
        help="start from a checkpoint; an existing --output keeps its rows before the checkpoint's time",
    )
    host.add_options(ap)
    ap.add_argument("--strict-inputs", action="store_true", help="make unconnected inputs an error (default: warn)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar (it shows only on a terminal)")
    ap.add_argument("--quiet", "-q", action="store_true", help="print nothing but errors and warnings")
    from . import __version__

    ap.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    return ap


class Host:
    """What a command line built on this master adds to a run: the program name, options of its
    own (``add_options``), how a model is run (``run(path, args, **options)``), lines of its own
    summary, and the figure for ``--plot``.  The default is the generic master's: any SSP or FMU,
    nothing built, no model metrics, the recorded outputs plotted."""

    prog = "python -m sspmaster"
    plot_help = "write a PNG of the recorded outputs"

    def add_options(self, ap: argparse.ArgumentParser) -> None:
        """Options of the host's own (the generic master has none)."""

    def run(self, path: Path, args, **options):
        from .run import simulate

        return simulate(path, **options)

    def summary(self, res) -> list[str]:
        return []

    def plot(self, res, path, title: str):
        from .plotting import plot_outputs

        return plot_outputs(res.results, path, title)


def run_main(argv=None, host: Host | None = None) -> int:
    """The master's command line (``host``: what a project adds; default the generic master)."""
    from .interrupts import handled

    with handled():  # SIGINT and SIGTERM end the run at a step boundary, results committed
        try:
            return _run_main(argv, host or Host())
        except Interrupted as exc:  # outside the stepping: nothing was being written
            print(f"error: {exc}; no results written", file=sys.stderr)
            return exc.exit_code


def _run_main(argv, host: Host) -> int:
    args = build_parser(host.prog, host).parse_args(argv)
    stem = args.ssp.stem + (f"-{args.parameter_set}" if args.parameter_set else "")
    out = args.output or Path("results") / f"{stem}.csv"
    options = dict(
        parameter_set=args.parameter_set,
        start=args.start,
        stop=args.stop,
        step=args.step,
        algorithm=args.algorithm,
        threads=args.threads,
        own_interpreters=args.own_interpreter,
        variables=_variables(args.variables),
        decimation=args.decimation,
        scenario=args.scenario,
        progress=not (args.no_progress or args.quiet),
        strict_inputs=args.strict_inputs,
        override_connections=args.override_connections,
    )
    reserved = []
    try:
        check_paths(
            {"MODEL": args.ssp, "--resume": args.resume, "--scenario": args.scenario},
            {"--output": out, "--checkpoint": args.checkpoint, "--plot": args.plot},
            exempt={("--checkpoint", "--resume")},
        )
        options["parameters"] = _parse_set(args.set)
        options["step_sizes"] = _parse_step_sizes(args.step_size)
        if args.checkpoint_every is not None and args.checkpoint is None:
            raise SspError("--checkpoint-every needs --checkpoint FILE")
        if args.checkpoint is not None:
            options["checkpoint"] = (args.checkpoint, args.checkpoint_every)
        if args.resume is not None:
            options["resume"] = args.resume
        options["overrides"] = [_parse_override(o) for o in args.override or []]
        options["limits"] = DEFAULT_LIMITS.with_text(args.limit)
        # every file the command writes is checked (and locked) before anything is built or run
        options["output"] = OutputFile(out, "CSV output")
        reserved.append(options["output"])
        plot_out = None
        if args.plot:
            from .plotting import reserve

            plot_out = reserve(args.plot)
            reserved.append(plot_out)
        res = host.run(args.ssp, args, **options)
    except MasterError as exc:
        for r in reserved:
            r.discard()
        print(f"error: {exc}", file=sys.stderr)
        end, written = getattr(exc, "partial_end", None), getattr(exc, "partial_file", None)
        if written is not None and end is not None:
            print(f"results up to t = {end:.9g} s written to {written}", file=sys.stderr)
        elif (hasattr(exc, "partial_file") and not isinstance(exc, OutputError)) or isinstance(exc, Interrupted):
            print(f"no results written to {out}", file=sys.stderr)  # the run had started, or was stopped before
        return exc.exit_code
    except BaseException:
        for r in reserved:
            r.discard()
        raise
    if not args.quiet:
        say(
            f"{args.ssp}: {res.n_steps} steps of {res.step:g} s ({res.algorithm}) in {res.wall_time:.2f} s wall "
            f"time; results in {out}"
        )
        if isinstance(res.lanes, dict):
            by_lane: dict[int, list[str]] = {}
            for comp, lane in res.lanes.items():
                by_lane.setdefault(lane, []).append(comp)
            own = set(res.own_interpreters or [])
            lanes = "; ".join(", ".join(c + ("*" if c in own else "") for c in cs) for _, cs in sorted(by_lane.items()))
            say(f"stepped on {len(by_lane)} threads: {lanes} (*: an interpreter of its own)")
        elif res.lanes:
            print(f"warning: {res.lanes}", file=sys.stderr)
        if res.stopped_by:
            say(f"stopped at t = {res.end_time:.9g} s: FMU '{res.stopped_by}' asked to terminate the simulation")
        for line in host.summary(res):
            say(line)
        if res.unconnected_inputs:
            print(
                f"warning: {len(res.unconnected_inputs)} inputs are not connected and keep their start values: "
                f"{', '.join(res.unconnected_inputs[:8])}{' ...' if len(res.unconnected_inputs) > 8 else ''}",
                file=sys.stderr,
            )
    if plot_out is not None:
        try:
            say(f"plot: {host.plot(res, plot_out, str(args.ssp))}")
        except MasterError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return exc.exit_code
    return 0
