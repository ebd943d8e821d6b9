"""``python -m ftq_fmu system.ssp [options]``: the project's master (as ``ftq-run`` and ``master/run.py``)."""

import sys

from .cli import run_main

if __name__ == "__main__":
    sys.exit(run_main())
