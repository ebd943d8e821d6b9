"""Hardened XML parsing and XSD validation against the SSP 1.0 schemas that fmpy ships.

Parsing never fetches anything, never loads a DTD and never expands entities; documents that
declare a DTD at all (the carrier of XXE and billion-laughs attacks) are refused.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from lxml import etree

from ..errors import SspError

MAX_XML_BYTES = 64 * 1024 * 1024


def _parser() -> etree.XMLParser:
    return etree.XMLParser(
        resolve_entities=False,
        no_network=True,
        load_dtd=False,
        dtd_validation=False,
        huge_tree=False,
        remove_blank_text=False,
    )


def parse_xml(data: bytes, label: str) -> etree._ElementTree:
    """Parse ``data`` (from the file ``label``) or raise SspError naming the file and line."""
    if len(data) > MAX_XML_BYTES:
        raise SspError(f"XML document of {len(data)} bytes exceeds the limit of {MAX_XML_BYTES}", label)
    if b"<!DOCTYPE" in data[:4096].upper() or b"<!ENTITY" in data.upper():
        raise SspError("DTD or entity declarations are not allowed in SSP documents", label)
    try:
        root = etree.fromstring(data, _parser())
    except etree.XMLSyntaxError as exc:
        raise SspError(f"malformed XML: {exc.msg}", f"{label}:{exc.lineno}") from None
    tree = root.getroottree()
    if tree.docinfo.internalDTD is not None or tree.docinfo.doctype:
        raise SspError("DTD or entity declarations are not allowed in SSP documents", label)
    return tree


def parse_file(path: Path, label: str | None = None) -> etree._ElementTree:
    label = label or str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SspError(f"cannot read: {exc.strerror}", label) from None
    return parse_xml(data, label)


@cache
def _schema(name: str) -> etree.XMLSchema:
    import fmpy

    path = Path(fmpy.__file__).parent / "ssp" / "schema" / name
    return etree.XMLSchema(etree.parse(str(path), _parser()))


SCHEMAS = {"ssd": "SystemStructureDescription.xsd", "ssv": "SystemStructureParameterValues.xsd"}


def schema_errors(tree: etree._ElementTree, kind: str) -> list[str]:
    """Messages (with line numbers) of the XSD violations of an SSD (``kind="ssd"``) or SSV."""
    schema = _schema(SCHEMAS[kind])
    if schema.validate(tree):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


def validate(tree: etree._ElementTree, kind: str, label: str) -> None:
    errors = schema_errors(tree, kind)
    if errors:
        more = f" (+{len(errors) - 5} more)" if len(errors) > 5 else ""
        raise SspError(f"does not validate against the SSP 1.0 schema: {'; '.join(errors[:5])}{more}", label)
