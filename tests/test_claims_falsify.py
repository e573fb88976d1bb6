"""Every claim of the ledger can fail: for each claim id, a synthetic campaign in which the
paper's finding holds (the ledger says ``reproduced``) and one in which it is false (the ledger
says ``not reproduced``). A claim that no data could refute, or that no data could reproduce,
fails here. The campaigns are drawn with common random numbers (tests/claims_world.py), as the
real ones are, so the paired tests are the ones exercised."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from claims_world import World, hifi_world, tmat_world
from uascma.claims.decide import NOT_REPRODUCED, REPRODUCED
from uascma.claims.ledger import ALL_CLAIMS, ORDER
from uascma.model.states import ACTIONS, STATE_INDEX, STATE_NAMES

BELIEF = ("map-mdp", "pomdp")
CMA = ("true-mdp", "obs-mdp", "map-mdp", "pomdp")


class FakeFacts:
    """The solved MDP's answers the MDP claims read: an action per state (the paper's policy
    elsewhere), Q-values that rank the chosen action first."""

    def __init__(self, base, actions: dict[str, str] | None = None):
        self.base, self.actions = base, dict(actions or {})

    def action(self, state: str) -> str:
        return self.actions.get(state) or self.base.action(state)

    def q_values(self, state: str) -> dict[str, float]:
        q = self.base.q_values(state)
        chosen = self.action(state)
        top = max(q.values())
        return {a: (top + 1.0 if a == chosen else v) for a, v in q.items()}


def _campaign(world: Callable[[], World], fn: Callable[[World], Any]) -> Callable[[], Any]:
    """The table of ``world()`` after ``fn`` changed it."""
    def make():
        w = world()
        fn(w)
        return w.table()
    return make


# -- the paper's findings, each as (a campaign where it holds, one where it is false) ---------

def _both_tmat(fn_true, fn_false):
    return _campaign(tmat_world, fn_true), _campaign(tmat_world, fn_false)


def _both_hifi(fn_true, fn_false):
    return _campaign(hifi_world, fn_true), _campaign(hifi_world, fn_false)


def _noop(w):
    return None


CASES: dict[str, tuple[Callable[[], Any], Callable[[], Any]]] = {
    # transition matrix (the figure's battery is P)
    "tmat.map-pomdp-reward": _both_tmat(
        _noop, lambda w: w.set(policy="pomdp", p_obs=0.8, reward=12.0)),
    "tmat.map-pomdp-rates": _both_tmat(   # a cell where the POMDP is the LESS conservative
        lambda w: w.set(policy="pomdp", p_obs=0.8, completion=0.3),  # the allowed exception
        lambda w: w.set(policy="pomdp", p_obs=0.8, completion=0.7)),
    "tmat.pomdp-conservative": _both_tmat(
        lambda w: w.set(policy="pomdp", p_obs=0.8, completion=0.38, safety=0.99),
        lambda w: w.set(policy="pomdp", p_obs=0.9, completion=0.6)),
    "tmat.obs-safe-inefficient": _both_tmat(
        _noop, lambda w: w.set(policy="obs-mdp", p_obs=0.8, completion=0.8)),
    "tmat.near-optimal": _both_tmat(
        _noop, lambda w: w.set(policy="map-mdp", p_obs=1.0, reward=10.0)),
    "tmat.reward-not-rates": _both_tmat(
        lambda w: w.set(policy="pomdp", p_obs=0.8, completion=0.3), _noop),
    "tmat.beat-obs-reward": _both_tmat(
        _noop, lambda w: w.set(policy="obs-mdp", p_obs=0.8, reward=30.0)),
    "tmat.pminmax-mean": _both_tmat(
        _noop, lambda w: setattr(w, "p_minmax", (0.91, 0.031, 0.5073))),
    "tmat.pminmax-std": _both_tmat(
        _noop, lambda w: setattr(w, "p_minmax", (0.991, 0.135, 0.5073))),
    "tmat.pminmax-min": _both_tmat(
        _noop, lambda w: setattr(w, "p_minmax", (0.991, 0.031, 0.30))),
    # high fidelity
    "hifi.obs-nearly-zero": _both_hifi(
        _noop, lambda w: w.set(policy="obs-mdp", p_obs=0.8, completion=0.5)),
    "hifi.obs-safest-low-obs": _both_hifi(
        _noop, lambda w: w.set(policy="obs-mdp", p_obs=0.6, safety=0.3)),
    "hifi.noop-completes-most": _both_hifi(
        _noop, lambda w: w.set(policy="noop", completion=0.05)),
    "hifi.noop-least-safe": _both_hifi(
        _noop, lambda w: w.set(policy="noop", safety=0.99).set(policy=CMA, safety=0.4)),
    "hifi.completion-falls-with-battery": _both_hifi(
        _noop, lambda w: w.set(battery="G", p_obs=1.0, completion=0.1)),
    "hifi.poor-low-obs-40": _both_hifi(
        lambda w: w.set(policy=(*BELIEF, "noop"), p_obs=0.6, battery="P", completion=0.4,
                        safety=0.4),
        lambda w: w.set(policy=BELIEF, p_obs=0.6, battery="P", completion=0.9, safety=0.95)),
    "hifi.safety-like-true-full-obs": _both_hifi(
        _noop, lambda w: w.set(policy="map-mdp", p_obs=1.0, safety=0.3)),
    "hifi.safety-like-noop-low-obs": _both_hifi(
        lambda w: w.set(policy=BELIEF, p_obs=0.6, safety=0.55),
        lambda w: w.set(policy=BELIEF, p_obs=0.6, safety=0.97)),
    "hifi.pomdp-beats-noop-good": _both_hifi(
        lambda w: w.set(policy="pomdp", battery="G", completion=0.97).set(
            policy="noop", battery="G", completion=0.8),
        lambda w: w.set(policy="pomdp", battery="G", completion=0.3)),
    "hifi.completion-rises-low-obs-good": _both_hifi(
        lambda w: w.set(policy=BELIEF, p_obs=0.6, battery="G", completion=0.9),
        lambda w: w.set(policy=BELIEF, p_obs=0.6, battery="G", completion=0.2)),
    "hifi.good-low-obs-beat-true": _both_hifi(
        lambda w: w.set(policy=BELIEF, p_obs=0.6, battery="G", completion=0.95),
        lambda w: w.set(policy="true-mdp", p_obs=0.6, battery="G", completion=0.95)),
    "hifi.map-pomdp-similar": _both_hifi(
        _noop, lambda w: w.set(policy="pomdp", battery="M", p_obs=0.8, completion=0.1)),
    "hifi.poor-like-true": _both_hifi(
        lambda w: w.set(policy="obs-mdp", battery="P", p_obs=(0.9, 0.8), completion=0.15,
                        safety=0.97),
        lambda w: w.set(policy="map-mdp", battery="P", p_obs=0.8, completion=0.7)),
    "hifi.true-below-noop": _both_hifi(
        _noop, lambda w: w.set(policy="true-mdp", completion=0.95)),
    "hifi.completion-rises-low-obs-poor-medium": _both_hifi(
        lambda w: [w.cells[(pol, p, b)].__setitem__(0, w.cells[(pol, p, b)][0] + (1 - p) * 0.6)
                   for pol in BELIEF for p in (0.9, 0.8, 0.6) for b in "PM"],
        lambda w: [w.cells[(pol, p, b)].__setitem__(0, w.cells[(pol, p, b)][0] * p)
                   for pol in BELIEF for p in (0.9, 0.8, 0.6) for b in "PM"]),
    "hifi.good-pomdp-completes-more-than-map": _both_hifi(
        lambda w: w.set(policy="pomdp", battery="G", p_obs=(1.0, 0.9, 0.8), completion=0.9),
        lambda w: w.set(policy="pomdp", battery="G", p_obs=(1.0, 0.9, 0.8), completion=0.5)),
    "hifi.good-map-tracks-true": _both_hifi(
        _noop, lambda w: w.set(policy="map-mdp", battery="G", p_obs=0.9, completion=0.4)),
    "hifi.obs-safety-varies-with-battery": _both_hifi(
        lambda w: w.set(policy="obs-mdp", p_obs=(0.9, 0.8, 0.6), battery="P", safety=0.8)
        .set(policy="obs-mdp", p_obs=(0.9, 0.8, 0.6), battery="M", safety=0.9),
        lambda w: w.set(policy="obs-mdp", p_obs=(0.9, 0.8, 0.6), battery="G", safety=0.8)
        .set(policy="obs-mdp", p_obs=(0.9, 0.8, 0.6), battery="M", safety=0.9)),
    "hifi.true-safety-upper-bound": _both_hifi(
        _noop, lambda w: w.set(policy="true-mdp", safety=0.5)),
    "hifi.poor-map-at-least-as-safe": _both_hifi(
        _noop, lambda w: w.set(policy="map-mdp", battery="P", p_obs=0.9, safety=0.5)),
    "hifi.medium-like-true-high-obs": _both_hifi(
        _noop, lambda w: w.set(policy="pomdp", battery="M", p_obs=0.9, completion=0.1)),
    "hifi.poor-conservative-high-obs": _both_hifi(
        _noop, lambda w: w.set(policy="noop", battery="P", safety=0.99)),
    "hifi.rates-rise-with-battery-health": _both_hifi(
        lambda w: w.set(policy=CMA, battery="M", safety=0.95).set(policy=CMA, battery="P",
                                                                   safety=0.9)
        .set(policy="obs-mdp", p_obs=(0.9, 0.8, 0.6), battery="G", completion=0.1),
        lambda w: w.set(policy="map-mdp", battery="G", completion=0.1)
        .set(policy="map-mdp", battery="P", completion=0.8)),
    "hifi.full-obs-completion-near-true": _both_hifi(
        _noop, lambda w: w.set(policy="pomdp", battery="G", p_obs=1.0, completion=0.3)),
    "hifi.cma-complete-less-than-noop-full-obs": _both_hifi(
        _noop, lambda w: w.set(policy="noop", p_obs=1.0, completion=0.1)),
    "hifi.map-outperforms-obs": _both_hifi(
        _noop, lambda w: w.set(policy="obs-mdp", p_obs=(0.9, 0.8, 0.6), completion=0.9)),
}


def _mdp_cases(facts) -> dict[str, tuple[Any, Any]]:
    worked = "N|NF|MM0|G|RM0"
    quadrants = {f"N|{mh}|MM1|{bh}|RM1": "NoOp" for mh in ("NF", "SF") for bh in "GMP"}
    quadrants.update({f"N|{mh}|MM1|{bh}|RM0": ("LandASAP" if bh == "P" else "LandPract")
                      for mh in ("NF", "SF") for bh in "GMP"})
    lands = {f"N|{mh}|MM0|{bh}|RM1": "LandPract" for mh in ("SF", "JF") for bh in "GMP"}
    return {
        "mdp.worked-example": (FakeFacts(facts, {worked: "LandPract"}),
                               FakeFacts(facts, {worked: "NoOp"})),
        "mdp.sensitivity-quadrants": (FakeFacts(facts, quadrants), FakeFacts(
            facts, {**quadrants, "N|NF|MM1|P|RM0": "LandPract"})),
        "mdp.land-when-motor-lost": (FakeFacts(facts, lands), FakeFacts(
            facts, {**lands, "N|JF|MM0|G|RM1": "NoOp"})),
        "mdp.spall-noop": (FakeFacts(facts, {"N|SF|MM1|G|RM1": "NoOp"}),
                           FakeFacts(facts, {"N|SF|MM1|G|RM1": "LandPract"})),
        "mdp.jam-rm0-landpract": (FakeFacts(facts, {"N|JF|MM0|G|RM0": "LandPract"}),
                                  FakeFacts(facts, {"N|JF|MM0|G|RM0": "Terminate"})),
    }


def _seconds(*, current_after=19.3, eod_after=144.8, rm_after=-0.08, rotors_after=4):
    """A case study's one-second record: the EOD falls 1 s per second, the jam at 179.4 s."""
    rows = []
    for t in range(150, 186):
        jammed = t >= 180
        rows.append({"t_s": float(t), "t_remaining_s": 337.0 - t,
                     "t_eod_s": (eod_after - (t - 180)) if jammed else 360.0 - t,
                     "reachability_margin": rm_after if jammed else 0.12,
                     "current_a": current_after if jammed else 15.9,
                     "n_working_rotors": float(rotors_after if jammed else 6)})
    return rows


CASE_DOC = {"spall_time_s": 161.0, "jam_detected_s": 179.4, "exit_status": "landed",
            "safe": True, "actions": [[0.0, "NoOp"], [179.0, "NoOp"], [180.0, "LandPract"]],
            "seconds": _seconds()}


def test_the_current_rise_is_not_read_off_the_reconfigurations_transient_sample():
    """The one-second sample just after the jam's detection can fall in the mixer's switch to
    four rotors (about 1 A here); the draw is the median over the seconds around the jam."""
    from uascma.claims.ledger import case_current_rise

    seconds = _seconds(current_after=19.3)
    next(r for r in seconds if r["t_s"] > 179.4)["current_a"] = 0.99
    assert case_current_rise(dict(CASE_DOC, seconds=seconds)).verdict == REPRODUCED
    # a dip that lasts is no rise
    for r in seconds:
        if 179.4 < r["t_s"] <= 182.0:
            r["current_a"] = 0.99
    assert case_current_rise(dict(CASE_DOC, seconds=seconds)).verdict == NOT_REPRODUCED


def _transition_counts(nf_to_jf: int) -> np.ndarray:
    """A campaign's transition counts: 2 million nominal decisions (555 flight-hours) and
    ``nf_to_jf`` direct no-fault-to-jam ones."""
    counts = np.zeros((len(ACTIONS), len(STATE_NAMES), len(STATE_NAMES)), dtype=np.int64)
    s = STATE_INDEX["N|NF|MM1|G|RM1"]
    counts[0, s, s] = 2_000_000
    counts[0, s, STATE_INDEX["N|JF|MM0|G|RM1"]] = nf_to_jf
    return counts


def _data(cid: str, facts) -> tuple[Any, Any]:
    d = ALL_CLAIMS[cid]
    if cid in CASES:
        true, false = CASES[cid]
        return (true(),), (false(),)
    if d.source == "mdp":
        t, f = _mdp_cases(facts)[cid]
        return (t,), (f,)
    if cid == "case.sequence":
        return (CASE_DOC,), (dict(CASE_DOC, actions=[[0.0, "NoOp"], [170.0, "LandASAP"]]),)
    if cid == "case.quadrotor-current-rise":  # the current barely moves at the jam
        return (CASE_DOC,), (dict(CASE_DOC, seconds=_seconds(current_after=16.2)),)
    if cid == "case.eod-drop-at-jam":  # the EOD falls at its steady rate: no step
        return (CASE_DOC,), (dict(CASE_DOC, seconds=_seconds(eod_after=179.0, rm_after=0.1)),)
    if cid == "hifi.unsupported-transitions":
        return ((_transition_counts(40), facts),), ((_transition_counts(0), facts),)
    if cid == "tmat-vs-hifi.rates":
        tmat, hifi = tmat_world(), hifi_world()
        pols = (*BELIEF, "true-mdp")
        tmat.set(policy=pols, battery="P", completion=0.6, safety=0.995)
        hifi.set(policy=pols, battery="P", completion=0.2, safety=0.6)
        worse = tmat_world().set(policy=pols, battery="P", completion=0.05, safety=0.3)
        return ((tmat.table(), hifi.table()),), ((worse.table(), hifi.table()),)
    raise KeyError(cid)


@pytest.fixture(scope="module")
def facts(paper_config, paper_mdp, paper_policy):
    from uascma.claims.ledger import MDPFacts

    return MDPFacts("paper", paper_config, paper_mdp, paper_policy)


def test_every_claim_has_a_falsification_case():
    covered = set(CASES) | {c for c in ORDER if ALL_CLAIMS[c].source in
                            ("mdp", "case-study", "hifi+mdp", "tmat+hifi")}
    assert set(ORDER) <= covered, sorted(set(ORDER) - covered)


@pytest.mark.parametrize("cid", ORDER)
def test_the_claim_holds_where_its_finding_is_true(cid, facts):
    true, _ = _data(cid, facts)
    c = ALL_CLAIMS[cid].evaluate(*true)
    assert c.verdict == REPRODUCED, (cid, c.numbers)


@pytest.mark.parametrize("cid", ORDER)
def test_the_claim_fails_where_its_finding_is_false(cid, facts):
    _, false = _data(cid, facts)
    c = ALL_CLAIMS[cid].evaluate(*false)
    assert c.verdict == NOT_REPRODUCED, (cid, c.numbers)


@pytest.mark.parametrize("drop", ["obs-mdp", "noop", "true-mdp", "pomdp", "map-mdp"])
def test_a_campaign_without_a_policy_leaves_its_claims_inconclusive(drop):
    """A claim reading a policy the campaign did not fly says which cell is missing, and is
    never reproduced for it (nor raises)."""
    import json

    from uascma.claims.table import CellTable

    hifi = CellTable(c for c in hifi_world(runs=50).table() if c.policy != drop)
    tmat = CellTable(c for c in tmat_world(runs=50).table() if c.policy != drop)
    data = {"hifi": (hifi,), "tmat": (tmat,), "tmat+hifi": ((tmat, hifi),)}
    for cid in ORDER:
        d = ALL_CLAIMS[cid]
        if d.source not in data:
            continue
        c = d.evaluate(*data[d.source])
        text = json.dumps(c.numbers)
        if f'"missing": "{drop} ' in text:
            assert c.verdict != REPRODUCED or ALL_CLAIMS[cid].decide.__name__ in UNIONS, cid


#: claims that need only some part (a part with a missing cell does not decide them)
UNIONS = ("pomdp_beats_noop_good", "reward_not_rates")
