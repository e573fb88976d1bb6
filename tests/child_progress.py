"""A child process that tells the test how far it got, for the tests that kill a run mid-way.

The child runs Python code (the command line, or a library call) with one addition: each time a
:class:`~uascma.campaign.store.ResultStore` has stored a task's runs (``add_runs`` returned,
so the rows are committed), the child writes one byte to a pipe. The test blocks on that pipe
until the count it wants (:func:`wait_for_stored`), then stops the child: no polling of the
store, no sleeps. The timeout there only keeps a broken child from hanging the suite.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time

#: generous bound on anything that should take seconds (only to never hang the suite)
PATIENCE_S = 300.0

_HOOK = """\
import os, sys
from uascma.campaign.store import ResultStore
_fd = int(sys.argv.pop(1))
_add_runs = ResultStore.add_runs
def _add_runs_and_say_so(self, *args, **kwargs):
    result = _add_runs(self, *args, **kwargs)
    os.write(_fd, b".")
    return result
ResultStore.add_runs = _add_runs_and_say_so
"""

#: the body of a child that runs the command line (``python -m uascma.cli ARGS``)
CLI = "from uascma.cli.app import main\nsys.exit(main())\n"

#: put before a body: each task a pool worker *starts* also writes a byte (the workers are forked
#: from the child with this in place), so a test can stop a run while its workers compute and
#: its main thread waits for them
TASK_STARTS = """\
import uascma.campaign.runner as _runner
_run_task = _runner.run_task
def _say_so_and_run_task(*args, **kwargs):
    os.write(_fd, b"w")
    return _run_task(*args, **kwargs)
_runner.run_task = _say_so_and_run_task
"""


class Child:
    """A started child and the reading end of its pipe."""

    def __init__(self, proc: subprocess.Popen, read_fd: int):
        self.proc = proc
        self.read_fd = read_fd
        self.stored = 0

    def wait_for_stored(self, count: int, timeout: float = PATIENCE_S) -> int:
        """Block until the child has written ``count`` bytes: stored ``count`` tasks (with
        :data:`TASK_STARTS`, started or stored); returns how many it wrote. Fails if the child
        ends first or ``timeout`` passes."""
        deadline = time.monotonic() + timeout
        while self.stored < count:
            left = deadline - time.monotonic()
            assert left > 0, f"the child stored {self.stored} tasks in {timeout:.0f} s"
            ready, _, _ = select.select([self.read_fd], [], [], left)
            if ready:
                data = os.read(self.read_fd, 4096)
                assert data, (f"the child ended (exit code {self.proc.wait()}) after storing "
                              f"{self.stored} tasks, before {count}")
                self.stored += len(data)
        return self.stored

    def close(self) -> None:
        """Close the reading end (after the child is stopped)."""
        os.close(self.read_fd)


def start_child(body: str, args: list[str], **popen: object) -> Child:
    """Start ``python -c HOOK+body ARGS`` (``sys.argv[1:]`` is ``args`` in ``body``)."""
    read_fd, write_fd = os.pipe()
    try:
        proc = subprocess.Popen([sys.executable, "-c", _HOOK + body, str(write_fd), *args],
                                pass_fds=(write_fd,), **popen)  # type: ignore[call-overload]
    finally:
        os.close(write_fd)  # the child holds its own copy: EOF here once it (and its pool) end
    return Child(proc, read_fd)
