"""Exceptions that name the offending field, file or argument.

Every error aerowrench raises on bad input is an :class:`AerowrenchError`; the command line prints
it as one line ``aerowrench: error: ...`` and exits with status 2. The exceptions pickle and
unpickle intact, so an error raised in a worker process reaches the parent unchanged.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = ["AerowrenchError", "ParameterError", "ScenarioError", "LogError", "OutputError",
           "did_you_mean"]


class AerowrenchError(Exception):
    """Base class of every error aerowrench raises on bad input."""

    def __reduce__(self):
        # the constructor's arguments (not the formatted message), then any attributes set later
        return (type(self), tuple(self.args), dict(self.__dict__))


class ParameterError(AerowrenchError, ValueError):
    """An invalid parameter value.

    Parameters
    ----------
    field : str
        Dotted name of the offending field (``"VehicleParams.mass"``), a file or an argument.
    reason : str
        Why the value is rejected, with the value itself.
    """

    def __init__(self, field: str, reason: str):
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")

    def __reduce__(self):
        return (type(self), (self.field, self.reason), dict(self.__dict__))


class ScenarioError(AerowrenchError, ValueError):
    """A scenario file that cannot be loaded (syntax, unknown field, bad value)."""


class LogError(AerowrenchError, ValueError):
    """A flight log that cannot be read (corrupt, truncated, missing topics or columns)."""


class OutputError(AerowrenchError, OSError):
    """An output that cannot be written (existing non-folder, read-only folder, full disk, long name).

    Parameters
    ----------
    path : str
        The file or folder that cannot be written.
    reason : str
        Why (the operating system's reason where there is one).
    errno : int, optional
        The operating system's error number, if any.
    """

    def __init__(self, path: str, reason: str, errno: int | None = None):
        self.path = str(path)
        self.reason = reason
        self.errno_code = errno
        Exception.__init__(self, f"{self.path}: {reason}")
        if errno is not None:
            self.errno = errno
        self.strerror = reason
        self.filename = self.path

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"

    def __reduce__(self):
        return (type(self), (self.path, self.reason, self.errno_code), dict(self.__dict__))


def did_you_mean(name: str, choices: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``choices`` (difflib), else ``""``."""
    close = difflib.get_close_matches(str(name), [str(c) for c in choices], n=3, cutoff=0.6)
    if not close:
        return ""
    return "; did you mean " + " or ".join(repr(c) for c in close) + "?"
