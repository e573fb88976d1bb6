"""Small file helpers: atomic writes, so that an interrupted command leaves nothing half-written."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uascma import envvars


def default_cache_dir() -> Path:
    """The user's uascma cache: ``$UASCMA_CACHE_DIR``, else ``$XDG_CACHE_HOME/uascma``, else
    ``~/.cache/uascma`` (solved policies, LandPract databases, planned missions); read by
    :func:`uascma.envvars.cache_dir` (empty is unset, ``~`` expanded, a bad value an error)."""
    return envvars.cache_dir()


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it onto ``path``.

    The rename is atomic on POSIX file systems: readers see the old file or the new one, never a
    partial one. On any error the temporary file is removed and ``path`` is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        write(tmp)
        # mkstemp creates 0600; give the file the permissions a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def atomic_write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as indented, strict JSON to ``path`` atomically (see :func:`dumps`)."""
    return atomic_write_text(path, dumps(data, indent=2, what=str(path)) + "\n")


def dumps(data: Any, *, what: str = "JSON output", **kwargs: Any) -> str:
    """``json.dumps`` that refuses NaN and infinity (they are not JSON).

    Raises:
        UascmaError: naming ``what`` and where in ``data`` the first non-finite number is.
    """
    try:
        return json.dumps(data, allow_nan=False, **kwargs)
    except ValueError as exc:
        from uascma.errors import UascmaError

        where = _non_finite_at(data)
        if where is None:
            raise
        raise UascmaError(f"{what}: a non-finite number ({where[1]}) at {where[0] or 'the top'}; "
                          "refusing to write it as JSON") from exc


def _non_finite_at(data: Any, where: str = "") -> tuple[str, float] | None:
    import math

    if isinstance(data, float) and not math.isfinite(data):
        return where, data
    if isinstance(data, dict):
        items = data.items()
    elif isinstance(data, list | tuple):
        items = enumerate(data)
    else:
        return None
    for k, v in items:
        found = _non_finite_at(v, f"{where}.{k}" if where else str(k))
        if found is not None:
            return found
    return None


def package_version_bytes(package: str) -> bytes:
    """The bytes of an installed package's ``_version.py`` or ``version.py`` (numba, llvmlite,
    SciPy), found without importing it: a cache key's fingerprint of that package's version."""
    import importlib.util

    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        return b"absent"
    folder = Path(next(iter(spec.submodule_search_locations)))
    for name in ("_version.py", "version.py"):
        if (folder / name).exists():
            return (folder / name).read_bytes()
    return str(folder).encode()
