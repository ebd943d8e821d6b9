"""Sweeps: identical metrics on every executor, resume after a kill, failures recorded."""

import subprocess
import sys
import time

import pytest

from ftq_fmu.studies import OPTIONS, load_spec, run_sweep
from ftq_fmu.sweep.spec import SweepSpec, SweepSpecError
from ftq_fmu.systems import REPO

METRIC_KEYS = ["status", "rms_X", "rms_psi", "settle_X", "settle_psi", "max_theta_deg", "passed"]


def small(**kw):
    base = dict(
        base="ssp/system_true.ssp",
        stop=1.5,
        options={**OPTIONS, "t_from": 1.0},
        parameters={
            "plant.X0": {"values": [0.1, 0.2]},
            "plant.Y0": {"values": [0.0, 0.3]},
            "plant.noise_amplitude": {"values": [1e-3]},
        },
    )
    base.update(kw)
    return SweepSpec(**base, root=str(REPO))


def metrics(store):
    return {r["case"]: {k: r[k] for k in METRIC_KEYS} for r in store.rows()}


@pytest.mark.slow
def test_same_metrics_on_every_executor(tmp_path):
    spec = small()
    serial = metrics(run_sweep(spec, tmp_path / "serial", "serial", progress=False))
    procs = metrics(run_sweep(spec, tmp_path / "procs", "process", workers=2, progress=False))
    pytest.importorskip("distributed")
    dask = metrics(run_sweep(spec, tmp_path / "dask", "dask", workers=2, progress=False))
    assert len(serial) == 4 and all(v["status"] == "ok" for v in serial.values())
    assert serial == procs == dask
    assert len({(v["rms_X"], v["max_theta_deg"]) for v in serial.values()}) == 4  # the cases really differ


def test_kill_and_resume_recomputes_nothing(tmp_path):
    spec_file = tmp_path / "resume.toml"
    spec_file.write_text(
        f'base = "{REPO / "ssp" / "system_true.ssp"}"\nstop = 2.0\n'
        '[parameters]\n"plant.X0" = { grid = { start = 0.0, stop = 0.5, num = 6 } }\n'
    )
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ftq_fmu.studies",
            str(spec_file),
            "--out",
            str(out),
            "--executor",
            "serial",
            "--quiet",
            "--no-plot",
        ]
    )
    metrics_csv = out / "metrics.csv"
    deadline = time.time() + 120
    while time.time() < deadline:
        if metrics_csv.exists() and len(metrics_csv.read_text().splitlines()) >= 3:  # header + 2 cases
            break
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    rows_before = [line for line in metrics_csv.read_text().splitlines()[1:] if line]
    assert 2 <= len(rows_before) < 6
    store = run_sweep(load_spec(spec_file), out, "serial", progress=False)
    rows_after = [line for line in metrics_csv.read_text().splitlines()[1:] if line]
    assert rows_after[: len(rows_before)] == rows_before  # finished cases kept, not recomputed
    assert sorted(r["case"] for r in store.rows()) == [f"c{i:04d}" for i in range(6)]  # each exactly once


def test_failing_case_is_recorded_and_the_rest_completes(tmp_path):
    spec = small(parameters={"plant.substeps": {"values": [1, 0, 2]}})
    store = run_sweep(spec, tmp_path / "fail", "process", workers=2, progress=False)
    rows = {r["case"]: r for r in store.rows()}
    assert len(rows) == 3
    assert rows["c0001"]["status"] == "failed" and "plant" in rows["c0001"]["error"]
    assert "substeps" in rows["c0001"]["error"]
    assert rows["c0000"]["status"] == rows["c0002"]["status"] == "ok"


def test_spec_errors_and_cli(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "system.ssp"\n[parameters]\n"nodot" = { values = [1] }\n')
    load_spec(bad)  # a bare name may be a system input: the FMUs decide, before the first case
    proc = subprocess.run(
        [sys.executable, "-m", "ftq_fmu.studies", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "no component.variable and no system input 'nodot'" in proc.stderr
    unknown = tmp_path / "unknown.toml"
    unknown.write_text('base = "system.ssp"\n[parameters]\n"plant.X0" = { colours = [1] }\n')
    with pytest.raises(SweepSpecError, match="unknown kind"):
        load_spec(unknown)
    spec = load_spec(REPO / "sweeps" / "noise_mc.toml")
    cases = spec.cases()
    assert len(cases) == 16 and len({c.params["plant.noise_seed"] for c in cases}) == 16
    assert [c.params for c in cases] == [c.params for c in load_spec(REPO / "sweeps" / "noise_mc.toml").cases()]


def test_example_sweeps_parse():
    sizes = {p.stem: len(load_spec(p).cases()) for p in (REPO / "sweeps").glob("*.toml")}
    assert sizes["smoke"] == 4 and sizes["alpha_mu"] == 9 and sizes["h_substeps"] == 12


@pytest.mark.slow
def test_cli_runs_smoke_with_plots(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "ftq_fmu.studies",
            str(REPO / "sweeps" / "smoke.toml"),
            "--out",
            str(tmp_path / "s"),
            "--workers",
            "2",
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "s" / "metrics.csv").exists() and (tmp_path / "s" / "rms_X.png").stat().st_size > 5000
    assert len((tmp_path / "s" / "metrics.csv").read_text().splitlines()) == 5


def _spec_file(tmp_path, name, params: str, stop=1.0) -> str:
    path = tmp_path / f"{name}.toml"
    path.write_text(f'base = "ssp/system_true.ssp"\nstop = {stop}\nt_from = 0.5\n[parameters]\n{params}\n')
    return str(path)


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "ftq_fmu.studies", *args, "--quiet", "--no-plot", "--executor", "serial"],
        capture_output=True,
        text=True,
        cwd=REPO,
    )


def test_a_changed_spec_cannot_show_stale_results(tmp_path):
    out = str(tmp_path / "out")
    first = _spec_file(tmp_path, "a", '"plant.X0" = { values = [0.1] }')
    assert _cli(first, "--out", out).returncode == 0
    assert _cli(first, "--out", out).returncode == 0  # the same spec: resumes (nothing to do)
    changed = _spec_file(tmp_path, "a", '"plant.X0" = { values = [0.2] }')
    proc = _cli(changed, "--out", out)
    assert proc.returncode == 2 and "another sweep specification" in proc.stderr and "--fresh" in proc.stderr
    proc = _cli(changed, "--out", out, "--fresh")
    assert proc.returncode == 0, proc.stderr
    rows = (tmp_path / "out" / "metrics.csv").read_text().splitlines()
    assert len(rows) == 2 and ",0.2," in rows[1]


def test_a_misspelt_parameter_stops_the_sweep_before_any_case(tmp_path):
    spec = _spec_file(tmp_path, "typo", '"plant.X00" = { values = [0.1, 0.2] }')
    proc = _cli(spec, "--out", str(tmp_path / "out"))
    assert proc.returncode == 2 and "has no variable 'X00'" in proc.stderr, proc.stderr
    assert not (tmp_path / "out" / "metrics.csv").exists()


def test_failed_cases_are_stored_and_the_sweep_exits_nonzero(tmp_path):
    spec = _spec_file(tmp_path, "fails", '"plant.substeps" = { values = [1, 0] }')
    proc = _cli(spec, "--out", str(tmp_path / "out"))
    assert proc.returncode == 1 and "1 of 2 cases failed: c0001" in proc.stderr, proc.stderr
    assert len((tmp_path / "out" / "metrics.csv").read_text().splitlines()) == 3  # header + both rows


@pytest.mark.slow
def test_dask_workers_get_the_model_by_content_and_send_the_time_series_back(tmp_path, monkeypatch):
    """The client's copy of the base model is gone once it is read: the workers run the bytes they were
    sent (by hash), and each case's time series lands in the client's store."""
    pytest.importorskip("distributed")
    import shutil

    from ftq_fmu.sweep import executors
    from ftq_fmu.systems import build_system

    base = tmp_path / "client" / "base.ssp"
    base.parent.mkdir()
    shutil.copy2(build_system("system_true"), base)
    real = executors.model_bytes

    def read_then_remove(path):
        out = real(path)
        base.unlink()  # no worker can open it now
        return out

    monkeypatch.setattr(executors, "model_bytes", read_then_remove)
    spec = small(base=str(base), timeseries=True)
    reference = metrics(
        run_sweep(small(base=str(REPO / "ssp" / "system_true.ssp")), tmp_path / "serial", "serial", progress=False)
    )
    store = run_sweep(spec, tmp_path / "dask", "dask", workers=2, progress=False)
    assert not base.exists()
    assert metrics(store) == reference
    series = sorted((tmp_path / "dask" / "cases").glob("*.csv"))
    assert [p.stem for p in series] == ["c0000", "c0001", "c0002", "c0003"]
    assert len(series[0].read_text().splitlines()) == 1 + 1501  # 1.5 s at 1 ms, header


def test_a_sweep_varies_a_components_step_size(tmp_path):
    """``step_size.<component>`` sweeps a component's own step (multi-rate): each case equals the
    single run with that ``step_sizes``; a misspelt component stops the sweep before any case."""
    import ftq_fmu

    spec = small(
        base="system.ssp",
        stop=3.0,
        options={**OPTIONS, "t_from": 2.7},
        parameters={"step_size.controller": {"values": [0.001, 0.01]}},
    )
    rows = {r["case"]: r for r in run_sweep(spec, tmp_path / "s", "serial", progress=False).rows()}
    assert [rows[c]["status"] for c in ("c0000", "c0001")] == ["ok", "ok"]
    assert float(rows["c0000"]["rms_Z"]) != float(rows["c0001"]["rms_Z"])
    from ftq_fmu.systems import ensure_system

    alone = ftq_fmu.run(ensure_system(REPO / "system.ssp"), stop=3.0, step_sizes={"controller": 0.01}, build=False)
    from ftq_fmu.studies import QUADROTOR

    expected = QUADROTOR.metrics(alone.results, {**OPTIONS, "t_from": 2.7})
    assert float(rows["c0001"]["rms_Z"]) == pytest.approx(expected["rms_Z"], rel=1e-12)
    bad = small(base="system.ssp", stop=3.0, parameters={"step_size.controler": {"values": [0.01]}})
    with pytest.raises(Exception, match="step size for 'controler': no such component.*did you mean controller"):
        run_sweep(bad, tmp_path / "bad", "serial", progress=False)
    assert not (tmp_path / "bad" / "metrics.csv").exists()
