"""The case study's criterion and its sequence's share in a campaign (uascma.cma.case_study,
uascma.campaign.case_study): synthetic flights and a synthetic store with known answers."""

from __future__ import annotations

import pytest

from uascma.campaign.case_study import load_case_spec, sequence_shares, shares_markdown
from uascma.campaign.store import ResultStore, cell_name
from uascma.cli import main
from uascma.cma.case_study import CRITERION_PARTS, CaseCriterion, sequence_at_jam
from uascma.errors import ConfigError
from uascma.model.states import ACTION_INDEX, STATE_INDEX

S, A = STATE_INDEX, ACTION_INDEX


def tr(*steps):
    """Transitions (s, a, s2, n) from (state, action, next state, n) names."""
    return [(S[s], A[a], S[s2], n) for s, a, s2, n in steps]


#: the paper's sequence: NoOp through the spall, the jam with RM0, LandPract, landed
PAPER = tr(("N|NF|MM1|G|RM1", "NoOp", "N|NF|MM1|G|RM1", 160),
           ("N|NF|MM1|G|RM1", "NoOp", "N|SF|MM1|G|RM1", 1),
           ("N|SF|MM1|G|RM1", "NoOp", "N|SF|MM1|G|RM1", 16),
           ("N|SF|MM1|G|RM1", "NoOp", "N|JF|MM0|G|RM0", 1),
           ("N|JF|MM0|G|RM0", "LandPract", "ELPract|JF|MM0|G|RM1", 1),
           ("ELPract|JF|MM0|G|RM1", "NoOp", "C", 1))
#: the jam with RM still positive for a second, then RM0 and LandPract (one second later)
LATE_RM0 = tr(("N|SF|MM1|G|RM1", "NoOp", "N|JF|MM0|G|RM1", 1),
              ("N|JF|MM0|G|RM1", "NoOp", "N|JF|MM0|G|RM0", 1),
              ("N|JF|MM0|G|RM0", "LandPract", "ELPract|JF|MM0|G|RM1", 1),
              ("ELPract|JF|MM0|G|RM1", "NoOp", "C", 1))
#: the prognosis turns MM0 before the jam: LandPract in SF
EARLY = tr(("N|SF|MM1|G|RM1", "NoOp", "N|SF|MM0|G|RM1", 1),
           ("N|SF|MM0|G|RM1", "LandPract", "ELPract|SF|MM1|G|RM1", 1),
           ("ELPract|SF|MM1|G|RM1", "NoOp", "ELPract|JF|MM0|G|RM1", 1),
           ("ELPract|JF|MM0|G|RM1", "NoOp", "C", 1))
#: the jam with RM > 0 all along: NoOp to the end (the MDP's N|JF|MM0|G|RM1)
FLY_ON = tr(("N|SF|MM1|G|RM1", "NoOp", "N|JF|MM0|G|RM1", 1),
            ("N|JF|MM0|G|RM1", "NoOp", "N|JF|MM0|G|RM1", 100),
            ("N|JF|MM0|G|RM1", "NoOp", "C", 1))


def test_sequence_at_jam_reads_the_order_from_first_contingency_and_counts():
    assert sequence_at_jam([180.0, "LandPract"], 179.05, PAPER, 3.0) == {
        "noop": True, "landpract": True, "rm0": True}
    assert sequence_at_jam([181.0, "LandPract"], 179.05, LATE_RM0, 3.0) == {
        "noop": True, "landpract": True, "rm0": True}
    # one second in N|JF|..|RM1 is more than a window of 0 s
    assert sequence_at_jam([181.0, "LandPract"], 179.05, LATE_RM0, 0.0) == {
        "noop": True, "landpract": False, "rm0": False}
    assert sequence_at_jam([170.0, "LandPract"], 179.05, EARLY, 3.0) == {
        "noop": False, "landpract": False, "rm0": False}
    assert sequence_at_jam(None, 179.05, FLY_ON, 3.0) == {
        "noop": True, "landpract": False, "rm0": False}
    assert sequence_at_jam([185.0, "LandASAP"], 179.05, PAPER, 3.0)["landpract"] is False
    assert sequence_at_jam(None, None, FLY_ON, 3.0) == {
        "noop": False, "landpract": False, "rm0": False}


def outcome(spall, jam, first, trans, exit_status="landed", safe=1, acts=None):
    return {"safe": safe, "transitions": trans,
            "extra": {"scenario": {"spall_time_s": spall}, "jam_detected_s": jam,
                      "first_contingency": first, "exit_status": exit_status,
                      "action_counts": acts or {"NoOp": 200, "LandPract": 1}}}


def test_the_criterion_judges_each_part_and_prints_them():
    c = CaseCriterion((156.0, 166.0), (174.0, 184.0), 3.0)
    lines = c.lines()
    assert len(lines) == len(CRITERION_PARTS)
    assert [ln.split(":")[0] for ln in lines] == list(CRITERION_PARTS)
    assert "156 s <= t <= 166 s" in lines[0] and "174 s <= t <= 184 s" in lines[1]
    assert all(c.evaluate(outcome(161.0, 179.05, [180.0, "LandPract"], PAPER)).values())
    got = c.evaluate(outcome(150.0, 190.2, [191.0, "LandPract"], PAPER))
    assert got == {"spall": False, "jam": False, "noop": True, "rm0": True, "landpract": True,
                   "landed": True}
    got = c.evaluate(outcome(161.0, 179.05, [170.0, "LandPract"], EARLY))
    assert not got["noop"] and not got["landpract"] and got["spall"] and got["jam"]
    got = c.evaluate(outcome(161.0, 179.05, [180.0, "LandPract"], PAPER,
                             acts={"NoOp": 100, "LandPract": 1, "LandASAP": 1}))
    assert got["landed"] is False  # landed, but on a LandASAP plan
    got = c.evaluate(outcome(161.0, 179.05, None, FLY_ON, exit_status="completed"))
    assert got["landed"] is False and got["rm0"] is False


def test_the_packaged_case_study_file():
    case = load_case_spec()
    assert case.policy == "true-mdp" and case.p_obs == 1.0 and case.battery == "G"
    assert case.spall and not case.low_voltage and case.full_charge
    assert case.campaign.name == "paper-hifi"
    assert case.criterion == CaseCriterion((156.0, 166.0), (174.0, 184.0), 3.0)


def test_a_bad_case_study_file_is_one_error(tmp_path):
    good = load_case_spec()
    text = open(good.path).read()
    bad = tmp_path / "case.toml"
    bad.write_text(text.replace('battery = "G"', 'battery = "X"'))
    with pytest.raises(ConfigError, match="battery"):
        load_case_spec(bad)
    bad.write_text(text.replace("spall_s = [156.0, 166.0]", "spall_s = [166.0, 156.0]"))
    with pytest.raises(ConfigError, match="min > max"):
        load_case_spec(bad)
    assert main(["case-study", "--search", "1", "--spec", str(bad)]) == 2


def synthetic_store(folder):
    """Two policies' spall-then-jam flights with known sequences, plus flights that are not."""
    def row(run, policy, p_obs, spall, jam, first, trans, status="landed"):
        return {"run": run, "policy": policy, "p_obs": p_obs, "battery": "G", "status": "ok",
                "completed_original": int(status == "completed"),
                "landed_emergency": int(status == "landed"), "terminated": 0, "failed": 0,
                "safe": 1, "steps": 200, "reward": 0.0, "p_minmax": 1.0, "error": None,
                "transitions": trans,
                "extra": {"scenario": {"spall_time_s": spall}, "jam_detected_s": jam,
                          "first_contingency": first, "exit_status": status}}
    mdp = [row(0, "true-mdp", 1.0, 161.0, 179.05, [180.0, "LandPract"], PAPER),
           row(1, "true-mdp", 1.0, 150.0, 180.1, [182.0, "LandPract"], LATE_RM0),
           row(2, "true-mdp", 1.0, 140.0, 179.05, [170.0, "LandPract"], EARLY),
           row(3, "true-mdp", 1.0, 120.0, 200.0, None, FLY_ON, "completed"),
           row(4, "true-mdp", 1.0, 120.0, None, None, FLY_ON[:1], "completed"),  # no jam
           row(5, "true-mdp", 1.0, None, None, None, [], "completed")]  # no spall
    early = [row(0, "obs-mdp", 0.6, 100.0, None, [30.0, "LandPract"], [])]  # landed: no jam
    noop = [row(0, "noop", 1.0, 161.0, 179.05, None, FLY_ON, "completed"),
            row(1, "noop", 1.0, 150.0, 180.1, None, LATE_RM0[:2], "failed-battery")]
    with ResultStore(folder) as store:
        store.add_runs(cell_name("true-mdp", 1.0, "G"), mdp)
        store.add_runs(cell_name("noop", 1.0, "G"), noop)
        store.add_runs(cell_name("obs-mdp", 0.6, "G"), early)


def test_the_shares_of_a_synthetic_store(tmp_path, capsys):
    synthetic_store(tmp_path / "c")
    rows = sequence_shares(tmp_path / "c", within_s=3.0)
    got = {r.policy: (r.flights, r.noop, r.landpract, r.rm0, r.rm0_landpract) for r in rows}
    assert got == {"true-mdp": (4, 3, 2, 2, 2), "noop": (2, 2, 0, 1, 0),
                   "obs-mdp": (0, 0, 0, 0, 0)}
    assert [r.policy for r in rows] == ["true-mdp", "obs-mdp", "noop"]
    table = shares_markdown(rows)
    assert "| true-mdp | 1 | all | 4 | 3/4 = 0.75" in table
    assert main(["case-study", "--shares", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "2/4 = 0.50" in out and "| noop | 1 | all | 2 |" in out
    assert "| obs-mdp | 0.6 | all | 0 | - |" in out
    assert main(["case-study", "--shares", str(tmp_path / "nothing")]) == 2
    assert "uascma: error:" in capsys.readouterr().err


def test_case_study_options_that_do_not_go_together(capsys):
    assert main(["case-study", "--search", "2", "--shares", "x"]) == 2
    assert main(["case-study", "--case", "constructed", "--seed", "3"]) == 2
    assert main(["case-study"]) == 2  # a flight needs --out
    err = capsys.readouterr().err
    assert err.count("uascma: error:") == 3
