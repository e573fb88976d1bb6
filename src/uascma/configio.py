"""Reading the TOML files every config loader starts from, with one error for every failure."""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

from uascma.errors import ConfigError
from uascma.io import read_bytes


def packaged_config_path(name: str) -> Path:
    """Path of a config file shipped in ``uascma/configs`` (``"paper.toml"``)."""
    return Path(str(resources.files("uascma") / "configs" / name))


def read_toml_bytes(path: str | Path) -> tuple[dict[str, Any], bytes]:
    """Parse a TOML file; returns the mapping and the raw bytes (for hashing).

    Raises:
        ConfigError: the file is missing, unreadable (a folder, no permission), not UTF-8 or not
            TOML; the message names the file.
    """
    path = Path(path)
    raw = read_regular_file(path, MAX_CONFIG_BYTES, what="config")
    try:
        return tomllib.loads(raw.decode("utf-8")), raw
    except UnicodeDecodeError:
        raise ConfigError("not UTF-8 text", path=str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", path=str(path)) from None
    except RecursionError:
        raise ConfigError("not valid TOML: nested too deeply", path=str(path)) from None


#: Largest config file read (a config is a few KiB; this refuses ``/dev/zero`` and the like).
MAX_CONFIG_BYTES = 16 * 2**20


def read_regular_file(path: str | Path, max_bytes: int, *, what: str = "file") -> bytes:
    """The bytes of ``path``, which must be a regular file of at most ``max_bytes`` (and of the
    memory budget): :func:`uascma.io.read_bytes` with a :class:`ConfigError`.

    Raises:
        ConfigError: missing, a folder, a FIFO, socket or device, unreadable, or too large; the
            message names the file.
    """
    return read_bytes(path, max_bytes=max_bytes, what=what, error=ConfigError)


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file (see :func:`read_toml_bytes`)."""
    return read_toml_bytes(path)[0]


def read_checked(path: str | Path | None, default: Path,
                 check: Callable[[dict[str, Any], str], dict[str, Any]]
                 ) -> tuple[Path, dict[str, Any]]:
    """A config file, ``path`` or (None) ``default``, parsed and checked: its path and
    ``check(mapping, path)``, the checked mapping (``check`` is its schema's
    :func:`uascma.schema.check`, which raises a :class:`ConfigError` naming the file and the
    dotted key)."""
    p = Path(path) if path is not None else default
    return p, check(read_toml(p), str(p))
