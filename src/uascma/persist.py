"""Persistence, once: content keys, file locks, atomic writes and the user cache folder.

Every disk cache and store of the package is built from these four pieces (docs/reliability.md,
"Caches" lists each cache, its key, its folder and how to clear it):

**Keys.** :func:`content_key` is the key of a cache entry: the SHA-256 (hex) of the key dict's
canonical JSON (:func:`canonical_json`: keys sorted, no NaN or infinity), after each byte string
of ``data`` has been added to it as ``<name>_sha256`` (a file's contents enter a key the same
way, hashed by the checked reader :func:`uascma.io.file_sha256`). The dict names its revision:
``format`` (the layout of the entry; bump it when the encoding changes) or ``version`` (the
package's version: an entry made by another release is not reused), or both; a key without
either is refused (a programming error), since an entry could then never be told stale.
:func:`json_digest` is the same hash of a document that is not a cache key (a spec's digest);
:func:`hasher` is the streaming SHA-256 of keys over large arrays or many files (the LandPract
database, the kernel bundles, a POMDP's arrays), :func:`sha256_hex` that of one byte string.
:func:`blake2b_word` is not a key but a stable 64-bit hash of a short byte string (the
random streams hash their names with it, :mod:`uascma.streams`). There is no other use of
:mod:`hashlib` in the package.

**Locks.** :class:`FileLock` is the one file lock: ``fcntl.flock`` on a lock file, exclusive,
blocking or not. It is held by the open file, so the kernel drops it when the holder exits,
however it exits (``kill -9`` included), and a stale lock cannot outlive its process. The lock
file is opened without following a symbolic link and used only if it is a regular file with one
name (a planted link is refused, never truncated). A forked child closes its copies of the
locks its parent holds (a process pool's workers do not keep a folder locked). On a system
without ``fcntl`` (Windows) :meth:`FileLock.acquire` raises :class:`LockUnsupportedError`: a
campaign folder cannot be locked there, and a cache (:func:`load_or_produce`) works unlocked
(every process that misses computes the entry and the last rename wins; each entry is still
complete). :class:`uascma.lock.FolderLock` is the folder lock built on it.

**Atomic writes.** :func:`atomic_write` (and :func:`atomic_open`, :func:`atomic_write_bytes`,
:func:`atomic_write_text`, :func:`atomic_write_json`) writes a fresh temporary file beside the
target (``mkstemp``: a unique name, created exclusively, so two writers never share one),
flushes it to disk (``fsync``) and renames it onto the target (``os.replace``): a reader sees the
old file or the new one, never a part of one, and an interrupted or failed write leaves the old
file or nothing. A target that exists and is a symbolic link, folder, FIFO, socket or device is
refused. :func:`atomic_dir` does the same for a folder (the kernel bundles), and
:func:`atomic_symlink` for a symbolic link.

**The cache folder.** :func:`cache_root` is the user's uascma cache: ``$UASCMA_CACHE_DIR``, else
``$XDG_CACHE_HOME/uascma``, else ``~/.cache/uascma`` (the variables read and checked by
:func:`uascma.envvars.cache_dir`). :func:`writable_cache_folder` creates a folder of it and
checks that it can be written, else raises :class:`CacheFolderError` naming the folder and the
variable that chose it. A cache that only saves time (planned missions, compiled kernels) works
without it, with one notice; one whose entry a command needs on disk (solved policies, the
LandPract database) asks for a writable folder before the slow work starts.
"""

from __future__ import annotations

import abc
import contextlib
import hashlib
import json
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Self, TypeVar

from uascma import envvars
from uascma.errors import UascmaError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX (Windows)
    fcntl = None  # type: ignore[assignment]  # no module there: the locks check for None

T = TypeVar("T")

# --- keys --------------------------------------------------------------------------------------

#: the fields of a cache key of which at least one says the entry's revision
REVISION_FIELDS = ("format", "version")


def canonical_json(document: Any, *, default: Callable[[Any], Any] | None = None) -> str:
    """``document`` as the JSON a key is hashed from: keys sorted, Python's separators, no NaN
    or infinity (a ``ValueError``); ``default`` converts what JSON has no type for."""
    return json.dumps(document, sort_keys=True, allow_nan=False, default=default)


def hasher(data: bytes = b"") -> Any:
    """A streaming SHA-256 (``update(bytes)``, ``hexdigest()``, ``digest()``), fed ``data``."""
    return hashlib.sha256(data)


def sha256_hex(data: bytes | str) -> str:
    """The SHA-256 (hex) of ``data`` (a string is hashed as UTF-8)."""
    return hashlib.sha256(data.encode() if isinstance(data, str) else data).hexdigest()


def blake2b_word(data: bytes, *, person: bytes) -> int:
    """The BLAKE2b hash of ``data`` (8-byte digest, personalisation ``person``, at most 16
    bytes) as an unsigned 64-bit integer, little-endian: the same on every platform and Python
    version, unlike the salted ``hash()``."""
    return int.from_bytes(hashlib.blake2b(data, digest_size=8, person=person).digest(), "little")


def json_digest(document: Any, *, default: Callable[[Any], Any] | None = None) -> str:
    """The SHA-256 (hex) of ``document``'s :func:`canonical_json` (a spec's content digest)."""
    return sha256_hex(canonical_json(document, default=default))


def key_document(key: Mapping[str, Any], *, data: Mapping[str, bytes] | None = None
                 ) -> dict[str, Any]:
    """The dict a :func:`content_key` hashes: ``key`` with each byte string of ``data`` added as
    ``<name>_sha256`` (its SHA-256, hex).

    Raises:
        ValueError: ``key`` names none of :data:`REVISION_FIELDS`, or ``data`` repeats a field.
    """
    if not any(f in key for f in REVISION_FIELDS):
        raise ValueError(f"a cache key names its revision ({' or '.join(REVISION_FIELDS)}); "
                         f"this one has only {sorted(key)}")
    doc = dict(key)
    for name, blob in (data or {}).items():
        field = f"{name}_sha256"
        if field in doc:
            raise ValueError(f"the cache key already has {field!r}")
        doc[field] = sha256_hex(blob)
    return doc


def content_key(key: Mapping[str, Any], *, data: Mapping[str, bytes] | None = None,
                default: Callable[[Any], Any] | None = None) -> str:
    """The content key (SHA-256, hex) of a cache entry: :func:`json_digest` of
    :func:`key_document` (module docstring). Equal keys, in any order of their fields, give the
    same value; a changed field, byte string or revision gives another."""
    return json_digest(key_document(key, data=data), default=default)


# --- locks -------------------------------------------------------------------------------------

#: descriptors of the locks this process holds; a forked child closes its copies at once, so
#: that only the holder itself holds the lock
_HELD: set[int] = set()


def _close_in_child() -> None:
    for fd in list(_HELD):
        with contextlib.suppress(OSError):
            os.close(fd)  # the parent's descriptor still holds the lock
    _HELD.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_in_child)


class LockFileError(UascmaError):
    """A lock file is a symbolic link or not a regular file (or cannot be opened)."""


class LockBusyError(UascmaError):
    """Another process holds the lock (a non-blocking :meth:`FileLock.acquire`); ``content`` is
    what the lock file holds (its holder's description, if the holder wrote one)."""

    def __init__(self, message: str, content: bytes = b"") -> None:
        super().__init__(message)
        self.content = content


class LockUnsupportedError(UascmaError):
    """This system has no ``fcntl`` file locks (not POSIX)."""


def kind_of(mode: int) -> str:
    """What a file that is not a regular file is ("a folder", "a FIFO (named pipe)", ...)."""
    for test, name in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a folder"),
                       (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "of an unknown kind"


def _kind_at(path: Path) -> str | None:
    try:
        mode = os.lstat(path).st_mode
    except OSError:
        return None
    return None if stat.S_ISREG(mode) else kind_of(mode)


class LockContext(abc.ABC):
    """A lock taken by ``with``: :meth:`acquire` on entering (its default: waiting, or refusing
    at once, as the lock does), :meth:`release` on leaving, however the block is left."""

    @abc.abstractmethod
    def acquire(self) -> Self:
        """Take the lock (the subclass says how: waiting or refusing at once) and return it."""
        raise NotImplementedError

    @abc.abstractmethod
    def release(self) -> None:
        """Give the lock up (nothing when it is not held)."""
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self.acquire()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()


class FileLock(LockContext):
    """``with FileLock(path):`` holds the exclusive lock of the lock file ``path`` (created if
    missing; its folder must exist), waiting for it; :meth:`acquire` with ``blocking=False``
    raises :class:`LockBusyError` instead of waiting. ``what`` names what is locked in errors
    ("campaign folder": "the lock file of this campaign folder is a symbolic link").

    Raises:
        LockFileError: ``path`` is a symbolic link, a folder, a FIFO, a socket or a device (it
            is never followed nor truncated), a hard link to another file, or cannot be opened.
        LockUnsupportedError: no ``fcntl`` on this system.
    """

    def __init__(self, path: str | Path, *, what: str = "cache entry") -> None:
        self.path = Path(path)
        self.what = what
        self._fd: int | None = None

    @property
    def fd(self) -> int | None:
        """The lock file's descriptor while the lock is held."""
        return self._fd

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def acquire(self, *, blocking: bool = True) -> Self:
        """Take the lock (waiting for it unless ``blocking`` is false)."""
        if fcntl is None:  # pragma: no cover - not POSIX
            raise LockUnsupportedError(f"{self.path}: cannot lock this {self.what}: this "
                                       "system has no fcntl file locks")
        fd = self._open()
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            content = b""
            with contextlib.suppress(OSError):
                content = os.pread(fd, 4096, 0)
            os.close(fd)
            raise LockBusyError(f"{self.path}: this {self.what} is locked by another process",
                                content) from None
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        _HELD.add(fd)
        return self

    def _open(self) -> int:
        """The lock file's descriptor: created if missing, never through a symbolic link (a
        planted ``.lock -> victim`` is refused, not truncated), and only a regular file."""
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK
                         | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            import errno

            if exc.errno == errno.ELOOP:
                raise LockFileError(f"{self.path}: the lock file of this {self.what} is a "
                                    "symbolic link; refusing to use it (remove it and run "
                                    "again)") from None
            kind = _kind_at(self.path)
            if kind is not None:
                raise LockFileError(f"{self.path}: the lock file of this {self.what} is {kind}, "
                                    "not a regular file; refusing to use it") from None
            raise LockFileError(f"{self.path}: cannot open the lock file of this {self.what}: "
                                f"{exc.strerror or exc}") from None
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise LockFileError(f"{self.path}: the lock file of this {self.what} is "
                                    f"{_kind_at(self.path) or 'not a regular file'}, not a "
                                    "regular file; refusing to use it")
            if st.st_nlink > 1:  # a hard link to some other file, which a holder would clear
                raise LockFileError(f"{self.path}: the lock file of this {self.what} has "
                                    f"{st.st_nlink} names (a hard link to another file); "
                                    "refusing to use it (remove it and run again)")
            os.set_blocking(fd, True)
        except BaseException:
            os.close(fd)
            raise
        return fd

    def release(self) -> None:
        """Give the lock back (a no-op if it is not held)."""
        if self._fd is not None:
            _HELD.discard(self._fd)
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None



def held_elsewhere(path: str | Path) -> bool:
    """Whether another process holds the lock of the lock file ``path``, found without writing
    anything (a shared, non-blocking probe); False when there is no such file (nobody ever took
    it) or no ``fcntl``, True when it cannot be read (assume the worst)."""
    if fcntl is None:  # pragma: no cover - not POSIX
        return False
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        return False
    except OSError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return True
    finally:
        os.close(fd)  # closing the descriptor drops a shared lock taken here
    return False


def entry_lock_path(path: str | Path) -> Path:
    """The lock file of the cache entry ``path``: ``.NAME.lock`` beside it (while a process
    produces the entry or waits for it; :func:`entry_lock`)."""
    path = Path(path)
    return path.with_name(f".{path.name}.lock")


@contextlib.contextmanager
def entry_lock(path: str | Path, *, what: str = "cache entry") -> Iterator[bool]:
    """``with entry_lock(entry) as locked:`` holds the lock of the cache entry ``path``
    (:func:`entry_lock_path`), waiting for it; ``locked`` is False when it cannot be had (no
    ``fcntl``, a folder that cannot be written, a planted lock file): the body then runs
    unlocked, which costs a duplicate computation at worst, never a torn entry (the writes are
    atomic).

    The lock file exists only while the lock is wanted: its holder removes it before letting it
    go, and a process that got the lock of a file no longer at that name (removed, or replaced
    by a newer one, meanwhile) lets it go and tries again, so the holder of the file at the name
    is the only holder, and a cache folder keeps no lock files."""
    lock_path = entry_lock_path(path)
    lock = None
    try:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        while lock is None:
            candidate = FileLock(lock_path, what=what).acquire()
            try:
                here, mine = os.stat(lock_path), os.fstat(candidate.fd or -1)
                if (here.st_dev, here.st_ino) == (mine.st_dev, mine.st_ino):
                    lock = candidate
            except FileNotFoundError:
                pass
            if lock is None:
                candidate.release()
    except (OSError, LockFileError, LockUnsupportedError):
        yield False
        return
    try:
        yield True
    finally:
        with contextlib.suppress(OSError):
            lock_path.unlink()  # before the release: a waiter then sees it is gone, and retries
        lock.release()


def load_or_produce(path: str | Path, load: Callable[[Path], T | None],
                    produce: Callable[[], T], store: Callable[[T, Path], object], *,
                    what: str = "cache entry") -> T:
    """The value of the cache entry ``path``: ``load(path)`` if that gives one (not ``None``),
    else ``produce()``, then ``store(value, path)`` (which writes atomically).

    The promise to concurrent processes: **exactly one computes**. A miss takes the entry's lock
    (:func:`entry_lock`) and loads again under it; the first process to get it produces and
    stores the entry, and every process that waited for it then loads that entry. Readers never
    take the lock (an entry is renamed into place complete). The producer first removes the
    temporary files a killed writer of the entry left (:func:`remove_leftovers`; it holds the
    lock every writer holds). Without a lock (module docstring) every process that misses
    computes, and the last rename wins.
    """
    path = Path(path)
    found = load(path)
    if found is not None:
        return found
    with entry_lock(path, what=what) as locked:
        found = load(path)  # produced by another process while this one waited
        if found is not None:
            return found
        if locked:
            remove_leftovers(path.parent, path.name)
        value = produce()
        store(value, path)
        return value


# --- atomic writes -----------------------------------------------------------------------------

class FileWriteError(UascmaError, OSError):
    """A file cannot be written (its target is refused, or the write failed: a full disk, no
    permission); also an :class:`OSError`, so that a caller that tolerates a failed cache write
    (``except OSError``) still does."""


def check_write_target(path: str | os.PathLike[str]) -> int | None:
    """Refuse to write onto ``path`` if it exists and is not a regular file (a symbolic link,
    folder, FIFO, socket or device); returns the mode bits of the regular file it replaces
    (``None`` if there is none).

    Raises:
        FileWriteError: naming the path and what it is.
    """
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise FileWriteError(f"{path}: cannot write it: {exc.strerror or exc}") from None
    if stat.S_ISLNK(st.st_mode):
        raise FileWriteError(f"{path}: exists and is a symbolic link; refusing to write through "
                             "it (remove it or write elsewhere)")
    if not stat.S_ISREG(st.st_mode):
        raise FileWriteError(f"{path}: exists and is {kind_of(st.st_mode)}, not a regular file; "
                             "refusing to replace it")
    return stat.S_IMODE(st.st_mode)


def _default_mode(base: int = 0o666) -> int:
    umask = os.umask(0)
    os.umask(umask)
    return base & ~umask


@contextlib.contextmanager
def _atomic_target(path: str | os.PathLike[str]) -> Iterator[tuple[int, Path]]:
    """A fresh temporary file beside ``path`` (descriptor, path), flushed to disk and renamed
    onto ``path`` when the ``with`` body ends normally, removed if it raises."""
    path = Path(path)
    mode = check_write_target(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # mkstemp: a unique name, O_CREAT | O_EXCL (never an existing file or a planted link)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise FileWriteError(f"{path}: cannot write it: {exc.strerror or exc}") from None
    tmp = Path(tmp_name)
    try:
        try:
            yield fd, tmp
            os.fsync(fd)  # the bytes, written through this descriptor or the path, on disk
        finally:
            with contextlib.suppress(OSError):
                os.close(fd)
        # mkstemp creates 0600; give the file the mode of the one it replaces, else the mode a
        # plain open() would
        os.chmod(tmp, _default_mode() if mode is None else mode)
        check_write_target(path)  # nothing was planted there meanwhile
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and not isinstance(exc, FileWriteError):
            raise FileWriteError(f"{path}: cannot write it: {exc.strerror or exc}; the "
                                 "file was left as it was") from exc
        raise


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a fresh temporary file beside ``path``, then rename it onto
    ``path``.

    The rename is atomic on POSIX file systems: readers see the old file or the new one, never a
    partial one. On any error (a full disk) the temporary file is removed and ``path`` is left
    untouched. A ``path`` that exists and is not a regular file is refused
    (:func:`check_write_target`).
    """
    with _atomic_target(path) as (_fd, tmp):
        write(tmp)
    return Path(path)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO[Any]]:
    """``with atomic_open(path, "w") as fh:`` a handle on a fresh temporary file (text, UTF-8,
    or ``"wb"``) that replaces ``path`` when the block ends normally, flushed to disk first;
    the same guarantees and checks as :func:`atomic_write`."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode {mode!r} is not 'w' or 'wb'")
    with _atomic_target(path) as (fd, _tmp):
        fh = (os.fdopen(os.dup(fd), "wb") if mode == "wb"
              else os.fdopen(os.dup(fd), "w", encoding="utf-8", newline=""))
        with fh:
            yield fh
            fh.flush()


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_open(path, "w") as fh:
        fh.write(text)
    return Path(path)


def atomic_write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as indented, strict JSON to ``path`` atomically (see :func:`dumps`)."""
    return atomic_write_text(path, dumps(data, indent=2, what=str(path)) + "\n")


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """``with atomic_dir(final) as tmp:`` a fresh, uniquely named folder beside ``final``
    (``.NAME-*``) to fill; when the block ends normally its files are flushed to disk and it is
    renamed to ``final`` (an existing ``final`` is first renamed aside, then removed). If the
    block raises, or the process is killed, ``final`` is as it was: a reader finds the old
    folder or the complete new one (or, between the two renames, none), never a partial one.
    Hold a lock around it when several processes may publish the same folder; a killed
    publisher's ``.NAME-*`` folder is left for the next to remove (:func:`remove_leftovers`)."""
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}-", dir=final.parent))
    try:
        yield tmp
        for p in tmp.rglob("*"):
            if p.is_file() and not p.is_symlink():
                fd = os.open(p, os.O_RDONLY | os.O_CLOEXEC)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
        os.chmod(tmp, _default_mode(0o777))  # mkdtemp makes 0700
        if final.exists() or final.is_symlink():
            aside = Path(tempfile.mkdtemp(prefix=f".{final.name}-old-", dir=final.parent))
            os.replace(final, aside / final.name)
            os.replace(tmp, final)
            shutil.rmtree(aside, ignore_errors=True)
        else:
            os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def atomic_symlink(link: str | Path, target: str | Path) -> Path:
    """Make ``link`` a symbolic link to ``target`` atomically: a link under a fresh, unique name
    beside it (created exclusively: a name taken by another process is never reused), renamed
    onto ``link``. Two processes doing it at once both succeed and leave one link."""
    link = Path(link)
    for _ in range(100):
        tmp = link.with_name(f".{link.name}.{os.getpid()}.{os.urandom(6).hex()}.tmp")
        try:
            os.symlink(target, tmp)
        except FileExistsError:
            continue
        try:
            os.replace(tmp, link)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return link
    raise FileWriteError(f"{link}: cannot make the link: no free temporary name")


def remove_leftovers(folder: str | Path, name: str) -> None:
    """Remove the temporary folders and files that killed writers of ``name`` left in
    ``folder`` (``.NAME-*`` of :func:`atomic_dir`, ``.NAME.*.tmp`` of :func:`atomic_write`).
    Call it holding the lock that the writers hold."""
    folder = Path(folder)
    for left in [*folder.glob(f".{name}-*"), *folder.glob(f".{name}.*.tmp")]:
        if left.is_dir() and not left.is_symlink():
            shutil.rmtree(left, ignore_errors=True)
        else:
            left.unlink(missing_ok=True)


def dumps(data: Any, *, what: str = "JSON output", **kwargs: Any) -> str:
    """``json.dumps`` that refuses NaN and infinity (they are not JSON).

    Raises:
        UascmaError: naming ``what`` and where in ``data`` the first non-finite number is.
    """
    try:
        return json.dumps(data, allow_nan=False, **kwargs)
    except ValueError as exc:
        where = _non_finite_at(data)
        if where is None:
            raise
        raise UascmaError(f"{what}: a non-finite number ({where[1]}) at {where[0] or 'the top'}; "
                          "refusing to write it as JSON") from exc


def _non_finite_at(data: Any, where: str = "") -> tuple[str, float] | None:
    import math

    if isinstance(data, float) and not math.isfinite(data):
        return where, data
    items: Iterable[tuple[Any, Any]]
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


# --- the cache folder --------------------------------------------------------------------------

class CacheFolderError(UascmaError):
    """A folder of the user cache cannot be created or written."""


def cache_root() -> Path:
    """The user's uascma cache: ``$UASCMA_CACHE_DIR``, else ``$XDG_CACHE_HOME/uascma``, else
    ``~/.cache/uascma`` (:func:`uascma.envvars.cache_dir` reads the variables: empty is unset,
    ``~`` expanded, a bad value an error). Nothing is created here."""
    return envvars.cache_dir()


def _chosen_by() -> str:
    if envvars.path(envvars.CACHE_DIR) is not None:
        return f"set by {envvars.CACHE_DIR}"
    if envvars.path(envvars.XDG_CACHE_HOME, absolute=True) is not None:
        return f"from {envvars.XDG_CACHE_HOME}"
    return "the default"


def writable_cache_folder(folder: str | Path, *, what: str = "cache") -> Path:
    """``folder`` (a folder of the user cache, or one the user named), created with its parents
    and checked writable (a probe file is created and removed).

    Raises:
        CacheFolderError: it cannot be created (a file in the way, no permission, a read-only
            file system) or written; the message names the folder, what chose it when it is in
            the user cache, and how to choose another.
    """
    folder = Path(folder)
    root = cache_root()
    inside = folder == root or root in folder.parents
    hint = (f" (the user cache {root}, {_chosen_by()}; set {envvars.CACHE_DIR} to a writable "
            "folder)" if inside else "")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=".uascma-probe-", dir=folder)
    except OSError as exc:
        raise CacheFolderError(f"{folder}: cannot write the {what} there: "
                               f"{exc.strerror or exc}{hint}") from None
    os.close(fd)
    os.unlink(name)
    return folder
