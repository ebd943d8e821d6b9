"""Value types of the commands' options that several commands share (argparse ``type=``): a wrong
value ends the command with argparse's usage message and exit 2, before any work."""

from __future__ import annotations

import argparse
from pathlib import Path

#: the most worker processes a command starts: far more than the cores of any one machine, far fewer
#: than a mistyped count (``--workers 100000000``) would try to start
MAX_WORKERS = 1024


def add_version(ap: argparse.ArgumentParser) -> None:
    """``--version``: the command's name and the package's version."""
    from . import __version__

    ap.add_argument("--version", action="version", version=f"%(prog)s {__version__}")


#: the epilog of the project's small module commands (build, systems, blocks, stability, documentation)
TOOL_EXIT_CODES = "exit codes: 0 done, 1 an error (its message names the file or value), 2 a bad option"


def invoked_as(module: str) -> str:
    """The command's name as the user typed it: ``python master/run.py``, ``python -m ftq_fmu``, or the
    console script's name; ``module`` is the package a ``__main__.py`` belongs to."""
    import sys

    arg0 = Path(sys.argv[0])
    if arg0.name == "__main__.py":
        return f"python -m {module}"
    return f"python {sys.argv[0]}" if arg0.suffix == ".py" else arg0.name


def plain(text: str) -> str:
    """A docstring as a command's help shows it: without reStructuredText's ``double backticks``."""
    return text.replace("``", "")


def folder(text: str) -> Path:
    """A folder to write into; an empty value would be the current folder, unasked."""
    if not text.strip():
        raise argparse.ArgumentTypeError("empty: give a folder (for the current one, '.')")
    return Path(text)


def workers(text: str) -> int:
    """A number of worker processes, 1 to ``MAX_WORKERS``."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 1 <= n <= MAX_WORKERS:
        raise argparse.ArgumentTypeError(f"{n} is not between 1 and {MAX_WORKERS}")
    return n
