"""Command line of the master: ``python master/run.py system.ssp [options]`` (also ``ftq-run``)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .errors import FtqError, SspError


def _parse_set(items) -> dict[str, str]:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or "." not in key:
            raise SspError(f"--set {item!r}: expected component.variable=value")
        out[key.strip()] = value.strip()
    return out


def _parse_override(item: str):
    from .cosim.manipulators import ScheduledOverride

    try:
        target, _, rest = item.partition("=")
        value, _, window = rest.partition("@")
        start, _, end = window.partition(":")
        return ScheduledOverride(target, float(value), float(start or 0.0), float(end) if end else math.inf)
    except ValueError:
        raise SspError(f"--override {item!r}: expected component.input=value[@start[:end]]") from None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="run.py",
        description="Co-simulate an SSP system (FMI 2.0 CS FMUs) with a fixed communication step.",
        epilog="exit codes: 0 success, 1 other error, 2 bad SSP/SSD/SSV/option, 3 an FMU failed",
    )
    ap.add_argument("ssp", type=Path, help="an .ssp archive or a folder with SystemStructure.ssd")
    ap.add_argument("--start", type=float, help="start time [s] (default: DefaultExperiment)")
    ap.add_argument("--stop", type=float, help="stop time [s] (default: DefaultExperiment)")
    ap.add_argument("--step", type=float, help="communication step [s] (default: OSP baseStepSize)")
    ap.add_argument("--algorithm", default="jacobi", choices=["jacobi", "gauss-seidel"])
    ap.add_argument("--output", "-o", type=Path, help="CSV of the recorded outputs (default results/<name>.csv)")
    ap.add_argument("--variables", help="comma-separated component.variable list to record (default all outputs)")
    ap.add_argument("--decimation", type=int, default=1, help="record every N-th communication point")
    ap.add_argument("--set", action="append", metavar="COMP.VAR=VALUE", help="override a parameter (repeatable)")
    ap.add_argument("--scenario", type=Path, help="JSON/TOML file of scheduled input overrides")
    ap.add_argument("--override", action="append", metavar="COMP.IN=V@T0:T1",
                    help="hold an input at V for T0 <= t < T1 (repeatable)")  # fmt: skip
    ap.add_argument("--plot", type=Path, help="write a PNG of tracking, estimation and attitude")
    ap.add_argument("--no-build", action="store_true", help="do not (re)build this project's FMUs and archives")
    ap.add_argument("--strict-inputs", action="store_true", help="make unconnected inputs an error (default: warn)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--quiet", "-q", action="store_true")
    return ap


def run_main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from .api import run

    out = args.output or Path("results") / f"{args.ssp.stem}.csv"
    try:
        res = run(
            args.ssp, start=args.start, stop=args.stop, step=args.step, algorithm=args.algorithm,
            parameters=_parse_set(args.set), output=out,
            variables=[v.strip() for v in args.variables.split(",")] if args.variables else None,
            decimation=args.decimation, scenario=args.scenario,
            overrides=[_parse_override(o) for o in args.override or []],
            progress=not (args.no_progress or args.quiet), build=not args.no_build, strict_inputs=args.strict_inputs,
        )  # fmt: skip
    except FtqError as exc:
        print(f"error: {exc}", file=sys.stderr)
        partial = getattr(exc, "partial", None)
        if partial is not None:
            print(f"results up to t = {partial.time[-1] if len(partial.time) else float('nan'):.6g} s "
                  f"written to {out}", file=sys.stderr)  # fmt: skip
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted; results so far written to", out, file=sys.stderr)
        return 130
    if not args.quiet:
        print(f"{args.ssp}: {res.n_steps} steps of {res.step:g} s ({res.algorithm}) in {res.wall_time:.2f} s wall "
              f"time; results in {out}")  # fmt: skip
        for line in res.metrics.lines():
            print(line)
        if res.unconnected_inputs:
            print(f"warning: {len(res.unconnected_inputs)} inputs are not connected and keep their start values: "
                  f"{', '.join(res.unconnected_inputs[:8])}{' ...' if len(res.unconnected_inputs) > 8 else ''}",
                  file=sys.stderr)  # fmt: skip
    if args.plot:
        from .plots import plot_run

        print(f"plot: {plot_run(res.results, args.plot, str(args.ssp))}")
    return 0
