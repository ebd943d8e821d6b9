"""The two builds a user makes of the project's FMUs, for tests that run on both."""

from __future__ import annotations

from pathlib import Path

#: the everyday build (``python -m ftq_fmu.fmu.build``) and the distribution one for older Linux
#: (``--portable``: zig and a carried CPython for glibc 2.17)
BUILD_KINDS = ("everyday", "portable")


def built(kind: str, fmi: int = 2) -> list[Path]:
    """The FMUs of build ``kind`` and FMI version ``fmi``; a portable build that came out everyday
    (no zig) fails the test rather than pass on the wrong FMUs."""
    from ftq_fmu.fmu.build import build, default_dest

    fmus = build(fmi=fmi, portable=kind == "portable")
    assert {p.parent for p in fmus} == {default_dest(fmi, kind == "portable")}, fmus
    return fmus
