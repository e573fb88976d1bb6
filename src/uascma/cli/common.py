"""What every command group shares: the parser class, exit codes and limits, the common
arguments (config, SARSOP, POMCP, executors) and the progress bar."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uascma.errors import UascmaError
from uascma.names import DEFAULT_SARSOP_PRECISION, DEFAULT_SARSOP_TIMEOUT_S
from uascma.validate import (
    arg_float,
    arg_int,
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


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        """Print the one-line usage error and exit with code 2."""
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def print_json(data: object) -> None:
    """Print ``data`` as strict JSON (no NaN), indented."""
    from uascma.io import dumps

    print(dumps(data, indent=2))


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


def campaign_progress_bar(desc: str):
    """A tqdm bar on stderr (tasks, with the ETA) and the ``progress(done, total)`` that
    drives it. The bar appears at the first progress call, so that a run refused before it
    starts (a locked folder, a bad spec) prints its one error line only."""
    bar = LazyBar(desc)
    return bar, bar


class LazyBar:
    """A tqdm progress bar on stderr created at its first update (``bar(done, total)``)."""

    def __init__(self, desc: str, unit: str = "task"):
        self.desc = desc
        self.unit = unit
        self._bar = None

    def _get(self):
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(unit=self.unit, desc=self.desc, file=sys.stderr)
        return self._bar

    def __call__(self, done: int, total: int) -> None:
        bar = self._get()
        bar.total = total
        bar.n = done
        bar.refresh()

    def write(self, line: str) -> None:
        """Print a line above the bar."""
        self._get().write(line)

    def close(self) -> None:
        """Close the bar if it was shown."""
        if self._bar is not None:
            self._bar.close()


def check_executor_args(args: argparse.Namespace) -> None:
    """Refuse bad ``--workers``, ``--dask-local`` and ``--scheduler`` values before any work:
    a malformed scheduler address, flags that contradict each other (``--workers`` or
    ``--dask-local`` with ``--scheduler``, ``--workers`` with ``--dask-local``), and Dask
    asked for where its ``distributed`` package is not installed."""
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers {args.workers}: must be >= 1")
    if args.dask_local is not None and args.dask_local < 1:
        raise CLIError(f"--dask-local {args.dask_local}: must be >= 1")
    for a, b in (("scheduler", "workers"), ("scheduler", "dask_local"),
                 ("dask_local", "workers")):
        if getattr(args, a) is not None and getattr(args, b) is not None:
            raise CLIError(f"--{b.replace('_', '-')} and --{a.replace('_', '-')} exclude each "
                           f"other: the tasks run {_EXECUTORS[a]}, not {_EXECUTORS[b]}; give "
                           "one of them")
    if args.scheduler is not None or args.dask_local is not None:
        import importlib.util

        if importlib.util.find_spec("distributed") is None:
            option = "--scheduler" if args.scheduler is not None else "--dask-local"
            raise CLIError(f"{option} needs Dask's 'distributed' package, which is not "
                           "installed: pip install 'uascma[dask]'")
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)


_EXECUTORS = {"scheduler": "on the Dask scheduler's workers",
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


def add_cma_pomdp_args(parser: argparse.ArgumentParser, *, required: bool) -> None:
    """Add ``--p-obs`` and ``--battery``, which select one CMA POMDP."""
    parser.add_argument("--p-obs", metavar="P", type=arg_float(), required=required,
                        help="build the CMA POMDP with observation accuracy P in [0.5, 1]")
    parser.add_argument("--battery", choices=("G", "M", "P", "unknown"), default="G",
                        help="battery health of the CMA POMDP's initial belief (default G)")
    add_config_arg(parser)


def cma_pomdp_from_args(args: argparse.Namespace):
    """The CMA POMDP that ``--config``, ``--p-obs`` and ``--battery`` name."""
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp

    if not 0.5 <= args.p_obs <= 1.0:
        raise CLIError(f"--p-obs {args.p_obs}: the observation accuracy must be in [0.5, 1]")
    return build_cma_pomdp(load_model_config(args.config), p_obs=args.p_obs,
                           battery=args.battery)

