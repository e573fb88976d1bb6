"""The third-party oracles our code is cross-checked against, imported for a test.

progpy and stormpy are in the ``test`` extra with environment markers (progpy supports Python
< 3.15, stormpy ships wheels for Linux and macOS only), so on other platforms the cross-checks
skip with the reason. ``.ci/run`` exports ``UASCMA_REQUIRE_ORACLES=1``: there a missing oracle
fails the test instead, so CI never passes without having run them. (filterpy is pure Python and
always in the test extra: tests/hifi/test_imm.py imports it plainly.)
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

import pytest

#: set (to anything but "" or "0") where every oracle must be installed: CI
REQUIRE = os.environ.get("UASCMA_REQUIRE_ORACLES", "") not in ("", "0")


def missing(name: str) -> str | None:
    """None when ``name`` imports, else why not (the ImportError's message)."""
    try:
        importlib.import_module(name)
    except ImportError as exc:
        return str(exc)
    return None


def oracle(name: str, what: str) -> ModuleType:
    """The module ``name``; when it does not import: a failure under UASCMA_REQUIRE_ORACLES,
    else a skip saying that ``what`` (the cross-check) did not run and how to install it."""
    why = missing(name)
    if why is None:
        return importlib.import_module(name)
    message = (f"{name} does not import ({why}): {what} did not run "
               f"(pip install -e '.[test]' installs it where it has wheels)")
    if REQUIRE:
        pytest.fail(f"UASCMA_REQUIRE_ORACLES is set but {message}", pytrace=False)
    pytest.skip(message)


def require_c_compiler(what: str) -> None:
    """Skip (fail under UASCMA_REQUIRE_ORACLES) when no C compiler is on the PATH: building
    compiled kernels (uascma.aot, numba.pycc) needs one."""
    import shutil

    if shutil.which("cc") or shutil.which("gcc"):
        return
    message = f"no C compiler (cc, gcc) on the PATH: {what} did not run"
    if REQUIRE:
        pytest.fail(f"UASCMA_REQUIRE_ORACLES is set but {message}", pytrace=False)
    pytest.skip(message)
