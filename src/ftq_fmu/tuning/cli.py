"""``ftq-tune``: certified differentiator gains and T_max, as JSON and as an SSV parameter set.

    ftq-tune --m 4 --mu 0.02 --alpha 40 --json out.json [--ssv out.ssv]
    ftq-tune --m all --tmax 2.65 --ssv ssp/parameters/differentiator_tuned.ssv
    ftq-tune --m all --alpha 40 --scale-from ssp/parameters/differentiator.ssv --fmu fmus/FtqDifferentiator.fmu

``--fmu`` writes the certified L, L_psi, mu, alpha and method into the FMU as its start values (the
FMU gets a new GUID and is validated with fmpy).
``--m all`` tunes both channels of the differentiator FMU (X, Y, Z: m = 4; psi: m = 2) with the
same alpha.  Exit codes: 0 certified, 1 no certified gain found, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import json
import sys
import zipfile
from pathlib import Path

from . import certificate
from .certificate import TUNED_METHOD
from .tuner import TuningError, ssv_parameters, tune


def write_ssv(path: Path, certs: list[dict], zero_initial_errors: bool = False) -> Path:
    """Write certified gains into the differentiator's parameter set ``path``, and each chain's
    certificate next to it (certificate.path_for).

    An existing set keeps its other parameters (initial estimates, sub-steps, ...) in order; the
    gains, mu, alpha and the integration method are replaced or added.
    """
    from ..ssp.reader import read_ssv, ssv_name
    from ..ssp.writer import ssv_document

    params: dict = {}
    name = path.stem
    if path.exists():
        params = {p.name: p.value for p in read_ssv(path, str(path))}
        name = ssv_name(path) or name
    params.update(fmu_start_values(certs))
    if zero_initial_errors:
        from ..core.differentiator import ESTIMATE_NAMES

        params.update({f"{n}0": 0.0 for n in ESTIMATE_NAMES})
    path.write_bytes(ssv_document(name, params))
    for c in certs:
        certificate.write(c, certificate.path_for(path, c["m"]))
    return path


def fmu_start_values(certs: list[dict]) -> dict:
    """The differentiator parameters a set of certificates fixes: L, L_psi, mu, alpha and the method."""
    return {**ssv_parameters(certs), "method": TUNED_METHOD}


def write_fmu(path: Path, certs: list[dict]) -> int:
    """Make the certified gains the start values of the differentiator FMU ``path`` (new GUID), validated."""
    from ..fmu.build import FmuBuildError, set_start_values

    if not path.is_file():
        print(f"error: --fmu {path}: no such file", file=sys.stderr)
        return 2
    try:
        problems = set_start_values(path, fmu_start_values(certs))
    except (FmuBuildError, KeyError, OSError, zipfile.BadZipFile) as exc:
        print(f"error: --fmu {path}: {exc}", file=sys.stderr)
        return 2
    if problems:
        print(f"error: --fmu {path} does not validate after writing the start values: {problems}", file=sys.stderr)
        return 1
    return 0


def write_outputs(a, certs: list[dict]) -> int:
    """--json (one certificate, or a list), --ssv and --fmu."""
    if a.json:
        a.json.write_text(json.dumps(certs[0] if len(certs) == 1 else certs, indent=2) + "\n")
    if a.ssv:
        write_ssv(a.ssv, certs, a.zero_initial_errors)
    for fmu in a.fmu or []:
        rc = write_fmu(fmu, certs)
        if rc:
            return rc
    return 0


def main(argv=None) -> int:
    from ..core.differentiator import VARIABLES as DIFFERENTIATOR

    mu0, alpha0 = DIFFERENTIATOR["mu"].default, DIFFERENTIATOR["alpha"].default  # the block's table
    ap = argparse.ArgumentParser(
        prog="ftq-tune", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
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
    ap.add_argument("--solver", default="CLARABEL")
    ap.add_argument("--noise", type=float, default=1e-3, help="noise amplitude for the noise figure (default 1e-3)")
    ap.add_argument("--h", type=float, default=1e-3, help="communication step for the noise figure (default 1e-3 s)")
    ap.add_argument("--quiet", action="store_true")
    try:
        a = ap.parse_args(argv)
    except SystemExit as exc:
        return 2 if exc.code else 0
    if a.m not in ("4", "2", "all"):
        print(f"error: --m must be 4, 2 or all, got {a.m!r}", file=sys.stderr)
        return 2
    ms = [4, 2] if a.m == "all" else [int(a.m)]
    alpha = a.alpha if a.alpha is not None or a.tmax is not None else alpha0
    if a.tmax is not None:
        from .lmi import Chain

        if not a.tmax > 0:
            print(f"error: --tmax must be > 0, got {a.tmax}", file=sys.stderr)
            return 2
        alpha = Chain(max(ms), a.mu).alpha_for(a.tmax)  # the slowest channel sets T_max
    say = (lambda msg: None) if a.quiet else (lambda msg: print(msg, file=sys.stderr))
    if a.scale_from is not None:
        return scale_main(a, ms, alpha)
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
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except TuningError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return write_outputs(a, [certificate.from_result(r) for r in results])


def scale_main(a, ms, alpha) -> int:
    """``--scale-from``: certificates of another alpha, scaled (no LMI solve)."""
    certs = []
    for m in ms:
        src = certificate.path_for(a.scale_from, m)
        if not src.is_file():
            print(f"error: no certificate {src} for m={m}", file=sys.stderr)
            return 2
        c = certificate.scaled(certificate.read(src), alpha)
        certs.append(c)
        if not a.quiet:
            print(
                f"m={m}: L = {[float(f'{v:.6g}') for v in c['L']]}, T_max = {c['T_max']:.4g} s, margin "
                f"{c['margin']:.3g} (scaled from alpha = {c['scaled_from']:g}), noise: RMS of the top estimate "
                f"{c['noise_rms']:.4g}"
            )
    return write_outputs(a, certs)


if __name__ == "__main__":
    sys.exit(main())
