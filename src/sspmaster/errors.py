"""The master's error types and the exit codes of its command line (and of commands built on it).

| error                 | meaning                                                          | exit code |
|-----------------------|------------------------------------------------------------------|-----------|
| ``MasterError``       | any other failure a tool reports (a build, a tune, a sweep case)   | 1         |
| ``SspError``          | the SSP/SSD/SSV/FMU input is malformed, unsafe, over a limit       | 2         |
| ``OptionError``       | a bad option, argument or specification (found before any work)    | 2         |
| ``FmuError``          | an FMU call failed (names the FMU, the call and the time)          | 3         |
| ``OutputError``       | a result file cannot be written (a folder, not writable, in use by | 4         |
|                       | another run, the disk full); nothing is left under its name       |           |
| ``Interrupted``       | SIGINT / SIGTERM: the rows up to the last communication point are  | 130 / 143 |
|                       | in place under the requested name                                 |           |

Every message names the file, element, component or variable concerned.
"""

from __future__ import annotations

import difflib
import signal


def did_you_mean(name: str, known, prefix: str = "; ") -> str:
    """``"; did you mean a, b?"`` for the known names closest to ``name`` (empty when none is close)."""
    close = difflib.get_close_matches(str(name), [str(k) for k in known], n=3)
    return f"{prefix}did you mean {', '.join(close)}?" if close else ""


class MasterError(Exception):
    """Base class of the errors the master (and a tool built on it) reports to users."""

    exit_code = 1


class SspError(MasterError):
    """Bad SSP input.  ``source`` is the file (and line or element) the problem was found in."""

    exit_code = 2

    def __init__(self, message: str, source: str | None = None) -> None:
        super().__init__(f"{source}: {message}" if source else message)
        self.source = source


class OptionError(MasterError):
    """A bad option or argument of a command or of the Python API, found before any work starts."""

    exit_code = 2


class OutputError(MasterError):
    """A result file could not be written; no file (whole or torn) is left under its name."""

    exit_code = 4


class Interrupted(MasterError):  # noqa: N818 - a signal, not a failure
    """The process got SIGINT or SIGTERM; the exit code is 128 + the signal number (130, 143)."""

    def __init__(self, signum: int, time: float | None = None) -> None:
        name = signal.Signals(signum).name
        where = f" at t = {time:.9g} s" if time is not None else ""
        super().__init__(f"interrupted by {name}{where}")
        self.signum = signum
        self.time = time
        self.exit_code = 128 + signum

    def __reduce__(self):
        return (type(self), (self.signum, self.time), self.__dict__)


class FmuError(MasterError):
    """An FMU call failed: ``component``, ``call`` and ``time`` say where; ``log`` holds its messages."""

    exit_code = 3

    def __init__(self, component: str, call: str, time: float | None, detail: str, log=()) -> None:
        where = f" at t = {time:.9g} s" if time is not None else ""
        super().__init__(f"FMU '{component}': {call} failed{where}: {detail}")
        self.component = component
        self.call = call
        self.time = time
        self.detail = detail
        self.log = list(log)

    def __reduce__(self):  # picklable, so a failed run's result can come back from a worker process
        return (type(self), (self.component, self.call, self.time, self.detail, self.log), self.__dict__)
