"""The random spall process (``[spall] process = "random"``, docs/faults.md): the bearing draw,
its calibration to the paper's P(JF | SF), the prognosis that knows only the population, the
deterministic process unchanged, and the config keys.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from uascma.campaign.spec import load_spec
from uascma.cli import main
from uascma.cma.scenarios import ScenarioDistribution, draw_scenario
from uascma.configio import packaged_config_path
from uascma.errors import ConfigError
from uascma.hifi.config import load_config
from uascma.hifi.diagnosis import prognosis as PG
from uascma.hifi.diagnosis.faults import (
    BearingDraw,
    FaultMonitor,
    FaultPlan,
    default_fault_config_path,
    draw_bearing,
    hover_rotor_load,
    load_fault_config,
    motor_bearing,
    prognosis_bearing,
    spall_to_jam_s,
    with_spall_process,
)
from uascma.hifi.fault_flights import fly_with_faults, prepare_fault_flight
from uascma.hifi.mission import flight_stream
from uascma.hifi.vehicle.motor import BearingSpallModel
from uascma.streams import named

#: the paper's Table 2, P(JF | SF) per second: a mean spall-to-jam time of 356 s
PAPER_MEAN_S = 1.0 / 0.002809


@pytest.fixture(scope="module")
def fc():
    return with_spall_process(load_fault_config(), "random")


@pytest.fixture(scope="module")
def hover():
    return hover_rotor_load(load_config().airframe)


def _monitor(fc, seed, **kw):
    return FaultMonitor(fc, FaultPlan(2, 100.0), seed=seed, **kw)


def test_the_bearing_is_a_function_of_the_flight_seed_only(fc):
    ss = flight_stream(7, "monitor")  # as prepare_fault_flight seeds the monitor
    state = np.random.get_state()  # noqa: NPY002 - the global generator is not the source
    try:
        np.random.seed(1)  # noqa: NPY002 - reseeded on purpose, restored below
        a = _monitor(fc, ss).bearing_draw
        np.random.seed(2)  # noqa: NPY002
        b = _monitor(fc, flight_stream(7, "monitor")).bearing_draw
    finally:
        np.random.set_state(state)  # noqa: NPY002
    assert a == b and a is not None
    # nor does the observation mode (its estimators take one more named stream) move it
    assert _monitor(fc, flight_stream(7, "monitor"),
                    observation="estimated").bearing_draw == a
    assert len({_monitor(fc, s).bearing_draw for s in range(50)}) == 50  # other seeds, others
    # the draw takes no number of the monitor's other streams: the sensor and observation
    # streams are those of the deterministic process
    det = _monitor(load_fault_config(), flight_stream(7, "monitor"))
    ran = _monitor(fc, flight_stream(7, "monitor"))
    assert det.bearing_draw is None
    assert det.observation_seed == ran.observation_seed
    assert det._rng_sensor.random() == ran._rng_sensor.random()


def test_a_campaign_run_gives_every_policy_the_same_bearing(fc):
    """The run's stream draws the scenario, whose seed seeds the flight: the same run, the
    same bearing (common random numbers); other runs, other bearings."""
    def bearing_of_run(run: int):
        while True:
            sc = draw_scenario(ScenarioDistribution(spall_probability=1.0), "G",
                               named(2023, "campaign", "run", run), plan_duration_s=337.0,
                               n_rotors=6, fault_config=fc)
            seed = flight_stream(sc.seed, "monitor")  # prepare_fault_flight's
            return FaultMonitor(fc, FaultPlan(sc.spall_rotor - 1, sc.spall_time_s),
                                seed=seed).bearing_draw

    assert bearing_of_run(4) == bearing_of_run(4)
    assert len({bearing_of_run(r) for r in range(20)}) == 20


def test_draw_follows_the_configured_distributions(fc):
    from scipy import stats

    rng = np.random.default_rng(11)
    d = [draw_bearing(fc, rng) for _ in range(3000)]
    lnc = np.log([b.paris_c for b in d])
    size = np.array([b.seizure_spall_m for b in d])
    assert stats.kstest(lnc, "norm", args=(math.log(fc.spall.random_paris_c_median),
                                           fc.bearing.paris_c_log_sigma)).pvalue > 1e-3
    a0 = fc.bearing.initial_spall_m
    assert np.all(size > a0)
    scale = (fc.spall.seizure_median_spall_m - a0) / math.log(2.0) ** (
        1.0 / fc.spall.seizure_weibull_shape)
    assert stats.kstest(size - a0, "weibull_min", args=(fc.spall.seizure_weibull_shape, 0.0,
                                                         scale)).pvalue > 1e-3


def _mean_check(fc, hover, n=4000, seed=2023):
    """Mean spall-to-jam time at hover of ``n`` drawn bearings and its standard error."""
    rng = np.random.default_rng(seed)
    t = np.array([spall_to_jam_s(fc, draw_bearing(fc, rng), *hover) for _ in range(n)])
    return t, t.mean(), t.std(ddof=1) / math.sqrt(n)


def test_mean_spall_to_jam_time_is_the_papers_rate(fc, hover):
    """At the calibrated numbers the mean of 4000 draws (seed 2023) lies within 3 standard
    errors (about 10 s, 3 %) of 1/0.002809 = 356 s; a median C 10 % off fails the same check."""
    t, mean, se = _mean_check(fc, hover)
    assert abs(mean - PAPER_MEAN_S) < 3.0 * se, (mean, se)
    assert 2.0 < se < 5.0  # the tolerance is the stated one
    off = dataclasses.replace(fc, spall=dataclasses.replace(
        fc.spall, random_paris_c_median=fc.spall.random_paris_c_median * 1.1))
    _, mean_off, se_off = _mean_check(off, hover)
    assert abs(mean_off - PAPER_MEAN_S) > 3.0 * se_off
    # the case study's 18 s (161 s -> 179 s) is a plausible draw: between the 1 % and 5 %
    # quantiles (measured 2.2 % over 20000 draws)
    assert 0.01 < np.mean(t <= 18.0) < 0.05


def test_the_deterministic_process_is_todays(hover):
    cfg = load_fault_config()
    assert cfg.spall.process == "deterministic"
    mon = _monitor(cfg, 3)
    assert mon.bearing_draw is None and mon.spall.model.params == cfg.bearing
    assert prognosis_bearing(cfg, 1e-3) == cfg.bearing
    np.testing.assert_array_equal(mon.bearing_vector()[:PG.BR_PC], PG.bearing_vector(
        cfg.bearing)[:PG.BR_PC])
    assert mon.bearing_vector()[PG.BR_PC] == cfg.bearing.paris_c
    assert mon.bearing_vector()[PG.BR_PROC] == 0.0
    assert spall_to_jam_s(cfg, None, *hover) == pytest.approx(17.97, abs=0.01)  # docs/faults.md
    # with_spall_process("deterministic") and None change nothing
    assert with_spall_process(cfg, None) is cfg and with_spall_process(cfg, "deterministic") is cfg


def test_the_prognosis_knows_the_population_not_the_drawn_bearing(fc, hover):
    fast = BearingDraw(paris_c=fc.spall.random_paris_c_median * 2.0, seizure_spall_m=0.6e-3)
    slow = BearingDraw(paris_c=fc.spall.random_paris_c_median * 0.5, seizure_spall_m=3.0e-3)
    m1 = FaultMonitor(fc, FaultPlan(0, 10.0, bearing=fast), seed=1)
    m2 = FaultMonitor(fc, FaultPlan(0, 10.0, bearing=slow), seed=1)
    assert m1.spall.model.params == motor_bearing(fc, fast)  # the motor's is the drawn one
    w, f = np.full(300, hover[0][0]), np.full(300, hover[1][0])
    for a in (0.5e-3, 0.55e-3, 0.8e-3):
        for m in (m1, m2):
            m.spall.active, m.spall.spall_m = True, a
        r1, r2 = m1.rul_s(w, f), m2.rul_s(w, f)
        assert r1 == r2  # the same prognosis for both bearings
        pb = prognosis_bearing(fc, a)
        assert pb.paris_c == fc.spall.random_paris_c_median
        assert r1 == BearingSpallModel(pb).time_of_event(a, w, f)
        # the compiled loop's prognosis (its bearing vector holds both bearings)
        for m in (m1, m2):
            assert PG.time_to_jam_s(m.bearing_vector(), a, w, f, 1.0, 3.6e6) == pytest.approx(
                r1, rel=1e-12)
    # ... while the motors' own times to the jam differ from it and from each other
    t_fast, t_slow = spall_to_jam_s(fc, fast, w, f), spall_to_jam_s(fc, slow, w, f)
    m1.spall.spall_m = m2.spall.spall_m = 0.5e-3
    assert t_fast < 0.2 * m1.rul_s(w, f) < t_slow
    # the seizure size the prognosis aims at grows with the size survived (the conditional
    # quantile): it is always ahead of the present size
    sizes = [prognosis_bearing(fc, a).threshold_spall_m for a in (0.5e-3, 1e-3, 2e-3)]
    assert sizes[0] == pytest.approx(fc.spall.seizure_median_spall_m)
    assert 1e-3 < sizes[1] < sizes[2] and sizes[2] > 2e-3


def test_a_random_flight_seizes_at_its_bearing_and_both_paths_agree(fc):
    """A delivery with the random process: the compiled loop and the reference path fly the
    same flight; the motor seizes once the spall reaches the drawn size, about when the fast draw
    says; the prognosis at onset is the population's, not this bearing's."""
    kw = dict(seed=5, spall_time_s=60.0, spall_rotor=3, fault_config=fc)
    ref, mon_ref = fly_with_faults(monitor_as_hook=True, **kw)
    new, mon_new = fly_with_faults(**kw)
    b = mon_new.bearing_draw
    assert b == mon_ref.bearing_draw and b is not None
    assert new.extra["seizure_spall_m"] == b.seizure_spall_m
    assert new.events == ref.events and new.extra["jam_time_s"] == ref.extra["jam_time_s"]
    assert np.allclose(np.asarray(mon_new.second_log), np.asarray(mon_ref.second_log),
                       rtol=1e-7, atol=1e-9, equal_nan=True)
    sec = np.asarray(mon_new.second_log)  # t, spall, t_RUL, MM, RM, t_EOD
    onset = sec[sec[:, 1] > 0][0]
    assert onset[0] == 60.0 and onset[1] == fc.bearing.initial_spall_m
    # the plan's predicted rotor load from the onset (no contingency: plan time = flight time)
    ff = prepare_fault_flight(seed=5, fault_config=fc)
    w, f = (v[60:] for v in ff.monitor.predicted_rotor_load(ff.sim))
    pb = prognosis_bearing(fc)
    assert onset[2] == pytest.approx(BearingSpallModel(pb).time_of_event(pb.initial_spall_m, w,
                                                                         f), rel=1e-9)
    t_fast = spall_to_jam_s(fc, b, w, f)  # this bearing's own time to the jam
    assert abs(onset[2] - t_fast) > 1.0
    jam = new.extra["jam_time_s"]
    if jam is None:  # not within the flight: the fast draw says so too
        assert t_fast > new.flight_time_s - 60.0 - 5.0
    else:
        assert mon_new.spall.spall_m >= b.seizure_spall_m
        assert jam - 60.0 == pytest.approx(t_fast, rel=0.15)


@pytest.mark.parametrize(("old", "new", "key"), [
    ('process = "deterministic"', 'process = "sometimes"', "spall.process"),
    ('process = "deterministic"', "process = 1", "spall.process"),
    ("seizure_median_spall_m = 1.0e-3", "seizure_median_spall_m = 0.4e-3",
     "spall.seizure_median_spall_m"),
    ("seizure_weibull_shape = 1.0", "seizure_weibull_shape = 0.0", "spall.seizure_weibull_shape"),
    ("prognosis_quantile = 0.5", "prognosis_quantile = 1.0", "spall.prognosis_quantile"),
    ("random_paris_c_median = 3.034e-14", "random_paris_c_median = -1e-14",
     "spall.random_paris_c_median"),
    ("random_paris_c_median = 3.034e-14", "", "spall.random_paris_c_median"),  # required
])
def test_the_new_keys_are_validated(tmp_path, capsys, old, new, key):
    text = default_fault_config_path().read_text()
    assert old in text
    p = tmp_path / "faults.toml"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError) as e:
        load_fault_config(p)
    assert e.value.key == key and e.value.path == str(p)
    # the command line: one line naming the file and the key, exit 2, nothing written
    out = tmp_path / "out"
    capsys.readouterr()
    assert main(["fly", "--faults-config", str(p), "--random-faults", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("uascma: error: ") and key in err
    assert not out.exists() or not any(out.iterdir())


def test_the_paper_campaign_runs_the_random_process(tmp_path):
    spec = load_spec(packaged_config_path("campaigns/paper-hifi.toml"))
    assert spec.hifi.spall_process == "random"
    assert spec.hifi.to_mapping()["spall_process"] == "random"
    quick = load_spec(packaged_config_path("campaigns/quick-hifi.toml"))
    assert quick.hifi.spall_process is None and "spall_process" not in quick.as_dict()["hifi"]
    text = packaged_config_path("campaigns/paper-hifi.toml").read_text()
    p = tmp_path / "bad.toml"
    p.write_text(text.replace('spall_process = "random"', 'spall_process = "sometimes"'))
    with pytest.raises(ConfigError) as e:
        load_spec(p)
    assert e.value.key == "hifi.spall_process"
