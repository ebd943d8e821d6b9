"""``ftq-tune``: certified differentiator gains and T_max, as JSON and as an SSV parameter set.

    ftq-tune --m 4 --mu 0.02 --alpha 40 --json out.json [--ssv out.ssv]
    ftq-tune --m all --tmax 2.65 --ssv ssp/parameters/differentiator_tuned.ssv
    ftq-tune --m all --alpha 40 --scale-from ssp/parameters/differentiator.ssv --fmu fmus/FtqDifferentiator.fmu

``--fmu`` writes the certified L, L_psi, mu, alpha and method into the FMU as its start values (the
FMU gets a new GUID and is validated with fmpy).
``--m all`` tunes both channels of the differentiator FMU (X, Y, Z: m = 4; psi: m = 2) with the
same alpha.  Every output path is checked (and locked) before the solve, and the outputs are written
all or none.  Exit codes: 0 certified, 1 no certified gain found, 2 bad arguments, 4 an output
cannot be written, 130/143 interrupted (nothing written).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import zipfile
from pathlib import Path

from sspmaster.errors import OptionError
from sspmaster.interrupts import handled
from sspmaster.outputs import OutputSet, check_paths

from ..errors import FtqError
from ..options import add_version, plain
from . import certificate
from .certificate import TUNED_METHOD
from .tuner import ssv_parameters, tune


def ssv_content(certs: list[dict], kept: tuple[str, dict], zero_initial_errors: bool = False) -> bytes:
    """The differentiator's parameter set with certified gains: the existing set ``kept`` (its name
    and parameters, ``read_existing_ssv`` before the solve) keeps its other parameters (initial
    estimates, sub-steps, ...) in order; the gains, mu, alpha and the integration method are
    replaced or added."""
    from sspmaster.ssp.writer import ssv_document

    name, params = kept
    params = {**params, **fmu_start_values(certs)}
    if zero_initial_errors:
        from ..core.differentiator import ESTIMATE_NAMES

        params.update({f"{n}0": 0.0 for n in ESTIMATE_NAMES})
    return ssv_document(name, params)


def read_existing_ssv(path: Path) -> tuple[str, dict]:
    """(set name, parameters) of the SSV ``path`` if it exists, else (its stem, {}); bad SSV: SspError."""
    from sspmaster.ssp.reader import read_ssv, ssv_name

    if not path.exists():
        return path.stem, {}
    return ssv_name(path) or path.stem, {p.name: p.value for p in read_ssv(path, str(path))}


def fmu_start_values(certs: list[dict]) -> dict:
    """The differentiator parameters a set of certificates fixes: L, L_psi, mu, alpha and the method."""
    return {**ssv_parameters(certs), "method": TUNED_METHOD}


def check_fmu(path: Path, names) -> None:
    """``--fmu``: an FMU whose variables include ``names`` (checked before the solve); else OptionError."""
    from ..fmu.model_description import read_start_values

    if not path.is_file():
        raise OptionError(f"--fmu {path}: no such file")
    try:
        starts = read_start_values(path)
    except (FtqError, KeyError, OSError, ValueError, zipfile.BadZipFile) as exc:
        raise OptionError(f"--fmu {path}: not a readable FMU: {exc}") from None
    missing = [n for n in names if n not in starts]
    if missing:
        raise OptionError(f"--fmu {path}: has no variable(s) {missing}: not an FtqDifferentiator FMU")


def reserve_outputs(a, ms: list[int]) -> tuple[OutputSet, tuple | None]:
    """Every file the command will write, checked and locked before it computes (``outputs``)."""
    kept = None
    for option, path in (("--scale-from", a.scale_from), ("--ssv", a.ssv), ("--json", a.json)):
        if path is not None and Path(path).name in ("", ".", ".."):
            raise OptionError(f"{option} {str(path)!r} names no file; give a file name")
    inputs = {"--scale-from": a.scale_from}
    if a.scale_from is not None:
        inputs.update({f"--scale-from's certificate (m={m})": certificate.path_for(a.scale_from, m) for m in ms})
    outputs = {"--json": a.json, "--ssv": a.ssv}
    if a.ssv is not None:
        outputs.update({f"--ssv's certificate (m={m})": certificate.path_for(a.ssv, m) for m in ms})
    outputs.update({f"--fmu {f}": f for f in a.fmu or []})
    check_paths(inputs, outputs)  # no output overwrites an input or another output
    names = list(fmu_start_values([{"m": m, "L": [1.0] * m, "mu": a.mu, "alpha": 1.0} for m in ms]))
    for fmu in a.fmu or []:
        check_fmu(fmu, names)
    if a.ssv:
        kept = read_existing_ssv(a.ssv)  # a broken SSV stops the command now, not after the solve
    outs = OutputSet()
    try:
        if a.json:
            outs.add(a.json, "--json")
        if a.ssv:
            outs.add(a.ssv, "--ssv")
            for m in ms:
                outs.add(certificate.path_for(a.ssv, m), "certificate")
        for fmu in a.fmu or []:
            outs.add(fmu, "--fmu")
    except BaseException:
        outs.discard()
        raise
    return outs, kept


def write_outputs(a, certs: list[dict], outs: OutputSet, kept=None) -> int:
    """--json (one certificate, or a list), --ssv with its certificates, --fmu: all or none."""
    from ..fmu.model_description import finished_bytes, validate

    with outs:
        if a.json:
            outs.add(a.json).write_text(json.dumps(certs[0] if len(certs) == 1 else certs, indent=2) + "\n")
        if a.ssv:
            outs.add(a.ssv).write_bytes(ssv_content(certs, kept, a.zero_initial_errors))
            for c in certs:
                outs.add(certificate.path_for(a.ssv, c["m"])).write_text(certificate.dumps(c))
        for fmu in a.fmu or []:
            out = outs.add(fmu)
            out.write_bytes(finished_bytes(fmu, fmu_start_values(certs), label=f"start values for {fmu.name}"))
            problems = validate(out.part)
            if problems:
                raise FtqError(f"--fmu {fmu} does not validate after writing the start values: {problems}")
    return 0


def _positive(name: str, value) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise OptionError(f"{name} must be a positive finite number, got {value}")


def main(argv=None) -> int:
    from ..core.differentiator import VARIABLES as DIFFERENTIATOR

    mu0, alpha0 = DIFFERENTIATOR["mu"].default, DIFFERENTIATOR["alpha"].default  # the block's table
    ap = argparse.ArgumentParser(
        prog="ftq-tune",
        description=plain(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="exit codes: 0 certified, 1 no certificate found or another error, 2 a bad option or input, "
        "4 an output cannot be written (nothing left under its name)",
    )
    ap.add_argument("--m", default="4", help="chain length: 4, 2 or all (default 4)")
    ap.add_argument("--mu", type=float, default=mu0, help="homogeneity parameter mu in (0, 1) (default %(default)s)")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--alpha", type=float, help=f"alpha of Theorem 4.1 (default {alpha0:g})")
    g.add_argument("--tmax", type=float, help="settling-time bound T_max [s] instead of alpha (for m = 4)")
    ap.add_argument(
        "--scale-from",
        type=Path,
        metavar="SSV",
        help="no solve: map the certificates next to SSV to --alpha (the certificate is alpha-invariant)",
    )
    ap.add_argument(
        "--zero-initial-errors",
        action="store_true",
        help="with --ssv: initial estimates 0 (the plant starts at rest at the origin)",
    )
    ap.add_argument("--json", type=Path, help="write the result(s) as JSON")
    ap.add_argument("--ssv", type=Path, help="write an SSV parameter set for the differentiator FMU")
    ap.add_argument(
        "--fmu",
        type=Path,
        action="append",
        help="make the certified gains the start values of this FtqDifferentiator.fmu (repeatable)",
    )
    ap.add_argument(
        "--solver", default="CLARABEL", help="the conic solver of the LMIs: CLARABEL, the only one (extra 'tune')"
    )
    ap.add_argument("--noise", type=float, default=1e-3, help="noise amplitude for the noise figure (default 1e-3)")
    ap.add_argument("--h", type=float, default=1e-3, help="communication step for the noise figure (default 1e-3 s)")
    ap.add_argument("--quiet", action="store_true", help="print nothing but errors")
    add_version(ap)
    try:
        a = ap.parse_args(argv)
    except SystemExit as exc:
        return 2 if exc.code else 0
    with handled():
        try:
            return _main(a, alpha0)
        except FtqError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return exc.exit_code


def _main(a, alpha0: float) -> int:
    if a.m not in ("4", "2", "all"):
        raise OptionError(f"--m must be 4, 2 or all, got {a.m!r}")
    for name in ("alpha", "tmax", "noise", "h"):
        _positive(f"--{name}", getattr(a, name))
    if not (math.isfinite(a.mu) and 0 < a.mu < 1):
        raise OptionError(f"--mu must lie in (0, 1), got {a.mu}")
    ms = [4, 2] if a.m == "all" else [int(a.m)]
    alpha = a.alpha if a.alpha is not None or a.tmax is not None else alpha0
    if a.tmax is not None:
        from .lmi import Chain

        alpha = Chain(max(ms), a.mu).alpha_for(a.tmax)  # the slowest channel sets T_max
    say = (lambda msg: None) if a.quiet else (lambda msg: print(msg, file=sys.stderr))
    outs, kept = reserve_outputs(a, ms)  # every output path is checked before the solve
    try:
        if a.scale_from is not None:
            return scale_main(a, ms, alpha, outs, kept)
        return tune_main(a, ms, alpha, say, outs, kept)
    finally:
        outs.discard()


def tune_main(a, ms, alpha, say, outs: OutputSet, kept) -> int:
    results = []
    try:
        for m in ms:
            r = tune(m=m, mu=a.mu, alpha=alpha, solver=a.solver, noise_amplitude=a.noise, h=a.h, progress=say)
            results.append(r)
            if not a.quiet:
                print(
                    f"m={m}: L = {[float(f'{v:.6g}') for v in r.L]}, T_max = {r.T_max:.4g} s, check margin "
                    f"{r.margin:.3g} ({r.margin / r.alpha:.1%} of alpha) on {r.check_grid[0]}x{r.check_grid[1]} "
                    f"({r.solve_points} solve points), noise: RMS of the top estimate {r.noise_rms:.4g} "
                    f"(linearised {r.noise_figure:.4g}) for uniform noise {r.noise_amplitude:g} every {r.h:g} s, "
                    f"{r.time_s:.1f} s"
                )
    except ValueError as exc:
        raise OptionError(str(exc)) from None
    return write_outputs(a, [certificate.from_result(r) for r in results], outs, kept)


def scale_main(a, ms, alpha, outs: OutputSet, kept) -> int:
    """``--scale-from``: certificates of another alpha, scaled (no LMI solve)."""
    certs = []
    for m in ms:
        src = certificate.path_for(a.scale_from, m)
        if not src.is_file():
            raise OptionError(f"no certificate {src} for m={m}")
        c = certificate.scaled(certificate.read(src), alpha)
        certs.append(c)
        if not a.quiet:
            print(
                f"m={m}: L = {[float(f'{v:.6g}') for v in c['L']]}, T_max = {c['T_max']:.4g} s, margin "
                f"{c['margin']:.3g} (scaled from alpha = {c['scaled_from']:g}), noise: RMS of the top estimate "
                f"{c['noise_rms']:.4g}"
            )
    return write_outputs(a, certs, outs, kept)


if __name__ == "__main__":
    sys.exit(main())
