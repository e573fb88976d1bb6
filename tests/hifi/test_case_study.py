"""The paper's CMA case study: the seeded draw (uascma.campaign.case_study) and the case built by
hand (uascma.cma.case_study), and ``uascma case-study``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uascma.campaign.case_study import load_case_spec, run_drawn_case
from uascma.cli import main
from uascma.cma.case_study import CASE, CRITERION_PARTS, run_case_study
from uascma.report.case_study import write_case_figures

FIGURES = ("eod_remaining_time.png", "motor_currents.png", "cma_actions.png", "flight_3d.png",
           "map_landing_sites.png", "footprint_cone.png")


@pytest.fixture(scope="session")
def cma_cache(tmp_path_factory):
    return tmp_path_factory.getbasetemp() / "cma_cache"


def _flown(tmp_path_factory, cma_cache, name, run):
    """Fly a case with ``run`` into a new folder, draw its figures; the folder, its
    flight.json, the record and the executive."""
    out = tmp_path_factory.mktemp(name)
    rec, mon, ex, mission = run(out, cache_dir=cma_cache)
    write_case_figures(rec, mon, ex, mission, out)
    return out, json.loads((out / "flight.json").read_text()), rec, ex


@pytest.fixture(scope="module")
def case(tmp_path_factory, cma_cache):
    return _flown(tmp_path_factory, cma_cache, "case_study", run_case_study)


def test_case_study_json_shows_the_papers_sequence(case):
    out, doc, rec, ex = case
    # spall at 161 s on rotor 2, jam at 179 s, detected by the IMM within 1 s, the right rotor
    assert doc["spall_time_s"] == pytest.approx(161.0)
    assert doc["jam_time_s"] == pytest.approx(179.0)
    assert 0.0 < doc["jam_detected_s"] - doc["jam_time_s"] <= 1.0
    assert doc["detected_rotor"] == CASE["spall_rotor"]
    events = [e for _, e in doc["events"]]
    assert any("off: [2, 5]" in e for e in events)  # quadrotor reconfiguration
    # NoOp until the jam is declared (through the spall), then LandPract
    acts = doc["actions"]
    first = next(a for a in acts if a[1] != "NoOp")
    assert first[1] == "LandPract"
    assert doc["jam_detected_s"] < first[0] <= doc["jam_detected_s"] + 2.0
    assert all(a[1] == "NoOp" for a in acts if a[0] < first[0])
    assert any(a[1] == "NoOp" for a in acts if doc["spall_time_s"] <= a[0] < first[0])
    # ... because the EOD fell below the remaining flight time with the jam (RM0)
    d = next(x for x in ex.decisions if x.t_s == first[0])
    assert d.state == "N|JF|MM0|G|RM0"
    spall = [x for x in ex.decisions if doc["spall_time_s"] <= x.t_s < doc["jam_time_s"]]
    assert spall and all(x.state == "N|SF|MM1|G|RM1" for x in spall)
    t = rec.second("t_s")
    rm = rec.second("reachability_margin")
    assert rm[(t > 170) & (t < 179)].min() > 0.0
    assert rm[(t > 179.5) & (t <= first[0])].max() < 0.0
    cur = rec.second("current_a")
    assert cur[(t > 181) & (t < 185)].mean() > 1.1 * cur[(t > 170) & (t < 178)].mean()
    # the stored trajectory from the nearest checkpoint ahead, and a safe landing on its site
    site = doc["landing_site"]
    assert site["action"] == "LandPract" and site["how"].startswith("stored trajectory")
    db = ex.landing.database
    pos = rec.log[np.searchsorted(rec.log[:, 0], first[0]), 1:4]
    ahead = [c for c in db.checkpoints if c.plan_time_s >= first[0]]
    nearest = min(ahead, key=lambda c: np.linalg.norm(c.position_m - pos))
    assert site["checkpoint"] == nearest.index
    assert site["planned_rm"] > 0.0
    assert doc["exit_status"] == "landed"
    assert doc["safe"] is True and doc["original_plan_completed"] is False
    assert site["touchdown_error_m"] < 2.0
    assert abs(rec.log[-1, 3] - (site["altitude_m"] + 1.0)) < 1.5  # on the roof pad
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000


def test_without_the_cma_the_same_flight_runs_out_of_battery(cma_cache):
    rec, _, ex, _ = run_case_study(None, cache_dir=cma_cache, policy="noop")
    assert {d.executed for d in ex.decisions} == {"NoOp"}
    assert rec.exit_status.value == "failed-battery"
    assert rec.extra["safe"] is False


def test_case_study_command(tmp_path, cma_cache, monkeypatch, capsys):
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(cma_cache))
    assert main(["case-study", "--case", "constructed", "--out", str(tmp_path),
                 "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert "LandPract" in out and "landed" in out and "constructed" in out
    doc = json.loads((tmp_path / "flight.json").read_text())
    assert doc["case_study"]["jam_time_s"] == 179.0
    assert not list(tmp_path.glob("*.png"))  # the flight writes data; figures are drawn after
    assert main(["case-study", "--out", str(tmp_path), "--policy", "nope"]) == 2


@pytest.fixture(scope="module")
def drawn(tmp_path_factory, cma_cache):
    return _flown(tmp_path_factory, cma_cache, "drawn_case", run_drawn_case)


def test_the_drawn_case_meets_its_criterion(drawn):
    out, doc, rec, ex = drawn
    case = load_case_spec()
    cs = doc["case_study"]
    assert cs["case"] == "drawn" and cs["seed"] == case.seed
    assert cs["criterion"] == case.criterion.lines()
    assert cs["criterion_met"] == {p: True for p in CRITERION_PARTS}
    # checked here again on the flight itself, not on the criterion's reading of it
    lo, hi = case.criterion.spall_s
    assert lo <= doc["spall_time_s"] <= hi
    lo, hi = case.criterion.jam_detected_s
    assert lo <= doc["jam_detected_s"] <= hi
    first = next(d for d in ex.decisions if d.executed != "NoOp")
    assert first.executed == "LandPract" and first.state.startswith("N|JF|")
    assert first.state.endswith("|RM0")
    assert doc["jam_detected_s"] <= first.t_s <= doc["jam_detected_s"] + 3.0
    spalled = [d for d in ex.decisions if doc["spall_time_s"] <= d.t_s < doc["jam_detected_s"]]
    assert spalled and all(d.state.startswith("N|SF|") and d.executed == "NoOp"
                           for d in spalled)
    assert doc["exit_status"] == "landed" and doc["safe"] is True
    assert doc["landing_site"]["action"] == "LandPract"
    assert doc["case_study"]["scenario"]["plan"] == rec.extra["case_study"]["scenario"]["plan"]
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000


def _sequence(ex):
    return [(d.t_s, d.state, d.observation, d.executed) for d in ex.decisions]


def test_the_drawn_case_is_reproducible_and_both_paths_agree(drawn, cma_cache):
    _, _, rec, ex = drawn
    again, _, ex2, _ = run_drawn_case(None, cache_dir=cma_cache)
    assert _sequence(ex2) == _sequence(ex)
    assert again.events == rec.events and again.flight_time_s == rec.flight_time_s
    ref, _, ex3, _ = run_drawn_case(None, cache_dir=cma_cache, monitor_as_hook=True)
    assert _sequence(ex3) == _sequence(ex)
    assert ref.exit_status == rec.exit_status
    assert ref.extra["jam_detected_s"] == rec.extra["jam_detected_s"]
    assert abs(ref.flight_time_s - rec.flight_time_s) < 0.5


def test_the_search_finds_the_documented_seed(tmp_path, cma_cache, monkeypatch, capsys):
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(cma_cache))
    seed = load_case_spec().seed
    assert main(["case-study", "--search", "2", "--start", str(seed - 1), "--out",
                 str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for line in load_case_spec().criterion.lines():
        assert line in out
    assert f"first seed meeting all: {seed}" in out
    doc = json.loads((tmp_path / "search.json").read_text())
    assert doc["first"] == seed and doc["counts"]["scanned"] == 2
    assert doc["counts"]["all"] == 1
    assert [r["seed"] for r in doc["results"]] == [seed - 1, seed]
    assert doc["results"][1]["parts"] == {p: True for p in CRITERION_PARTS}


def test_the_drawn_case_command(tmp_path, cma_cache, monkeypatch, capsys):
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(cma_cache))
    assert main(["case-study", "--out", str(tmp_path), "--no-figures"]) == 0
    out = capsys.readouterr().out
    seed = load_case_spec().seed
    assert f"seed {seed} of " in out and "LandPract" in out and "landed" in out
    assert "NOT met" not in out
    assert json.loads((tmp_path / "flight.json").read_text())["case_study"]["seed"] == seed
