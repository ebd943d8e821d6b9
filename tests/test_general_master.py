"""The master as a general FMI 2.0 master: every type, terminate requests, system connectors, bare FMUs.

The FMUs are test slaves of our own (tests/fmus/ftq_types_slave.py, ftq_stopper_slave.py, built
with pythonfmu).  References: fmpy.simulate_fmu for one FMU, libcosim for connected systems, and
a step-by-step model of the Jacobi exchange where a feature (type conversion, mappings) has no
second host.
"""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu

from sspmaster.errors import SspError
from sspmaster.run import simulate
from sspmaster.timeseries import TimeSeries

H = 0.01
N = 50


def ssp(
    tmp: Path, fmu: Path, body: str, connectors: str = "", instances=("a", "b"), typed: bool = True, hints=None
) -> Path:
    """An .ssp with instances of the types FMU (connectors declared, typed or not) and ``body``;
    ``hints`` {instance: seconds} gives instances an ``osp:StepSizeHint`` (multi-rate)."""
    kinds = {
        "u": ("input", "Real"),
        "inc": ("input", "Integer"),
        "flag": ("input", "Boolean"),
        "tag": ("input", "String"),
        "x": ("output", "Real"),
        "count": ("output", "Integer"),
        "odd": ("output", "Boolean"),
        "label": ("output", "String"),
        "mode": ("output", "Integer"),
    }
    decl = "".join(
        f'<ssd:Connector name="{n}" kind="{k}">' + (f"<ssc:{t}/>" if typed else "") + "</ssd:Connector>"
        for n, (k, t) in kinds.items()
    )
    hints = hints or {}

    def hint(i: str) -> str:
        if i not in hints:
            return ""
        osp = (
            f'<ssc:Annotation type="com.opensimulationplatform"><osp:StepSizeHint value="{hints[i]}"/></ssc:Annotation>'
        )
        return f"<ssd:Annotations>{osp}</ssd:Annotations>"

    comps = "".join(
        f'<ssd:Component name="{i}" source="resources/types.fmu"><ssd:Connectors>{decl}</ssd:Connectors>'
        f"{hint(i)}</ssd:Component>"
        for i in instances
    )
    sysconn = f"<ssd:Connectors>{connectors}</ssd:Connectors>" if connectors else ""
    ssd = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
  xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
  xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations" version="1.0" name="types">
  <ssd:System name="types">{sysconn}<ssd:Elements>{comps}</ssd:Elements>
    <ssd:Connections>{body}</ssd:Connections></ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="{N * H}"><ssd:Annotations>
    <ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>
      <osp:FixedStepAlgorithm baseStepSize="{H}"/></osp:Algorithm></ssc:Annotation>
  </ssd:Annotations></ssd:DefaultExperiment>
</ssd:SystemStructureDescription>"""
    path = tmp / "types.ssp"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("SystemStructure.ssd", ssd)
        zf.write(fmu, "resources/types.fmu")
    return path


def conn(a, ac, b, bc, inner="") -> str:
    ends = (f'startElement="{a}" ' if a else "") + f'startConnector="{ac}" '
    ends += (f'endElement="{b}" ' if b else "") + f'endConnector="{bc}"'
    return f"<ssd:Connection {ends}>{inner}</ssd:Connection>" if inner else f"<ssd:Connection {ends}/>"


SAME_TYPES = (
    conn("a", "count", "b", "inc")
    + conn("a", "odd", "b", "flag")
    + conn("a", "label", "b", "tag")
    + conn("a", "x", "b", "u", '<ssc:LinearTransformation factor="2" offset="1"/>')
)


def test_bare_fmu_equals_fmpy(types_fmu):
    starts = {"u": 2.0, "inc": 3, "flag": False}
    ours = simulate(types_fmu, parameters={f"FtqTypes.{k}": v for k, v in starts.items()})
    theirs = simulate_fmu(str(types_fmu), start_values=starts)
    assert ours.unconnected_inputs == []  # a bare FMU's inputs are open by nature: no warning
    np.testing.assert_array_equal(ours["time"], theirs["time"])
    for name in ("x", "count", "odd", "mode"):
        np.testing.assert_allclose(ours[f"FtqTypes.{name}"], theirs[name].astype(float), rtol=0, atol=1e-12)
    assert list(ours["FtqTypes.label"][:3]) == ["n=0", "n=3", "n=6"]  # fmpy does not record strings


def test_csv_keeps_each_type_in_fmpys_format(types_fmu, tmp_path):
    out = tmp_path / "t.csv"
    simulate(types_fmu, parameters={"FtqTypes.tag": "k,1"}, output=out, stop=0.004)
    lines = out.read_text().splitlines()
    assert lines[0] == '"time","FtqTypes.x","FtqTypes.count","FtqTypes.odd","FtqTypes.label","FtqTypes.mode"'
    assert lines[2] == '0.002,0.0,1,True,"k,11",1'
    back = TimeSeries.from_csv(out)
    assert back.types[3] == "Boolean" and list(back["FtqTypes.label"]) == ["n=0", "k,11", "k,12"]


def libcosim_rows(archive: Path, read) -> np.ndarray:
    """N steps of ``archive`` in libcosim with a.u = 0.5; ``read(observer, index, value refs)`` per step."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    ex = CosimExecution.from_ssp_file(str(archive))
    idx = {s.name.decode(): s.index for s in ex.slave_infos()}
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(idx["a"])}
    ex.real_initial_value(idx["a"], vr["u"], 0.5)
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    rows = []
    for _ in range(N):
        assert ex.step()
        rows.append(read(obs, idx, vr))
    return np.array(rows, dtype=float)


def test_every_type_through_connections_matches_libcosim(types_fmu, tmp_path):
    """Integer, Boolean, String and Real (with a linear transformation) from a to b, against libcosim."""
    libcosimpy = pytest.importorskip("libcosimpy")

    archive = ssp(tmp_path, types_fmu, SAME_TYPES)
    ours = simulate(archive, parameters={"a.u": 0.5})

    def b_values(obs, idx, vr):
        b = idx["b"]
        return [
            obs.last_real_values(b, [vr["x"]])[0],
            obs.last_integer_values(b, [vr["count"]])[0],
            obs.last_boolean_values(b, [vr["odd"]])[0],
        ]

    theirs = libcosim_rows(archive, b_values)
    mine = np.column_stack([ours["b.x"][1:], ours["b.count"][1:], ours["b.odd"][1:]])
    assert np.max(np.abs(mine - theirs)) <= 1e-12
    assert ours["b.count"][-1] > 100 and ours["b.label"][-1].startswith("n=")  # b.tag came from a.label
    assert libcosimpy is not None


def test_multi_rate_matches_libcosim(types_fmu, tmp_path):
    """a steps every 2 base steps, b every 3 (osp:StepSizeHint), c every one: a -> b -> c.  libcosim's
    rule (a link carries a value at multiples of the lcm of its ends' factors; a slow component's
    inputs held over its step) gives c's trajectory at every point; a and b agree where all have
    finished a step (libcosim's observer shows a slow component's outputs from the end of the step it
    is in, ours the last finished step's)."""
    libcosimpy = pytest.importorskip("libcosimpy")

    body = conn("a", "count", "b", "inc") + conn("a", "x", "b", "u") + conn("b", "x", "c", "u")
    archive = ssp(tmp_path, types_fmu, body, instances=("a", "b", "c"), hints={"a": 2 * H, "b": 3 * H})
    ours = simulate(archive, parameters={"a.u": 0.5})
    theirs = libcosim_rows(archive, lambda obs, idx, vr: [obs.last_real_values(idx[i], [vr["x"]])[0] for i in "abc"])
    mine = np.column_stack([ours[f"{i}.x"][1:] for i in "abc"])
    assert np.max(np.abs(mine[:, 2] - theirs[:, 2])) <= 1e-12  # c, at every point
    common = np.arange(5, N, 6)  # after steps 6, 12, ...: a and b have both just finished a step
    assert np.max(np.abs(mine[common] - theirs[common])) <= 1e-12
    single = simulate(archive, parameters={"a.u": 0.5}, step_sizes={"a": H, "b": H})
    assert np.max(np.abs(single["c.x"] - ours["c.x"])) > 1e-4  # the rates changed the result
    changes = np.flatnonzero(np.diff(ours["b.x"])) + 1  # b's output is held between its steps
    assert changes.size > 5 and np.all(changes[:-1] % 3 == 0) and changes[-1] == N  # the last step: shortened
    assert libcosimpy is not None


def test_multi_rate_refusals_and_rounding(types_fmu, tmp_path):
    archive = ssp(tmp_path, types_fmu, conn("a", "x", "b", "u"), hints={"b": 2 * H})
    with pytest.raises(Exception, match="Gauss-Seidel steps every component at the base step"):
        simulate(archive, algorithm="gauss-seidel")
    with pytest.raises(SspError, match="step size for 'bb': no such component.*did you mean b"):
        simulate(archive, step_sizes={"bb": 0.02})
    with pytest.warns(UserWarning, match="steps at 0.02 s"):  # libcosim's rule: round down to a multiple
        simulate(archive, step_sizes={"b": 0.025})


def _jacobi_model(steps: int, a_u: float, speed: float):
    """The expected values of the conversion/mapping system, exchange by exchange (Jacobi, one-step delay)."""
    a = {"x": 0.0, "count": 0, "odd": False, "mode": 0}
    b = dict(a)
    rows = [(a["count"], b["x"], b["count"], b["odd"])]
    for _ in range(steps):
        b_u = float(a["count"])  # Integer -> Real
        b_flag = not a["odd"]  # BooleanMappingTransformation true <-> false
        b_inc = {0: 5}.get(a["mode"], a["mode"])  # IntegerMappingTransformation 0 -> 5, others unchanged
        a = {"x": a["x"] + H * speed, "count": a["count"] + 1}
        a |= {"odd": a["count"] % 2 == 1, "mode": a["count"] % 3}
        count = b["count"] + b_inc
        b = {"x": b["x"] + H * b_u, "count": count, "odd": b_flag or count % 2 == 1, "mode": count % 3}
        rows.append((a["count"], b["x"], b["count"], b["odd"]))
    return np.array(rows, dtype=float)


def test_conversions_mappings_and_system_connectors(types_fmu, tmp_path):
    body = (
        conn("a", "count", "b", "u")  # Integer -> Real
        + conn(
            "a",
            "odd",
            "b",
            "flag",
            '<ssc:BooleanMappingTransformation><ssc:MapEntry source="true" '
            'target="false"/><ssc:MapEntry source="false" target="true"/></ssc:BooleanMappingTransformation>',
        )
        + conn(
            "a",
            "mode",
            "b",
            "inc",
            '<ssc:IntegerMappingTransformation><ssc:MapEntry source="0" '
            'target="5"/></ssc:IntegerMappingTransformation>',
        )
        + conn("", "speed", "a", "u")
        + conn("b", "count", "", "total")
    )
    system = '<ssd:Connector name="speed" kind="input"><ssc:Real/></ssd:Connector>'
    system += '<ssd:Connector name="total" kind="output"><ssc:Integer/></ssd:Connector>'
    archive = ssp(tmp_path, types_fmu, body, system, typed=False)  # connector types come from the FMU
    ours = simulate(archive, parameters={"speed": 3.0})
    expected = _jacobi_model(N, 0.0, 3.0)
    mine = np.column_stack([ours["a.count"], ours["b.x"], ours["b.count"], ours["b.odd"]])
    np.testing.assert_allclose(mine, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ours["total"], ours["b.count"])  # a system output, under its own name
    assert ours["speed"][-1] == 3.0 and ours["a.x"][-1] == pytest.approx(N * H * 3.0)
    assert ours.unconnected_inputs == []  # a.inc, a.flag, a.tag, b.tag are open, but declared in the SSD


@pytest.mark.parametrize(
    "body, message",
    [
        (conn("a", "label", "b", "u"), r"type mismatch: String a\.label -> Real b\.u"),
        (conn("a", "x", "b", "inc"), r"type mismatch: Real a\.x -> Integer b\.inc"),
        (conn("a", "count", "b", "inc", '<ssc:LinearTransformation factor="2"/>'), "LinearTransformation needs"),
    ],
    ids=["String to Real", "Real to Integer", "linear on Integer"],
)
def test_other_type_mismatches_are_named_errors(types_fmu, tmp_path, body, message):
    for typed in (True, False):  # declared in the SSD, or found in the FMUs
        with pytest.raises(SspError, match=message):
            simulate(ssp(tmp_path, types_fmu, body, typed=typed))


def cosim_cli(*args) -> subprocess.CompletedProcess:
    """``python -m sspmaster ARGS``, the generic runner's command line."""
    return subprocess.run([sys.executable, "-m", "sspmaster", *map(str, args)], capture_output=True, text=True)


def test_terminate_request_ends_the_run_cleanly(stopper_fmu, tmp_path):
    out = tmp_path / "s.csv"
    proc = cosim_cli(stopper_fmu, "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert "FMU 'FtqStopper' asked to terminate" in proc.stdout and "t = 0.5 s" in proc.stdout
    ours = TimeSeries.from_csv(out)
    theirs = simulate_fmu(str(stopper_fmu))
    np.testing.assert_array_equal(ours.time, theirs["time"])  # the last point recorded, as fmpy does
    np.testing.assert_array_equal(ours["FtqStopper.steps"], theirs["steps"])


def test_terminate_request_in_a_system_names_the_fmu(stopper_fmu, types_fmu, tmp_path):
    res = simulate(stopper_fmu, parameters={"FtqStopper.stop_at": 0.1}, step=0.01)
    assert res.stopped_by == "FtqStopper" and res.end_time == pytest.approx(0.1)
    assert res.results.time[-1] == pytest.approx(0.1)


def test_set_on_a_connected_input_is_an_error_unless_asked(types_fmu, tmp_path):
    archive = ssp(tmp_path, types_fmu, SAME_TYPES)
    with pytest.raises(SspError, match=r"b\.inc is connected \(from a\.count\).*--override-connections"):
        simulate(archive, parameters={"b.inc": 7})
    res = simulate(archive, parameters={"b.inc": 7}, override_connections=True)
    assert res["b.count"][-1] == 7 * N


def test_declared_open_inputs_of_the_project_system_can_be_set(tmp_path):
    """The main system declares its open inputs (disturbances): no warning, and --set reaches them."""
    import ftq_fmu
    from ftq_fmu.core.params import QuadrotorParams

    m = QuadrotorParams().m
    calm = ftq_fmu.run("system.ssp", stop=0.5)
    pushed = ftq_fmu.run("system.ssp", stop=0.5, parameters={"plant.Fx": 2.0}, variables=["plant.X"])
    assert calm.unconnected_inputs == [] and pushed.unconnected_inputs == []
    # X'' = Fx / m during the hover hold: X(0.5) = 0.5 Fx/m t^2 (the disturbance acts from t = 0)
    assert pushed["plant.X"][-1] == pytest.approx(0.5 * 2.0 / m * 0.5**2, rel=1e-9)
    assert abs(calm["plant.X"][-1]) < 1e-9


@pytest.mark.parametrize(
    "args, message",
    [
        (["--decimation", "0"], "decimation must be a whole number >= 1"),
        (["--start", "10", "--stop", "5"], "stop time 5.0 must come after the start time 10.0"),
        (["--set", "FtqTypes.nope=1"], "has no variable 'nope'"),
        (["--set", "FtqTypes.inc=many"], "not a valid Integer"),
        (["--override", "FtqTypes.u=1@0.5:0.2"], "invalid"),
        (["--variables", "FtqTypes.u"], "cannot record"),
    ],
)
def test_command_line_mistakes_exit_2_with_the_cause(types_fmu, tmp_path, args, message):
    proc = cosim_cli(types_fmu, "-o", tmp_path / "x.csv", "-q", *args)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr and "Traceback" not in proc.stderr


def test_file_kind_mistakes_get_a_hint(tmp_path):
    ssd = tmp_path / "SystemStructure.ssd"
    ssd.write_text("<x/>")
    for path, hint in ((ssd, "pass the folder that holds it"), (tmp_path / "nope.ssp", "no such file")):
        proc = cosim_cli(path)
        assert proc.returncode == 2 and hint in proc.stderr, proc.stderr


def test_plot_draws_the_recorded_outputs_of_any_model(types_fmu, tmp_path):
    png = tmp_path / "out.png"
    proc = cosim_cli(types_fmu, "-o", tmp_path / "x.csv", "--plot", png, "-q")
    assert proc.returncode == 0, proc.stderr
    assert png.stat().st_size > 10_000


def test_a_sweep_can_vary_a_system_input(types_fmu, tmp_path):
    """The generic sweep engine (no study: nothing of the quadrotor) on a model of its own."""
    from ftq_fmu.sweep.engine import run_sweep
    from ftq_fmu.sweep.spec import SweepSpec

    system = '<ssd:Connector name="speed" kind="input"><ssc:Real/></ssd:Connector>'
    archive = ssp(tmp_path, types_fmu, conn("", "speed", "a", "u"), system)
    spec = SweepSpec(base=str(archive), parameters={"speed": {"values": [1.0, 2.0]}}, root=str(tmp_path))
    rows = run_sweep(spec, tmp_path / "out", executor="serial", progress=False).rows()
    assert [r["status"] for r in rows] == ["ok", "ok"] and [r["speed"] for r in rows] == ["1.0", "2.0"]
    assert all(float(r["sim_time"]) > 0 for r in rows) and "rms_X" not in rows[0]


def test_the_generic_master_imports_no_project_module(types_fmu, tmp_path):
    """``python -m sspmaster`` runs an FMU with nothing of the project loaded but its interpreter
    protocol (the plug-in the package's entry point names): no model core, no FMU build, no
    quadrotor metrics, plots or systems."""
    code = (
        "import sys\nfrom sspmaster.cli import run_main\n"
        f"code = run_main([{str(types_fmu)!r}, '--stop', '0.05', '-q', '-o', {str(tmp_path / 'a.csv')!r}])\n"
        "plug_in = ('ftq_fmu', 'ftq_fmu.fmu', 'ftq_fmu.fmu.protocol')\n"
        "print(code, sorted(m for m in sys.modules if m.startswith('ftq_fmu') and m not in plug_in))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[0] == "0" and proc.stdout.strip().endswith("[]"), proc.stdout
    assert (tmp_path / "a.csv").is_file()


def test_checking_a_system_instantiates_nothing(types_fmu, tmp_path, monkeypatch):
    """``check_system`` (the archive build's check) and the sweep's spec check read the model
    descriptions only: no FMU binary is loaded, and a mistake is still found."""
    from sspmaster import simulator
    from sspmaster.run import check_system
    from sspmaster.ssp.reader import open_package

    def refuse(self, *args):
        raise AssertionError(f"{self.name}'s binary was loaded")

    monkeypatch.setattr(simulator.Simulator, "load", refuse)  # what instantiate does first, in both FMI versions
    good = ssp(tmp_path, types_fmu, conn("a", "x", "b", "u"))
    with open_package(good) as root:
        assert check_system(root) == ()
    (tmp_path / "bad").mkdir()
    bad = ssp(tmp_path / "bad", types_fmu, conn("a", "x", "b", "uu"))
    with open_package(bad) as root, pytest.raises(SspError, match="uu"):
        check_system(root)
