"""The paper's CMA case study as a seeded draw, and its sequence's share in a campaign.

The case-study file (``configs/case-study.toml``, :func:`load_case_spec`) names a campaign spec
whose scenario stream the case is drawn from (its master seed and ``[hifi]`` table: wind, spall
onset and rotor, flight plan, the flight's seed, from which the random spall process draws the
bearing), the conditions of the paper's case study (policy, P_o, battery health, a spall, no
low-voltage event, a fully charged pack), the seed, and the criterion
(:class:`uascma.cma.case_study.CaseCriterion`) that seed was chosen by.

- :func:`case_scenario`: seed ``S``'s scenario: the campaign's run ``S``
  (:func:`uascma.campaign.runner.run_stream`), drawn with P(spall) = 1 and no low-voltage
  event. Each variable is drawn from its own named stream of the run
  (:func:`uascma.cma.scenarios.draw_scenario`), so when run ``S`` of the campaign itself drew a
  spall and no event, its scenario is this one.
- :func:`search`: the deterministic scan of seeds; a seed is flown only when its draw can meet
  the criterion's spall window (a fully charged plan, an onset in the window: the criterion's
  first part, decided without a flight); every flown seed is judged part by part.
- :func:`run_drawn_case`: fly one seed (default the file's) into a folder, as
  ``uascma case-study`` and the ``case-study`` step of ``uascma reproduce`` do.
- :func:`sequence_shares`: over the spall-then-jam flights of a campaign store, per policy and
  P_o, the shares with NoOp through the spall, with NoOp then LandPract at the jam, and with the
  EOD too short for the original plan at the jam (RM0).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from uascma import schema
from uascma.campaign.runner import run_stream
from uascma.campaign.spec import BATTERIES, CampaignSpec, load_spec
from uascma.campaign.store import open_existing
from uascma.cma.case_study import CRITERION_PARTS, CaseCriterion, sequence_at_jam
from uascma.configio import packaged_config_path, read_checked
from uascma.errors import ConfigError
from uascma.io import atomic_write_json
from uascma.metrics import wilson_interval
from uascma.policies.build import POLICY_NAMES

#: the packaged case-study file
CASE_SPEC_FILE = "case-study.toml"

SCHEMA = schema.Table(fields={
    "campaign": schema.Str(doc="campaign spec whose scenario stream the case is drawn from "
                               "(a packaged name under configs/ or a file)", nonempty=True),
    "policy": schema.Str(doc="the policy in the loop", choices=POLICY_NAMES),
    "p_obs": schema.PObs(doc="observation accuracy P_o"),
    "battery": schema.Str(doc="battery health", choices=BATTERIES),
    "spall": schema.Bool(doc="a spall happens (P(spall) = 1; its onset and rotor drawn)"),
    "low_voltage": schema.Bool(doc="the campaign's sudden low-voltage event may happen"),
    "full_charge": schema.Bool(doc="only plans flown from a fully charged pack"),
    "seed": schema.Int(doc="the seed flown", unit="-", ge=0, le=2**63 - 1),
    "criterion": schema.Table(doc="when a flight is the paper's case study", fields={
        "spall_s": schema.List(doc="window of the spall's onset", min_len=2, max_len=2,
                               item=schema.Num(unit="s", ge=0.0)),
        "jam_detected_s": schema.List(doc="window of the IMM's detection of the jam",
                                      min_len=2, max_len=2, item=schema.Num(unit="s", ge=0.0)),
        "landpract_within_s": schema.Num(doc="RM0 and LandPract at most this long after the "
                                             "detection", unit="s", ge=0.0),
    }),
})


@dataclass(frozen=True)
class CaseSpec:
    """A case-study file (see ``configs/case-study.toml`` for the fields' meaning)."""

    path: str
    campaign: CampaignSpec
    policy: str
    p_obs: float
    battery: str
    spall: bool
    low_voltage: bool
    full_charge: bool
    seed: int
    criterion: CaseCriterion

    def conditions(self) -> list[str]:
        """The draw's conditions, as printed."""
        return [f"scenario stream: campaign {self.campaign.name!r} ({self.campaign.path}), "
                f"master seed {self.campaign.master_seed}, run = seed",
                f"policy {self.policy}, P_o = {self.p_obs:g}, battery health {self.battery}",
                "spall: " + ("always (onset, rotor and bearing drawn)" if self.spall
                             else "as the campaign draws it"),
                "low-voltage event: " + ("as the campaign draws it" if self.low_voltage
                                         else "none"),
                "plans: " + ("those flown from a fully charged pack (a seed drawing another "
                             "is skipped)" if self.full_charge else "any")]


def load_case_spec(path: str | Path | None = None) -> CaseSpec:
    """Read and check a case-study file (default the packaged ``configs/case-study.toml``);
    its ``campaign`` is a file (a relative path from the case-study file's folder) or, when
    there is no such file, a packaged spec (``campaigns/paper-hifi.toml``)."""
    p, d = read_checked(path, packaged_config_path(CASE_SPEC_FILE), partial(schema.check, SCHEMA))
    c = d["criterion"]
    crit = CaseCriterion(schema.interval(c["spall_s"], "criterion.spall_s", str(p)),
                         schema.interval(c["jam_detected_s"], "criterion.jam_detected_s",
                                         str(p)),
                         float(c["landpract_within_s"]))
    camp = Path(d["campaign"])
    if not camp.is_absolute():
        camp = (p.parent / camp if (p.parent / camp).exists()
                else packaged_config_path(d["campaign"]))
    campaign = load_spec(camp)
    if campaign.simulator != "hifi" or campaign.hifi is None:
        raise ConfigError(f"{camp}: the case study is drawn from a 'hifi' campaign, not a "
                          f"{campaign.simulator!r} one", key="campaign", path=str(p))
    return CaseSpec(str(p), campaign, d["policy"], float(d["p_obs"]), d["battery"],
                    bool(d["spall"]), bool(d["low_voltage"]), bool(d["full_charge"]),
                    int(d["seed"]), crit)


def case_flights(case: CaseSpec):
    """The campaign's flights (:class:`uascma.cma.scenarios.CampaignFlights`) under the case's
    conditions: P(spall) = 1 when it has a spall, P(low-voltage event) = 0 without one."""
    from uascma.cma.scenarios import CampaignFlights

    hifi = case.campaign.hifi
    assert hifi is not None  # a case study's campaign is a high-fidelity one
    changes: dict[str, Any] = {}
    if case.spall:
        changes["spall_probability"] = 1.0
    if not case.low_voltage:
        changes["low_voltage_probability"] = 0.0
    return CampaignFlights.load(dataclasses.replace(hifi, **changes))


def fully_charged(flights, plan: str | None) -> bool:
    """Whether ``plan`` (None: the config's route) is flown from fully charged packs."""
    return all(p.soc_initial >= 1.0 for p in flights.config.with_plan(plan).packs)


def case_scenario(case: CaseSpec, seed: int, flights=None):
    """Seed ``seed``'s scenario (:class:`uascma.cma.scenarios.Scenario`): run ``seed`` of the
    campaign's scenario stream under the case's conditions."""
    flights = flights if flights is not None else case_flights(case)
    return flights.draw(case.battery, run_stream(case.campaign, seed))


def _cell(case: CaseSpec, config=None, cache_dir=None, policy: str | None = None):
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.policies import make_policy
    from uascma.policies.build import PolicySettings, default_cache_dir

    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    mc = load_model_config(config)
    pol = make_policy(policy or case.policy, p_obs=case.p_obs, battery=case.battery, config=mc,
                      settings=PolicySettings(cache_dir=cache))
    return pol, build_cma_pomdp(mc, p_obs=case.p_obs, battery=case.battery), cache


@dataclass
class SeedResult:
    """One seed of a scan: its scenario, whether it was flown (``skipped``: why not), and for a
    flown one the criterion's parts and what they were judged on."""

    seed: int
    scenario: Any
    skipped: str = ""
    parts: dict[str, bool] | None = None
    jam_detected_s: float | None = None
    first_contingency: list | None = None
    exit_status: str | None = None

    @property
    def meets(self) -> bool:
        """Every part met."""
        return self.parts is not None and all(self.parts.values())

    def line(self) -> str:
        """The seed's result as printed."""
        sc = self.scenario
        head = (f"seed {self.seed:5d}  {sc.plan or 'route'}  spall "
                + ("-" if sc.spall_time_s is None else f"{sc.spall_time_s:.1f} s"))
        if self.parts is None:
            return f"{head}  not flown: {self.skipped}"
        jam = "-" if self.jam_detected_s is None else f"{self.jam_detected_s:.1f} s"
        fc = ("none" if self.first_contingency is None
              else f"{self.first_contingency[1]} at {self.first_contingency[0]:g} s")
        met = " ".join(p if self.parts[p] else "-" * len(p) for p in CRITERION_PARTS)
        return (f"{head}  jam detected {jam}  first contingency {fc}  {self.exit_status}  "
                f"[{met}]" + ("  MEETS ALL" if self.meets else ""))

    def as_dict(self) -> dict[str, Any]:
        """The seed's result as plain JSON values."""
        return {"seed": self.seed, "scenario": self.scenario.as_dict(), "skipped": self.skipped,
                "parts": self.parts, "jam_detected_s": self.jam_detected_s,
                "first_contingency": self.first_contingency, "exit_status": self.exit_status}


def judge_seed(case: CaseSpec, seed: int, flights, cell) -> SeedResult:
    """Draw seed ``seed``, fly it if it can meet the criterion's spall window, judge it."""
    from uascma.cma.scenarios import scenario_outcome

    sc = case_scenario(case, seed, flights)
    lo, hi = case.criterion.spall_s
    if case.full_charge and not fully_charged(flights, sc.plan):
        return SeedResult(seed, sc, skipped="its plan is flown from a partly charged pack")
    if sc.spall_time_s is None:
        return SeedResult(seed, sc, skipped="no spall drawn")
    if not lo <= sc.spall_time_s <= hi:
        return SeedResult(seed, sc, skipped="spall onset outside the window")
    policy, pomdp, cache = cell
    rec, _, ex, _ = flights.flight(policy, pomdp, sc, p_obs=case.p_obs, cache_dir=cache)
    out = scenario_outcome(pomdp, sc, rec, ex)
    x = out["extra"]
    return SeedResult(seed, sc, parts=case.criterion.evaluate(out),
                      jam_detected_s=x.get("jam_detected_s"),
                      first_contingency=x.get("first_contingency"),
                      exit_status=x["exit_status"])


@dataclass
class SearchResult:
    """A scan of seeds: each seed's result, and the counts the scan reports."""

    case: CaseSpec
    seeds: range
    results: list[SeedResult]

    @property
    def first(self) -> int | None:
        """The first seed meeting every part, or None."""
        return next((r.seed for r in self.results if r.meets), None)

    def counts(self) -> dict[str, int]:
        """Seeds scanned, in the case's conditions, flown, meeting each part (the ``spall``
        part counts the seeds whose drawn onset is in its window, flown or not: the part is
        decided by the draw), and meeting all."""
        flown = [r for r in self.results if r.parts is not None]
        out = {"scanned": len(self.results),
               "in conditions": sum(1 for r in self.results
                                    if "partly charged" not in r.skipped),
               "flown": len(flown)}
        for p in CRITERION_PARTS:
            out[p] = sum(1 for r in flown if r.parts is not None and r.parts[p])
        out["all"] = sum(1 for r in flown if r.meets)
        return out

    def report_lines(self) -> list[str]:
        """The criterion, the counts and the first seed meeting all, as printed."""
        c = self.counts()
        lines = [f"seeds {self.seeds.start}..{self.seeds.stop - 1}: {c['scanned']} scanned, "
                 f"{c['in conditions']} in the case's conditions, {c['flown']} flown "
                 "(a spall onset in the spall window)"]
        lines += [f"  {p:<10} met by {c[p]}" for p in CRITERION_PARTS]
        lines.append(f"  {'all':<10} met by {c['all']}; first seed meeting all: "
                     + ("none" if self.first is None else str(self.first)))
        return lines

    def as_dict(self) -> dict[str, Any]:
        """The scan as plain JSON values."""
        return {"case_spec": self.case.path, "seeds": [self.seeds.start, self.seeds.stop],
                "criterion": self.case.criterion.lines(), "conditions": self.case.conditions(),
                "counts": self.counts(), "first": self.first,
                "results": [r.as_dict() for r in self.results]}


def search(case: CaseSpec, seeds: range, *, cache_dir=None, config=None,
           log: Callable[[str], None] | None = None) -> SearchResult:
    """Scan ``seeds`` in order (:func:`judge_seed` each); ``log`` gets each flown seed's line."""
    flights = case_flights(case)
    cell = _cell(case, config, cache_dir)
    results = []
    for seed in seeds:
        r = judge_seed(case, seed, flights, cell)
        results.append(r)
        if log is not None and r.parts is not None:
            log(r.line())
    return SearchResult(case, seeds, results)


def run_drawn_case(out_dir=None, *, seed: int | None = None, case: CaseSpec | None = None,
                   cache_dir=None, policy: str | None = None, config=None,
                   monitor_as_hook: bool = False):
    """Fly the case study's seed (default the case-study file's) with its policy (``policy``
    another); with ``out_dir`` write the flight's files and ``flight.json`` (the ``fly
    --policy --json`` document, the reason, the events and ``case_study``: the seed, the
    scenario, the conditions, the criterion and which parts the flight meets). ``config``: the
    model config the policy is made for; ``monitor_as_hook``: the fault monitor's reference path
    (:func:`uascma.cma.scenarios.fly_scenario_flight`). Returns ``(record, monitor, executive,
    mission)``, as :func:`uascma.cma.case_study.run_case_study` does."""
    from uascma.cma.executive import summary_document
    from uascma.cma.scenarios import scenario_outcome

    case = case if case is not None else load_case_spec()
    seed = case.seed if seed is None else seed
    flights = case_flights(case)
    sc = case_scenario(case, seed, flights)
    pol, pomdp, cache = _cell(case, config, cache_dir, policy)
    rec, mon, ex, mission = flights.flight(pol, pomdp, sc, p_obs=case.p_obs, cache_dir=cache,
                                           out_dir=out_dir, monitor_as_hook=monitor_as_hook)
    parts = case.criterion.evaluate(scenario_outcome(pomdp, sc, rec, ex))
    rec.extra["case_study"] = {
        "case": "drawn", "seed": seed, "case_spec": case.path, "policy": policy or case.policy,
        "p_obs": case.p_obs, "battery": case.battery, "scenario": sc.as_dict(),
        "conditions": case.conditions(), "criterion": case.criterion.lines(),
        "criterion_met": parts}
    if out_dir is not None:
        doc = dict(summary_document(rec), reason=rec.reason,
                   events=[[round(t, 3), e] for t, e in rec.events],
                   case_study=rec.extra["case_study"])
        atomic_write_json(Path(out_dir) / "flight.json", doc)
    return rec, mon, ex, mission


@dataclass(frozen=True)
class ShareRow:
    """One group of a campaign's spall-then-jam flights and its counts."""

    policy: str
    p_obs: float
    battery: str
    flights: int
    noop: int
    landpract: int
    rm0: int
    rm0_landpract: int


def sequence_shares(folder: str | Path, *, within_s: float = 3.0,
                    by_battery: bool = False) -> list[ShareRow]:
    """Over the spall-then-jam flights of a high-fidelity campaign store (a spall drawn and a
    jam detected by the IMM in flight), per policy and P_o (and battery health with
    ``by_battery``; otherwise ``battery`` is ``"all"``): how many had NoOp through the spall,
    NoOp then LandPract at the jam (within ``within_s``), the EOD too short for the original
    plan at the jam (RM0), and both (:func:`uascma.cma.case_study.sequence_at_jam` on each
    run's stored ``extra`` and transitions). The store is opened read-only."""
    with open_existing(folder) as store:
        rows = store.rows("WHERE status = 'ok'")
        trans: dict[tuple[str, int], list[tuple[int, int, int, int]]] = {}
        for cell, run, s, a, s2, n in store.transitions():
            trans.setdefault((cell, run), []).append((s, a, s2, n))
    groups: dict[tuple[str, float, str], list[int]] = {}
    for r in rows:  # every stored group has a row, with or without such flights
        groups.setdefault((r["policy"], float(r["p_obs"]),
                           r["battery"] if by_battery else "all"), [0, 0, 0, 0, 0])
    for r in rows:
        x = r["extra"] or {}
        if (x.get("scenario") or {}).get("spall_time_s") is None \
                or x.get("jam_detected_s") is None:
            continue
        seq = sequence_at_jam(x.get("first_contingency"), x["jam_detected_s"],
                              trans.get((r["cell"], r["run"]), []), within_s)
        key = (r["policy"], float(r["p_obs"]), r["battery"] if by_battery else "all")
        g = groups.setdefault(key, [0, 0, 0, 0, 0])
        g[0] += 1
        g[1] += seq["noop"]
        g[2] += seq["landpract"]
        g[3] += seq["rm0"]
        g[4] += seq["rm0"] and seq["landpract"]
    order = {p: i for i, p in enumerate(POLICY_NAMES)}
    return [ShareRow(p, po, b, *g) for (p, po, b), g in
            sorted(groups.items(), key=lambda kv: (order.get(kv[0][0], 99), -kv[0][1],
                                                   kv[0][2]))]


def _share(k: int, n: int) -> str:
    if n == 0:
        return "-"
    ci = wilson_interval(k, n)
    return f"{k}/{n} = {k / n:.2f} ({ci.low:.2f}-{ci.high:.2f})"


def shares_markdown(rows: Sequence[ShareRow]) -> str:
    """:func:`sequence_shares` as a Markdown table (shares with 95 % Wilson intervals)."""
    out = ["| policy | P_o | BH | spall-then-jam flights | NoOp through the spall | "
           "NoOp, then LandPract at the jam | RM0 at the jam | RM0 and NoOp-then-LandPract |",
           "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r.policy} | {r.p_obs:g} | {r.battery} | {r.flights} | "
                   f"{_share(r.noop, r.flights)} | {_share(r.landpract, r.flights)} | "
                   f"{_share(r.rm0, r.flights)} | {_share(r.rm0_landpract, r.flights)} |")
    return "\n".join(out)


__all__ = ["CASE_SPEC_FILE", "CaseSpec", "SearchResult", "SeedResult", "ShareRow",
           "case_flights", "case_scenario", "fully_charged", "judge_seed", "load_case_spec",
           "run_drawn_case", "search", "sequence_shares", "shares_markdown"]
