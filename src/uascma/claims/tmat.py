"""The paper's transition-matrix findings as pure predicates over a per-cell table.

Section "Transition Matrix Simulations" (Fig. tmat: poor battery health, 5000 runs of 100 steps
per cell) and the discussion's P_MinMax statistics (60 000 MAP MDP runs: 5000 per battery health
and P_o in {1.0, 0.9, 0.8, 0.6}). Every predicate takes a :class:`~uascma.claims.table.CellTable`
of any model (a campaign, a sweep, exact absorbing-chain values) and returns a
:class:`~uascma.claims.decide.Decision`; :func:`evaluate_tmat_claims` turns them into
:class:`~uascma.claims.core.Claim` records labelled with the model.

The numbers the tests are decided on are the module constants below; each decision carries them.
A cell the table does not hold makes its part ``inconclusive`` (listed under ``missing``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from uascma.claims.core import Claim, ClaimDef, ClaimRegistry
from uascma.claims.decide import (
    INCONCLUSIVE,
    NOT_REPRODUCED,
    REPRODUCED,
    Decision,
    Estimate,
    all_of,
    any_of,
    equivalence,
    greater,
    non_inferiority,
    threshold,
)
from uascma.claims.table import Cell, CellTable, part, pooled_p_minmax

S_TMAT = "Results: Transition Matrix Simulations (Fig. tmat)"
S_PMM = "Discussion: Policy Evaluation using Transition Matrix Simulations (Eq. 10)"

#: the claims of this module, in the order they are declared below
claim = ClaimRegistry()

#: the battery health of the paper's transition-matrix figure
FIGURE_BATTERIES: tuple[str, ...] = ("P",)
#: the P_o values the paper reports (a campaign may run more, e.g. 0.7: they are shown, but no
#: claim is decided on a P_o the paper does not state)
PAPER_P_OBS: tuple[float, ...] = (1.0, 0.9, 0.8, 0.6)
#: reward bounds: the paper plots 2-sigma standard-error bounds
K_SEM = 2.0
#: equivalence margin of two mean rewards, as a fraction of |True MDP's mean reward| (same
#: battery)
REWARD_MARGIN_FRACTION = 0.02
REWARD_MARGIN_WHY = ("the figure draws rewards with 2-sigma standard-error bounds, which at "
                     "5000 runs are a few hundredths wide; 2 % of the True MDP's reward is the "
                     "difference such bounds would separate visibly, the least the text could "
                     "have called comparable")
#: equivalence margin of two rates ("similar" completion or safety)
RATE_EQUIVALENCE_MARGIN = 0.03
RATE_EQUIVALENCE_WHY = ("at 5000 runs a rate's 95 % half-width is at most 0.014, and the "
                        "caption warns that the axes are at different scales (the rates span a "
                        "narrow range): about two half-widths, 0.03, is what would separate "
                        "two points visibly")
#: the smallest rate difference that matters: a difference whose 95 % interval lies at or
#: below it refutes "more"/"fewer"; "at least as safe" tolerates a shortfall up to it
RATE_MARGIN = 0.01
#: P_MinMax design and targets (paper: mean 0.991, std 0.031, min 0.5073; tolerances: docs/tmat.md)
PMINMAX_P_OBS: tuple[float, ...] = (1.0, 0.9, 0.8, 0.6)
PMINMAX_BATTERIES: tuple[str, ...] = ("G", "M", "P")
PMINMAX_PAPER = {"mean": 0.991, "std": 0.031, "min": 0.5073, "runs": 60000}
PMINMAX_BANDS = {"mean": (0.986, 0.996), "std": (0.016, 0.046), "min": (0.40, 0.62)}


def _reward_margin(table: CellTable, battery: str) -> float:
    ref = [c for c in table if c.policy == "true-mdp" and c.battery == battery]
    return REWARD_MARGIN_FRACTION * abs(ref[0].reward_mean) if ref else 0.0


def _reward_pair(table: CellTable, a: tuple[str, float], b: tuple[str, float],
                 battery: str) -> Decision:
    ca, cb = table.require(a[0], a[1], battery), table.require(b[0], b[1], battery)
    return equivalence(ca.reward(K_SEM), cb.reward(K_SEM),
                       margin=_reward_margin(table, battery), why=REWARD_MARGIN_WHY)


def paper_p_obs(table: CellTable) -> tuple[float, ...]:
    """The table's P_o values the paper reports (:data:`PAPER_P_OBS`), highest first."""
    return tuple(p for p in table.p_obs if any(abs(p - q) < 1e-9 for q in PAPER_P_OBS))


def _partial_p_obs(table: CellTable) -> tuple[float, ...]:
    return tuple(p for p in paper_p_obs(table) if p < 1.0)


def _rates_equivalent(a: Cell, b: Cell) -> Decision:
    return all_of([(m, equivalence(a.metric(m), b.metric(m), margin=RATE_EQUIVALENCE_MARGIN,
                                   why=RATE_EQUIVALENCE_WHY)) for m in ("completion", "safety")])


def _more_conservative(a: Cell, b: Cell) -> Decision:
    """``b`` is the more conservative of two cells: completes fewer, at least as safe."""
    return all_of([
        ("completes fewer", greater(a.completion, b.completion, margin=RATE_MARGIN)),
        ("at least as safe", non_inferiority(b.safety, a.safety, margin=RATE_MARGIN))])


# -- the predicates ---------------------------------------------------------------------------


@claim("tmat.map-pomdp-reward", S_TMAT,
       "MAP MDP and POMDP earn comparable mean reward at every P_o (poor battery)",
       "mean undiscounted reward", "tost", "tmat")
def map_pomdp_reward(table: CellTable, batteries: Sequence[str] = FIGURE_BATTERIES) -> Decision:
    """MAP MDP and POMDP: mean rewards equivalent (TOST, paired by run) at every P_o."""
    return all_of([part(f"{b} P_o {p:g}",
                         lambda p=p, b=b: _reward_pair(table, ("map-mdp", p), ("pomdp", p), b))
                   for b in batteries for p in paper_p_obs(table)])


@claim("tmat.map-pomdp-rates", S_TMAT,
       "With a poor battery, at every P_o MAP MDP and POMDP have similar completion and "
       "safety, except in cells where the POMDP is the more conservative (completes "
       "fewer, at least as safe)", "completion and safety rates", "tost", "tmat")
def map_pomdp_rates(table: CellTable, batteries: Sequence[str] = FIGURE_BATTERIES) -> Decision:
    """MAP MDP and POMDP have similar completion and safety at every P_o, except in cells where
    the POMDP is the more conservative (the paper's exception): each cell is either equivalent
    in both rates (TOST) or shows the POMDP completing fewer and at least as safe; and the
    similar cells are the majority (similarity is the rule, the exception the exception)."""
    cells, similar, need = [], [], []
    for b in batteries:
        for p in paper_p_obs(table):
            def one(p: float = p, b: str = b) -> Decision:
                m, q = table.require("map-mdp", p, b), table.require("pomdp", p, b)
                return any_of([("similar", _rates_equivalent(m, q)),
                               ("POMDP more conservative", _more_conservative(m, q))])
            label, d = part(f"{b} P_o {p:g}", one)
            cells.append((label, d))
            similar.append(d.numbers.get("similar", {}).get("verdict", INCONCLUSIVE))
            need.append(d.runs_needed)
    n = len(similar)
    shown, refuted = similar.count(REPRODUCED), similar.count(NOT_REPRODUCED)
    majority = (REPRODUCED if shown > n / 2 else NOT_REPRODUCED if refuted >= n / 2
                else INCONCLUSIVE)
    known = [r for r in need if r is not None]
    return all_of([*cells, ("similar in most cells", Decision(majority, {
        "similar": shown, "not similar": refuted, "of": n},
        max(known) if majority == INCONCLUSIVE and known else None))])


@claim("tmat.pomdp-conservative", S_TMAT,
       "Where MAP MDP and POMDP differ, the POMDP is more conservative: fewer completions, "
       "at least as safe", "completion and safety rates", "difference", "tmat")
def pomdp_more_conservative(table: CellTable,
                            batteries: Sequence[str] = FIGURE_BATTERIES) -> Decision:
    """Where MAP MDP and POMDP differ, the POMDP completes fewer and is at least as safe: some
    cell shows it (MAP completes more, POMDP not less safe), and no cell shows the POMDP
    completing significantly more."""
    exists, against = [], []
    for b in batteries:
        for p in paper_p_obs(table):
            def conservative(p: float = p, b: str = b) -> Decision:
                return _more_conservative(table.require("map-mdp", p, b),
                                          table.require("pomdp", p, b))

            def aggressive(p: float = p, b: str = b) -> Decision:
                m, q = table.require("map-mdp", p, b), table.require("pomdp", p, b)
                return greater(q.completion, m.completion, margin=RATE_MARGIN)
            exists.append(part(f"{b} P_o {p:g}", conservative))
            against.append(part(f"{b} P_o {p:g}", aggressive))
    found = any_of(exists)
    contrary = [label for label, d in against if d.verdict == REPRODUCED]
    numbers = {"parts": found.numbers, "pomdp_completes_more_in": contrary}
    if contrary:
        return Decision(NOT_REPRODUCED, numbers)
    return Decision(found.verdict, numbers, found.runs_needed)


@claim("tmat.obs-safe-inefficient", S_TMAT,
       "Below full observability the Obs MDP is safe but inefficient: it completes fewer "
       "missions than the MAP MDP and the POMDP and is at least as safe",
       "completion and safety rates", "difference", "tmat")
def obs_safe_inefficient(table: CellTable,
                         batteries: Sequence[str] = FIGURE_BATTERIES) -> Decision:
    """At every P_o < 1 the Obs MDP completes fewer missions than the MAP MDP and the POMDP
    and is at least as safe as each."""
    return all_of([part(f"{b} P_o {p:g} vs {pol}", lambda p=p, b=b, pol=pol: _more_conservative(
        table.require(pol, p, b), table.require("obs-mdp", p, b)))
        for b in batteries for p in _partial_p_obs(table) for pol in ("map-mdp", "pomdp")])


@claim("tmat.near-optimal", S_TMAT,
       "At full observability MAP MDP and POMDP earn the reward of the True MDP and of "
       "NoOp (near-optimal)", "mean undiscounted reward", "tost", "tmat")
def near_optimal_full_obs(table: CellTable,
                          batteries: Sequence[str] = FIGURE_BATTERIES) -> Decision:
    """At P_o 1 the MAP MDP and POMDP earn the reward of the True MDP and of NoOp (equivalent
    within the reward margin)."""
    parts = []
    for b in batteries:
        for pol in ("map-mdp", "pomdp"):
            for ref in ("true-mdp", "noop"):
                parts.append(part(f"{b} {pol} vs {ref}", lambda pol=pol, ref=ref, b=b:
                                   _reward_pair(table, (pol, 1.0), (ref, 1.0), b)))
    return all_of(parts)


@claim("tmat.beat-obs-reward", S_TMAT,
       "Below full observability MAP MDP and POMDP earn substantially more reward than "
       "the Obs MDP", "mean undiscounted reward", "difference", "tmat")
def beat_obs_reward(table: CellTable, batteries: Sequence[str] = FIGURE_BATTERIES) -> Decision:
    """At every P_o < 1 the MAP MDP and POMDP earn more reward than the Obs MDP (by more than
    the reward margin: "substantially")."""
    parts = []
    for b in batteries:
        for p in _partial_p_obs(table):
            for pol in ("map-mdp", "pomdp"):
                def one(p: float = p, b: str = b, pol: str = pol) -> Decision:
                    return greater(table.require(pol, p, b).reward(K_SEM),
                                   table.require("obs-mdp", p, b).reward(K_SEM),
                                   margin=_reward_margin(table, b))
                parts.append(part(f"{b} P_o {p:g} {pol}", one))
    return all_of(parts)


@claim("tmat.reward-not-rates", S_TMAT,
       "Comparable reward does not mean comparable safety or efficiency: some pair of "
       "policies earns equivalent reward with different completion or safety rates",
       "mean reward and rates", "tost", "tmat")
def reward_not_rates(table: CellTable, batteries: Sequence[str] = FIGURE_BATTERIES
                     ) -> Decision:
    """Comparable reward does not mean comparable rates: in some cell two policies earn
    equivalent reward while their completion or safety rates differ (MAP MDP vs POMDP at every
    P_o; each of them vs the True MDP at P_o 1). A union over the pairs (Holm)."""
    pairs = [(p, "map-mdp", "pomdp") for p in paper_p_obs(table)]
    pairs += [(1.0, pol, "true-mdp") for pol in ("map-mdp", "pomdp") if 1.0 in table.p_obs]
    parts = []
    for b in batteries:
        for p, x, y in pairs:
            def one(p: float = p, x: str = x, y: str = y, b: str = b) -> Decision:
                cx, cy = table.require(x, p, b), table.require(y, p, b)
                rates = any_of([
                    (f"{m} differs", any_of([
                        (f"{x} more", greater(cx.metric(m), cy.metric(m),
                                              margin=RATE_MARGIN)),
                        (f"{y} more", greater(cy.metric(m), cx.metric(m),
                                              margin=RATE_MARGIN))]))
                    for m in ("completion", "safety")])
                return all_of([("reward equivalent", _reward_pair(table, (x, p), (y, p), b)),
                               ("rates differ", rates)])
            parts.append(part(f"{b} P_o {p:g} {x} vs {y}", one))
    return any_of(parts)


def _pooled(table: CellTable) -> tuple[dict[str, Any], tuple[Any, ...] | None]:
    cells = [table.get("map-mdp", p, b) for p in PMINMAX_P_OBS for b in PMINMAX_BATTERIES]
    have = [c for c in cells if c is not None]
    pooled = pooled_p_minmax(have)
    info = {"cells": len(have), "cells_expected": len(cells), "paper": PMINMAX_PAPER}
    return info, pooled


def _pminmax(table: CellTable, stat: str) -> Decision:
    info, pooled = _pooled(table)
    if pooled is None:
        return Decision(INCONCLUSIVE, dict(info, missing="no MAP MDP cell with P_MinMax"))
    p, n = pooled
    low, high = PMINMAX_BANDS[stat]
    if stat == "mean":
        e = Estimate.mean(p.mean, p.std / n ** 0.5, n, K_SEM)
    elif stat == "std":  # normal-theory SE of a sample std: s / sqrt(2 (n - 1))
        se = p.std / (2 * (n - 1)) ** 0.5 if n > 1 else float("inf")
        e = Estimate.mean(p.std, se, n, K_SEM)
    else:  # a sample minimum has no symmetric interval: decided as is
        e = Estimate(p.min, p.min, p.min, None)
    d = threshold(e, low=low, high=high)
    numbers = dict(d.numbers, **info, runs=n, pooled={"mean": p.mean, "std": p.std,
                                                       "min": p.min})
    if d.verdict != INCONCLUSIVE and info["cells"] < info["cells_expected"]:
        return Decision(INCONCLUSIVE, numbers, None)
    return Decision(d.verdict, numbers, d.runs_needed)


@claim("tmat.pminmax-mean", S_PMM,
       "P_MinMax over the 60 000 MAP MDP runs has mean 0.991", "P_MinMax mean",
       "threshold", "tmat")
def pminmax_mean(table: CellTable) -> Decision:
    """P_MinMax mean over the paper's design in 0.991 +- 0.005."""
    return _pminmax(table, "mean")


@claim("tmat.pminmax-std", S_PMM,
       "P_MinMax over the 60 000 MAP MDP runs has standard deviation 0.031",
       "P_MinMax standard deviation", "threshold", "tmat")
def pminmax_std(table: CellTable) -> Decision:
    """P_MinMax standard deviation in 0.031 +- 0.015."""
    return _pminmax(table, "std")


@claim("tmat.pminmax-min", S_PMM,
       "P_MinMax over the 60 000 MAP MDP runs has minimum 0.5073", "P_MinMax minimum",
       "threshold", "tmat")
def pminmax_min(table: CellTable) -> Decision:
    """P_MinMax minimum in [0.40, 0.62] (the paper: 0.5073)."""
    return _pminmax(table, "min")


TMAT_CLAIMS: dict[str, ClaimDef] = claim.defs


def evaluate_tmat_claims(table: CellTable, model: str = "paper",
                         ids: Sequence[str] | None = None) -> list[Claim]:
    """Every transition-matrix claim (or those of ``ids``) on ``table``, labelled ``model``."""
    return [TMAT_CLAIMS[i].evaluate(table, model=model) for i in (ids or TMAT_CLAIMS)]


__all__ = [
    "FIGURE_BATTERIES",
    "K_SEM",
    "PAPER_P_OBS",
    "PMINMAX_BANDS",
    "PMINMAX_BATTERIES",
    "PMINMAX_PAPER",
    "PMINMAX_P_OBS",
    "RATE_EQUIVALENCE_MARGIN",
    "RATE_MARGIN",
    "REWARD_MARGIN_FRACTION",
    "TMAT_CLAIMS",
    "beat_obs_reward",
    "evaluate_tmat_claims",
    "map_pomdp_rates",
    "map_pomdp_reward",
    "near_optimal_full_obs",
    "obs_safe_inefficient",
    "paper_p_obs",
    "pminmax_mean",
    "pminmax_min",
    "pminmax_std",
    "pomdp_more_conservative",
]
