"""The claims table of a report: ``python -m ftq_fmu.experiments.table results/figures/report.json`` prints
it in Markdown, from the report.json that ``ftq-figures`` writes (the README's table is this output)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

BEGIN = "<!-- claims table: python -m ftq_fmu.experiments.table results/figures/report.json -->"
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ftq_fmu.experiments.table", description=__doc__.split("\n\n")[0])
    ap.add_argument("report", type=Path, help="a report.json written by ftq-figures")
    a = ap.parse_args(argv)
    try:
        report = json.loads(a.report.read_text())
        print(claims_table(report))
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {a.report}: not a report of ftq-figures ({exc})", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
