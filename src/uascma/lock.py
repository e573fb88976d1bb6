"""An exclusive lock on a result folder (a campaign, a sweep): one writing run at a time.

The lock is :class:`uascma.persist.FileLock` (a POSIX ``flock``) on ``DIR/.lock``, held by the
open file for the whole run (worker processes forked by the run close their copy). The kernel
drops it when the process exits, however it exits (a crash, ``kill -9``), so a stale lock cannot
outlive its holder; the file's content (pid, host, start time) only serves to name the holder in
the error a second run gets.
Status-only commands do not take it. The lock file is opened without following a symbolic link
and used only if it is a regular file with no other name, so a planted ``.lock`` can never make
a run truncate someone else's file. On a system without POSIX file locks a run cannot take it: one
error (:class:`uascma.persist.LockUnsupportedError`).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Self

from uascma import persist
from uascma.errors import UascmaError
from uascma.persist import LockFileError  # noqa: F401  (raised here too; re-exported)


class FolderBusyError(UascmaError):
    """Another process holds the folder's lock."""


class FolderLock(persist.LockContext):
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
        self._lock: persist.FileLock | None = None

    def acquire(self) -> Self:
        """Take the lock (creating the folder); :class:`FolderBusyError` if it is held."""
        self.folder.mkdir(parents=True, exist_ok=True)
        lock = persist.FileLock(self.path, what=self.what)
        try:
            lock.acquire(blocking=False)
        except persist.LockBusyError as exc:
            holder = _describe(_parse_holder(exc.content))
            raise FolderBusyError(f"{self.folder}: this {self.what} is in use by {holder}; "
                                  "wait for it to finish (or stop it) and run again") from None
        fd = lock.fd
        assert fd is not None
        info = {"pid": os.getpid(), "host": socket.gethostname(),
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        except BaseException:
            lock.release()
            raise
        self._lock = lock
        return self

    def release(self) -> None:
        """Give the lock back (a no-op if it is not held)."""
        if self._lock is not None and self._lock.fd is not None:
            with contextlib.suppress(OSError):  # the file system went away
                os.ftruncate(self._lock.fd, 0)
            self._lock.release()  # closing the descriptor releases the flock
        self._lock = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._lock is not None and self._lock.held



def held_elsewhere(folder: str | Path) -> bool:
    """Whether another process holds ``folder``'s lock, found without writing anything (a
    reader of a folder it cannot write asks this before it reads the store as a snapshot)."""
    return persist.held_elsewhere(Path(folder) / FolderLock.FILE)


def _parse_holder(content: bytes) -> dict:
    try:
        info = json.loads(content.decode() or "{}")
    except ValueError:
        return {}
    return info if isinstance(info, dict) else {}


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
