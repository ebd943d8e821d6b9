"""Error types of ftq-fmu and the exit codes of the command-line tools.

| error                 | meaning                                                   | exit code |
|-----------------------|-----------------------------------------------------------|-----------|
| ``SspError``          | the SSP/SSD/SSV input is malformed, unsafe or inconsistent | 2         |
| ``FmuError``          | an FMU call failed (names the FMU, the call and the time)  | 3         |
| ``FtqError``          | any other failure the tools report                         | 1         |

Every message names the file, element, component or variable concerned.
"""

from __future__ import annotations


class FtqError(Exception):
    """Base class of the errors ftq-fmu reports to users."""

    exit_code = 1


class SspError(FtqError):
    """Bad SSP input.  ``source`` is the file (and line or element) the problem was found in."""

    exit_code = 2

    def __init__(self, message: str, source: str | None = None) -> None:
        super().__init__(f"{source}: {message}" if source else message)
        self.source = source


class FmuError(FtqError):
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
