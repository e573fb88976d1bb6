"""The command line's checks of its environment, before any work: uascma's own variables and
numba's (:mod:`uascma.envvars`), and, for a command that runs on Dask, Dask's configuration (its
YAML files and ``DASK_*`` variables). Each bad setting is one error naming it."""

from __future__ import annotations

import argparse
import os
import traceback

from uascma import envvars
from uascma.errors import UascmaError, one_line

#: where a failure inside a third-party library's configuration loading comes from
_CONFIG_LOADERS = {
    os.path.join("numba", "core", "config.py"): "numba's settings (the NUMBA_* variables)",
    os.path.join("dask", "config.py"): "Dask's configuration (DASK_CONFIG's YAML files and the "
                                       "DASK_* variables)",
}


def check_environment() -> None:
    """Every variable of :mod:`uascma.envvars` (uascma's and numba's); a bad one is an
    :class:`~uascma.envvars.EnvironmentVariableError`."""
    envvars.check_all()


def uses_dask(args: argparse.Namespace) -> bool:
    """Whether the command was asked to run on Dask (``--scheduler`` or ``--dask-local``)."""
    return (getattr(args, "scheduler", None) is not None
            or getattr(args, "dask_local", None) is not None)


def check_third_party_config(args: argparse.Namespace) -> None:
    """Dask's configuration, when the command runs on Dask (:func:`check_dask_config`)."""
    if uses_dask(args):
        check_dask_config()


def _first_line(exc: BaseException) -> str:
    return one_line(exc)[:300]


def check_dask_config() -> None:
    """Load Dask's configuration and check each ``DASK_*`` variable against the type of the
    setting it overrides (a time span such as ``10s``, a number, a flag).

    Raises:
        UascmaError: a YAML file that does not parse, or a variable whose value does not fit,
            named with its value.
    """
    try:
        import dask.config
        import distributed  # noqa: F401  (registers distributed's defaults)
        from dask.utils import parse_timedelta
    except ImportError:  # the dask extra is not installed: the executor says so
        return
    except Exception as exc:
        where = envvars.text("DASK_CONFIG") or "~/.config/dask"
        raise UascmaError(f"Dask's configuration in {where} (DASK_CONFIG) cannot be read: "
                          f"{_first_line(exc)}") from None
    defaults: dict = {}
    for d in dask.config.defaults:
        defaults = dask.config.merge(defaults, d)
    for name, value in sorted(os.environ.items()):
        if not name.startswith("DASK_") or name in ("DASK_CONFIG", "DASK_ROOT_CONFIG"):
            continue
        parsed = _leaf(dask.config.collect_env({name: value}))
        key = name[len("DASK_"):].lower().replace("__", ".")
        try:
            default = dask.config.get(key, config=defaults)
        except (KeyError, TypeError):
            continue  # a setting Dask itself does not define: not ours to judge
        problem = _misfit(parsed, default, parse_timedelta)
        if problem is not None:
            raise UascmaError(f"environment variable {name}={value!r}: {problem}")


def _leaf(tree: object) -> object:
    while isinstance(tree, dict) and len(tree) == 1:
        tree = next(iter(tree.values()))
    return tree


def _misfit(value: object, default: object, parse_timedelta) -> str | None:
    """Why ``value`` cannot replace ``default`` (``None`` when it can)."""
    if isinstance(default, bool):
        return None if isinstance(value, bool) else "expected True or False"
    if isinstance(default, int | float):
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        return None if ok else "expected a number"
    if isinstance(default, str):
        try:
            parse_timedelta(default)
        except (KeyError, ValueError, TypeError):
            return None  # not a time span: any text may be fine
        try:
            parse_timedelta(value)
        except (KeyError, ValueError, TypeError):
            return f"expected a time span such as {default!r} (s, ms, m, h units)"
    return None


def third_party_config_failure(exc: BaseException) -> str | None:
    """The one-line message of an error raised while numba or Dask loaded its configuration
    (``None`` when ``exc`` came from elsewhere)."""
    for frame in traceback.extract_tb(exc.__traceback__):
        for suffix, what in _CONFIG_LOADERS.items():
            if frame.filename.endswith(suffix):
                return f"{what}: {_first_line(exc)}"
    return None
