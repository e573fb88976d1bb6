"""What every command group shares: the parser class, exit codes and limits, the common
arguments (config, SARSOP, POMCP, executors) and the progress bar."""

from __future__ import annotations

import argparse
import inspect
import math
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from uascma.errors import UascmaError
from uascma.names import DEFAULT_SARSOP_PRECISION, DEFAULT_SARSOP_TIMEOUT_S
from uascma.progress import ProgressEvent
from uascma.validate import (
    P_OBS_RANGE,
    arg_float,
    arg_int,
    arg_p_obs,
)

EXIT_USAGE = 2


#: Largest run or step count the command line accepts (the memory budget may refuse less).
MAX_COUNT = 10**12


#: Largest seed (the simulators' seeds are unsigned 64-bit; 63 bits keep every platform happy).
MAX_SEED = 2**63 - 1


#: Largest --workers / --dask-local accepted at all (above the core count a warning is printed).
MAX_WORKERS = 1024


class CLIError(UascmaError):
    """A bad command-line argument."""


_NEGATIVE_NUMBER = re.compile(r"^-\d+$|^-\d*\.\d+$")


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2.

    Options are never abbreviated (``--algo`` is not ``--algorithm``), and an unknown option is
    the first error reported, by name, with the closest known option suggested (before, for
    example, a missing required option)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs["allow_abbrev"] = False
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        """Print the one-line usage error and exit with code 2."""
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")

    def parse_known_args(  # type: ignore[override]  # one body for argparse's overloads
            self, args: Sequence[str] | None = None, namespace: Any = None
    ) -> tuple[Any, list[str]]:
        """``argparse``'s, after refusing an option this (innermost) parser does not know."""
        arg_list = sys.argv[1:] if args is None else list(args)
        mine = arg_list
        if any(isinstance(a, argparse._SubParsersAction) for a in self._actions):
            # a group's own options come before its subcommand; the rest is the subcommand's
            first = next((i for i, w in enumerate(arg_list) if not w.startswith("-")),
                         len(arg_list))
            mine = arg_list[:first]
        unknown = self.unknown_options(mine)
        if unknown:
            self.error(self.unknown_option_message(unknown[0]))
        return super().parse_known_args(arg_list, namespace)

    def unknown_options(self, args: Sequence[str]) -> list[str]:
        """The option-like words of ``args`` that name no option of this parser (``--x=1``
        counts as ``--x``; words after ``--`` and negative numbers are values)."""
        unknown = []
        for word in args:
            if word == "--":
                break
            if (not word.startswith("-") or word == "-" or " " in word
                    or _NEGATIVE_NUMBER.match(word)):
                continue
            name = word.split("=", 1)[0] if word.startswith("--") else word
            if name in self._option_string_actions:
                continue
            if not word.startswith("--") and word[:2] in self._option_string_actions:
                continue  # a short option with its value attached (-j4)
            unknown.append(name)
        return unknown

    def unknown_option_message(self, name: str) -> str:
        """``unrecognized arguments: --pobs (did you mean --p-obs?)``: the option it
        abbreviates, else the closest by spelling (``difflib``), if any is close."""
        import difflib

        known = [o for o in self._option_string_actions if o.startswith("--")]
        close = sorted(o for o in known if o.startswith(name) and len(name) > 2)[:1]
        close = close or difflib.get_close_matches(name, known, n=1, cutoff=0.75)
        hint = f" (did you mean {close[0]}?)" if close else ""
        return f"unrecognized arguments: {name}{hint}"


#: The options of the POMCP planner (:mod:`uascma.cli.pomcp`).
POMCP_FLAGS = ("--pomcp-sims", "--pomcp-seconds", "--pomcp-exploration", "--pomcp-rollout",
               "--pomcp-prior-visits", "--pomcp-belief")
#: The budget option of each online planner but POMCP (:mod:`uascma.cli.pomcp`), by policy.
PLANNER_FLAGS = {"despot": ("--despot-trials",), "pomcpow": ("--pomcpow-sims",)}
#: The options of the SARSOP solves (:func:`add_sarsop_args`).
SARSOP_FLAGS = ("--sarsop-precision", "--sarsop-timeout")


def refuse_planner_options(args: argparse.Namespace, policies: Sequence[str | None]) -> None:
    """Refuse the budget option of an online planner (:data:`PLANNER_FLAGS`) that none of
    ``policies`` is."""
    for policy, flags in PLANNER_FLAGS.items():
        if policy not in policies:
            refuse_options(args, flags, f"only --policy {policy} takes it")


def add_command(sub: argparse._SubParsersAction, name: str,
                handler: Callable[[argparse.Namespace], int], *,
                help: str) -> argparse.ArgumentParser:
    """Register the command ``name`` under ``sub``: ``help`` is its line in the group's list,
    the handler's docstring is what ``name --help`` describes it with, and the handler is what
    runs it. Returns the command's parser, for its arguments."""
    parser = sub.add_parser(name, help=help, description=inspect.getdoc(handler))
    parser.set_defaults(handler=handler)
    return parser


def given_options(argv: Sequence[str]) -> frozenset[str]:
    """The long options written on a command line (``--x=1`` counts as ``--x``; nothing after
    ``--``). Options are never abbreviated (:class:`Parser`), so these are their full names."""
    words = list(argv)
    if "--" in words:
        words = words[:words.index("--")]
    return frozenset(w.split("=", 1)[0] for w in words if w.startswith("--") and len(w) > 2)


def refuse_options(args: argparse.Namespace, flags: Sequence[str], why: str) -> None:
    """Refuse the first of ``flags`` given on the command line (``args.given_options``, set
    by :func:`uascma.cli.main`): it would do nothing here, and ``why`` says so.

    Raises:
        CLIError: ``--flag: why``.
    """
    given: frozenset[str] = getattr(args, "given_options", frozenset())
    for flag in flags:
        if flag in given:
            raise CLIError(f"{flag}: {why}")


def print_json(data: object) -> None:
    """Print ``data`` as strict JSON (no NaN), indented, with lists kept short
    (:func:`format_json`)."""
    print(format_json(data))


def format_json(data: object) -> str:
    """``data`` as strict JSON (no NaN), indented by two spaces, except that a list of scalars
    is written on one line and a list of small records (lists or objects of scalars, such as a
    flight's per-second ``[t, action]`` pairs) one record a line: long lists stay readable
    without one line per number.

    Raises:
        UascmaError: a non-finite number, named with where it is (:func:`uascma.io.dumps`).
    """
    import json

    from uascma.io import dumps

    dumps(data)  # the strict check, naming where a NaN is

    def scalar(x: object) -> bool:
        return x is None or isinstance(x, str | int | float | bool)

    def flat(x: object) -> bool:
        if isinstance(x, dict):
            return all(scalar(v) for v in x.values())
        if isinstance(x, list | tuple):
            return all(scalar(v) for v in x)
        return scalar(x)

    def one_line(x: object) -> str:
        return json.dumps(x, allow_nan=False, separators=(", ", ": "))

    def render(x: object, depth: int) -> str:
        pad, inner = "  " * depth, "  " * (depth + 1)
        if isinstance(x, dict):
            if not x:
                return "{}"
            items = [f"{inner}{json.dumps(str(k))}: {render(v, depth + 1)}" for k, v in x.items()]
            return "{\n" + ",\n".join(items) + f"\n{pad}}}"
        if isinstance(x, list | tuple):
            if not x or all(scalar(v) for v in x):
                return one_line(list(x))
            if all(flat(v) for v in x):
                return "[\n" + ",\n".join(inner + one_line(v) for v in x) + f"\n{pad}]"
            return ("[\n" + ",\n".join(inner + render(v, depth + 1) for v in x)
                    + f"\n{pad}]")
        return one_line(x)

    return render(data, 0)


def write_flight_figures(rec, mission, monitor, out: Path) -> None:
    """The figures of a flight command's ``--out`` (:func:`uascma.report.flight.write_figures`),
    drawn after the flight from its record, mission and fault monitor."""
    from uascma.report.flight import write_figures

    write_figures(rec, mission, out, monitor=monitor)


def refuse_non_finite(rec) -> None:
    """A flight whose physics went non-finite is an error (exit 2), not an outcome."""
    if rec.exit_status.value == "error-non-finite":
        raise UascmaError(f"the flight stopped at t = {rec.flight_time_s:.3f} s: {rec.reason}; "
                          "check the config's numbers")


def add_config_arg(parser: argparse.ArgumentParser) -> None:
    """Add ``--config F``, the decision-model config."""
    parser.add_argument("--config", metavar="F", type=Path, default=None,
                        help="model config (TOML); default: the paper's "
                             "(uascma/configs/paper.toml)")


def policy_settings(args: argparse.Namespace, cache_dir: Path | None, *, verbose: bool):
    """The :class:`~uascma.policies.PolicySettings` of the SARSOP and POMCP arguments
    (checked)."""
    from uascma.policies import PolicySettings

    if not args.sarsop_precision > 0:
        raise CLIError(f"--sarsop-precision {args.sarsop_precision}: must be > 0")
    if args.sarsop_timeout is not None and not args.sarsop_timeout > 0:
        raise CLIError(f"--sarsop-timeout {args.sarsop_timeout}: must be > 0 seconds")
    from uascma.policies.online import pomcp_options

    return PolicySettings(sarsop_precision=args.sarsop_precision,
                          sarsop_timeout=args.sarsop_timeout, cache_dir=cache_dir,
                          verbose=verbose, **pomcp_options(args))


def add_sarsop_args(parser: argparse.ArgumentParser) -> None:
    """Add ``--sarsop-precision`` and ``--sarsop-timeout``."""
    parser.add_argument("--sarsop-precision", type=arg_float(), default=DEFAULT_SARSOP_PRECISION,
                        metavar="E", help="target gap of the SARSOP solves "
                        f"(default {DEFAULT_SARSOP_PRECISION:g})")
    parser.add_argument("--sarsop-timeout", type=arg_float(), default=DEFAULT_SARSOP_TIMEOUT_S,
                        metavar="S", help="time limit of each SARSOP solve in seconds "
                        f"(default {DEFAULT_SARSOP_TIMEOUT_S:g})")


def add_pomcp_args(parser: argparse.ArgumentParser) -> None:
    """Add the POMCP planner's arguments (:mod:`uascma.cli.pomcp`)."""
    from uascma.cli.pomcp import add_pomcp_arguments

    add_pomcp_arguments(parser)


def campaign_progress_bar(desc: str, unit: str = "task"):
    """A progress display on stderr (:class:`LazyBar`) and the progress callback
    (:data:`uascma.progress.ProgressCallback`) that drives it. It appears at the first progress
    call, so that a run refused before it starts (a locked folder, a bad spec) prints its one
    error line only."""
    bar = LazyBar(desc, unit=unit)
    return bar, bar.on_progress


#: Not on a terminal, a progress line at every this fraction of the total...
PLAIN_STEP_FRACTION = 0.1
#: ... or when this many seconds passed since the last one, and at the end.
PLAIN_INTERVAL_S = 30.0


class LazyBar:
    """The command line's one progress display, on ``stream`` (stderr), created at its first
    update (``bar(done, total)``); ``write(line)`` prints a log line.

    On a terminal it is a tqdm bar (with the ETA), and log lines are written above it. Anywhere
    else (a log file, a pipe, CI) it prints plain lines, ``desc: done/total unit (pct %), ...``,
    at every :data:`PLAIN_STEP_FRACTION` of the total or :data:`PLAIN_INTERVAL_S` seconds and
    at the end, with no carriage returns; log lines are plain lines between them.
    """

    def __init__(self, desc: str, unit: str = "task", stream=None):
        self.desc = desc
        self.unit = unit
        self.stream = stream
        self._bar: Any = None  # a tqdm bar, once shown
        self._plain: dict[str, Any] | None = None
        self._postfix = ""

    def set_postfix(self, text: str) -> None:
        """Show ``text`` after the counts (``2 workers``): at once on a terminal, in the next
        plain line elsewhere."""
        self._postfix = text
        if self._bar is not None:
            self._bar.set_postfix_str(text)

    def _out(self):
        return sys.stderr if self.stream is None else self.stream

    def _terminal(self) -> bool:
        isatty = getattr(self._out(), "isatty", None)
        try:
            return bool(isatty and isatty())
        except ValueError:  # a closed stream
            return False

    def _get(self):
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(unit=self.unit, desc=self.desc, file=self._out())
            if self._postfix:
                self._bar.set_postfix_str(self._postfix, refresh=False)
        return self._bar

    def on_progress(self, event: ProgressEvent) -> None:
        """The progress callback of a library function (:mod:`uascma.progress`): the event's
        counts shown."""
        self(event.done, event.total)

    def __call__(self, done: int, total: int) -> None:
        if not self._terminal():
            self._plain_update(done, total)
            return
        bar = self._get()
        bar.total = total
        bar.n = done
        bar.refresh()

    def _plain_update(self, done: int, total: int) -> None:
        import time

        now = time.monotonic()
        if self._plain is None:
            self._plain = {"t0": now, "shown_t": now, "shown": None, "last": None}
        state = self._plain
        state["last"] = (done, total)
        step = max(1, math.ceil(total * PLAIN_STEP_FRACTION)) if total else 1
        shown = state["shown"]
        due = (shown is None or done // step > shown[0] // step or done >= total
               or now - state["shown_t"] >= PLAIN_INTERVAL_S)
        if due and (done, total) != shown:
            self._plain_line(done, total, now)

    def _plain_line(self, done: int, total: int, now: float) -> None:
        state = self._plain
        assert state is not None
        elapsed = now - state["t0"]
        pct = f" ({100 * done / total:.0f} %)" if total else ""
        eta = rate = ""
        if done > 0 and elapsed > 0:
            per_s = done / elapsed
            rate = (f", {per_s:.3g} {self.unit}s/s" if per_s >= 1
                    else f", {1 / per_s:.3g} s/{self.unit}")
        if 0 < done < total and elapsed > 0:
            eta = f", about {_duration(elapsed * (total - done) / done)} left"
        postfix = f", {self._postfix}" if self._postfix else ""
        print(f"{self.desc}: {done}/{total} {self.unit}s{pct}, {_duration(elapsed)}{rate}{eta}"
              f"{postfix}", file=self._out(), flush=True)
        state["shown"], state["shown_t"] = (done, total), now

    def write(self, line: str) -> None:
        """Print a log line: above the bar on a terminal, a plain line elsewhere."""
        if self._bar is not None:
            self._bar.write(line, file=self._out())
        else:
            print(line, file=self._out(), flush=True)

    def close(self) -> None:
        """Close the bar if it was shown (a plain display prints its last state if the last
        line did not)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self._plain is not None and self._plain["last"] != self._plain["shown"]:
            import time

            done, total = self._plain["last"]
            self._plain_line(done, total, time.monotonic())


def _duration(seconds: float) -> str:
    seconds = max(0, round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    minutes, s = divmod(seconds, 60)
    if minutes < 60:
        return f"{minutes} min {s:02d} s"
    hours, m = divmod(minutes, 60)
    return f"{hours} h {m:02d} min"


def check_executor_args(args: argparse.Namespace) -> None:
    """Refuse bad ``--workers``, ``--dask-local`` and ``--scheduler`` values before any work:
    a malformed scheduler address, flags that contradict each other (``--workers`` or
    ``--dask-local`` with ``--scheduler``, ``--workers`` with ``--dask-local``), and Dask
    asked for where its ``distributed`` package is not installed."""
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers {args.workers}: must be >= 1")
    if args.dask_local is not None and args.dask_local < 1:
        raise CLIError(f"--dask-local {args.dask_local}: must be >= 1")
    for option in ("cluster_kwargs", "cluster_scale"):
        if getattr(args, option, None) is not None and getattr(args, "cluster", None) is None:
            raise CLIError(f"--{option.replace('_', '-')} needs --cluster (the cluster class "
                           "or spec file it applies to)")
    for a, b in (("cluster", "scheduler"), ("cluster", "dask_local"), ("cluster", "workers"),
                 ("scheduler", "workers"), ("scheduler", "dask_local"),
                 ("dask_local", "workers")):
        if getattr(args, a, None) is not None and getattr(args, b, None) is not None:
            raise CLIError(f"--{b.replace('_', '-')} and --{a.replace('_', '-')} exclude each "
                           f"other: the tasks run {_EXECUTORS[a]}, not {_EXECUTORS[b]}; give "
                           "one of them")
    dask_options = [f"--{o.replace('_', '-')}" for o in ("cluster", "scheduler", "dask_local")
                    if getattr(args, o, None) is not None]
    if dask_options:
        import importlib.util

        if importlib.util.find_spec("distributed") is None:
            option = dask_options[0]
            raise CLIError(f"{option} needs Dask's 'distributed' package, which is not "
                           "installed: pip install 'uascma[dask]'")
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)


_EXECUTORS = {"cluster": "on the Dask cluster --cluster starts",
              "scheduler": "on the Dask scheduler's workers",
              "dask_local": "on a local Dask cluster",
              "workers": "in local worker processes"}


def check_scheduler_address(address: str) -> None:
    """Refuse a ``--scheduler`` that is not ``tcp://HOST:PORT`` or ``tls://HOST:PORT`` (a port
    in 1-65535, no path, no user name or password); ``tls://`` needs Dask's TLS settings."""
    from urllib.parse import urlsplit

    shown = f"--scheduler {address}"
    form = "expected tcp://HOST:PORT or tls://HOST:PORT"
    try:
        url = urlsplit(address)
    except ValueError as exc:
        raise CLIError(f"{shown}: not an address ({exc}); {form}") from None
    if url.scheme not in ("tcp", "tls") or not address.lower().startswith(url.scheme + "://"):
        raise CLIError(f"{shown}: {form}")
    if "@" in url.netloc:
        raise CLIError(f"{shown}: a user name or password has no place in a Dask address; "
                       f"{form}")
    if url.path or url.query or url.fragment or address.endswith(("?", "#")):
        raise CLIError(f"{shown}: nothing may follow HOST:PORT (found "
                       f"{address[len(url.scheme) + 3 + len(url.netloc):]!r}); {form}")
    if not url.hostname:
        raise CLIError(f"{shown}: no host; {form}")
    try:
        port = url.port
    except ValueError:
        port = -1
    if port is None:
        raise CLIError(f"{shown}: no port; {form} (a Dask scheduler listens on 8786 unless "
                       "told otherwise)")
    if not 1 <= port <= 65535:
        raise CLIError(f"{shown}: the port must be a whole number in 1-65535; {form}")
    if url.scheme == "tls":
        import dask.config

        if not (dask.config.get("distributed.comm.tls.ca-file", None)
                and dask.config.get("distributed.comm.tls.client.cert", None)):
            raise CLIError(f"{shown}: tls:// needs a security configuration: Dask's config "
                           "must name the CA file and this client's certificate "
                           "(distributed.comm.tls.ca-file, distributed.comm.tls.client.cert and "
                           ".key); none is set, or use tcp://")


def add_executor_args(parser: argparse.ArgumentParser) -> None:
    """Add ``--workers``, ``--scheduler`` and ``--dask-local`` (at most one of them)."""
    parser.add_argument("--workers", type=arg_int(1, MAX_WORKERS), default=None, metavar="N",
                        help="local worker processes (default: one per core)")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help="an existing Dask scheduler")
    parser.add_argument("--dask-local", type=arg_int(1, MAX_WORKERS), metavar="N",
                        help="start a Dask LocalCluster with N workers (dashboard link printed)")


def add_cluster_args(parser: argparse.ArgumentParser) -> None:
    """Add ``--cluster``, ``--cluster-kwargs`` and ``--cluster-scale``: a Dask cluster the
    command starts, runs on and closes (:func:`cluster_from_args`)."""
    parser.add_argument("--cluster", metavar="CLASS|FILE.toml",
                        help="start a Dask cluster of this class (e.g. "
                             "dask_jobqueue.SLURMCluster, dask_kubernetes.operator.KubeCluster) "
                             "or of a spec file (class, kwargs, scale), run on it and close it "
                             "(docs/cluster.md)")
    parser.add_argument("--cluster-kwargs", metavar="JSON",
                        help="the cluster class's keyword arguments, a JSON object (merged over "
                             "a spec file's), e.g. '{\"cores\": 8, \"memory\": \"16GB\"}'")
    parser.add_argument("--cluster-scale", type=arg_int(1, None), metavar="N",
                        help="scale the cluster to N workers before the run (dask-jobqueue "
                             "submits the jobs that hold them; default: as its keywords make "
                             "it)")


def cluster_from_args(args: argparse.Namespace):
    """The :class:`~uascma.campaign.runner.ClusterSpec` of ``--cluster`` (None without it),
    checked before any work: its form, and that the class imports and is a Dask cluster
    class."""
    if getattr(args, "cluster", None) is None:
        return None
    from uascma.campaign.runner import parse_cluster_spec

    spec = parse_cluster_spec(args.cluster, args.cluster_kwargs, args.cluster_scale)
    spec.resolve()
    return spec


def add_cma_pomdp_args(parser: argparse.ArgumentParser, *, required: bool) -> None:
    """Add ``--p-obs`` and ``--battery``, which select one CMA POMDP."""
    parser.add_argument("--p-obs", metavar="P", type=arg_p_obs, required=required,
                        help=f"build the CMA POMDP with observation accuracy P in {P_OBS_RANGE}")
    parser.add_argument("--battery", choices=("G", "M", "P", "unknown"), default="G",
                        help="battery health of the CMA POMDP's initial belief (default G)")
    add_config_arg(parser)


def cma_pomdp_from_args(args: argparse.Namespace):
    """The CMA POMDP that ``--config``, ``--p-obs`` and ``--battery`` name."""
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp

    return build_cma_pomdp(load_model_config(args.config), p_obs=args.p_obs,
                           battery=args.battery)

