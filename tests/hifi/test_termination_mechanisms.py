"""The two named options behind the terminations of docs/terminations.md: persistent synthetic
readings (``observation_hold_s``: uascma.cma.abstraction.PersistentObservationSampler) and the
executive's landing mode (``landing``: redecide or commit), as `uascma fly` options and campaign
spec keys."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from uascma.campaign.spec import parse_spec
from uascma.cli import main
from uascma.cma.abstraction import (
    ObservationSampler,
    PersistentObservationSampler,
    check_observation_hold,
    synthetic_source,
)
from uascma.cma.executive import fly_with_cma
from uascma.errors import ConfigError, UascmaError
from uascma.model.config import load_model_config
from uascma.model.pomdp import build_cma_pomdp
from uascma.model.states import ACTION_INDEX
from uascma.policies import make_policy
from uascma.policies.build import PolicySettings


@pytest.fixture(scope="session")
def cma_cache(tmp_path_factory):
    """One cache folder (LandPract database, solved policies) for the CMA tests."""
    return tmp_path_factory.getbasetemp() / "cma_cache"


def _errors(observations: list[str], truth: str) -> tuple[np.ndarray, np.ndarray]:
    """Per epoch, whether the motor and the RM reading differ from the perfect observation."""
    t = truth.split("|")
    parts = [o.split("|") for o in observations]
    return (np.array([p[1] != t[1] for p in parts]), np.array([p[2] != t[2] for p in parts]))


def _runs(wrong: np.ndarray) -> np.ndarray:
    """Lengths of the runs of consecutive True values."""
    padded = np.concatenate([[False], wrong, [False]]).astype(int)
    d = np.diff(padded)
    return np.flatnonzero(d == -1) - np.flatnonzero(d == 1)


@pytest.mark.parametrize(("p_obs", "hold_s"), [(0.6, 3.0), (0.8, 10.0), (0.9, 1.0)])
def test_persistent_readings_keep_the_marginal_and_have_the_closed_form_run_length(p_obs,
                                                                                   hold_s):
    # healthy motor, enough margin: the perfect observation is N|MM1|RM1
    n = 300_000
    src = PersistentObservationSampler(p_obs, np.random.default_rng(11), hold_s)
    obs = [src.draw("N|NF|MM1|G|RM1") for _ in range(n)]
    for wrong in _errors(obs, "N|MM1|RM1"):
        q = 1.0 - p_obs
        # marginal: wrong with 1 - P_o each epoch (the paper's accuracy)
        # correlated draws: the variance of the mean grows by (1 + rho) / (1 - rho) = 2L - 1
        se = math.sqrt(q * p_obs * (2 * hold_s - 1) / n)
        assert wrong.mean() == pytest.approx(q, abs=5 * se)
        # an error run lasts hold_s / P_o epochs on average (geometric, left at r P_o)
        runs = _runs(wrong)
        expected = hold_s / p_obs
        assert runs.mean() == pytest.approx(expected, rel=0.06)
        # the indicator's lag-1 correlation is 1 - 1/hold_s (0 for independent readings)
        x = wrong.astype(float) - wrong.mean()
        rho = float(x[1:] @ x[:-1] / (x @ x))
        assert rho == pytest.approx(1.0 - 1.0 / hold_s, abs=0.02)
    # the two readings are independent of each other
    motor, rm = _errors(obs, "N|MM1|RM1")
    assert np.mean(motor & rm) == pytest.approx(motor.mean() * rm.mean(), abs=0.01)


def test_persistent_readings_follow_the_observation_model_per_state():
    src = PersistentObservationSampler(0.7, np.random.default_rng(3), 5.0)
    # a jam and the flight status are read exactly; a spalled motor's MM is flipped when wrong
    jam = {src.draw("ELASAP|JF|MM0|P|RM0") for _ in range(2000)}
    assert {o.split("|")[1] for o in jam} == {"JF"} and {o.split("|")[0] for o in jam} == {
        "ELASAP"}
    spall = [src.draw("N|SF|MM0|M|RM1") for _ in range(20_000)]
    motor = np.array([o.split("|")[1] for o in spall])
    assert set(motor) == {"MM0", "MM1"}
    assert np.mean(motor == "MM1") == pytest.approx(0.3, abs=0.03)
    # an end state draws from its row of the observation matrix (uniform over 18)
    assert len({src.draw("T") for _ in range(2000)}) == 18


def test_a_hold_of_one_second_is_the_independent_sampler_draw_for_draw():
    a = synthetic_source(0.6, np.random.default_rng(5), 1.0)
    b = ObservationSampler(0.6, np.random.default_rng(5))
    assert type(a) is ObservationSampler and type(synthetic_source(
        0.6, np.random.default_rng(5))) is ObservationSampler
    states = ["N|NF|MM1|G|RM1", "ELPract|SF|MM0|P|RM0", "ELASAP|JF|MM0|M|RM1", "C"] * 500
    assert [a.draw(s) for s in states] == [b.draw(s) for s in states]
    assert isinstance(synthetic_source(0.6, np.random.default_rng(5), 2.0),
                      PersistentObservationSampler)


@pytest.mark.parametrize("bad", [0.5, 0.0, -3.0, math.nan, math.inf, True, "3"])
def test_an_observation_hold_below_one_second_or_not_finite_is_refused(bad):
    with pytest.raises(UascmaError, match="observation hold"):
        check_observation_hold(bad)
    with pytest.raises(UascmaError):
        PersistentObservationSampler(0.6, np.random.default_rng(0), bad)


def _fly_json(argv, capsys) -> dict:
    assert main(["fly", *argv, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for k in ("realtime_factor", "wall_s"):  # the wall-clock numbers of the summary
        doc.pop(k, None)
    return doc


DOCS_FLIGHT = ["--policy", "obs-mdp", "--p-obs", "0.6", "--battery", "G", "--seed", "5"]


def test_fly_with_a_hold_of_one_second_or_redecide_is_todays_flight(cma_cache, monkeypatch,
                                                                    capsys):
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(cma_cache))
    today = _fly_json(DOCS_FLIGHT, capsys)
    named = _fly_json([*DOCS_FLIGHT, "--observation-hold", "1", "--landing", "redecide"],
                      capsys)
    assert named == today
    # the documented trace (docs/terminations.md): LandPract, LandASAP, then Terminate
    changes = [a for t, a in today["actions"] if a != "NoOp"]
    assert changes == ["LandPract", "LandASAP", "Terminate"]
    # a persistent process with the same accuracy draws other readings: another flight
    held = _fly_json([*DOCS_FLIGHT, "--observation-hold", "10"], capsys)
    assert held["actions"] != today["actions"]


def test_commit_flies_the_first_landing_to_its_end(cma_cache):
    mc = load_model_config()
    policy = make_policy("obs-mdp", p_obs=0.6, battery="G", config=mc,
                         settings=PolicySettings(cache_dir=cma_cache))
    pomdp = build_cma_pomdp(mc, p_obs=0.6, battery="G")
    flights = {}
    for mode in ("redecide", "commit"):
        rec, _mon, ex, _ = fly_with_cma(policy, pomdp, cache_dir=cma_cache, battery="G",
                                        seed=5, p_obs=0.6, landing_mode=mode)
        flights[mode] = (rec, ex)
    rec, ex = flights["redecide"]
    assert [d.executed for d in ex.decisions if d.executed != "NoOp"] == [
        "LandPract", "LandASAP", "Terminate"]
    assert rec.exit_status.value == "terminated" and ex.kept_landings == 0
    rec, ex = flights["commit"]
    executed = [d.executed for d in ex.decisions]
    assert [a for a in executed if a != "NoOp"] == ["LandPract"]
    first = executed.index("LandPract")
    # the same choices as under redecide up to the landing: the same flight so far
    assert [d.executed for d in flights["redecide"][1].decisions[:first + 1]] == executed[
        :first + 1]
    # every later LandASAP choice was executed as NoOp, with its note, and counted
    kept = [d for d in ex.decisions if d.chosen == "LandASAP"]
    assert kept and all(d.executed == "NoOp" and "flown to its end" in d.note for d in kept)
    assert ex.kept_landings == len(kept) and ex.masked == 0
    assert all(d.state.startswith("ELPract|") for d in ex.decisions[first + 1:])
    assert rec.exit_status.value == "landed"


def test_commit_keeps_terminate_available(cma_cache):
    """Under commit a Terminate chosen during a landing is still executed (the paper's action
    sets of ELPract and ELASAP both hold it)."""

    class Scripted:  # a BatchPolicy (uascma.protocols) that plays a script
        name = "scripted"
        uses_belief = False
        uses_random_stream = False
        uses_run_ids = False

        def actions(self, states, beliefs, observations, map_states=None, **_):
            t = len(seen) + 1
            seen.append(t)
            return np.array([ACTION_INDEX[script.get(t, "NoOp")]])

        def action(self, belief_or_state=None) -> int:
            return int(self.actions(None, None, None)[0])

        def reset(self) -> None:
            """Nothing to forget between flights."""

    script = {2: "LandPract", 4: "LandASAP", 6: "Terminate"}

    seen: list[int] = []
    mc = load_model_config()
    pomdp = build_cma_pomdp(mc, p_obs=1.0, battery="G")
    rec, _mon, ex, _ = fly_with_cma(Scripted(), pomdp, cache_dir=cma_cache, battery="G",
                                    seed=0, p_obs=1.0, landing_mode="commit")
    by_t = {d.t_s: d for d in ex.decisions}
    assert by_t[2].executed == "LandPract"
    assert by_t[4].chosen == "LandASAP" and by_t[4].executed == "NoOp"
    assert by_t[6].executed == "Terminate" and rec.exit_status.value == "terminated"


@pytest.mark.parametrize(("argv", "needle"), [
    (["--landing", "commit"], "--landing: it is the CMA executive's"),
    ([*DOCS_FLIGHT, "--landing", "sometimes"], "--landing"),
    ([*DOCS_FLIGHT, "--observation-hold", "0.5"], "--observation-hold"),
    ([*DOCS_FLIGHT, "--observation-hold", "inf"], "--observation-hold"),
    ([*DOCS_FLIGHT, "--observation", "estimated", "--observation-hold", "3"],
     "synthetic ones only"),
])
def test_fly_bad_mechanism_options_are_one_line_and_exit_2(argv, needle, cma_cache,
                                                           monkeypatch, capsys):
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(cma_cache))
    assert main(["fly", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("uascma") and needle in err[0]


def _spec(**hifi) -> dict:
    return {"name": "t", "simulator": "hifi", "policies": ["obs-mdp"], "p_obs": [0.6],
            "batteries": ["G"], "runs_per_cell": 1, "master_seed": 1,
            "hifi": {"wind_speed_m_s": [2.0, 8.0], "wind_from_deg": [0.0, 360.0],
                     "medium_fades": ["capacity"], "runs_per_task": 1, **hifi}}


def test_spec_keys_parse_round_trip_and_their_defaults_are_the_plain_campaign():
    plain = parse_spec(_spec())
    assert plain.hifi.observation_hold_s is None and plain.hifi.landing is None
    # naming the defaults is the same campaign: same digest, same flights
    named = parse_spec(_spec(observation_hold_s=1, landing="redecide"))
    assert named == plain and named.digest == plain.digest
    changed = parse_spec(_spec(observation_hold_s=10, landing="commit"))
    assert changed.hifi.observation_hold_s == 10.0 and changed.hifi.landing == "commit"
    assert len({plain.digest, changed.digest,
                parse_spec(_spec(landing="commit")).digest}) == 3
    assert parse_spec(changed.to_mapping()) == changed


@pytest.mark.parametrize(("key", "value"), [("observation_hold_s", 0.5),
                                            ("observation_hold_s", math.inf),
                                            ("observation_hold_s", "long"),
                                            ("landing", "sometimes")])
def test_bad_spec_keys_are_config_errors_naming_them(key, value):
    with pytest.raises(ConfigError) as e:
        parse_spec(_spec(**{key: value}), path="spec.toml")
    assert e.value.key == f"hifi.{key}"
