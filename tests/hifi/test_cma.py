"""The CMA executive in the high-fidelity loop (uascma.cma.executive) and ``uascma fly
--policy``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uascma.cli import main
from uascma.cma.abstraction import AbstractionRow, terminal_state
from uascma.cma.executive import (
    CMA_SUMMARY_KEYS,
    FLYING_MASK,
    CMAExecutive,
    LandingContext,
    fly_with_cma,
    outcome_flags,
    summary_document,
)
from uascma.hifi.vehicle.flight import ExitStatus
from uascma.model.config import load_model_config
from uascma.model.pomdp import build_cma_pomdp
from uascma.model.states import ACTION_INDEX, AVAILABLE_ACTIONS
from uascma.policies import make_policy
from uascma.policies.build import POLICY_NAMES, PolicySettings
from uascma.pomdp.updater import DiscreteUpdater

P_OBS = 0.9
BATTERY = "M"


@pytest.fixture(scope="session")
def cma_cache(tmp_path_factory):
    """One cache folder (LandPract database, solved policies) for the CMA tests."""
    return tmp_path_factory.getbasetemp() / "cma_cache"


@pytest.fixture(scope="module")
def model():
    mc = load_model_config()
    return mc, build_cma_pomdp(mc, p_obs=P_OBS, battery=BATTERY)


def _fly(policy, pomdp, cache, **kw):
    kw.setdefault("battery", BATTERY)
    kw.setdefault("seed", 0)
    kw.setdefault("p_obs", P_OBS)
    return fly_with_cma(policy, pomdp, cache_dir=cache, **kw)


def _check_flight(rec, ex) -> None:
    """Every second decided, every executed action in its flight status's set, flags right."""
    doc = summary_document(rec)
    for k in CMA_SUMMARY_KEYS:
        assert k in doc
    n = int(np.floor(rec.flight_time_s + 1e-9))
    assert [d.t_s for d in ex.decisions] == pytest.approx(
        list(range(1, len(ex.decisions) + 1)))
    assert n - 1 <= len(ex.decisions) <= n
    for d in ex.decisions:
        fs = d.state.split("|")[0]
        assert d.executed in AVAILABLE_ACTIONS[fs], d
    assert doc["actions"] == [[d.t_s, d.executed] for d in ex.decisions]
    st = rec.exit_status.value
    assert doc["original_plan_completed"] == (st == "completed")
    assert doc["no_failure"] == (terminal_state(st) != "FL")
    assert doc["safe"] == (terminal_state(st) not in ("FL", "T"))
    assert doc["landed_emergency"] == (st == "landed")
    if st == "landed":
        assert doc["landing_site"]["touchdown_error_m"] < 2.0
    json.dumps(doc)


@pytest.mark.parametrize("jam", [False, True], ids=["no-fault", "jam"])
@pytest.mark.parametrize("name", POLICY_NAMES)
def test_every_policy_flies_with_and_without_a_jam(name, jam, model, cma_cache):
    mc, pomdp = model
    pol = make_policy(name, p_obs=P_OBS, battery=BATTERY, config=mc,
                      settings=PolicySettings(cache_dir=cma_cache))
    kw = dict(spall_time_s=120.0, spall_rotor=3) if jam else {}
    rec, _mon, ex, _ = _fly(pol, pomdp, cma_cache, **kw)
    assert rec.exit_status in (ExitStatus.COMPLETED, ExitStatus.LANDED, ExitStatus.TERMINATED,
                               ExitStatus.FAILED_BATTERY)
    _check_flight(rec, ex)
    assert ex.masked == 0
    if jam:
        assert rec.extra["jam_time_s"] is not None or rec.flight_time_s < 140.0
    if name == "noop":
        assert {d.executed for d in ex.decisions} == {"NoOp"}
        assert rec.exit_status == ExitStatus.COMPLETED
        assert rec.extra["original_plan_completed"] is True
    if name == "true-mdp" and jam:
        # N|SF|MM0|M|RM1 -> LandPract at the spall (the prognosis gives 18 s of life)
        first = next(d for d in ex.decisions if d.executed != "NoOp")
        assert first.executed == "LandPract" and first.t_s == pytest.approx(120.0)
        assert rec.exit_status == ExitStatus.LANDED


class _Scripted:
    """A policy that returns a fixed action at given times (NoOp otherwise)."""

    name = "scripted"
    uses_belief = False
    uses_random_stream = False
    uses_run_ids = False

    def __init__(self, script: dict[float, str], default: str = "NoOp"):
        self.script = script
        self.default = default
        self.t = 0

    def actions(self, states, beliefs, observations, map_states=None, **_):
        self.t += 1
        return np.array([ACTION_INDEX[self.script.get(self.t, self.default)]])

    def action(self, belief_or_state=None) -> int:
        return int(self.actions(None, None, None)[0])

    def reset(self) -> None:
        pass


def test_landpract_then_unavailable_choices_are_masked(model, cma_cache):
    _mc, pomdp = model
    rec, _mon, ex, _ = _fly(_Scripted({}, default="LandPract"), pomdp, cma_cache)
    assert ex.decisions[0].executed == "LandPract"
    assert all(d.executed == "NoOp" for d in ex.decisions[1:])
    assert ex.masked == len(ex.decisions) - 1  # LandPract is not in ELPract's set
    assert all(d.state.startswith("ELPract|") for d in ex.decisions[1:])
    assert rec.exit_status == ExitStatus.LANDED
    site = rec.extra["landing_site"]
    assert site["action"] == "LandPract" and site["checkpoint"] == 1  # 0 is behind at 1 s
    assert rec.plans[-1].kind == "landpract"
    _check_flight(rec, ex)


def test_landasap_flies_elasap_to_a_site_inside_the_footprint(model, cma_cache):
    _mc, pomdp = model
    rec, _mon, ex, _ = _fly(_Scripted({150: "LandASAP"}), pomdp, cma_cache)
    d150 = ex.decisions[149]
    assert d150.t_s == 150.0 and d150.executed == "LandASAP"
    assert all(d.state.startswith("ELASAP|") for d in ex.decisions[150:])
    assert rec.exit_status == ExitStatus.LANDED
    site = rec.extra["landing_site"]
    assert site["action"] == "LandASAP" and site["sites_in_footprint"] > 0
    assert "LandASAP" in ex.timings_s
    _check_flight(rec, ex)


def test_terminate_ends_the_flight_with_the_parachute(model, cma_cache):
    _mc, pomdp = model
    rec, _mon, ex, _ = _fly(_Scripted({60: "Terminate"}), pomdp, cma_cache)
    assert rec.exit_status == ExitStatus.TERMINATED
    assert rec.flight_time_s == pytest.approx(60.0)
    assert ex.decisions[-1].executed == "Terminate"
    doc = summary_document(rec)
    # a Terminate under parachute is no failure, but not safe in the paper's reading
    assert doc["terminated"] and doc["no_failure"] and not doc["safe"]
    assert not doc["original_plan_completed"]
    assert doc["parachute_touchdown_m"] is not None
    assert doc["landing_site"] is None
    _check_flight(rec, ex)


def test_belief_is_the_bayes_filter_of_executed_actions_and_observations(model, cma_cache):
    mc, pomdp = model
    pol = make_policy("map-mdp", p_obs=P_OBS, battery=BATTERY, config=mc)
    _rec, _mon, ex, _ = _fly(pol, pomdp, cma_cache, spall_time_s=100.0, spall_rotor=1)
    up = DiscreteUpdater.for_pomdp(pomdp, FLYING_MASK)
    from uascma.cma.executive import OBSERVATION_INDEX

    b = pomdp.initial_belief.copy()
    prev = ACTION_INDEX["NoOp"]
    from uascma.model.states import STATE_NAMES

    for d in ex.decisions:
        b = up.update(b, prev, OBSERVATION_INDEX[d.observation])
        m = int(np.argmax(b))
        assert STATE_NAMES[m] == d.map_state
        assert b[m] == pytest.approx(d.p_map, rel=1e-12)
        assert d.chosen == ("NoOp", "Terminate", "LandASAP", "LandPract")[
            pol.mdp_policy.actions[m]]
        prev = ACTION_INDEX[d.executed]
    np.testing.assert_allclose(b, ex.belief, atol=1e-12)


class _Abstraction:
    """An abstraction source the test writes the rows of."""

    def __init__(self):
        self.rows = []

    def latest(self):
        return self.rows[-1] if self.rows else None

    def at(self, t_s, state, observation):
        nan = float("nan")
        f = state.split("|")
        self.rows.append(AbstractionRow(t_s, state, observation, *f, nan, nan, nan, nan, nan))


class _NoEnergy:
    """A simulator at the end of its energy (t_EOD = 0): LandASAP cannot plan."""

    def __init__(self):
        self.t_eod_s = 0.0
        self.events = []


def test_a_landing_that_cannot_be_carried_out_is_noop_and_not_retried_at_once(model):
    """The executive's rules without a flight: an impossible LandASAP is executed as NoOp with
    its reason, not retried within ``retry_after_s``, retried after; a choice outside the flight
    status's set is masked; the row of another second is refused."""
    _mc, pomdp = model
    ab = _Abstraction()
    ex = CMAExecutive(None, DiscreteUpdater.for_pomdp(pomdp, FLYING_MASK), pomdp.initial_belief,
                      ab, LandingContext([], None, None, None), retry_after_s=10.0)
    sim = _NoEnergy()
    notes = []
    for t in (1.0, 2.0, 11.0):
        ab.at(t, "N|SF|MM0|M|RM1", "N|MM0|RM1")
        ex.observe(t)
        d = ex.act(sim, ACTION_INDEX["LandASAP"])
        assert (d.chosen, d.executed, d.t_s) == ("LandASAP", "NoOp", t)
        notes.append(d.note)
    assert notes == ["LandASAP: no energy left (t_EOD <= 0): NoOp",
                     "LandASAP failed at 1 s, not retried yet: NoOp",
                     "LandASAP: no energy left (t_EOD <= 0): NoOp"]
    ab.at(12.0, "ELASAP|SF|MM0|M|RM1", "ELASAP|MM0|RM1")
    ex.observe(12.0)
    d = ex.act(sim, ACTION_INDEX["LandPract"])
    assert d.executed == "NoOp" and d.note == "LandPract not available in ELASAP: NoOp"
    assert ex.masked == 1 and ex.landing_choice is None and sim.events == []
    with pytest.raises(RuntimeError, match="no abstraction for this second"):
        ex.observe(13.0)


def test_outcome_flags_are_the_transition_matrix_definitions():
    for st in ExitStatus:
        if st is ExitStatus.RUNNING:
            continue
        f = outcome_flags(st.value)
        end = terminal_state(st.value)
        assert f["no_failure"] == (end != "FL")
        assert f["safe"] == (end not in ("FL", "T")) == (f["no_failure"] and not f["terminated"])
        assert f["terminated"] == (end == "T")
        assert f["original_plan_completed"] + f["landed_emergency"] == (end == "C")


@pytest.mark.parametrize("argv", [["--policy", "bogus"], ["--policy", "noop", "--p-obs", "0.5"],
                                  ["--policy", "noop", "--p-obs", "1.2"],
                                  ["--policy", "pomdp", "--p-obs", "nan"]])
def test_fly_policy_bad_input_is_one_line_and_exit_2(argv, capsys):
    assert main(["fly", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("uascma: error: --p")


def test_fly_policy_json(cma_cache, monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(cma_cache))
    assert main(["fly", "--policy", "true-mdp", "--p-obs", "1", "--battery", "M",
                 "--spall-time", "150", "--spall-rotor", "2", "--json",
                 "--out", str(tmp_path)]) == 0
    for name in ("flight.json", "cma.csv", "abstract.csv", "path_3d.png", "map_top.png",
                 "timeseries.png", "faults.png"):  # the files of `fly --out`, figures included
        assert (tmp_path / name).stat().st_size > 0, name
    doc = json.loads(capsys.readouterr().out)
    for k in ("exit_status", "flight_time_s", "jam_time_s", "original_plan_completed", "safe",
              "landing_site", "actions"):
        assert k in doc
    assert doc["policy"] == "true-mdp"
    assert doc["actions"][0] == [1.0, "NoOp"]
    assert [a for a in doc["actions"] if a[0] == 150.0] == [[150.0, "LandPract"]]
