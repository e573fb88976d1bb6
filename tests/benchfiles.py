"""The benchmark .pomdp files: the vendored copies in ``tests/data`` first, then the shared
folder (``../shared`` or ``$UASCMA_SHARED``) for those that are not redistributed here."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest

from uascma.pomdp.cassandra import read_pomdp

#: the redistributable benchmark files, copied into the repository (tests/data/SOURCES.md)
VENDORED = Path(__file__).resolve().parent / "data"
#: the full shared set (may be absent in a fresh clone)
BENCHMARKS = Path(os.environ.get("UASCMA_SHARED",
                                 Path(__file__).resolve().parents[1].parent / "shared")) \
    / "benchmarks" / "pomdp"


def benchmark_path(name: str) -> Path:
    """Where the benchmark file ``name`` is: vendored, else in the shared folder (which may not
    exist)."""
    vendored = VENDORED / name
    return vendored if vendored.is_file() else BENCHMARKS / name


def read_benchmark(name: str):
    """A benchmark model, or skip when neither copy exists."""
    path = benchmark_path(name)
    if not path.exists():
        pytest.skip(f"benchmark file {name} is not vendored in tests/data and {path} is not "
                    "found (set UASCMA_SHARED to the shared folder)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_pomdp(path)
