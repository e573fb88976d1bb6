"""Errors that carry one clear message naming the culprit.

Every error a user can cause (a bad config key, a malformed model file, a bad command-line
argument) is raised as a subclass of :class:`UascmaError`; the CLI prints its message on one line
and exits with code 2, without a traceback.
"""

from __future__ import annotations


class UascmaError(Exception):
    """Base class of all errors caused by user input."""


class ConfigError(UascmaError):
    """A config file is missing, unreadable, or fails validation.

    The message names the file and the dotted key that is wrong, and why, in one format:
    ``configs/hifi.toml: battery.cell_capacity_ah: must be a finite number in (0, 1000], got nan``.
    """

    def __init__(self, message: str, *, key: str | None = None, path: str | None = None):
        self.key = key
        self.path = path
        where = ""
        if path is not None:
            where += f"{path}: "
        if key is not None:
            where += f"{key}: "
        super().__init__(f"{where}{message}")


class ModelFileError(UascmaError):
    """A model file (``.pomdp``, ``.npz``, policy file) is malformed.

    The message names the file, the line number where it applies, and what was expected.
    """

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None):
        self.path = path
        self.line = line
        where = ""
        if path is not None:
            where += f"{path}"
            if line is not None:
                where += f":{line}"
            where += ": "
        elif line is not None:
            where += f"line {line}: "
        super().__init__(f"{where}{message}")


class ModelConsistencyError(UascmaError):
    """A built model fails the consistency check (probabilities, absorbing states, actions)."""


def one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line (its whitespace collapsed), or its type's name when it
    has none: how a third-party failure is quoted in a one-line error."""
    return " ".join(str(exc).split()) or type(exc).__name__
