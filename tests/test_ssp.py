"""SSP sources and archives: schema-valid, checked against the FMUs, parameter sets chosen by name."""

import zipfile

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd, read_ssv
from lxml import etree

from ftq_fmu.fmu.build import build as build_fmus
from ftq_fmu.systems import SSP_DIR, build_system, check_sources, sources, system_names
from sspmaster.errors import SspError
from sspmaster.ssp.reader import load_system, open_package, select_sets
from sspmaster.ssp.reader import read_ssv as _read_ssv
from sspmaster.ssp.xmlsafe import schema_errors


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
    return {name: build_system(name) for name in system_names()}


def test_archive_layout(archives):
    for path in archives.values():
        names = zipfile.ZipFile(path).namelist()
        assert "SystemStructure.ssd" in names
        assert all(n == "SystemStructure.ssd" or n.startswith("resources/") for n in names)
        assert any(n.endswith(".fmu") for n in names)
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
    # a set states only what differs from the FMUs' start values (the blocks' tables)
    assert set(sys_.components["controller"].parameters) == {"hold_for_convergence"}
    assert sys_.components["reference"].parameters == {}
    assert sys_.parameter_sets == ("paper", "noise")
    # every connection joins an output to an input, and every input the estimated loop reads is fed;
    # the open inputs are declared and left unconnected: exactly the disturbances and the true state
    from ftq_fmu.core import controller, differentiator, plant

    comps = sys_.components
    for c in sys_.connections:
        assert comps[c.start_element].connectors[c.start_connector].kind == "output", c
        assert comps[c.end_element].connectors[c.end_connector].kind == "input", c
    fed = {c.end for c in sys_.connections}
    declared = {f"{n}.{k}" for n, comp in comps.items() for k, conn in comp.connectors.items() if conn.kind == "input"}
    tables = {"plant": plant.VARIABLES, "differentiator": differentiator.VARIABLES, "controller": controller.VARIABLES}
    open_on_purpose = {f"plant.{n}" for n in plant.VARIABLES.group("dist")}
    open_on_purpose |= {f"controller.{n}" for n in controller.VARIABLES.group("x")}
    open_on_purpose |= {f"controller.{n}" for n in controller.VARIABLES.group("y")}  # hold_mode "pd" only
    assert declared - fed == open_on_purpose
    for name, table in tables.items():  # and every input of the blocks is declared in the SSD
        assert {f"{name}.{v.name}" for v in table.of("input")} <= declared, name


def test_parameter_sets_are_chosen_by_name(archives):
    """``noise`` is a parameter set of the default system, not another SSD; each set is a delta."""
    with open_package(archives["system"]) as root:
        noise = load_system(root, parameter_set="noise").components
        value = lambda comp, name: noise[comp].parameters[name].value  # noqa: E731
        assert value("plant", "noise_amplitude") == 1e-3 and value("plant", "noise_seed") == 1
        assert value("differentiator", "alpha") == 8.0 and value("differentiator", "X_hat0") == 0.0
        assert value("controller", "hold_for_convergence") is False and noise["reference"].parameters == {}
        with pytest.raises(SspError, match="no parameter set named 'nosie'; the system has: paper, noise"):
            load_system(root, parameter_set="nosie")
    with open_package(archives["system_true"]) as root:
        ctrl = load_system(root).components["controller"]
    assert ctrl.parameters["mode"].value == "true" and ctrl.parameters["hold_for_convergence"].value is False


def test_set_selection_follows_libcosim():
    """None: each owner's first set; a name: every binding of that name, later ones taking priority."""
    a, b, c = ("k", "a"), ("k", "b"), ("j", "c")
    bindings = [("paper", [a]), ("noise", [b]), ("paper", [c])]
    assert select_sets(bindings, None) == [a, c]
    assert select_sets(bindings, "noise") == [b]
    assert select_sets(bindings, "other") == [] and select_sets([], None) == []


def test_sources_are_checked_against_the_fmus():
    fmu_dir = build_fmus()[0].parent
    for name in system_names():
        checked = check_sources(*sources(name, fmu_dir))  # raises on any mismatch
        one = ("system_true", "system_output_hold")
        both = ("system", "system_pid_est", "system_disturbance")  # the paper's set and noise
        assert checked == (("paper", "noise") if name in both else ("paper",) if name in one else ())


@pytest.mark.parametrize(
    "edit,pattern",
    [
        (
            ("plant_noise.ssv", "noise_seed", "noise_sed"),
            r"plant_noise.ssv:\d+ .*no variable 'noise_sed' to bind; did you mean noise_seed",
        ),
        (
            ("plant_noise.ssv", '<ssv:Integer value="1"/>', '<ssv:Real value="1"/>'),
            "is Integer but the binding gives Real",
        ),
        (("system.ssd", 'name="Fx"', 'name="Fxx"'), r"system.ssd:\d+: .*connector 'Fxx'.*did you mean Fx"),
        (
            ("system.ssd", 'name="theta_hat" kind="output"', 'name="theta_hat" kind="input"'),
            "declared input but .* causality output",
        ),
    ],
)
def test_a_mistake_in_a_source_names_the_file_and_line(tmp_path, edit, pattern):
    """Every set is checked (the noise set's mistakes too), as the master checks a run."""
    fname, old, new = edit
    ssd, resources = sources("system", build_fmus()[0].parent)
    files = {"system.ssd": ssd, **resources}
    text = files[fname].read_text()
    assert old in text
    (tmp_path / fname).write_text(text.replace(old, new, 1))
    files[fname] = tmp_path / fname
    with pytest.raises(SspError, match=pattern):
        check_sources(files.pop("system.ssd"), files)


def test_rebuild_only_when_stale(archives):
    path = archives["system"]
    mtime = path.stat().st_mtime_ns
    assert build_system("system") == path and path.stat().st_mtime_ns == mtime


def read_ssv_params(path):
    return _read_ssv(path, str(path))


def test_the_hover_hold_follows_the_differentiators_t_max(archives):
    """The hold has one home: the differentiator's T_max (eq. 14), connected to the controller
    (Sec. 4.1's safe mode).  A retune (alpha 40 -> 80) halves T_max and the hold with it, with no
    other edit; no parameter set holds a copy of the time."""
    import ftq_fmu
    from ftq_fmu.core.differentiator import settling_time_bound

    for f in (SSP_DIR / "parameters").glob("controller*.ssv"):
        assert "hold_until" not in {p.name for p in read_ssv_params(f)}, f.name
    diff = {p.name: p.value for p in read_ssv_params(SSP_DIR / "parameters" / "differentiator.ssv")}
    for alpha in (diff["alpha"], 2 * diff["alpha"]):
        res = ftq_fmu.run(archives["system"], stop=3.0, variables="all", parameters={"differentiator.alpha": alpha})
        t_max = settling_time_bound(4, diff["mu"], alpha)
        released = res.results.time[np.argmax(res["controller.holding"] == 0.0)]
        assert res["differentiator.T_max"][0] == pytest.approx(t_max, rel=1e-12)
        assert released == pytest.approx(t_max, abs=1.5e-3)


def test_the_limits_print_as_people_read_them():
    from sspmaster.ssp.archive import DEFAULT_LIMITS

    shown = {name: DEFAULT_LIMITS.shown(name) for name in DEFAULT_LIMITS.names()}
    assert shown == {
        "extract_bytes": "1 GiB",
        "entries": "10,000",
        "ratio": "200",
        "model_description_bytes": "32 MiB",
        "variables": "100,000",
    }
    assert DEFAULT_LIMITS.with_text(["extract_bytes=512MiB"]).shown("extract_bytes") == "512 MiB"
    assert DEFAULT_LIMITS.with_text(["extract_bytes=1000"]).shown("extract_bytes") == "1,000 bytes"
