"""Shared fixtures: the paper's model, solved once per session, and the project's shared folder
(``$UASCMA_SHARED`` or ``../shared``: data the repository does not carry; a fresh clone has none,
and the tests that need it skip saying what is missing and why; ``tests/benchfiles.py``)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

from benchfiles import missing_reason, shared_folder, shared_location
from uascma.model.config import load_model_config
from uascma.model.mdp import build_cma_mdp
from uascma.pomdp.mdpsolvers import ValueIteration

REPO = Path(__file__).resolve().parents[1]

# no wall-clock limit per example: on a loaded machine an example's time says nothing of its
# correctness (a test's own @settings still chooses its number of examples)
settings.register_profile("uascma", deadline=None)
settings.load_profile("uascma")


@pytest.fixture(scope="session", autouse=True)
def _mission_cache_of_the_session(tmp_path_factory):
    """The suite caches its planned missions in a folder of its own, not the user's cache (the
    default mission is planned once per session; uascma.hifi.mission_cache)."""
    old = os.environ.get("UASCMA_MISSION_CACHE")
    os.environ["UASCMA_MISSION_CACHE"] = str(tmp_path_factory.mktemp("missions"))
    yield
    if old is None:
        os.environ.pop("UASCMA_MISSION_CACHE", None)
    else:
        os.environ["UASCMA_MISSION_CACHE"] = old


@pytest.fixture(scope="session", autouse=True)
def _kernels_of_the_session(tmp_path_factory):
    """The suite runs the kernels with numba's JIT (``UASCMA_AOT=0``, which the command line
    keeps when it is set) and keeps any compiled-kernel build in a folder of its own; the tests
    of the built kernels (tests/test_aot.py, tests/hifi/test_compiled_flight.py) turn them on."""
    saved = {k: os.environ.get(k) for k in ("UASCMA_AOT", "UASCMA_KERNEL_CACHE")}
    os.environ.setdefault("UASCMA_AOT", "0")
    os.environ.setdefault("UASCMA_KERNEL_CACHE", str(tmp_path_factory.mktemp("kernels")))
    yield
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="session")
def paper_config():
    return load_model_config()


@pytest.fixture(scope="session")
def paper_mdp(paper_config):
    return build_cma_mdp(paper_config)


@pytest.fixture(scope="session")
def paper_policy(paper_mdp):
    return ValueIteration().solve(paper_mdp)


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The shared folder (``$UASCMA_SHARED`` or ``../shared``); skips the test when it is absent."""
    folder = shared_folder()
    if folder is None:
        pytest.skip(missing_reason(str(shared_location()), "the project's data kept outside the "
                                   "repository: files that may not be redistributed"))
    return folder


@pytest.fixture
def cli_error(capsys):
    """Run the CLI on bad arguments; assert exit code 2 and one line on stderr containing
    ``fragment``."""
    from uascma.cli import main

    def check(args: list[str], fragment: str) -> str:
        try:
            code = main(args)
        except SystemExit as exc:  # argparse errors
            code = exc.code
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2, err
        assert len(err) == 1 and fragment in err[0], err
        return err[0]

    return check


@pytest.fixture(scope="session")
def uascma_cache(tmp_path_factory) -> Path:
    """One uascma cache folder for the session (the LandPract database is built once, ~16 s);
    tests that fly use it through ``UASCMA_CACHE_DIR``."""
    return tmp_path_factory.mktemp("uascma_cache")
