"""``python -m sspmaster.csvwriter FD``: the background half of ``CsvSink``.

Reads from stdin one line of JSON, ``{"columns": [...], "types": [...]}`` (on stdin, not the command
line: 10^5 column names are more than an argument list holds), then rows of float64
(``len(columns)`` values each) until it closes, and writes them
as CSV in fmpy's form (``timeseries.format_rows``) after the header to the file descriptor ``FD``
(the parent's locked ``.part``).  It ignores SIGINT (its parent decides when to stop); a failed
write ends it with exit 4 and the reason as its last line on stderr.
"""

import json
import os
import signal
import sys

import numpy as np

from .timeseries import format_rows, header

BLOCK_ROWS = 2000


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    fd = int(sys.argv[1])
    stream = sys.stdin.buffer
    try:
        described = json.loads(stream.readline())
        columns, types = list(described["columns"]), list(described["types"])
    except (ValueError, KeyError, TypeError) as exc:
        print(f"no header line of columns and types on stdin ({exc})", file=sys.stderr)
        return 1
    width = 8 * len(columns)
    pending = b""
    try:
        with os.fdopen(fd, "w", newline="", encoding="utf-8") as fh:
            fh.write(header(columns))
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
    except OSError as exc:
        print(exc.strerror or str(exc), file=sys.stderr)
        return 4
    if pending:
        print(f"a torn row of {len(pending)} bytes at the end of the input", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
