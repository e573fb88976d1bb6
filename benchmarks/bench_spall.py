"""The random spall process against the paper's rate: spall-to-jam times, jams in flight, prognosis.

What docs/faults.md ("Random spall growth and seizure") reports, from the packaged fault config
with ``[spall] process = "random"`` (the paper campaign's, ``configs/campaigns/paper-hifi.toml``):

1. ``--draws N`` bearings drawn without flying (:func:`uascma.hifi.diagnosis.faults.draw_bearing`
   on one generator, seed ``--seed``): their spall-to-jam time
   (:func:`~uascma.hifi.diagnosis.faults.spall_to_jam_s`) at hover load and under the delivery
   plan's predicted rotor load from a campaign onset (uniform in the paper campaign's onset
   window); mean with its 95 % sampling interval, quartiles and the 2.5-97.5 % range, next to
   the paper's 1/0.002809 = 356 s (Table 2, P(JF | SF) per second) and the exponential
   distribution of that rate (the MDP's); the quantile of the case study's 18 s; the fraction of
   spalled flights whose jam falls before the plan's end (a flight that flies the whole plan,
   as NoOp does);
2. ``--flights N`` spalled delivery flights with the fault layer (no CMA: the plan is flown to
   its end), their scenarios drawn as the paper campaign draws them (wind, onset, rotor, battery
   health G/M/P in turn; flight seeds from ``--seed``): the MDP state's MM and RM at the first
   SF epoch (the prognosis at detection), the continuous MM there, whether MM0 comes before the
   jam, and the flown spall-to-jam time against the fast draw's for the same bearing under the
   plan's predicted load (the check that the fast draw is the flight's growth).

Usage::

    python benchmarks/bench_spall.py [--draws 20000] [--flights 100] [--seed 0]

No timing: the numbers are statistics of the model, not of the machine.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from uascma.campaign.spec import load_spec
from uascma.cma.abstraction import attach_abstraction
from uascma.cma.scenarios import ScenarioDistribution, draw_scenario, scenario_config
from uascma.configio import packaged_config_path
from uascma.hifi.config import load_config
from uascma.hifi.diagnosis.faults import (
    draw_bearing,
    hover_rotor_load,
    load_fault_config,
    spall_to_jam_s,
    with_spall_process,
)
from uascma.hifi.fault_flights import fly_with_faults, prepare_fault_flight
from uascma.streams import named

#: the paper's Table 2: P(JF | SF) per 1 s epoch
PAPER_RATE = 0.002809
#: the case study's spall-to-jam time (161 s -> 179 s)
CASE_STUDY_S = 18.0


def _row(name: str, t: np.ndarray) -> str:
    m, se = t.mean(), t.std(ddof=1) / math.sqrt(t.size)
    q = np.quantile(t, [0.025, 0.25, 0.5, 0.75, 0.975])
    return (f"| {name} | {m:.0f} ({m - 1.96 * se:.0f}-{m + 1.96 * se:.0f}) | {q[1]:.0f} / "
            f"{q[2]:.0f} / {q[3]:.0f} | {q[0]:.0f}-{q[4]:.0f} | "
            f"{(t <= CASE_STUDY_S).mean():.3f} |")


def plan_load(cfg, fc):
    """The delivery plan's predicted per-second load of one rotor (all six working) and the
    plan's duration, from a flight built and not flown."""
    ff = prepare_fault_flight(cfg, fault_config=fc)
    w, f = ff.monitor.predicted_rotor_load(ff.sim)
    return w, f, ff.mission.plan.duration_s


def draws(n: int, seed: int, fc, hc, onset: tuple[float, float]) -> None:
    rng = np.random.default_rng(seed)
    w_h, f_h = hover_rotor_load(hc.airframe)
    w_p, f_p, dur = plan_load(hc, fc)
    t_h = np.empty(n)
    t_p = np.empty(n)
    jam = np.empty(n, dtype=bool)
    for i in range(n):
        b = draw_bearing(fc, rng)
        t_h[i] = spall_to_jam_s(fc, b, w_h, f_h)
        t0 = dur * rng.uniform(*onset)
        k = min(int(t0), len(w_p) - 1)
        t_p[i] = spall_to_jam_s(fc, b, w_p[k:], f_p[k:])
        jam[i] = t_p[i] < dur - t0
    expo = np.random.default_rng(seed + 1).exponential(1.0 / PAPER_RATE, n)
    print(f"{n} bearings (seed {seed}); plan {dur:.1f} s, onset uniform in {onset[0]:.2f}-"
          f"{onset[1]:.2f} of it\n")
    print("| spall to jam (s) | mean (95 % interval of the mean) | quartiles | 2.5-97.5 % "
          "| P(<= 18 s) |")
    print("|---|---|---|---|---|")
    print(_row("drawn bearings, hover load", t_h))
    print(_row("drawn bearings, the plan's load from the onset", t_p))
    print(_row(f"exponential at the paper's rate ({1 / PAPER_RATE:.0f} s mean)", expo))
    print(f"\nspalled flights whose jam falls before the plan's end: {jam.mean():.3f} "
          f"(exponential at the paper's rate: "
          f"{np.mean(expo < dur * (1 - rng.uniform(*onset, n))):.3f})\n")


def flights(n: int, seed: int, fc, hc, dist: ScenarioDistribution) -> None:
    w_h, f_h = hover_rotor_load(hc.airframe)
    dur = plan_load(hc, fc)[2]
    rows = []
    i = 0
    batteries = ("G", "M", "P")
    while len(rows) < n:
        run = named(seed, "campaign", "run", i)
        bh = batteries[i % 3]
        i += 1
        sc = draw_scenario(dist, bh, run, plan_duration_s=dur,
                           n_rotors=hc.airframe.n_rotors,
                           fault_config=fc)
        if sc.spall_rotor is None:
            continue
        cfg = scenario_config(hc, sc)
        rec, mon = fly_with_faults(cfg, seed=sc.seed, battery_fade=sc.battery_fade,
                                   spall_time_s=sc.spall_time_s, spall_rotor=sc.spall_rotor,
                                   fault_config=fc,
                                   setup=lambda sim, m, mission: attach_abstraction(m))
        log = mon.observer.log.rows
        det = next(r for r in log if r.MH == "SF" or r.MH == "JF")
        mm0_before_jam = any(r.MM == "MM0" and r.MH == "SF" for r in log)
        x = rec.extra
        jam = x["jam_time_s"]
        flown = None if jam is None else jam - x["spall_time_s"]
        # the fast draw for this bearing under the plan's predicted load from the onset
        sp = mon.spall
        ff = prepare_fault_flight(cfg, seed=sc.seed, battery_fade=sc.battery_fade,
                                  fault_config=fc)
        wp, fp = ff.monitor.predicted_rotor_load(ff.sim)
        k = min(int(sp.onset_s), len(wp) - 1)
        fast = spall_to_jam_s(fc, mon.bearing_draw, wp[k:], fp[k:])
        fast_h = spall_to_jam_s(fc, mon.bearing_draw, w_h, f_h)
        rows.append((det.MH, det.MM, det.RM, det.motor_margin, det.t_rul_s, mm0_before_jam,
                     flown, fast, fast_h, bh, rec.exit_status.value))
    mh = [r[0] for r in rows]
    print(f"{n} spalled flights (no CMA: the plan flown to its end), scenarios as the paper "
          f"campaign draws them, flight seeds from {seed}\n")
    print("| at the first spall epoch | flights |")
    print("|---|---|")
    for key, idx in (("MM", 1), ("RM", 2)):
        for v in sorted({r[idx] for r in rows}):
            print(f"| {key} = {v} | {sum(r[idx] == v for r in rows)} |")
    print(f"| MH already JF (jam within the first second) | {mh.count('JF')} |")
    mm = np.array([r[3] for r in rows if r[0] == "SF"])
    tr = np.array([r[4] for r in rows if r[0] == "SF"])
    print(f"\nMM at detection: min {mm.min():.2f}, quartiles "
          f"{' / '.join(f'{v:.2f}' for v in np.quantile(mm, [0.25, 0.5, 0.75]))}, max "
          f"{mm.max():.2f}; t_RUL at detection {tr.min():.0f}-{tr.max():.0f} s")
    print(f"flights with MM0 while still SF (the prognosis calls the jam before it comes): "
          f"{sum(r[5] for r in rows)}")
    jams = [r for r in rows if r[6] is not None]
    print(f"flights that jammed before the end: {len(jams)} of {n}")
    if jams:
        d = np.array([r[6] - r[7] for r in jams])
        print(f"flown minus fast-draw spall-to-jam time (plan load), over the {len(jams)} jams: "
              f"mean {d.mean():+.2f} s, max |.| {np.abs(d).max():.2f} s "
              "(the flight grows the spall at the rotor's actual speed and thrust on the 0.05 s "
              "grid)")
        print("\n| flown (s) | fast draw, plan load (s) | fast draw, hover (s) |")
        print("|---|---|---|")
        for r in jams[:8]:
            print(f"| {r[6]:.2f} | {r[7]:.2f} | {r[8]:.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=20000)
    ap.add_argument("--flights", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    spec = load_spec(packaged_config_path("campaigns/paper-hifi.toml"))
    h = spec.hifi
    fc = with_spall_process(load_fault_config(h.fault_config), h.spall_process)
    hc = load_config(h.config)
    onset = h.spall_onset_fraction or (fc.spall.onset_min_fraction, fc.spall.onset_max_fraction)
    print(f"fault config {fc.path}, [spall] process = {fc.spall.process!r} (paper-hifi)\n")
    if a.draws:
        draws(a.draws, a.seed, fc, hc, onset)
    if a.flights:
        dist = ScenarioDistribution(h.wind_speed_m_s, h.wind_from_deg, h.spall_probability,
                                    h.spall_onset_fraction, h.medium_fades)
        flights(a.flights, a.seed, fc, hc, dist)


if __name__ == "__main__":
    main()
