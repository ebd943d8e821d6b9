"""The project's errors: the master's (``sspmaster.errors``: their exit codes, the command-line
tools' contract), whose base the project's own errors (a build, a tune, a sweep case) derive from,
named ``FtqError`` here."""

from sspmaster.errors import MasterError as FtqError

__all__ = ["FtqError"]
