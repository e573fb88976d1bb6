"""``uascma numerics``: the numerics fingerprint of this process, and the environment a Dask
worker needs to compute under the same one (docs/reproducibility.md)."""

from __future__ import annotations

import argparse
import shlex

from uascma.cli.common import add_command


def worker_env_lines() -> list[str]:
    """The shell lines that give another process (a ``dask worker``) this process's NumPy and
    OpenBLAS settings: ``export NAME=VALUE`` for each variable of the portable mode
    (:func:`uascma.numerics.portable_settings`) this process runs under, ``unset NAME`` for one
    it does not (the native mode)."""
    from uascma import envvars, numerics

    lines = []
    for name in sorted(numerics.portable_settings()):
        value = envvars.text(name)
        lines.append(f"unset {name}" if value is None
                     else f"export {name}={shlex.quote(value)}")
    return lines


def _cmd_numerics(args: argparse.Namespace) -> int:
    """Print what this process's results depend on besides their inputs (the numerics
    fingerprint a campaign records and compares), or with --env the shell lines that give a
    Dask worker the same numerics: eval "$(uascma numerics --env)"; dask worker
    tcp://HOST:8786"""
    from uascma import __version__, numerics
    from uascma.cli.common import print_json

    if args.env:
        for line in worker_env_lines():
            print(line)
        return 0
    fp = numerics.fingerprint()
    if args.json:
        print_json({"uascma": __version__, "mode": numerics.mode(),
                    "digest": numerics.fingerprint_digest(fp), "fingerprint": fp})
        return 0
    print(f"uascma {__version__}, numerics {numerics.mode()}, fingerprint "
          f"{numerics.fingerprint_digest(fp)}")
    for key, value in fp.items():
        shown = " ".join(value) if isinstance(value, list) else value
        print(f"  {key}: {shown}")
    return 0


def add_numerics(sub: argparse._SubParsersAction) -> None:
    """Register ``numerics``."""
    cmd = add_command(sub, "numerics", _cmd_numerics,
                      help="this process's numerics fingerprint, and the environment a Dask "
                           "worker needs to share it")
    what = cmd.add_mutually_exclusive_group()
    what.add_argument("--env", action="store_true",
                      help="print the export/unset lines for a worker's shell (NumPy's and "
                           "OpenBLAS's CPU settings of this process)")
    what.add_argument("--json", action="store_true",
                      help="print the version, mode, digest and fingerprint as JSON")
