"""The project's SSP systems: sources under ``ssp/`` and their ``.ssp`` archives.

Sources (committed, human-editable): ``ssp/systems/<name>.ssd`` and ``ssp/parameters/*.ssv``.
``write_sources`` regenerates them from the definitions below (tests check they are current);
``build_system`` packages ``<name>.ssp`` with the FMUs it needs, rebuilding what is stale;
``ensure_system`` is what ``master/run.py`` calls before it opens one of these archives.

Systems:
- ``system``: reference, plant, differentiator, controller - the paper's observer-based loop (Fig. 3);
- ``system_true``: the FL controller fed with the plant's true state (no differentiator);
- ``system_pid``: the hierarchical PID baseline of Sec. 5.1 as ``controller``;
- ``system_noise``: ``system`` with measurement noise 0.001, zero initial errors and certified gains at alpha = 8
  (Figs. 8-12).
"""

from __future__ import annotations

import hashlib
import zipfile
from dataclasses import asdict, fields
from pathlib import Path

from .closed_loop import PAPER_INITIAL_ESTIMATE
from .core.controller import FLGains
from .core.differentiator import ESTIMATE_NAMES, DifferentiatorGains
from .core.params import QuadrotorParams
from .core.pid import PIDGains
from .core.plant import DISTURBANCE_NAMES, INPUT_NAMES, OUTPUT_NAMES, STATE_NAMES
from .core.trajectory import REFERENCE_NAMES
from .errors import SspError
from .fmu.build import SPECS, built_hash, default_fmu_dir
from .fmu.build import build as build_fmus
from .paths import CHECKOUT, SSP_DIR, archive_dir, build_lock
from .ssp.writer import ComponentSpec, SystemSpec, ssd_document, ssv_document, write_archive

REPO = CHECKOUT  # None in an installed package (paths.py)
BUILD_HASH = "resources/ftq_build_hash.txt"
#: the differentiator's parameter set; the LMI tuner writes its gains into it:
#: ``ftq-tune --m all --mu 0.02 --alpha 40 --ssv ssp/parameters/differentiator.ssv`` (other entries kept)
TUNED_SSV = "differentiator.ssv"
#: the noise experiment's set: the certificates of TUNED_SSV scaled to alpha = 8, zero initial errors:
#: ``ftq-tune --m all --alpha 8 --scale-from ssp/parameters/differentiator.ssv --zero-initial-errors
#: --ssv ssp/parameters/differentiator_noise.ssv``
NOISE_SSV = "differentiator_noise.ssv"


def noise_alpha() -> float:
    """The alpha of the noise experiment's set (its one home is that SSV)."""
    from .ssp.reader import read_ssv

    path = SSP_DIR / "parameters" / NOISE_SSV
    return float(next(p.value for p in read_ssv(path, str(path)) if p.name == "alpha"))


#: ``ssv:ParameterSet/@name`` of each set: one name per variant of the system, so that a tool which
#: applies one set by name (``ecos simulate --parameterSet paper``) configures a whole system with it.
#: The FMUs' start values are the "paper" sets (fmu.build.PAPER_SETS), so a variant's own sets suffice.
SET_NAMES = {
    "plant.ssv": "paper",
    TUNED_SSV: "paper",
    "controller.ssv": "paper",
    "reference.ssv": "paper",
    "pid.ssv": "paper",
    "differentiator_defaults.ssv": "untuned",
    "controller_true.ssv": "true_state",
    "plant_noise.ssv": "noise",
    NOISE_SSV: "noise",
    "controller_noise.ssv": "noise",
}

_R = "Real"


def _reals(names) -> dict[str, str]:
    return {n: _R for n in names}


def parameter_sets() -> dict[str, dict]:
    """Default parameter sets (paper values, Sec. 5), one .ssv each."""
    model = asdict(QuadrotorParams())
    gains = DifferentiatorGains()
    plant = {**model, **{f"{n}0": 0.0 for n in STATE_NAMES}, "substeps": 1, "noise_amplitude": 0.0, "noise_seed": 0}
    diff = {
        **{f"L[{i}]": v for i, v in enumerate(gains.L4, 1)},
        **{f"L_psi[{i}]": v for i, v in enumerate(gains.L2, 1)},
        "mu": gains.mu,
        "alpha": gains.alpha,
        "substeps": 1,
        "method": "rk4",
        "linear": False,
        **{f"{n}0": float(v) for n, v in zip(ESTIMATE_NAMES, PAPER_INITIAL_ESTIMATE)},
    }
    ctrl = {
        **model,
        **{f"K[{i}]": k for i, k in enumerate(FLGains().K, 1)},
        "mode": "estimated",
        "hold_until": gains.t_max,
        "zeta0": 0.0,
        "eta0": 0.0,
        "zeta_min": 1e-3,
    }
    ref = {
        "trajectory": "smoothstep",
        **{f"{c}_start": 0.0 for c in ("X", "Y", "Z", "psi")},
        **{f"{c}_end": 1.0 for c in ("X", "Y", "Z", "psi")},
        "duration": 30.0,
        "t_begin": 0.0,
    }
    pid = {**model, **{f.name: float(getattr(PIDGains(), f.name)) for f in fields(PIDGains)}}
    return {
        "plant.ssv": plant,
        "differentiator_defaults.ssv": diff,
        "controller.ssv": ctrl,
        "controller_true.ssv": {**ctrl, "mode": "true", "hold_until": 0.0},
        "controller_noise.ssv": {**ctrl, "hold_until": 0.0},
        "plant_noise.ssv": {**plant, "noise_amplitude": 1e-3, "noise_seed": 1},
        "reference.ssv": ref,
        "pid.ssv": pid,
    }


def _reference() -> ComponentSpec:
    return ComponentSpec(
        "reference", "FtqReference.fmu", outputs=_reals(REFERENCE_NAMES), parameter_sets=["reference.ssv"]
    )


def _plant(state_out: bool, ssv: str = "plant.ssv") -> ComponentSpec:
    outs = _reals(f"{n}_meas" for n in OUTPUT_NAMES)
    if state_out:
        outs.update(_reals(STATE_NAMES))
    return ComponentSpec(
        "plant", "FtqPlant.fmu", inputs=_reals([*INPUT_NAMES, *DISTURBANCE_NAMES]), outputs=outs, parameter_sets=[ssv]
    )


# Open inputs are declared as component connectors and left unconnected: the plant's aerodynamic
# disturbances (Remark 2.1; ``--set plant.Fx=...``, overrides, sweeps) and the controller inputs a
# mode does not read.  They are not system-level connectors, which the master supports, because
# ecos 0.7.2 and libcosim 0.0.6 refuse an SSD whose connections start at a system connector
# ("No element named: "), and both must run these systems.


def _state_feedback(name: str, fmu: str, outputs: dict, ssv: str, description: str, unused=()) -> SystemSpec:
    """reference -> controller <- plant state; controller -> plant (no differentiator).

    ``unused``: controller inputs this mode does not read, declared (and left open)."""
    ctrl = ComponentSpec(
        "controller",
        fmu,
        inputs=_reals([*STATE_NAMES, *REFERENCE_NAMES, *unused]),
        outputs=outputs,
        parameter_sets=[ssv],
    )
    wiring = (
        _wire("reference", "controller", REFERENCE_NAMES)
        + _wire("plant", "controller", STATE_NAMES)
        + _wire("controller", "plant", list(INPUT_NAMES))
    )
    return SystemSpec(name, [_reference(), _plant(state_out=True), ctrl], wiring, description=description)


def _wire(a: str, b: str, names, names_b=None) -> list[tuple[str, str, str, str]]:
    return [(a, n, b, m) for n, m in zip(names, names_b or names)]


def system_specs() -> dict[str, SystemSpec]:
    specs = _base_specs()
    main = specs["system"]
    # Figs. 8-12: measurement noise 0.001 (seeded) on the differentiator's inputs, zero initial
    # observation errors as in the paper.  The gains are the certified ones scaled to noise_alpha(),
    # the largest alpha at which this loop meets the criterion (docs: README, "noise experiment");
    # the estimate starts exact, so the controller does not hold hover.
    sets = {"plant": "plant_noise.ssv", "differentiator": NOISE_SSV, "controller": "controller_noise.ssv"}
    comps = [
        ComponentSpec(c.name, c.fmu, c.inputs, c.outputs, [sets[c.name]]) if c.name in sets else c
        for c in main.components
    ]
    specs["system_noise"] = SystemSpec(
        "system_noise",
        comps,
        main.connections,
        description=f"The paper's loop with measurement noise 0.001 (Figs. 8-12), certified gains at alpha = "
        f"{noise_alpha():g}",
    )
    return specs


def _base_specs() -> dict[str, SystemSpec]:
    u = list(INPUT_NAMES)
    v = [f"v{i}" for i in range(1, 5)]
    meas = [f"{n}_meas" for n in OUTPUT_NAMES]
    fl_outputs = _reals(u + v + [f"{n}_hat" for n in ("theta", "phi", "p", "q", "r")] + ["zeta", "eta"])
    main = SystemSpec(
        "system",
        [
            _reference(),
            _plant(state_out=False),
            ComponentSpec(
                "differentiator",
                "FtqDifferentiator.fmu",
                inputs=_reals(meas + v),
                outputs=_reals(ESTIMATE_NAMES),
                parameter_sets=[TUNED_SSV],
            ),
            ComponentSpec(
                "controller",
                "FtqController.fmu",
                inputs=_reals([*ESTIMATE_NAMES, *REFERENCE_NAMES, *STATE_NAMES]),
                outputs=fl_outputs,
                parameter_sets=["controller.ssv"],
            ),
        ],
        _wire("reference", "controller", REFERENCE_NAMES)
        + _wire("plant", "differentiator", meas)
        + _wire("differentiator", "controller", ESTIMATE_NAMES)
        + _wire("controller", "plant", u)
        + _wire("controller", "differentiator", v),
        description="Quadrotor with fixed-time differentiator and feedback-linearising controller (paper Fig. 3)",
    )
    true_state = _state_feedback(
        "system_true",
        "FtqController.fmu",
        fl_outputs,
        "controller_true.ssv",
        "Feedback-linearising controller with the plant's true state",
        unused=ESTIMATE_NAMES,
    )
    pid = _state_feedback(
        "system_pid",
        "FtqPid.fmu",
        _reals(u + ["theta_d", "phi_d"]),
        "pid.ssv",
        "Hierarchical PID baseline (paper Sec. 5.1)",
    )
    return {s.name: s for s in (main, true_state, pid)}


def generated_sources() -> dict[Path, bytes]:
    """The SSDs and the parameter sets this module defines.  ``differentiator.ssv`` is not among them:
    the tuner maintains it (``differentiator_defaults.ssv`` holds the untuned start values)."""
    out = {SSP_DIR / "systems" / f"{name}.ssd": ssd_document(spec) for name, spec in system_specs().items()}
    for fname, params in parameter_sets().items():
        out[SSP_DIR / "parameters" / fname] = ssv_document(SET_NAMES[fname], params)
    return out


def write_sources() -> list[Path]:
    """(Re)write ``ssp/systems/*.ssd`` and ``ssp/parameters/*.ssv`` from the definitions above."""
    written = []
    for path, data in generated_sources().items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        written.append(path)
    return written


def _ssd_resources(ssd: Path) -> tuple[list[str], list[str]]:
    """(FMU file names, SSV file names) an SSD source refers to under resources/."""
    from .ssp.model import NS
    from .ssp.xmlsafe import parse_file

    tree = parse_file(ssd)
    fmus = [c.get("source").removeprefix("resources/") for c in tree.iterfind(".//ssd:Component", NS)]
    ssvs = [
        b.get("source").removeprefix("resources/")
        for b in tree.iterfind(".//ssd:ParameterBinding", NS)
        if b.get("source")
    ]
    return list(dict.fromkeys(fmus)), list(dict.fromkeys(ssvs))


def archive_path(name: str) -> Path:
    """Where this project builds the archive of system ``name`` (paths.archive_dir)."""
    return archive_dir(name) / f"{name}.ssp"


def known_system(archive: Path) -> str | None:
    """The source name of an archive this project builds: ``<name>.ssp`` where it builds it, or a
    bare ``<name>.ssp`` that does not exist where it is given (found in its build folder)."""
    archive = Path(archive)
    name = archive.stem
    if archive.suffix != ".ssp" or not (SSP_DIR / "systems" / f"{name}.ssd").is_file():
        return None
    homes = {d.resolve() for d in (archive_dir(name), SSP_DIR, *([CHECKOUT] if CHECKOUT else []))}
    if archive.resolve().parent in homes:
        return name
    if not archive.exists() and archive.parent == Path("."):
        return name
    return None


def _archive_hash(ssd: Path, fmus: list[str], ssvs: list[str], fmu_dir: Path) -> str:
    h = hashlib.sha256(ssd.read_bytes())
    for s in ssvs:
        h.update((SSP_DIR / "parameters" / s).read_bytes())
    for f in fmus:
        h.update((built_hash(fmu_dir / f) or "missing").encode())
    return h.hexdigest()


def build_system(name: str, dest: Path | None = None, fmu_dir: Path | None = None, force: bool = False) -> Path:
    """Package ``ssp/systems/<name>.ssd`` with its parameter sets and FMUs into an .ssp archive."""
    ssd = SSP_DIR / "systems" / f"{name}.ssd"
    if not ssd.is_file():
        raise SspError(f"no system source {ssd.name} in {ssd.parent}")
    fmu_dir = Path(fmu_dir or default_fmu_dir())
    dest = Path(dest or archive_path(name))
    fmus, ssvs = _ssd_resources(ssd)
    by_file = {s.filename: s.name for s in SPECS.values()}
    build_fmus([by_file[f] for f in fmus if f in by_file], fmu_dir)
    with build_lock(dest.parent):  # concurrent first runs: one builds, the others find it current
        digest = _archive_hash(ssd, fmus, ssvs, fmu_dir)
        if not force and dest.is_file():
            try:
                with zipfile.ZipFile(dest) as zf:
                    if zf.read(BUILD_HASH).decode().strip() == digest:
                        return dest
            except (KeyError, OSError, zipfile.BadZipFile):
                pass
        resources = {f: fmu_dir / f for f in fmus}
        resources.update({s: SSP_DIR / "parameters" / s for s in ssvs})
        missing = [str(p) for p in resources.values() if not p.is_file()]
        if missing:
            raise SspError(f"cannot package {name}.ssp: missing {missing}")
        return write_archive(dest, ssd, resources, {BUILD_HASH: digest.encode()})


def tuned_differentiator(path: Path | None = None):
    """(DifferentiatorGains, method) of the tuner's parameter set, as the default system binds it."""
    from .ssp.reader import read_ssv

    path = Path(path or SSP_DIR / "parameters" / TUNED_SSV)
    p = {x.name: x.value for x in read_ssv(path, str(path))}
    default = DifferentiatorGains()
    gains = DifferentiatorGains(
        tuple(p.get(f"L[{i}]", v) for i, v in enumerate(default.L4, 1)),
        tuple(p.get(f"L_psi[{i}]", v) for i, v in enumerate(default.L2, 1)),
        p.get("mu", default.mu),
        p.get("alpha", default.alpha),
    )
    return gains, p.get("method", "rk4")


def ensure_system(archive: str | Path) -> Path:
    """Build ``archive`` if it is one of this project's systems and is missing or stale."""
    archive = Path(archive)
    name = known_system(archive)
    if name is None:
        return archive
    return build_system(name, dest=archive if archive.exists() or archive.parent != Path(".") else None)


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description="Write the SSP sources and build the .ssp archives.")
    ap.add_argument("names", nargs="*", help=f"systems (default all: {', '.join(system_specs())})")
    ap.add_argument("--sources", action="store_true", help="regenerate ssp/systems and ssp/parameters first")
    ap.add_argument("--force", action="store_true")
    a = ap.parse_args(argv)
    if a.sources:
        for p in write_sources():
            print(p)
    for name in a.names or list(system_specs()):
        print(build_system(name, force=a.force))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
