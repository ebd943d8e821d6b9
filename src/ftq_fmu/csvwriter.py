"""``python -m ftq_fmu.csvwriter PART COLUMNS_JSON TYPES_JSON``: the background half of ``CsvSink``.

Reads rows of float64 (``len(columns)`` values each) from stdin until it closes, and writes them
as CSV in fmpy's form (``timeseries.format_rows``) to ``PART`` after the header.
"""

import json
import sys

import numpy as np

from .timeseries import format_rows, header

BLOCK_ROWS = 2000


def main() -> int:
    part, columns, types = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3])
    width = 8 * len(columns)
    pending = b""
    with open(part, "w", newline="") as fh:
        fh.write(header(columns))
        stream = sys.stdin.buffer
        while True:
            chunk = stream.read(width * BLOCK_ROWS)
            if not chunk:
                break
            pending += chunk
            whole = len(pending) - len(pending) % width
            if whole:
                rows = np.frombuffer(pending[:whole], dtype=np.float64).reshape(-1, len(columns))
                fh.write(format_rows(rows, types, columns))
                pending = pending[whole:]
    return 0 if not pending else 1


if __name__ == "__main__":
    sys.exit(main())
