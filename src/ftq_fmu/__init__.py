"""ftq-fmu: quadrotor trajectory tracking with a fixed-time differentiator, as FMUs, SSP and a master."""

__version__ = "0.1.0"


def _register_interpreter_protocol() -> None:
    """The master's threads learn how this project's FMUs get interpreters of their own (also
    found through the package's entry point, ``pyproject.toml``)."""
    from sspmaster.interpreters import register

    from .fmu.protocol import PROTOCOL

    register(PROTOCOL)


_register_interpreter_protocol()


def run(*args, **kwargs):
    """Run an SSP system; see ``ftq_fmu.api.run``."""
    from .api import run as _run

    return _run(*args, **kwargs)
