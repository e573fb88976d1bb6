"""The paper's high-fidelity findings as predicates over a per-cell table.

Sections "Original Flight Plan Completion Rate vs Safety" (Figs. FvsSP, FvsSM, FvsSG) and "CMA
Performance based on Battery Health" (Fig. ObsMissSafety), and the discussion of both: 35
flights per cell in the paper. Rates carry 95 % Wilson intervals; at 35 flights a half-width is
up to 0.16, so the margins here are coarser than the transition-matrix ones, and an equivalence
("comparable", "similar", "converges") needs more flights than the paper flew to be shown with
the power :data:`uascma.claims.decide.POWER`: at the paper's size such a claim is, honestly,
inconclusive, and the decision says how many flights per cell would settle it.
"""

from __future__ import annotations

from collections.abc import Sequence

from uascma.claims.core import Claim, ClaimDef, ClaimRegistry
from uascma.claims.decide import (
    Decision,
    Estimate,
    all_of,
    any_of,
    equivalence,
    greater,
    non_inferiority,
    threshold,
    trend,
)
from uascma.claims.table import Cell, CellTable, part
from uascma.claims.tmat import paper_p_obs

S_FVS = "Results: Original Flight Plan Completion Rate vs Safety (Figs. FvsSP, FvsSM, FvsSG)"
S_BH = "Results: CMA Performance based on Battery Health (Fig. ObsMissSafety)"
S_DIS = "Discussion: Policy Evaluation using High Fidelity Simulations"

#: the claims of this module, in the order they are declared below
claim = ClaimRegistry()

#: equivalence margin of two high-fidelity rates
EQUIVALENCE_MARGIN = 0.15
EQUIVALENCE_WHY = ("the high-fidelity figures plot 35-flight rates whose 95 % intervals are "
                   "about +-0.16 wide; markers closer than 0.15 are what the text calls "
                   "comparable or similar, and a difference beyond it would show as separated "
                   "markers")
#: the smallest completion or safety difference that matters at the high-fidelity sizes: a
#: shortfall up to it is tolerated by "at least as", and "substantially more" needs more
MARGIN = 0.1
MARGIN_WHY = ("one tenth of the rate axis: the smallest gap between two markers of the "
              "high-fidelity figures the text comments on")
#: "nearly zero flights": at most this completion rate
NEARLY_ZERO = 0.1
#: "roughly 40 %": 0.4 +- 0.15, the 95 % half-width of a 35-flight rate at 0.4
ABOUT_40 = (0.25, 0.55)
CMA = ("true-mdp", "obs-mdp", "map-mdp", "pomdp")
BELIEF = ("map-mdp", "pomdp")


#: policies that read no observation: their cells at every P_o fly the same runs from the same
#: draws, so they are replicates of one another, not independent samples
BLIND = ("noop", "true-mdp")


def _blind(table: CellTable, policy: str, battery: str, metric: str) -> Estimate:
    """An observation-blind policy's rate for a battery: its cell at the highest P_o (its other
    cells repeat the same runs, so pooling them would count each run several times)."""
    for p in table.p_obs:
        c = table.get(policy, p, battery)
        if c is not None:
            return c.metric(metric)
    table.require(policy, 1.0, battery)  # raises the missing-cell marker
    raise AssertionError("unreachable")


def _rate(c: Cell, metric: str) -> Estimate:
    return c.metric(metric)


def _equivalent(a: Estimate, b: Estimate) -> Decision:
    return equivalence(a, b, margin=EQUIVALENCE_MARGIN, why=EQUIVALENCE_WHY)


def _more(a: Estimate, b: Estimate) -> Decision:
    return greater(a, b, margin=MARGIN, why=MARGIN_WHY)


def _at_least(a: Estimate, b: Estimate) -> Decision:
    return non_inferiority(a, b, margin=MARGIN, why=MARGIN_WHY)


@claim("hifi.obs-nearly-zero", S_FVS, "Below full observability the Obs MDP completes "
       "nearly zero flights (at most 10 %), every battery health", "completion rate",
       "threshold", "hifi")
def obs_nearly_zero(table: CellTable) -> Decision:
    """Below full observability the Obs MDP completes nearly zero flights (every battery)."""
    return all_of([part(f"{b} P_o {p:g}", lambda p=p, b=b: threshold(
        table.require("obs-mdp", p, b).completion, low=0.0, high=NEARLY_ZERO))
        for b in table.batteries for p in paper_p_obs(table) if p < 1.0])


@claim("hifi.obs-safest-low-obs", S_BH, "At P_o 0.6 the Obs MDP appears the safest "
       "policy (it lands early)", "safety rate", "non-inferiority", "hifi")
def obs_safest_low_obs(table: CellTable) -> Decision:
    """At P_o 0.6 the Obs MDP is at least as safe as every other policy."""
    parts = []
    for b in table.batteries:
        for other in ("true-mdp", "map-mdp", "pomdp", "noop"):
            parts.append(part(f"{b} vs {other}", lambda b=b, o=other: _at_least(
                table.require("obs-mdp", 0.6, b).safety, table.require(o, 0.6, b).safety)))
    return all_of(parts)


@claim("hifi.noop-completes-most", S_DIS, "NoOp completes at least as many original "
       "plans as every contingency policy, except the belief policies with a good battery "
       "below full observability", "completion rate", "non-inferiority", "hifi")
def noop_completes_most(table: CellTable) -> Decision:
    """NoOp completes at least as many original plans as every contingency policy, except the
    belief policies with a good battery below full observability (the paper's own exception:
    there the POMDP outperforms NoOp)."""
    return all_of([part(f"{b} P_o {p:g} vs {o}", lambda p=p, b=b, o=o: _at_least(
        table.require("noop", p, b).completion, table.require(o, p, b).completion))
        for b in table.batteries for p in paper_p_obs(table) for o in CMA
        if not (b == "G" and p < 1.0 and o in BELIEF)])


@claim("hifi.noop-least-safe", S_DIS, "NoOp has the worst safety rate (the lower "
       "bound)", "safety rate", "non-inferiority", "hifi")
def noop_least_safe(table: CellTable) -> Decision:
    """NoOp is the least safe policy (every battery and P_o, up to the margin)."""
    return all_of([part(f"{b} P_o {p:g} vs {o}", lambda p=p, b=b, o=o: _at_least(
        table.require(o, p, b).safety, table.require("noop", p, b).safety))
        for b in table.batteries for p in paper_p_obs(table) for o in CMA])


@claim("hifi.completion-falls-with-battery", S_BH, "At full observability every policy "
       "completes fewer flights as the battery degrades (G above P, no step reversed)",
       "completion rate", "ordering", "hifi")
def completion_falls_with_battery(table: CellTable) -> Decision:
    """At full observability every policy completes fewer flights as the battery degrades:
    G completes more than P, and neither step goes the other way by more than the margin."""
    parts = []
    for pol in (*CMA, "noop"):
        def one(pol: str = pol) -> Decision:
            g, m, p = (table.require(pol, 1.0, b).completion for b in "GMP")
            return all_of([("G > P", _more(g, p)), ("G >= M", _at_least(g, m)),
                           ("M >= P", _at_least(m, p))])
        parts.append(part(pol, one))
    return all_of(parts)


@claim("hifi.poor-low-obs-40", S_FVS, "With a poor battery at P_o 0.6, MAP MDP and POMDP "
       "behave like NoOp: completion and safety equivalent to NoOp's, both about 40 %, "
       "safety hardly above completion", "completion and safety rates", "tost", "hifi")
def poor_low_obs_about_40(table: CellTable) -> Decision:
    """At P_o 0.6 with a poor battery MAP MDP and POMDP behave like NoOp: completion and safety
    equivalent to NoOp's, each about 40 % (:data:`ABOUT_40`), safety hardly above completion
    (their flights that do not complete are not landed safely either)."""
    parts = []
    for pol in BELIEF:
        for metric in ("completion", "safety"):
            parts.append(part(f"{pol} {metric} ~ NoOp", lambda pol=pol, m=metric:
                               _equivalent(_rate(table.require(pol, 0.6, "P"), m),
                                           _rate(table.require("noop", 0.6, "P"), m))))
            parts.append(part(f"{pol} {metric} ~ 40 %", lambda pol=pol, m=metric: threshold(
                _rate(table.require(pol, 0.6, "P"), m), low=ABOUT_40[0], high=ABOUT_40[1])))
        parts.append(part(f"{pol} safety ~ completion", lambda pol=pol: _equivalent(
            table.require(pol, 0.6, "P").safety, table.require(pol, 0.6, "P").completion)))
    return all_of(parts)


@claim("hifi.safety-like-true-full-obs", S_BH, "At full observability the Obs MDP, MAP "
       "MDP and POMDP are as safe as the True MDP and safer than NoOp", "safety rate",
       "tost", "hifi")
def safety_like_true_full_obs(table: CellTable) -> Decision:
    """At full observability the Obs MDP, MAP MDP and POMDP are as safe as the True MDP and
    safer than NoOp (every battery)."""
    parts = []
    for b in table.batteries:
        for pol in ("obs-mdp", *BELIEF):
            parts.append(part(f"{b} {pol} ~ true-mdp", lambda b=b, pol=pol: _equivalent(
                table.require(pol, 1.0, b).safety, table.require("true-mdp", 1.0, b).safety)))
            parts.append(part(f"{b} {pol} > noop", lambda b=b, pol=pol: _more(
                table.require(pol, 1.0, b).safety, table.require("noop", 1.0, b).safety)))
    return all_of(parts)


@claim("hifi.safety-like-noop-low-obs", S_BH, "At poor observability (P_o 0.6) the "
       "safety of MAP MDP and POMDP converges to NoOp's", "safety rate",
       "tost", "hifi")
def safety_like_noop_low_obs(table: CellTable) -> Decision:
    """At P_o 0.6 the safety of MAP MDP and POMDP converges to NoOp's (every battery)."""
    return all_of([part(f"{b} {pol}", lambda b=b, pol=pol: _equivalent(
        table.require(pol, 0.6, b).safety, table.require("noop", 0.6, b).safety))
        for b in table.batteries for pol in BELIEF])


@claim("hifi.pomdp-beats-noop-good", S_FVS, "With a good battery, below full "
       "observability, the POMDP completes more original plans than NoOp and is not less "
       "safe", "completion and safety rates", "difference", "hifi")
def pomdp_beats_noop_good(table: CellTable) -> Decision:
    """With a good battery, below full observability, the POMDP completes more original plans
    than NoOp and is not less safe, at some P_o (a union over the P_o: Holm)."""
    return any_of([part(f"P_o {p:g}", lambda p=p: all_of([
        ("completes more", _more(table.require("pomdp", p, "G").completion,
                                 table.require("noop", p, "G").completion)),
        ("not less safe", _at_least(table.require("pomdp", p, "G").safety,
                                    table.require("noop", p, "G").safety))]))
        for p in paper_p_obs(table) if p < 1.0])


@claim("hifi.completion-rises-low-obs-good", S_FVS, "With a good battery MAP MDP and "
       "POMDP complete more at P_o 0.6 than at full observability", "completion rate",
       "difference", "hifi")
def completion_rises_low_obs_good(table: CellTable) -> Decision:
    """With a good battery MAP MDP and POMDP complete more at P_o 0.6 than at full
    observability."""
    return all_of([part(pol, lambda pol=pol: _more(
        table.require(pol, 0.6, "G").completion, table.require(pol, 1.0, "G").completion))
        for pol in BELIEF])


@claim("hifi.good-low-obs-beat-true", S_FVS, "With a good battery at P_o 0.6, MAP MDP "
       "and POMDP are comparable and complete substantially more than the True MDP",
       "completion rate", "difference", "hifi")
def good_low_obs_beat_true(table: CellTable) -> Decision:
    """With a good battery at P_o 0.6, MAP MDP and POMDP are comparable and complete
    substantially more than the True MDP."""
    parts = [part("map ~ pomdp", lambda: _equivalent(
        table.require("map-mdp", 0.6, "G").completion,
        table.require("pomdp", 0.6, "G").completion))]
    parts += [part(f"{pol} > true-mdp", lambda pol=pol: _more(
        table.require(pol, 0.6, "G").completion, table.require("true-mdp", 0.6, "G").completion))
        for pol in BELIEF]
    return all_of(parts)


@claim("hifi.map-pomdp-similar", S_DIS, "In all but the good battery, MAP MDP and POMDP "
       "achieve similar completion and safety", "completion and safety rates",
       "tost", "hifi")
def map_pomdp_similar(table: CellTable, batteries: Sequence[str] = ("M", "P")) -> Decision:
    """Except with a good battery, MAP MDP and POMDP achieve similar completion and safety."""
    return all_of([part(f"{b} P_o {p:g} {m}", lambda b=b, p=p, m=m: _equivalent(
        _rate(table.require("map-mdp", p, b), m), _rate(table.require("pomdp", p, b), m)))
        for b in batteries for p in paper_p_obs(table) for m in ("completion", "safety")])


@claim("hifi.poor-like-true", S_FVS, "With a poor battery and P_o above 0.6 the Obs MDP, "
       "MAP MDP and POMDP perform comparably to the True MDP",
       "completion and safety rates", "tost", "hifi")
def poor_like_true(table: CellTable) -> Decision:
    """With a poor battery and P_o above 0.6 the Obs MDP, MAP MDP and POMDP perform comparably
    to the True MDP (completion and safety)."""
    return all_of([part(f"P_o {p:g} {pol} {m}", lambda p=p, pol=pol, m=m: _equivalent(
        _rate(table.require(pol, p, "P"), m), _rate(table.require("true-mdp", p, "P"), m)))
        for p in paper_p_obs(table) if p > 0.6 for pol in ("obs-mdp", *BELIEF)
        for m in ("completion", "safety")])


@claim("hifi.true-below-noop", S_DIS, "The True MDP completes fewer original plans than "
       "NoOp", "completion rate", "difference", "hifi")
def true_below_noop(table: CellTable) -> Decision:
    """The True MDP completes fewer original plans than NoOp (each battery; both ignore
    observations, so one cell of each stands for all P_o: :func:`_blind`)."""
    return all_of([part(b, lambda b=b: _more(
        _blind(table, "noop", b, "completion"), _blind(table, "true-mdp", b, "completion")))
        for b in table.batteries])


# -- findings the first ledger lacked ---------------------------------------------------------

@claim("hifi.completion-rises-low-obs-poor-medium", S_FVS, "With a poor or a medium "
       "battery MAP MDP and POMDP complete more as P_o falls", "completion rate",
       "trend", "hifi")
def completion_rises_low_obs_poor_medium(table: CellTable) -> Decision:
    """With a poor or a medium battery MAP MDP and POMDP complete more as P_o falls: a falling
    trend of completion over P_o (one clustered model over the P_o cells)."""
    return all_of([part(f"{b} {pol}", lambda b=b, pol=pol: trend(
        [(p, table.require(pol, p, b).completion) for p in paper_p_obs(table)], direction=-1))
        for b in ("P", "M") for pol in BELIEF])


@claim("hifi.good-pomdp-completes-more-than-map", S_FVS, "With a good battery at P_o 1, "
       "0.9 and 0.8 the POMDP completes more than the MAP MDP", "completion rate",
       "difference", "hifi")
def good_pomdp_more_than_map(table: CellTable) -> Decision:
    """With a good battery at P_o 1, 0.9 and 0.8 the POMDP completes more than the MAP MDP."""
    return all_of([part(f"P_o {p:g}", lambda p=p: _more(
        table.require("pomdp", p, "G").completion, table.require("map-mdp", p, "G").completion))
        for p in paper_p_obs(table) if p >= 0.8])


@claim("hifi.good-map-tracks-true", S_FVS, "With a good battery at P_o 1, 0.9 and 0.8 the "
       "MAP MDP's completion tracks the True MDP's", "completion rate", "tost", "hifi")
def good_map_tracks_true(table: CellTable) -> Decision:
    """With a good battery at P_o 1, 0.9 and 0.8 the MAP MDP's completion tracks the True
    MDP's (equivalent)."""
    return all_of([part(f"P_o {p:g}", lambda p=p: _equivalent(
        table.require("map-mdp", p, "G").completion, table.require("true-mdp", p, "G").completion))
        for p in paper_p_obs(table) if p >= 0.8])


#: battery health as an ordered factor (healthier is larger)
HEALTH = {"G": 2.0, "M": 1.0, "P": 0.0}


def _battery_trend(table: CellTable, policy: str, metric: str, p_obs: Sequence[float],
                   direction: int) -> Decision:
    return trend([(HEALTH[b], table.require(policy, p, b).metric(metric))
                  for b in table.batteries for p in p_obs], direction=direction)


@claim("hifi.obs-safety-varies-with-battery", S_FVS, "Below full observability the Obs "
       "MDP's safety varies with battery health (higher with a healthier battery)",
       "safety rate", "trend", "hifi")
def obs_safety_varies_with_battery(table: CellTable) -> Decision:
    """Below full observability the Obs MDP's safety varies with battery health: it rises with
    health (one clustered model over the P_o < 1 cells of the three batteries)."""
    low = [p for p in paper_p_obs(table) if p < 1.0]
    return all_of([part("obs-mdp safety", lambda: _battery_trend(table, "obs-mdp", "safety",
                                                                   low, +1))])


@claim("hifi.true-safety-upper-bound", S_BH, "The True MDP's safety is the upper bound of "
       "the belief policies' (and of the Obs MDP's at full observability)",
       "safety rate", "non-inferiority", "hifi")
def true_safety_upper_bound(table: CellTable) -> Decision:
    """The True MDP's safety is the upper bound of the belief policies' at every battery and
    P_o, and of the Obs MDP's at full observability (below it the Obs MDP "might appear the
    safest")."""
    parts = []
    for b in table.batteries:
        for p in paper_p_obs(table):
            for pol in (*BELIEF, *(("obs-mdp",) if p == 1.0 else ())):
                parts.append(part(f"{b} P_o {p:g} vs {pol}", lambda b=b, p=p, pol=pol:
                                   _at_least(_blind(table, "true-mdp", b, "safety"),
                                             table.require(pol, p, b).safety)))
    return all_of(parts)


@claim("hifi.poor-map-at-least-as-safe", S_FVS, "With a poor battery above P_o 0.6 the "
       "MAP MDP is at least as safe as the POMDP at the same completion rate",
       "completion and safety rates", "non-inferiority", "hifi")
def poor_map_at_least_as_safe(table: CellTable) -> Decision:
    """With a poor battery above P_o 0.6 the MAP MDP is at least as safe as the POMDP, at the
    same completion rate."""
    parts = []
    for p in paper_p_obs(table):
        if p <= 0.6:
            continue
        m, q = (lambda p=p: table.require("map-mdp", p, "P")), (
            lambda p=p: table.require("pomdp", p, "P"))
        parts.append(part(f"P_o {p:g} safety", lambda m=m, q=q: _at_least(m().safety,
                                                                           q().safety)))
        parts.append(part(f"P_o {p:g} same completion", lambda m=m, q=q: _equivalent(
            m().completion, q().completion)))
    return all_of(parts)


@claim("hifi.medium-like-true-high-obs", S_FVS, "With a medium battery at P_o 1, 0.9 and "
       "0.8 the MAP MDP and POMDP perform like each other and like the True MDP",
       "completion and safety rates", "tost", "hifi")
def medium_like_true_high_obs(table: CellTable) -> Decision:
    """With a medium battery at P_o 1, 0.9 and 0.8 the MAP MDP and POMDP perform like each
    other and like the True MDP (completion and safety)."""
    parts = []
    for p in paper_p_obs(table):
        if p < 0.8:
            continue
        for x, y in (("map-mdp", "pomdp"), ("map-mdp", "true-mdp"), ("pomdp", "true-mdp")):
            for m in ("completion", "safety"):
                parts.append(part(f"P_o {p:g} {x} ~ {y} {m}", lambda p=p, x=x, y=y, m=m:
                                   _equivalent(table.require(x, p, "M").metric(m),
                                               table.require(y, p, "M").metric(m))))
    return all_of(parts)


@claim("hifi.poor-conservative-high-obs", S_FVS, "With a poor battery above P_o 0.6 "
       "every contingency policy completes fewer original plans than NoOp and flies more "
       "safely", "completion and safety rates", "difference", "hifi")
def poor_conservative_high_obs(table: CellTable) -> Decision:
    """With a poor battery above P_o 0.6 every contingency policy is conservative: it completes
    fewer original plans than NoOp and flies more safely."""
    parts = []
    for p in paper_p_obs(table):
        if p <= 0.6:
            continue
        for pol in CMA:
            parts.append(part(f"P_o {p:g} {pol} fewer", lambda p=p, pol=pol: _more(
                table.require("noop", p, "P").completion, table.require(pol, p, "P").completion)))
            parts.append(part(f"P_o {p:g} {pol} safer", lambda p=p, pol=pol: _more(
                table.require(pol, p, "P").safety, table.require("noop", p, "P").safety)))
    return all_of(parts)


@claim("hifi.rates-rise-with-battery-health", S_FVS, "Every contingency policy completes "
       "more and flies more safely with a healthier battery", "completion and safety "
       "rates", "trend", "hifi")
def rates_rise_with_battery_health(table: CellTable) -> Decision:
    """Every contingency policy completes more and flies more safely with a healthier battery:
    a rising trend over battery health (one clustered model over all its cells)."""
    return all_of([part(f"{pol} {m}", lambda pol=pol, m=m: _battery_trend(
        table, pol, m, paper_p_obs(table), +1)) for pol in CMA for m in ("completion", "safety")])


@claim("hifi.full-obs-completion-near-true", S_BH, "At full observability the Obs MDP, "
       "MAP MDP and POMDP complete about as often as the True MDP", "completion rate",
       "tost", "hifi")
def full_obs_completion_near_true(table: CellTable) -> Decision:
    """At full observability the Obs MDP, MAP MDP and POMDP complete about as often as the True
    MDP (equivalent completion, every battery)."""
    return all_of([part(f"{b} {pol}", lambda b=b, pol=pol: _equivalent(
        table.require(pol, 1.0, b).completion, table.require("true-mdp", 1.0, b).completion))
        for b in table.batteries for pol in ("obs-mdp", *BELIEF)])


@claim("hifi.cma-complete-less-than-noop-full-obs", S_BH, "At full observability every "
       "contingency policy completes fewer original plans than NoOp, every battery",
       "completion rate", "difference", "hifi")
def cma_below_noop_full_obs(table: CellTable) -> Decision:
    """At full observability every contingency policy completes fewer original plans than
    NoOp, with every battery."""
    return all_of([part(f"{b} {pol}", lambda b=b, pol=pol: _more(
        table.require("noop", 1.0, b).completion, table.require(pol, 1.0, b).completion))
        for b in table.batteries for pol in CMA])


@claim("hifi.map-outperforms-obs", S_DIS, "Below full observability the MAP MDP "
       "completes more original plans than the Obs MDP", "completion rate",
       "difference", "hifi")
def map_outperforms_obs(table: CellTable) -> Decision:
    """Below full observability the MAP MDP completes more original plans than the Obs MDP
    (which takes every observation for the truth), every battery."""
    return all_of([part(f"{b} P_o {p:g}", lambda b=b, p=p: _more(
        table.require("map-mdp", p, b).completion, table.require("obs-mdp", p, b).completion))
        for b in table.batteries for p in paper_p_obs(table) if p < 1.0])


HIFI_CLAIMS: dict[str, ClaimDef] = claim.defs


def evaluate_hifi_claims(table: CellTable, model: str = "paper",
                         ids: Sequence[str] | None = None) -> list[Claim]:
    """Every high-fidelity claim (or those of ``ids``) on ``table``, labelled ``model``."""
    return [HIFI_CLAIMS[i].evaluate(table, model=model) for i in (ids or HIFI_CLAIMS)]


__all__ = ["ABOUT_40", "BLIND", "EQUIVALENCE_MARGIN", "HIFI_CLAIMS", "MARGIN", "NEARLY_ZERO",
           "evaluate_hifi_claims"]
