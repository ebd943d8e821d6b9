#!/usr/bin/env python3
"""Run an SSP system: ``python master/run.py system.ssp [--stop 40 --step 1e-3 --output out.csv ...]``.

A thin command line over ``sspmaster``; ``--help`` lists the options.  The project's own
archives (``system.ssp``, ``ssp/*.ssp``) and their FMUs are built first when missing or stale.
"""

import sys
from pathlib import Path

try:
    from ftq_fmu.cli import run_main
except ImportError:  # running from a checkout without installing: use src/
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
    from ftq_fmu.cli import run_main

if __name__ == "__main__":
    sys.exit(run_main())
