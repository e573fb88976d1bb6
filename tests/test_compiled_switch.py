"""The one switch of compiled or interpreted kernels (uascma.compiled): ``UASCMA_KERNELS`` and
the keyword ``compiled=`` of the solvers, simulators and flights; and ``uascma warm``, which
compiles the commands' kernels beforehand."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from uascma import envvars
from uascma.compiled import mode, use_compiled
from uascma.envvars import EnvironmentVariableError


@pytest.mark.parametrize(("value", "expected"), [
    (None, "compiled"), ("", "compiled"), ("  ", "compiled"), ("compiled", "compiled"),
    ("interpreted", "interpreted"), (" Interpreted ", "interpreted"), ("COMPILED", "compiled"),
])
def test_the_variable_is_read(monkeypatch, value, expected):
    if value is None:
        monkeypatch.delenv("UASCMA_KERNELS", raising=False)
    else:
        monkeypatch.setenv("UASCMA_KERNELS", value)
    assert mode() == expected
    assert use_compiled() is (expected == "compiled")
    assert use_compiled(None) is (expected == "compiled")


@pytest.mark.parametrize("value", ["fast", "numba", "1", "interpret"])
def test_a_bad_value_is_one_error_naming_the_variable(monkeypatch, value):
    monkeypatch.setenv("UASCMA_KERNELS", value)
    with pytest.raises(EnvironmentVariableError) as err:
        use_compiled()
    assert err.value.name == "UASCMA_KERNELS"
    assert str(err.value) == (f"environment variable UASCMA_KERNELS={value!r}: expected one of "
                              "compiled, interpreted")
    with pytest.raises(EnvironmentVariableError, match="UASCMA_KERNELS"):
        envvars.check_all()  # what the command line checks before any work
    assert use_compiled(True) is True and use_compiled(False) is False  # no need to read it


def test_the_variable_is_documented():
    (var,) = [v for v in envvars.VARIABLES if v.name == "UASCMA_KERNELS"]
    assert var.default == "compiled" and var.allowed == "compiled or interpreted"


@pytest.fixture(scope="module")
def tiger():
    from uascma.pomdp.toy_models import tiger_pomdp

    return tiger_pomdp()


@pytest.fixture(scope="module")
def cma():
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp

    return build_cma_pomdp(load_model_config(), p_obs=0.9, battery="G")


def test_the_keyword_overrides_the_variable(monkeypatch, tiger, cma):
    from uascma.hifi.vehicle import kernel_paths
    from uascma.hifi.vehicle import kernels as K
    from uascma.pomdp.pomcp import POMCPPlanner, POMCPSettings
    from uascma.pomdp.sarsop.solver import SARSOPSolver
    from uascma.pomdp.updater import CompiledUpdater
    from uascma.tmat.simulator import TransitionMatrixSimulator

    model = tiger
    t, o = model.dense_transitions(), model.dense_observations()
    for env, default in (("interpreted", False), ("compiled", True)):
        monkeypatch.setenv("UASCMA_KERNELS", env)
        for keyword, runs in ((None, default), (True, True), (False, False)):
            info = SARSOPSolver(max_trials=3, compiled=keyword).solve_info(model)[1]
            assert info.extra["engine"] == ("compiled" if runs else "numpy")
            assert POMCPPlanner(model, POMCPSettings(simulations=5, compiled=keyword)
                                ).compiled is runs
            assert TransitionMatrixSimulator(cma, compiled=keyword)._run_compiled is runs
            assert CompiledUpdater(t, o, compiled=keyword)._run_compiled is runs
            assert (kernel_paths.get(keyword) is K) is runs


def test_the_policy_cache_key_holds_the_engine_that_runs(monkeypatch):
    from uascma.pomdp.sarsop.solver import SARSOPSolver

    monkeypatch.delenv("UASCMA_KERNELS", raising=False)
    key = SARSOPSolver().cache_key()
    # the key's entry keeps its name from before the switch: the policies cached then are hits
    assert key["use_numba"] is True and "compiled" not in key
    assert SARSOPSolver(compiled=True).cache_key() == key
    monkeypatch.setenv("UASCMA_KERNELS", "interpreted")
    assert SARSOPSolver().cache_key()["use_numba"] is False
    assert SARSOPSolver().cache_key() == SARSOPSolver(compiled=False).cache_key()


def test_the_interpreted_and_compiled_tmat_runs_agree(monkeypatch, cma):
    """The switch, through the variable alone, gives the reference run, run for run."""
    import numpy as np

    from uascma.policies import make_policy
    from uascma.tmat.simulator import TransitionMatrixSimulator

    policy = make_policy("map-mdp", p_obs=0.9, battery="G")
    runs = []
    for env in ("compiled", "interpreted"):
        monkeypatch.setenv("UASCMA_KERNELS", env)
        runs.append(TransitionMatrixSimulator(cma).simulate(policy, runs=20, steps=15, seed=3))
    for field in ("final_state", "steps", "reward", "p_minmax", "completed_original"):
        np.testing.assert_array_equal(getattr(runs[0], field), getattr(runs[1], field))


# ---- uascma warm ----


def _warm(env: dict[str, str], *targets: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uascma.cli", "warm", *targets], env=env,
                          capture_output=True, text=True, stdin=subprocess.DEVNULL)


def test_warm_compiles_once_and_is_idempotent(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"),
               UASCMA_CACHE_DIR=str(tmp_path / "cache"), UASCMA_COMPILE_NOTICE="0")
    seconds = []
    for _ in range(2):
        done = _warm(env, "tmat")
        assert done.returncode == 0, done.stderr
        ready = re.search(r"uascma warm: tmat ready in [\d.]+ s \(([\d.]+) s compiling",
                          done.stderr)
        assert ready, done.stderr
        assert done.stderr.strip().splitlines()[-1].startswith("uascma warm: done in ")
        seconds.append(float(ready.group(1)))
    assert seconds[0] > 0.0  # an empty cache: compiled
    assert seconds[1] == 0.0  # the second run only loads what the first compiled
    assert any((tmp_path / "numba").rglob("*.nbi"))


def test_warm_refuses_an_unknown_target(capsys):
    from uascma.cli import main

    assert main(["warm", "tmat", "flying"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["uascma: error: warm: unknown target 'flying': expected any of fly, solve, "
                   "tmat, pomcp"]
