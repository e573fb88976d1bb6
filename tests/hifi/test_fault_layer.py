"""The fault layer inside the compiled flight loop against the reference path, flight for flight.

The reference path is the fault monitor as a Python hook between 0.05 s compiled chunks
(``FaultMonitor(monitor_as_hook=True)``, ``monitor_as_hook=True``): what every flight ran before
:mod:`uascma.hifi.diagnosis.loop`. Both run the same compiled IMM cycle, so the two must give the
same flight: the same exit, times, events, detection, abstraction and CMA decisions exactly
(discrete outcomes and the times they happen at), and the same time histories to a stated
tolerance.

The tolerances: the two paths run the same compiled kernels, but the reference path also computes
in NumPy, whose math functions (``cbrt``, ``power``) are dispatched by CPU. In the portable
numerics mode (uascma.numerics, the default) both agree bit for bit on x86-64; with NumPy's native
AVX-512 dispatch (``UASCMA_NUMERICS=native``, which CI also runs) they differ in the last bits:
measured worst 1.2e-15 relative in the abstraction's per-second values and 2.4e-15 in the
flight log over the case-study flight, and 1.25e-12 over the 200 campaign flights of the slow
test (a cumulative statistic of magnitude 1e4, 153 s into a flight: its rounding errors add up
second by second). ``ROW_RTOL`` (1e-9) leaves about three orders of magnitude above that and
still fails on any modelling difference (a changed formula moves these values by 1e-6 or more).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hifi_helpers import gnc

from uascma.cma.abstraction import attach_abstraction
from uascma.hifi.config import load_config
from uascma.hifi.diagnosis import prognosis as PG
from uascma.hifi.diagnosis.faults import load_fault_config
from uascma.hifi.fault_flights import fly_with_faults
from uascma.hifi.vehicle.motor import BearingSpallModel
from uascma.streams import named

#: compared across code paths that may compute on different CPU code (docs/reproducibility.md)
pytestmark = pytest.mark.cross_cpu


#: relative tolerance of the per-second abstraction values (module docstring)
ROW_RTOL = 1e-9
#: relative tolerance of one closed-form Paris-law step: a pow and a cbrt, each within a few
#: units in the last place of the C library's (measured worst 3.3 ulp, 7.4e-16 relative)
STEP_RTOL = 1e-14


def _same_rows(a: list, b: list, rtol: float = ROW_RTOL) -> bool:
    """Rows equal: discrete fields exactly, floats to ``rtol`` (NaN equal to NaN)."""
    if len(a) != len(b):
        return False
    for ra, rb in zip(a, b, strict=True):
        if len(ra) != len(rb):
            return False
        for va, vb in zip(ra, rb, strict=True):
            if isinstance(va, float) and isinstance(vb, float):
                if not (math.isclose(va, vb, rel_tol=rtol, abs_tol=0.0)
                        or (math.isnan(va) and math.isnan(vb))):
                    return False
            elif va != vb:
                return False
    return True


def _abstraction(sim, mon, mission) -> None:
    attach_abstraction(mon)  # the MDP state and observation of each second, to compare


def assert_same_flight(ref, new, mon_ref=None, mon_new=None, ex_ref=None, ex_new=None):
    """The outcome identical, the histories to 1e-7."""
    assert new.exit_status == ref.exit_status
    assert new.reason == ref.reason
    assert new.flight_time_s == ref.flight_time_s
    assert new.events == ref.events
    for k in ("jam_time_s", "jam_detected_s", "detected_rotor", "spall_time_s"):
        assert new.extra.get(k) == ref.extra.get(k), k
    assert new.log.shape == ref.log.shape and new.seconds.shape == ref.seconds.shape
    assert np.allclose(new.log, ref.log, rtol=1e-7, atol=1e-7)
    assert np.allclose(new.seconds, ref.seconds, rtol=1e-7, atol=1e-7, equal_nan=True)
    if mon_ref is not None:
        assert _same_rows(mon_new.observer.log.rows, mon_ref.observer.log.rows)
        assert np.allclose(np.asarray(mon_new.imm_log), np.asarray(mon_ref.imm_log),
                           rtol=1e-7, atol=1e-9)
        assert np.allclose(np.asarray(mon_new.second_log), np.asarray(mon_ref.second_log),
                           rtol=1e-7, atol=1e-9, equal_nan=True)
        assert np.allclose(np.asarray(mon_new.motor_current_log),
                           np.asarray(mon_ref.motor_current_log), rtol=1e-7, atol=1e-9)
        # the remaining useful life is a float computed from the spall (a closed form over the
        # predicted load), not a discrete event: to ROW_RTOL like the per-second values
        a, b = mon_new.t_rul_s, mon_ref.t_rul_s
        assert (a is None and b is None) or math.isclose(a, b, rel_tol=ROW_RTOL, abs_tol=0.0)
    if ex_ref is not None:
        assert [(d.t_s, d.state, d.observation, d.executed) for d in ex_new.decisions] == [
            (d.t_s, d.state, d.observation, d.executed) for d in ex_ref.decisions]


@pytest.fixture(scope="module")
def hc():
    return load_config()


@pytest.mark.parametrize("kw", [dict(spall_time_s=161.0, spall_rotor=2),
                                dict(battery="P", seed=3, random_faults=True)],
                         ids=["case-study", "random-faults-P-3"])
def test_compiled_fault_layer_flies_the_reference_flight(hc, kw):
    ref, mon_ref = fly_with_faults(hc, monitor_as_hook=True, setup=_abstraction, **kw)
    new, mon_new = fly_with_faults(hc, setup=_abstraction, **kw)
    assert mon_ref.monitor_as_hook and not mon_new.monitor_as_hook
    assert_same_flight(ref, new, mon_ref, mon_new)


def test_case_study_jam_and_detection(hc):
    rec, _ = fly_with_faults(hc, spall_time_s=161.0, spall_rotor=2)
    # the spall grows under the flight's load, which its turbulence draws (the flight's named
    # stream "wind" of seed 0): recorded when the draws became named streams (178.95 s and
    # 179.0 s before)
    assert rec.extra["jam_time_s"] == pytest.approx(178.9)
    assert rec.extra["jam_detected_s"] == pytest.approx(178.95)
    assert rec.extra["detected_rotor"] == 2


def test_low_voltage_event_and_python_hooks_between_segments(hc):
    # a short flight with the low-voltage event, a spall that jams within it, and a Python hook
    # at 4 Hz: the compiled loop returns for the hook, the event and the declaration
    from uascma.hifi.diagnosis.faults import FaultMonitor, FaultPlan
    from uascma.hifi.vehicle.battery import Battery
    from uascma.hifi.vehicle.degradation import LowVoltageEvent
    from uascma.hifi.vehicle.flight import FlightSim, PeriodicHook
    from uascma.hifi.vehicle.trajectory import time_parametrize

    fc = load_fault_config()
    fc = dataclasses.replace(fc, bearing=dataclasses.replace(fc.bearing, paris_c=4e-11))
    plan = time_parametrize(np.array([[0, 0, 1.0], [0, 0, 20.0], [200, 0, 20.0]]), 9.0, 3.0,
                            2.0, 2.0, 3.0)
    out = []
    for as_hook in (True, False):
        seen: list[float] = []
        mon = FaultMonitor(fc, FaultPlan(3, 6.0, LowVoltageEvent(5.0, 1, 5.0)), "G", seed=4,
                           monitor_as_hook=as_hook)
        attach_abstraction(mon)
        hook = PeriodicHook(lambda sim, t, seen=seen: seen.append(round(t, 6)), 0.25)
        sim = FlightSim(hc.airframe, Battery(list(hc.packs)), plan, hooks=[mon, hook], **gnc(hc))
        rec = sim.run(max_time_s=20.0)
        mon.finish(rec)
        out.append((rec, mon, seen))
    (ref, mon_ref, seen_ref), (new, mon_new, seen_new) = out
    assert any("low-voltage event on pack 2" in e for _, e in new.events)
    assert any("seized" in e for _, e in new.events)
    assert new.extra == {} and mon_new.jam_detected_s is not None
    assert seen_new == seen_ref == pytest.approx(np.arange(1, 81) * 0.25)
    assert_same_flight(ref, new, mon_ref, mon_new)


def test_compiled_prognosis_matches_the_bearing_model():
    bp = load_fault_config().bearing
    model = BearingSpallModel(bp)
    br = PG.bearing_vector(bp)
    rng = np.random.default_rng(2)
    for _ in range(50):
        a = rng.uniform(bp.initial_spall_m, bp.threshold_spall_m)
        w, f = rng.uniform(200.0, 900.0), rng.uniform(0.0, 12.0)
        assert PG.spall_step(br, a, w, f, 0.05) == pytest.approx(
            model.next_state(a, (w, f), 0.05), rel=STEP_RTOL, abs=0.0)
        n = int(rng.integers(1, 400))
        ws = rng.uniform(200.0, 900.0, n)
        fs = rng.uniform(0.0, 12.0, n)
        expect = model.time_of_event(a, ws, fs, 1.0)
        assert PG.time_to_jam_s(br, a, ws, fs, 1.0, bp.healthy_rul_s) == pytest.approx(
            expect, rel=1e-12)
    # at the threshold, and a load that never jams within the horizon
    assert PG.time_to_jam_s(br, bp.threshold_spall_m, ws, fs, 1.0, bp.healthy_rul_s) == 0.0
    zero = np.zeros(5)
    assert PG.time_to_jam_s(br, bp.initial_spall_m, zero, zero, 1.0, 1e6) == 1e6


@pytest.mark.slow
def test_two_hundred_seeded_cma_flights_agree_with_the_reference_path(tmp_path_factory):
    """200 campaign-like flights (scenarios drawn as a campaign draws them, map-mdp at P_o 0.8
    in the loop): exit status, flight time, detection and every CMA decision identical."""
    from uascma.cma.executive import fly_with_cma
    from uascma.cma.scenarios import ScenarioDistribution, draw_scenario, scenario_config
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.policies import make_policy
    from uascma.policies.build import PolicySettings

    cache = tmp_path_factory.getbasetemp() / "cma_cache"
    hc = load_config()
    fc = load_fault_config()
    mc = load_model_config()
    dist = ScenarioDistribution()
    p_obs = 0.8
    policies, pomdps = {}, {}
    for bh in "GMP":
        pomdps[bh] = build_cma_pomdp(mc, p_obs=p_obs, battery=bh)
        policies[bh] = make_policy("map-mdp", p_obs=p_obs, battery=bh, config=mc,
                                   settings=PolicySettings(cache_dir=cache))
    duration = 336.955
    for k in range(200):
        bh = "GMP"[k % 3]
        sc = draw_scenario(dist, bh, named(2023, "campaign", "run", k),
                           plan_duration_s=duration, n_rotors=6, fault_config=fc)
        runs = []
        for ref in (True, False):
            runs.append(fly_with_cma(
                policies[bh], pomdps[bh], cache_dir=cache, config=scenario_config(hc, sc),
                forecast_config=hc, fault_config=fc, seed=sc.seed, p_obs=p_obs,
                battery_fade=sc.battery_fade, spall_time_s=sc.spall_time_s,
                spall_rotor=sc.spall_rotor, monitor_as_hook=ref))
        (r0, m0, e0, _), (r1, m1, e1, _) = runs
        assert_same_flight(r0, r1, m0, m1, e0, e1)


def test_eod_prediction_is_the_battery_step_integration(hc):
    """The Thevenin fast path of predict_eod against stepping the battery (battery_step, plain
    Python) until the cut-off, the crossing interpolated in the last step."""
    from uascma.hifi.vehicle import kernel_paths as kernels
    from uascma.hifi.vehicle import kernels as K
    from uascma.hifi.vehicle.battery import Battery

    pure = kernels.get(compiled=False)
    rng = np.random.default_rng(5)
    for bh in "GP":
        cfg = hc.with_overrides(battery=bh)
        for _ in range(6):
            bat = Battery(list(cfg.packs))
            bat.state[:, 0] = rng.uniform(0.0, 0.6) * bat.params[:, K.BP_Q]
            bat.state[:, 1] = rng.uniform(0.0, 0.05)
            load = rng.uniform(150.0, 900.0, int(rng.integers(5, 400)))
            t_fast = K.predict_eod(bat.params, bat.state, load, 1.0, 1.0, 7200.0)
            st = bat.state.copy()
            bo = np.zeros(K.BO_LEN)
            vcut = bat.cutoff_v
            t, v_prev, expect = 0.0, -1.0, 7200.0
            while t < 7200.0:
                pure.battery_step(float(load[min(int(t), len(load) - 1)]), 1.0, bat.params, st,
                                  bo)
                v = bo[K.BO_V]
                if v < vcut or bo[K.BO_COLLAPSE] > 0.5:
                    expect = t + (v_prev - vcut) / (v_prev - v) if v_prev > vcut > v else t
                    break
                v_prev = v
                t += 1.0
            assert t_fast == pytest.approx(expect, rel=1e-12, abs=1e-9)
