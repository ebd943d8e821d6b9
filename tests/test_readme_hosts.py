"""The recipes for using the FMUs in other tools (docs/fmus.md, and the README's short ones), run as
written from a folder of their own."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from builds import built
from ecos_host import ecos_binary

from ftq_fmu.fmu.build import c_compiler
from ftq_fmu.systems import REPO, archive_path, build_system, ensure_system

PAGE, SECTION = REPO / "docs" / "fmus.md", "## Using the FMUs in other tools"
README_SECTION = "## The FMUs in other tools"


def _fenced(path: Path, section: str) -> list[tuple[str, str]]:
    """(language, code) of every fenced block in ``section`` of ``path`` (to the next heading of its level)."""
    text = path.read_text()
    body = text[text.index(section) :]
    end = body.find("\n## ", len(section))
    return re.findall(r"```(bash|python)\n(.*?)```", body if end < 0 else body[:end], flags=re.S)


def recipes() -> list[tuple[str, str]]:
    """(language, code) of every fenced block of docs/fmus.md's recipes."""
    return _fenced(PAGE, SECTION)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory, build_kind) -> Path:
    """A folder with what the recipes name: fmus/, system.ssp and tests/ (links into the checkout),
    for each build: the everyday FMUs, and the portable ones (``--portable``) with their system."""
    fmus = built(build_kind)
    work = tmp_path_factory.mktemp(f"readme_hosts_{build_kind}")
    (work / "fmus").symlink_to(fmus[0].parent)
    if build_kind == "portable":
        system = build_system("system", dest=archive_path("system").with_name("system-portable.ssp"), portable=True)
    else:
        system = ensure_system(REPO / "system.ssp")
    (work / "system.ssp").symlink_to(system)
    (work / "tests").symlink_to(REPO / "tests")
    return work


def run(lang: str, code: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    cmd = [sys.executable, "-c", code] if lang == "python" else ["bash", "-euo", "pipefail", "-c", code]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def test_the_section_has_the_four_recipes():
    blocks = recipes()
    text = "\n".join(code for _, code in blocks)
    assert len(blocks) == 4
    for needle in ("fmpy simulate", "CosimExecution", "--parameterSet paper", "fmi2_host"):
        assert needle in text


def _block(needle: str) -> tuple[str, str]:
    return next(b for b in recipes() if needle in b[1])


def test_fmpy_recipe(workdir):
    proc = run(*_block("fmpy simulate"), workdir)
    assert proc.returncode == 0, proc.stderr
    assert len((workdir / "diff.csv").read_text().splitlines()) == 1002  # header + 1001 rows


def test_libcosimpy_recipe(workdir):
    pytest.importorskip("libcosimpy")
    proc = run(*_block("CosimExecution"), workdir)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "3.0 s"


@pytest.mark.slow
def test_ecos_recipe(workdir, tmp_path):
    ecos_binary(tmp_path)  # skips, with the reason, where ecos cannot run at all
    proc = run(*_block("--parameterSet paper"), workdir)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert len((workdir / "system.csv").read_text().splitlines()) == 3002  # header + 3001 rows


@pytest.mark.skipif(c_compiler() is None, reason="no C compiler")
def test_c_host_recipe(workdir):
    proc = run(*_block("fmi2_host"), workdir)
    assert proc.returncode == 0, proc.stderr
    rows = (workdir / "plant.csv").read_text().splitlines()
    from ftq_fmu.core.plant import VARIABLES

    assert len(rows) == 1001 and len(rows[0].split(",")) == 1 + len(VARIABLES.of("output"))  # time + every output


def test_the_readme_recipes(workdir):
    """The README's two short recipes (fmpy, libcosim) run as written."""
    blocks = _fenced(REPO / "README.md", README_SECTION)
    assert [lang for lang, _ in blocks] == ["bash", "python"]
    for lang, code in blocks:
        proc = run(lang, code, workdir)
        assert proc.returncode == 0, (code, proc.stderr[-2000:])
