"""The README and docs/ as a user reads them: short, every relative link resolving, no development
history, the FMU reference equal to what the FMUs declare, and the headline caption's numbers equal to
what its command prints."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from ftq_fmu.systems import REPO

DOCS = sorted((REPO / "docs").glob("*.md"))
PAGES = [REPO / "README.md", *DOCS]


def _links(path: Path) -> list[str]:
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)  # not inside code
    return re.findall(r"\]\(([^)\s]+)\)", text)


def _anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to dashes."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    for link in _links(page):
        if re.match(r"[a-z]+:", link):  # http:, mailto: ...
            continue
        target, _, anchor = link.partition("#")
        path = (page.parent / target) if target else page
        assert path.exists(), f"{page.name}: {link} does not exist"
        if anchor:
            headings = re.findall(r"(?m)^#+ (.+)$", path.read_text())
            assert anchor in {_anchor(h) for h in headings}, f"{page.name}: no heading for #{anchor}"


def test_the_readme_is_short_and_links_every_page():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= 300
    for page in DOCS:
        assert f"docs/{page.name}" in text, f"the README does not lead to {page.name}"


#: what development history looks like in prose: commit hashes, issue numbers, before/after, diaries
HISTORY = [
    r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*\d)[0-9a-f]{7,40}\b",
    r"\bissue \d+",
    r"#\d{2}\b",
    r"\bbefore / now\b|\bbefore/now\b|\bused to\b|\bno longer\b|\bas before\b",
    r"\b(?:quiet|noisy|busy) hour\b",
    r"\bthis session\b|\blast session\b|\byesterday\b",
]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_no_development_history(page):
    text = page.read_text()
    for pattern in HISTORY:
        found = re.search(pattern, text, flags=re.I)
        assert found is None, f"{page.name}: {found.group(0)!r} reads as history"


def test_the_fmu_reference_is_what_the_fmus_declare():
    from fmpy import read_model_description

    from ftq_fmu.fmu.build import build
    from ftq_fmu.fmu.documentation import reference_markdown

    made = reference_markdown([read_model_description(str(p)) for p in build()])
    assert (REPO / "docs" / "fmu-reference.md").read_text() == made, (
        "docs/fmu-reference.md is stale: python -m ftq_fmu.fmu.documentation --out docs/fmu-reference.md"
    )


@pytest.mark.slow
def test_the_headline_caption_is_what_its_command_prints(tmp_path):
    """The README's caption names its command; run it (the figure into a scratch folder) and compare
    T_max and the RMS tracking errors it prints with the caption's."""
    text = (REPO / "README.md").read_text()
    caption = text[text.index("<!-- caption:") :].split("\n\n")[0]
    cmd = re.search(r"<!-- caption: (.*?) -->", caption).group(1)
    assert cmd == "python master/run.py system.ssp --plot docs/system.png"
    args = [sys.executable, str(REPO / "master" / "run.py"), "system.ssp", "--no-progress"]
    args += ["--plot", str(tmp_path / "system.png"), "--output", str(tmp_path / "system.csv")]
    proc = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, env=dict(os.environ), timeout=600)
    assert proc.returncode == 0, proc.stderr
    rms = {ch: float(v) for ch, v in re.findall(r"^\s+(X|Y|Z): (\S+) /", proc.stdout, flags=re.M)}
    shown = {ch: float(v) for v, ch in re.findall(r"(\S+) m on (X|Y|Z)", caption)}
    assert shown == rms, (shown, proc.stdout)
    t_max = re.search(r"vs T_max = (\S+) s", proc.stdout).group(1)
    assert f"T_max = {t_max} s" in caption
    assert re.search(r"after t = (\S+) s", proc.stdout).group(1) in caption
    assert (tmp_path / "system.png").stat().st_size > 50_000


#: every command a user types, as the README and docs/ show it
COMMANDS = [
    "ftq-run",
    "ftq-tune",
    "ftq-sweep",
    "ftq-figures",
    "python -m sspmaster",
    "python -m ftq_fmu",
    "python master/run.py",
    "python -m ftq_fmu.sweep",
    "python -m ftq_fmu.systems",
    "python -m ftq_fmu.fmu.build",
    "python -m ftq_fmu.fmu.documentation",
    "python -m ftq_fmu.blocks",
    "python -m ftq_fmu.stability",
]


#: the commands with ``--version`` (the first eight: the project's console scripts, its run command, the
#: engine's and the sweep's)
VERSIONED = set(COMMANDS[:8])


def _options_without_help(text: str) -> list[str]:
    """Option lines of an argparse help with no text after them nor below them."""
    lines = text.splitlines()
    bare = []
    for i, line in enumerate(lines):
        if not re.match(r"^  -", line):
            continue
        described = re.search(r"\S\s{2,}\S", line.strip()) is not None
        below = i + 1 < len(lines) and re.match(r"^ {4,}\S", lines[i + 1]) and not lines[i + 1].lstrip().startswith("-")
        if not (described or below):
            bare.append(line.strip())
    return bare


@pytest.mark.parametrize("command", COMMANDS)
def test_every_help_names_its_command_its_options_and_its_exit_codes(command):
    args = command.split()
    if args[0] == "python":
        args[0] = sys.executable
    else:
        args[0] = str(Path(sys.executable).parent / args[0])
    proc = subprocess.run([*args, "--help"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert text.startswith(f"usage: {command} "), text.splitlines()[0]
    assert "exit codes" in text and "``" not in text
    assert _options_without_help(text) == [], command
    if command in VERSIONED:
        import ftq_fmu

        version = subprocess.run([*args, "--version"], cwd=REPO, capture_output=True, text=True, timeout=60)
        assert version.returncode == 0 and version.stdout.strip() == f"{command} {ftq_fmu.__version__}", version
