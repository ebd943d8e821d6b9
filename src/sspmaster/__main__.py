"""``python -m sspmaster MODEL [options]``: run any SSP or FMU (nothing built, no model metrics)."""

import sys

from .cli import run_main

if __name__ == "__main__":
    sys.exit(run_main())
