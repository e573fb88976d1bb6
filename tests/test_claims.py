"""The claims ledger: each decision test against hand-made estimates and tables whose verdict is
known, the transition-matrix and high-fidelity predicates, the MDP claims on the paper's model,
and ``uascma claims`` on a small folder of hand-made campaign stores."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from uascma.claims import READINGS, Cell, CellTable, Estimate, PMinMax, pooled_p_minmax
from uascma.claims.decide import (
    INCONCLUSIVE,
    NOT_REPRODUCED,
    REPRODUCED,
    all_of,
    any_of,
    equivalence,
    greater,
    match,
    non_inferiority,
    ordering,
    threshold,
    trend,
)
from uascma.claims.hifi import evaluate_hifi_claims
from uascma.claims.tmat import TMAT_CLAIMS, evaluate_tmat_claims

POLICIES = ("true-mdp", "obs-mdp", "map-mdp", "pomdp", "noop")


# -- the decision tests -----------------------------------------------------------------------

def test_newcombe_interval_matches_the_published_example():
    # Newcombe (1998), Stat. Med. 17:873, example (a): 56/70 - 48/80, method 10 (hybrid score)
    from uascma.claims.stats import independent_difference_interval

    d, low, high = independent_difference_interval(56, 70, 48, 80)
    assert d == pytest.approx(0.2)
    assert (low, high) == pytest.approx((0.0524, 0.3339), abs=1e-4)


def _paired(a: list[int], b: list[int]) -> tuple[Estimate, Estimate]:
    """Two rates measured on the same runs (run indices 0..n-1)."""
    ids = np.arange(len(a))
    xa, xb = np.array(a, dtype=np.int8), np.array(b, dtype=np.int8)
    return (Estimate.rate(int(xa.sum()), len(a), values=xa, run_ids=ids),
            Estimate.rate(int(xb.sum()), len(b), values=xb, run_ids=ids))


def test_an_equivalence_is_shown_only_with_power():
    # the same 35 outcomes twice: a perfect tie, but 35 runs cannot show equivalence within
    # 0.05: inconclusive, never reproduced, and it says how many runs would
    tie = _paired([1] * 20 + [0] * 15, [1] * 20 + [0] * 15)
    d = equivalence(*tie, margin=0.05)
    assert d.verdict == INCONCLUSIVE and d.numbers["power"] < 0.8
    assert d.runs_needed is not None and d.runs_needed > 35
    # independent samples with the same rates: a tie, and still inconclusive
    d = equivalence(Estimate.rate(20, 35), Estimate.rate(20, 35), margin=0.15)
    assert d.verdict == INCONCLUSIVE and not d.numbers["paired"]
    # many paired runs that differ in few: equivalence shown with power
    rng = np.random.default_rng(1)
    base = (rng.random(4000) < 0.4).astype(int)
    other = base.copy()
    other[:40] = 1 - other[:40]
    d = equivalence(*_paired(list(base), list(other)), margin=0.05)
    assert d.verdict == REPRODUCED and d.numbers["paired"] and d.numbers["power"] >= 0.8
    # a difference beyond the margin shown: refuted
    far = equivalence(Estimate.rate(4000, 5000), Estimate.rate(3000, 5000), margin=0.05)
    assert far.verdict == NOT_REPRODUCED


def test_paired_runs_are_tested_pair_by_pair():
    # 30 runs: b succeeds in every run a does, and in 6 more; independent tests cannot see it
    # (Fisher p ~ 0.07 at 14/30 vs 20/30), McNemar's exact test on the 6 discordant pairs can
    a, b = _paired([1] * 14 + [0] * 16, [1] * 20 + [0] * 10)
    paired = greater(b, a)
    assert paired.verdict == REPRODUCED and paired.numbers["paired"]
    assert paired.numbers["p_value"] == pytest.approx(2 * 0.5 ** 6)
    unpaired = greater(Estimate.rate(20, 30), Estimate.rate(14, 30))
    assert unpaired.verdict == INCONCLUSIVE and not unpaired.numbers["paired"]
    assert unpaired.runs_needed > 30


@pytest.mark.parametrize("k1, k2, n, expected", [
    (2500, 2000, 5000, REPRODUCED),       # +0.1, interval +-0.02
    (2000, 2500, 5000, NOT_REPRODUCED),   # the other way round
    (20000, 20000, 50000, NOT_REPRODUCED),  # equal, +-0.006: no effect of 0.01
    (2000, 2000, 5000, INCONCLUSIVE),     # equal, +-0.02: an effect of 0.01 not excluded
])
def test_greater_verdicts(k1, k2, n, expected):
    d = greater(Estimate.rate(k1, n), Estimate.rate(k2, n), margin=0.01)
    assert d.verdict == expected, d.numbers
    if expected == INCONCLUSIVE:
        assert d.runs_needed is not None and d.runs_needed > n


def test_non_inferiority_verdicts():
    assert non_inferiority(Estimate.rate(2000, 5000), Estimate.rate(2000, 5000),
                           margin=0.05).verdict == REPRODUCED
    assert non_inferiority(Estimate.rate(1500, 5000), Estimate.rate(2000, 5000),
                           margin=0.05).verdict == NOT_REPRODUCED
    small = non_inferiority(Estimate.rate(20, 35), Estimate.rate(20, 35), margin=0.1)
    assert small.verdict == INCONCLUSIVE and small.runs_needed > 35


def test_exact_values_are_never_inconclusive():
    one, two = Estimate.exactly(0.1), Estimate.exactly(0.0)
    assert greater(one, two).verdict == REPRODUCED
    assert greater(two, one).verdict == NOT_REPRODUCED
    assert equivalence(one, two, margin=0.2).verdict == REPRODUCED
    assert equivalence(one, two, margin=0.05).verdict == NOT_REPRODUCED


def test_a_trend_is_one_clustered_model():
    ids = np.arange(400)
    rng = np.random.default_rng(3)
    u = rng.random(400)
    pts = [(p, Estimate.rate(int((u < r).sum()), 400, values=(u < r).astype(np.int8),
                             run_ids=ids)) for p, r in ((1.0, 0.3), (0.8, 0.35), (0.6, 0.45))]
    assert trend(pts, direction=-1).verdict == REPRODUCED
    assert trend(pts, direction=+1).verdict == NOT_REPRODUCED
    flat = [(p, Estimate.rate(int((u < 0.3).sum()), 400, values=(u < 0.3).astype(np.int8),
                              run_ids=ids)) for p in (1.0, 0.8, 0.6)]
    assert trend(flat, direction=-1).verdict == INCONCLUSIVE


def test_any_of_adjusts_its_parts_by_holm():
    # two parts each shown at p ~ 0.03 alone: neither survives Holm's adjustment
    alone = greater(*_paired([1] * 6 + [0] * 24, [0] * 30))
    assert alone.verdict == REPRODUCED and 0.025 < alone.numbers["p_value"] < 0.05
    both = any_of([("a", alone), ("b", alone)])
    assert both.verdict == INCONCLUSIVE and both.numbers["a"]["holm_p_value"] > 0.05


def test_ordering_needs_every_consecutive_pair():
    chain = [("G", Estimate.rate(30, 35)), ("M", Estimate.rate(18, 35)),
             ("P", Estimate.rate(4, 35))]
    assert ordering(chain).verdict == REPRODUCED
    flipped = [chain[0], chain[2], chain[1]]
    assert ordering(flipped).verdict == NOT_REPRODUCED
    close = [("G", Estimate.rate(20, 35)), ("M", Estimate.rate(18, 35))]
    assert ordering(close).verdict == INCONCLUSIVE


def test_threshold_verdicts():
    assert threshold(Estimate.mean(0.991, 0.0001, 60000), low=0.986,
                     high=0.996).verdict == REPRODUCED
    assert threshold(Estimate.mean(0.91, 0.0005, 60000), low=0.986,
                     high=0.996).verdict == NOT_REPRODUCED
    edge = threshold(Estimate.mean(0.987, 0.004, 100), low=0.986, high=0.996)
    assert edge.verdict == INCONCLUSIVE and edge.runs_needed > 100
    assert threshold(Estimate.exactly(0.3773), low=0.40, high=0.62).verdict == NOT_REPRODUCED
    assert threshold(Estimate.rate(0, 35), low=0.0, high=0.1).verdict == REPRODUCED


def test_match_and_combinators():
    ok, bad = match("LandPract", "LandPract"), match("NoOp", "LandPract")
    assert (ok.verdict, bad.verdict) == (REPRODUCED, NOT_REPRODUCED)
    unsure = equivalence(Estimate.rate(1, 3), Estimate.rate(2, 3), margin=0.05)
    assert all_of([("a", ok), ("b", unsure)]).verdict == INCONCLUSIVE
    assert all_of([("a", ok), ("b", bad), ("c", unsure)]).verdict == NOT_REPRODUCED
    assert any_of([("a", bad), ("b", ok)]).verdict == REPRODUCED
    assert any_of([("a", bad), ("b", bad)]).verdict == NOT_REPRODUCED
    assert all_of([]).verdict == INCONCLUSIVE


@given(st.lists(st.lists(st.floats(0.3, 1.0), min_size=2, max_size=30), min_size=1,
                max_size=6))
def test_pooled_p_minmax_equals_the_statistics_of_all_runs(groups):
    cells = [Cell("map-mdp", 1.0, "G", len(g), 0, 0, 0.0, 0.0,
                  PMinMax(float(np.mean(g)), float(np.std(g, ddof=1)), float(np.min(g))))
             for g in groups]
    pooled, n = pooled_p_minmax(cells)
    everything = np.concatenate(groups)
    assert n == everything.size
    assert pooled.mean == pytest.approx(everything.mean(), abs=1e-9)
    assert pooled.std == pytest.approx(everything.std(ddof=1), abs=1e-7)
    assert pooled.min == everything.min()


# -- the predicates on hand-made tables -------------------------------------------------------

def paper_like_table(*, runs=5000, pomdp_reward=18.5, pomdp_completed=2200, pmm=(0.991, 0.031,
                                                                                0.5073),
                     p_obs=(1.0, 0.9, 0.8, 0.6)) -> CellTable:
    """A transition-matrix table shaped like the paper's findings (MAP MDP = POMDP, Obs MDP
    safe and inefficient below P_o 1, P_MinMax at the paper's values)."""
    cells = []
    for pol, p, b in itertools.product(POLICIES, p_obs, "GMP"):
        completed, safe, reward = 2200, 4900, 18.5
        if pol == "obs-mdp" and p < 1:
            completed, safe, reward = 100, 4990, 4.0
        if pol == "pomdp":
            completed, reward = pomdp_completed, pomdp_reward
        sem = 0.14 * math.sqrt(5000 / runs)
        cells.append(Cell(pol, p, b, runs, round(completed * runs / 5000),
                          round(safe * runs / 5000), reward, sem,
                          PMinMax(*pmm) if pol == "map-mdp" else None))
    return CellTable(cells)


def test_tmat_claims_on_a_campaign_like_the_paper():
    from claims_world import tmat_world

    claims = {c.id: c for c in evaluate_tmat_claims(tmat_world().table(), model="hand-made")}
    assert set(claims) == set(TMAT_CLAIMS)
    for cid in ("tmat.map-pomdp-reward", "tmat.map-pomdp-rates", "tmat.obs-safe-inefficient",
                "tmat.near-optimal", "tmat.beat-obs-reward", "tmat.pminmax-mean",
                "tmat.pminmax-std", "tmat.pminmax-min"):
        assert claims[cid].verdict == REPRODUCED, (cid, claims[cid].numbers)
        assert claims[cid].quotes, cid  # the paper's sentence comes with it
    assert claims["tmat.map-pomdp-reward"].model == "hand-made"
    # MAP = POMDP exactly: "where they differ the POMDP is more conservative" does not hold
    assert claims["tmat.pomdp-conservative"].verdict == NOT_REPRODUCED


def test_summaries_without_their_runs_decide_less():
    # the same kind of campaign as per-cell summaries only: the rewards' run-to-run spread
    # (SEM 0.14 at 5000 runs) cannot show equivalence within 2 % of 18.5 unpaired
    claims = {c.id: c for c in evaluate_tmat_claims(paper_like_table())}
    reward = claims["tmat.map-pomdp-reward"]
    assert reward.verdict == INCONCLUSIVE and reward.runs_needed > 5000
    assert all(not part["paired"] for part in reward.numbers.values()
               if isinstance(part, dict) and "paired" in part)


def test_tmat_claims_refuted_where_the_table_contradicts_them():
    t = paper_like_table(pomdp_reward=17.0, pomdp_completed=2600, pmm=(0.91, 0.135, 0.377))
    claims = {c.id: c.verdict for c in evaluate_tmat_claims(t)}
    assert claims["tmat.map-pomdp-reward"] == NOT_REPRODUCED      # 1.5 >> 2 SEM and 2 %
    assert claims["tmat.pomdp-conservative"] == NOT_REPRODUCED    # the POMDP completes more
    for stat in ("mean", "std", "min"):
        assert claims[f"tmat.pminmax-{stat}"] == NOT_REPRODUCED


def test_tmat_claims_with_few_runs_ask_for_more():
    claims = {c.id: c for c in evaluate_tmat_claims(paper_like_table(runs=40))}
    c = claims["tmat.map-pomdp-rates"]
    assert c.verdict == INCONCLUSIVE and c.runs_needed > 40


def test_a_missing_cell_makes_a_claim_inconclusive_not_an_error():
    t = CellTable([c for c in paper_like_table() if c.policy != "pomdp"])
    c = {c.id: c for c in evaluate_tmat_claims(t)}["tmat.map-pomdp-reward"]
    assert c.verdict == INCONCLUSIVE
    assert "missing" in json.dumps(c.numbers)


def test_the_claim_registry_keeps_declaration_order_and_refuses_a_second_id():
    from uascma.claims.core import ClaimRegistry
    from uascma.claims.decide import Decision

    claim = ClaimRegistry()

    def decide(_table: CellTable) -> Decision:
        return Decision(REPRODUCED, {})

    for i in ("b.second", "a.first", "c.third"):
        assert claim(i, "S", "statement", "metric", "match", "tmat")(decide) is decide
    assert list(claim.defs) == ["b.second", "a.first", "c.third"]
    assert claim.defs["a.first"].evaluate(CellTable([])).verdict == REPRODUCED
    with pytest.raises(ValueError, match=r"duplicate claim id 'a\.first'"):
        claim("a.first", "S", "again", "metric", "match", "tmat")(decide)
    with pytest.raises(ValueError, match="source"):
        claim("d.bad", "S", "statement", "metric", "match", "nowhere")(decide)


def test_every_claim_is_declared_once_across_the_modules():
    from uascma.claims.hifi import HIFI_CLAIMS
    from uascma.claims.ledger import OTHER_CLAIMS

    ids = [*TMAT_CLAIMS, *HIFI_CLAIMS, *OTHER_CLAIMS]
    assert len(ids) == len(set(ids))
    assert all(i.split(".")[0] in {"tmat", "hifi", "tmat-vs-hifi", "mdp", "case"} for i in ids)
    # each definition decides with its own function, not a neighbour's
    deciders = [d.decide for reg in (TMAT_CLAIMS, HIFI_CLAIMS, OTHER_CLAIMS)
                for d in reg.values()]
    assert len(set(deciders)) == len(deciders)


def test_exact_cells_decide_without_sampling_error():
    t = CellTable([Cell(pol, p, "P", None, 0.4, 0.97, 18.5, 0.0)
                   for pol in POLICIES for p in (1.0, 0.9, 0.8, 0.6)])
    claims = {c.id: c.verdict for c in evaluate_tmat_claims(t)}
    assert claims["tmat.map-pomdp-reward"] == REPRODUCED
    assert claims["tmat.pomdp-conservative"] == NOT_REPRODUCED  # equal: no difference at all


def hifi_table(noop_safe=20, belief_completed=14, belief_safe=14) -> CellTable:
    """35 flights per cell; NoOp completes most and is least safe; MAP MDP and POMDP at
    P_o 0.6 with a poor battery near 40 %."""
    cells = []
    for pol, p, b in itertools.product(POLICIES, (1.0, 0.9, 0.8, 0.6), "GMP"):
        completed = {"G": 25, "M": 15, "P": 5}[b]
        safe = 34
        if pol == "noop":
            completed, safe = {"G": 32, "M": 24, "P": 12}[b], noop_safe
        if pol == "obs-mdp" and p < 1:
            completed, safe = 0, 35
        if pol in ("map-mdp", "pomdp") and p == 0.6 and b == "P":
            completed, safe = belief_completed, belief_safe
        cells.append(Cell(pol, p, b, 35, completed, safe, 0.0, 0.0))
    return CellTable(cells)


def test_hifi_claims_on_a_table_like_the_paper():
    claims = {c.id: c for c in evaluate_hifi_claims(hifi_table())}
    assert claims["hifi.obs-nearly-zero"].verdict == REPRODUCED
    # G above P is shown, but "no step reversed by more than 0.1" is a non-inferiority that 35
    # unpaired flights cannot show with power
    falls = claims["hifi.completion-falls-with-battery"]
    assert falls.verdict == INCONCLUSIVE
    assert falls.numbers["noop"]["G > P"]["verdict"] == REPRODUCED
    # NoOp and the True MDP read no observation: their four P_o cells repeat the same 35 runs,
    # so they are one sample of 35, not 140 (pooling them decided this claim before); 0.91 vs
    # 0.71 at 35 unpaired runs is not shown (Fisher p 0.06)
    below = claims["hifi.true-below-noop"]
    assert below.verdict == INCONCLUSIVE and below.numbers["G"]["a"]["runs"] == 35
    # 35 flights cannot show that two rates are equivalent within 0.15: the "~ NoOp" parts
    # are inconclusive however close the rates, and the claim with them
    about = claims["hifi.poor-low-obs-40"]
    assert about.verdict == INCONCLUSIVE and about.runs_needed > 35
    assert about.numbers["map-mdp completion ~ 40 %"]["verdict"] != NOT_REPRODUCED
    assert about.numbers["map-mdp completion ~ NoOp"]["verdict"] == INCONCLUSIVE
    # every CMA policy safe in every cell (a measured campaign's finding): the 40 % claim fails
    safe = {c.id: c.verdict for c in evaluate_hifi_claims(hifi_table(belief_completed=0,
                                                                     belief_safe=35))}
    assert safe["hifi.poor-low-obs-40"] == NOT_REPRODUCED


# -- the MDP claims on the paper's model ------------------------------------------------------

def test_mdp_claims_on_the_paper_model(paper_mdp, paper_policy, paper_config):
    from uascma.claims.ledger import OTHER_CLAIMS, MDPFacts
    from uascma.claims.mechanisms import explain

    facts = MDPFacts("paper", paper_config, paper_mdp, paper_policy)
    worked = OTHER_CLAIMS["mdp.worked-example"].evaluate(facts)
    assert worked.verdict == REPRODUCED and worked.numbers["q_gap"] > 0
    assert OTHER_CLAIMS["mdp.sensitivity-quadrants"].evaluate(facts).verdict == REPRODUCED
    lost = OTHER_CLAIMS["mdp.land-when-motor-lost"].evaluate(facts)
    # N|JF|MM0|G|RM1 and N|JF|MM0|M|RM1 give NoOp under paper.toml
    assert lost.verdict == NOT_REPRODUCED
    text, evidence = explain(lost, facts=facts, folder=None, stores={}, tables={})
    assert "N|JF|MM0|G|RM1" in text
    gap = evidence["N|JF|MM0|G|RM1"]["q_gap"]
    q = paper_policy.q_values[paper_policy.states.index("N|JF|MM0|G|RM1")]
    assert gap == pytest.approx(q[0] - q[3])  # Q(NoOp) - Q(LandPract), straight from the solver


def test_case_study_sequence():
    from uascma.claims.ledger import case_sequence

    doc = {"spall_time_s": 161.0, "jam_detected_s": 179.4, "exit_status": "landed", "safe": True,
           "actions": [[0.0, "NoOp"], [179.0, "NoOp"], [180.0, "LandPract"]]}
    assert case_sequence(doc).verdict == REPRODUCED
    early = dict(doc, actions=[[0.0, "NoOp"], [170.0, "LandPract"]])
    assert case_sequence(early).verdict == NOT_REPRODUCED
    assert case_sequence(None).verdict == INCONCLUSIVE


# -- the CLI on a folder of hand-made campaign stores ----------------------------------------

def _write_store(folder, simulator, table: CellTable, p_minmax=0.99):
    from uascma.campaign.store import ResultStore

    with ResultStore(folder) as store:
        store.set_meta({"spec": {"name": f"hand-{simulator}", "simulator": simulator}})
        for c in table:
            rows = []
            for i in range(c.runs):
                done, safe = i < c.completed, i < c.safe
                rows.append({"run": i, "policy": c.policy, "p_obs": c.p_obs,
                             "battery": c.battery, "status": "ok",
                             "completed_original": int(done), "landed_emergency": 0,
                             "terminated": 0, "failed": int(not safe), "safe": int(safe),
                             "no_failure": int(safe), "steps": 10,
                             "reward": c.reward_mean + (i % 2 - 0.5), "p_minmax": p_minmax,
                             "extra": {"exit_status": "completed"}})
            store.add_runs(f"{c.policy}|{c.p_obs}|{c.battery}", rows)


@pytest.fixture(scope="module")
def claims_folder(tmp_path_factory):
    base = tmp_path_factory.mktemp("claims")
    small = CellTable(c for c in paper_like_table(runs=40) if c.battery == "P")
    _write_store(base / "tmat", "tmat", small)
    _write_store(base / "hifi", "hifi", CellTable(c for c in hifi_table() if c.battery == "P"))
    return base


def test_claims_cli_json_lists_every_claim(claims_folder, capsys):
    from uascma.cli import main

    assert main(["claims", str(claims_folder), "--json", "--model", "hand"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["model"] == "hand" and len(doc["claims"]) >= 15
    for c in doc["claims"]:
        assert {"id", "section", "statement", "verdict", "numbers", "test", "fitted",
                "p_value", "power", "margins", "quotes"} <= set(c)
        assert c["verdict"] in ("reproduced", "not reproduced", "inconclusive")
        assert c["model"] == "hand"
        assert c["quotes"] and all(q["line"] > 0 and q["text"] for q in c["quotes"]), c["id"]
        if c["test"] == "tost" and "missing" not in c["numbers"]:
            tests = [v for v in _leaves(c["numbers"]) if v.get("test", "").startswith("TOST")]
            assert tests or "missing" in json.dumps(c["numbers"]), c["id"]
            assert all("power" in t and "runs_needed" in t and t["margin"] > 0
                       for t in tests), c["id"]
        if c["verdict"] == "not reproduced":
            assert c["mechanism"], c["id"]
    ids = {c["id"] for c in doc["claims"]}
    assert {"mdp.worked-example", "mdp.sensitivity-quadrants", "case.sequence",
            "tmat.pminmax-mean", "hifi.poor-low-obs-40"} <= ids
    by_id = {c["id"]: c for c in doc["claims"]}
    assert by_id["case.sequence"]["verdict"] == "inconclusive"  # no case study in the folder
    assert math.isclose(by_id["tmat.pminmax-mean"]["numbers"]["pooled"]["mean"], 0.99)


def _leaves(n):
    """Every test's numbers inside a claim's numbers."""
    if isinstance(n, dict):
        if "test" in n:
            yield n
        for v in n.values():
            yield from _leaves(v)


def test_claims_cli_writes_markdown_and_json(claims_folder, tmp_path, capsys):
    from uascma.cli import main

    assert main(["claims", str(claims_folder), "--write", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| `mdp.worked-example` |" in out
    assert json.loads((tmp_path / "claims-paper.json").read_text())["counts"]
    assert (tmp_path / "claims-paper.md").read_text().startswith("# Claims ledger")


def test_claims_cli_bad_folders_are_one_error(tmp_path, cli_error):
    cli_error(["claims", str(tmp_path / "nowhere")], "no such folder")
    (tmp_path / "empty").mkdir()
    cli_error(["claims", str(tmp_path / "empty")], "not a reproduce or campaign folder")
    from uascma.campaign.store import ResultStore

    with ResultStore(tmp_path / "norun" / "tmat") as store:
        store.set_meta({"spec": {"name": "x", "simulator": "tmat"}})
    cli_error(["claims", str(tmp_path / "norun")], "no finished runs")
    (tmp_path / "bad" / "hifi").mkdir(parents=True)
    (tmp_path / "bad" / "hifi" / "results.sqlite").write_text("not a database")
    cli_error(["claims", str(tmp_path / "bad")], "results.sqlite")


# -- the mechanisms name only their claim's cells ---------------------------------------------

def _write_world(folder, simulator, table: CellTable, terminate=lambda c, i: False) -> None:
    """A campaign store of the table's runs (the world's safe draw is the run's ``no_failure``);
    ``terminate(cell, i)``: run i of the cell ended by the Terminate action (no failure, not
    safe in the paper's reading)."""
    from uascma.campaign.store import ResultStore
    from uascma.readings import outcomes

    with ResultStore(folder) as store:
        store.set_meta({"spec": {"name": f"world-{simulator}", "simulator": simulator}})
        for c in table:
            o = c.outcomes
            rows = []
            for i in range(len(o)):
                term = bool(terminate(c, i)) and not o.completed[i] and bool(o.safe[i])
                rows.append({
                    "run": int(o.run[i]), "policy": c.policy, "p_obs": c.p_obs,
                    "battery": c.battery, "status": "ok",
                    "completed_original": int(o.completed[i]), "landed_emergency": 0,
                    "terminated": int(term), "failed": int(not o.safe[i]),
                    **{k: int(v) for k, v in outcomes(failed=not o.safe[i],
                                                      terminated=term).items()},
                    "steps": 10, "reward": float(o.reward[i]), "p_minmax": 0.99,
                    "extra": {"exit_status": "completed" if o.completed[i] else "failed"}})
            store.add_runs(f"{c.policy}|{c.p_obs}|{c.battery}", rows)


CELL_IN_TEXT = r"(true-mdp|obs-mdp|map-mdp|pomdp|noop) P_o ([0-9.]+) ([GMP])\b"


def test_a_mechanism_names_only_its_own_cells(tmp_path):
    import re

    from claims_world import hifi_world, tmat_world
    from uascma.claims.ledger import evaluate_folder
    from uascma.claims.mechanisms import cells_of

    hifi = hifi_world(runs=80)
    hifi.set(policy="noop", completion=0.05).set(policy="map-mdp", p_obs=1.0, safety=0.3)
    hifi.set(policy=("map-mdp", "pomdp"), p_obs=0.6, battery="P", completion=0.9, safety=0.95)
    tmat = tmat_world(runs=300).set(policy="pomdp", p_obs=0.8, completion=0.7)
    _write_world(tmp_path / "hifi", "hifi", hifi.table())
    _write_world(tmp_path / "tmat", "tmat", tmat.table())
    ledger = evaluate_folder(tmp_path)
    explained = [c for c in ledger.claims if c.mechanism]
    assert len(explained) >= 5
    for c in explained:
        allowed = cells_of(c.numbers, failing_only=False)
        pooled = {(pol, b) for pol, p, b in allowed if p < 0}
        for pol, p, b in re.findall(CELL_IN_TEXT, c.mechanism):
            cell = (pol, float(p), b)
            assert cell in allowed or (pol, b) in pooled, (c.id, cell, c.mechanism)


def test_every_campaign_claim_is_decided_under_both_safety_readings(tmp_path):
    from claims_world import hifi_world
    from uascma.claims.ledger import evaluate_folder

    # the Obs MDP terminates every flight it does not complete: safe without a failure, not
    # safe in the paper's reading ("terminate action avoided, landing successful")
    world = hifi_world(runs=400)
    _write_world(tmp_path / "hifi", "hifi", world.table(),
                 terminate=lambda c, i: c.policy == "obs-mdp")
    ledger = evaluate_folder(tmp_path)
    table = CellTable.from_campaign(tmp_path / "hifi")
    strict = table.under("safe").get("obs-mdp", 0.6, "G")
    loose = table.under("no_failure").get("obs-mdp", 0.6, "G")
    assert loose.safety.value > 0.95 and strict.safety.value < 0.05
    # a campaign's table is in the paper's reading as read: both columns are stored
    assert table.under("safe") is table and table.get("obs-mdp", 0.6, "G") == strict
    assert strict.no_failure == loose.no_failure == loose.safety_count
    claims = {c.id: c for c in ledger.claims}
    safest = claims["hifi.obs-safest-low-obs"]
    assert safest.reading == "safe" and safest.verdict == NOT_REPRODUCED
    assert safest.readings["no_failure"]["verdict"] == REPRODUCED
    # the other reading carries the numbers it was decided on (the headline's are the claim's)
    assert "numbers" not in safest.readings["safe"]
    other = safest.readings["no_failure"]["numbers"]
    assert other != safest.numbers and set(other) == set(safest.numbers)
    # and every claim says what it was decided on: the config and the campaign's settings
    assert safest.decided_on["hifi"]["campaign"] == ledger.meta["hifi"]["campaign"]
    assert {"landing", "observation_hold_s"} <= set(safest.decided_on["hifi"]["hifi"])
    assert all(c.decided_on and c.decided_on["config"] for c in ledger.claims)
    doc = ledger.as_json()
    assert doc["meta"]["safety_reading"]["quotes"][0]["line"] == 438
    assert doc["counts_by_reading"]["no_failure"] != doc["counts_by_reading"]["safe"]
    with pytest.raises(ValueError, match="unknown safety reading"):
        table.under("parachute")
    # the report draws the same two readings from the cells' summaries (another path to them)
    from uascma.campaign.store import open_existing
    from uascma.campaign.summary import cell_summaries
    from uascma.report.tmat import safety_in

    with open_existing(tmp_path / "hifi") as store:
        summaries = cell_summaries(store)
    for s in summaries:
        for reading in READINGS:
            cell = table.under(reading).get(s["policy"], s["p_obs"], s["battery"])
            assert safety_in(s, reading)[0] == pytest.approx(cell.safety.value)
            assert s[f"{reading}_rate"] == pytest.approx(cell.safety.value)
        assert s["safe_rate"] == pytest.approx(s["no_failure_rate"] - s["termination_rate"])


def test_fit_targets_are_fitted_not_reproduced_under_the_fitted_config(claims_folder):
    from uascma.claims.ledger import evaluate_folder
    from uascma.model.config import load_model_config

    targets = set(load_model_config("paper-fit").fit_targets)
    assert {"tmat.pminmax-mean", "mdp.worked-example"} <= targets
    fitted = evaluate_folder(claims_folder, config="paper-fit")
    marked = {c.id for c in fitted.claims if c.fitted}
    assert marked == targets & {c.id for c in fitted.claims}
    counts = fitted.counts()
    assert counts["fitted"] == len(marked)
    assert sum(counts.values()) == len(fitted.claims)
    assert "fitted (decided:" in fitted.markdown()
    free = [c for c in fitted.claims if not c.fitted]
    assert fitted.reproduced_fraction() == pytest.approx(
        sum(c.verdict == REPRODUCED for c in free) / len(free))
    # the paper's own config was fitted to nothing
    assert not any(c.fitted for c in evaluate_folder(claims_folder).claims)


def test_a_malformed_case_study_record_is_one_error_naming_it(tmp_path):
    from uascma.claims.ledger import read_case_study
    from uascma.errors import ModelFileError

    (tmp_path / "flight.json").write_text('{"jam_detected_s": 179.0}')
    (tmp_path / "seconds.csv").write_text("t_s,t_eod_s\n1,abc\n")
    with pytest.raises(ModelFileError, match=r"seconds\.csv"):
        read_case_study(tmp_path)
    (tmp_path / "flight.json").write_text("[1, 2]")
    with pytest.raises(ModelFileError, match=r"flight\.json"):
        read_case_study(tmp_path)
    assert read_case_study(tmp_path / "nowhere") is None
