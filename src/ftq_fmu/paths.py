"""Where the project's sources and build products live, in a checkout and in an installed package.

- **Checkout** (an editable install, or ``master/run.py`` from a clone): the SSP sources are
  ``ssp/``, built FMUs go to ``fmus/``, ``system.ssp`` to the root and the other archives to
  ``ssp/``, as the README describes.
- **Installed package** (``pip install .``): the SSP sources are package data
  (``ftq_fmu/_data/ssp``, copied there by ``setup.py`` at build time); FMUs and archives are built
  into a per-user cache, ``$FTQ_CACHE_DIR`` or ``$XDG_CACHE_HOME/ftq-fmu`` (``~/.cache/ftq-fmu``),
  in a folder per package version and Python, so two environments never share a build (the
  portable build's CPython, one for all, is in ``portable/`` of that cache: ``fmu.portable``).

``$FTQ_BUILD_DIR`` moves every build product (FMUs to ``fmus/``, archives to ``ssp/`` below it) out
of the checkout: the tests set it, so that they leave a user's checkout as they found it.
``$FTQ_FMU_DIR`` overrides where FMUs are built in all cases.  Builds take ``build_lock``, so
concurrent first runs (terminals, sweep workers, CI jobs) wait for one another instead of writing
the same files.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
_ROOT = PACKAGE.parents[1]
#: the repository root when running from a checkout, else None
CHECKOUT: Path | None = _ROOT if (_ROOT / "pyproject.toml").is_file() and (_ROOT / "ssp" / "systems").is_dir() else None
SSP_DIR = CHECKOUT / "ssp" if CHECKOUT else PACKAGE / "_data" / "ssp"


def cache_root() -> Path:
    """The per-user cache, ``$FTQ_CACHE_DIR`` or ``$XDG_CACHE_HOME/ftq-fmu``: what all versions and
    environments share (the portable build's CPython, ``fmu.portable``), and their folders."""
    return Path(
        os.environ.get("FTQ_CACHE_DIR")
        or os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache"), "ftq-fmu")
    )


def cache_dir() -> Path:
    """The per-user build cache of this package version and Python (installed mode)."""
    from . import __version__

    base = cache_root()
    env = hashlib.sha256(sys.prefix.encode()).hexdigest()[:8]  # one build per environment
    tag = f"{__version__}-py{sys.version_info[0]}{sys.version_info[1]}-{env}"
    return Path(base) / tag


def build_dir() -> Path | None:
    """``$FTQ_BUILD_DIR``: where all build products go instead of the checkout or the cache (unset: None)."""
    return Path(os.environ["FTQ_BUILD_DIR"]) if os.environ.get("FTQ_BUILD_DIR") else None


def fmu_dir() -> Path:
    if os.environ.get("FTQ_FMU_DIR"):
        return Path(os.environ["FTQ_FMU_DIR"])
    if build_dir():
        return build_dir() / "fmus"
    return CHECKOUT / "fmus" if CHECKOUT else cache_dir() / "fmus"


def archive_dir(name: str) -> Path:
    """Where the archive ``<name>.ssp`` of a project system is built."""
    if build_dir():
        return build_dir() / "ssp"
    if CHECKOUT:
        return CHECKOUT if name == "system" else CHECKOUT / "ssp"
    return cache_dir() / "ssp"


def build_lock(folder: Path):
    """An exclusive lock on ``folder/.ftq-build.lock`` (blocking), held while building into it
    (``sspmaster.cache.build_lock``)."""
    from sspmaster.cache import build_lock as lock

    return lock(folder, ".ftq-build.lock")
