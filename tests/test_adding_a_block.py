"""The living example of the README's "Adding a block": a wind-gust FMU feeding the plant.

The block's four files live in ``tests/blocks/wind_gust/``: its core module with its table
(``wind_gust.py`` -> ``src/ftq_fmu/core/``), its slave script (-> ``src/ftq_fmu/fmu/slaves/``),
its parameter set (-> ``ssp/parameters/``) and a system that uses it (-> ``ssp/systems/``).  The
test drops them into a copy of the checkout, edits nothing there, and runs the system the way a
user would (``python master/run.py system_wind.ssp``): the FMU list, the start values, the table
printout and the archive all find the new block.  The run is then checked against the analytic
response of the free quadrotor to the gust.
"""

import csv
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BLOCK = Path(__file__).resolve().parent / "blocks" / "wind_gust"
#: where each of the block's files goes in a checkout: the whole of "adding a block"
PLACES = {
    "wind_gust.py": "src/ftq_fmu/core",
    "ftq_wind_gust_slave.py": "src/ftq_fmu/fmu/slaves",
    "wind_gust.ssv": "ssp/parameters",
    "system_wind.ssd": "ssp/systems",
}
A_X, A_Y, TAU, T_ON = 0.2, 0.1, 0.5, 1.0  # wind_gust.ssv and the table's defaults


@pytest.fixture(scope="module")
def checkout(tmp_path_factory) -> Path:
    """A copy of the checkout with the block's files added, and nothing else changed."""
    root = tmp_path_factory.mktemp("with_wind_gust")
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.fmu", "*.ssp")
    for part in ("src", "ssp", "master"):
        shutil.copytree(REPO / part, root / part, ignore=ignore)
    shutil.copy2(REPO / "pyproject.toml", root)
    for name, place in PLACES.items():
        assert not (root / place / name).exists(), f"{name} would replace a file"
        shutil.copy2(BLOCK / name, root / place / name)
    return root


def _python(checkout: Path, *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(checkout / "src")}
    for var in ("FTQ_FMU_DIR", "FTQ_BUILD_DIR"):
        env.pop(var, None)  # the copy builds its FMUs into its own fmus/
    return subprocess.run(
        [sys.executable, *args], cwd=checkout, env=env, capture_output=True, text=True, timeout=timeout
    )


def test_the_new_block_is_found_not_registered(checkout):
    code = (
        "import ftq_fmu, ftq_fmu.api as api, ftq_fmu.blocks as b, ftq_fmu.fmu.catalog as c;"
        "print(ftq_fmu.__file__); print(c.SPECS['FtqWindGust']); print(sorted(b.tables()));"
        "print(c.paper_sets()['FtqWindGust']); print(api.ROLES['FtqWindGust'])"
    )
    proc = _python(checkout, "-c", code)
    assert proc.returncode == 0, proc.stderr
    where, spec, tables, paper_set, role = proc.stdout.splitlines()
    assert where.startswith(str(checkout)), where  # the copy, not the installed package
    assert "ftq_wind_gust_slave.py" in spec and "core='wind_gust'" in spec
    assert "wind_gust" in tables
    assert paper_set == "wind_gust.ssv"  # the set its component binds first, read from the SSD
    assert role == "wind"
    table = _python(checkout, "-m", "ftq_fmu.blocks", "wind_gust")
    assert table.returncode == 0 and "| `A_Fx` | parameter | Real | 0.0 | N |" in table.stdout


def _gust_position(t: float, amplitude: float, mass: float) -> float:
    """X(t) of a free body of mass m at rest under F = A (1 - exp(-(t - t_on) / tau)), t >= t_on."""
    s = max(0.0, t - T_ON)
    return amplitude / mass * (s * s / 2 - TAU * s + TAU * TAU * (1 - math.exp(-s / TAU)))


@pytest.mark.slow
def test_the_gust_pushes_the_plant_as_the_analytic_response(checkout):
    out = checkout / "results" / "wind.csv"
    proc = _python(
        checkout, "master/run.py", "system_wind.ssp", "--variables", "all", "-o", str(out), "--quiet", "--no-progress"
    )
    assert proc.returncode == 0, proc.stderr
    assert (checkout / "fmus" / "FtqWindGust.fmu").is_file()  # built because the system uses it
    with open(out) as f:
        rows = list(csv.DictReader(f))
    from ftq_fmu.core.params import QuadrotorParams

    p = QuadrotorParams()
    t = [float(r["time"]) for r in rows]
    assert t[-1] == pytest.approx(4.0)
    for r, tk in zip(rows, t):
        fx = float(r["gust.Fx"])
        assert fx == pytest.approx(A_X * (1 - math.exp(-(tk - T_ON) / TAU)) if tk > T_ON else 0.0, abs=1e-12)
    for name, amplitude in (("X", A_X), ("Y", A_Y)):
        x = [float(r[f"plant.{name}"]) for r in rows]
        assert all(v == 0.0 for v, tk in zip(x, t) if tk <= T_ON)  # nothing moves before the gust
        # the plant sees the gust's samples held over each step (Jacobi): within h/2 of the response
        expected = _gust_position(t[-1], amplitude, p.m)
        assert x[-1] == pytest.approx(expected, rel=2e-3), name
        assert x[-1] > 0.01  # a real displacement, not a rounding error
    z = float(rows[-1]["plant.Z"])
    assert z == pytest.approx(p.g * t[-1] ** 2 / 2, rel=1e-9)  # no thrust: free fall (z down)
