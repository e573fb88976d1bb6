"""The solved-policy cache: an entry is served only to the same solver settings and search."""

from __future__ import annotations

import functools
import json
import logging

import pytest

from uascma.policies import PolicySettings, make_policy
from uascma.policies import build as build_module
from uascma.policies.build import cma_sarsop_solver
from uascma.pomdp.fib import FIBSolver
from uascma.pomdp.qmdp import QMDPSolver
from uascma.pomdp.sarsop import SARSOPSolver
from uascma.pomdp.sarsop import solver as solver_module

#: A cheap solve of the CMA POMDP (P_o 0.9, battery G: a fraction of a second).
CELL = {"p_obs": 0.9, "battery": "G"}


@pytest.fixture
def solves(monkeypatch):
    """The number of SARSOP solves made (a cache hit makes none)."""
    count = []
    original = SARSOPSolver.solve_info

    def counted(self, pomdp):
        count.append(self)
        return original(self, pomdp)

    monkeypatch.setattr(SARSOPSolver, "solve_info", counted)
    return count


def _entries(folder):
    return sorted((folder / "policies").glob("sarsop-*.npz"))


def test_identical_settings_hit_the_cache(tmp_path, solves):
    settings = PolicySettings(sarsop_precision=0.5, sarsop_timeout=5.0, cache_dir=tmp_path)
    first = make_policy("pomdp", settings=settings, **CELL)
    again = make_policy("pomdp", settings=settings, **CELL)
    assert len(solves) == 1 and len(_entries(tmp_path)) == 1
    assert (again.alpha.alphas == first.alpha.alphas).all()
    # the entry's record names the solver's settings and revision
    record = json.loads(_entries(tmp_path)[0].with_suffix(".json").read_text())
    assert record["sarsop"] == cma_sarsop_solver(0.5, 5.0).cache_key()
    assert record["sarsop"]["revision"] == solver_module.SARSOP_REVISION


def test_a_changed_precision_misses_the_cache(tmp_path, solves):
    for precision in (0.5, 0.25):
        make_policy("pomdp", settings=PolicySettings(sarsop_precision=precision,
                                                     sarsop_timeout=5.0, cache_dir=tmp_path),
                    **CELL)
    assert len(solves) == 2 and len(_entries(tmp_path)) == 2


def test_a_changed_search_revision_misses_the_cache(tmp_path, solves, monkeypatch):
    settings = PolicySettings(sarsop_precision=0.5, sarsop_timeout=5.0, cache_dir=tmp_path)
    make_policy("pomdp", settings=settings, **CELL)
    monkeypatch.setattr(solver_module, "SARSOP_REVISION", solver_module.SARSOP_REVISION + 1)
    make_policy("pomdp", settings=settings, **CELL)
    assert len(solves) == 2 and len(_entries(tmp_path)) == 2
    make_policy("pomdp", settings=settings, **CELL)  # the new revision's entry is served
    assert len(solves) == 2


def test_a_changed_solver_default_misses_the_cache(tmp_path, solves, monkeypatch):
    settings = PolicySettings(sarsop_precision=0.5, sarsop_timeout=5.0, cache_dir=tmp_path)
    make_policy("pomdp", settings=settings, **CELL)
    # as if the code's default of a search setting changed
    monkeypatch.setattr(build_module, "SARSOPSolver",
                        functools.partial(SARSOPSolver, corner_period=0.5))
    make_policy("pomdp", settings=settings, **CELL)
    assert len(solves) == 2 and len(_entries(tmp_path)) == 2
    assert solves[1].corner_period == 0.5


def test_the_key_holds_what_steers_the_search_and_not_the_output():
    key = SARSOPSolver().cache_key()
    json.dumps(key, allow_nan=False)  # JSON-ready
    assert key == SARSOPSolver(verbose=True, progress_interval=0.1).cache_key()
    for change in ({"corner_period": None}, {"skip_actions": False}, {"epsilon": 0.25},
                   {"point_prune_growth": None}, {"compiled": False}, {"max_trials": 10},
                   {"init_upper": FIBSolver(tolerance=1e-3)}, {"init_upper": QMDPSolver()}):
        assert SARSOPSolver(**change).cache_key() != key, change
    assert key["init_upper"]["class"] == "uascma.pomdp.fib.FIBSolver"
    assert SARSOPSolver(init_upper=FIBSolver()).cache_key() == key


def test_an_entry_copied_over_another_is_solved_again_with_a_notice(tmp_path, solves, caplog):
    """A valid policy of another cell copied onto an entry's file: the key the file records is
    not the one asked for, so the policy is solved again (and the entry rewritten)."""
    settings = PolicySettings(sarsop_precision=0.5, sarsop_timeout=5.0, cache_dir=tmp_path)
    make_policy("pomdp", settings=settings, p_obs=0.9, battery="G")
    other = _entries(tmp_path)[0]
    make_policy("pomdp", settings=settings, p_obs=1.0, battery="G")
    target = next(p for p in _entries(tmp_path) if p != other)
    assert len(solves) == 2
    target.write_bytes(other.read_bytes())  # the P_o 0.9 policy in the P_o 1.0 entry
    with caplog.at_level(logging.INFO, logger="uascma.policies"):
        make_policy("pomdp", settings=settings, p_obs=1.0, battery="G")
    assert len(solves) == 3
    notice = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
    assert len(notice) == 1 and notice[0].startswith(f"the cached policy {target}")
    assert "p_obs 0.9, not 1.0" in notice[0] and "solving it again" in notice[0]
    make_policy("pomdp", settings=settings, p_obs=1.0, battery="G")  # rewritten: a hit now
    assert len(solves) == 3


def test_an_entry_that_records_no_key_is_solved_again(tmp_path, solves, caplog):
    settings = PolicySettings(sarsop_precision=0.5, sarsop_timeout=5.0, cache_dir=tmp_path)
    policy = make_policy("pomdp", settings=settings, **CELL)
    path = _entries(tmp_path)[0]
    policy.alpha.save(path)  # the same vectors without the key (an older entry's layout)
    with caplog.at_level(logging.INFO, logger="uascma.policies"):
        make_policy("pomdp", settings=settings, **CELL)
    assert len(solves) == 2
    assert "it records no key" in caplog.text
