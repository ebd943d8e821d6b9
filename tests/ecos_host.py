"""ecos, the C++ co-simulation engine of the ``ecospy`` wheel (test extra), pointed at the
``libtbb.so.12`` of PyPI's ``tbb`` wheel (test extra too): no system package is needed.

The ``tbb`` wheel puts its libraries into ``<environment>/lib``, where neither the dynamic linker
nor ecospy looks.  In-process, ``import_ecospy`` loads it first (a library already loaded under
its soname satisfies ``libecosc.so``'s dependency); the command-line binary gets the folder in
``LD_LIBRARY_PATH`` (``ecos_env``).  Where a test really cannot run ecos, it is skipped with the
reason, never an error.
"""

from __future__ import annotations

import ctypes
import importlib.metadata
import importlib.util
import os
import shutil
import stat
import subprocess
from pathlib import Path

import pytest

TBB = "libtbb.so.12"


def tbb_dir() -> Path | None:
    """The folder of the ``tbb`` wheel's ``libtbb.so.12``, if that wheel is installed."""
    try:
        files = importlib.metadata.files("tbb") or []
    except importlib.metadata.PackageNotFoundError:
        return None
    for f in files:
        if f.name == TBB:
            path = Path(f.locate()).resolve()
            if path.is_file():
                return path.parent
    return None


def ecos_env(env: dict) -> dict:
    """``env`` with the tbb wheel's folder first in ``LD_LIBRARY_PATH``."""
    folder = tbb_dir()
    if folder is None:
        return dict(env)
    old = env.get("LD_LIBRARY_PATH")
    return {**env, "LD_LIBRARY_PATH": f"{folder}{os.pathsep}{old}" if old else str(folder)}


def import_ecospy():
    """``ecospy``, with libtbb loaded first; skip (with the reason) where it cannot load."""
    if importlib.util.find_spec("ecospy") is None:
        pytest.skip("ecospy (the test extra) is not installed")
    folder = tbb_dir()
    if folder is not None:
        ctypes.CDLL(str(folder / TBB), mode=ctypes.RTLD_GLOBAL)
    try:
        import ecospy
    except OSError as exc:
        pytest.skip(f"ecospy cannot load its library: {exc} (the test extra's tbb wheel provides {TBB})")
    return ecospy


def ecos_package_dir() -> Path:
    """ecospy's folder, found without importing it (the import needs libtbb)."""
    spec = importlib.util.find_spec("ecospy")
    if spec is None or spec.origin is None:
        pytest.skip("ecospy (the test extra) is not installed")
    return Path(spec.origin).parent


def ecos_binary(tmp_path: Path) -> Path:
    """A runnable copy of the wheel's ``ecos`` (pip installs it without its run bit)."""
    src = ecos_package_dir() / "binaries" / "ecos"
    if not src.is_file():
        pytest.skip("ecospy has no Linux ecos binary")
    exe = tmp_path / "ecos"
    shutil.copy2(src, exe)
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    ldd = subprocess.run(["ldd", str(exe)], capture_output=True, text=True, env=ecos_env(dict(os.environ)))
    missing = [ln.strip() for ln in ldd.stdout.splitlines() if "not found" in ln]
    if missing:
        pytest.skip(f"ecos needs libraries that are not there: {'; '.join(missing)}")
    return exe
