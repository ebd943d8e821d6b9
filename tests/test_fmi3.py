"""FMI 3.0 co-simulation FMUs in the master (``sspmaster/fmi3.py``), against fmpy and in a mixed system.

The FMU is our own (``tests/fmus/ftq_types3_slave.py``, built with pythonfmu3): Float64 scalars
and arrays, Int32, Int64, UInt64 (beyond 2**53, where a float would round), Boolean, String, an
array parameter set by element, and a terminate request.
"""

import csv
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import simulate_fmu

from sspmaster.errors import SspError
from sspmaster.run import open_model, run_system

REPO = Path(__file__).resolve().parents[1]
SET = {"u": 1.0, "k": 3, "tag": "q"}


@pytest.fixture(scope="module")
def fmu3(tmp_path_factory) -> Path:
    dest = tmp_path_factory.mktemp("fmu3")
    script = REPO / "tests" / "fmus" / "ftq_types3_slave.py"
    subprocess.run(
        [sys.executable, "-m", "pythonfmu3", "build", "-f", str(script), "-d", str(dest)],
        check=True,
        capture_output=True,
    )
    return dest / "FtqTypes3.fmu"


def _run(path: Path, tmp_path: Path, **kwargs):
    out = tmp_path / "out.csv"
    with open_model(path) as system:
        res = run_system(system, output=out, variables="all", **kwargs)
    with open(out) as f:
        return res, list(csv.DictReader(f))


def test_an_fmi3_fmu_matches_fmpy(fmu3, tmp_path):
    params = {f"FtqTypes3.{k}": v for k, v in SET.items()} | {"FtqTypes3.gains[2]": 5.0}
    _, rows = _run(fmu3, tmp_path, stop=0.02, step=1e-3, parameters=params)
    ref = simulate_fmu(str(fmu3), stop_time=0.02, output_interval=1e-3, start_values={**SET, "gains": [1.0, 5.0, 3.0]})
    assert len(rows) == len(ref) == 21
    for row, r in zip(rows, ref):
        assert float(row["time"]) == pytest.approx(r["time"], abs=1e-12)
        for name in ("count", "big", "ubig"):  # exact integers, 2**62 + n included
            assert int(row[f"FtqTypes3.{name}"]) == int(r[name]), name
        assert (row["FtqTypes3.odd"] == "True") == bool(r["odd"])
        # reals: fmpy steps by differences of its output grid, we by h: the same sums to 1e-15
        assert float(row["FtqTypes3.x"]) == pytest.approx(r["x"], rel=1e-12, abs=1e-15)
        for i in range(3):  # one column per array element
            assert float(row[f"FtqTypes3.y[{i + 1}]"]) == pytest.approx(r["y"][i], rel=1e-12, abs=1e-15)
    assert rows[-1]["FtqTypes3.label"] == f"q{int(ref[-1]['count'])}"
    assert int(rows[-1]["FtqTypes3.ubig"]) == 2**62 + 3 * 20  # beyond a float's 53 bits


def test_terminate_simulation_ends_the_run_at_its_time(fmu3, tmp_path):
    res, rows = _run(fmu3, tmp_path, stop=0.02, step=1e-3, parameters={"FtqTypes3.stop_at": 0.005})
    assert res.stopped_by == "FtqTypes3"
    assert float(rows[-1]["time"]) == pytest.approx(0.005) and int(rows[-1]["FtqTypes3.count"]) == 5


def test_an_unknown_array_element_is_named(fmu3, tmp_path):
    with pytest.raises(SspError, match=r"gains\[4\]"):
        _run(fmu3, tmp_path, stop=0.002, step=1e-3, parameters={"FtqTypes3.gains[4]": 1.0})


SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
  xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0" name="mixed">
  <ssd:System name="mixed">
    <ssd:Elements>
      <ssd:Component name="two" source="resources/FtqTypes.fmu">
        <ssd:Connectors>
          <ssd:Connector name="x" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="count" kind="output"><ssc:Integer/></ssd:Connector>
          <ssd:Connector name="label" kind="output"><ssc:String/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="three" source="resources/FtqTypes3.fmu">
        <ssd:Connectors>
          <ssd:Connector name="u" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="k" kind="input"><ssc:Integer/></ssd:Connector>
          <ssd:Connector name="tag" kind="input"><ssc:String/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="two" startConnector="x" endElement="three" endConnector="u"/>
      <ssd:Connection startElement="two" startConnector="count" endElement="three" endConnector="k"/>
      <ssd:Connection startElement="two" startConnector="label" endElement="three" endConnector="tag"/>
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="0.05"/>
</ssd:SystemStructureDescription>
"""


def test_a_system_mixes_fmi2_and_fmi3_fmus(fmu3, types_fmu, tmp_path):
    """FMI 2.0 Real, Integer and String outputs feed FMI 3.0 Float64, Int32 and String inputs."""
    root = tmp_path / "mixed"
    (root / "resources").mkdir(parents=True)
    (root / "SystemStructure.ssd").write_text(SSD)
    for fmu in (fmu3, types_fmu):
        (root / "resources" / Path(fmu).name).write_bytes(Path(fmu).read_bytes())
    _, rows = _run(root, tmp_path, stop=0.05, step=1e-3, parameters={"two.u": 2.0})
    h = 1e-3
    for a, b in zip(rows, rows[1:]):  # Jacobi: three steps from what two published at t_k
        assert int(b["three.count"]) == int(a["three.count"]) + int(a["two.count"])
        assert float(b["three.x"]) == float(a["three.x"]) + h * float(a["two.x"])
        assert b["three.label"] == f"{a['two.label']}{b['three.count']}"
    assert float(rows[-1]["three.x"]) > 0 and int(rows[-1]["three.count"]) > 1000


def test_the_command_line_runs_an_fmi3_fmu_and_exits_cleanly(fmu3, tmp_path):
    """pythonfmu3's binary has pythonfmu's use-after-free at process exit; the exit fix covers it."""
    out = tmp_path / "cli.csv"
    cmd = [sys.executable, str(REPO / "master" / "run.py"), str(fmu3), "--stop", "0.01", "-o", str(out), "--quiet"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr  # 134 (abort in free) without the fix
    assert out.read_text().splitlines()[0].startswith('"time","FtqTypes3.x","FtqTypes3.y[1]"')
