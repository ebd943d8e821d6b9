"""What every FMU carries, FMI 2.0 and 3.0: nothing of the machine that built it, readable by every
user, a DefaultExperiment, Linux binaries only, and the licence texts of what it redistributes.

- zip entries 0644 (files) and 0755 (folders, binaries), checked in the archive and by ``unzip``
  (which applies them) with another user (``nobody``) reading every file;
- no absolute RPATH/RUNPATH in any ELF file (``readelf -d``, binutils: not this project's ELF
  reader), and no path of this machine (the Python's prefixes, the checkout) in the FMU's own
  binaries;
- no program started by any FMU call: the carried interpreter (no ``_uuid``) in the C host, with an
  ``ip`` first on the PATH that leaves a mark when it runs;
- ``<DefaultExperiment startTime="0" stopTime="40" stepSize="0.001">``, and the master running one
  FMU alone steps at it;
- no ``binaries/`` folder but the Linux one, and the description says so;
- ``documentation/licenses/``: the project's licence (the repository's LICENSE), pythonfmu's or
  pythonfmu3's, and CPython's, each linked from ``documentation/index.html``.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import pytest
from c_host import BARE_ENV, compile_c_host, host_args, unzip, without_python
from fmpy import read_model_description

from ftq_fmu.fmu.build import build, c_compiler
from ftq_fmu.paths import CHECKOUT

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler (cc) for the native loader and host")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    """Every FMU of the project, FMI 2.0 and 3.0: {"2/FtqPlant": path, "3/FtqPlant": path, ...}."""
    out = {f"2/{p.stem}": p for p in build()}
    out.update({f"3/{p.stem}": p for p in build(fmi=3, dest=tmp_path_factory.mktemp("fmi3"))})
    return out


def _is_elf(data: bytes) -> bool:
    return data[:4] == b"\x7fELF"


def test_every_entry_is_readable_by_every_user(fmus):
    for label, fmu in fmus.items():
        with zipfile.ZipFile(fmu) as zf:
            for info in zf.infolist():
                mode = info.external_attr >> 16
                executable = info.filename.startswith("binaries/") or _is_elf(zf.read(info)[:4])
                want = 0o755 if executable or info.is_dir() else 0o644
                assert info.create_system == 3 and stat.S_IMODE(mode) == want, (label, info.filename, oct(mode))
    unzip_tool, setpriv = shutil.which("unzip"), shutil.which("setpriv")
    if unzip_tool is None or setpriv is None or os.geteuid() != 0:
        pytest.skip("unzip, setpriv and root are needed to read an unzipped FMU as another user")
    with tempfile.TemporaryDirectory(prefix="ftq_modes_") as tmp:
        os.chmod(tmp, 0o755)
        dest = Path(tmp) / "plant"
        subprocess.run([unzip_tool, "-q", str(fmus["2/FtqPlant"]), "-d", str(dest)], check=True)
        os.chmod(dest, 0o755)  # unzip makes the destination folder itself with the umask
        files = [str(p) for p in dest.rglob("*") if p.is_file()]
        reader = [setpriv, "--reuid=65534", "--regid=65534", "--clear-groups", "cat", *files]
        proc = subprocess.run(reader, capture_output=True)
        assert proc.returncode == 0, proc.stderr.decode()[-500:]
        assert os.access(dest / "binaries" / "linux64" / "FtqPlant.so", os.X_OK)


def test_no_binary_searches_a_folder_of_the_build_machine(fmus, tmp_path):
    readelf = shutil.which("readelf")
    if readelf is None:
        pytest.skip("readelf (binutils) reads the dynamic sections")
    machine = {sys.prefix, sys.base_prefix, str(CHECKOUT), str(REPO)}
    seen = 0
    for label, fmu in fmus.items():
        with zipfile.ZipFile(fmu) as zf:
            for info in zf.infolist():
                data = zf.read(info)
                if not _is_elf(data):
                    continue
                seen += 1
                path = tmp_path / "elf"
                path.write_bytes(data)
                dynamic = subprocess.run([readelf, "-d", str(path)], capture_output=True, text=True).stdout
                for entry in re.findall(r"\((?:RPATH|RUNPATH)\)\s+Library r(?:un)?path: \[([^\]]*)\]", dynamic):
                    assert all(p.startswith("$ORIGIN") for p in entry.split(":")), (label, info.filename, entry)
                if info.filename.startswith("binaries/") and "resources/python" in " ".join(zf.namelist()):
                    own = [m for m in machine if m.encode() in data]  # a self-contained FMU's own binaries
                    assert own == [], (label, info.filename, own)
    assert seen > 40  # loaders, pythonfmu's binaries, libpython and its extension modules


@pytest.mark.parametrize("fmi", [2, 3])
def test_no_fmu_call_starts_a_program(fmus, tmp_path, fmi):
    """The carried interpreter (no ``_uuid``: Python's uuid1 would run ``ip link``) in the C host
    with every Python hidden: an ``ip`` first on the PATH would leave a mark; none is left."""
    fake = tmp_path / "bin"
    fake.mkdir()
    mark = tmp_path / "ran"
    (fake / "ip").write_text(f'#!/bin/sh\necho "$@" >> {mark}\n')
    (fake / "ip").chmod(0o755)
    host = compile_c_host(tmp_path / "host", c_compiler(), fmi=fmi)
    fmu = fmus[f"{fmi}/FtqPlant"]
    fmu_dir = unzip(fmu, tmp_path / "plant")
    md = read_model_description(str(fmu))
    env = {**BARE_ENV, "PATH": f"{fake}:{BARE_ENV['PATH']}"}
    proc = without_python([str(host), *host_args(fmu_dir, md, 0.01)], env=env)
    assert proc.returncode == 0, proc.stderr
    assert not mark.exists(), mark.read_text()


def test_every_fmu_has_the_default_experiment_its_certificate_holds_for(fmus, tmp_path):
    for label, fmu in fmus.items():
        de = read_model_description(str(fmu)).defaultExperiment
        assert de is not None, label
        assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (0.0, 40.0, 0.001), label
    proc = subprocess.run(
        [sys.executable, str(REPO / "master" / "run.py"), str(fmus["2/FtqDifferentiator"]), "--stop", "0.5"]
        + ["--no-progress", "--no-build", "-o", str(tmp_path / "d.csv")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "500 steps of 0.001 s" in proc.stdout


def test_the_fmus_carry_linux_binaries_only_and_say_so(fmus):
    for label, fmu in fmus.items():
        with zipfile.ZipFile(fmu) as zf:
            platforms = {n.split("/")[1] for n in zf.namelist() if n.startswith("binaries/") and n.count("/") >= 2}
        assert platforms == ({"x86_64-linux"} if label.startswith("3/") else {"linux64"}), (label, platforms)
        description = read_model_description(str(fmu)).description
        assert "Linux x86_64" in description and "no binary for another platform" in description, label


#: the newest symbol versions the portable FMI 2.0 build's pythonfmu binary may ask for (pythonfmu 0.6.6,
#: fmu/portable.py PYTHONFMU, built on Ubuntu 20.04 with GCC 9.4; 0.6.7 and newer ask for GLIBC_2.32,
#: GLIBCXX_3.4.30)
PYTHONFMU_BINARY_FLOOR = {"GLIBC": (2, 14), "GLIBCXX": (3, 4, 22)}


def _needed_versions(readelf_v: str) -> dict[str, tuple[int, ...]]:
    """{library prefix: newest version} of the ``Version needs`` section of ``readelf -V`` output."""
    needs = readelf_v.split("Version needs section", 1)
    newest: dict[str, tuple[int, ...]] = {}
    for lib, version in re.findall(r"Name: (GLIBCXX|GLIBC|CXXABI)_([0-9.]+)", needs[1] if len(needs) > 1 else ""):
        v = tuple(int(x) for x in version.split("."))
        newest[lib] = max(newest.get(lib, v), v)
    return newest


def test_the_portable_pythonfmu_binary_needs_at_most_glibc_2_14_and_glibcxx_3_4_22(tmp_path):
    """The portable FMI 2.0 FMUs' pythonfmu binary, read by binutils (``readelf -V``), not by the
    project's floor function (toolchain.platform_floor)."""
    readelf = shutil.which("readelf")
    if readelf is None:
        pytest.skip("readelf (binutils) reads the version needs")
    for fmu in build(portable=True, fmi=2):
        with zipfile.ZipFile(fmu) as zf:
            binary = tmp_path / f"{fmu.stem}.pythonfmu.so"
            binary.write_bytes(zf.read(f"binaries/linux64/{fmu.stem}.pythonfmu.so"))
            version = next(n for n in zf.namelist() if re.fullmatch(r"resources/pythonfmu_[0-9a-f]+/_version\.py", n))
            assert b'"0.6.6"' in zf.read(version), fmu
        out = subprocess.run([readelf, "-V", str(binary)], capture_output=True, text=True, check=True).stdout
        needed = _needed_versions(out)
        assert needed.keys() >= {"GLIBC", "GLIBCXX"}, (fmu, out)
        for lib, floor in PYTHONFMU_BINARY_FLOOR.items():
            assert needed[lib] <= floor, (fmu, lib, needed[lib])


def test_no_fmu_carries_a_source_folder(fmus):
    """pythonfmu 0.6.6's (the portable FMI 2.0 build's) and pythonfmu3's builders write their C++
    sources under ``sources/``: the FMUs ship none (model_description._without_sources)."""
    for label, fmu in fmus.items():
        with zipfile.ZipFile(fmu) as zf:
            assert not [n for n in zf.namelist() if n.startswith("sources/")], label
            assert b"<SourceFiles" not in zf.read("modelDescription.xml"), label


def test_every_fmu_carries_the_licences_of_what_it_redistributes(fmus):
    project = (REPO / "LICENSE").read_text()
    for label, fmu in fmus.items():
        exporter = "pythonfmu3" if label.startswith("3/") else "pythonfmu"
        with zipfile.ZipFile(fmu) as zf:
            names = zf.namelist()
            texts = {n.rsplit("/", 1)[1]: zf.read(n).decode() for n in names if n.startswith("documentation/licenses/")}
            page = zf.read("documentation/index.html").decode()
        assert set(texts) == {"ftq-fmu.txt", f"{exporter}.txt", "CPython.txt"}, (label, set(texts))
        assert texts["ftq-fmu.txt"] == project and project.startswith("MIT License")
        assert "MIT" in texts[f"{exporter}.txt"] and "Permission is hereby granted" in texts[f"{exporter}.txt"]
        assert "PYTHON SOFTWARE FOUNDATION LICENSE" in texts["CPython.txt"].upper()
        links = re.findall(r'href="([^"]+)"', page)
        assert sorted(f"licenses/{n}" for n in texts) == sorted(x for x in links if x.startswith("licenses/"))
        assert all(f"documentation/{x}" in names for x in links if x.startswith("licenses/")), label


#: in a child: 2000 instantiate/free cycles of one FMU in fmpy (a new FMU2Slave/FMU3Slave each time,
#: which loads and unloads the FMU's library, as fmpy's simulate_fmu does); prints the resident set
#: after 100 and after 2000 cycles (kB) and whether every cycle gave the first cycle's outputs
#: the host collects its own young garbage after each cycle: fmpy's FMU objects are reference
#: cycles (ctypes libraries and function pointers), which the host's collector, left alone, frees
#: in steps of up to 1.5 MB wherever its full collections fall (measured): the FMU's growth, not
#: fmpy's, is what is measured
CYCLES = """
import gc, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
path, n = sys.argv[1], int(sys.argv[2])
md = read_model_description(path)
folder = extract(path)
fmi3 = md.fmiVersion.startswith("3")
vrs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type in ("Real", "Float64")]
vrs = [vr for vr in vrs if not [v for v in md.modelVariables if v.valueReference == vr][0].dimensions]
def rss():
    return int(open("/proc/self/statm").read().split()[1]) * 4
first, same, marks = None, True, {}
for k in range(1, n + 1):
    cls = FMU3Slave if fmi3 else FMU2Slave
    name = md.coSimulation.modelIdentifier
    fmu = cls(guid=md.guid, unzipDirectory=folder, modelIdentifier=name, instanceName=f"c{k}")
    fmu.instantiate()
    if fmi3:
        fmu.enterInitializationMode(startTime=0.0)
    else:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    out = fmu.getFloat64(vrs) if fmi3 else fmu.getReal(vrs)
    first = first or out
    same = same and out == first
    fmu.terminate()
    fmu.freeInstance()
    del fmu
    gc.collect(1)
    if k in (100, n):
        marks[k] = rss()
print(marks[100], marks[n], same)
"""


def cycles_in(python: str, fmu: Path, n: int = 2000) -> tuple[int, bool]:
    """(resident set growth from cycle 100 to cycle n in kB, every cycle the same outputs)."""
    proc = subprocess.run([python, "-c", CYCLES, str(fmu), str(n)], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    after_100, after_n, same = proc.stdout.split()[-3:]
    return int(after_n) - int(after_100), same == "True"


@pytest.mark.parametrize("fmi", [2, 3])
def test_2000_cycles_in_a_python_host_grow_it_by_at_most_1_mb(fmus, fmi):
    """fmpy in this Python: 2000 instantiate/free cycles of the plant, the same outputs each time;
    the process grows by at most 1 MB after the first 100 (pythonfmu's binary alone made it 10 kB a
    cycle: model_description.SLAVE_GUARD)."""
    growth, same = cycles_in(sys.executable, fmus[f"{fmi}/FtqPlant"])
    assert same
    assert growth <= 1024, f"{growth} kB after the first 100 cycles"


#: 20 instantiate/free cycles with the collector off: how many slave objects are still alive, and
#: by how many entries sys.path grew
LEFT_BEHIND = """
import gc, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
path = sys.argv[1]
md = read_model_description(path)
folder = extract(path)
fmi3 = md.fmiVersion.startswith("3")
gc.collect()
gc.disable()
before = len(sys.path)
for k in range(20):
    cls = FMU3Slave if fmi3 else FMU2Slave
    fmu = cls(guid=md.guid, unzipDirectory=folder, modelIdentifier="FtqPlant", instanceName=f"c{k}")
    fmu.instantiate()
    fmu.freeInstance()
alive = [o for o in gc.get_objects() if type(o).__name__ == "FtqPlant"]
print(len(alive), len(sys.path) - before)
"""


@pytest.mark.parametrize("fmi", [2, 3])
def test_a_freed_instance_leaves_nothing_behind_in_the_hosts_interpreter(fmus, fmi, tmp_path):
    """In this Python (the FMU runs in the host's interpreter), with the cyclic collector off: after
    20 instantiate/free cycles no slave object is alive (none is held in a reference cycle, which
    only a collection would free), and sys.path holds the FMU's resources folder once (pythonfmu
    and pythonfmu3 put it in front again at every instantiate; the loader takes the repeat back)."""
    proc = subprocess.run(
        [sys.executable, "-c", LEFT_BEHIND, str(fmus[f"{fmi}/FtqPlant"])],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split()[-2:] == ["0", "1"], proc.stdout[-2000:]


def test_2000_cycles_in_a_c_host_grow_it_by_at_most_1_mb(fmus, tmp_path):
    """The C host ``hosts/fmi2_cycles_host.c`` (its library loaded once) with every Python hidden:
    the FMU's own interpreter runs 2000 cycles; at most 1 MB more after the first 100."""
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    host = tmp_path / "cycles_host"
    source = Path(__file__).parent / "hosts" / "fmi2_cycles_host.c"
    subprocess.run([c_compiler(), "-O2", "-Wall", f"-I{headers}", "-o", str(host), str(source), "-ldl"], check=True)
    fmu = fmus["2/FtqPlant"]
    folder = unzip(fmu, tmp_path / "plant")
    proc = without_python([str(host), str(folder), "FtqPlant", read_model_description(str(fmu)).guid, "2000"])
    assert proc.returncode == 0, proc.stderr[-2000:]
    marks = dict(line.split() for line in proc.stdout.split("\n") if line.strip())
    growth = int(marks["2000"]) - int(marks["100"])
    assert growth <= 1024, f"{growth} kB after the first 100 cycles"
