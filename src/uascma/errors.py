"""Errors that carry one clear message naming the culprit.

Every error a user can cause (a bad config key, a malformed model file, a bad command-line
argument) is raised as a subclass of :class:`UascmaError`; the CLI prints its message on one line
and exits with code 2, without a traceback.
"""

from __future__ import annotations


class UascmaError(Exception):
    """Base class of all errors caused by user input."""


def _located(message: str, *where: str | None) -> str:
    """``message`` behind each given place (file, key, line), each followed by ``": "``."""
    return "".join(f"{w}: " for w in where if w is not None) + message


class ConfigError(UascmaError):
    """A config file is missing, unreadable, or fails validation.

    The message names the file and the dotted key that is wrong, and why, in one format:
    ``configs/hifi.toml: battery.cell_capacity_ah: must be a finite number in (0, 1000], got nan``.
    """

    def __init__(self, message: str, *, key: str | None = None, path: str | None = None):
        self.key = key
        self.path = path
        super().__init__(_located(message, path, key))


class ModelFileError(UascmaError):
    """A model file (``.pomdp``, ``.npz``, policy file) is malformed.

    The message names the file, the line number where it applies, and what was expected.
    """

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None):
        self.path = path
        self.line = line
        if path is None:
            where = None if line is None else f"line {line}"
        else:
            where = path if line is None else f"{path}:{line}"
        super().__init__(_located(message, where))


class ModelConsistencyError(UascmaError):
    """A built model fails the consistency check (probabilities, absorbing states, actions)."""


def one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line (its whitespace collapsed), or its type's name when it
    has none: how a third-party failure is quoted in a one-line error."""
    return " ".join(str(exc).split()) or type(exc).__name__
