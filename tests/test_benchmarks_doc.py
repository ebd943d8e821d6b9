"""docs/benchmarks.md as benchmarks/run_all.py writes it, and the runner's plan: cheap checks, no
benchmark is run."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
RUNNER = REPO / "benchmarks" / "run_all.py"
PAGE = REPO / "docs" / "benchmarks.md"
SCRIPTS = sorted(p.name for p in (REPO / "benchmarks").glob("*.py") if p.name != RUNNER.name)


@pytest.fixture(scope="module")
def plan() -> dict[str, tuple[str, str]]:
    """script -> ("run" or "skip", the rest of its line) from ``run_all.py --list``."""
    proc = subprocess.run([sys.executable, str(RUNNER), "--list"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    found = {}
    for line in proc.stdout.splitlines():
        m = re.match(r"(run|skip)\s+(\S+\.py)\s+(.*)$", line)
        if m:
            found[m.group(2)] = (m.group(1), m.group(3).strip())
    return found


def test_list_names_every_script_as_run_or_skipped_with_a_reason(plan):
    assert sorted(plan) == SCRIPTS
    for name, (status, rest) in plan.items():
        if status == "run":
            assert re.match(r"~\s*\d+ s", rest), (name, rest)  # with its estimated time
        else:
            assert len(rest) > 10, f"{name} is skipped with no reason"


def test_list_runs_nothing(tmp_path):
    out = tmp_path / "page.md"
    proc = subprocess.run(
        [sys.executable, str(RUNNER), "--list", "--out", str(out)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0 and not out.exists()
    assert "estimated total" in proc.stdout


def test_the_page_has_its_header():
    text = PAGE.read_text()
    assert text.startswith("# Benchmarks")
    head = text.split("\n## ", 1)[0]
    assert re.search(r"\| command \| `python benchmarks/run_all\.py[^`]*` \|", head)
    assert re.search(r"\| date \| \d{4}-\d{2}-\d{2} \|", head)
    for field in ("CPU", "cores", "memory", "Python", "OS", "load average at start", "total time"):
        assert re.search(rf"\| {re.escape(field)}[^|]* \| \S", head), field
    assert not re.search(r"\b\d{1,2}:\d{2}(:\d{2})?\b", head), "the page gives no time of day"


def test_the_page_has_a_section_for_every_script_the_runner_runs(plan):
    text = PAGE.read_text()
    sections = set(re.findall(r"(?m)^## `benchmarks/(\S+\.py)`", text))
    ran = set(re.findall(r"(?m)^\| `(\S+\.py)` \| (?:ran|failed|stopped)", text))
    skipped = set(re.findall(r"(?m)^\| `(\S+\.py)` \| skipped: \S", text))
    assert sections == ran
    assert ran | skipped == set(SCRIPTS), "every script is in the page, run or skipped with a reason"
    for name, (status, _) in plan.items():
        if status == "run":
            assert name in sections or name in skipped, name


def test_the_page_names_no_commit():
    text = PAGE.read_text()
    found = re.search(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*\d)[0-9a-f]{7,40}\b", text, flags=re.I)
    assert found is None, found
