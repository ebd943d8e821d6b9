"""The claims table of a report, in Markdown, from the report.json that ``ftq-figures`` writes:
``ftq-figures --table results/figures/report.json`` prints it (the README's and docs/paper.md's
tables are this output)."""

from __future__ import annotations

BEGIN = "<!-- claims table: ftq-figures --table results/figures/report.json -->"
END = "<!-- end of the claims table -->"


def claims_table(report: dict) -> str:
    """The Markdown table of the report's claims: claim, verdict, what was measured."""
    rows = ["| claim | verdict | measured |", "|---|---|---|"]
    rows += [f"| {c['claim']} | {c['verdict']} | {c['numbers']} |" for c in report["claims"]]
    return "\n".join(rows)


def embedded_table(text: str) -> str:
    """The table between BEGIN and END in ``text`` (a README), without the markers."""
    start, end = text.index(BEGIN) + len(BEGIN), text.index(END)
    return text[start:end].strip()
