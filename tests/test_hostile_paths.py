"""The master where folders and component names hold the characters users have.

The FMUs get their resource location from fmpy as a percent-encoded file URI: a temporary folder
(``TMPDIR``) holding ``é``, ``#``, ``%``, ``[``, ``,`` or a space, and components named ``référence``
or ``r,ef``, must run as a plain folder and plain names do, to the same bits."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from ftq_fmu.systems import REPO, build_system

STOP = "0.3"


def _run(archive: Path, out: Path, tmpdir: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if tmpdir is not None:
        tmpdir.mkdir(parents=True, exist_ok=True)
        env["TMPDIR"] = str(tmpdir)
    cmd = [sys.executable, str(REPO / "master" / "run.py"), str(archive), "--stop", STOP, "-o", str(out), "--quiet"]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)


def _rows(path: Path) -> list[list[str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.reader(f))


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """The system run with a plain temporary folder: the rows every other run must give."""
    archive = build_system("system")
    out = tmp_path_factory.mktemp("plain") / "out.csv"
    proc = _run(archive, out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return archive, _rows(out)


def test_a_temporary_folder_with_the_characters_users_have(plain, tmp_path):
    archive, rows = plain
    proc = _run(archive, tmp_path / "out.csv", tmp_path / "tmp é#%[,' x")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert _rows(tmp_path / "out.csv") == rows
    assert not list(tmp_path.glob("*.part"))


@pytest.mark.parametrize("name", ["référence", "r,ef"])
def test_a_component_named_with_the_characters_users_have(plain, tmp_path, name):
    archive, rows = plain
    renamed = tmp_path / "renamed.ssp"
    with zipfile.ZipFile(archive) as src, zipfile.ZipFile(renamed, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "SystemStructure.ssd":
                data = data.decode("utf-8").replace('"reference"', f'"{name}"').encode("utf-8")
            dst.writestr(info, data)
    proc = _run(renamed, tmp_path / "out.csv")
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = _rows(tmp_path / "out.csv")
    assert got[0] == [c.replace("reference.", f"{name}.", 1) for c in rows[0]]
    assert any(c.startswith(f"{name}.") for c in got[0])
    assert got[1:] == rows[1:]
