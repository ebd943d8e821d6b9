"""The FMUs on an older Linux: C hosts in a Debian root with no Python (tests/old_root.py).

- The roots are what they say: Debian 11 (bullseye) with glibc 2.31 and Debian 12 (bookworm) with
  glibc 2.36, neither with a Python.
- The C hosts, compiled with zig for glibc 2.17, need nothing newer and run in either root.
- Today's self-contained FMUs (FMI 3.0 and 2.0) need a newer glibc than bullseye's: the host's
  load fails with the symbol version the loader lacks, no crash, and each FMU's description states
  a floor above 2.31 (the statement is honest).
- The checks an FMU folder must pass in a root (each FMI 3.0 FMU, four in one process, a state
  serialized here and resumed there, each bit for bit against the same host here) run on the
  portable FMUs in bullseye (``portable_fmus3``) and on today's FMUs in bookworm, whose glibc
  loads them.
- The portable FMI 2.0 FMUs (pythonfmu 0.6.6's binary needs glibc 2.14), all of them and a second
  plant, in one process in bullseye, and today's in bookworm: the bits of the same host here.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from subprocess import PIPE

import pytest
from c_host import HERE, host_args, unzip
from fmpy import read_model_description
from old_root import (
    SUITES,
    check_in_one_process,
    check_one_fmu,
    check_state_travels,
    glibc_versions,
    in_root,
    old_c_host,
    old_root,
    pythons_in,
    root_glibc,
    stamp_version,
    stated_glibc_floor,
)

from ftq_fmu.fmu.build import SPECS, build, c_compiler

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler (cc) for the FMUs' native loaders")
#: the paper's loop: four FMUs stepped together in one host process
ONE_PROCESS = ["FtqController", "FtqDifferentiator", "FtqPlant", "FtqReference"]


@pytest.fixture(scope="module")
def roots() -> dict[str, Path]:
    return {suite: old_root(suite) for suite in SUITES}


@pytest.fixture(scope="module")
def hosts(tmp_path_factory) -> dict[int, Path]:
    """The FMI 2.0 and 3.0 C hosts compiled with zig for glibc 2.17, {fmi: path}."""
    folder = tmp_path_factory.mktemp("old_hosts")
    return {fmi: old_c_host(folder / f"fmi{fmi}_host", fmi) for fmi in (2, 3)}


def unzip_all(fmus: dict[str, Path], folder: Path) -> dict[str, tuple[Path, object]]:
    """{name: (unzipped folder, model description)} of ``fmus`` ({name: .fmu})."""
    return {name: (unzip(path, folder / name), read_model_description(str(path))) for name, path in fmus.items()}


@pytest.fixture(scope="module")
def everyday(tmp_path_factory) -> dict[int, dict]:
    """Today's self-contained FMUs, FMI 2.0 and 3.0, unzipped: {fmi: {name: (folder, md)}}."""
    return {
        fmi: unzip_all({p.stem: p for p in build(fmi=fmi)}, tmp_path_factory.mktemp(f"everyday{fmi}")) for fmi in (2, 3)
    }


@pytest.fixture(scope="module")
def portable(portable_fmus3, tmp_path_factory) -> dict:
    """The portable FMI 3.0 FMUs unzipped: {name: (folder, md)}."""
    return unzip_all(portable_fmus3, tmp_path_factory.mktemp("portable3"))


@pytest.fixture(scope="module")
def portable2(tmp_path_factory) -> dict:
    """The portable FMI 2.0 FMUs unzipped: {name: (folder, md)}."""
    fmus = {p.stem: p for p in build(portable=True, fmi=2)}
    return unzip_all(fmus, tmp_path_factory.mktemp("portable2"))


@pytest.fixture(params=["portable-in-bullseye", "everyday-in-bookworm"])
def case(request, roots, everyday):
    """(root, {name: (folder, md)}): the portable FMI 3.0 FMUs in bullseye, today's in bookworm."""
    if request.param == "everyday-in-bookworm":
        return roots["bookworm"], everyday[3]
    return roots["bullseye"], request.getfixturevalue("portable")


@pytest.mark.parametrize("suite", sorted(SUITES))
def test_the_root_is_the_debian_it_says_with_no_python(roots, suite):
    """Its libc, run inside it, says the suite's glibc; the package it came from too; no python file or
    libpython exists in it, and /usr/bin/python3 cannot be run there."""
    root = roots[suite]
    glibc = SUITES[suite][1]
    assert root_glibc(root) == glibc
    assert (stamp_version(root, "libc6") or "").startswith(f"{glibc}-")
    assert pythons_in(root) == []
    proc = in_root(root, ["/usr/bin/python3", "-c", "pass"], [])
    assert proc.returncode == 127 and "No such file" in proc.stderr, proc.stderr


def test_two_processes_asking_for_a_missing_root_make_it_once(roots, tmp_path):
    """In an empty cache, two processes at once: one makes the root while the other waits for its lock,
    both get the same root, and nothing of the making is left beside it."""
    code = f"import sys; sys.path.insert(0, {str(HERE)!r}); import old_root; print(old_root.old_root('bookworm'))"
    env = {**os.environ, "FTQ_CACHE_DIR": str(tmp_path)}
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=PIPE, stderr=PIPE, text=True) for _ in "ab"]
    outs = [proc.communicate(timeout=600) for proc in procs]
    assert [proc.returncode for proc in procs] == [0, 0], [err[-2000:] for _, err in outs]
    assert sum("making a Debian bookworm root" in err for _, err in outs) == 1
    assert {out.strip() for out, _ in outs} == {str(tmp_path / "roots" / "bookworm-archive")}
    assert sorted(p.name for p in (tmp_path / "roots").iterdir()) == [".bookworm-archive.lock", "bookworm-archive"]


@pytest.mark.parametrize("fmi", [2, 3])
def test_the_zig_built_hosts_need_glibc_2_17_and_run_in_bullseye(roots, hosts, fmi):
    """readelf: no symbol version above GLIBC_2.17 (so none above bullseye's 2.31); in the root the host
    runs and says its usage (exit 2, no arguments)."""
    assert max(glibc_versions(hosts[fmi])) <= (2, 17)
    proc = in_root(roots["bullseye"], [hosts[fmi]], [hosts[fmi]])
    assert proc.returncode == 2 and proc.stderr.startswith("usage: "), proc.stderr


@pytest.mark.parametrize("fmi", [2, 3])
def test_todays_fmus_fail_cleanly_in_bullseye_and_state_a_newer_glibc(roots, hosts, everyday, fmi):
    """Each of today's FMUs in the C host in bullseye: the load fails (exit 3) naming the GLIBC symbol
    version bullseye lacks, the host exits by itself (no signal); the FMU's description states a
    glibc floor above 2.31, and no lower than the version the load lacked."""
    for name, (folder, md) in sorted(everyday[fmi].items()):
        proc = in_root(roots["bullseye"], [hosts[fmi], *host_args(folder, md, 0.01)], [hosts[fmi], folder])
        assert proc.returncode == 3, f"{name}: rc {proc.returncode}: {proc.stderr[-2000:]}"
        lacked = re.search(r"version `GLIBC_(\d+(?:\.\d+)+)' not found", proc.stderr)
        assert lacked, f"{name}: {proc.stderr[-2000:]}"
        lacked = tuple(map(int, lacked.group(1).split(".")))
        floor = stated_glibc_floor(md)
        assert (2, 31) < lacked <= floor, (name, lacked, floor)
        assert proc.stdout == ""


def test_todays_fmi2_fmus_and_a_second_plant_in_one_process_give_their_bits_in_bookworm(roots, hosts, everyday):
    """Today's FMI 2.0 FMUs, all of them and a second plant instance, in one C host process in a
    Debian 12 root with no Python: the rows the same host gives here."""
    check_in_one_process(roots["bookworm"], hosts[2], everyday[2], [*sorted(SPECS), "FtqPlant"])


def test_the_portable_fmi2_fmus_and_a_second_plant_in_one_process_give_their_bits_in_bullseye(roots, hosts, portable2):
    """The portable FMI 2.0 FMUs, all of them and a second plant instance, in one C host process in a
    Debian 11 root (glibc 2.31) with no Python: the rows the same host gives here."""
    check_in_one_process(roots["bullseye"], hosts[2], portable2, [*sorted(SPECS), "FtqPlant"])


@pytest.mark.parametrize("name", sorted(SPECS))
def test_each_fmi3_fmu_gives_its_bits_in_the_root(case, hosts, name):
    """1 s of the FMU (its start values) in the FMI 3.0 host in the root: the rows the same host gives
    here, bit for bit; the carried interpreter runs on the root's libc and libm."""
    root, unzipped = case
    check_one_fmu(root, hosts[3], *unzipped[name])


def test_four_fmi3_fmus_in_one_process_give_their_bits_in_the_root(case, hosts):
    """The controller, differentiator, plant and reference stepped together in one host process in the
    root, on one carried interpreter: the rows of the same process here."""
    root, unzipped = case
    check_in_one_process(root, hosts[3], unzipped, ONE_PROCESS)


def test_an_fmi3_state_serialized_here_resumes_in_the_root(case, hosts, tmp_path):
    """The plant with noise (the generator's state must travel): serialized here at step 300, resumed in
    the root, the same rows from there on."""
    root, unzipped = case
    folder, md = unzipped["FtqPlant"]
    fmu_dir = tmp_path / "FtqPlant"
    shutil.copytree(folder, fmu_dir)
    starts = fmu_dir / "resources" / "ftq_start_values.json"
    starts.write_text(json.dumps({**json.loads(starts.read_text()), "noise_amplitude": 0.01, "noise_seed": 5}))
    check_state_travels(root, hosts[3], fmu_dir, md, tmp_path / "plant.state")
