"""Speed of the fault layer: the 7-mode IMM and the prognostics in a whole delivery flight.

Measured in one process (the machine is shared; ratios are steadier than absolute times):

1. one IMM cycle (7 modes, 12 states, 9 measurements): the compiled cycle (the one the flights
   run) against the same source interpreted (``IMM(compiled=False)``, as ``kernel_paths`` runs the
   flight kernels), with the mode probabilities of nominal flight (all on the nominal mode: the
   modes share one covariance update) and spread over the modes (every mode its own);
2. one motor prognosis (t_RUL under the predicted load of the rest of the plan);
3. whole delivery flights (2.6 km over Manhattan, default wind) with the fault layer (IMM at
   20 Hz, spall growth, 1 Hz prognosis and abstraction): the paper's case study (seed 0, spall on
   rotor 2 at 161 s) and the typical ``uascma fly --battery G --seed 1`` flight, each with the
   fault layer inside the compiled loop (``uascma.hifi.diagnosis.loop``) and on the reference
   path (the fault monitor as a Python hook between 0.05 s compiled chunks), in the same
   process, checked to give the same flight; and the same flight without the fault layer;
4. the pure path (plain-Python flight kernels, the monitor as a hook) over its first
   ``--pure-seconds``.

Usage::

    python benchmarks/bench_imm.py [--repeats 3] [--pure-seconds 10] [--cycle-only]
    python benchmarks/bench_imm.py --detection 210 100 [--imm-rate 20] [--no-rotor-feedback]
    python benchmarks/bench_imm.py --detection 210 100 --profile uascma paper

``--detection F N`` prints instead the detection statistics of docs/faults.md: F windy jams
(rotor 1 + seed mod 6, seeds 0..F-1) and N nominal windy 60 s flights (seeds 1000..), with the
detection-delay distribution and the confusion matrix; ``--profile A B ..`` does so for each
GNC/diagnosis profile (``uascma.hifi.config.GNC_PROFILES``; default: the packaged configs' own
settings) and ends with their table: the jams' crash rate with its 95 % Wilson interval, the
delay's median and 95th percentile, misidentifications, and the false declarations in the
nominal flights with what each one did (the vehicle is reconfigured as for a true jam and flies
on, or crashes).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

from uascma.cma.abstraction import attach_abstraction
from uascma.hifi.config import load_config
from uascma.hifi.diagnosis.faults import default_fault_config, load_fault_config
from uascma.hifi.diagnosis.imm import IMM, RotorFailureModel, measure
from uascma.hifi.diagnosis.imm import initial_state as imm_initial
from uascma.hifi.fault_flights import prepare_fault_flight
from uascma.hifi.mission import build_flight, build_mission
from uascma.hifi.vehicle.airframe import load_airframe
from uascma.hifi.vehicle.motor import BearingSpallModel


def _time(fn, n: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def bench_imm_step() -> None:
    af = load_airframe()
    params = default_fault_config().imm  # the packaged [imm]
    model = RotorFailureModel.from_airframe(af, params.dt_s)
    rng = np.random.default_rng(0)
    x = np.zeros(19)
    x[6] = 1.0
    zs = [measure(x, params.noise, rng) for _ in range(64)]
    u = np.full(6, af.weight_n / 6)
    print("| IMM cycle (7 modes) | us per cycle | vs interpreted |")
    print("|---|---|---|")
    for label, spread in (("nominal flight (mode probabilities on the nominal mode)", False),
                          ("mode probabilities spread over the modes", True)):
        def make(spread=spread, compiled=True):
            imm = IMM(model, params, x0=imm_initial(x), compiled=compiled)
            if spread:
                imm.mu[:] = 1.0 / imm.mu.shape[0]
            return imm

        def run(step, imm_factory=make):
            imm = imm_factory()
            for z in zs:
                step(imm, z)

        t_fast = _time(lambda: run(lambda imm, z: imm.step(u, z)), 20) / len(zs)
        t_loop = _time(lambda: run(lambda imm, z: imm.step(u, z),
                                   lambda make=make: make(compiled=False)), 1) / len(zs)
        print(f"| compiled cycle, {label} | {t_fast * 1e6:.1f} | {t_loop / t_fast:.0f}x |")
        print(f"| the same source interpreted, {label} | {t_loop * 1e6:.0f} | 1x |")
    print()


def bench_prognosis() -> None:
    cfg = load_config()
    m = build_mission(cfg)
    af = cfg.airframe
    th = m.plan.rotor_thrust_profile_n(af.mass_kg, af.gravity_m_s2, af.drag_coefficient_kg_per_m)
    f = th[:: round(1.0 / m.plan.dt_s)] / 6.0
    w = np.sqrt(f / af.kt)
    model = BearingSpallModel(load_fault_config().bearing)
    t = _time(lambda: model.time_of_event(model.initialize(), w, f), 200)
    samples = _time(lambda: model.predict_time_of_event(model.initialize(), w, f,
                                                        n_samples=100), 50)
    print(f"one prognosis t_RUL (closed form chained over {len(w)} s of predicted load): "
          f"{t * 1e6:.0f} us; a 100-sample RUL distribution: {samples * 1e3:.2f} ms")
    print()


def _fault_flight(cfg, reference: bool, compiled: bool = True, max_time_s: float | None = None,
                  **kw):
    flight = prepare_fault_flight(cfg, monitor_as_hook=reference, compiled=compiled, **kw)
    attach_abstraction(flight.monitor)  # the MDP state and observation each second, as flown
    c0 = time.process_time()
    rec = flight.sim.run(max_time_s=max_time_s)
    rec.extra["cpu_s"] = time.process_time() - c0
    flight.finish(rec)
    return rec, flight.monitor


def _base_flight(cfg):
    sim = build_flight(cfg)
    c0 = time.process_time()
    rec = sim.run()
    rec.extra["cpu_s"] = time.process_time() - c0
    return rec


def bench_flight(repeats: int, pure_seconds: float) -> None:
    base_cfg = load_config()
    flights = (("case study (seed 0, spall on rotor 2 at 161 s)",
                dict(seed=0, spall_time_s=161.0, spall_rotor=2)),
               ("`uascma fly --battery G --seed 1`", dict(seed=1, battery="G")))
    build_mission(base_cfg)  # plan once (cached)
    _fault_flight(base_cfg, False, max_time_s=5.0)  # numba first calls
    _fault_flight(base_cfg, True, max_time_s=5.0)
    print("| flight | path | wall time (median) | real-time factor | CPU time (median) | "
          "real-time factor per CPU second |")
    print("|---|---|---|---|---|---|")
    same_all = True
    for label, kw in flights:
        cfg = base_cfg.with_overrides(seed=kw["seed"], battery=kw.get("battery"))
        new, ref, base = [], [], []
        for _ in range(repeats):  # interleaved, so that a change of load hits both paths
            new.append(_fault_flight(base_cfg, False, **kw))
            ref.append(_fault_flight(base_cfg, True, **kw))
            base.append(_base_flight(cfg))
        rec, mon = new[0]
        rr, rm = ref[0]
        same = (rec.exit_status == rr.exit_status and rec.flight_time_s == rr.flight_time_s
                and rec.events == rr.events and np.allclose(rec.log, rr.log, rtol=1e-7,
                                                              atol=1e-7)
                and np.allclose(np.asarray(mon.imm_log), np.asarray(rm.imm_log), rtol=1e-7,
                                atol=1e-9))
        same_all &= same
        sim_s = rec.flight_time_s
        t_new = statistics.median(r.wall_s for r, _ in new)
        t_ref = statistics.median(r.wall_s for r, _ in ref)
        t_base = statistics.median(r.wall_s for r in base)
        c_new = statistics.median(r.extra["cpu_s"] for r, _ in new)
        c_ref = statistics.median(r.extra["cpu_s"] for r, _ in ref)
        c_base = statistics.median(r.extra["cpu_s"] for r in base)
        x = rec.extra
        print(f"| {label}: {rec.exit_status.value}, {sim_s:.1f} s; jam {x['jam_time_s']} s, "
              f"declared {x['jam_detected_s']} s (rotor {x['detected_rotor']}) | fault layer in "
              f"the compiled loop | {t_new * 1e3:.0f} ms | **{sim_s / t_new:.0f}x** | "
              f"{c_new * 1e3:.0f} ms | **{sim_s / c_new:.0f}x** |")
        print(f"| | reference path (fault hook in Python, 0.05 s chunks) | {t_ref * 1e3:.0f} ms "
              f"| {sim_s / t_ref:.0f}x | {c_ref * 1e3:.0f} ms | {sim_s / c_ref:.0f}x |")
        print(f"| | **ratio compiled / reference** | | **{t_ref / t_new:.2f}x** | | "
              f"**{c_ref / c_new:.2f}x** |")
        print(f"| | without the fault layer (`build_flight(cfg).run()`) | {t_base * 1e3:.0f} ms "
              f"| {base[0].flight_time_s / t_base:.0f}x | {c_base * 1e3:.0f} ms | "
              f"{base[0].flight_time_s / c_base:.0f}x |")
    rec_p, _ = _fault_flight(base_cfg, True, compiled=False, max_time_s=pure_seconds,
                             **flights[0][1])
    print(f"| case study, first {pure_seconds:.0f} s | pure path (plain-Python flight kernels, "
          f"fault hook) | {rec_p.wall_s:.2f} s | {pure_seconds / rec_p.wall_s:.1f}x | "
          f"{rec_p.extra['cpu_s']:.2f} s | {pure_seconds / rec_p.extra['cpu_s']:.1f}x |")
    print()
    print(f"compiled and reference paths give the same flights (outcome, events, histories to "
          f"1e-7): {same_all}; load average {os.getloadavg()[0]:.1f}")


def _rate(k: int, n: int) -> str:
    """``k/n (p %, 95 % Wilson low-high %)``."""
    from uascma.metrics import wilson_interval

    r = wilson_interval(k, n)
    return f"{k}/{n} ({100 * r.rate:.1f} %, {100 * r.low:.1f}-{100 * r.high:.1f} %)"


def detection(n_fail: int, n_nominal: int, rate_hz: float | None, feedback: bool,
              profile: str | None = None) -> dict:
    """The detection trials of one setting: the GNC/diagnosis ``profile``
    (``uascma.hifi.config.GNC_PROFILES``; None: the packaged configs' own settings), then
    ``rate_hz`` / ``feedback`` on top. Prints the delay histogram and the confusion matrix;
    returns the row of the per-profile table."""
    import dataclasses

    from uascma.hifi.config import apply_profile
    from uascma.hifi.fault_flights import detection_trial

    hc, fc = apply_profile(profile, load_config(), load_fault_config(), key="--profile")
    if rate_hz is not None:
        fc = dataclasses.replace(fc, imm=dataclasses.replace(fc.imm, rate_hz=rate_hz))
    if not feedback:
        hc = dataclasses.replace(hc, gains=dataclasses.replace(hc.gains,
                                                               rotor_speed_feedback=False))
    on = hc.gains.rotor_speed_feedback
    t0 = time.perf_counter()
    fails = [detection_trial(s, 1 + s % 6, hifi_cfg=hc, fault_cfg=fc) for s in range(n_fail)]
    nominal = [detection_trial(1000 + s, None, hifi_cfg=hc, fault_cfg=fc, duration_s=60.0)
               for s in range(n_nominal)]
    wall = time.perf_counter() - t0
    ok = sum(t.correct_within(1.0) for t in fails)
    label = profile or "configs' own"
    print(f"## {label}: IMM at {fc.imm.rate_hz:g} Hz, rotor-speed feedback "
          f"{'on' if on else 'off'}\n")
    print(f"{ok}/{n_fail} jams identified within 1 s ({100.0 * ok / max(n_fail, 1):.1f} %); "
          f"false jam declarations in {n_nominal} nominal windy 60 s flights: "
          f"{sum(t.detected_rotor is not None for t in nominal)}; "
          f"crashed: {sum(t.exit_status != 'running' for t in fails + nominal)} ({wall:.0f} s, "
          f"load average {os.getloadavg()[0]:.1f})")
    print()
    delays = np.array([t.delay_s for t in fails if t.correct_within(1.0)])
    if len(delays):
        print("| detection delay (s) | flights |")
        print("|---|---|")
        edges = np.round(np.arange(0.0, max(delays.max(), 0.2) + 0.0201, 0.02), 3)
        hist, _ = np.histogram(delays, bins=edges)
        for lo, hi, c in zip(edges[:-1], edges[1:], hist, strict=True):
            if c:
                print(f"| {lo:.2f} - {hi:.2f} | {c} |")
        print(f"\nmedian {np.median(delays):.3f} s, 95th percentile "
              f"{np.percentile(delays, 95):.3f} s, 99th percentile "
              f"{np.percentile(delays, 99):.3f} s, max {delays.max():.3f} s")
        print()
    labels = ["none"] + [str(k) for k in range(1, 7)]
    conf = np.zeros((7, 7), dtype=int)
    for t in fails + nominal:
        conf[t.jammed_rotor or 0, t.detected_rotor or 0] += 1
    print("| true \\ declared | " + " | ".join(labels) + " |")
    print("|---" * 8 + "|")
    for i, lab in enumerate(["nominal"] + [f"rotor {k}" for k in range(1, 7)]):
        print(f"| {lab} | " + " | ".join(str(c) for c in conf[i]) + " |")
    print()
    crashed = [t for t in fails if t.exit_status != "running"]
    misread = [t for t in fails if t.detected_rotor is not None
               and t.detected_rotor != t.jammed_rotor]
    missed = [t for t in fails if t.detected_rotor is None]
    false = [t for t in nominal if t.detected_rotor is not None]
    for t in misread:
        print(f"misread: seed {t.seed}, rotor {t.jammed_rotor} declared as {t.detected_rotor}, "
              f"{t.exit_status}")
    for t in false:
        print(f"false declaration: seed {t.seed}, rotor {t.detected_rotor} at "
              f"{t.detected_s:.2f} s; the flight then {t.exit_status}")
    if crashed:
        right = sum(t.detected_rotor == t.jammed_rotor for t in crashed)
        print(f"of the {len(crashed)} crashed jam trials, {right} were diagnosed right")
    false_outcome = ("none declared" if not false else
                     f"{sum(t.exit_status == 'running' for t in false)} flew on as a quadrotor, "
                     f"{sum(t.exit_status != 'running' for t in false)} crashed")
    return {
        "profile": label, "imm_rate_hz": fc.imm.rate_hz, "feedback": on,
        "crash": _rate(len(crashed), n_fail),
        "delay": (f"{np.median(delays):.3f} / {np.percentile(delays, 95):.3f} s"
                  if len(delays) else "-"),
        "identified": f"{ok}/{n_fail}",
        "misread": f"{len(misread)}" + (f" (+{len(missed)} missed)" if missed else ""),
        "false": _rate(len(false), n_nominal), "false_outcome": false_outcome,
        "nominal_crashed": sum(t.exit_status != "running" for t in nominal),
        "wall_s": wall,
    }


def profile_table(rows: list[dict]) -> None:
    """The per-profile table of docs/faults.md ("GNC/diagnosis profiles")."""
    print("| profile | IMM rate | rotor-speed feedback | jams crashed within 2 s (95 % Wilson) | "
          "identified within 1 s | delay median / 95th pct | misidentified | false "
          "declarations in nominal flights (95 % Wilson) | what they did | nominal flights "
          "crashed |")
    print("|---" * 10 + "|")
    for r in rows:
        print(f"| {r['profile']} | {r['imm_rate_hz']:g} Hz | {'on' if r['feedback'] else 'off'} "
              f"| {r['crash']} | {r['identified']} | {r['delay']} | {r['misread']} | "
              f"{r['false']} | {r['false_outcome']} | {r['nominal_crashed']} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--pure-seconds", type=float, default=10.0)
    ap.add_argument("--detection", type=int, nargs=2, metavar=("FAILURES", "NOMINAL"))
    ap.add_argument("--imm-rate", type=float, default=None)
    ap.add_argument("--no-rotor-feedback", action="store_true")
    ap.add_argument("--profile", nargs="+", metavar="NAME", default=None,
                    help="with --detection: the GNC/diagnosis profiles to compare (uascma, "
                         "paper), one after the other, and their table")
    ap.add_argument("--cycle-only", action="store_true", help="only the IMM cycle (part 1)")
    args = ap.parse_args()
    if args.detection:
        print(f"{platform.node()}: {os.cpu_count()} CPUs, load average at the start "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        print()
        rows = [detection(*args.detection, args.imm_rate, not args.no_rotor_feedback, prof)
                for prof in (args.profile or [None])]
        print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        print()
        profile_table(rows)
        return
    import numba

    print(f"Python {platform.python_version()}, numpy {np.__version__}, numba "
          f"{numba.__version__}, {platform.machine()}")
    print()
    bench_imm_step()
    if args.cycle_only:
        return
    bench_prognosis()
    bench_flight(args.repeats, args.pure_seconds)


if __name__ == "__main__":
    main()
