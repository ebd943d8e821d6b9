"""Hypothesis mutates a valid SSD: the master either runs or raises its own documented errors."""

import shutil

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from lxml import etree

import ftq_fmu
from ftq_fmu.errors import FtqError
from sspmaster.ssp.writer import ComponentSpec, SystemSpec, ssd_document, ssv_document

ATTR_VALUES = st.one_of(
    st.sampled_from(
        [
            "",
            "0",
            "-1",
            "1e308",
            "nan",
            "inf",
            "src",
            "bad",
            "y",
            "u",
            "resources/x.fmu",
            "../x",
            "output",
            "input",
            "parameter",
            "Real",
            "1.0",
            "application/x-fmu-sharedlibrary",
        ]
    ),
    st.text(max_size=12),
)


@pytest.fixture(scope="module")
def base(tmp_path_factory, faulty_fmu):
    d = tmp_path_factory.mktemp("fuzz_base")
    (d / "resources").mkdir()
    shutil.copy(faulty_fmu, d / "resources" / faulty_fmu.name)
    spec = SystemSpec(
        "fuzz",
        [
            ComponentSpec("src", faulty_fmu.name, outputs={"y": "Real"}, parameter_sets=["p.ssv"]),
            ComponentSpec("bad", faulty_fmu.name, inputs={"u": "Real"}, outputs={"y": "Real"}),
        ],
        [("src", "y", "bad", "u")],
        stop_time=0.05,
        step_size=0.01,
    )
    (d / "SystemStructure.ssd").write_bytes(ssd_document(spec))
    (d / "resources" / "p.ssv").write_bytes(ssv_document("p", {"fail_at": 10.0}))
    return d


@st.composite
def mutations(draw):
    ops = []
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["delete", "duplicate", "set_attr", "del_attr", "text"]))
        ops.append((kind, draw(st.integers(0, 10_000)), draw(ATTR_VALUES)))
    return ops


def apply(tree, ops) -> bytes:
    root = tree.getroot()
    for kind, pick, value in ops:
        elements = [e for e in root.iter() if isinstance(e.tag, str)]
        el = elements[pick % len(elements)]
        if kind == "delete" and el is not root:
            el.getparent().remove(el)
        elif kind == "duplicate" and el is not root:
            el.addnext(etree.fromstring(etree.tostring(el)))
        elif kind in ("set_attr", "del_attr") and el.attrib:
            name = sorted(el.attrib)[pick % len(el.attrib)]
            if kind == "set_attr":
                el.set(name, "".join(c for c in value if c.isprintable()))
            else:
                del el.attrib[name]
        elif kind == "text":
            el.text = "".join(c for c in value if c.isprintable())
    return etree.tostring(tree, xml_declaration=True, encoding="UTF-8")


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=mutations())
def test_mutated_ssd_runs_or_raises_a_documented_error(base, tmp_path_factory, ops):
    d = tmp_path_factory.mktemp("fuzz")
    shutil.copytree(base, d, dirs_exist_ok=True)
    tree = etree.parse(str(base / "SystemStructure.ssd"))
    (d / "SystemStructure.ssd").write_bytes(apply(tree, ops))
    try:
        ftq_fmu.run(d, build=False)
    except FtqError as exc:
        assert str(exc)  # a message, and one of the documented types (exit codes 1-3)
        assert exc.exit_code in (1, 2, 3)
