"""SSP sources and archives: schema-valid, current, and read the way SSP 1.0 says."""

import zipfile

import pytest
from fmpy.ssp.ssd import read_ssd, read_ssv
from lxml import etree

from ftq_fmu.ssp.reader import load_system, open_package
from ftq_fmu.ssp.reader import read_ssv as _read_ssv
from ftq_fmu.ssp.xmlsafe import schema_errors
from ftq_fmu.systems import SSP_DIR, build_system, generated_sources, system_specs


def test_committed_sources_are_current():
    stale = [str(p) for p, data in generated_sources().items() if not p.is_file() or p.read_bytes() != data]
    assert not stale, f"run `python -m ftq_fmu.systems --sources`: stale {stale}"


@pytest.mark.parametrize(
    "path", sorted((SSP_DIR / "systems").glob("*.ssd")) + sorted((SSP_DIR / "parameters").glob("*.ssv"))
)
def test_sources_validate_against_fmpy_xsd(path):
    kind = "ssd" if path.suffix == ".ssd" else "ssv"
    assert schema_errors(etree.parse(str(path)), kind) == []
    # and fmpy's own reader (with its own schema validation) accepts them
    if kind == "ssv":
        read_ssv(str(path), validate=True)


@pytest.fixture(scope="module")
def archives():
    return {name: build_system(name) for name in system_specs()}


def test_archive_layout(archives):
    for path in archives.values():
        names = zipfile.ZipFile(path).namelist()
        assert "SystemStructure.ssd" in names
        assert all(n == "SystemStructure.ssd" or n.startswith("resources/") for n in names)
        assert any(n.endswith(".fmu") for n in names) and any(n.endswith(".ssv") for n in names)
        read_ssd(str(path), validate=True)  # fmpy reads and schema-validates the archive's SSD


def test_default_system_structure(archives):
    with open_package(archives["system"]) as root:
        sys_ = load_system(root)
    assert list(sys_.components) == ["reference", "plant", "differentiator", "controller"]
    assert sys_.experiment.stop_time == 40.0 and sys_.experiment.step_size == 0.001
    assert sys_.components["differentiator"].parameters["X_hat0"].value == 1.0
    # the differentiator's parameter set is the one the LMI tuner writes its gains into
    tuned = {p.name: p.value for p in read_ssv_params(SSP_DIR / "parameters" / "differentiator.ssv")}
    for name in ("L[1]", "L[4]", "L_psi[2]", "method"):
        assert sys_.components["differentiator"].parameters[name].value == tuned[name]
    assert tuned["method"] == "implicit_euler" and tuned["L[4]"] > 1e7  # certified, not the untuned 20736
    assert sys_.components["controller"].parameters["mode"].value == "estimated"
    assert len(sys_.connections) == 18 + 4 + 14 + 4 + 4
    # the open inputs are declared (and left unconnected): the disturbances and the true-state inputs
    assert {"Fx", "Mr"} <= set(sys_.components["plant"].connectors) and "X" in sys_.components["controller"].connectors


def test_later_binding_takes_priority(archives):
    with open_package(archives["system_true"]) as root:
        ctrl = load_system(root).components["controller"]
    assert ctrl.parameters["mode"].value == "true" and ctrl.parameters["hold_until"].value == 0.0
    assert ctrl.parameters["K[1]"].value == 16.0  # from the first binding


def test_rebuild_only_when_stale(archives):
    path = archives["system"]
    mtime = path.stat().st_mtime_ns
    assert build_system("system") == path and path.stat().st_mtime_ns == mtime


def read_ssv_params(path):
    return _read_ssv(path, str(path))
