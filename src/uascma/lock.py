"""An exclusive lock on a result folder (a campaign, a sweep): one writing run at a time.

The lock is ``fcntl.flock`` on ``DIR/.lock``, held by the open file for the whole run (worker
processes forked by the run close their copy). The kernel drops it when the process exits,
however it exits (a crash, ``kill -9``), so a stale lock cannot outlive its holder; the file's
content (pid, host, start time) only serves to name the holder in the error a second run gets.
Status-only commands do not take it. The lock file is opened without following a symbolic link
and used only if it is a regular file with no other name, so a planted ``.lock`` can never make
a run truncate someone else's file.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import stat
import time
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType

from uascma.errors import UascmaError

#: descriptors of the locks this process holds; a forked child (a worker of the process pool)
#: closes its copies at once, so that only the run itself holds the lock and a killed run's
#: orphaned workers cannot keep the folder locked
_HELD: set[int] = set()


def _close_in_child() -> None:
    for fd in list(_HELD):
        with contextlib.suppress(OSError):
            os.close(fd)  # the parent's descriptor still holds the lock
    _HELD.clear()


os.register_at_fork(after_in_child=_close_in_child)


class FolderBusyError(UascmaError):
    """Another process holds the folder's lock."""


class LockFileError(UascmaError):
    """The folder's ``.lock`` is a symbolic link or not a regular file (or cannot be opened)."""


def _kind_of(path: Path) -> str | None:
    """What ``path`` is when it is not a regular file ("a symbolic link", "a folder", ...)."""
    try:
        mode = os.lstat(path).st_mode
    except OSError:
        return None
    for test, name in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a folder"),
                       (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return None


class FolderLock:
    """``with FolderLock(folder):`` holds the exclusive lock of ``folder`` (created if needed).

    Raises:
        FolderBusyError: another process holds it; the message names its pid, host and start
            time.
        LockFileError: ``DIR/.lock`` is a symbolic link, a folder, a FIFO, a socket or a device
            (it is never followed nor truncated), or a hard link to another file.
    """

    FILE = ".lock"

    def __init__(self, folder: str | Path, *, what: str = "folder"):
        self.folder = Path(folder)
        self.path = self.folder / self.FILE
        self.what = what
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        """Take the lock (creating the folder); :class:`FolderBusyError` if it is held."""
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = self._open()
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _describe(_read_holder(fd))
            os.close(fd)
            raise FolderBusyError(f"{self.folder}: this {self.what} is in use by {holder}; "
                                  "wait for it to finish (or stop it) and run again") from None
        except BaseException:
            os.close(fd)
            raise
        info = {"pid": os.getpid(), "host": socket.gethostname(),
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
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
            if exc.errno == errno.ELOOP:
                raise LockFileError(f"{self.path}: the lock file of this {self.what} is a "
                                    "symbolic link; refusing to use it (remove it and run "
                                    "again)") from None
            kind = _kind_of(self.path)
            if kind is not None:
                raise LockFileError(f"{self.path}: the lock file of this {self.what} is {kind}, "
                                    "not a regular file; refusing to use it") from None
            raise LockFileError(f"{self.path}: cannot open the lock file of this {self.what}: "
                                f"{exc.strerror or exc}") from None
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise LockFileError(f"{self.path}: the lock file of this {self.what} is "
                                    f"{_kind_of(self.path) or 'not a regular file'}, not a "
                                    "regular file; refusing to use it")
            if st.st_nlink > 1:  # a hard link to some other file, which the lock would clear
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
            with contextlib.suppress(OSError):  # the file system went away
                os.ftruncate(self._fd, 0)
            _HELD.discard(self._fd)
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()


def held_elsewhere(folder: str | Path) -> bool:
    """Whether another process holds ``folder``'s lock, found without writing anything (a
    reader of a folder it cannot write asks this before it reads the store as a snapshot)."""
    try:
        fd = os.open(Path(folder) / FolderLock.FILE, os.O_RDONLY)
    except FileNotFoundError:
        return False  # no run ever took it (and none can be holding it)
    except OSError:
        return True  # unreadable: assume the worst
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # closing the descriptor drops a shared lock taken here
    return False


def _read_holder(fd: int) -> dict:
    try:
        return json.loads(os.pread(fd, 4096, 0).decode() or "{}")
    except (OSError, ValueError):
        return {}


def _describe(info: dict) -> str:
    if not info:
        return "another process (it has not written its name yet)"
    return (f"pid {info.get('pid', '?')} on {info.get('host', '?')}, started "
            f"{info.get('started', '?')}")


@contextlib.contextmanager
def locked_output(folder: str | Path | None, *, what: str = "folder") -> Iterator[None]:
    """``with locked_output(DIR, what="flight folder"):`` hold ``DIR``'s lock for a command that
    writes into it (a no-op for ``None``: the command writes no folder). A second run on the
    same folder is refused at once (:class:`FolderBusyError`, naming the holder). If the run
    fails and the folder did not exist before, the folder the lock created is removed again
    when nothing but the lock file is in it (a refused run leaves nothing behind)."""
    if folder is None:
        yield
        return
    folder = Path(folder)
    existed = folder.exists()
    lock = FolderLock(folder, what=what)
    lock.acquire()
    ok = False
    try:
        yield
        ok = True
    finally:
        lock.release()
        if not ok and not existed:
            with contextlib.suppress(OSError):
                if [p.name for p in folder.iterdir()] == [FolderLock.FILE]:
                    lock.path.unlink()
                    folder.rmdir()
