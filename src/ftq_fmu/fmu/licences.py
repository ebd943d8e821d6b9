"""The licence texts an FMU carries under ``documentation/licenses/``: the project's, the exporter's
(pythonfmu, or pythonfmu3 for FMI 3.0: its binary is the FMU's), and CPython's where the FMU carries
the interpreter (a self-contained FMU); its ``documentation/index.html`` links each."""

from __future__ import annotations

import importlib.metadata
import sys
import sysconfig
import warnings
from pathlib import Path

from .vendoring import EXPORTER

FOLDER = "documentation/licenses"
_PYTHON = f"{sys.version_info.major}.{sys.version_info.minor}"


def _distribution_licence(name: str) -> str:
    """The licence file a distribution installs with its metadata (``LICENSE``, ``COPYING``)."""
    dist = importlib.metadata.distribution(name)
    for f in dist.files or ():
        if f.name.upper().startswith(("LICENSE", "LICENCE", "COPYING")):
            return f.read_text(encoding="utf-8")
    raise LookupError(f"{name} {dist.version} installed no licence file")


def _cpython_licence() -> str:
    """CPython's licence (the PSF License Agreement and its history) as this Python installed it:
    ``LICENSE.txt`` of its standard library, or its Debian copyright file."""
    candidates = [
        Path(sysconfig.get_paths()["stdlib"]) / "LICENSE.txt",
        Path(sys.base_prefix) / "share" / "doc" / f"python{_PYTHON}" / "copyright",
        Path(f"/usr/share/doc/libpython{_PYTHON}") / "copyright",
        Path(f"/usr/share/doc/python{_PYTHON}") / "copyright",
    ]
    for path in candidates:
        if path.is_file():
            return path.read_text(encoding="utf-8", errors="replace")
    warnings.warn(
        f"CPython {_PYTHON}'s licence text is not installed here (looked for {', '.join(map(str, candidates))}); "
        "the FMU carries a notice with its address instead",
        stacklevel=2,
    )
    return (
        f"CPython {_PYTHON} is distributed under the PSF License Agreement for Python {_PYTHON}; its full text, "
        f"and the licences of the software CPython incorporates: https://docs.python.org/{_PYTHON}/license.html\n"
    )


def licence_texts(fmi3: bool, carries_python: bool) -> dict[str, bytes]:
    """{path inside the FMU: text} of every licence the FMU must carry."""
    exporter = EXPORTER[3 if fmi3 else 2]
    texts = {
        "ftq-fmu.txt": (Path(__file__).resolve().parents[1] / "LICENSE").read_text(encoding="utf-8"),
        f"{exporter}.txt": _distribution_licence(exporter),
    }
    if carries_python:
        texts["CPython.txt"] = _cpython_licence()
    return {f"{FOLDER}/{name}": text.encode() for name, text in texts.items()}
