"""Battery fades, battery health, the sudden low-voltage event, and the fault config."""

from __future__ import annotations

import numpy as np
import pytest

from uascma.errors import ConfigError
from uascma.hifi.config import load_config
from uascma.hifi.diagnosis.faults import load_fault_config
from uascma.hifi.vehicle import kernels as K
from uascma.hifi.vehicle.battery import Battery
from uascma.hifi.vehicle.degradation import BatteryFade, LowVoltageEvent


def _battery():
    return Battery(list(load_config().with_overrides(battery="G").packs))


def _eod(fade: BatteryFade, load_w: float = 400.0) -> float:
    b = _battery()
    fade.apply(b)
    return b.time_to_eod_s(np.array([load_w]))


@pytest.mark.parametrize(("name", "bh"), [("none", "G"), ("power", "M"), ("capacity", "M"),
                                          ("both", "P")])
def test_battery_health_of_the_fades(name, bh):
    f = BatteryFade.from_name(name)
    assert f.battery_health == bh and f.name == name


def test_health_to_fade_round_trip():
    assert BatteryFade.from_health("M", medium="power").name == "power"
    assert BatteryFade.from_health("M").name == "capacity"
    assert BatteryFade.from_health("P").name == "both"
    with pytest.raises(ValueError, match="G, M or P"):
        BatteryFade.from_health("X")
    with pytest.raises(ValueError, match="none, power"):
        BatteryFade.from_name("half")
    with pytest.raises(ValueError):
        BatteryFade(resistance_scale=0.5)


def test_capacity_fade_lowers_capacity():
    b = _battery()
    q0 = b.params[:, K.BP_Q].copy()
    BatteryFade.from_name("capacity", capacity_scale=0.8).apply(b)
    assert np.allclose(b.params[:, K.BP_Q], 0.8 * q0)
    assert b.soc == pytest.approx(1.0)


def test_power_fade_raises_resistance_and_current():
    healthy, faded = _battery(), _battery()
    r0 = healthy.params[:, K.BP_R0C].copy()
    BatteryFade.from_name("power", resistance_scale=2.0).apply(faded)
    assert np.allclose(faded.params[:, K.BP_R0C], 2.0 * r0)
    for b in (healthy, faded):
        b.step(400.0, 1.0)
    # same power: lower terminal voltage, so more current
    assert faded.out[K.BO_V] < healthy.out[K.BO_V]
    assert faded.out[K.BO_I] > healthy.out[K.BO_I]


def test_end_of_discharge_orders_with_health():
    t = {n: _eod(BatteryFade.from_name(n)) for n in ("none", "power", "capacity", "both")}
    assert t["none"] > t["power"] and t["none"] > t["capacity"]
    assert t["both"] < min(t["power"], t["capacity"])


def test_low_voltage_event_sags_the_voltage():
    a, b = _battery(), _battery()
    for bat in (a, b):
        bat.step(400.0, 10.0)
    LowVoltageEvent(time_s=10.0, pack=0, resistance_scale=5.0).apply(b)
    a.step(400.0, 0.1)
    b.step(400.0, 0.1)
    assert b.out[K.BO_V] < a.out[K.BO_V] - 0.05
    with pytest.raises(ValueError, match="pack 3"):
        LowVoltageEvent(time_s=0.0, pack=2).apply(b)


def test_fault_config_loads_with_sources():
    cfg = load_fault_config()
    assert cfg.spall.probability_per_flight == 0.5  # the paper's campaigns
    assert cfg.imm.p_nominal_stay == 0.88 and cfg.imm.p_failure_stay == 0.97
    assert cfg.bearing.threshold_spall_m > cfg.bearing.initial_spall_m
    text = cfg.path and open(cfg.path).read()
    for line in text.splitlines():
        if "=" in line and not line.lstrip().startswith("#"):
            assert "#" in line, f"number without a source or reason: {line}"


@pytest.mark.parametrize(("old", "new", "key"), [
    ("probability_per_flight = 0.5", "probability_per_flight = 1.5",
     "spall.probability_per_flight"),
    ("[spall]\n", "[spall]\nbogus = 1\n", "spall.bogus"),
    ("paris_m = 3.0", "paris_m = 'three'", "bearing.paris_m"),
    ("threshold_spall_m = 2.0e-3", "threshold_spall_m = 1e-4", "bearing.threshold_spall_m"),
    ("confirm_steps = 1", "confirm_steps = 1.5", "imm.confirm_steps"),
    ("enabled = false", "enabled = 'yes'", "low_voltage_event.enabled"),
    ("[spall]\n", "[nonsense]\n[spall]\n", "nonsense"),
    ("p_obs = 1.0", "p_obs = -0.1", "abstraction.p_obs"),
    ("gyro_rad_s = 0.005", "", "imm.gyro_rad_s"),  # every key required
])
def test_fault_config_errors_name_the_key(tmp_path, old, new, key):
    from uascma.hifi.diagnosis.faults import default_fault_config_path

    text = default_fault_config_path().read_text()
    assert old in text
    p = tmp_path / "faults.toml"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError) as e:
        load_fault_config(p)
    assert e.value.key == key and e.value.path == str(p)
    assert str(p) in str(e.value)


def test_fault_config_missing_and_malformed(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_fault_config(tmp_path / "none.toml")
    p = tmp_path / "bad.toml"
    p.write_text("[spall\n")
    with pytest.raises(ConfigError, match="TOML"):
        load_fault_config(p)


def test_random_fault_draw_follows_the_config():
    from scipy import stats

    from uascma.hifi.diagnosis.faults import FaultPlan

    cfg = load_fault_config()
    rng = np.random.default_rng(11)
    plans = [FaultPlan.draw(cfg, 300.0, 6, rng) for _ in range(2000)]
    spalls = [p for p in plans if p.spall_rotor is not None]
    assert stats.binomtest(len(spalls), len(plans), 0.5).pvalue > 1e-3
    onsets = np.array([p.spall_onset_s for p in spalls])
    assert onsets.min() >= 0.15 * 300.0 and onsets.max() <= 0.65 * 300.0
    counts = np.bincount([p.spall_rotor for p in spalls], minlength=6)
    assert stats.chisquare(counts).pvalue > 1e-3


def test_low_voltage_event_in_a_flight():
    import dataclasses

    from uascma.hifi.diagnosis.faults import FaultMonitor, FaultPlan
    from uascma.hifi.vehicle.flight import FlightSim
    from uascma.hifi.vehicle.trajectory import time_parametrize

    hc = load_config()
    fc = load_fault_config()
    fc = dataclasses.replace(fc, low_voltage=dataclasses.replace(fc.low_voltage, enabled=True,
                                                                 time_s=5.0, pack=2))
    plan = time_parametrize(np.array([[0, 0, 1.0], [0, 0, 20.0], [60, 0, 20.0]]), 9.0, 3.0,
                            2.0, 2.0, 3.0)
    mon = FaultMonitor(fc, FaultPlan(low_voltage=LowVoltageEvent(5.0, 1, 5.0)), "G", seed=1)
    sim = FlightSim(hc.airframe, Battery(list(hc.packs)), plan, hooks=[mon])
    rec = sim.run(max_time_s=10.0)
    assert any("low-voltage event on pack 2" in e for _, e in rec.events)
    v = rec.column("voltage_v")
    t = rec.column("t_s")
    assert v[(t > 5.2) & (t < 6.0)].mean() < v[(t > 4.0) & (t < 4.9)].mean() - 0.05
    assert sim.battery.packs[1].resistance_scale == 5.0 and sim.battery.packs[0].resistance_scale \
        == 1.0
