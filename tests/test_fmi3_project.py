"""The project's five components as FMI 3.0 FMUs: one definition of each block, two packagings.

``python -m ftq_fmu.fmu.build --fmi 3`` packages the same slave scripts, tables and cores with
pythonfmu3.  Checked against the FMI 2.0 builds: every output of every FMU bit for bit in fmpy,
the paper's systems bit for bit in our master (3.0 FMUs only, and 2.0 and 3.0 mixed), the start
values, the arrays, and the FMU state (a checkpoint resumed).
"""

import csv
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from ftq_fmu.fmu.build import SPECS, build, read_start_values, set_start_values
from ftq_fmu.systems import build_system
from sspmaster.run import open_model, run_system


@pytest.fixture(scope="module")
def fmus2():
    return {p.stem: p for p in build()}


@pytest.fixture(scope="module")
def fmus3(tmp_path_factory):
    return {p.stem: p for p in build(fmi=3, dest=tmp_path_factory.mktemp("fmi3"))}


def test_every_component_is_an_fmi3_fmu_with_arrays_for_its_gains(fmus3):
    assert set(fmus3) == set(SPECS)
    for name, path in fmus3.items():
        md = read_model_description(str(path))
        assert md.fmiVersion == "3.0" and md.coSimulation.modelIdentifier == name
        with zipfile.ZipFile(path) as zf:
            xml = zf.read("modelDescription.xml").decode()
        assert 'canGetAndSetFMUState="true"' in xml and 'canSerializeFMUState="true"' in xml
    diff = {v.name: v for v in read_model_description(str(fmus3["FtqDifferentiator"])).modelVariables}
    assert [d.start for d in diff["L"].dimensions] == [4] and [d.start for d in diff["L_psi"].dimensions] == [2]
    assert diff["substeps"].type == "Int32" and diff["X_hat"].type == "Float64" and diff["X_hat"].unit == "m"
    ctrl = {v.name: v for v in read_model_description(str(fmus3["FtqController"])).modelVariables}
    assert [d.start for d in ctrl["K"].dimensions] == [6]


def test_fmi3_start_values_are_the_fmi2_ones(fmus2, fmus3):
    """The same paper sets over the same table defaults; an array's entries as L[1], L[2], ..."""
    for name in SPECS:
        assert read_start_values(fmus3[name]) == read_start_values(fmus2[name]), name


def test_start_values_of_an_array_entry_can_be_set(fmus3, tmp_path):
    """What ``ftq-tune --fmu`` does to an FMI 3.0 FMU: one entry of the gain array changes."""
    fmu = tmp_path / "FtqDifferentiator.fmu"
    shutil.copy2(fmus3["FtqDifferentiator"], fmu)
    before = read_start_values(fmu)
    assert set_start_values(fmu, {"L[2]": 1234.5}) == []  # fmpy validates it
    after = read_start_values(fmu)
    assert after["L[2]"] == 1234.5 and {k: v for k, v in after.items() if k != "L[2]"} == {
        k: v for k, v in before.items() if k != "L[2]"
    }
    with zipfile.ZipFile(fmu) as zf:
        assert "1234.5" in zf.read("modelDescription.xml").decode()


@pytest.mark.parametrize("name", sorted(SPECS))
def test_each_fmi3_fmu_gives_the_bits_of_its_fmi2_build_in_fmpy(fmus2, fmus3, name):
    two = simulate_fmu(str(fmus2[name]), stop_time=1.0, output_interval=1e-3)
    three = simulate_fmu(str(fmus3[name]), stop_time=1.0, output_interval=1e-3)
    outputs = [n for n in two.dtype.names if n != "time"]
    assert outputs and sorted(outputs) == sorted(n for n in three.dtype.names if n != "time")
    differ = [n for n in outputs if not np.array_equal(two[n], three[n])]
    assert not differ, f"{name}: {differ} differ (largest {max(np.max(np.abs(two[n] - three[n])) for n in differ)})"


def _csv(path: Path) -> list[list[str]]:
    with open(path) as f:
        return list(csv.reader(f))


def _run(archive: Path, out: Path, **kwargs) -> list[list[str]]:
    with open_model(archive, kwargs.pop("parameter_set", None)) as system:
        run_system(system, output=out, variables="all", stop=5.0, **kwargs)
    return _csv(out)


@pytest.mark.slow
@pytest.mark.parametrize("system,parameter_set", [("system", None), ("system", "noise"), ("system_pid", None)])
def test_the_paper_systems_from_fmi3_fmus_are_bit_identical(fmus2, fmus3, tmp_path, system, parameter_set):
    two = build_system(system, dest=tmp_path / f"{system}2.ssp")
    three = build_system(system, dest=tmp_path / f"{system}3.ssp", fmu_dir=fmus3["FtqPlant"].parent, fmi=3)
    rows2 = _run(two, tmp_path / "two.csv", parameter_set=parameter_set)
    rows3 = _run(three, tmp_path / "three.csv", parameter_set=parameter_set)
    assert len(rows2) == 5001 + 1 and rows2 == rows3


@pytest.mark.slow
def test_fmi2_and_fmi3_components_mix_in_one_system(fmus2, fmus3, tmp_path):
    """The plant and the reference as FMI 2.0, the differentiator and the controller as FMI 3.0."""
    mixed = tmp_path / "mixed_fmus"
    mixed.mkdir()
    for name in SPECS:
        source = fmus2 if name in ("FtqPlant", "FtqReference") else fmus3
        shutil.copy2(source[name], mixed / f"{name}.fmu")
    mixed_ssp = build_system("system", dest=tmp_path / "mixed.ssp", fmu_dir=mixed, fmi=3)
    rows = _run(mixed_ssp, tmp_path / "mixed.csv")
    assert rows == _run(build_system("system", dest=tmp_path / "two.ssp"), tmp_path / "two.csv")


def test_an_fmi3_checkpoint_resumes_bit_for_bit(fmus3, tmp_path):
    """The FMU state of the 3.0 builds (the whole slave, serialized): a run resumed from a checkpoint
    at t = 1 s gives the rows of the run that never stopped."""
    archive = build_system("system", dest=tmp_path / "system3.ssp", fmu_dir=fmus3["FtqPlant"].parent, fmi=3)
    ck = tmp_path / "run.ckpt"
    with open_model(archive) as system:
        run_system(system, output=tmp_path / "full.csv", variables="all", stop=2.0, checkpoint=(ck, 1.0))
    with open_model(archive) as system:
        run_system(system, output=tmp_path / "resumed.csv", variables="all", stop=2.0, resume=ck)
    full, resumed = _csv(tmp_path / "full.csv"), _csv(tmp_path / "resumed.csv")
    assert resumed[0] == full[0] and resumed[1:] == full[-len(resumed) + 1 :] and len(resumed) == 1001 + 1


@pytest.mark.slow
def test_the_sweep_engine_runs_an_fmi3_system_unchanged(fmus3, tmp_path):
    """A sweep of gains (array entries) and sub-steps over system.ssp with FMI 3.0 FMUs: the metrics of
    every case equal those of the same sweep over the FMI 2.0 system."""
    from ftq_fmu.studies import OPTIONS, run_sweep
    from ftq_fmu.sweep.spec import SweepSpec

    archives = {
        2: build_system("system", dest=tmp_path / "s2" / "system.ssp"),
        3: build_system("system", dest=tmp_path / "s3" / "system.ssp", fmu_dir=fmus3["FtqPlant"].parent, fmi=3),
    }
    rows = {}
    for fmi, archive in archives.items():
        spec = SweepSpec(
            base=str(archive),
            stop=1.0,
            options={**OPTIONS, "t_from": 0.5},
            parameters={"differentiator.substeps": {"values": [1, 2]}, "plant.X0": {"values": [0.0, 0.1]}},
            root=str(tmp_path),
        )
        store = run_sweep(spec, tmp_path / f"out{fmi}", "serial", progress=False)
        rows[fmi] = {r["case"]: {k: v for k, v in r.items() if k not in ("wall_s", "wall")} for r in store.rows()}
    assert len(rows[3]) == 4 and all(r["status"] == "ok" for r in rows[3].values())
    assert rows[2] == rows[3]


def test_the_fmi3_fmus_run_in_a_c_host_with_no_python_with_the_bits_of_their_fmi2_builds(fmus2, fmus3, tmp_path):
    """Self-contained FMI 3.0 builds (native/ftq_loader3.c starts the CPython each carries) in a C host
    (tests/hosts/fmi3_host.c) where no Python exists, against the FMI 2.0 builds in the FMI 2.0 C host."""
    from c_host import compile_c_host, host_args, unzip, without_python

    from ftq_fmu.fmu.build import c_compiler

    host2 = compile_c_host(tmp_path / "fmi2_host", c_compiler())
    host3 = compile_c_host(tmp_path / "fmi3_host", c_compiler(), fmi=3)
    for name in sorted(SPECS):
        with zipfile.ZipFile(fmus3[name]) as zf:
            assert 'needsExecutionTool="false"' in zf.read("modelDescription.xml").decode(), name
        runs = {}
        for fmi, host, fmus in ((2, host2, fmus2), (3, host3, fmus3)):
            md = read_model_description(str(fmus[name]))
            folder = unzip(fmus[name], tmp_path / f"{name}{fmi}")
            proc = without_python([str(host), *host_args(folder, md, 1.0)])
            assert proc.returncode == 0, f"{name} FMI {fmi}.0: {proc.stderr[-2000:]}"
            runs[fmi] = proc.stdout
        assert len(runs[3].splitlines()) == 1001 and runs[3] == runs[2], name


def test_ftq_tune_writes_certified_gains_into_an_fmi3_fmu(fmus3, tmp_path):
    """``ftq-tune --fmu`` on a 3.0 FMU: the gains scaled from the certificate (alpha 40 -> 20: L_j / 2**j)
    land in the arrays' entries, and fmpy validates the FMU."""
    from fmpy.validation import validate_fmu

    from ftq_fmu.systems import SSP_DIR
    from ftq_fmu.tuning.cli import main as tune_main

    fmu = tmp_path / "FtqDifferentiator.fmu"
    shutil.copy2(fmus3["FtqDifferentiator"], fmu)
    before = read_start_values(fmu)
    ssv = SSP_DIR / "parameters" / "differentiator.ssv"
    assert tune_main(["--m", "all", "--alpha", "20", "--scale-from", str(ssv), "--fmu", str(fmu)]) == 0
    after = read_start_values(fmu)
    assert after["alpha"] == 20.0 and validate_fmu(str(fmu)) == []
    for j in range(1, 5):
        assert after[f"L[{j}]"] == pytest.approx(before[f"L[{j}]"] / 2**j, rel=1e-12)
    for j in range(1, 3):
        assert after[f"L_psi[{j}]"] == pytest.approx(before[f"L_psi[{j}]"] / 2**j, rel=1e-12)
