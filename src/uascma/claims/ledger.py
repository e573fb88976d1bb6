"""The claims ledger of a ``uascma reproduce`` folder: every finding the paper states, decided
on the folder's campaigns, the solved MDP and the case study.

:func:`evaluate_folder` reads ``DIR/tmat`` and ``DIR/hifi`` (campaign stores), solves the model
config's MDP (the one the campaigns used unless ``config`` is given) and reads
``DIR/case-study/flight.json``; a single campaign folder works too (its simulator's claims are
decided, the others are inconclusive for want of data). Every claim not reproduced gets the
mechanism of our system that makes the difference, with evidence computed here
(:mod:`uascma.claims.mechanisms`).
"""

from __future__ import annotations

import datetime as _dt
import itertools
import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uascma.campaign.store import ResultStore, open_existing
from uascma.claims.core import Claim, ClaimDef, ClaimRegistry, MDPFacts
from uascma.claims.decide import (
    INCONCLUSIVE,
    NOT_REPRODUCED,
    REPRODUCED,
    VERDICTS,
    Decision,
    Estimate,
    all_of,
    any_of,
    greater,
    match,
    threshold,
)
from uascma.claims.hifi import BLIND, HIFI_CLAIMS, MARGIN, MARGIN_WHY
from uascma.claims.mechanisms import explain
from uascma.claims.quotes import SAFETY_READINGS
from uascma.claims.render import ledger_html, ledger_markdown
from uascma.claims.table import READINGS, CellTable, part
from uascma.claims.tmat import PAPER_P_OBS, TMAT_CLAIMS
from uascma.errors import ModelFileError, UascmaError
from uascma.io import MAX_DOCUMENT_BYTES, read_json, read_text
from uascma.model.config import load_model_config
from uascma.model.mdp import build_cma_mdp
from uascma.model.states import STATE_NAMES
from uascma.names import LANDING_MODES
from uascma.pomdp.mdpsolvers import ValueIteration

S_MDP = "Contingency Planning Models: Optimal MDP Solution (Fig. oneStateOptim)"
S_SEN = "Contingency Planning Models: Reward Function (Fig. RewSen)"
S_CASE = "Results: CMA Case Study (Figs. ECPolicy, CMAPolicy)"

#: the claims of this module, in the order they are declared below
claim = ClaimRegistry()

LANDINGS = ("LandPract", "LandASAP")
#: the paper's worked example (Fig. oneStateOptim)
WORKED_STATE = "N|NF|MM0|G|RM0"
#: the case study's times (paper: spall detected at ~161 s, motor failure at ~179 s)
CASE_SPALL_S, CASE_JAM_S, CASE_TOLERANCE_S = 161.0, 179.0, 5.0


def mdp_facts(config: str | Path | None = None) -> MDPFacts:
    """Solve a model config's MDP (the paper's when ``None``) by value iteration."""

    cfg = load_model_config(config)
    mdp = build_cma_mdp(cfg)
    return MDPFacts(cfg.name, cfg, mdp, ValueIteration().solve(mdp))


def _landing_in(facts: MDPFacts, state: str) -> Decision:
    action = facts.action(state)
    q = facts.q_values(state)
    return Decision(REPRODUCED if action in LANDINGS else NOT_REPRODUCED,
                    {"state": state, "action": action, "expected": list(LANDINGS),
                     "q_values": q})


def _action_is(facts: MDPFacts, state: str, expected: str) -> Decision:
    d = match(facts.action(state), expected)
    return Decision(d.verdict, dict(d.numbers, state=state, q_values=facts.q_values(state)))


@claim("mdp.worked-example", S_MDP, "From N|NF|MM0|G|RM0 the optimal action is "
       "LandPract", "optimal action and Q-values", "match", "mdp")
def worked_example(facts: MDPFacts) -> Decision:
    """N|NF|MM0|G|RM0 -> LandPract, with the Q-value gap to the runner-up."""
    d = _action_is(facts, WORKED_STATE, "LandPract")
    q = sorted(d.numbers["q_values"].values(), reverse=True)
    return Decision(d.verdict, dict(d.numbers, q_gap=q[0] - q[1] if len(q) > 1 else None))


@claim("mdp.sensitivity-quadrants", S_SEN, "In the safe region (MM1, RM1) the policy "
       "flies on (NoOp); in the hazardous region (one margin negative) the emergency "
       "landing is LandASAP with a poor battery and LandPract with a good or medium one",
       "optimal action per region", "match", "mdp")
def sensitivity_quadrants(facts: MDPFacts) -> Decision:
    """The reward sensitivity's regions as the text gives them: in the safe region (MM1, RM1)
    of nominal flight the policy flies on (NoOp) for an NF or SF motor and every battery; in the
    hazardous region, a quadrant with one margin negative, the emergency landing is LandASAP
    with a poor battery and LandPract with a good or medium one. The text does not say which
    single-negative quadrant is the hazardous one (only the figure's colours do), so either
    may hold it: (MM1, RM0) for an NF or SF motor, or (MM0, RM1) for an SF or JF motor (a union,
    reported with the one that held)."""
    safe = all_of([(f"safe {mh} {bh}", _action_is(facts, f"N|{mh}|MM1|{bh}|RM1", "NoOp"))
                   for mh in ("NF", "SF") for bh in "GMP"])

    def hazardous(mm: str, rm: str, motors: tuple[str, ...]) -> Decision:
        return all_of([(f"{mh} {bh}", _action_is(facts, f"N|{mh}|{mm}|{bh}|{rm}",
                                                  "LandASAP" if bh == "P" else "LandPract"))
                       for mh in motors for bh in "GMP"])

    either = any_of([("hazardous = MM1, RM0", hazardous("MM1", "RM0", ("NF", "SF"))),
                     ("hazardous = MM0, RM1", hazardous("MM0", "RM1", ("SF", "JF")))])
    held = [k for k, v in either.numbers.items() if isinstance(v, dict)
            and v.get("verdict") == REPRODUCED]
    d = all_of([("safe region: NoOp", safe), ("hazardous region", either)])
    return Decision(d.verdict, dict(d.numbers, hazardous_quadrant=held), d.runs_needed)


@claim("mdp.land-when-motor-lost", "Results: CMA Performance based on Battery Health",
       "With MM < 0 and RM > 0 the policy lands, whether the motor is about to fail (SF) "
       "or has failed (JF), every battery health", "optimal action", "match", "mdp")
def land_when_motor_lost(facts: MDPFacts) -> Decision:
    """MM0 with RM1, the motor about to fail (SF) or failed (JF): a landing action, every
    battery health."""
    return all_of([(f"{mh} {bh}", _landing_in(facts, f"N|{mh}|MM0|{bh}|RM1"))
                   for mh in ("SF", "JF") for bh in "GMP"])


@claim("mdp.spall-noop", S_CASE, "In the case study's spalled state N|SF|MM1|G|RM1 the "
       "optimal action is NoOp", "optimal action", "match", "mdp")
def spall_noop(facts: MDPFacts) -> Decision:
    """The case study's spalled state N|SF|MM1|G|RM1: NoOp."""
    return _action_is(facts, "N|SF|MM1|G|RM1", "NoOp")


@claim("mdp.jam-rm0-landpract", S_CASE, "After the case study's jam, with the EOD "
       "too short (N|JF|MM0|G|RM0), the optimal action is LandPract", "optimal action",
       "match", "mdp")
def jam_rm0_landpract(facts: MDPFacts) -> Decision:
    """The case study's state after the jam, EOD too short: N|JF|MM0|G|RM0 -> LandPract."""
    return _action_is(facts, "N|JF|MM0|G|RM0", "LandPract")


@claim("case.sequence", S_CASE, "Case study: spall detected at ~161 s, NoOp, jam "
       "detected by the IMM at ~179 s, LandPract, safe landing",
       "events and actions of the flight", "match", "case-study",
       note="the spall and jam times are the scenario's inputs (docs/cma.md); the "
       "detection, the actions and the outcome are the system's")
def case_sequence(doc: dict[str, Any] | None) -> Decision:
    """The case study: spall detected (~161 s), NoOp until the jam, jam detected by the IMM
    (~179 s), then LandPract, a safe landing."""
    if doc is None:
        return Decision(INCONCLUSIVE, {"missing": "case-study/flight.json"})
    actions = [(float(t), a) for t, a in doc.get("actions", [])]
    spall, jam_det = doc.get("spall_time_s"), doc.get("jam_detected_s")
    first = next(((t, a) for t, a in actions if a != "NoOp"), None)
    parts: list[tuple[str, Decision]] = [
        ("spall at ~161 s", threshold(Estimate.exactly(-1.0 if spall is None else spall),
                                      low=CASE_SPALL_S - CASE_TOLERANCE_S,
                                      high=CASE_SPALL_S + CASE_TOLERANCE_S)),
        ("jam detected by the IMM at ~179 s", threshold(
            Estimate.exactly(-1.0 if jam_det is None else jam_det),
            low=CASE_JAM_S - CASE_TOLERANCE_S, high=CASE_JAM_S + CASE_TOLERANCE_S)),
        ("NoOp until the jam is detected", match(
            first is None or jam_det is None or first[0] >= jam_det - 1e-9, True)),
        ("first contingency action", match(None if first is None else first[1], "LandPract")),
        ("landed", match(doc.get("exit_status"), "landed")),
        ("safe", match(bool(doc.get("safe")), True)),
    ]
    d = all_of(parts)
    return Decision(d.verdict, dict(d.numbers, first_contingency=first,
                                    spall_time_s=spall, jam_detected_s=jam_det))


#: the columns of the case study's one-second record the case claims read
CASE_SECONDS = ("t_s", "t_eod_s", "t_remaining_s", "reachability_margin", "current_a",
                "n_working_rotors")
#: the battery current's rise at the jam that counts as the quadrotor's higher draw (the level
#: the case-study tests check), and how many times the nominal one-second EOD decline a one-epoch
#: drop must be to be "unexpectedly low" (a step, not the steady fall)
CURRENT_RISE, EOD_STEP = 0.10, 5.0
#: the seconds on each side of the jam's detection whose median battery current is compared: a
#: median, so that the one sample that falls in the reconfiguration's transient (the mixer
#: switching to four rotors within a tenth of a second) does not stand for the draw
CURRENT_WINDOW_S = 5.0


def read_case_study(folder: Path) -> dict[str, Any] | None:
    """The case study's flight summary (``flight.json``) with its one-second record
    (``seconds.csv``, under ``seconds``: a list of rows of :data:`CASE_SECONDS`), or ``None``
    when the folder holds no case study. A malformed file is one error naming it."""
    import csv
    import io

    path = folder / "flight.json"
    if not path.exists():
        return None
    doc = read_json(path, max_bytes=MAX_DOCUMENT_BYTES, what="flight summary",
                    error=ModelFileError)
    if not isinstance(doc, dict):
        raise ModelFileError(f"{path}: a flight summary is a JSON object")
    table = folder / "seconds.csv"
    if table.exists():
        text = read_text(table, max_bytes=MAX_DOCUMENT_BYTES, what="one-second record",
                         error=ModelFileError)
        rows = list(csv.DictReader(io.StringIO(text)))
        try:
            doc["seconds"] = [{k: float(r[k]) for k in CASE_SECONDS} for r in rows]
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFileError(f"{table}: not the case study's one-second record "
                                 f"({exc})") from None
    return doc


def _around_jam(doc: dict[str, Any] | None
                ) -> tuple[dict[str, Any], dict[str, Any], list[dict[str, Any]]] | Decision:
    """The one-second rows just before and just after the jam's detection, and all rows."""
    if doc is None or not doc.get("seconds"):
        return Decision(INCONCLUSIVE, {"missing": "case-study/flight.json and seconds.csv"})
    t = doc.get("jam_detected_s")
    if t is None:
        return Decision(NOT_REPRODUCED, {"observed": "no jam detected in the case study"})
    rows = doc["seconds"]
    before = [r for r in rows if r["t_s"] <= t]
    after = [r for r in rows if r["t_s"] > t]
    if not before or not after:
        return Decision(INCONCLUSIVE, {"missing": "one-second rows around the jam"})
    return before[-1], after[0], rows


@claim("case.quadrotor-current-rise", S_CASE, "After the jam the hexacopter flies on "
       "as a quadrotor and draws more current from the battery (at least 10 % more)",
       "working rotors and battery current around the jam", "threshold", "case-study")
def case_current_rise(doc: dict[str, Any] | None) -> Decision:
    """After the jam the hexacopter flies on four rotors and draws more current from the
    battery: the median one-second current of the :data:`CURRENT_WINDOW_S` seconds after the
    detection at least :data:`CURRENT_RISE` above that of the same span before it."""
    import statistics

    found = _around_jam(doc)
    if isinstance(found, Decision):
        return found
    _, after, rows = found
    t = float((doc or {})["jam_detected_s"])  # there is one: _around_jam found it
    level_before = statistics.median(r["current_a"] for r in rows
                                     if t - CURRENT_WINDOW_S < r["t_s"] <= t)
    level_after = statistics.median(r["current_a"] for r in rows
                                    if t < r["t_s"] <= t + CURRENT_WINDOW_S)
    rise = level_after / level_before - 1 if level_before > 0 else 0.0
    return all_of([
        ("four rotors after the jam", match(int(after["n_working_rotors"]), 4)),
        ("battery current rises", _at_least_exact(rise, CURRENT_RISE, {
            "median_current_before_a": level_before, "median_current_after_a": level_after,
            "window_s": CURRENT_WINDOW_S})),
    ])


@claim("case.eod-drop-at-jam", S_CASE, "The jam drops the EOD in one step below the "
       "remaining flight time: RM goes from >= 0 to < 0, by a drop at least five times the "
       "nominal one-second decline", "EOD and RM around the jam", "threshold",
       "case-study")
def case_eod_drop(doc: dict[str, Any] | None) -> Decision:
    """The jam drops the EOD in one step below the remaining flight time: RM goes from >= 0 to
    < 0 across the detection, and the one-second EOD drop is at least :data:`EOD_STEP` times
    the nominal one-second decline (the mean over the 10 s before the spall)."""
    found = _around_jam(doc)
    if isinstance(found, Decision):
        return found
    assert doc is not None  # _around_jam found the jam in it
    before, after, rows = found
    spall = doc.get("spall_time_s") or before["t_s"]
    calm = [r for r in rows if spall - 11 <= r["t_s"] <= spall]
    steps = [a["t_eod_s"] - b["t_eod_s"] for a, b in itertools.pairwise(calm)]
    nominal = sum(steps) / len(steps) if steps else 0.0
    drop = before["t_eod_s"] - after["t_eod_s"]
    return all_of([
        ("RM from >= 0 to < 0", match((before["reachability_margin"] >= 0,
                                       after["reachability_margin"] < 0), (True, True))),
        ("a step, not the steady fall", _at_least_exact(
            drop / nominal if nominal > 0 else 0.0, EOD_STEP,
            {"eod_before_s": before["t_eod_s"], "eod_after_s": after["t_eod_s"],
             "nominal_decline_s_per_s": nominal})),
    ])


def _at_least_exact(value: float, low: float, numbers: dict[str, Any]) -> Decision:
    """An exact value at or above ``low``, with the numbers it was computed from."""
    d = threshold(Estimate.exactly(float(value)), low=low)
    return Decision(d.verdict, dict(d.numbers, **numbers))


@claim("tmat-vs-hifi.rates", "Results: Transition Matrix Simulations",
       "The transition-matrix simulations complete more missions and fly more safely "
       "than the high-fidelity ones (the dynamics mismatch)",
       "completion and safety rates", "difference", "tmat+hifi")
def tmat_rates_above_hifi(tables: tuple[CellTable, CellTable]) -> Decision:
    """The transition-matrix simulator completes more and is safer than the high-fidelity one:
    poor battery, the MAP MDP and POMDP pooled over the P_o both simulators hold (the paper's
    values), the True MDP (blind to observations) from one cell; the two simulators' runs are
    independent samples. No single P_o may show the reverse."""
    tmat, hifi = tables
    shared = [p for p in PAPER_P_OBS if any(abs(p - q) < 1e-9 for q in hifi.p_obs)
              and any(abs(p - q) < 1e-9 for q in tmat.p_obs)]
    parts = []
    for pol in ("map-mdp", "pomdp", "true-mdp"):
        p_obs = shared[:1] if pol in BLIND else shared
        for metric in ("completion", "safety"):
            def one(pol: str = pol, metric: str = metric, p_obs: list[float] = p_obs
                    ) -> Decision:
                est: list[Estimate] = []
                for table in (tmat, hifi):
                    cells = [c for c in table if c.policy == pol and c.battery == "P" and c.runs
                             and any(abs(c.p_obs - p) < 1e-9 for p in p_obs)]
                    if not cells:
                        return Decision(INCONCLUSIVE, {"missing": f"{pol} P cells"})
                    k = sum(round(c.completed if metric == "completion" else c.safety_count)
                            for c in cells)
                    est.append(Estimate.rate(k, sum(c.runs or 0 for c in cells),
                                             cell=(pol, -1.0, "P")))
                pooled = greater(est[0], est[1], margin=MARGIN, why=MARGIN_WHY)
                reversed_at = []
                for p in p_obs:
                    a, b = tmat.get(pol, p, "P"), hifi.get(pol, p, "P")
                    if a is not None and b is not None and greater(
                            b.metric(metric), a.metric(metric),
                            margin=MARGIN).verdict == REPRODUCED:
                        reversed_at.append(p)
                if reversed_at:
                    return Decision(NOT_REPRODUCED, dict(pooled.numbers,
                                                         reversed_at_p_obs=reversed_at))
                return pooled
            parts.append(part(f"{pol} {metric}", one))
    return all_of(parts)


#: the rate, per flight-hour, above which the simulator is said to produce a transition (the
#: 95 % lower Poisson bound of the observed rate must exceed it): one per 100 flight-hours, so
#: that a single stray transition in a campaign of a few hundred flight-hours cannot decide it
TRANSITION_RATE_THRESHOLD = 0.01


def _motor(s: int) -> str | None:
    parts = STATE_NAMES[s].split("|")
    return parts[1] if len(parts) == 5 else None


@claim("hifi.unsupported-transitions", "Discussion: Policy Evaluation using High "
       "Fidelity Simulations", "The high-fidelity simulator goes directly from no fault "
       "to a jam fault, a transition the MDP's transition matrix does not allow: at "
       "least one NF -> JF decision per 100 flight-hours",
       "NF -> JF transitions per flight-hour", "threshold", "hifi+mdp")
def unsupported_transitions(data: tuple[np.ndarray, MDPFacts]) -> Decision:
    """The high-fidelity flights go directly from no fault to a jam fault (NF -> JF), a
    transition the paper's model gives probability zero (its motor chain goes NF -> SF -> JF):
    the rate of NF -> JF decisions per flight-hour (one decision per second), decided by its
    95 % lower Poisson bound against :data:`TRANSITION_RATE_THRESHOLD`. Every other
    zero-probability transition family the flights went through is reported with its count
    and rate, by the motor-health change it makes."""
    from scipy.stats import chi2

    counts, facts = data
    if not counts.sum():
        return Decision(INCONCLUSIVE, {"missing": "the flights recorded no abstract transitions"})
    t = facts.mdp.transitions
    zero = counts * (t == 0.0)
    total = int(counts.sum())
    hours = total / 3600.0
    families: dict[str, int] = {}
    for a, s, s2 in zip(*np.nonzero(zero), strict=True):
        key = f"{_motor(s) or STATE_NAMES[s]} -> {_motor(s2) or STATE_NAMES[s2]}"
        families[key] = families.get(key, 0) + int(zero[a, s, s2])
    nf_jf = sum(int(counts[a, s, s2]) for a, s, s2 in zip(*np.nonzero(counts), strict=True)
                if _motor(s) == "NF" and _motor(s2) == "JF")
    low = 0.0 if nf_jf == 0 else float(chi2.ppf(0.025, 2 * nf_jf) / 2) / hours
    high = float(chi2.ppf(0.975, 2 * nf_jf + 2) / 2) / hours
    est = Estimate(nf_jf / hours, low, high, total)
    if low > TRANSITION_RATE_THRESHOLD:
        verdict = REPRODUCED
    elif high <= TRANSITION_RATE_THRESHOLD:
        verdict = NOT_REPRODUCED
    else:
        verdict = INCONCLUSIVE
    top = sorted(((int(zero[a, s, s2]), facts.mdp.actions[a], STATE_NAMES[s], STATE_NAMES[s2])
                  for a, s, s2 in zip(*np.nonzero(zero), strict=True)), reverse=True)[:5]
    return Decision(verdict, {
        "test": "threshold", "estimate": est.as_dict(), "per": "flight-hour",
        "threshold": TRANSITION_RATE_THRESHOLD, "flight_hours": hours, "transitions": total,
        "no_fault_to_jam": nf_jf, "no_fault_to_jam_per_flight_hour": nf_jf / hours,
        "zero_probability": {k: {"count": n, "per_flight_hour": n / hours}
                             for k, n in sorted(families.items(), key=lambda kv: -kv[1])},
        "top": [{"count": n, "action": a, "from": s, "to": s2} for n, a, s, s2 in top]})


OTHER_CLAIMS: dict[str, ClaimDef] = claim.defs

#: every claim, in ledger order
ALL_CLAIMS: dict[str, ClaimDef] = {**OTHER_CLAIMS, **TMAT_CLAIMS, **HIFI_CLAIMS}
ORDER: tuple[str, ...] = (
    *[k for k in OTHER_CLAIMS if k.startswith("mdp.")], *TMAT_CLAIMS,
    "tmat-vs-hifi.rates", *HIFI_CLAIMS, "hifi.unsupported-transitions", "case.sequence",
    "case.quadrotor-current-rise", "case.eod-drop-at-jam")


@dataclass
class Ledger:
    """The evaluated claims of one folder under one model config."""

    model: str
    folder: str
    claims: list[Claim]
    meta: dict[str, Any] = field(default_factory=dict)

    def counts(self, reading: str | None = None) -> dict[str, int]:
        """How many claims have each verdict, fit targets counted apart (``fitted``): a claim the
        config was fitted to is never counted as reproduced. ``reading``: count the campaign
        claims' verdicts under that safety reading instead of their headline one."""
        def verdict(c: Claim) -> str:
            if reading and c.readings and reading in c.readings:
                return str(c.readings[reading]["verdict"])
            return c.verdict
        out = {v: sum(verdict(c) == v and not c.fitted for c in self.claims) for v in VERDICTS}
        out["fitted"] = sum(c.fitted for c in self.claims)
        return out

    def reproduced_fraction(self) -> float:
        """Reproduced claims over the claims that are not fit targets."""
        free = [c for c in self.claims if not c.fitted]
        return sum(c.verdict == REPRODUCED for c in free) / len(free) if free else 0.0

    def as_json(self) -> dict[str, Any]:
        """The ledger as JSON (``uascma claims --json``)."""
        return {"model": self.model, "folder": self.folder, "meta": self.meta,
                "counts": self.counts(),
                "counts_by_reading": {r: self.counts(reading=r) for r in READINGS},
                "claims": [c.as_dict() for c in self.claims]}

    def markdown(self, heading: str = "##") -> str:
        """The ledger as Markdown (:func:`uascma.claims.render.ledger_markdown`)."""

        return ledger_markdown(self, heading)

    def html(self) -> str:
        """The ledger as an HTML section."""

        return ledger_html(self)


def _missing(defn: ClaimDef, what: str, model: str) -> Claim:
    return defn.missing(what, model)


def _campaign_folders(folder: Path) -> dict[str, Path]:
    """``{"tmat": path, "hifi": path}`` of the campaign stores a folder holds (a reproduce
    folder, or one campaign folder); raises a one-line error for anything else."""

    if not folder.is_dir():
        raise UascmaError(f"{folder}: no such folder")
    found: dict[str, Path] = {}
    for sim in ("tmat", "hifi"):
        if (folder / sim / ResultStore.FILE).exists():
            found[sim] = folder / sim
    if not found and (folder / ResultStore.FILE).exists():
        try:
            with open_existing(folder) as store:
                sim = store.meta().get("spec", {}).get("simulator")
        except sqlite3.DatabaseError as exc:
            raise UascmaError(f"{folder / ResultStore.FILE}: not a readable campaign store "
                              f"({exc})") from None
        if sim not in ("tmat", "hifi"):
            raise UascmaError(f"{folder}: campaign store without a simulator in its metadata")
        found[sim] = folder
    if not found:
        raise UascmaError(f"{folder}: not a reproduce or campaign folder (no tmat/, hifi/ or "
                          "results.sqlite with runs)")
    return found


#: the safety reading a campaign claim's verdict is headlined in: the paper defines its safety
#: metric as "terminate action avoided, landing successful", and its transition-matrix figure
#: uses "the same metrics" as the high-fidelity ones; every claim is decided under both readings
#: (``Claim.readings``)
HEADLINE_READING = "safe"
HEADLINE_READING_QUOTES = (*SAFETY_READINGS["Simulations: Policies and Policy Evaluation"],
                           *SAFETY_READINGS["Results: Transition Matrix Simulations"])


def _evaluate_campaign_claim(d: ClaimDef, tables: dict[str, CellTable], folder: Path,
                             label: str) -> Claim:
    """A claim read from the campaigns' tables (``tmat``, ``hifi`` or both)."""
    if d.source in ("tmat", "hifi"):
        t = tables.get(d.source)
        return (d.evaluate(t, model=label) if t is not None and len(t)
                else _missing(d, f"no {d.source} campaign in {folder}", label))
    if "tmat" in tables and "hifi" in tables:
        return d.evaluate((tables["tmat"], tables["hifi"]), model=label)
    return _missing(d, "needs both campaigns", label)


#: the high-fidelity campaign settings a stored spec may leave out, with the value they then
#: take (docs/campaigns.md): a spec that names the default is the same campaign
HIFI_SETTING_DEFAULTS: dict[str, Any] = {"landing": LANDING_MODES[0], "observation_hold_s": 1.0}


def campaign_settings(spec: dict[str, Any]) -> dict[str, Any]:
    """What a stored campaign spec says its flights were flown with: its size, seed, P_o and
    batteries, and its simulator's table (``[hifi]``, with the defaults of the keys it leaves
    out, or ``[tmat]``)."""
    sim = spec.get("simulator")
    table = dict(spec.get(sim, {})) if sim in ("hifi", "tmat") else {}
    if sim == "hifi":
        table = {**HIFI_SETTING_DEFAULTS, **table}
    return {"runs_per_cell": spec.get("runs_per_cell"), "master_seed": spec.get("master_seed"),
            "p_obs": spec.get("p_obs"), "batteries": spec.get("batteries"), sim or "simulator":
            table}


def _decided_on(source: str, meta: dict[str, Any], case: dict[str, Any] | None) -> dict[str, Any]:
    """A claim's :attr:`~uascma.claims.core.Claim.decided_on`: the model config and the
    campaigns (or the case study) its source reads."""
    out: dict[str, Any] = {"config": meta.get("config")}
    for sim in ("tmat", "hifi"):
        if sim in source.split("+") and sim in meta:
            out[sim] = {"campaign": meta[sim]["campaign"], **meta[sim]["settings"]}
    drawn = (case or {}).get("case_study")
    if source == "case-study" and isinstance(drawn, dict):
        out["case_study"] = {k: drawn[k] for k in ("case", "seed", "policy", "p_obs", "battery",
                                                   "scenario") if k in drawn}
    return out


def evaluate_folder(folder: str | Path, model: str | None = None,
                    config: str | Path | None = None,
                    ids: Sequence[str] | None = None) -> Ledger:
    """Evaluate every claim (or ``ids``) on a reproduce folder (or one campaign folder).

    ``config``: the model config whose MDP the MDP claims and the mechanisms read (default: the
    campaigns' ``model_config``, else the paper's); ``model``: the label written on every claim
    (default: the config's name).
    """

    folder = Path(folder)
    stores = _campaign_folders(folder)
    tables: dict[str, CellTable] = {}
    meta: dict[str, Any] = {"evaluated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")}
    spec_config = None
    counts = None
    for sim, path in stores.items():
        try:
            with open_existing(path) as store:
                m = store.meta()
                tables[sim] = CellTable.from_store(store)
                if sim == "hifi":
                    from uascma.model.states import ACTIONS, STATE_NAMES

                    counts = store.transition_counts(len(STATE_NAMES), len(ACTIONS))
        except sqlite3.DatabaseError as exc:
            raise UascmaError(f"{path / 'results.sqlite'}: not a readable campaign store "
                              f"({exc})") from None
        spec = m.get("spec", {})
        spec_config = spec_config or spec.get("model_config")
        meta[sim] = {"campaign": spec.get("name"), "runs": tables[sim].total_runs(),
                     "cells": len(tables[sim]), "config_sha256": m.get("config_sha256"),
                     "version": m.get("version"), "settings": campaign_settings(spec)}
    if all(len(t) == 0 for t in tables.values()):
        raise UascmaError(f"{folder}: the campaigns hold no finished runs")
    facts = mdp_facts(config if config is not None else spec_config)
    fit_targets = set(getattr(facts.config, "fit_targets", ()))
    label = model or facts.label
    meta["config"] = str(config or spec_config or "paper.toml (packaged)")
    case = read_case_study(folder / "case-study")

    claims = []
    under = {r: {sim: t.under(r) for sim, t in tables.items()} for r in READINGS}
    for cid in (ids or ORDER):
        d = ALL_CLAIMS[cid]
        if d.source in ("tmat", "hifi", "tmat+hifi"):
            by_reading = {r: _evaluate_campaign_claim(d, under[r], folder, label)
                          for r in READINGS}
            c = by_reading[HEADLINE_READING].with_readings(HEADLINE_READING, by_reading)
        elif d.source == "hifi+mdp":
            c = (d.evaluate((counts, facts), model=label) if counts is not None
                 else _missing(d, f"no hifi campaign in {folder}", label))
        elif d.source == "mdp":
            c = d.evaluate(facts, model=label)
        else:
            c = d.evaluate(case, model=label)
        if c.verdict == NOT_REPRODUCED:
            found = explain(c, folder=folder, stores=stores,
                            tables=under.get(c.reading or "no_failure", tables), facts=facts)
            if found is not None:
                c = c.with_mechanism(*found)
        if cid in fit_targets:
            c = c.as_fitted()
        claims.append(c.with_decided_on(_decided_on(d.source, meta, case)))
    meta["safety_reading"] = {"headline": HEADLINE_READING, "readings": list(READINGS),
                              "quotes": [{"line": q.line, "text": q.text}
                                         for q in HEADLINE_READING_QUOTES]}
    meta["fit_targets"] = sorted(fit_targets)
    return Ledger(label, str(folder), claims, meta)


__all__ = ["ALL_CLAIMS", "LANDINGS", "ORDER", "OTHER_CLAIMS", "WORKED_STATE", "Ledger",
           "MDPFacts", "evaluate_folder", "mdp_facts"]
