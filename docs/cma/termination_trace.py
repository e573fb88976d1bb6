"""docs/terminations.md: why a flight with the CMA in the loop ends in Terminate.

Replays one flight with the CMA executive in the loop (``uascma.cma.executive.fly_with_cma``, the
runner of ``uascma fly --policy`` and of the hifi campaigns) and prints, at every decision whose
chosen or executed action is not NoOp: the time, the true abstract state, the state the policy
acts on (Obs MDP: the observation and the state it rebuilds from it; MAP MDP and POMDP: the
belief's most likely state and its probability), the flight status and its action set, the
policy's values of the available actions (MDP-based policies: the solved MDP's Q-values of the
state acted on; POMDP: the best alpha vector of each action at the belief), the choice and what
was executed. Everything is read off the executive's own records (``executive.decisions``, the
rows of ``cma.csv``; the belief is re-filtered from them with the POMDP's Bayes filter and
checked against the logged MAP state).

python docs/cma/termination_trace.py fly --policy obs-mdp --p-obs 0.6 --battery G --seed 5
python docs/cma/termination_trace.py run STORE --cell 'obs-mdp|0.6|G' --run 5
python docs/cma/termination_trace.py counts STORE    # terminations per cell, true state at T
python docs/cma/termination_trace.py states --p-obs 0.6   # where the MDP terminates; Obs MDP odds
python docs/cma/termination_trace.py no-jam    # no-jam Terminate states: configs, robustness box

``fly`` takes the flight options of ``uascma fly --policy`` it needs (seed, battery, faults,
``--observation-hold``, ``--landing``);
``run`` flies a stored run of a hifi campaign again from its recorded scenario (the campaign's
spec is read from the store, its SARSOP policies from ``--policy-dir``, default the store's
parent folder, where ``uascma reproduce`` keeps them) and says whether the replay matches the
stored outcome (with the spec's ``[hifi] observation_hold_s`` and ``landing``). The store is
opened read-only. ``no-jam`` lists, for model configs (default ``paper`` and ``paper-fit``) and
for every model ``uascma robustness`` samples from a ranges spec (default the packaged
``robustness.toml``, its sampler :meth:`uascma.analysis.robustness.RobustnessSpec.samples`),
the ELPract and ELASAP states without a jam (MH != JF) in which the solved MDP chooses
Terminate, and their gaps (Terminate's Q-value minus the best other available action's).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from uascma.campaign.store import campaign_spec_of, open_existing
from uascma.cma.executive import FLYING_MASK, fly_with_cma
from uascma.errors import UascmaError
from uascma.model.config import ModelConfig, load_model_config
from uascma.model.mdp import build_cma_mdp
from uascma.model.pomdp import (
    OBSERVATION_INDEX,
    OBSERVATION_NAMES,
    build_cma_pomdp,
    observation_matrix,
)
from uascma.model.states import ACTION_INDEX, ACTIONS, AVAILABLE_ACTIONS, STATE_INDEX, STATE_NAMES
from uascma.policies import PolicySettings, make_policy
from uascma.policies.build import default_cache_dir
from uascma.policies.policies import observation_to_state_table
from uascma.pomdp.mdpsolvers import ValueIteration
from uascma.pomdp.updater import DiscreteUpdater

#: the columns of a trace row, in order
COLUMNS = ("t_s", "true state", "acted on", "FS", "available", "values", "chosen", "executed")
#: the observation a perfect sensor makes in each state (P_o = 1)
PERFECT = observation_matrix(1.0).argmax(axis=1)


def solved_mdp(config=None):
    """A model config's MDP (default the paper's) solved by value iteration (the one every
    MDP-based policy uses)."""
    if not isinstance(config, ModelConfig):
        config = load_model_config(config)
    return ValueIteration().solve(build_cma_mdp(config))


def no_jam_terminate(mdp) -> list[tuple[str, float]]:
    """The ELPract and ELASAP states without a jam (MH != JF) in which the solved ``mdp``
    chooses Terminate, each with its gap: Terminate's Q-value minus the best other action of
    the state's action set."""
    out = []
    for s, name in enumerate(STATE_NAMES[:-4]):
        fs, mh = name.split("|")[:2]
        if fs == "N" or mh == "JF" or ACTIONS[mdp.actions[s]] != "Terminate":
            continue
        q = mdp.q_values[s]
        other = max(q[ACTION_INDEX[a]] for a in AVAILABLE_ACTIONS[fs] if a != "Terminate")
        out.append((name, float(q[ACTION_INDEX["Terminate"]] - other)))
    return out


def md(value) -> str:
    """A Markdown table cell (the state names' ``|`` escaped)."""
    return str(value).replace("|", "\\|")


def fmt_values(values: dict[str, float]) -> str:
    return ", ".join(f"{a} {v:.4f}" for a, v in values.items())


def trace_rows(decisions, policy, pomdp, battery: str) -> tuple[list[dict], int]:
    """One row per decision of the executive's ``decisions`` (``Decision`` records); returns the
    rows and how many re-filtered MAP states differ from the logged ones (0 expected)."""
    updater = DiscreteUpdater.for_pomdp(pomdp, FLYING_MASK)
    belief = np.asarray(pomdp.initial_belief, dtype=float).copy()
    prev = ACTION_INDEX["NoOp"]
    table = observation_to_state_table(battery)
    mdp = getattr(policy, "mdp_policy", None)
    alpha = getattr(policy, "alpha", None)
    rows, mismatches = [], 0
    for d in decisions:
        belief = updater.update(belief, prev, OBSERVATION_INDEX[d.observation])
        m = int(np.argmax(belief))
        mismatches += STATE_NAMES[m] != d.map_state
        fs = d.state.split("|")[0]
        available = AVAILABLE_ACTIONS[fs]
        if policy.name == "obs-mdp":
            acted = int(table[OBSERVATION_INDEX[d.observation]])
            acted_txt = f"obs {d.observation} -> {STATE_NAMES[acted]}"
        elif policy.name == "true-mdp":
            acted, acted_txt = STATE_INDEX[d.state], d.state
        else:
            acted, acted_txt = m, f"{STATE_NAMES[m]} ({belief[m]:.3f})"
        values: dict[str, float] = {}
        if alpha is not None:  # the best vector of each available action at the belief
            scores = alpha.alphas @ belief
            for a in available:
                mine = scores[alpha.alpha_actions == ACTION_INDEX[a]]
                values[a] = float(mine.max()) if mine.size else -math.inf
        elif mdp is not None:
            values = {a: float(mdp.q_values[acted, ACTION_INDEX[a]]) for a in available}
        rows.append({"t_s": d.t_s, "true state": d.state, "acted on": acted_txt,
                     "acted_state": STATE_NAMES[acted], "FS": fs,
                     "available": "/".join(available), "values": fmt_values(values),
                     "chosen": d.chosen, "executed": d.executed, "note": d.note,
                     "observation": d.observation,
                     "perfect": OBSERVATION_NAMES[int(PERFECT[STATE_INDEX[d.state]])]})
        prev = ACTION_INDEX[d.executed]
    return rows, mismatches


def print_trace(rows: list[dict], mismatches: int, exit_status: str, flight_time_s: float,
                out=sys.stdout) -> dict:
    """Print the escalations as a Markdown table and the flight's misreading counts; returns
    the counts."""
    esc = [r for r in rows if r["chosen"] != "NoOp" or r["executed"] != "NoOp"]
    print("| " + " | ".join(COLUMNS) + " |", file=out)
    print("|" + "---|" * len(COLUMNS), file=out)
    for r in esc:
        cells = [f"{r['t_s']:g}"] + [md(r[c]) for c in COLUMNS[1:]]
        if r["note"]:
            cells[-1] += f" ({r['note']})"
        print("| " + " | ".join(cells) + " |", file=out)
    n = len(rows)
    motor = sum(r["observation"].split("|")[1] != r["perfect"].split("|")[1] for r in rows)
    rm = sum(r["observation"].split("|")[2] != r["perfect"].split("|")[2] for r in rows)
    visited = {r["true state"] for r in rows}
    stats = {"decisions": n, "motor_wrong": motor, "rm_wrong": rm,
             "escalations": len(esc), "map_mismatches": mismatches}
    print(f"\n{exit_status} at {flight_time_s:g} s; {n} decisions; motor reading wrong in "
          f"{motor} ({motor / max(n, 1):.2f}/s), RM reading wrong in {rm} "
          f"({rm / max(n, 1):.2f}/s); re-filtered MAP states differing from the log: "
          f"{mismatches}", file=out)
    term = [r for r in rows if r["executed"] == "Terminate"]
    if term:
        t = term[-1]
        stats["trigger"] = t["acted_state"]
        stats["trigger_visited"] = t["acted_state"] in visited
        print(f"Terminate acted on {t['acted_state']} (true state {t['true state']}); the true "
              f"state {'visited' if stats['trigger_visited'] else 'never visited'} it during "
              "the flight", file=out)
    return stats


def cmd_fly(args) -> dict:
    cache = Path(args.cache_dir) if args.cache_dir else default_cache_dir()
    mc = load_model_config()
    policy = make_policy(args.policy, p_obs=args.p_obs, battery=args.battery, config=mc,
                         settings=PolicySettings(cache_dir=cache))
    pomdp = build_cma_pomdp(mc, p_obs=args.p_obs, battery=args.battery)
    rec, _, ex, _ = fly_with_cma(policy, pomdp, cache_dir=cache, battery=args.battery,
                                 seed=args.seed, spall_time_s=args.spall_time,
                                 spall_rotor=args.spall_rotor, random_faults=args.random_faults,
                                 p_obs=args.p_obs, observation_hold_s=args.observation_hold,
                                 landing_mode=args.landing)
    rows, mism = trace_rows(ex.decisions, policy, pomdp, args.battery)
    print(f"# {args.policy}, P_o {args.p_obs:g}, battery {args.battery}, seed {args.seed}\n")
    stats = print_trace(rows, mism, rec.exit_status.value, rec.flight_time_s)
    return {"rows": rows, "exit_status": rec.exit_status.value, **stats}


def _stored(store_dir: str, cell: str, run: int):
    with open_existing(store_dir) as store:
        spec = campaign_spec_of(store.meta())
        found = store.rows("WHERE cell = ? AND run = ?", (cell, run))
    if spec is None or spec.simulator != "hifi":
        raise UascmaError(f"{store_dir}: not a hifi campaign's store")
    if not found:
        raise UascmaError(f"{store_dir}: no run {run} in cell {cell!r}")
    return spec, found[0]


def cmd_run(args) -> dict:
    from uascma.cma.scenarios import CampaignFlights

    spec, _ = _stored(args.store, args.cell, args.run[0])
    flights = CampaignFlights.load(spec.hifi)
    out = {}
    for run in args.run:
        out[run] = _replay(args, spec, flights, run)
        print()
    return out


def _replay(args, spec, flights, run: int) -> dict:
    from uascma.cma.scenarios import Scenario, scenario_config, scenario_fault_config

    _, row = _stored(args.store, args.cell, run)
    policy_dir = Path(args.policy_dir) if args.policy_dir else Path(args.store).resolve().parent
    cache = Path(args.cache_dir) if args.cache_dir else default_cache_dir()
    scenario = Scenario(**row["extra"]["scenario"])
    mc = load_model_config(spec.model_config)
    policy = make_policy(row["policy"], p_obs=row["p_obs"], battery=row["battery"], config=mc,
                         settings=PolicySettings(sarsop_precision=spec.sarsop_precision,
                                                 sarsop_timeout=spec.sarsop_timeout_s,
                                                 cache_dir=policy_dir))
    pomdp = build_cma_pomdp(mc, p_obs=row["p_obs"], battery=row["battery"])
    # the arguments uascma.cma.scenarios.fly_scenario flies a campaign run with
    config = flights.config
    rec, _, ex, _ = fly_with_cma(
        policy, pomdp, cache_dir=cache, config=scenario_config(config, scenario),
        forecast_config=config.with_plan(scenario.plan), landing_config=flights.landing_config,
        fault_config=scenario_fault_config(flights.fault_config, scenario), seed=scenario.seed,
        p_obs=row["p_obs"], battery_fade=scenario.battery_fade,
        spall_time_s=scenario.spall_time_s, spall_rotor=scenario.spall_rotor,
        observation=flights.observation, observation_hold_s=flights.observation_hold_s,
        landing_mode=flights.landing_mode)
    rows, mism = trace_rows(ex.decisions, policy, pomdp, row["battery"])
    stored = row["extra"]
    counts = dict(sorted(Counter(d.executed for d in ex.decisions).items()))
    same = (stored["exit_status"] == rec.exit_status.value
            and stored["action_counts"] == counts
            and abs(stored["flight_time_s"] - rec.flight_time_s) < 1e-3)
    sc = stored["scenario"]
    spall = ("none" if sc["spall_time_s"] is None
             else f"rotor {sc['spall_rotor']} at {sc['spall_time_s']:g} s")
    low = ("" if sc.get("low_voltage_time_s") is None
           else f", low-voltage event at {sc['low_voltage_time_s']:g} s on pack "
                f"{sc['low_voltage_pack']}")
    jam = "" if stored.get("jam_time_s") is None else f", jam at {stored['jam_time_s']:g} s"
    print(f"# {args.cell} run {run}: plan {sc.get('plan')}, wind {sc['wind_speed_m_s']:.1f} "
          f"m/s from {sc['wind_from_deg']:.0f} deg, spall {spall}{jam}{low}, fade "
          f"{sc['battery_fade']}; replay {'matches' if same else 'DIFFERS FROM'} the stored "
          f"run ({stored['exit_status']} at {stored['flight_time_s']:g} s, "
          f"{stored['action_counts']})\n")
    stats = print_trace(rows, mism, rec.exit_status.value, rec.flight_time_s)
    return {"rows": rows, "exit_status": rec.exit_status.value, "matches_store": same, **stats}


def cmd_counts(args) -> dict:
    """Terminations per cell of a campaign store, and for each terminated run the true state in
    which Terminate was executed (the store's transitions ``(s, Terminate, T)``)."""
    mdp = solved_mdp()
    term = ACTION_INDEX["Terminate"]
    with open_existing(args.store) as store:
        rows = store.rows("WHERE status = 'ok'")
        trans = store.transitions()
    cells: dict[tuple, list[int]] = {}
    for r in rows:
        c = cells.setdefault((r["policy"], r["p_obs"], r["battery"]), [0, 0])
        c[0] += 1
        c[1] += int(r["terminated"])
    policies = list(dict.fromkeys(p for p, _, _ in cells))
    pobs = sorted({p for _, p, _ in cells}, reverse=True)
    bats = [b for b in ("G", "M", "P") if any(b == k[2] for k in cells)]
    print("| policy | " + " | ".join(f"P_o {p:g} {b}" for p in pobs for b in bats)
          + " | total |")
    print("|---|" + "---:|" * (len(pobs) * len(bats) + 1))
    for pol in policies:
        vals = [cells.get((pol, p, b), [0, 0])[1] for p in pobs for b in bats]
        print(f"| {pol} | " + " | ".join(map(str, vals)) + f" | {sum(vals)} |")
    total = sum(c[1] for c in cells.values())
    print(f"\n{total} terminations in {sum(c[0] for c in cells.values())} runs")
    # outcomes per policy and P_o over the batteries; failed: none of the other three ends
    outcomes: dict[tuple, list[int]] = {}
    for r in rows:
        o = outcomes.setdefault((r["policy"], r["p_obs"]), [0, 0, 0, 0])
        done = (int(r["completed_original"]), int(r["landed_emergency"]), int(r["terminated"]))
        for k, v in enumerate(done):
            o[k] += v
        o[3] += 1 - sum(done)
    print("\ncompleted / landed / terminated / failed, per P_o over the batteries:\n")
    print("| policy | " + " | ".join(f"P_o {p:g}" for p in pobs) + " |")
    print("|---|" + "---|" * len(pobs))
    for pol in policies:
        print(f"| {pol} | " + " | ".join(
            " / ".join(map(str, outcomes.get((pol, p), [0, 0, 0, 0]))) for p in pobs) + " |")
    at: Counter = Counter()
    for cell, _run, s, a, _s2, n in trans:
        if a == term:
            pol = cell.split("|")[0]
            at[(pol, STATE_NAMES[s])] += n
    print("\n| policy | true state at Terminate | runs | MDP's action in that true state |")
    print("|---|---|---:|---|")
    own = Counter()
    for (pol, s), n in sorted(at.items(), key=lambda kv: (kv[0][0], -kv[1])):
        a = ACTIONS[mdp.actions[STATE_INDEX[s]]]
        own[(pol, a == "Terminate")] += n
        print(f"| {pol} | {md(s)} | {n} | {a} |")
    # per terminated run: did it fly ELPract before, and had any fault started before its end?
    visited: dict[tuple[str, int], set[str]] = {}
    for cell, run, s, _a, _s2, _n in trans:
        visited.setdefault((cell, run), set()).add(STATE_NAMES[s].split("|")[0])
    print()
    for pol in policies:
        yes, no = own[(pol, True)], own[(pol, False)]
        if not yes + no:
            continue
        runs = [r for r in rows if r["policy"] == pol and r["terminated"]]
        via = sum("ELPract" in visited.get((r["cell"], r["run"]), ()) for r in runs)
        clean = sum(_no_fault_before(r["extra"]) for r in runs)
        print(f"{pol}: {yes + no} terminations, {no} of them in a true state where the "
              f"solved MDP does not terminate ({no / (yes + no):.0%}); {via} flew ELPract "
              f"before ELASAP; {clean} had no fault (spall, low-voltage event) start before "
              "the flight ended")
    return {"cells": cells, "at": at, "total": total, "outcomes": outcomes}


def _no_fault_before(extra: dict) -> bool:
    """Whether no fault of the run's scenario started before the flight ended."""
    end = extra["flight_time_s"]
    sc = extra["scenario"]
    return all(t is None or t >= end
               for t in (sc.get("spall_time_s"), sc.get("low_voltage_time_s")))


def cmd_states(args) -> dict:
    """The transient states in which the solved MDP chooses Terminate, with its Q-values, and
    for the Obs MDP at ``--p-obs`` the per-second chance that a healthy flight's observation
    rebuilds a state where the MDP escalates."""
    mdp = solved_mdp()
    print("| state | Terminate | best landing action | NoOp |")
    print("|---|---:|---|---:|")
    chooses = []
    for s, name in enumerate(STATE_NAMES[:-4]):
        if ACTIONS[mdp.actions[s]] != "Terminate":
            continue
        chooses.append(name)
        q = mdp.q_values[s]
        lands = [a for a in ("LandPract", "LandASAP") if np.isfinite(q[ACTION_INDEX[a]])]
        best = max(lands, key=lambda a: q[ACTION_INDEX[a]]) if lands else None
        land = f"{best} {q[ACTION_INDEX[best]]:.4f}" if best else "none in this status"
        print(f"| {md(name)} | {q[ACTION_INDEX['Terminate']]:.4f} | {land} | "
              f"{q[ACTION_INDEX['NoOp']]:.4f} |")
    print(f"\n{len(chooses)} of 108 transient states choose Terminate")
    obs = observation_matrix(args.p_obs)
    print(f"\nObs MDP at P_o {args.p_obs:g}, true state FS|NF|MM1|BH|RM1 (no fault, enough "
          "energy): per-second probability of each action")
    print("\n| FS | BH | " + " | ".join(ACTIONS) + " | mean wait for an escalation (s) |")
    print("|---|---|" + "---:|" * (len(ACTIONS) + 1))
    odds = {}
    for fs in ("N", "ELPract", "ELASAP"):
        for bh in ("G", "M", "P"):
            table = observation_to_state_table(bh)
            p = np.zeros(len(ACTIONS))
            for o, po in enumerate(obs[STATE_INDEX[f"{fs}|NF|MM1|{bh}|RM1"]]):
                p[mdp.actions[table[o]]] += po
            odds[(fs, bh)] = p
            esc = 1.0 - p[ACTION_INDEX["NoOp"]]
            wait = f"{1 / esc:.2f}" if esc > 0 else "never"
            print(f"| {fs} | {bh} | " + " | ".join(f"{v:.2f}" for v in p) + f" | {wait} |")
    return {"terminate_states": chooses, "obs_mdp_odds": odds}


def cmd_no_jam(args) -> dict:
    """No-jam Terminate states of ELPract and ELASAP (:func:`no_jam_terminate`) for model
    configs and over the robustness sample of the open numbers."""
    from uascma.analysis.robustness import load_robustness_spec
    from uascma.configio import read_toml
    from uascma.model.config import parse_model_config, resolve_config_path
    from uascma.model.open_params import with_parameters

    out: dict = {"configs": {}}
    print("| config | no-jam ELPract/ELASAP states choosing Terminate | gap (Q_Terminate - "
          "best other) |")
    print("|---|---|---|")
    for name in args.config:
        found = no_jam_terminate(solved_mdp(name))
        out["configs"][name] = found
        states = ", ".join(md(s) for s, _ in found) or "none"
        gaps = ", ".join(f"{g:.4f}" for _, g in found) or "-"
        print(f"| {name} | {states} | {gaps} |")
    ranges = args.ranges or resolve_config_path("paper").parent / "campaigns" / "robustness.toml"
    spec = load_robustness_spec(ranges)
    base = read_toml(resolve_config_path(spec.base_config))
    per_model = []
    for z in spec.samples():
        config = parse_model_config(with_parameters(base, spec.values(z)),
                                    path="<robustness model>")
        per_model.append(no_jam_terminate(solved_mdp(config)))
    n = len(per_model)
    asap = [[(s, g) for s, g in m if s.startswith("ELASAP|")] for m in per_model]
    pract = [[(s, g) for s, g in m if s.startswith("ELPract|")] for m in per_model]
    k_asap = sum(bool(m) for m in asap)
    k_pract = sum(bool(m) for m in pract)
    print(f"\nrobustness sample ({Path(ranges).name}, base {spec.base_config}, {n} models, "
          "its Saltelli design):")
    print(f"- models with a no-jam ELASAP state choosing Terminate: {k_asap} of {n} "
          f"({k_asap / n:.0%}); with a no-jam ELPract one: {k_pract} of {n} ({k_pract / n:.0%})")
    counts = Counter(len(m) for m in asap)
    print("- no-jam ELASAP Terminate states per model: " + ", ".join(
        f"{k}: {counts[k]} models" for k in sorted(counts)))
    gaps = np.array([g for m in asap for _, g in m])
    if gaps.size:
        q = np.quantile(gaps, [0.0, 0.5, 0.9, 1.0])
        print(f"- their gaps: min {q[0]:.4f}, median {q[1]:.4f}, 90th percentile {q[2]:.4f}, "
              f"max {q[3]:.4f} ({gaps.size} states in all)")
    freq = Counter(s for m in asap + pract for s, _ in m)
    print("\n| state | models where it chooses Terminate | median gap |")
    print("|---|---:|---:|")
    for s, k in freq.most_common():
        g = np.median([gg for m in asap + pract for ss, gg in m if ss == s])
        print(f"| {md(s)} | {k} of {n} | {g:.4f} |")
    out.update(models=n, elasap_models=k_asap, elpract_models=k_pract, per_model=per_model)
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fly", help="fly one flight as uascma fly --policy and trace it")
    f.add_argument("--policy", required=True)
    f.add_argument("--p-obs", type=float, default=1.0)
    f.add_argument("--battery", default="G", choices=("G", "M", "P"))
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--spall-time", type=float)
    f.add_argument("--spall-rotor", type=int)
    f.add_argument("--random-faults", action="store_true")
    f.add_argument("--cache-dir", help="LandPract database and policies (default: uascma's)")
    f.add_argument("--observation-hold", type=float, default=None,
                   help="mean time (s) between fresh draws of a reading's error (default 1)")
    f.add_argument("--landing", default="redecide", choices=("redecide", "commit"))
    r = sub.add_parser("run", help="fly a stored hifi campaign run again and trace it")
    r.add_argument("store")
    r.add_argument("--cell", required=True, help="policy|p_obs|battery, e.g. 'obs-mdp|0.6|G'")
    r.add_argument("--run", type=int, nargs="+", required=True, help="run index(es)")
    r.add_argument("--policy-dir", help="folder holding the campaign's policies/ (default: the "
                   "store's parent)")
    r.add_argument("--cache-dir", help="LandPract database (default: uascma's)")
    c = sub.add_parser("counts", help="terminations per cell of a campaign store")
    c.add_argument("store")
    s = sub.add_parser("states", help="the solved MDP's Terminate states; Obs MDP odds")
    s.add_argument("--p-obs", type=float, default=0.6)
    j = sub.add_parser("no-jam", help="no-jam ELPract/ELASAP Terminate states: model configs "
                       "and the robustness sample")
    j.add_argument("--config", nargs="+", default=["paper", "paper-fit"])
    j.add_argument("--ranges", help="ranges spec (default: the packaged robustness.toml)")
    args = ap.parse_args(argv)
    return {"fly": cmd_fly, "run": cmd_run, "counts": cmd_counts, "states": cmd_states,
            "no-jam": cmd_no_jam}[args.cmd](args)


if __name__ == "__main__":
    try:
        main()
    except UascmaError as exc:
        print(f"termination_trace: error: {exc}", file=sys.stderr)
        sys.exit(2)
