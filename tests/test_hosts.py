"""The FMUs in hosts that are not Python: a C host of our own (dlopen, no libpython), ecos (C++).

The C host (``tests/hosts/fmi2_host.c``) is compiled here with the system C compiler.  It links no
libpython and the tests give it no ``LD_PRELOAD`` and no Python variables: each FMU's native loader
has to find its Python by itself.  fmpy (in this Python process) is the reference.
"""

from __future__ import annotations

import csv
import html.entities
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest
from c_host import BARE_ENV, H, compile_c_host, run_c_host, unzip
from ecos_host import ecos_binary, ecos_env
from fmpy import read_model_description, simulate_fmu

import ftq_fmu
from ftq_fmu.fmu.build import build, c_compiler

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler (cc) for the native loader and host")


@pytest.fixture(scope="session")
def fmus():
    return {p.stem: p for p in build()}


@pytest.fixture(scope="session")
def c_host(tmp_path_factory) -> Path:
    return compile_c_host(tmp_path_factory.mktemp("c_host") / "fmi2_host", c_compiler())


def test_loader_without_python_returns_null_and_says_why(fmus, c_host, tmp_path):
    md = read_model_description(str(fmus["FtqPlant"]))
    env = {**BARE_ENV, "FTQ_FMU_LIBPYTHON": str(tmp_path / "libpython3.99.so")}
    proc = run_c_host(c_host, unzip(fmus["FtqPlant"], tmp_path / "fmu"), md, 0.01, env)
    assert proc.returncode == 4, proc.stderr  # fmi2Instantiate returned NULL; the host did not crash
    assert "needs the CPython shared library" in proc.stderr and "libpython3.99.so" in proc.stderr
    assert "FTQ_FMU_LIBPYTHON" in proc.stderr


def test_a_python_without_its_standard_library_returns_null_instead_of_killing_the_host(fmus, c_host, tmp_path):
    """A libpython chosen with FTQ_FMU_LIBPYTHON whose home (PYTHONHOME: an empty folder) has no
    standard library used to abort the host ("Fatal Python error ... encodings", exit 1); now
    fmi2Instantiate returns NULL and says where it looked.  The interpreter the FMU carries ignores
    PYTHONHOME (an isolated configuration): without FTQ_FMU_LIBPYTHON the same environment runs."""
    md = read_model_description(str(fmus["FtqPlant"]))
    fmu_dir = unzip(fmus["FtqPlant"], tmp_path / "fmu")
    empty = tmp_path / "empty_home"
    empty.mkdir()
    lib = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    env = {**BARE_ENV, "PYTHONHOME": str(empty), "PYTHONPATH": str(empty)}
    proc = run_c_host(c_host, fmu_dir, md, 0.01, {**env, "FTQ_FMU_LIBPYTHON": str(lib)})
    assert proc.returncode == 4, proc.stderr  # fmi2Instantiate returned NULL
    assert "Fatal Python error" not in proc.stderr
    assert "has no standard library" in proc.stderr and f"{empty}/lib/python3." in proc.stderr
    assert "PYTHONHOME" in proc.stderr
    proc = run_c_host(c_host, fmu_dir, md, 0.01, env)
    assert proc.returncode == 0, proc.stderr


def test_a_relocated_libpython_finds_the_standard_library_of_its_prefix(fmus, c_host, tmp_path):
    """FTQ_FMU_LIBPYTHON naming a libpython in <prefix>/lib (not the interpreter the FMU carries): that
    prefix is the interpreter's home when it holds the standard library (a relocated Python)."""
    md = read_model_description(str(fmus["FtqPlant"]))
    fmu_dir = unzip(fmus["FtqPlant"], tmp_path / "fmu")
    prefix = _python_home_without_site_packages(tmp_path / "prefix")
    lib = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    if not lib.is_file():
        pytest.skip(f"this Python has no shared library at {lib}")
    (prefix / "lib" / lib.name).symlink_to(lib)
    env = {**BARE_ENV, "FTQ_FMU_LIBPYTHON": str(prefix / "lib" / lib.name)}
    proc = run_c_host(c_host, fmu_dir, md, 0.01, env)
    assert proc.returncode == 0, proc.stderr
    bare = tmp_path / "bare"
    (bare / "lib").mkdir(parents=True)
    (bare / "lib" / lib.name).symlink_to(lib)
    proc = run_c_host(c_host, fmu_dir, md, 0.01, {**env, "FTQ_FMU_LIBPYTHON": str(bare / "lib" / lib.name)})
    assert proc.returncode == 0, proc.stderr  # no stdlib beside it: the recorded home is the fallback


def _python_home_without_site_packages(dest: Path) -> Path:
    """A PYTHONHOME with this Python's standard library (symlinked) and no site-packages."""
    stdlib = Path(sysconfig.get_paths()["stdlib"])
    lib = dest / "lib" / stdlib.name
    lib.mkdir(parents=True)
    for entry in stdlib.iterdir():
        if entry.name != "site-packages":
            (lib / entry.name).symlink_to(entry)
    return dest


# -- ecos (the C++ co-simulation engine shipped in the ecospy wheel) -------------------------------


def read_ecos_csv(path: Path) -> dict[str, np.ndarray]:
    """ecos's CSV: ``instance::name[TYPE]`` columns; the Real ones as arrays."""
    with open(path) as f:
        rows = list(csv.reader(f))
    out = {}
    for j, head in enumerate(h.strip() for h in rows[0]):
        if head.endswith("[REAL]"):
            out[head.removesuffix("[REAL]").replace("::", ".")] = np.array([float(r[j]) for r in rows[1:]])
    return out


@pytest.mark.slow
@pytest.mark.parametrize("parameter_set", ["paper", "noise"])
def test_ecos_runs_system_ssp_with_a_parameter_set(tmp_path, parameter_set):
    """``ecos simulate --path system.ssp --parameterSet NAME``: the same run as our master's ``--parameter-set``."""
    from ftq_fmu.systems import REPO, ensure_system

    exe = ecos_binary(tmp_path)
    archive = ensure_system(REPO / "system.ssp")
    stop = 3.0  # through the hover hold (T_max = 2.65 s) and into tracking
    cmd = [
        str(exe),
        "simulate",
        "--path",
        str(archive),
        "--stepSize",
        str(H),
        "--stopTime",
        str(stop),
        "--parameterSet",
        parameter_set,
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=ecos_env(BARE_ENV), timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    theirs = read_ecos_csv(tmp_path / "system.csv")
    ours = ftq_fmu.run(archive, parameter_set=parameter_set, stop=stop, variables="all")
    compared = [k for k in theirs if k in ours.results.columns]
    assert len(compared) >= 60  # every Real output of the four components
    worst = max(np.max(np.abs(np.asarray(ours[k]) - theirs[k])) for k in compared)
    assert worst <= 5e-7 + 1e-12  # ecos writes 6 decimals
    if parameter_set == "paper":
        assert np.ptp(theirs["differentiator.X_hat"]) > 0.5  # it moved: the estimate converged from 1 m
    else:  # the noise is there, and the same draws
        assert np.std(theirs["plant.X_meas"] - theirs["plant.X"]) > 4e-4


ECOSPY_SCRIPT = """
import sys
sys.path.insert(0, sys.argv[2])
from ecos_host import import_ecospy
ecospy = import_ecospy()
with ecospy.EcosSimulation(step_size=1e-3, ssp_path=sys.argv[1]) as sim:
    sim.init(parameter_set="paper")
    sim.step_until(0.1)
    print(sim.get_time(), *[sim.get_real(f"differentiator::{n}") for n in ("X_hat", "dX_hat", "psi_hat")])
"""


def test_ecospy_in_process_equals_our_master(tmp_path):
    """ecos through its Python API (libecosc.so in this Python; libtbb from the tbb wheel), in a
    process of its own: the estimates while they converge equal our master's."""
    from ftq_fmu.systems import REPO, ensure_system

    ecos_binary(tmp_path)  # skips, with the reason, where ecos cannot load
    archive = ensure_system(REPO / "system.ssp")
    script = tmp_path / "ecospy_run.py"
    script.write_text(ECOSPY_SCRIPT)
    tests = str(Path(__file__).parent)
    proc = subprocess.run(
        [sys.executable, str(script), str(archive), tests], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    t, *theirs = map(float, proc.stdout.split())
    ours = ftq_fmu.run(archive, stop=0.2, variables="all", build=False)
    k = int(np.argmin(np.abs(ours.results.time - t)))
    assert abs(ours.results.time[k] - t) < 1e-9
    mine = [ours[f"differentiator.{n}"][k] for n in ("X_hat", "dX_hat", "psi_hat")]
    assert abs(mine[1]) > 0.1  # still converging: the comparison means something
    assert np.allclose(theirs, mine, rtol=1e-12, atol=1e-15)


def test_every_first_set_is_the_paper_and_variants_are_named():
    """libcosim and ecos take a component's first set as its default: in every system it is ``paper``."""
    from ftq_fmu.systems import SSP_DIR, _ssd_resources, system_names
    from sspmaster.ssp.reader import ssv_name

    names = set()
    for system in system_names():
        _, ssvs = _ssd_resources(SSP_DIR / "systems" / f"{system}.ssd")
        names |= {ssv_name(SSP_DIR / "parameters" / f) for f in ssvs}
    assert names == {"paper", "noise"}
    for f in ("plant.ssv", "differentiator.ssv", "controller.ssv", "controller_true.ssv"):
        assert ssv_name(SSP_DIR / "parameters" / f) == "paper"


def test_pythonpath_of_this_process_is_untouched_by_an_fmu(fmus):
    """In a Python host, an FMU adds no folder to sys.path but its resources (pythonfmu puts them there)."""
    before = set(sys.path)
    simulate_fmu(str(fmus["FtqReference"]), stop_time=0.01, output_interval=H)
    assert [p for p in sys.path if p not in before and Path(p).name != "resources"] == []


# -- the FMUs' own start values: the paper's configuration, the certified gains ---------------------


def _gains_from_start_values(starts: dict, m: int) -> list[float]:
    key = "L" if m == 4 else "L_psi"
    return [starts[f"{key}[{i}]"] for i in range(1, m + 1)]


@pytest.mark.slow
@pytest.mark.parametrize("m", [4, 2])
def test_differentiator_fmu_start_values_pass_the_certificate_check(fmus, m):
    """The gains the FMU declares (modelDescription.xml) pass the dense check with the committed P."""
    from ftq_fmu.fmu.build import read_start_values
    from ftq_fmu.systems import SSP_DIR
    from ftq_fmu.tuning import certificate

    starts = read_start_values(fmus["FtqDifferentiator"])
    cert = certificate.read(certificate.path_for(SSP_DIR / "parameters" / "differentiator.ssv", m))
    declared = {**cert, "L": _gains_from_start_values(starts, m), "mu": starts["mu"], "alpha": starts["alpha"]}
    assert starts["method"] == cert["method"] == "implicit_euler"
    assert certificate.check(declared, grid=(120, 120))["margin"] > 0
    untuned = {**declared, "L": [v / 10 ** (m - i) for i, v in enumerate(declared["L"])]}  # a gain 10x off
    assert certificate.check(untuned, grid=(120, 120))["margin"] < 0


def test_every_fmu_defaults_to_its_table_and_the_paper_set(fmus):
    """With no SSP around it, an FMU's start values are its block's table defaults with the paper's
    parameter set over them (an FMU without one: the defaults)."""
    from ftq_fmu.blocks import table_of
    from ftq_fmu.fmu.build import paper_sets, paper_values, read_start_values
    from ftq_fmu.fmu.declaration import flat_defaults

    sets = paper_sets()  # read from the SSDs: each component's first binding
    assert sets["FtqController"] == "controller.ssv" and sets["FtqReference"] is None
    for name, ssv in sets.items():
        starts = read_start_values(fmus[name])
        values = paper_values(name)
        assert bool(values) == bool(ssv), name
        expected = {**flat_defaults(table_of(name)), **values}
        assert {k: starts[k] for k in expected} == expected, name
        inputs = {v.name for v in table_of(name).of("input")}
        assert set(starts) == set(expected) | inputs, name


def test_tuner_writes_certified_start_values_into_an_fmu(fmus, tmp_path):
    """ftq-tune --fmu: new start values, a new GUID, fmpy validation, and the FMU runs with them."""
    from fmpy.validation import validate_fmu

    from ftq_fmu.fmu.build import read_start_values
    from ftq_fmu.systems import SSP_DIR
    from ftq_fmu.tuning import certificate
    from ftq_fmu.tuning.cli import main as tune_main

    fmu = tmp_path / "FtqDifferentiator.fmu"
    shutil.copy2(fmus["FtqDifferentiator"], fmu)
    guid = read_model_description(str(fmu)).guid
    ssv = SSP_DIR / "parameters" / "differentiator.ssv"
    rc = tune_main(["--m", "all", "--alpha", "20", "--scale-from", str(ssv), "--fmu", str(fmu), "--quiet"])
    assert rc == 0
    md = read_model_description(str(fmu))
    assert md.guid != guid and validate_fmu(str(fmu)) == []
    starts = read_start_values(fmu)
    scaled = certificate.scaled(certificate.read(certificate.path_for(ssv, 4)), 20.0)
    assert _gains_from_start_values(starts, 4) == pytest.approx(scaled["L"], rel=1e-12)
    assert starts["alpha"] == 20.0 and starts["method"] == "implicit_euler"
    out = simulate_fmu(str(fmu), stop_time=0.002, output_interval=H, output=["T_max"])
    assert out["T_max"][-1] == pytest.approx(scaled["T_max"])  # the slave runs with what it declares
    assert tune_main(["--m", "4", "--scale-from", str(ssv), "--fmu", str(tmp_path / "missing.fmu")]) == 2


VOID = {"meta", "br", "hr", "img", "input", "link", "col", "area", "base", "wbr"}


def assert_balanced_html(page: str, label: str) -> None:
    """Every element that is opened is closed, in order (html.parser; a small validity check)."""
    from html.parser import HTMLParser

    stack: list[str] = []

    class Checker(HTMLParser):
        def handle_starttag(self, tag, attrs):
            if tag not in VOID:
                stack.append(tag)

        def handle_endtag(self, tag):
            assert stack and stack[-1] == tag, f"{label}: </{tag}> closes {stack[-1:] or 'nothing'}"
            stack.pop()

    Checker().feed(page)
    assert not stack, f"{label}: unclosed {stack}"


def test_fmus_carry_documentation_and_runtime_requirements(fmus):
    for path in fmus.values():
        md = read_model_description(str(path))
        assert "Runtime:" in md.description and "Self-contained" in md.description
        with zipfile.ZipFile(path) as zf:
            page = zf.read("documentation/index.html").decode()
        assert "Equations" in page and "Runtime requirements" in page and "one-step delay" in page
        unknown = {e for e in re.findall(r"&([A-Za-z][A-Za-z0-9]*);", page) if e + ";" not in html.entities.html5}
        assert not unknown, f"{path.name}: entities no browser knows: {unknown}"  # (&ubar; was one)
        assert_balanced_html(page, path.name)
        for text in (page, md.description):  # a colleague's machine has none of the build machine's paths
            assert str(Path.home()) not in text and sys.prefix not in text and "site-packages" not in text
        assert "glibc >= 2." in md.description and "GLIBCXX_3.4." in md.description  # the platform floor
        with zipfile.ZipFile(path) as zf:  # what the page points to is inside the FMU
            assert any(n.startswith("resources/ftqcore_") and "/core/" in n for n in zf.namelist())
        for v in md.modelVariables:
            assert f"<td>{v.name}</td>" in page or f"<td>{v.name.replace('&', '&amp;')}</td>" in page


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind")
def test_master_defuses_pythonfmus_exit_time_use_after_free(types_fmu, tmp_path):
    """pythonfmu (0.6.6, 0.7.0) frees its interpreter state twice at exit (static destructor, then an ELF
    destructor): valgrind sees the invalid access in finalizePythonInterpreter, and the heap can be
    found corrupted ("corrupted double-linked list", seen once in CI).  The master preloads the fix
    before it loads a pythonfmu FMU that is not ours."""

    from sspmaster.quirks import load_exit_fix

    assert load_exit_fix()  # the master compiles it into its cache and loads it

    def invalid_accesses_at_exit(preload: bool) -> int:
        code = (
            "import sspmaster.quirks as q\n"
            + ("" if preload else "q.load_exit_fix = lambda: False\n")
            + f"from sspmaster.run import simulate\nsimulate({str(types_fmu)!r}, stop=0.01)\n"
        )
        proc = subprocess.run(
            ["valgrind", sys.executable, "-c", code],
            capture_output=True,
            text=True,
            env={**os.environ, "PYTHONMALLOC": "malloc"},
            timeout=600,
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        blocks = proc.stderr.split("Invalid ")[1:]
        return sum("finalizePythonInterpreter" in b[:1500] for b in blocks)

    assert invalid_accesses_at_exit(preload=False) >= 1  # the bug, as measured
    assert invalid_accesses_at_exit(preload=True) == 0
