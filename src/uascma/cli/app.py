"""The ``uascma`` command line: the parser of every command group, and :func:`main`.

Every error a user can cause (bad config, bad model file, bad argument) prints one line
``uascma: error: ...`` on stderr and exits with code 2, with no traceback.

Each command group is one module of :mod:`uascma.cli` with an ``add_*`` function that registers
its subcommands; each subcommand's handler takes the parsed arguments and returns the process
exit code. The parser imports no numerical library (``uascma --help`` starts fast).

The library logs (:mod:`logging`, the ``uascma`` loggers); :func:`main` sends those records to
stderr while a command runs, one line each, ``uascma: notice: ...`` (info), ``uascma: warning:
...``, ``uascma: error: ...`` (``uascma: debug: ...`` with ``-v``): notices and up by default,
warnings and errors only with ``-q``, everything with ``-v`` (:func:`logging_to_stderr`).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Iterator, Sequence
from typing import TextIO

from uascma import __version__, aot, jitcache
from uascma.cli import (
    analysis,
    campaign,
    case_study,
    claims,
    fit,
    fly,
    model,
    numerics,
    reproduce,
    tmat,
    warm,
)
from uascma.cli.common import EXIT_USAGE, Parser, given_options
from uascma.cli.environment import (
    check_environment,
    check_third_party_config,
    third_party_config_failure,
)
from uascma.errors import UascmaError
from uascma.validate import prepare_outputs


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser."""
    parser = Parser(prog="uascma", description="Risk-aware MDP and POMDP contingency management "
                    "autonomy for multirotor UAS.")
    parser.add_argument("--version", action="version", version=f"uascma {__version__}")
    noise = parser.add_mutually_exclusive_group()
    noise.add_argument("-v", "--verbose", dest="log_level", action="store_const",
                       const=logging.DEBUG, default=logging.INFO,
                       help="also the library's debug records on stderr (before the command: "
                            "uascma -v COMMAND ...)")
    noise.add_argument("-q", "--quiet", dest="log_level", action="store_const",
                       const=logging.WARNING,
                       help="only warnings and errors on stderr: no notices, no compile notice "
                            "unless UASCMA_COMPILE_NOTICE=1 (before the command; a command's "
                            "own --quiet, as solve pomdp's, is another option)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=Parser)
    model.add_model(sub)
    solve_sub = model.add_solve(sub)
    model.add_export(sub)
    model.add_sensitivity(sub)
    fly.add_fly_parser(sub)
    case_study.add_case_study_parser(sub)
    tmat.add_tmat(sub)
    campaign.add_campaign(sub)
    campaign.add_report(sub)
    campaign.add_compare(sub)
    reproduce.add_reproduce(sub)
    analysis.add_solve_cmdp(solve_sub)  # verify, solve cmdp, calibrate
    analysis.add_verify(sub)
    analysis.add_calibrate(sub)
    fit.add_fit(sub)  # fit, robustness
    fit.add_robustness(sub)
    claims.add_claims_parser(sub)  # the claims ledger
    numerics.add_numerics(sub)  # the fingerprint, a Dask worker's environment
    warm.add_warm(sub)  # compile the kernels now, once
    from uascma.cli import mavlink  # serve --mavlink, replay (pymavlink: only when they run)
    mavlink.add_mavlink(sub)
    return parser


def _expected_failure(exc: BaseException) -> str | None:
    """The one-line message of an expected failure (a path, a store, a decode error), or
    ``None`` for a bug (which keeps its traceback)."""
    if isinstance(exc, UascmaError):
        return str(exc)
    if isinstance(exc, OSError):
        where = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
        return f"{where + ': ' if where else ''}{exc.strerror or exc}"
    if isinstance(exc, UnicodeError):
        return f"not valid text: {exc}"
    if isinstance(exc, RecursionError):
        return "the input is nested too deeply"
    if isinstance(exc, MemoryError):
        return "out of memory (set UASCMA_MEMORY_BUDGET lower to be refused earlier)"
    json = sys.modules.get("json")
    if json is not None and isinstance(exc, json.JSONDecodeError):
        return f"not valid JSON: {exc}"
    sqlite3 = sys.modules.get("sqlite3")
    if sqlite3 is not None and isinstance(exc, sqlite3.Error):
        return f"result store (SQLite): {exc}"
    zipfile = sys.modules.get("zipfile")
    if zipfile is not None and isinstance(exc, zipfile.BadZipFile):
        return f"not a valid .npz/zip file: {exc}"
    return third_party_config_failure(exc)  # numba's or Dask's settings, else a bug


#: The exit code after a broken pipe: 128 + SIGPIPE, that of a Unix tool the signal stopped.
EXIT_BROKEN_PIPE = 128 + 13


def _quiet_stdout() -> None:
    """After a broken pipe: send what is left of stdout to /dev/null (nothing more is written,
    no error at exit when Python flushes it)."""
    import contextlib
    import os

    with contextlib.suppress(OSError, ValueError, AttributeError):  # stdout is not a file
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 ok, 1 a check failed, 2 bad input).

    Every expected failure (bad argument, config or environment variable, a path that cannot
    be read or written, a corrupt store or file) is one line ``uascma: error: ...`` on stderr and
    exit code 2; output locations are checked before the work starts. When the reader of the
    output goes away (``uascma ... | head``), the command stops silently with exit code 141
    (128 + SIGPIPE), as Unix tools do.
    """
    try:
        return _main(argv)
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_BROKEN_PIPE


class _StderrHandler(logging.StreamHandler):
    """Records to the ``sys.stderr`` of the moment (a redirection or a test's capture made after
    the handler), never failing: a run whose stderr is closed or full goes on."""

    def __init__(self) -> None:
        super().__init__()
        self.setFormatter(_LineFormatter())

    @property
    def stream(self) -> TextIO:
        return sys.stderr

    @stream.setter
    def stream(self, _value: object) -> None:
        pass

    def handleError(self, record: logging.LogRecord) -> None:
        if isinstance(sys.exc_info()[1], OSError | ValueError):  # stderr closed or full
            return
        super().handleError(record)


#: how a record's level is worded on the command line (above WARNING: error; below: debug)
_LEVEL_WORDS = {logging.DEBUG: "debug", logging.INFO: "notice", logging.WARNING: "warning"}


class _LineFormatter(logging.Formatter):
    """``uascma: LEVEL: message``, the level as the command line words it."""

    def format(self, record: logging.LogRecord) -> str:
        word = _LEVEL_WORDS.get(record.levelno, "error" if record.levelno > logging.WARNING
                                else "debug")
        text = " ".join(record.getMessage().split("\n"))
        if record.exc_info:  # a record of a bug, traceback and all
            text += "\n" + self.formatException(record.exc_info)
        return f"uascma: {word}: {text}"


@contextlib.contextmanager
def logging_to_stderr(level: int) -> Iterator[None]:
    """While it lasts, the ``uascma`` loggers' records of ``level`` and up go to stderr, one
    line each (:class:`_LineFormatter`), and at a level above ``INFO`` (``-q``) the compile
    notice is hushed (:func:`uascma.jitcache.hush`); afterwards the loggers are as they were
    (a program that calls :func:`main` keeps its own logging)."""
    root = logging.getLogger("uascma")
    handler = _StderrHandler()
    before = root.level
    root.addHandler(handler)
    root.setLevel(level)
    jitcache.hush(level > logging.INFO)
    try:
        yield
    finally:
        jitcache.hush(False)
        root.setLevel(before)
        root.removeHandler(handler)


def _command_words(argv: Sequence[str]) -> list[str]:
    """``argv`` from the command on: without ``uascma``'s own options (``-v``, ``-q``)."""
    words = list(argv)
    first = next((i for i, w in enumerate(words) if not w.startswith("-")), len(words))
    return words[first:]


def _main(argv: Sequence[str] | None) -> int:
    try:
        check_environment()  # before numba is imported: it reads its variables at import
        jitcache.use_cli_opt_level()
        aot.use_cli_default()
    except UascmaError as exc:
        print(f"uascma: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_USAGE
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        args.given_options = given_options(_command_words(sys.argv[1:] if argv is None
                                                          else argv))
    except SystemExit as exc:  # a usage error (one line, already printed), --help, --version
        sys.stdout.flush()
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    with logging_to_stderr(args.log_level):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    """Run the parsed command: its exit code, an expected failure as one line."""
    try:
        prepare_outputs(args)
        check_third_party_config(args)
        code = int(args.handler(args))
        sys.stdout.flush()  # a closed pipe is noticed here, not at exit
        return code
    except KeyboardInterrupt as exc:
        # SIGTERM or SIGHUP during a campaign arrives as a KeyboardInterrupt that names its
        # signal (uascma.campaign.runner.Stopped): exit as a process that signal stopped
        signum = getattr(exc, "signum", None)
        if isinstance(signum, int):
            import signal

            print(f"uascma: stopped by {signal.Signals(signum).name}", file=sys.stderr)
            return 128 + signum
        print("uascma: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        raise
    except Exception as exc:
        message = _expected_failure(exc)
        if message is None:
            raise
        print(f"uascma: error: {' '.join(message.split())}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
