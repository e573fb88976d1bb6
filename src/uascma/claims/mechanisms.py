"""Why a claim is not reproduced: the mechanism of our system, with the evidence computed here.

Each function reads what it needs (the solved MDP, the cached SARSOP policies of the folder, the
campaign stores, a short belief-filter simulation of the model) and returns the mechanism as one
sentence built from the numbers it computed, and those numbers. :func:`explain` picks the
function for a claim; a claim without one gets the parts that failed as its evidence.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from uascma.campaign.store import open_existing
from uascma.campaign.summary import cell_summaries
from uascma.claims.core import Claim, MDPFacts
from uascma.errors import ModelFileError
from uascma.io import MAX_DOCUMENT_BYTES, read_json
from uascma.model.pomdp import build_cma_pomdp
from uascma.model.states import ACTIONS, END_STATES, FEATURES, STATE_INDEX, STATE_NAMES
from uascma.policies.policies import AlphaVectorBeliefPolicy
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.updater import DiscreteUpdater
from uascma.streams import stream

_FLYING = np.array([n not in END_STATES for n in STATE_NAMES])


def _failed_parts(claim: Claim) -> list[str]:
    return [k for k, v in claim.numbers.items()
            if isinstance(v, dict) and v.get("verdict") == "not reproduced"]


# -- the MDP ----------------------------------------------------------------------------------

def one_step(facts: MDPFacts, state: str, action: str) -> dict[str, Any]:
    """What ``action`` does in ``state`` over one second: reward, P(fail), P(complete), the
    expected value of the state reached, and Q."""
    s, a = STATE_INDEX[state], ACTIONS.index(action)
    row = facts.mdp.transitions[a][s]
    v = facts.policy.values
    return {"reward": float(facts.mdp.rewards[s, a]),
            "p_fail": float(row[STATE_INDEX["FL"]]),
            "p_complete": float(row[STATE_INDEX["C"]]),
            "p_terminate": float(row[STATE_INDEX["T"]]),
            "expected_next_value": float(row @ v),
            "q": float(facts.policy.q_values[s, a])}


def _mdp_states(claim: Claim, facts: MDPFacts, **_: Any) -> tuple[str, dict[str, Any]] | None:
    bad = [v for v in claim.numbers.values() if isinstance(v, dict)
           and v.get("verdict") == "not reproduced" and "state" in v]
    if not bad and "state" in claim.numbers:
        bad = [claim.numbers]
    if not bad:
        return None
    evidence: dict[str, Any] = {}
    sentences: list[str] = []
    for part in bad:
        state = part["state"]
        got = part["action"] if "action" in part else part["observed"]
        q = part["q_values"]
        expected = part.get("expected")
        wanted = [a for a in (expected if isinstance(expected, list) else [expected]) if a in q]
        best_wanted = max(wanted, key=lambda a: q[a]) if wanted else None
        e = {"action": got, "q_values": q, got: one_step(facts, state, got)}
        if best_wanted:
            e[best_wanted] = one_step(facts, state, best_wanted)
            e["q_gap"] = q[got] - q[best_wanted]
        evidence[state] = e
        if best_wanted:
            g, w = e[got], e[best_wanted]
            sentences.append(
                f"in {state} Q({got}) = {g['q']:.4f} beats Q({best_wanted}) = {w['q']:.4f} by "
                f"{e['q_gap']:.4f}: {got} pays {g['reward']:.3f} now and fails with "
                f"{g['p_fail']:.4f}/s, {best_wanted} pays {w['reward']:.3f} and fails with "
                f"{w['p_fail']:.4f}/s; the values reached are {g['expected_next_value']:.3f} "
                f"against {w['expected_next_value']:.3f}")
    text = ("The solved MDP (value iteration on the config's rewards and factors) prefers "
            "another action: " + "; ".join(sentences[:3])
            + (f" (and {len(sentences) - 3} more states)" if len(sentences) > 3 else "") + ".")
    return text, evidence


# -- beliefs ----------------------------------------------------------------------------------

_SPREAD_CACHE: dict[tuple[Any, ...], dict[str, Any]] = {}


def belief_spread(facts: MDPFacts, *, battery: str, p_obs: float, runs: int = 1000,
                  steps: int = 100,
                  seed: int = 14) -> dict[str, Any]:
    """Simulate the MAP MDP on the model itself (the transition-matrix simulator's dynamics and
    observation model, the flying-conditioned Bayes filter) and report where the belief is
    least concentrated: P_MinMax's mean and minimum, and at each run's least concentrated
    decision the two most likely states, the feature they differ in, and how often each pair
    occurs (over the runs with P_MinMax < 0.9)."""
    key = (facts.config.sha256, battery, p_obs, runs, steps, seed)
    if key not in _SPREAD_CACHE:
        _SPREAD_CACHE[key] = _belief_spread(facts, battery, p_obs, runs, steps, seed)
    return _SPREAD_CACHE[key]


def _belief_spread(facts: MDPFacts, battery: str, p_obs: float, runs: int, steps: int, seed: int
                   ) -> dict[str, Any]:
    pomdp = build_cma_pomdp(facts.config, p_obs=p_obs, battery=battery)
    upd = DiscreteUpdater.for_pomdp(pomdp, flying=_FLYING)
    t, o = upd.transitions, upd.observations
    rng = stream(seed, "claims", "belief-spread")
    b = np.tile(pomdp.initial_belief, (runs, 1))
    state = np.array([rng.choice(len(STATE_NAMES), p=pomdp.initial_belief) for _ in range(runs)])
    live = np.ones(runs, dtype=bool)
    pmin = np.ones(runs)
    at_min = np.zeros((runs, 2), dtype=int)
    actions = facts.policy.actions
    for _ in range(steps):
        idx = np.flatnonzero(live)
        if not idx.size:
            break
        pmax = b[idx].max(axis=1)
        lower = pmax < pmin[idx]
        pmin[idx[lower]] = pmax[lower]
        top2 = np.argsort(b[idx[lower]], axis=1)[:, -2:][:, ::-1]
        at_min[idx[lower]] = top2
        a = actions[np.argmax(b[idx], axis=1)]
        cum = np.cumsum(t[a, state[idx]], axis=1)
        s2 = (cum < rng.random((idx.size, 1))).sum(axis=1).clip(max=len(STATE_NAMES) - 1)
        cum_o = np.cumsum(o[a, s2], axis=1)
        obs = (cum_o < rng.random((idx.size, 1))).sum(axis=1).clip(max=o.shape[2] - 1)
        state[idx] = s2
        ended = ~_FLYING[s2]
        for j, i in enumerate(idx):
            if not ended[j]:
                b[i] = upd.update(b[i], a[j], obs[j])
        live[idx[ended]] = False
    spread = pmin < 0.9
    pairs = Counter((STATE_NAMES[i], STATE_NAMES[j]) for i, j in at_min[spread])
    features = Counter(_differing(i, j) for i, j in at_min[spread])
    return {"battery": battery, "p_obs": p_obs, "runs": runs, "steps": steps, "seed": seed,
            "p_minmax_mean": float(pmin.mean()), "p_minmax_min": float(pmin.min()),
            "share_below_0.9": float(spread.mean()),
            "pairs": [{"states": list(k), "runs": n} for k, n in pairs.most_common(3)],
            "differing_feature": dict(features.most_common())}


def _differing(i: int, j: int) -> str:
    a, b = STATE_NAMES[i].split("|"), STATE_NAMES[j].split("|")
    if len(a) != 5 or len(b) != 5:
        return "end state"
    diff = [f for f, x, y in zip(FEATURES, a, b, strict=True) if x != y]
    return "+".join(diff) or "none"


def _factor_rows(facts: MDPFacts, feature: str, battery: str) -> dict[str, Any]:
    """The NoOp rows of the factor that moves ``feature``, for a healthy motor."""
    f = facts.config.factors
    if feature == "RM":
        rm = f["reachability_margin"]
        return {f"NoOp|NF|{battery}|{r}": dict(zip(rm.child_values or (),
                                                  map(float, np.asarray(rm.lookup(
                                                      A="NoOp", MH="NF", BH=battery, RM=r))),
                                                  strict=True)) for r in FEATURES["RM"]}
    if feature in ("MM", "MH", "MH+MM"):
        mm = f["motor_margin"]
        return {f"NoOp|{mh}|{m}": dict(zip(mm.child_values or (), map(float, np.asarray(
            mm.lookup(A="NoOp", MH=mh, MM=m))), strict=True))
            for mh in ("NF", "SF") for m in FEATURES["MM"]}
    return {}


def _pminmax(claim: Claim, facts: MDPFacts, **_: Any) -> tuple[str, dict[str, Any]]:
    worst: dict[str, Any] | None = None
    evidence: dict[str, Any] = {}
    for bh in "GMP":
        e = belief_spread(facts, battery=bh, p_obs=0.9, runs=400)
        evidence[f"{bh} P_o 0.9"] = e
        if worst is None or e["p_minmax_mean"] < worst["p_minmax_mean"]:
            worst = e
    assert worst is not None  # one per battery
    feature = max(worst["differing_feature"], key=worst["differing_feature"].get,
                  default="none")
    rows = _factor_rows(facts, feature.split("+")[0], worst["battery"])
    evidence["factor_rows"] = rows
    pair = worst["pairs"][0]["states"] if worst["pairs"] else ["?", "?"]
    share = worst["share_below_0.9"]
    nfeat = worst["differing_feature"].get(feature, 0)
    below = max(1, round(share * worst["runs"]))
    rows_txt = "; ".join(f"{k}: " + ", ".join(f"{c} {p:g}" for c, p in v.items())
                         for k, v in list(rows.items())[:2])
    text = (f"The belief does not stay concentrated: simulating the MAP MDP on the model "
            f"(battery {worst['battery']}, P_o 0.9, {worst['runs']} runs) gives P_MinMax mean "
            f"{worst['p_minmax_mean']:.3f}, {share:.0%} of runs below 0.9; at their least "
            f"concentrated decision the two most likely states differ in {feature} in "
            f"{nfeat} of {below} runs (most often {pair[0]} vs {pair[1]}). The {feature} "
            f"factor moves by itself under NoOp ({rows_txt}), so a wrong {feature} observation "
            f"is as plausible as a real change and the belief splits; the paper's 0.991 needs "
            f"nearly deterministic rows there (an open number of paper.toml).")
    return text, evidence


# -- the POMDP policies -----------------------------------------------------------------------

def cached_sarsop(folder: Path, config_sha256: str, p_obs: float, battery: str
                  ) -> tuple[AlphaVectorPolicy, dict[str, Any]] | None:
    """The folder's cached SARSOP policy for this config, P_o and battery, with its solve info
    (``None`` when the folder holds none)."""

    for info_path in sorted((folder / "policies").glob("sarsop-*.json")):
        info = read_json(info_path, max_bytes=MAX_DOCUMENT_BYTES, what="solve record",
                         error=ModelFileError)
        if (info.get("config_sha256") == config_sha256 and info.get("battery") == battery
                and abs(float(info.get("p_obs", -1)) - p_obs) < 1e-9):
            return AlphaVectorPolicy.load(info_path.with_suffix(".npz")), info
    return None


def expected_visits(facts: MDPFacts, battery: str) -> np.ndarray:
    """Expected number of decisions in each state of a flight from ``N|NF|MM1|<battery>|RM1``
    under the MDP's policy (the absorbing chain's fundamental matrix, ``b0 (I - Q)^-1``)."""
    n = len(STATE_NAMES)
    p = facts.mdp.transitions[facts.policy.actions, np.arange(n)]
    flying = np.flatnonzero(_FLYING)
    q = p[np.ix_(flying, flying)]
    b0 = np.zeros(len(flying))
    b0[flying.tolist().index(STATE_INDEX[f"N|NF|MM1|{battery}|RM1"])] = 1.0
    out = np.zeros(n)
    out[flying] = np.linalg.solve((np.eye(len(flying)) - q).T, b0)
    return out


def pomdp_vs_mdp_actions(folder: Path, facts: MDPFacts, p_obs: float, battery: str
                         ) -> dict[str, Any] | None:
    """The states where the SARSOP policy, at the belief concentrated on the state, picks
    another action than the MDP, with the MDP's Q-value loss of that action."""

    found = cached_sarsop(folder, facts.config.sha256, p_obs, battery)
    if found is None:
        return None
    alpha, info = found
    pol = AlphaVectorBeliefPolicy(alpha, facts.mdp.available)
    states = [s for s, n in enumerate(STATE_NAMES) if n not in END_STATES
              and n.split("|")[3] == battery]
    beliefs = np.zeros((len(states), len(STATE_NAMES)))
    beliefs[np.arange(len(states)), states] = 1.0
    chosen = pol.actions(np.array(states), beliefs, None)
    diffs = []
    for s, a in zip(states, chosen, strict=True):
        m = facts.policy.actions[s]
        if a != m:
            q = facts.policy.q_values[s]
            diffs.append({"state": STATE_NAMES[s], "mdp": ACTIONS[m], "pomdp": ACTIONS[a],
                          "q_loss": float(q[m] - q[a])})
    visits = expected_visits(facts, battery)
    for d in diffs:
        d["expected_visits"] = float(visits[STATE_INDEX[d["state"]]])
        d["loss_at_b0"] = d["expected_visits"] * d["q_loss"]
    diffs.sort(key=lambda d: -d["loss_at_b0"])
    return {"p_obs": p_obs, "battery": battery, "states": len(states), "differ": diffs,
            "sarsop": {k: info.get(k) for k in ("lower", "upper", "gap", "stopped_by",
                                               "time_s", "alpha_vectors")}}


def _tmat_pomdp(claim: Claim, folder: Path, facts: MDPFacts, **_: Any
                ) -> tuple[str, dict[str, Any]] | None:
    parts = _failed_parts(claim)
    contrary = claim.numbers.get("pomdp_completes_more_in") or []
    at_full = any("P_o 1 " in p + " " for p in parts)
    below = contrary or any("P_o 1 " not in p + " " for p in parts)
    e = pomdp_vs_mdp_actions(folder, facts, 1.0, "P") if at_full else None
    spread = belief_spread(facts, battery="P", p_obs=0.9, runs=400) if below else None
    evidence = {"failed": parts, "pomdp_at_full_observability": e, "belief_P_0.9": spread}
    bits = []
    gaps = [(p, claim.numbers[p]) for p in parts if isinstance(claim.numbers.get(p), dict)
            and isinstance(claim.numbers[p].get("difference"), int | float)]
    if gaps:
        bits.append("MAP MDP minus POMDP: " + ", ".join(
            f"{p} {n['difference']:+.3f} [{n['interval'][0]:+.3f}, {n['interval'][1]:+.3f}]"
            f" against a margin of {n['margin']:.3g}" for p, n in gaps))
    if contrary:
        bits.append("the POMDP completes significantly more than the MAP MDP in "
                    + ", ".join(contrary) + " (it is the less conservative one)")
    if e is not None and e["differ"]:
        d0 = e["differ"][0]
        bits.append(f"at P_o 1 (beliefs are point masses) the SARSOP policy differs from the "
                    f"MDP in {len(e['differ'])} of {e['states']} poor-battery states; the one "
                    f"that costs most at b0 is {d0['state']} ({d0['expected_visits']:.3f} "
                    f"expected visits per flight under the MDP policy): {d0['pomdp']} instead "
                    f"of {d0['mdp']} ({d0['pomdp']} there fails with "
                    f"{one_step(facts, d0['state'], d0['pomdp'])['p_fail']:.4f}/s), MDP Q loss "
                    f"{d0['q_loss']:.4f}; SARSOP stopped by "
                    f"{e['sarsop']['stopped_by']} with gap {e['sarsop']['gap']:.4f} at b0")
    elif e is not None:
        bits.append("at P_o 1 the SARSOP policy picks the MDP's action in every state")
    elif at_full:
        bits.append("no cached SARSOP policy for P_o 1 in the folder to compare with the MDP")
    if spread is not None:
        bits.append(f"below P_o 1 the belief is not concentrated (P_MinMax mean "
                    f"{spread['p_minmax_mean']:.3f} at P_o 0.9, battery P, the MAP MDP on the "
                    f"model; see tmat.pminmax-mean), so the MAP state throws away belief mass "
                    f"the POMDP uses")
    head = f"Failing parts {', '.join(parts[:5])}: " if parts else ""
    return (head + "; ".join(bits) + ".", evidence)


def _tmat_noop_reward(claim: Claim, stores: Mapping[str, Path], facts: MDPFacts, **_: Any
                      ) -> tuple[str, dict[str, Any]] | None:
    """Reward gaps to NoOp at P_o 1: the end-state part of the gap from the outcome rates."""

    if "tmat" not in stores:
        return None
    with open_existing(stores["tmat"]) as store:
        rows = {(r["policy"], round(r["p_obs"], 9), r["battery"]): r
                for r in cell_summaries(store) if r["runs"]}
    cfg = facts.config.reward
    end = {k: cfg.w_E[k] * cfg.f_E[k] for k in ("C", "T", "FL")}
    evidence: dict[str, Any] = {"end_rewards": end}
    sentences = []
    for part in _failed_parts(claim):
        bh, rest = part.split(" ", 1)
        pol, ref = rest.split(" vs ")
        a, b = rows.get((pol, 1.0, bh)), rows.get((ref, 1.0, bh))
        if a is None or b is None:
            continue
        ends = {}
        for name, r in ((pol, a), (ref, b)):
            c = r["completion_rate"] + r["emergency_landing_rate"]
            ends[name] = c * end["C"] + r["termination_rate"] * end["T"] \
                + r["failure_rate"] * end["FL"]
        gap = a["mean_reward"] - b["mean_reward"]
        from_ends = ends[pol] - ends[ref]
        evidence[part] = {"reward_gap": gap, "from_end_states": from_ends,
                          "from_flying_seconds": gap - from_ends,
                          pol: {k: a[k] for k in ("completion_rate", "emergency_landing_rate",
                                                  "failure_rate", "termination_rate")},
                          ref: {k: b[k] for k in ("completion_rate", "emergency_landing_rate",
                                                  "failure_rate", "termination_rate")}}
        sentences.append(
            f"{part}: the reward gap {gap:.3f} is {from_ends:.3f} from end states "
            f"(emergency landings {a['emergency_landing_rate']:.3f} vs "
            f"{b['emergency_landing_rate']:.3f}, failures {a['failure_rate']:.3f} vs "
            f"{b['failure_rate']:.3f}) and {gap - from_ends:.3f} from the seconds flown, "
            "which the reward pays per state (landing early ends the payments of a good "
            "state, flying on into RM0 costs them)")
    if not sentences:
        return None
    return ("; ".join(sentences) + ".", evidence)


# -- the high-fidelity store ------------------------------------------------------------------

def hifi_outcomes(folder: Path, cells: list[tuple[str, float, str]]) -> dict[str, Any]:
    """Per cell: safe flights in both readings (``safe``, the paper's, and ``no_failure``),
    exit statuses, the reasons of the failed flights, jams, first contingency actions and the
    true abstract states the contingency actions were taken in (from the store's
    transitions)."""

    out = {}
    with open_existing(folder) as store:
        for pol, p, bh in cells:
            rows = store.rows("WHERE policy = ? AND abs(p_obs - ?) < 1e-9 AND battery = ? "
                              "AND status = 'ok'", (pol, p, bh))
            if not rows:
                continue
            counts = store.transition_counts(len(STATE_NAMES), len(ACTIONS), policy=pol,
                                             battery=bh, p_obs=p)
            acted: Counter[str] = Counter()
            in_jam = 0
            for a in range(1, len(ACTIONS)):
                for s in np.flatnonzero(counts[a].sum(axis=1)):
                    acted[f"{ACTIONS[a]} in {STATE_NAMES[s]}"] += int(counts[a, s].sum())
                    if "|JF|" in STATE_NAMES[s]:
                        in_jam += int(counts[a, s].sum())
            x = [r["extra"] or {} for r in rows]
            jammed = [r for r, e in zip(rows, x, strict=True) if e.get("jam_time_s") is not None]
            out[f"{pol} P_o {p:g} {bh}"] = {
                "flights": len(rows), "safe": sum(r["safe"] for r in rows),
                "no_failure": sum(r["no_failure"] for r in rows),
                "completed": sum(r["completed_original"] for r in rows),
                "exit_status": dict(Counter(e.get("exit_status") for e in x)),
                "failure_reasons": dict(Counter(e.get("reason") for r, e in zip(rows, x,
                                                                                strict=True)
                                                if not r["no_failure"]).most_common(3)),
                "jammed": len(jammed), "jammed_safe": sum(r["safe"] for r in jammed),
                "jammed_no_failure": sum(r["no_failure"] for r in jammed),
                "first_contingency": dict(Counter(
                    (e.get("first_contingency") or [None, "none"])[1] for e in x)),
                "contingency_decisions": dict(acted.most_common(4)),
                "contingency_decisions_in_jam": in_jam,
                "contingency_decisions_total": sum(acted.values()),
            }
    return out


def cells_of(numbers: Any, failing_only: bool = True) -> list[tuple[str, float, str]]:
    """The ``(policy, P_o, battery)`` cells a decision's tests read (each test records its
    ``cells``), from its failing parts only unless ``failing_only`` is false; in order, without
    repeats."""
    out: list[tuple[str, float, str]] = []

    def walk(n: Any, failing: bool) -> None:
        if "verdict" in n:
            failing = n["verdict"] == "not reproduced"
        cells = n.get("cells")
        if (failing or not failing_only) and isinstance(cells, list):
            for c in cells:
                cell = (str(c[0]), float(c[1]), str(c[2]))
                if cell not in out:
                    out.append(cell)
        for v in n.values():
            if isinstance(v, dict):
                walk(v, failing)

    if isinstance(numbers, dict):
        walk(numbers, True)
    return out


def cell_label(cell: tuple[str, float, str]) -> str:
    """How a mechanism text names a cell: ``policy P_o x battery``."""
    return f"{cell[0]} P_o {cell[1]:g} {cell[2]}"


def _hifi(claim: Claim, stores: Mapping[str, Path], facts: MDPFacts | None = None, **_: Any
          ) -> tuple[str, dict[str, Any]] | None:
    if "hifi" not in stores:
        return None
    cells = cells_of(claim.numbers)
    ev = hifi_outcomes(stores["hifi"], cells[:8])
    if not ev:
        return None
    sentences = []
    for label, e in list(ev.items())[:4]:
        status = ", ".join(f"{k} {v}" for k, v in sorted(e["exit_status"].items(),
                                                         key=lambda kv: -kv[1]))
        acted = next(iter(e["contingency_decisions"]), "none")
        sentences.append(f"{label}: safe {e['safe']}/{e['flights']} (no failure "
                         f"{e['no_failure']}), completed "
                         f"{e['completed']}/{e['flights']}, exits {status}; {e['jammed']} "
                         f"jammed ({e['jammed_safe']} of them safe); most contingency "
                         f"decisions: {acted}")
    text = "In the failing parts' high-fidelity flights " + "; ".join(sentences) + "."
    for label, e in ev.items():
        if label.startswith("noop") and e["jammed"] and e["jammed_safe"] == e["jammed"]:
            text += (f" In {label} every one of the {e['jammed']} jammed flights stayed safe "
                     f"without a contingency action, so in that cell a contingency landing "
                     f"could only have cost completions.")
            break
    jam = sum(e["contingency_decisions_in_jam"] for e in ev.values())
    total = sum(e["contingency_decisions_total"] for e in ev.values())
    low = [(k, c) for k, c in zip(ev, cells, strict=False) if c[1] < 1.0]
    if total and low and jam / total > 0.5:
        from uascma.model.pomdp import OBSERVATION_NAMES

        label, (_policy, p, bh) = min(low, key=lambda kc: kc[1][1])
        obs = build_cma_pomdp(None if facts is None else facts.config, p_obs=p,
                              battery=bh).dense_observations()[0]
        jf_obs = [i for i, o in enumerate(OBSERVATION_NAMES) if "|JF|" in o]
        p_jf = float(obs[STATE_INDEX[f"N|JF|MM0|{bh}|RM1"], jf_obs].sum())
        text += (f" {jam} of the {total} contingency decisions in these cells were taken in a "
                 f"jam state, where the observation model reports the jam with probability "
                 f"{p_jf:g} even in {label}: a jammed flight is seen as jammed at every P_o.")
    return (text, {"failed": _failed_parts(claim), "cells": ev,
                   "contingency_decisions_in_jam": jam, "contingency_decisions": total})


def _transitions(claim: Claim, **_: Any) -> tuple[str, dict[str, Any]]:
    n = claim.numbers
    fams = n.get("zero_probability", {})
    others = "; ".join(f"{k}: {v['count']} ({v['per_flight_hour']:.3g}/h)"
                       for k, v in list(fams.items())[:4])
    how = ("the fault monitor labelled every spall before its bearing seized, so each jammed "
           "flight passed through SF as the model's motor chain does"
           if n["no_fault_to_jam"] == 0 else
           f"a rate whose 95 % upper bound is below {n['threshold']:g} per flight-hour")
    return (f"In {n['flight_hours']:.1f} flight-hours ({n['transitions']} decisions) the "
            f"abstraction went from no fault to a jam {n['no_fault_to_jam']} times: {how}. "
            "The zero-probability transitions the flights did make, by motor-health change: "
            + (others or "none") + ".",
            {"flight_hours": n["flight_hours"], "zero_probability": fams})


def _tmat_vs_hifi(claim: Claim, stores: Mapping[str, Path], **_: Any
                  ) -> tuple[str, dict[str, Any]] | None:
    """The pooled poor-battery rates of both simulators, and what the flights did."""
    parts = _failed_parts(claim)
    if not parts or "hifi" not in stores:
        return None
    gaps = []
    for part in parts:
        n = claim.numbers[part]
        gaps.append(f"{part}: matrix minus high fidelity {n['difference']:+.3f} "
                    f"[{n['interval'][0]:+.3f}, {n['interval'][1]:+.3f}]")
    pols = sorted({p.split()[0] for p in parts})
    ev = hifi_outcomes(stores["hifi"], [(pol, q, "P") for pol in pols for q in (1.0, 0.6)])
    jam = sum(e["jammed"] for e in ev.values())
    jam_safe = sum(e["jammed_safe"] for e in ev.values())
    fails: Counter[str] = Counter()
    for e in ev.values():
        fails.update(e["failure_reasons"])
    text = ("; ".join(gaps) + f". In the poor-battery flights of {', '.join(pols)} at P_o 1 and "
            f"0.6, {jam_safe} of {jam} jammed flights stayed safe"
            + (f" (failures: {dict(fails)})" if fails else " and none failed")
            + ": the high-fidelity vehicle survives what the model's factors make dangerous "
            "(control_failure after a jam, energy_failure in RM0), so the dynamics mismatch "
            "runs the other way for safety.")
    return text, {"failed": parts, "cells": ev}


_MECHANISMS: dict[str, Callable[..., tuple[str, dict[str, Any]] | None]] = {
    "tmat-vs-hifi": _tmat_vs_hifi,
    "hifi.unsupported-transitions": _transitions,
    "mdp.": _mdp_states,
    "tmat.pminmax": _pminmax,
    "tmat.map-pomdp": _tmat_pomdp,
    "tmat.pomdp-conservative": _tmat_pomdp,
    "tmat.near-optimal": _tmat_noop_reward,
    "hifi.": _hifi,
}


def explain(claim: Claim, **ctx: Any) -> tuple[str, dict[str, Any]] | None:
    """The mechanism and evidence of a claim not reproduced (``None`` if nothing applies).
    ``ctx``: ``folder``, ``stores`` ({sim: campaign folder}), ``tables``, ``facts``."""
    for prefix, fn in _MECHANISMS.items():
        if claim.id.startswith(prefix):
            found = fn(claim, **ctx)
            if found is not None:
                return found
    parts = _failed_parts(claim)
    if parts:
        return ("Not every part holds: " + ", ".join(parts[:6]) + ".", {"failed": parts})
    return None


__all__ = ["belief_spread", "cached_sarsop", "explain", "hifi_outcomes", "one_step",
           "pomdp_vs_mdp_actions"]
