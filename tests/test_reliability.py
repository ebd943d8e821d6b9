"""Bad input gets a named error, faults lose no data, archives cannot escape (a table of cases)."""

import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest

import ftq_fmu
from ftq_fmu.systems import REPO, build_system
from sspmaster.errors import FmuError, SspError
from sspmaster.ssp.archive import safe_extract
from sspmaster.ssp.writer import ComponentSpec, SystemSpec, ssd_document, ssv_document

RUN = [sys.executable, str(REPO / "master" / "run.py")]


@pytest.fixture(scope="module")
def true_archive():
    return build_system("system_true")


@pytest.fixture
def folder(true_archive, tmp_path):
    d = tmp_path / "sys"
    safe_extract(true_archive, d)
    return d


def edit(path: Path, old: str, new: str, count: int = 1) -> None:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, count))


SSD = "SystemStructure.ssd"
CONN = '<ssd:Connection startElement="reference" startConnector="X_d" endElement="controller" endConnector="X_d"/>'


def _not_a_zip(d):
    p = d.parent / "garbage.ssp"
    p.write_bytes(b"this is not a zip")
    return p


def _no_ssd(d):
    p = d.parent / "empty.ssp"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("resources/readme.txt", "nothing")
    return p


def _malformed(d):
    (d / SSD).write_text((d / SSD).read_text()[:5000])
    return d


def _schema_invalid(d):
    edit(d / SSD, 'startConnector="X_d"', 'startconnector="X_d"')
    return d


def _unknown_source(d):
    edit(d / SSD, 'source="resources/FtqPlant.fmu"', 'source="resources/Nope.fmu"')
    return d


def _unknown_connector(d):
    edit(d / SSD, CONN, CONN.replace('endConnector="X_d"', 'endConnector="X_dd"'))
    return d


def _connector_not_variable(d):
    edit(d / SSD, '<ssd:Connector name="u1" kind="input">', '<ssd:Connector name="u9" kind="input">')
    edit(d / SSD, 'endElement="plant" endConnector="u1"', 'endElement="plant" endConnector="u9"')
    return d


def _causality_mismatch(d):
    edit(d / SSD, '<ssd:Connector name="X" kind="output">', '<ssd:Connector name="X" kind="input">')
    return d


def _inout_connector(d):
    edit(d / SSD, '<ssd:Connector name="u1" kind="input">', '<ssd:Connector name="u1" kind="inout">')
    return d


def _type_mismatch(d):
    text = (d / SSD).read_text()
    i = text.index('<ssd:Connector name="u1" kind="input">')
    j = text.index("<ssc:Real/>", i)
    (d / SSD).write_text(text[:j] + "<ssc:Integer/>" + text[j + len("<ssc:Real/>") :])
    return d


def _duplicate_component(d):
    text = (d / SSD).read_text()
    a = text.index('<ssd:Component name="plant"')
    b = text.index("</ssd:Component>", a) + len("</ssd:Component>")
    (d / SSD).write_text(text[:b] + text[a:b] + text[b:])
    return d


def _connected_twice(d):
    edit(d / SSD, CONN, CONN + CONN.replace('startConnector="X_d"', 'startConnector="Y_d"'))
    return d


def _undeclared_input(d):
    """Drop the plant's declaration of its (unconnected) input Fx: an input nothing declares."""
    text = (d / SSD).read_text()
    text = re.sub(r'<ssd:Connector name="Fx" kind="input">.*?</ssd:Connector>', "", text, count=1, flags=re.S)
    (d / SSD).write_text(text)
    return d


def _ssv(d, name, type_, value, file="controller_true.ssv"):
    p = d / "resources" / file
    text = p.read_text()
    add = f'<ssv:Parameter name="{name}"><ssv:{type_} value="{value}"/></ssv:Parameter>'
    p.write_text(text.replace("</ssv:Parameters>", add + "</ssv:Parameters>"))
    return d


def _zip_with(d, name, data=b"x", compress=zipfile.ZIP_STORED):
    p = d.parent / "evil.ssp"
    shutil.make_archive(str(p.with_suffix("")), "zip", d)
    p.with_suffix(".zip").rename(p)
    with zipfile.ZipFile(p, "a", compress) as zf:
        zf.writestr(name, data)
    return p


XXE = '<?xml version="1.0"?>\n<!DOCTYPE x [<!ENTITY e SYSTEM "file:///etc/passwd">]>\n'
LAUGHS = (
    '<?xml version="1.0"?>\n<!DOCTYPE l [<!ENTITY a "lol"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">'
    '<!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">]>\n'
)


def _prepend(d, header):
    text = (d / SSD).read_text()
    (d / SSD).write_text(header + text[text.index("?>") + 2 :])
    return d


CASES = [
    ("not a zip", _not_a_zip, {}, "not a zip archive"),
    ("no SystemStructure.ssd", _no_ssd, {}, "no SystemStructure.ssd"),
    ("malformed XML names the line", _malformed, {}, r"SystemStructure\.ssd:\d+: malformed XML"),
    ("schema-invalid SSD names the line", _schema_invalid, {}, r"does not validate.*line \d+"),
    ("unknown component source", _unknown_source, {}, "'resources/Nope.fmu' not found"),
    ("unknown connector", _unknown_connector, {}, "has no connector 'X_dd'"),
    ("connector that is no FMU variable", _connector_not_variable, {}, "'u9' is not a variable"),
    ("causality mismatch on a connection", _causality_mismatch, {}, "connection starts at input connector plant.X"),
    (
        "connector kind vs FMU causality",
        _inout_connector,
        {},
        "plant.u1 is declared inout but the FMU variable has causality input",
    ),
    ("type mismatch", _type_mismatch, {}, "type mismatch|declared Integer"),
    ("duplicate component names", _duplicate_component, {}, "duplicate component name 'plant'|not validate"),
    ("input connected twice", _connected_twice, {}, "controller.X_d is connected twice"),
    ("unconnected input (strict policy)", _undeclared_input, {"strict_inputs": True}, r"unconnected inputs.*plant\.Fx"),
    ("parameter naming an unknown variable", lambda d: _ssv(d, "nope", "Real", "1"), {}, "no variable 'nope'"),
    (
        "non-finite parameter",
        lambda d: _ssv(d, "m", "Real", "NaN"),
        {},
        "controller_true.ssv:\\d+ .*'m'.* is not finite",
    ),
    (
        "non-finite parameter the schema rejects",
        lambda d: _ssv(d, "m", "Real", "inf"),
        {},
        r"controller_true.ssv: does not validate.*line \d+.*'inf'",
    ),
    (
        "wrongly typed parameter",
        lambda d: _ssv(d, "m", "Integer", "2"),
        {},
        "controller.m is Real but the binding gives Integer",
    ),
    ("parameter that is not a number", lambda d: _ssv(d, "m", "Real", "abc"), {}, r"line \d+.*'abc' is not a valid"),
    ("step <= 0", lambda d: d, {"step": 0.0}, "must be a positive number"),
    ("step not dividing the interval", lambda d: d, {"step": 0.3}, "does not divide"),
    ("an interval of 1e308 s (found by the fuzz test)", lambda d: d, {"start": -1e308}, "inf steps; at most 1e12"),
    ("--set of an unknown component", lambda d: d, {"parameters": {"nope.x": 1}}, "no component 'nope'"),
    (
        "unknown parameter set",
        lambda d: d,
        {"parameter_set": "nosie"},
        "SystemStructure.ssd: no parameter set named 'nosie'; the system has: paper",
    ),
    ("--set of a wrongly typed value", lambda d: d, {"parameters": {"plant.substeps": "many"}}, "not a valid Integer"),
    ("zip slip (../)", lambda d: _zip_with(d, "../escaped.txt"), {}, "escape the extraction folder"),
    ("absolute entry name", lambda d: _zip_with(d, "/tmp/ftq_absolute.txt"), {}, "unsafe entry name"),
    (
        "zip bomb",
        lambda d: _zip_with(d, "resources/bomb.bin", b"\0" * (40 << 20), zipfile.ZIP_DEFLATED),
        {},
        "compression ratio",
    ),
    ("XXE", lambda d: _prepend(d, XXE), {}, "DTD or entity declarations are not allowed"),
    ("billion laughs", lambda d: _prepend(d, LAUGHS), {}, "DTD or entity declarations are not allowed"),
]


@pytest.mark.parametrize("name,make,kwargs,message", CASES, ids=[c[0] for c in CASES])
def test_bad_input_gets_a_named_error(folder, name, make, kwargs, message, tmp_path, monkeypatch):
    target = make(folder)
    private = tmp_path / "tmp"
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))  # extraction folders go here
    with pytest.raises(SspError, match=message) as info:
        ftq_fmu.run(target, stop=0.01, build=False, **kwargs)
    assert info.value.exit_code == 2
    assert list(private.iterdir()) == []  # nothing left behind
    assert not (folder.parent.parent / "escaped.txt").exists() and not Path("/tmp/ftq_absolute.txt").exists()


def test_cli_exit_code_for_bad_input(tmp_path):
    bad = tmp_path / "bad.ssp"
    bad.write_text("no zip")
    proc = subprocess.run([*RUN, str(bad)], capture_output=True, text=True)
    assert proc.returncode == 2 and "not a zip archive" in proc.stderr and str(bad) in proc.stderr
    proc = subprocess.run([*RUN, str(tmp_path / "missing.ssp")], capture_output=True, text=True)
    assert proc.returncode == 2 and "no such file" in proc.stderr


# -- FMU faults -------------------------------------------------------------------------------


def faulty_system(tmp_path, fmu, **bad_params):
    d = tmp_path / "faulty"
    (d / "resources").mkdir(parents=True)
    shutil.copy(fmu, d / "resources" / fmu.name)
    spec = SystemSpec(
        "faulty",
        [
            ComponentSpec("src", fmu.name, outputs={"y": "Real"}),
            ComponentSpec("bad", fmu.name, inputs={"u": "Real"}, outputs={"y": "Real"}, parameter_sets=["bad.ssv"]),
        ],
        [("src", "y", "bad", "u")],
        stop_time=1.0,
        step_size=0.01,
    )
    (d / SSD).write_bytes(ssd_document(spec))
    (d / "resources" / "bad.ssv").write_bytes(ssv_document("bad", bad_params or {"fault": 0}))
    return d


@pytest.mark.parametrize(
    "params,call,detail",
    [
        ({"fault": 1, "fail_at": 0.5}, "fmi2DoStep", "discard.*deliberate discard"),
        ({"fault": 2, "fail_at": 0.5}, "fmi2DoStep", "fatal.*deliberate exception"),
        ({"fault": 3, "fail_at": 0.5}, "fmi2GetReal", r"non-finite output\(s\) \['bad.y'\]"),
    ],
    ids=["discard", "exception (fatal)", "NaN output"],
)
def test_fmu_fault_mid_run_keeps_results(tmp_path, faulty_fmu, params, call, detail):
    d = faulty_system(tmp_path, faulty_fmu, **params)
    out = tmp_path / "out.csv"
    private = tmp_path / "tmp"
    private.mkdir()
    env = {**__import__("os").environ, "TMPDIR": str(private)}
    proc = subprocess.run([*RUN, str(d), "-o", str(out), "--no-progress"], capture_output=True, text=True, env=env)
    assert list(private.iterdir()) == []  # extraction folders removed on the failure path
    assert proc.returncode == 3, proc.stderr  # no segfault (-11), a clean FmuError
    assert f"FMU 'bad': {call} failed at t = 0.5" in proc.stderr
    assert re.search(detail, proc.stderr, re.S), proc.stderr
    rows = out.read_text().splitlines()
    assert len(rows) == 1 + 51  # header + t = 0, 0.01, ..., 0.5: every good step
    assert float(rows[-1].split(",")[0]) == 0.5
    assert np.isfinite([float(v) for v in rows[-1].split(",")]).all()


def test_fault_in_initialisation(tmp_path, faulty_fmu):
    d = faulty_system(tmp_path, faulty_fmu, fail_in_init=True)
    with pytest.raises(FmuError, match="FMU 'bad': fmi2ExitInitializationMode failed") as info:
        ftq_fmu.run(d, build=False)
    assert info.value.component == "bad" and info.value.exit_code == 3


def test_instantiation_rejected(tmp_path, faulty_fmu):
    """An FMU that refuses fmi2Instantiate (what a GUID mismatch does in FMUs that check it)."""
    d = faulty_system(tmp_path, faulty_fmu)
    env = {**__import__("os").environ, "FTQ_FAULTY_REJECT": "1"}
    proc = subprocess.run([*RUN, str(d), "--no-progress"], capture_output=True, text=True, env=env)
    assert proc.returncode == 3, proc.stderr
    assert "FMU 'src': fmi2Instantiate failed" in proc.stderr


def test_broken_binary(tmp_path, faulty_fmu):
    broken = tmp_path / "FtqFaulty.fmu"
    with zipfile.ZipFile(faulty_fmu) as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            dst.writestr(item, b"not a shared library" if item.filename.endswith(".so") else data)
    d = faulty_system(tmp_path / "b", broken)
    with pytest.raises(FmuError, match="loading the shared library"):
        ftq_fmu.run(d, build=False)


def test_controller_singularity_stops_cleanly(true_archive, tmp_path):
    out = tmp_path / "sing.csv"
    proc = subprocess.run(
        [
            *RUN,
            str(true_archive),
            "--set",
            "reference.trajectory=hover",
            "--set",
            "reference.Z_end=40",
            "--stop",
            "10",
            "-o",
            str(out),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 3, proc.stderr
    assert "FMU 'controller': fmi2DoStep failed at t = " in proc.stderr and "zeta" in proc.stderr
    rows = out.read_text().splitlines()
    assert 10 < len(rows) < 10001


@pytest.mark.slow
def test_repeated_runs_do_not_leak(tmp_path, faulty_fmu):
    d = faulty_system(tmp_path, faulty_fmu)
    code = f"""
import resource, ftq_fmu
def rss():
    return int(open('/proc/self/statm').read().split()[1]) * resource.getpagesize() / 2**20
for i in range(200):
    ftq_fmu.run({str(d)!r}, build=False, stop=0.2)
    if i == 19:
        base = rss()
print(rss() - base)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert float(proc.stdout.strip()) < 30.0  # MiB growth over 180 runs


def test_fmu_error_survives_pickling():
    """A failed run's partial results carry the FmuError; workers send them back pickled."""
    import pickle

    from sspmaster.errors import FmuError

    exc = FmuError("controller", "fmi2DoStep", 1.5, "status discard", ["[error] boom"])
    exc.partial = "rows"
    back = pickle.loads(pickle.dumps(exc))
    assert str(back) == str(exc) and back.log == exc.log and back.partial == "rows" and back.exit_code == 3
