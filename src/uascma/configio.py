"""Reading the TOML files every config loader starts from, with one error for every failure."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from uascma.errors import ConfigError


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
    """The bytes of ``path``, which must be a regular file of at most ``max_bytes``.

    Raises:
        ConfigError: missing, a folder, a FIFO or device, unreadable, or too large; the message
            names the file.
    """
    import os
    import stat

    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise ConfigError(f"{what} file not found, cannot read it", path=str(path)) from None
    except OSError as exc:
        raise ConfigError(f"cannot read {what}: {exc.strerror or exc}", path=str(path)) from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ConfigError(f"cannot read {what}: is a folder", path=str(path))
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"cannot read {what}: not a regular file (a FIFO, socket or device)",
                              path=str(path))
        if st.st_size > max_bytes:
            raise ConfigError(f"is {st.st_size:,} bytes, more than the {max_bytes:,} a {what} "
                              "file may have", path=str(path))
        with os.fdopen(fd, "rb", closefd=False) as fh:
            raw = fh.read(max_bytes + 1)
    except OSError as exc:
        raise ConfigError(f"cannot read {what}: {exc.strerror or exc}", path=str(path)) from None
    finally:
        os.close(fd)
    if len(raw) > max_bytes:
        raise ConfigError(f"is more than the {max_bytes:,} bytes a {what} file may have",
                          path=str(path))
    return raw


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file (see :func:`read_toml_bytes`)."""
    return read_toml_bytes(path)[0]
