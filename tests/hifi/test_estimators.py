"""The estimated observation mode: the flight's estimators and their observations."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from oracles import oracle
from uascma.cma import estimated
from uascma.errors import ConfigError
from uascma.hifi.config import load_config
from uascma.hifi.diagnosis.estimators import SensorParams, SocEKF, SpallIndicator
from uascma.hifi.diagnosis.faults import default_fault_config, load_fault_config
from uascma.hifi.vehicle import kernels as K
from uascma.hifi.vehicle.battery import Battery
from uascma.model.pomdp import OBSERVATION_INDEX, observation_matrix
from uascma.model.states import END_STATES, STATE_INDEX, STATE_NAMES

#: compared across code paths that may compute on different CPU code (docs/reproducibility.md)
pytestmark = pytest.mark.cross_cpu

DATA = Path(__file__).resolve().parents[1] / "data" / "observations"


def _ekf_run(seed: int, sensors: SensorParams, duration_s: float = 120.0, dt_s: float = 0.1,
             soc0: float = 0.9, sigma0: float = 0.03):
    """A battery of the hifi config flown under a random load; the EKF on noisy readings.
    Returns (times, true SoC, estimate, sigma) at each second."""
    rng = np.random.default_rng(seed)
    packs = [replace(p, soc_initial=soc0) for p in load_config().packs]
    bat = Battery(packs)
    guess = soc0 + sigma0 * rng.standard_normal()  # the prior the filter is told
    ekf = SocEKF(bat.params, guess, sigma0, sensors)
    n = round(duration_s / dt_s)
    per_s = round(1.0 / dt_s)
    out = []
    power = 300.0
    for k in range(1, n + 1):
        power = float(np.clip(power + 20.0 * rng.standard_normal(), 150.0, 450.0))
        bat.step(power, dt_s)
        i_m = bat.out[K.BO_I] + ekf.sigma_i * rng.standard_normal()
        v_m = bat.out[K.BO_V] + ekf.sigma_v * rng.standard_normal()
        ekf.predict(i_m, dt_s)
        ekf.update(v_m, i_m)
        if k % per_s == 0:
            out.append((k * dt_s, bat.soc, ekf.soc, ekf.soc_sigma))
    return np.array(out)


def test_soc_ekf_error_lies_within_its_own_covariance():
    """NEES test (Bar-Shalom, Li & Kirubarajan 2001, ch. 5.4): over M independent runs the mean
    of e^2 / P at a time is chi2(M) / M when the filter is consistent."""
    sensors = dataclasses.replace(default_fault_config().sensors, soc_model_sigma_per_s=0.0)
    m = 20
    runs = np.stack([_ekf_run(seed, sensors, duration_s=90.0) for seed in range(m)])
    err = runs[:, :, 1] - runs[:, :, 2]
    nees = err**2 / runs[:, :, 3] ** 2
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], m) / m
    for t in (0, 9, 59, 89):  # 1 s, 10 s, 60 s, 90 s
        assert lo <= nees[:, t].mean() <= hi, (t, nees[:, t].mean())
    # and the filter learns: the spread falls well below the prior's 3 %
    assert runs[:, -1, 3].max() < 0.01
    assert np.abs(err[:, -1]).max() < 0.01


def test_spall_indicator_false_alarms_and_detections_match_its_closed_form():
    fc = default_fault_config()
    sensors, bearing = fc.sensors, fc.bearing
    ind = SpallIndicator(sensors, bearing)
    rng = np.random.default_rng(0)
    n = 20000
    fa = sum(ind.read(0.0, rng)[1] for _ in range(n))
    assert stats.binomtest(fa, n, sensors.spall_false_alarm_rate).pvalue > 1e-3
    a = bearing.initial_spall_m
    det = sum(ind.read(a, rng)[1] for _ in range(n))
    p = ind.detection_probability(a)
    assert 0.5 < p < 0.9  # the config's documented calibration (~70 % at onset)
    assert stats.binomtest(det, n, p).pvalue > 1e-3
    # better sensors: fewer missed detections at the same false-alarm rate
    better = SpallIndicator(replace(sensors, sensor_quality=2.0), bearing)
    assert better.detection_probability(a) > p


class _Est:
    def __init__(self, **kw):
        self.__dict__.update(kw)


@pytest.mark.parametrize("state", [s for s in STATE_NAMES if s not in END_STATES])
def test_perfect_estimates_give_the_observation_of_p_o_1(state):
    """Estimates equal to the truth map to the observation the paper's model emits with
    probability 1 at P_o = 1 (an independent construction: model.pomdp.observation_matrix)."""
    fs, mh, mm, _bh, rm = state.split("|")
    est = _Est(jam_declared=mh == "JF", spall_detected=mh == "SF",
               motor_margin=-0.5 if mm == "MM0" else 0.5,
               reachability_margin=-0.5 if rm == "RM0" else 0.5)
    o = estimated.estimated_observation(fs, est)
    row = observation_matrix(1.0)[STATE_INDEX[state]]
    assert row[OBSERVATION_INDEX[o]] == 1.0
    assert estimated.true_observation(state) == o


def test_factor_accuracy_counts_each_factor():
    obs = ["N|MM1|RM1", "N|MM0|RM1", "N|MM1|RM0", "N|JF|RM1"]
    true = ["N|MM1|RM1", "N|MM1|RM1", "N|MM1|RM1", ""]
    acc = estimated.factor_accuracy(obs, true)
    assert acc == {"FS": 1.0, "MotorObs": 2 / 3, "RM": 2 / 3, "all": 1 / 3, "epochs": 3}


@pytest.mark.parametrize(("old", "new", "key"), [
    ("[sensors]\n", "[sensors]\nbogus = 1\n", "sensors.bogus"),
    ("current_noise_a = 0.25", "current_noise_a = -1", "sensors.current_noise_a"),
    ("rul_samples = 50", "rul_samples = 1.5", "sensors.rul_samples"),
    ("rul_samples = 50", "", "sensors.rul_samples"),  # every key is required
    ('observation = "synthetic"', 'observation = "psychic"', "abstraction.observation"),
])
def test_bad_sensor_config_names_the_key(tmp_path, old, new, key):
    from uascma.hifi.diagnosis.faults import default_fault_config_path

    text = default_fault_config_path().read_text()
    assert text.count(old) == 1
    p = tmp_path / "f.toml"
    p.write_text(text.replace(old, new))
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_fault_config(p)


def test_packaged_config_is_synthetic_at_unit_sensor_quality():
    fc = load_fault_config()
    assert fc.observation == "synthetic"
    assert fc.sensors.sensor_quality == 1.0


def test_synthetic_mode_is_bit_for_bit_the_base_commits(tmp_path, capsys, monkeypatch):
    """``uascma fly --random-faults --battery M --seed 3``: the abstraction CSV and the JSON
    summary are the recorded ones (commit 47d94c1's, before the estimated mode, recorded again
    when the draws became named streams, tests/data/SOURCES.md): the estimated mode's streams
    move none of the synthetic mode's."""
    import uascma.report.flight
    from uascma.cli import main

    # the figures are not what is compared: skip drawing them (uascma fly draws them after the
    # flight through uascma.report.flight.write_figures)
    monkeypatch.setattr(uascma.report.flight, "write_figures", lambda *a, **k: [])

    out = tmp_path / "run"
    assert main(["fly", "--random-faults", "--battery", "M", "--seed", "3", "--json", "--out",
                 str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    doc.pop("wall_s")
    doc.pop("realtime_factor")
    assert doc == json.loads((DATA / "synthetic_M_seed3_summary.json").read_text())
    assert (out / "abstract.csv").read_text() == (
        DATA / "synthetic_M_seed3_abstract.csv").read_text()


@pytest.fixture(scope="module")
def estimated_flight(tmp_path_factory):
    import uascma.report.flight
    from uascma.cli import main

    mp = pytest.MonkeyPatch()  # no figures: the CSVs are what the tests read
    mp.setattr(uascma.report.flight, "write_figures", lambda *a, **k: [])

    out = tmp_path_factory.mktemp("est") / "run"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["fly", "--observation", "estimated", "--spall-time", "60", "--battery", "M",
                     "--seed", "3", "--json", "--out", str(out)]) == 0
    mp.undo()
    return json.loads(buf.getvalue()), out


def test_estimated_flight_logs_observed_and_true(estimated_flight):
    doc, out = estimated_flight
    lines = (out / "abstract.csv").read_text().splitlines()
    head = lines[0].split(",")
    assert head[: len(estimated.ESTIMATED_COLUMNS)] != list(estimated.ESTIMATED_COLUMNS)
    assert head[-len(estimated.ESTIMATED_COLUMNS):] == list(estimated.ESTIMATED_COLUMNS)
    rows = [dict(zip(head, line.split(","), strict=True)) for line in lines[1:]]
    flying = [r for r in rows if r["FS"]]
    for r in flying:
        assert r["true_observation"] == estimated.true_observation(r["state"])
        fs, motor, rm = r["observation"].split("|")
        assert fs == r["FS"]  # FS is observed exactly
        assert (motor == "JF") == (r["MH"] == "JF")  # the IMM's declaration is the jam's state
        assert rm == ("RM0" if float(r["reachability_margin_est"]) < 0 else "RM1")
    acc = doc["observation_accuracy"]
    assert doc["observation"] == "estimated" and acc["epochs"] == len(flying)
    assert acc["FS"] == 1.0
    for f in ("MotorObs", "RM"):
        k = estimated.FACTORS.index(f)
        hits = sum(r["observation"].split("|")[k] == r["true_observation"].split("|")[k]
                   for r in flying)
        assert acc[f] == pytest.approx(hits / len(flying))
    # the SoC estimate follows the pack's (seconds.csv), within a few of its own sigmas
    sec = np.genfromtxt(out / "seconds.csv", delimiter=",", names=True)
    soc_true = dict(zip(sec["t_s"], sec["soc"], strict=True))
    z = [(float(r["soc_est"]) - soc_true[float(r["t_s"])]) / float(r["soc_sigma"])
         for r in flying if float(r["t_s"]) in soc_true]
    assert len(z) > 100 and np.mean(np.square(z)) < 4.0


@pytest.mark.slow
def test_an_estimated_campaign_stores_its_observations_and_calibrates(tmp_path, uascma_cache,
                                                                      monkeypatch, capsys):
    """A hifi campaign in the estimated mode stores one observation per in-flight state of each
    flight, the same pairs as the flight's abstract log; ``calibrate --observations`` learns a
    model from them that ``fly --policy --observation-model`` flies with."""
    from uascma.campaign import ResultStore, load_spec, run_campaign
    from uascma.cli import main
    from uascma.model.pomdp import OBSERVATION_NAMES

    monkeypatch.setenv("UASCMA_CACHE_DIR", str(uascma_cache))
    spec_path = tmp_path / "s.toml"
    spec_path.write_text('name = "est"\nsimulator = "hifi"\npolicies = ["noop", "true-mdp"]\n'
                         'p_obs = [1.0]\nbatteries = ["P"]\nruns_per_cell = 1\n'
                         'master_seed = 5\n[hifi]\nobservation = "estimated"\n'
                         'spall_probability = 1.0\nwind_speed_m_s = [2.0, 8.0]\n'
                         'wind_from_deg = [0.0, 360.0]\nmedium_fades = ["capacity", "power"]\n'
                         'runs_per_task = 1\n')
    run_campaign(load_spec(spec_path), tmp_path / "c", workers=1)
    with ResultStore(tmp_path / "c") as store:
        rows = store.rows()
        counts = store.observation_counts(len(STATE_NAMES), len(OBSERVATION_NAMES))
        n_noop = store.observation_counts(len(STATE_NAMES), len(OBSERVATION_NAMES),
                                          policy="noop").sum()
    assert all(r["status"] == "ok" for r in rows)
    # one observation per decision (each decision reads the observation of its second)
    assert counts.sum() == sum(r["steps"] for r in rows)
    assert n_noop == next(r["steps"] for r in rows if r["policy"] == "noop")
    assert all(0.0 <= r["extra"]["observation_accuracy"]["MotorObs"] <= 1.0 for r in rows)
    out = tmp_path / "obs.npz"
    assert main(["calibrate", "--observations", str(tmp_path / "c"), "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["fly", "--policy", "qmdp", "--observation", "estimated", "--observation-model",
                 str(out), "--spall-time", "100", "--battery", "G", "--seed", "2",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["observation"] == "estimated" and doc["observation_accuracy"]["FS"] == 1.0


def test_soc_ekf_agrees_with_filterpys_unscented_filter():
    """A second method: filterpy's unscented Kalman filter (sigma points instead of the
    Jacobians) on the same model and the same measurements lands on the same SoC, well inside
    the EKF's own standard deviation."""
    kalman = oracle("filterpy.kalman", "the SoC EKF's cross-check against filterpy's UKF")
    sensors = dataclasses.replace(default_fault_config().sensors, soc_model_sigma_per_s=0.0)
    rng = np.random.default_rng(7)
    packs = [replace(p, soc_initial=0.9) for p in load_config().packs]
    bat = Battery(packs)
    ekf = SocEKF(bat.params, 0.87, 0.03, sensors)
    bp, n = ekf.bp, ekf.n_packs
    dt = 0.1
    tau = bp[0, K.BP_R1] * bp[0, K.BP_C1]
    e = np.exp(-dt / tau)
    b = np.array([-dt / bp[0, K.BP_Q], bp[0, K.BP_R1] * (1.0 - e)])

    def fx(x, _dt, i):
        return np.array([x[0] + b[0] * i / n, e * x[1] + b[1] * i / n])

    def hx(x, i):
        ocv, _, r0, _ = ekf._ocv_r0(float(x[0]))
        return np.array([bp[0, K.BP_NS] * (ocv - x[1] - r0 * i / n)])

    pts = kalman.MerweScaledSigmaPoints(2, alpha=1e-2, beta=2.0, kappa=0.0)
    ukf = kalman.UnscentedKalmanFilter(dim_x=2, dim_z=1, dt=dt, hx=hx, fx=fx, points=pts)
    ukf.x = ekf.x.copy()
    ukf.P = ekf.P.copy()
    si = ekf.sigma_i / n
    ukf.Q = np.outer(b, b) * si * si
    worst = 0.0
    power = 300.0
    for k in range(1, 1201):
        power = float(np.clip(power + 20.0 * rng.standard_normal(), 150.0, 450.0))
        bat.step(power, dt)
        i_m = bat.out[K.BO_I] + ekf.sigma_i * rng.standard_normal()
        v_m = bat.out[K.BO_V] + ekf.sigma_v * rng.standard_normal()
        ekf.predict(i_m, dt)
        ekf.update(v_m, i_m)
        ukf.predict(i=i_m)
        _, _, r0, _ = ekf._ocv_r0(float(ukf.x[0]))
        ukf.R = np.array([[ekf.sigma_v**2 + (bp[0, K.BP_NS] * r0 * si) ** 2]])
        ukf.update(np.array([v_m]), i=i_m)
        if k >= 50:
            worst = max(worst, abs(ukf.x[0] - ekf.soc) / ekf.soc_sigma)
            assert 0.5 < np.sqrt(ukf.P[0, 0]) / ekf.soc_sigma < 2.0
    assert worst < 0.1, worst
    assert abs(ekf.soc - bat.soc) < 3 * ekf.soc_sigma


def test_the_estimated_mode_plugs_in_at_the_abstractions_observation_source():
    """The seam: the monitor of an estimated flight hands its estimators' reading in
    the epoch; the abstraction it gets reads the observation from it (and logs the estimates);
    a synthetic monitor's abstraction is the paper's sampler with the paper's columns."""
    from uascma.cma.abstraction import ABSTRACT_COLUMNS, ObservationSampler, attach_abstraction
    from uascma.hifi.diagnosis.epochs import Epoch
    from uascma.hifi.diagnosis.estimators import EpochEstimate
    from uascma.hifi.diagnosis.faults import FaultMonitor, FaultPlan

    fc = load_fault_config()
    syn = attach_abstraction(FaultMonitor(fc, FaultPlan()))
    assert isinstance(syn.source, ObservationSampler) and syn.log.columns == ABSTRACT_COLUMNS
    mon = FaultMonitor(fc, FaultPlan(), observation="estimated")
    assert mon.estimators is not None and mon.monitor_as_hook
    ab = attach_abstraction(mon)
    assert isinstance(ab.source, estimated.EstimatedObservation)
    assert ab.log.columns == ABSTRACT_COLUMNS + estimated.ESTIMATED_COLUMNS
    # the true state has RM1; the estimate says RM < 0 and a spall with MM < 0: the observation
    # is the estimate's, the true one is logged next to it
    est = EpochEstimate(0.5, 0.01, 100.0, -0.2, 3.0, True, 1e-3, 50.0, -1.0, False)
    ab.on_epoch(Epoch(1.0, "delivery", "NF", 0.9, 0.3, 3.6e6, 400.0, 300.0, "G", est))
    row = ab.latest()
    assert row.state == "N|NF|MM1|G|RM1" and row.observation == "N|MM0|RM0"
    assert ab.log.column("true_observation") == ["N|MM1|RM1"]
    assert ab.summary()["observation_accuracy"]["all"] == 0.0
    with pytest.raises(ValueError, match="estimate"):
        ab.on_epoch(Epoch(2.0, "delivery", "NF", 0.9, 0.3, 3.6e6, 400.0, 300.0, "G"))
