"""The portable build (``python -m ftq_fmu.fmu.build --portable``, ``ftq_fmu.fmu.portable``): FMUs
for Linux with glibc >= 2.17.

Both FMI versions, every FMU of the project, built once per session (the carried CPython once per cache,
under its lock).  Checked: every Linux binary in them asks for at most the glibc the FMU states
(read by ``toolchain.platform_floor`` and, independently, by ``readelf -V``), the project's own
binaries and the carried library for at most glibc 2.17 and no library an old system may lack;
fmpy validates them; in fmpy and in the C host on a machine with no Python they give the everyday
build's bits; each stays within 8 MB.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from c_host import H, compile_c_host, host_args, real_outputs, unzip, without_python
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from ftq_fmu.fmu import portable
from ftq_fmu.fmu.build import SPECS, build, c_compiler, default_dest, source_hash
from ftq_fmu.fmu.toolchain import EXITFIX, NAMESPACE, platform_floor

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler (cc) for the C host")
STOP = 1.0
FLOOR = tuple(int(x) for x in portable.GLIBC.split("."))
#: what every glibc system has: the carried library and the project's binaries need nothing else
SYSTEM = re.compile(
    r"^(libc|libm|libdl|libpthread|librt)\.so\.\d+$|^ld-linux-x86-64\.so\.2$|^libpython3\.\d+\.so\.1\.0$"
)


@pytest.fixture(scope="session")
def portable_fmus() -> dict[int, dict[str, Path]]:
    """{FMI version: {name: portable FMU}}, built once (zig is a test dependency: no skip)."""
    assert portable.zig() is not None, "pip install -e '.[test]' brings ziglang"
    return {fmi: {p.stem: p for p in build(fmi=fmi, portable=True, quiet=True)} for fmi in (2, 3)}


@pytest.fixture(scope="session")
def everyday_fmus() -> dict[int, dict[str, Path]]:
    return {fmi: {p.stem: p for p in build(fmi=fmi, quiet=True)} for fmi in (2, 3)}


def linux_binaries(fmu: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(fmu) as zf:
        return {
            n: zf.read(n)
            for n in zf.namelist()
            if n.startswith(("binaries/linux64/", "binaries/x86_64-linux/", "resources/python/"))
            and (n.endswith(".so") or ".so." in n)
        }


def readelf_versions(path: Path) -> dict[str, tuple[int, ...]]:
    """{GLIBC, GLIBCXX, ...: the newest version the binary needs}, from ``readelf -V`` (its .gnu.version_r)."""
    text = subprocess.run(["readelf", "-V", "-W", str(path)], capture_output=True, text=True, check=True).stdout
    needs = text.split(".gnu.version_r")[-1] if ".gnu.version_r" in text else ""
    newest: dict[str, tuple[int, ...]] = {}
    for lib, version in re.findall(r"Name: (GLIBC|GLIBCXX|CXXABI)_([0-9.]+)", needs):
        v = tuple(int(x) for x in version.split("."))
        newest[lib] = max(newest.get(lib, v), v)
    return newest


def needed(path: Path) -> list[str]:
    text = subprocess.run(["readelf", "-d", "-W", str(path)], capture_output=True, text=True, check=True).stdout
    return re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", text)


def stated_glibc(md) -> tuple[int, ...]:
    found = re.search(r"glibc >= ([0-9.]+)", md.description)
    assert found, md.description
    return tuple(int(x) for x in found.group(1).split("."))


def project_binary(name: str) -> bool:
    """Built by this project: the loader, the exit fix, the namespace library, the carried CPython."""
    return not name.endswith(".pythonfmu.so")


def test_the_portable_builds_are_their_own(portable_fmus):
    """Their own folders, their own source hash."""
    for fmi, fmus in portable_fmus.items():
        assert all(p.parent == default_dest(fmi, portable=True) for p in fmus.values())
        assert default_dest(fmi, portable=True) != default_dest(fmi)
    spec = SPECS["FtqPid"]
    assert source_hash(spec, fmi=3, portable=True) != source_hash(spec, fmi=3)


@pytest.mark.parametrize("fmi", [2, 3])
def test_every_binary_needs_at_most_the_glibc_the_fmu_states(portable_fmus, tmp_path, fmi):
    """The floor in the description is platform_floor's; readelf -V agrees, binary by binary; the
    project's binaries need at most glibc 2.17 and only the C library's parts (and libpython)."""
    for name, fmu in portable_fmus[fmi].items():
        md = read_model_description(str(fmu))
        binaries = linux_binaries(fmu)
        assert platform_floor(binaries) in md.description, name
        assert any(n.startswith("resources/python/lib/libpython3") for n in binaries), name
        assert {EXITFIX, NAMESPACE, f"{name}.so"} <= {Path(n).name for n in binaries}, name
        stated = stated_glibc(md)
        for entry, data in binaries.items():
            path = tmp_path / f"{name}-{Path(entry).name}"
            path.write_bytes(data)
            versions = readelf_versions(path)
            assert versions.get("GLIBC", (0,)) <= stated, f"{name} {entry}: {versions}"
            if project_binary(entry):
                assert versions.get("GLIBC", (0,)) <= FLOOR, f"{name} {entry}: {versions}"
                assert not {"GLIBCXX", "CXXABI"} & set(versions), f"{name} {entry}: {versions}"
                assert all(SYSTEM.match(lib) for lib in needed(path)), f"{name} {entry}: {needed(path)}"
        if fmi == 3:  # pythonfmu3's binary needs little: the FMU's floor is the project's own
            assert stated == FLOOR and "GLIBCXX_3.4.22" in md.description, md.description


def test_they_validate_and_stay_small(portable_fmus):
    for fmi, fmus in portable_fmus.items():
        for name, fmu in fmus.items():
            assert validate_fmu(str(fmu)) == [], f"FMI {fmi} {name}"
            assert fmu.stat().st_size <= 8 * 2**20, f"FMI {fmi} {name}: {fmu.stat().st_size} bytes"
            md = read_model_description(str(fmu))
            assert md.coSimulation.needsExecutionTool is False, name
            assert f"CPython {portable.VERSION} interpreter the FMU carries" in md.description, name


def simulated(fmu: Path) -> np.ndarray:
    md = read_model_description(str(fmu))
    names = [v.name for v in real_outputs(md)]
    res = simulate_fmu(str(fmu), stop_time=STOP, output_interval=H, output=names)
    return np.column_stack([res["time"], *[res[n] for n in names]])


@pytest.mark.parametrize("fmi", [2, 3])
def test_in_fmpy_and_in_a_c_host_with_no_python_the_bits_of_the_everyday_build(
    portable_fmus, everyday_fmus, tmp_path, fmi
):
    """1 s at h = 1e-3 of each FMU: fmpy (this process's interpreter) and the C host on a machine with
    no Python (the CPython the portable FMU carries) give the everyday FMU's outputs in fmpy, bit for bit."""
    host = compile_c_host(tmp_path / f"fmi{fmi}_host", c_compiler(), fmi=fmi)
    for name in sorted(SPECS):
        ours = simulated(everyday_fmus[fmi][name])
        fmu = portable_fmus[fmi][name]
        theirs = simulated(fmu)
        assert theirs.shape == ours.shape and np.array_equal(theirs, ours), f"FMI {fmi} {name} in fmpy"
        md = read_model_description(str(fmu))
        proc = without_python([str(host), *host_args(unzip(fmu, tmp_path / name), md, STOP)])
        assert proc.returncode == 0, f"FMI {fmi} {name}: {proc.stderr[-2000:]}"
        rows = np.array([[float(x) for x in line.split(",")] for line in proc.stdout.splitlines()])
        assert rows.shape == ours.shape and np.array_equal(rows, ours), f"FMI {fmi} {name} in the C host"


def test_without_zig_one_line_says_so_and_the_everyday_build_is_made(everyday_fmus, monkeypatch, capsys):
    monkeypatch.setattr(portable, "zig", lambda: None)
    assert build(["FtqPid"], fmi=3, portable=True, quiet=True) == [everyday_fmus[3]["FtqPid"]]
    err = capsys.readouterr().err
    assert err == portable.NO_ZIG + "\n", err


def test_objdump_agrees_on_the_carried_library(portable_fmus, tmp_path):
    """A second reader of the carried libpython's symbol versions: objdump -T."""
    if shutil.which("objdump") is None:
        pytest.skip("no objdump (binutils)")
    data = linux_binaries(portable_fmus[3]["FtqPid"])
    lib = next(d for n, d in data.items() if n.startswith("resources/python/lib/libpython"))
    path = tmp_path / "libpython.so"
    path.write_bytes(lib)
    text = subprocess.run(["objdump", "-T", str(path)], capture_output=True, text=True, check=True).stdout
    versions = {tuple(int(x) for x in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", text)}
    assert versions and max(versions) <= FLOOR, sorted(versions)


def test_the_systems_with_the_portable_fmus(portable_fmus, tmp_path):
    """``python -m ftq_fmu.systems --portable [--fmi 3]``: <name>[-fmi3]-portable.ssp holding exactly
    the portable FMUs; the everyday archive's default place is not theirs."""
    from ftq_fmu.systems import archive_path, build_system, main
    from sspmaster.errors import SspError

    with pytest.raises(SspError, match="portable build of system.ssp needs a destination"):
        build_system("system", portable=True)
    for fmi, suffix in ((2, "-portable"), (3, "-fmi3-portable")):
        assert main(["system", "--portable", "--fmi", str(fmi)]) == 0
        archive = archive_path("system").with_name(f"system{suffix}.ssp")
        with zipfile.ZipFile(archive) as zf:
            inside = {n.split("/")[-1]: zf.read(n) for n in zf.namelist() if n.endswith(".fmu")}
        ours = {n: portable_fmus[fmi][n.removesuffix(".fmu")].read_bytes() for n in inside}
        assert inside and inside == ours
