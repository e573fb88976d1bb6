"""Our linear solves against Storm (stormpy), to 1e-6. stormpy is in the test extra where it has
wheels (tests/oracles.py: elsewhere these skip, and under CI's UASCMA_REQUIRE_ORACLES they fail)."""

import builtins

import numpy as np
import pytest

from oracles import oracle
from uascma.analysis.verify import failure_bounds, storm_verification, verify_policy
from uascma.errors import UascmaError
from uascma.pomdp import storm


@pytest.fixture(scope="module")
def stormpy():
    return oracle("stormpy", "the cross-check of `uascma verify` against Storm")


needs_storm = pytest.mark.usefixtures("stormpy")


@needs_storm
@pytest.mark.parametrize("name,battery,p_obs", [
    ("true-mdp", "G", None), ("true-mdp", "P", None), ("noop", "P", None),
    ("constrained-mdp", "M", None), ("obs-mdp", "P", 0.7)])
def test_policy_chain_matches_storm(name, battery, p_obs, paper_config):
    ours = verify_policy(name, battery=battery, p_obs=p_obs, config=paper_config)
    theirs = storm_verification(name, battery=battery, p_obs=p_obs, config=paper_config)
    for key, value in ours.as_json().items():
        assert theirs[key] == pytest.approx(value, abs=1e-6), key


@needs_storm
@pytest.mark.parametrize("battery", ["G", "M", "P"])
def test_pmin_pmax_of_failure_match_storm(battery, paper_config):
    ours = failure_bounds(battery=battery, config=paper_config)
    theirs = storm_verification("noop", battery=battery, config=paper_config)
    assert theirs["p_failure_max"] == pytest.approx(ours.p_failure_max, abs=1e-6)
    assert theirs["p_failure_min"] == pytest.approx(ours.p_failure_min, abs=1e-6)


@needs_storm
def test_storm_dtmc_of_a_toy_chain():
    P = np.array([[0.0, 0.3, 0.7], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    model = storm.build_dtmc(P, {"bad": np.array([False, True, False])}, 0)
    assert storm.check(model, 'P=? [F "bad"]') == pytest.approx(0.3, abs=1e-12)


def test_missing_stormpy_is_one_clear_error(monkeypatch):
    real_import = builtins.__import__

    def fake(name, *args, **kwargs):
        if name == "stormpy":
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(UascmaError, match=r"uascma\[verify\]"):
        storm.stormpy_module()
