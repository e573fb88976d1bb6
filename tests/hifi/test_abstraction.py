"""The 1 Hz abstraction to the MDP state and the observations drawn from the POMDP's model."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats

from uascma.cma.abstraction import (
    ABSTRACT_COLUMNS,
    AbstractionLog,
    ObservationSampler,
    abstract_state,
    attach_abstraction,
    flight_status_of_plan,
    margin_level,
    record_end,
    terminal_state,
)
from uascma.hifi.config import load_config
from uascma.hifi.diagnosis.faults import FaultMonitor, FaultPlan, load_fault_config
from uascma.hifi.vehicle.battery import Battery
from uascma.hifi.vehicle.flight import FlightSim
from uascma.hifi.vehicle.trajectory import time_parametrize
from uascma.hifi.vehicle.wind import generate_wind
from uascma.model.pomdp import OBSERVATION_NAMES, observation_matrix
from uascma.model.states import STATE_INDEX
from uascma.streams import named

#: compared across code paths that may compute on different CPU code (docs/reproducibility.md)
pytestmark = pytest.mark.cross_cpu


def test_discretisation_is_the_papers():
    assert margin_level(-1e-9, "MM") == "MM0"
    assert margin_level(0.0, "MM") == "MM1"
    assert margin_level(0.999, "RM") == "RM1"
    assert margin_level(float("-inf"), "MM") == "MM0"
    assert margin_level(1.0, "RM") == "RM1"  # t_FlightTime = 0 at a plan's end: enough margin
    assert abstract_state("N", "SF", -0.5, "M", 0.3) == "N|SF|MM0|M|RM1"
    assert flight_status_of_plan("delivery") == "N"
    assert flight_status_of_plan("land_asap") == "ELASAP"
    assert flight_status_of_plan("LandPract") == "ELPract"
    assert [terminal_state(s) for s in ("completed", "landed", "terminated", "failed-battery",
                                        "collision")] == ["C", "C", "T", "FL", "FL"]


@pytest.mark.parametrize("p_obs", [1.0, 0.8, 0.6])
def test_sampled_observations_follow_the_pomdp_model(p_obs):
    sampler = ObservationSampler(p_obs, np.random.default_rng(7))
    assert sampler.matrix is not None
    assert np.array_equal(sampler.matrix, observation_matrix(p_obs))  # the one implementation
    o = observation_matrix(p_obs)
    for state in ("N|NF|MM1|G|RM1", "N|SF|MM0|P|RM0", "ELPract|JF|MM0|M|RM1", "C"):
        n = 4000
        idx = {name: i for i, name in enumerate(OBSERVATION_NAMES)}
        counts = np.bincount([idx[sampler.draw(state)] for _ in range(n)], minlength=18)
        expected = n * o[STATE_INDEX[state]]
        support = expected > 0
        assert counts[~support].sum() == 0
        if support.sum() > 1:
            assert stats.chisquare(counts[support], expected[support]).pvalue > 1e-3


def test_a_draw_is_the_inverse_cdf_of_its_uniform():
    """Each draw is the first observation whose cumulative probability exceeds the stream's
    uniform times the row total (``searchsorted(side="right")`` on the cumulative row): the same
    observations, uniform for uniform, as an array search on a twin stream."""
    sampler = ObservationSampler(0.7, np.random.default_rng(21))
    twin = np.random.default_rng(21)
    cum = np.cumsum(observation_matrix(0.7), axis=1)
    states = list(STATE_INDEX)
    for k in range(3000):
        s = states[k % len(states)]
        row = cum[STATE_INDEX[s]]
        j = int(np.searchsorted(row, twin.random() * row[-1], side="right"))
        assert sampler.draw(s) == OBSERVATION_NAMES[min(j, len(OBSERVATION_NAMES) - 1)]


def _spall_flight(p_obs: float, seed: int = 5, battery: str = "G", source=None):
    """A short seeded flight whose rotor 1 spalls at 10 s, the abstraction attached (with
    ``source`` for its observations if given); (record, monitor, summary)."""
    hc = load_config().with_overrides(battery=battery)
    fc = load_fault_config()
    pl = hc.planner
    plan = time_parametrize(np.array([[0, 0, 1.0], [0, 0, 30.0], [400, 200, 30.0],
                                      [400, 200, 1.0]]), pl.cruise_speed_m_s, pl.climb_speed_m_s,
                            pl.descent_speed_m_s, pl.accel_m_s2, pl.lateral_accel_m_s2)
    wind = generate_wind(hc.wind, plan.duration_s + 70, hc.wind_sample_dt_s,
                         np.random.default_rng(seed))
    mon = FaultMonitor(fc, FaultPlan(spall_rotor=1, spall_onset_s=10.0), battery, p_obs,
                       seed=seed)
    attach_abstraction(mon, source=source)
    sim = FlightSim(hc.airframe, Battery(list(hc.packs)), plan, wind_m_s=wind,
                    wind_dt_s=hc.wind_sample_dt_s, wind_mean_m_s=hc.wind.mean_m_s,
                    settings=hc.settings, gains=hc.gains, hooks=[mon])
    rec = sim.run()
    extra = mon.finish(rec)
    return rec, mon, extra


@pytest.fixture(scope="module")
def spall_flight():
    return _spall_flight(0.7)


def test_spall_flight_goes_nf_sf_jf_with_margins(spall_flight):
    rec, mon, extra = spall_flight
    log = mon.observer.log
    mh = [m for m in log.column("MH") if m]
    # NF -> SF -> JF in this order, each at least once
    firsts = [mh.index(v) for v in ("NF", "SF", "JF")]
    assert firsts == sorted(firsts) and mh[-1] == "JF"
    assert extra["spall_time_s"] == 10.0 and extra["detected_rotor"] == 2
    assert extra["jam_time_s"] is not None
    assert 0.0 <= extra["jam_detected_s"] - extra["jam_time_s"] <= 1.0
    rows = [r for r in log.rows if r[4]]
    for r in rows:
        _t, state, _obs, fs, mhv, mm_lvl, bh, rm_lvl, mm, rm, t_rul, t_eod, t_rem = r
        assert mm_lvl == ("MM0" if mm < 0 else "MM1") and rm_lvl == ("RM0" if rm < 0 else "RM1")
        assert state == f"{fs}|{mhv}|{mm_lvl}|{bh}|{rm_lvl}"
        assert rm == pytest.approx(1.0 - t_rem / t_eod) if math.isfinite(rm) else True
        if mhv == "NF":
            assert mm_lvl == "MM1" and 0.9 <= mm < 1.0
        if mhv == "JF":
            assert mm_lvl == "MM0" and t_rul == 0.0
    # during the spall, t_RUL shrinks every second and MM with it
    sf = [r for r in rows if r[4] == "SF"]
    ruls = [r[10] for r in sf]
    assert all(a > b for a, b in itertools.pairwise(ruls))
    assert all(a[8] >= b[8] for a, b in itertools.pairwise(sf))
    # the terminal row
    assert log.rows[-1][1] == "C" and rec.exit_status.value == "completed"


def test_reconfiguration_raises_motor_currents(spall_flight):
    _rec, mon, extra = spall_flight
    cur = np.asarray(mon.motor_current_log)
    t = cur[:, 0]
    before = cur[(t > extra["jam_time_s"] - 6) & (t < extra["jam_time_s"] - 1), 1:]
    after = cur[(t > extra["jam_detected_s"] + 2) & (t < extra["jam_detected_s"] + 7), 1:]
    k = extra["detected_rotor"] - 1
    working = [i for i in range(6) if i not in (k, (k + 3) % 6)]
    assert after[:, working].mean() > 1.3 * before[:, working].mean()
    assert np.allclose(after[:, [k, (k + 3) % 6]], 0.0)
    sec = np.asarray(mon.second_log)
    eod = sec[:, 5]
    i_jam = np.searchsorted(sec[:, 0], extra["jam_detected_s"])
    assert eod[i_jam + 2] < eod[i_jam - 2] - 30.0  # the EOD drops after the reconfiguration


def test_logged_observations_match_the_model_statistically():
    """Many seconds of logged (state, observation) pairs against P(o | s') (Pearson test of the
    pooled counts, and binomial tests of the RM and motor parts)."""
    p_obs = 0.7
    o = observation_matrix(p_obs)
    idx = {name: i for i, name in enumerate(OBSERVATION_NAMES)}
    counts = np.zeros(18)
    expected = np.zeros(18)
    rm_right = rm_n = 0
    for seed in range(4):
        _, mon, _ = _spall_flight(p_obs, seed=seed)
        for r in mon.observer.log.rows:
            s, ob = r[1], r[2]
            counts[idx[ob]] += 1
            expected += o[STATE_INDEX[s]]
            assert o[STATE_INDEX[s], idx[ob]] > 0.0
            if r[4]:
                rm_n += 1
                rm_right += ob.split("|")[2] == r[7]
    keep = expected > 0.5
    assert counts.sum() > 300
    assert stats.chisquare(counts[keep], expected[keep] * counts[keep].sum()
                           / expected[keep].sum()).pvalue > 1e-3
    assert stats.binomtest(rm_right, rm_n, p_obs).pvalue > 1e-3


def test_logs_write(tmp_path, spall_flight):
    _, mon, _ = spall_flight
    paths = mon.save(tmp_path)
    assert [p.name for p in paths] == ["faults_1hz.csv", "imm.csv", "abstract.csv"]
    head = paths[2].read_text().splitlines()[0]
    assert head.startswith("t_s,state,observation")
    assert "motor_current_6_a" in paths[0].read_text().splitlines()[0]
    assert "p_rotor_6_out" in paths[1].read_text().splitlines()[0]


def test_record_end_emits_terminal_observation():
    log = AbstractionLog()
    s = record_end(log, ObservationSampler(0.6, np.random.default_rng(0)), 12.0, "terminated")
    assert s == "T" and log.rows[0][2] in OBSERVATION_NAMES


def test_fly_with_faults_arguments_are_checked():
    from uascma.errors import UascmaError
    from uascma.hifi.fault_flights import fly_with_faults

    for kw, msg in (({"spall_time_s": 10.0, "spall_rotor": 7}, "numbered 1 to 6"),
                    ({"spall_rotor": 2}, "needs --spall-time"),
                    ({"spall_time_s": 10.0, "random_faults": True}, "not both"),
                    ({"battery_fade": "half"}, "none, power"),
                    ({"battery_fade": "power", "battery": "M"}, "not both"),
                    ({"p_obs": 1.5}, r"outside \(0\.5, 1\]")):
        with pytest.raises(UascmaError, match=msg):
            fly_with_faults(**kw)


def test_fly_with_faults_case_study(tmp_path):
    """The paper's case study on the default delivery: spall at 161 s on rotor 2, jam ~18 s
    later, IMM declaration within 1 s, the JSON keys and the --out files."""
    from uascma.hifi.fault_flights import fly_with_faults

    rec, _ = fly_with_faults(spall_time_s=161.0, spall_rotor=2, battery_fade="capacity",
                             p_obs=0.9, out_dir=tmp_path,
                             setup=lambda sim, mon, mission: attach_abstraction(mon))
    s = rec.summary()
    assert s["spall_time_s"] == 161.0 and s["battery_health"] == "M"
    assert 175.0 < s["jam_time_s"] < 185.0
    assert s["detected_rotor"] == 2 and 0.0 <= s["jam_detected_s"] - s["jam_time_s"] <= 1.0
    for name in ("faults_1hz.csv", "imm.csv", "abstract.csv", "flight.json"):
        assert (tmp_path / name).exists()
    assert not list(tmp_path.glob("*.png"))  # figures are drawn above hifi (uascma.report)


def test_same_seed_same_fault_flight():
    a = _spall_flight(0.7, seed=9)[1]
    b = _spall_flight(0.7, seed=9)[1]
    assert repr(a.observer.log.rows) == repr(b.observer.log.rows)  # NaN-safe
    assert np.array_equal(np.asarray(a.imm_log), np.asarray(b.imm_log))


def test_cli_fly_with_a_spall(tmp_path, capsys):
    import json

    from uascma.cli import main

    out = tmp_path / "run"
    assert main(["fly", "--seed", "0", "--spall-time", "161", "--spall-rotor", "2",
                 "--battery-fade", "both", "--p-obs", "0.8", "--json", "--out", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["spall_time_s"] == 161.0 and doc["detected_rotor"] == 2
    assert 0.0 <= doc["jam_detected_s"] - doc["jam_time_s"] <= 1.0
    ab = (out / "abstract.csv").read_text().splitlines()
    assert ab[0].startswith("t_s,state,observation")
    assert any("|JF|" in line and "|P|" in line for line in ab[1:])
    for name in ("faults_1hz.csv", "imm.csv", "faults.png"):
        assert (out / name).stat().st_size > 0


@pytest.mark.parametrize(("args", "needle"), [
    (["--spall-time", "100", "--spall-rotor", "0"], "numbered 1 to 6"),
    (["--battery-fade", "half"], "--battery-fade must be one of"),
    (["--battery-fade", "power", "--battery", "M"], "not both"),
    (["--spall-time", "100", "--random-faults"], "not both"),
    (["--p-obs", "2"], "--p-obs 2.0"),
])
def test_cli_fly_bad_fault_flags_exit_2(args, needle, capsys):
    from uascma.cli import main

    assert main(["fly", "--seed", "0", *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_abstract_csv_columns_are_the_records_fields(tmp_path, spall_flight):
    """The row record's fields are the CSV's columns, in the order ``abstract.csv`` had."""
    _, mon, _ = spall_flight
    expected = ("t_s", "state", "observation", "FS", "MH", "MM", "BH", "RM", "motor_margin",
                "reachability_margin", "t_rul_s", "t_eod_s", "t_flight_remaining_s")
    assert ABSTRACT_COLUMNS == expected
    mon.observer.save(tmp_path)
    lines = (tmp_path / "abstract.csv").read_text().splitlines()
    assert lines[0] == ",".join(expected) and len(lines) == len(mon.observer.log.rows) + 1
    first = mon.observer.log.rows[0]
    assert lines[1].split(",")[:3] == [f"{first.t_s:.6g}", first.state, first.observation]
    assert lines[-1].split(",")[3:8] == ["", "", "", "", ""]  # the terminal row
    assert mon.observer.log.rows[-1].terminal and not first.terminal


def test_observations_are_drawn_on_the_monitors_observation_stream(spall_flight):
    """The observer's draws are those of P(o | s') on the monitor's named stream
    ``observations``, one draw per row."""
    _, mon, _ = spall_flight
    rows = mon.observer.log.rows
    again = ObservationSampler(0.7, named(5, "observations").generator())
    assert [again.draw(r.state) for r in rows] == [r.observation for r in rows]


class _Perfect:
    """An observation source that reads the state exactly (the P_o = 1 observation)."""

    def __init__(self) -> None:
        self.epochs = []
        self.o = observation_matrix(1.0)

    def draw(self, state, epoch=None):
        self.epochs.append(epoch)
        return OBSERVATION_NAMES[int(np.argmax(self.o[STATE_INDEX[state]]))]


def test_a_second_observation_source_plugs_in_and_changes_no_physics(spall_flight):
    """Another source at the seam: the states are the same, the observations its own, each
    draw got the epoch's physics, and the flight's physics are those of the default source."""
    _, ref, _ = spall_flight
    src = _Perfect()
    _, mon, _ = _spall_flight(0.7, source=src)
    ab = mon.observer
    with pytest.raises(ValueError, match="observer already"):
        attach_abstraction(mon)
    assert [r.state for r in ab.log.rows] == [r.state for r in ref.observer.log.rows]
    o1 = observation_matrix(1.0)
    assert all(o1[STATE_INDEX[r.state], OBSERVATION_NAMES.index(r.observation)] == 1.0
               for r in ab.log.rows if not r.terminal)
    assert [e.t_s for e in src.epochs[:-1]] == [r.t_s for r in ab.log.rows[:-1]]
    assert src.epochs[-1] is None  # the end state
    assert np.array_equal(np.asarray(mon.imm_log), np.asarray(ref.imm_log))
    assert np.array_equal(np.asarray(mon.second_log), np.asarray(ref.second_log))


def test_the_simulator_imports_no_decision_layer():
    """hifi's fault layer, flown without an observer, loads neither cma nor the model."""
    import subprocess
    import sys

    code = ("import sys\n"
            "import uascma.hifi.diagnosis.faults, uascma.hifi.diagnosis.loop\n"
            "bad = [m for m in sys.modules if m.startswith(('uascma.cma', 'uascma.model', "
            "'uascma.policies', 'uascma.pomdp'))]\n"
            "print(bad)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"
