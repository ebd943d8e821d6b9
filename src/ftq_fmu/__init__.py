"""ftq-fmu: quadrotor trajectory tracking with a fixed-time differentiator, as FMUs, SSP and a master."""

__version__ = "0.1.0"


def run(*args, **kwargs):
    """Run an SSP system; see ``ftq_fmu.api.run``."""
    from .api import run as _run

    return _run(*args, **kwargs)
