"""The co-simulation of the SSP systems through the FMUs and the master."""

import json
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest

import ftq_fmu
from ftq_fmu.closed_loop import LoopConfig, analytic_tracking_error, continuous_true_state, simulate
from ftq_fmu.core.trajectory import hover_reference
from ftq_fmu.systems import REPO, build_system, system_names, tuned_differentiator
from sspmaster.algorithm import gauss_seidel_order
from sspmaster.manipulators import ScheduledOverride
from sspmaster.ssp.archive import safe_extract

T10 = 10.0
TUNED = tuned_differentiator()


@pytest.fixture(scope="module")
def archives():
    return {name: build_system(name) for name in system_names()}


def compare(cosim, mono):
    shared = [c for c in mono.columns[1:] if c in cosim.results]
    assert len(shared) >= 30
    # relative to the column's scale: the tuned differentiator's d3X_hat peaks near 1e7 during T_max
    return max(float(np.max(np.abs(cosim[c] - mono[c])) / (1.0 + np.max(np.abs(mono[c])))) for c in shared)


@pytest.mark.parametrize(
    "name,cfg",
    [
        ("system", LoopConfig(t_end=T10, diff_gains=TUNED[0], diff_method=TUNED[1])),
        ("system_true", LoopConfig(mode="true", t_end=T10)),
        ("system_pid", LoopConfig(controller="pid", t_end=T10)),
    ],
)
def test_cosimulation_equals_monolithic_loop(archives, name, cfg):
    res = ftq_fmu.run(archives[name], stop=T10, variables="all")
    mono = simulate(cfg)
    assert np.array_equal(res.results.time, mono.time)
    assert compare(res, mono) <= 1e-9


@pytest.mark.slow
def test_true_state_cosimulation_matches_continuous_solution(archives):
    x0 = {"plant.X0": 0.5, "plant.Y0": -0.5, "plant.Z0": 0.3, "plant.psi0": 0.1}
    res = ftq_fmu.run(archives["system_true"], parameters=x0, stop=40.0)
    t = res.results.time[::50]
    cfg = LoopConfig(mode="true", x0=(0.5, -0.5, 0.3, 0.1) + (0.0,) * 8, t_end=40.0)
    _, states = continuous_true_state(cfg, t, rtol=1e-10, atol=1e-10)
    for i, (ch, e0, order) in enumerate((("X", 0.5, 4), ("Y", -0.5, 4), ("Z", 0.3, 4), ("psi", 0.1, 2))):
        assert np.max(np.abs(res[f"plant.{ch}"][::50] - states[:, i])) < 5e-4, ch
        err = res[f"plant.{ch}"][::50] - res[f"reference.{ch}_d"][::50]
        assert np.max(np.abs(err - analytic_tracking_error(t, e0, 2.0, order))) < 5e-4


def with_step_size_hint(archive: Path, component: str, seconds: float, dest: Path) -> Path:
    """A copy of ``archive`` whose SSD gives ``component`` an ``osp:StepSizeHint`` (libcosim's multi-rate)."""
    with zipfile.ZipFile(archive) as zf:
        entries = {i.filename: zf.read(i) for i in zf.infolist()}
    ssd = entries["SystemStructure.ssd"].decode()
    at = ssd.index("</ssd:Component>", ssd.index(f'<ssd:Component name="{component}"'))
    hint = (
        '<ssd:Annotations><ssc:Annotation type="com.opensimulationplatform">'
        f'<osp:StepSizeHint value="{seconds!r}"/></ssc:Annotation></ssd:Annotations>'
    )
    entries["SystemStructure.ssd"] = (ssd[:at] + hint + ssd[at:]).encode()
    with zipfile.ZipFile(dest, "w") as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
    return dest


@pytest.mark.slow
@pytest.mark.parametrize("controller_step", [None, 5e-3], ids=["single-rate", "controller-at-5ms"])
def test_libcosim_runs_the_same_system(archives, tmp_path, controller_step):
    """libcosim (a second, independent FMI host) gives the same trajectory as our Jacobi master, also
    with the controller stepping every 5 ms (osp:StepSizeHint, read by both)."""
    libcosimpy = pytest.importorskip("libcosimpy")  # in the test extra
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    n = 3000  # 3 s: through the hover hold and into tracking
    archive = archives["system"]
    if controller_step:
        archive = with_step_size_hint(archive, "controller", controller_step, tmp_path / "multi_rate.ssp")
    ex = CosimExecution.from_ssp_file(str(archive))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    idx = {s.name.decode(): s.index for s in ex.slave_infos()}
    names = {
        "plant": ["X", "Y", "Z", "psi", "theta", "phi"],
        "differentiator": ["X_hat", "d3X_hat", "psi_hat"],
        "controller": ["u1", "u2", "v1"],
    }
    if controller_step:  # libcosim's observer shows a slow component's outputs early (see test_general_master)
        del names["controller"]
    vrs = {c: {v.name.decode(): v.reference for v in ex.slave_variables(idx[c])} for c in names}
    rows = []
    for _ in range(n):
        assert ex.step()
        rows.append([x for c, ns in names.items() for x in obs.last_real_values(idx[c], [vrs[c][v] for v in ns])])
    ours = ftq_fmu.run(archive, stop=n * 1e-3, variables="all", build=controller_step is None)
    cols = [f"{c}.{v}" for c, ns in names.items() for v in ns]
    mine = np.array([ours[c][1:] for c in cols]).T
    theirs = np.array(rows)
    assert np.max(np.abs(mine - theirs)) <= 1e-9  # measured: 4e-11 with the controller at 5 ms
    if controller_step:
        single = ftq_fmu.run(archives["system"], stop=n * 1e-3, variables=cols, build=False)
        assert np.max(np.abs(np.array([single[c][1:] for c in cols]).T - mine)) > 1e-5  # the rate mattered
    assert np.max(np.abs(theirs[:, 0])) > 1e-6  # it moved
    assert libcosimpy is not None


@pytest.mark.slow
def test_default_system_tracks_the_reference(archives):
    res = ftq_fmu.run(archives["system"])
    assert res.n_steps == 40000 and res.step == 1e-3
    for ch in ("X", "Y", "Z", "psi"):
        assert res.metrics.rms[ch] <= 1e-3
        assert res.metrics.settling[ch] <= res.metrics.t_max
    assert res.metrics.t_max == pytest.approx(2.65)


def test_cli_writes_csv_and_summary(tmp_path):
    out = tmp_path / "run.csv"
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "master" / "run.py"),
            str(REPO / "system.ssp"),
            "--stop",
            "3",
            "--output",
            str(out),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    lines = out.read_text().splitlines()
    header = [h.strip('"') for h in lines[0].split(",")]
    assert header[0] == "time" and "plant.X" in header and "reference.X_d" in header and "plant.theta" in header
    assert len(lines) == 3001 + 1
    assert float(lines[1].split(",")[0]) == 0.0 and float(lines[-1].split(",")[0]) == 3.0


@pytest.mark.slow
def test_cli_summary_and_plot(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "master" / "run.py"),
            str(REPO / "ssp" / "system_pid.ssp"),
            "--stop",
            "12",
            "--plot",
            str(tmp_path / "p.png"),
            "--no-progress",
            "--decimation",
            "10",
            "-o",
            str(tmp_path / "p.csv"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert "RMS" in proc.stdout and (tmp_path / "p.png").stat().st_size > 10_000
    assert len((tmp_path / "p.csv").read_text().splitlines()) == 1201 + 1


def test_gauss_seidel_order_and_run(archives):
    res = ftq_fmu.run(archives["system_true"], stop=T10, algorithm="gauss-seidel", parameters={"plant.X0": 0.2})
    mono = simulate(LoopConfig(mode="true", t_end=T10, x0=(0.2,) + (0.0,) * 11))
    diff = np.max(np.abs(res["plant.X"] - mono["plant.X"]))
    assert 0 < diff < 1e-3  # a different coupling (no delay plant -> controller), same behaviour
    assert res.algorithm == "gauss-seidel"
    from sspmaster.ssp.reader import load_system, open_package

    with open_package(archives["system"]) as root:
        s = load_system(root)
    assert gauss_seidel_order(list(s.components), s.connections) == [
        "reference",
        "plant",
        "differentiator",
        "controller",
    ]


def test_impulse_override_matches_monolithic_disturbance(archives, tmp_path):
    scenario = tmp_path / "impulse.json"
    scenario.write_text(json.dumps({"override": [{"target": "plant.Fx", "value": 40.0, "start": 1.0, "end": 1.05}]}))
    res = ftq_fmu.run(archives["system_true"], stop=4.0, scenario=scenario, variables="all")
    mono = simulate(
        LoopConfig(
            mode="true", t_end=4.0, disturbance=lambda t: (40.0 if 1.0 <= t + 1e-9 < 1.05 else 0.0, 0, 0, 0, 0, 0)
        )
    )
    assert compare(res, mono) <= 1e-9
    assert np.max(np.abs(res["plant.X"] - res["reference.X_d"])) > 1e-2  # the kick is visible


def test_override_option_and_parameter_set(archives):
    res = ftq_fmu.run(
        archives["system_true"],
        stop=2.0,
        overrides=[ScheduledOverride("plant.Fy", -10.0, 0.5, 0.6)],
        parameters={"reference.trajectory": "hover", "reference.Y_end": 0.0},
    )
    assert res["reference.X_d"][-1] == 1.0 and res["plant.Y"][-1] < -1e-3  # pushed towards -Y


def test_ssd_folder_input_and_temp_cleanup(archives, tmp_path, monkeypatch):
    folder = tmp_path / "system"
    safe_extract(archives["system"], folder)
    private = tmp_path / "tmp"
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))
    a = ftq_fmu.run(folder, stop=1.0, build=False)
    b = ftq_fmu.run(archives["system"], stop=1.0)
    assert np.array_equal(a.results.data, b.results.data)
    assert list(private.iterdir()) == []


@pytest.mark.slow
def test_linear_transformation_on_a_connection(archives, tmp_path):
    folder = tmp_path / "lt"
    safe_extract(archives["system_true"], folder)
    ssd = folder / "SystemStructure.ssd"
    text = ssd.read_text()
    old = '<ssd:Connection startElement="reference" startConnector="X_d" endElement="controller" endConnector="X_d"/>'
    assert old in text
    new = old[:-2] + '><ssc:LinearTransformation factor="2.0" offset="0.5"/></ssd:Connection>'
    ssd.write_text(text.replace(old, new))
    res = ftq_fmu.run(folder, stop=40.0, build=False, variables=["plant.X"], decimation=100)
    assert res["plant.X"][-1] == pytest.approx(2.0 * 1.0 + 0.5, abs=1e-3)


def test_hover_reference_cosim(archives):
    res = ftq_fmu.run(
        archives["system_true"],
        stop=3.0,
        parameters={"reference.trajectory": "hover", "reference.Z_end": 0.0, "plant.Z0": 0.1},
        variables="all",
    )
    mono = simulate(
        LoopConfig(mode="true", t_end=3.0, reference=hover_reference(1.0, 1.0, 0.0, 1.0), x0=(0, 0, 0.1) + (0.0,) * 9)
    )
    assert compare(res, mono) <= 1e-9


def test_default_recording_is_what_the_summary_and_figure_need(archives, tmp_path):
    from ftq_fmu.api import DEFAULT_COLUMNS
    from ftq_fmu.metrics import run_metrics

    few = ftq_fmu.run(archives["system"], stop=1.0)
    every = ftq_fmu.run(archives["system"], stop=1.0, variables="all")
    from sspmaster.ssp.reader import load_system, open_package

    def outputs(archive):  # every output of every component, from the FMUs in the archive
        from fmpy import read_model_description

        with open_package(archive) as root:
            system = load_system(root)
            return [
                f"{name}.{v.name}"
                for name, comp in system.components.items()
                for v in read_model_description(str(comp.fmu_path)).modelVariables
                if v.causality == "output"
            ]

    assert few.results.columns[1:] == list(DEFAULT_COLUMNS) and every.results.columns[1:] == outputs(archives["system"])
    assert few.metrics == run_metrics(every.results)  # the summary needs nothing more
    pid = ftq_fmu.run(archives["system_pid"], stop=0.1).results.columns[1:]
    assert pid == [c for c in DEFAULT_COLUMNS if c in outputs(archives["system_pid"])]  # what it has of them


def test_streamed_run_keeps_memory_flat_and_gives_the_same_file_and_metrics(archives, tmp_path):
    """keep_results=False: no time series in memory, the CSV streamed (from another process when it
    is large), metrics computed block by block; all equal to the in-memory run's."""
    from ftq_fmu.metrics import MetricsAccumulator, run_metrics
    from sspmaster.timeseries import TimeSeries

    kept = ftq_fmu.run(archives["system"], stop=6.0, output=tmp_path / "kept.csv")
    streamed = ftq_fmu.run(archives["system"], stop=6.0, output=tmp_path / "streamed.csv", keep_results=False)
    assert streamed.results is None and streamed.columns == kept.results.columns
    assert (tmp_path / "streamed.csv").read_bytes() == (tmp_path / "kept.csv").read_bytes()
    assert TimeSeries.from_csv(tmp_path / "streamed.csv").data.shape == (6001, 27)
    assert streamed.metrics == kept.metrics
    whole = run_metrics(kept.results)
    acc = MetricsAccumulator()
    for a in range(0, 6001, 777):  # blocks that split the settling transients anywhere
        acc.update(TimeSeries(kept.results.columns, kept.results.data[a : a + 777]))
    blocks = acc.result()
    assert blocks.settling == whole.settling and blocks.max_error == whole.max_error
    assert blocks.rms == pytest.approx(whole.rms, rel=1e-12)


def test_a_renamed_component_keeps_its_metrics_and_figure(archives, tmp_path):
    """The project finds its parts by role (the FMU a component runs), not by the SSD's names: with
    the plant called ``quad`` and the controller ``fl`` the run records ``quad.X``, and its metrics
    and run figure are the original's."""
    with zipfile.ZipFile(archives["system"]) as zf:
        entries = {i.filename: zf.read(i) for i in zf.infolist()}
    ssd = entries["SystemStructure.ssd"].decode()
    for old, new in (("plant", "quad"), ("controller", "fl")):
        ssd = ssd.replace(f'name="{old}"', f'name="{new}"').replace(f'Element="{old}"', f'Element="{new}"')
    entries["SystemStructure.ssd"] = ssd.encode()
    renamed = tmp_path / "renamed.ssp"
    with zipfile.ZipFile(renamed, "w") as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
    ours = ftq_fmu.run(renamed, stop=4.0, build=False)
    theirs = ftq_fmu.run(archives["system"], stop=4.0, build=False)
    assert "quad.X" in ours.results.columns and "plant.X" not in ours.results.columns
    assert ours.roles == {
        "reference": "reference",
        "plant": "quad",
        "differentiator": "differentiator",
        "controller": "fl",
    }
    assert ours.metrics is not None and ours.metrics == theirs.metrics
    assert np.array_equal(ours["quad.X"], theirs["plant.X"])
    cmd = [sys.executable, str(REPO / "master" / "run.py"), str(renamed), "--no-build", "--stop", "4", "--plot"]
    proc = subprocess.run(
        [*cmd, str(tmp_path / "r.png"), "-o", str(tmp_path / "r.csv")], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert "settling time" in proc.stdout and (tmp_path / "r.png").stat().st_size > 10_000
