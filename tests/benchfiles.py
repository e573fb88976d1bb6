"""The project's shared folder and the benchmark .pomdp files the tests read.

The shared folder holds data the repository does not carry (benchmark files under the GPL, which
this MIT repository does not redistribute; the large redistributable ones are vendored gzipped):
``$UASCMA_SHARED`` if set, else ``shared/`` beside the repository. A fresh clone has none, so
every lookup here may come back empty, and a test that needs a missing file skips
with a reason naming the file and why it is not in the repository. ``tests/conftest.py``'s
``shared_dir`` fixture is this lookup for tests; this module is where it lives because test
modules read it at collection time, when a fixture cannot be asked (and pytest gives each
``conftest.py`` the same module name, so a test module cannot import one).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest

from uascma.pomdp.cassandra import read_pomdp

REPO = Path(__file__).resolve().parents[1]
#: the redistributable benchmark files and the project's own, in the repository (SOURCES.md)
VENDORED = REPO / "tests" / "data"

_SARSOP_GPL = ("from the AdaCompNUS/sarsop repository, GPL-2.0, which this MIT repository does not "
               "redistribute")
#: benchmark files that only the shared folder has, and why (tests/data/SOURCES.md says the same):
#: those that may not be redistributed. The large redistributable ones are vendored gzipped
#: (``NAME.gz`` in tests/data, the same bytes once unpacked: :func:`benchmark_path`)
NOT_VENDORED: dict[str, str] = {
    "Tiger.pomdp": _SARSOP_GPL,
    "Hallway.pomdp": _SARSOP_GPL,
    "Hallway2.pomdp": _SARSOP_GPL,
    "TagAvoid.pomdp": _SARSOP_GPL,
}
#: a shared file and the project's own file of the same model, read when the shared one is absent
#: (tests/test_cassandra.py checks that both are the hand-written Tiger)
OWN_COPIES: dict[str, str] = {"Tiger.pomdp": "tiger.pomdp"}


def shared_location() -> Path:
    """Where the shared folder would be: ``$UASCMA_SHARED`` if set, else ``../shared``."""
    configured = os.environ.get("UASCMA_SHARED")
    return Path(configured) if configured else REPO.parent / "shared"


def shared_folder() -> Path | None:
    """The shared folder, or None when it is not there (a fresh clone)."""
    folder = shared_location()
    return folder if folder.is_dir() else None


def missing_reason(relative: str, why: str) -> str:
    """The skip reason of a test whose shared file ``relative`` is absent."""
    return (f"{relative} is not in the repository ({why}) and not found in the shared folder "
            f"{shared_location()} (set UASCMA_SHARED to a folder that has it)")


def shared_path(relative: str) -> Path | None:
    """The file or folder ``relative`` inside the shared folder, or None when absent."""
    folder = shared_folder()
    if folder is None or not (folder / relative).exists():
        return None
    return folder / relative


#: the shared benchmark set (may be absent)
BENCHMARKS = shared_location() / "benchmarks" / "pomdp"


def benchmark_path(name: str) -> Path:
    """Where the benchmark file ``name`` is: in the repository (as it is, or gzipped as
    ``NAME.gz``: the reader unpacks it), else in the shared folder, else the project's own copy
    of the same model (which may not exist either)."""
    for vendored in (VENDORED / name, VENDORED / f"{name}.gz"):
        if vendored.is_file():
            return vendored
    shared = shared_path(f"benchmarks/pomdp/{name}")
    if shared is not None:
        return shared
    if name in OWN_COPIES:
        return VENDORED / OWN_COPIES[name]
    return BENCHMARKS / name


def require_benchmark(name: str) -> Path:
    """The benchmark file ``name``, or skip the test, saying why the repository lacks it."""
    path = benchmark_path(name)
    if not path.is_file():
        pytest.skip(missing_reason(f"benchmarks/pomdp/{name}",
                                   NOT_VENDORED.get(name, "not a known benchmark file")))
    return path


def read_benchmark(name: str):
    """A benchmark model, or skip when neither copy exists."""
    path = require_benchmark(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_pomdp(path)
