"""The tests' FMI hosts that are not fmpy, and a machine with no Python, as helpers.

- ``fmi2_host`` (``hosts/fmi2_host.c``, compiled with the system C compiler): links no libpython;
  the tests give it no ``LD_PRELOAD`` and no Python variables.
- ``hosts/stdlib_host.py``: the same host in Python on the standard library alone (ctypes), run
  with ``-I -S`` so that nothing but the standard library can be imported (no numpy).
- ``without_python``: a command run in a mount namespace (``unshare -m``) where every Python
  installation and libpython of this machine is hidden (tmpfs over the folders, /dev/null over
  the files): a colleague's machine with no Python at all.
"""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

HERE = Path(__file__).parent
H = 1e-3
#: a minimal environment: no PYTHONHOME/PYTHONPATH/VIRTUAL_ENV, no LD_PRELOAD
BARE_ENV = {"PATH": "/usr/bin:/bin", "LANG": "C.UTF-8"}


def compile_c_host(out: Path, cc: str, fmi: int = 2) -> Path:
    """tests/hosts/fmi2_host.c (or fmi3_host.c) compiled to ``out``, checked to link no libpython."""
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    source = HERE / "hosts" / f"fmi{fmi}_host.c"
    cmd = [cc, "-O2", "-Wall", f"-I{headers}", "-o", str(out), str(source), "-ldl"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    needed = subprocess.run(["readelf", "-d", str(out)], capture_output=True, text=True).stdout
    assert "libpython" not in needed
    return out


def unzip(fmu: Path, dest: Path) -> Path:
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(dest)
    return dest


def real_outputs(md) -> list:
    """The real outputs (FMI 2.0 Real, FMI 3.0 Float64), in model-description order."""
    return [v for v in md.modelVariables if v.causality == "output" and v.type in ("Real", "Float64")]


def host_args(fmu_dir: Path, md, stop: float) -> list[str]:
    """One FMU's arguments for either host."""
    vrs = ",".join(str(v.valueReference) for v in real_outputs(md))
    return [str(fmu_dir), md.coSimulation.modelIdentifier, md.guid, str(H), str(stop), vrs]


def run_c_host(host: Path, fmu_dir: Path, md, stop: float, env: dict | None = None):
    cmd = [str(host), *host_args(fmu_dir, md, stop)]
    return subprocess.run(cmd, capture_output=True, text=True, env=env or BARE_ENV, timeout=120)


def stdlib_host(python: str, args: list[str], env: dict | None = None):
    cmd = [python, "-I", "-S", str(HERE / "hosts" / "stdlib_host.py"), *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=env or BARE_ENV, timeout=300)


def python_installations() -> tuple[list[str], list[str]]:
    """(folders, files) that make up this machine's Pythons: every prefix, standard library, libpython
    and python executable, as far as they can be found."""
    folders = {sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix}
    pyenv = os.environ.get("PYENV_ROOT") or str(Path.home() / ".pyenv")
    folders |= {pyenv} if os.path.isdir(pyenv) else set()
    for root in ("/usr/lib", "/usr/local/lib", "/usr/lib64", "/opt"):
        folders |= set(glob.glob(f"{root}/python3*")) | set(glob.glob(f"{root}/python2*"))
    files = set()
    for root in ("/usr/lib", "/usr/lib/x86_64-linux-gnu", "/usr/local/lib", "/lib/x86_64-linux-gnu", "/usr/lib64"):
        files |= set(glob.glob(f"{root}/libpython*"))
    for root in ("/usr/bin", "/usr/local/bin", "/bin"):
        files |= set(glob.glob(f"{root}/python*"))
    folders = {os.path.realpath(f) for f in folders if os.path.isdir(f) and f != "/"}
    folders = {f for f in folders if not any(f.startswith(g + "/") for g in folders)}  # a tmpfs hides what is inside

    def inside(path: str) -> bool:
        return any(os.path.realpath(path).startswith(g + "/") for g in folders)

    files = {f for f in files if os.path.exists(f) and not os.path.isdir(f) and not inside(f)}
    return sorted(folders), sorted(files)


def no_python_command(cmd: list[str]) -> list[str]:
    """``cmd`` wrapped to run in a mount namespace where no Python exists (needs root and unshare)."""
    folders, files = python_installations()
    script = ["set -e"]
    script += [f"mount -t tmpfs tmpfs '{f}'" for f in folders]
    script += [f"mount --bind /dev/null '{f}'" for f in files]
    script += ['exec "$@"']
    return ["unshare", "-m", "bash", "-c", "\n".join(script), "bash", *cmd]


def can_hide_python() -> bool:
    return os.geteuid() == 0 and shutil.which("unshare") is not None


def without_python(cmd: list[str], env: dict | None = None, timeout: float = 300):
    """Run ``cmd`` where no Python exists (see the module docstring); skips where that cannot be made."""
    if not can_hide_python():
        pytest.skip("hiding every Python needs root and unshare (a mount namespace)")
    return subprocess.run(no_python_command(cmd), capture_output=True, text=True, env=env or BARE_ENV, timeout=timeout)


def compile_guard_host(out: Path, cc: str, fmi: int = 2, library: bool = False) -> Path:
    """tests/hosts/fmi2_guard_host.c (or fmi3_guard_host.c), the hostile hosts of test_fmu_guard.py,
    compiled to ``out``: an executable checked to link no libpython, or (``library``) a shared
    library exporting ``guard_main(argc, argv)``, to run the same cases in a process that has Python."""
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    source = HERE / "hosts" / f"fmi{fmi}_guard_host.c"
    shared = ["-shared", "-fPIC", "-DGUARD_LIBRARY"] if library else []
    cmd = [cc, "-O2", "-Wall", *shared, f"-I{headers}", "-o", str(out), str(source), "-ldl", "-lpthread", "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    needed = subprocess.run(["readelf", "-d", str(out)], capture_output=True, text=True).stdout
    assert "libpython" not in needed
    return out
