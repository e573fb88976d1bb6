"""Every file the project reads or writes goes through here: the safe readers and the checked
atomic writers.

Reading: :func:`read_bytes` (and :func:`read_text`, :func:`read_json`, :func:`read_maybe_gzip`,
:func:`load_npz`, :func:`file_sha256`) opens the file without blocking (a FIFO never hangs a
command), refuses anything that is not a regular file (a folder, FIFO, socket or device, named
in the message), and refuses a file larger than the limit before reading it and again while
reading it (a file that grows, a ``/proc`` file that claims size 0). The limit is the memory
budget (:func:`uascma.validate.memory_budget_bytes`, ``UASCMA_MEMORY_BUDGET``) unless the caller
gives a tighter one; for a gzip file it applies to the decompressed bytes, decompressed in
chunks, so a gzip bomb is refused after at most the limit.

Writing: :func:`atomic_write` (and :func:`atomic_open`, :func:`atomic_write_bytes`,
:func:`atomic_write_text`, :func:`atomic_write_json`, :func:`dumps`) are those of
:mod:`uascma.persist`, importable from here too: a fresh temporary file beside the target
(``mkstemp``: a unique name, created exclusively), flushed to disk and renamed onto the target, so
an interrupted or failed write (a full disk) leaves the old file or nothing, never a truncated file
under the final name. A target that exists and is a symbolic link, folder, FIFO, socket or
device is refused. :func:`save_figure` and :func:`save_csv` write through them. :func:`open_append`
opens a log for appending without following a symbolic link, and only if it is a regular file.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import stat
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from uascma import persist
from uascma.errors import ConfigError, ModelFileError, UascmaError
from uascma.persist import (  # noqa: F401  (the atomic writers, one source: re-exported)
    FileWriteError,
    atomic_open,
    atomic_write,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    check_write_target,
    dumps,
)

#: the error a reader raises: :class:`ConfigError` (configs, maps) or :class:`ModelFileError`
#: (model files, policies, stores' manifests), or any subclass of either
ReadError = type[ConfigError] | type[ModelFileError]

#: bytes read or decompressed at a time
_CHUNK = 1 << 20
#: Largest JSON document (a manifest, a flight summary, a solve record) read back
MAX_DOCUMENT_BYTES = 64 * 2**20

def say(line: str) -> None:
    """Print ``line`` on stderr, and never fail for it: a run whose stderr is closed or full
    (``2>/dev/full``) goes on and stores its results."""
    import sys

    with contextlib.suppress(OSError, ValueError):
        print(line, file=sys.stderr)


def default_cache_dir() -> Path:
    """The user's uascma cache: ``$UASCMA_CACHE_DIR``, else ``$XDG_CACHE_HOME/uascma``, else
    ``~/.cache/uascma`` (solved policies, LandPract databases, planned missions, compiled
    kernels): :func:`uascma.persist.cache_root`."""
    return persist.cache_root()


#: what a file that is not a regular file is, for an error message
_kind = persist.kind_of


def _fail(error: ReadError, message: str, path: Path, key: str | None) -> UascmaError:
    if issubclass(error, ConfigError):
        return error(message, path=str(path), key=key)
    return error(message, path=str(path))


def read_limit(max_bytes: int | None = None) -> int:
    """The most bytes a reader takes: the memory budget, or ``max_bytes`` if it is tighter."""
    from uascma.validate import memory_budget_bytes

    budget = memory_budget_bytes()
    return budget if max_bytes is None else min(int(max_bytes), budget)


def _too_big(error: ReadError, verb: str, size: int | None, limit: int, max_bytes: int | None,
             what: str, path: str | os.PathLike[str], key: str | None,
             note: str = "") -> UascmaError:
    """The error of a file over its limit (the reader's own, ``max_bytes``, or the memory
    budget's); ``size`` is ``None`` when only "more than the limit" is known."""
    from uascma.validate import BUDGET_ENV, _human

    if max_bytes is not None and limit == max_bytes:
        amount = f"{verb} {size:,} bytes, more than" if size is not None else f"{verb} more than"
        text = f"{amount} the {limit:,} bytes a {what} file may have{note}"
    else:
        amount = (f"{verb} {size:,} bytes" if size is not None
                  else f"{verb} more than {limit:,} bytes")
        text = (f"{amount}, which exceeds the memory budget {_human(limit)} for a {what} file "
                f"(set {BUDGET_ENV} to change the budget)")
    return _fail(error, text, Path(path), key)


@contextlib.contextmanager
def open_regular(path: str | os.PathLike[str], *, what: str = "file",
                 error: ReadError = ConfigError, key: str | None = None,
                 max_bytes: int | None = None,
                 limit_note: str = "") -> Iterator[tuple[IO[bytes], int]]:
    """``with open_regular(path) as (fh, size):`` a binary handle on ``path`` and its size.

    The file is opened with ``O_NONBLOCK`` (opening a FIFO does not wait for a writer), then
    checked on the open descriptor: it must be a regular file of at most :func:`read_limit`
    bytes. A symbolic link is followed (a config may be a link); a dangling one is "not found".
    ``limit_note`` is added to a too-large error (where ``max_bytes`` comes from).

    Raises:
        ConfigError or ModelFileError (``error``): missing, not a regular file (which kind it is),
            unreadable, or too large; the message names the file (and ``key``).
    """
    path = Path(path)
    limit = read_limit(max_bytes)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise _fail(error, f"{what} file not found, cannot read it", path, key) from None
    except OSError as exc:
        reason = exc.strerror or str(exc)
        if exc.errno == errno.ENXIO:  # a socket (or a device without its driver)
            with contextlib.suppress(OSError):
                reason = _kind(os.stat(path).st_mode)
        raise _fail(error, f"cannot read {what}: {reason}", path, key) from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise _fail(error, f"cannot read {what}: is a folder", path, key)
        if not stat.S_ISREG(st.st_mode):
            raise _fail(error, f"cannot read {what}: not a regular file but "
                        f"{_kind(st.st_mode)}", path, key)
        if st.st_size > limit:
            raise _too_big(error, "is", st.st_size, limit, max_bytes, what, path, key,
                           limit_note)
        os.set_blocking(fd, True)
        fh = os.fdopen(fd, "rb", closefd=True)
    except BaseException:
        os.close(fd)
        raise
    with fh:
        try:
            yield fh, st.st_size
        except OSError as exc:
            raise _fail(error, f"cannot read {what}: {exc.strerror or exc}", path, key) from None


def read_bytes(path: str | os.PathLike[str], *, max_bytes: int | None = None,
               what: str = "file", error: ReadError = ConfigError,
               key: str | None = None) -> bytes:
    """The bytes of the regular file ``path``, at most :func:`read_limit` of them (see
    :func:`open_regular` for the checks and the errors)."""
    limit = read_limit(max_bytes)
    with open_regular(path, what=what, error=error, key=key, max_bytes=max_bytes) as (fh, _):
        raw = fh.read(limit + 1)
    if len(raw) > limit:  # it grew, or claims a size it does not have (/proc)
        raise _too_big(error, "is", None, limit, max_bytes, what, path, key)
    return raw


def read_text(path: str | os.PathLike[str], *, max_bytes: int | None = None,
              what: str = "file", error: ReadError = ConfigError,
              key: str | None = None) -> str:
    """:func:`read_bytes` decoded as UTF-8 (an error naming the file if it is not)."""
    raw = read_bytes(path, max_bytes=max_bytes, what=what, error=error, key=key)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _fail(error, f"{what} file is not UTF-8 text ({exc.reason} at byte {exc.start})",
                    Path(path), key) from None


def read_json(path: str | os.PathLike[str], *, max_bytes: int | None = None,
              what: str = "file", error: ReadError = ConfigError,
              key: str | None = None) -> Any:
    """:func:`read_text` parsed as JSON (an error naming the file if it is not JSON)."""
    text = read_text(path, max_bytes=max_bytes, what=what, error=error, key=key)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise _fail(error, f"{what} file is not valid JSON: {exc}", Path(path), key) from None
    except RecursionError:
        raise _fail(error, f"{what} file is not valid JSON: nested too deeply", Path(path),
                    key) from None


def read_maybe_gzip(path: str | os.PathLike[str], *, max_bytes: int | None = None,
                    what: str = "file", error: ReadError = ConfigError,
                    key: str | None = None, limit_note: str = "") -> bytes:
    """The bytes of ``path``, decompressed if it is gzip data (recognised by its magic bytes).

    The limit (:func:`read_limit`) applies to the compressed file and to the **decompressed**
    bytes, which are produced a chunk at a time: a gzip bomb is refused once the limit is
    passed, having used about the limit's memory.
    """
    import gzip
    import zlib

    limit = read_limit(max_bytes)
    path = Path(path)
    with open_regular(path, what=what, error=error, key=key, max_bytes=max_bytes,
                      limit_note=limit_note) as (fh, _):
        magic = fh.read(2)
        fh.seek(0)
        if magic != b"\x1f\x8b":
            raw = fh.read(limit + 1)
            if len(raw) > limit:
                raise _too_big(error, "is", None, limit, max_bytes, what, path, key)
            return raw
        parts: list[bytes] = []
        total = 0
        try:
            with gzip.GzipFile(fileobj=fh, mode="rb") as gz:
                while chunk := gz.read(min(_CHUNK, limit + 1 - total)):
                    parts.append(chunk)
                    total += len(chunk)
                    if total > limit:
                        raise _too_big(error, "gzip data decompressed to", None, limit,
                                       max_bytes, what, path, key,
                                       f"{limit_note}; the rest was refused unread")
        except (EOFError, zlib.error, gzip.BadGzipFile) as exc:
            raise _fail(error, f"corrupt gzip data: {exc}", path, key) from None
    return b"".join(parts)


def file_sha256(path: str | os.PathLike[str], *, max_bytes: int | None = None,
                what: str = "file", error: ReadError = ConfigError,
                key: str | None = None) -> str:
    """The SHA-256 (hex) of the regular file ``path``, read a chunk at a time (for cache and
    store keys; the SHA-256 of :func:`uascma.persist.hasher`); the same checks and errors as
    :func:`open_regular`."""
    limit = read_limit(max_bytes)
    h = persist.hasher()
    total = 0
    with open_regular(path, what=what, error=error, key=key, max_bytes=max_bytes) as (fh, _):
        while chunk := fh.read(_CHUNK):
            total += len(chunk)
            if total > limit:
                raise _too_big(error, "is", None, limit, max_bytes, what, path, key)
            h.update(chunk)
    return h.hexdigest()


def load_npz(path: str | os.PathLike[str], *, max_bytes: int | None = None,
             what: str = ".npz", error: ReadError = ModelFileError) -> dict[str, Any]:
    """The arrays of the ``.npz`` file ``path`` (``allow_pickle=False``), as a dict.

    The file is checked as by :func:`open_regular`, and the sizes its members declare once
    decompressed are added up and refused above :func:`read_limit` before any is unpacked
    (the zip reader stops at the declared size, so a member cannot expand further).

    Raises:
        ModelFileError (``error``): not a regular file, too large, not an ``.npz`` archive, or
            a member that is not a plain array.
    """
    import zipfile

    import numpy as np

    limit = read_limit(max_bytes)
    path = Path(path)
    with open_regular(path, what=what, error=error, max_bytes=max_bytes) as (fh, _):
        magic = fh.read(4)
        fh.seek(0)
        if magic not in (b"PK\x03\x04", b"PK\x05\x06"):  # a zip archive (an empty one)
            raise _fail(error, f"not a {what} file (an .npz is a zip archive; this file does "
                        "not start like one)", path, None)
        try:
            loaded = np.load(fh, allow_pickle=False)
        except (ValueError, EOFError, OSError, zipfile.BadZipFile) as exc:
            raise _fail(error, f"not a valid {what} file: {exc}", path, None) from None
        if not isinstance(loaded, np.lib.npyio.NpzFile):  # pragma: no cover - zip magic
            raise _fail(error, f"not a {what} archive", path, None)
        with loaded as z:
            assert z.zip is not None  # an open archive
            declared = sum(info.file_size for info in z.zip.infolist())
            if declared > limit:
                raise _too_big(error, "its arrays unpack to", declared, limit, max_bytes, what,
                               path, None)
            try:
                return {name: z[name] for name in z.files}
            except (ValueError, EOFError, OSError, zipfile.BadZipFile) as exc:
                raise _fail(error, f"not a valid {what} file: {exc}", path, None) from None


# --- writing: the atomic writers of uascma.persist (one source) -----------------------------

def save_figure(fig: Any, path: str | Path, *, dpi: float = 110) -> Path:
    """Write a matplotlib Figure to ``path`` atomically, in the format of its suffix (PNG by
    default)."""
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi))


def save_csv(path: str | Path, rows: Any, columns: Sequence[str], *, fmt: str = "%.6g") -> Path:
    """Write the 2-D array ``rows`` as CSV with the header ``columns``, atomically (the flight
    folder's time histories)."""
    import numpy as np

    with atomic_open(path, "w") as fh:
        np.savetxt(fh, rows, delimiter=",", header=",".join(columns), comments="", fmt=fmt)
    return Path(path)


def open_append(path: str | os.PathLike[str]) -> IO[str]:
    """A text handle appending to the log ``path`` (created if missing), opened without
    following a symbolic link and only if it is a regular file.

    Raises:
        UascmaError: ``path`` is a symbolic link, folder, FIFO, socket or device.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW
                     | os.O_NONBLOCK | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.EMLINK):
            raise UascmaError(f"{path}: is a symbolic link; refusing to append through it") \
                from None
        if exc.errno in (errno.ENXIO, errno.EISDIR):
            with contextlib.suppress(OSError):
                raise UascmaError(f"{path}: is {_kind(os.lstat(path).st_mode)}, not a regular "
                                  "file; refusing to append to it") from None
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise UascmaError(f"{path}: is {_kind(st.st_mode)}, not a regular file; refusing "
                              "to append to it")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "a", encoding="utf-8")
    except BaseException:
        os.close(fd)
        raise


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
