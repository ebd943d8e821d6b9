"""Each FMU alone, driven through fmpy, equals the numerical core; every FMU validates."""

import re

import numpy as np
import pytest
from builds import built
from fmpy.validation import validate_fmu
from fmu_driver import Driven

from ftq_fmu.core.controller import FLController, FLGains
from ftq_fmu.core.differentiator import ESTIMATE_NAMES, DifferentiatorGains, FixedTimeDifferentiator
from ftq_fmu.core.params import QuadrotorParams
from ftq_fmu.core.pid import PIDController
from ftq_fmu.core.plant import DISTURBANCE_NAMES, INPUT_NAMES, OUTPUT_NAMES, STATE_NAMES, Plant
from ftq_fmu.core.trajectory import REFERENCE_NAMES, make_reference
from ftq_fmu.fmu.build import SPECS, built_hash, source_hash
from ftq_fmu.fmu.vendoring import packaged_names

H = 1e-3
N = 400


@pytest.fixture(scope="module")
def fmus(build_kind):
    return {p.stem: p for p in built(build_kind)}


@pytest.mark.parametrize("name", sorted(SPECS))
def test_fmu_validates_with_zero_problems(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


def test_builds_are_current_and_bundle_their_core(fmus, build_kind):
    import zipfile

    for name, path in fmus.items():
        assert built_hash(path) == source_hash(SPECS[name], portable=build_kind == "portable")
        files = zipfile.ZipFile(path).namelist()
        pkg = packaged_names(SPECS[name], 2, built_hash(path))[1]
        assert f"resources/{pkg}/core/plant.py" in files and f"resources/{pkg}/fmu/slave_base.py" in files
        assert not any("ftq_fmu/" in f for f in files)  # the FMU does not need this package
        # the script and its vendored package import nothing of ftq_fmu: the build moved the import root
        with zipfile.ZipFile(path) as zf:
            code = [zf.read(f).decode() for f in files if f.endswith(".py")]
        assert code and not any(re.search(r"^\s*(from|import) ftq_fmu\b", c, re.M) for c in code)
        assert any(f"from {pkg}.core." in c for c in code)


def test_every_native_source_the_loaders_compile_is_in_the_build_hash():
    """A changed loader source (a loader, the .c files both link in, a header) rebuilds the FMUs."""
    from ftq_fmu.fmu.build import _sources
    from ftq_fmu.fmu.toolchain import LOADER_SHARED, NATIVE

    compiled = {"ftq_loader.c", "ftq_loader3.c", "ftq_exitfix.c", *LOADER_SHARED, *(p.name for p in NATIVE.glob("*.h"))}
    for fmi in (2, 3):
        assert compiled <= {p.name for p in _sources(SPECS["FtqPid"], fmi)}


def test_model_description_has_units_and_initial_unknowns(fmus):
    from fmpy import read_model_description

    md = read_model_description(str(fmus["FtqPlant"]))
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["X"] == "m" and units["Vx"] == "m/s" and units["u1"] == "N" and units["Mp"] == "N.m"
    from ftq_fmu.core.plant import VARIABLES

    assert len(md.initialUnknowns) == len(md.outputs) == len(VARIABLES.of("output"))  # every output, once
    assert all(v.description for v in md.modelVariables)


def test_plant_fmu_equals_core(fmus):
    rng = np.random.default_rng(0)
    x0 = rng.uniform(-0.2, 0.2, 12)
    params = {f"{n}0": float(v) for n, v in zip(STATE_NAMES, x0)}
    params.update({"substeps": 2, "noise_amplitude": 1e-3, "noise_seed": 5, "m": 2.5})
    fmu = Driven(fmus["FtqPlant"], params)
    core = Plant(QuadrotorParams(m=2.5), x0, 2, 1e-3, 5)
    fmu.exit_init()
    outs = [f"{n}_meas" for n in OUTPUT_NAMES] + list(STATE_NAMES)
    worst = 0.0
    for k in range(N):
        assert np.max(np.abs(np.array(fmu.get(outs)) - np.array(core.y + core.x))) <= 1e-12
        u = [24.5 + rng.normal(), *rng.normal(0, 0.1, 3)]
        d = rng.normal(0, 0.1, 6)
        fmu.set(list(INPUT_NAMES) + list(DISTURBANCE_NAMES), [*u, *d])
        fmu.step(k * H, H)
        core.step(u, d, H)
        worst = max(worst, np.max(np.abs(np.array(fmu.get(outs)) - np.array(core.y + core.x))))
    fmu.close()
    assert worst <= 1e-12


@pytest.mark.parametrize("method", ["rk4", "implicit_euler"])
def test_differentiator_fmu_equals_core(fmus, method):
    gains = DifferentiatorGains((40.0, 500.0, 3000.0, 8000.0), (20.0, 100.0), 0.05, 20.0)
    z0 = list(np.linspace(-1, 1, 14))
    params = {f"L[{i}]": v for i, v in enumerate(gains.L4, 1)}
    params.update({f"L_psi[{i}]": v for i, v in enumerate(gains.L2, 1)})
    params.update({"mu": 0.05, "alpha": 20.0, "substeps": 3, "method": method})
    params.update({f"{n}0": v for n, v in zip(ESTIMATE_NAMES, z0)})
    fmu = Driven(fmus["FtqDifferentiator"], params)
    core = FixedTimeDifferentiator(gains, z0, method, 3)
    fmu.exit_init()
    assert fmu.get(["T_max"])[0] == pytest.approx(core.t_max)
    ins = [f"{n}_meas" for n in OUTPUT_NAMES] + [f"v{i}" for i in range(1, 5)]
    worst = 0.0
    for k in range(N):
        t = k * H
        y = [np.sin(t), np.cos(t), t, 0.1 * t * t]
        v = [np.sin(t), np.cos(t), 0.0, 0.2]
        fmu.set(ins, y + v)
        fmu.step(t, H)
        core.step(y, v, H)
        worst = max(worst, np.max(np.abs(np.array(fmu.get(list(ESTIMATE_NAMES))) - np.array(core.z))))
    fmu.close()
    assert worst <= 1e-12


def _reference_inputs(t):
    return make_reference()(t)


@pytest.mark.parametrize("mode", ["estimated", "true"])
def test_controller_fmu_equals_core(fmus, mode):
    fmu = Driven(fmus["FtqController"], {"mode": mode, "hold_until": 0.05, "K[1]": 20.0})
    core = FLController(mode=mode, hold_until=0.05, gains=FLGains((20.0, 32.0, 24.0, 8.0, 4.0, 4.0)))
    meas_names = list(ESTIMATE_NAMES) if mode == "estimated" else list(STATE_NAMES)
    rng = np.random.default_rng(1)

    def meas():
        m = rng.normal(0, 0.05, len(meas_names))
        return list(m)

    m0, r0 = meas(), _reference_inputs(0.0)
    fmu.set(meas_names + list(REFERENCE_NAMES), m0 + r0)
    fmu.exit_init()
    core.compute(0.0, m0, r0)
    outs = [f"u{i}" for i in range(1, 5)] + [f"v{i}" for i in range(1, 5)] + ["zeta", "eta"]
    assert np.allclose(fmu.get(outs), core.u + core.v + [core.zeta, core.eta], atol=1e-12, rtol=0)
    worst = 0.0
    for k in range(N):
        t = k * H
        m, r = meas(), _reference_inputs(t)
        fmu.set(meas_names + list(REFERENCE_NAMES), m + r)
        fmu.step(t, H)
        core.compute(t, m, r)
        core.advance(H)
        got = np.array(fmu.get(outs + [f"{n}_hat" for n in ("theta", "phi", "p", "q", "r")]))
        want = np.array(core.u + core.v + [core.zeta, core.eta] + core.recon)
        worst = max(worst, np.max(np.abs(got - want) / (1 + np.abs(want))))
    fmu.close()
    assert worst <= 1e-12


@pytest.mark.parametrize("kind", ["smoothstep", "circle", "figure_eight", "hover"])
def test_reference_fmu_equals_core(fmus, kind):
    fmu = Driven(fmus["FtqReference"], {"trajectory": kind, "duration": 2.0, "X_end": 3.0, "period": 1.5})
    core = make_reference(kind, end=(3.0, 1.0, 1.0, 1.0), duration=2.0, period=1.5)
    fmu.exit_init()

    def rel(got, want):  # t_k + h and (k + 1) h differ in the last bit; d4 of a 1.5 s circle is ~300
        want = np.array(want)
        return np.max(np.abs(np.array(got) - want) / (1 + np.abs(want)))

    worst = rel(fmu.get(list(REFERENCE_NAMES)), core(0.0))
    for k in range(N):
        fmu.step(k * H, H)
        worst = max(worst, rel(fmu.get(list(REFERENCE_NAMES)), core((k + 1) * H)))
    fmu.close()
    assert worst <= 1e-12


def test_pid_fmu_equals_core(fmus):
    fmu = Driven(fmus["FtqPid"], {"kp_xy": 1.5})
    from ftq_fmu.core.pid import PIDGains

    core = PIDController(gains=PIDGains(kp_xy=1.5))
    rng = np.random.default_rng(2)
    x0 = list(rng.normal(0, 0.05, 12))
    fmu.set(list(STATE_NAMES) + list(REFERENCE_NAMES), x0 + _reference_inputs(0.0))
    fmu.exit_init()
    core.compute(0.0, x0, _reference_inputs(0.0))
    worst = 0.0
    for k in range(N):
        t = k * H
        x, r = list(rng.normal(0, 0.05, 12)), _reference_inputs(t)
        fmu.set(list(STATE_NAMES) + list(REFERENCE_NAMES), x + r)
        fmu.step(t, H)
        core.compute(t, x, r)
        core.advance(H)
        worst = max(worst, np.max(np.abs(np.array(fmu.get(["u1", "u2", "u3", "u4"])) - np.array(core.u))))
    fmu.close()
    assert worst <= 1e-12


def test_core_error_becomes_discard_not_fatal(fmus):
    """A singular controller state: doStep returns discard, the FMU logs why, and can still be freed."""
    from fmpy.fmi1 import FMICallException

    fmu = Driven(fmus["FtqController"], {"mode": "true", "hold_until": 0.0, "zeta0": 1e-6})
    fmu.exit_init()
    with pytest.raises(FMICallException) as info:
        fmu.step(0.0, H)
    assert info.value.status == 2  # discard
    fmu.close()
