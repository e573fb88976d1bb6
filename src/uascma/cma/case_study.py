"""The paper's CMA case study ("CMA Case Study"): the criterion a flight is judged by, and the
case built by hand.

``uascma case-study --out DIR`` flies the case as a seeded draw from the simulator's models
(:mod:`uascma.campaign.case_study`: the seed and the criterion are in
``configs/case-study.toml``). This module holds what that draw is judged by
(:class:`CaseCriterion`, :func:`sequence_at_jam`, the latter also applied to the stored flights
of a campaign) and the *constructed* case (``uascma case-study --case constructed``,
:func:`run_case_study`), which reproduces the paper's sequence by construction:

The default delivery (seed 0, default wind) with a spall on rotor 2 at 161 s and a jam of that
motor at 179 s, the IMM's detection and the quadrotor reconfiguration, the current jump, the EOD
falling below the remaining flight time (RM0), the CMA MDP policy (the MDP on the true state,
the paper's "full observability" of its MDP case studies, P_o = 1) switching from NoOp to
LandPract, the stored trajectory from the nearest checkpoint ahead, and the landing.

Two scenario choices reproduce the paper's mechanism in this simulator (docs/cma.md says why):

- **the jam is a sudden seizure of the spalled bearing at 179 s** (the MDP's own SF -> JF
  transition, a chance per second), with a bearing whose spall grows 20 times slower than the
  fault config's (Paris constant x 0.05). With the config's bearing the spall reaches its
  threshold 18 s after onset, the prognosis says so (MM < 0 from 161 s) and every MDP policy
  lands at 161 s, before any jam: the paper's NoOp through the spall needs a prognosis that
  gives the motor more life than the rest of the flight (MM >= 0) while the motor jams anyway;
- **the pack is charged to 70 % at take-off** (battery health G, no fade). With a full good
  pack the quadrotor still has RM 0.46 after the jam and the plan completes; at 70 % the
  reconfiguration takes RM from +0.12 to -0.08, and flying on (NoOp) ends with the battery at
  cut-off (tested).

Everything after the two injections (detection, reconfiguration, current, EOD, the policy's
choices, the landing) is the simulation's own.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uascma.io import atomic_write_json
from uascma.model.states import STATE_NAMES

if TYPE_CHECKING:
    from uascma.hifi.config import HifiConfig
    from uascma.hifi.diagnosis.faults import FaultConfig

#: the parts of :class:`CaseCriterion`, in the order it prints and counts them
CRITERION_PARTS = ("spall", "jam", "noop", "rm0", "landpract", "landed")

#: the in-flight states on the original plan with a jammed motor, by the sign of RM
_JAMMED_RM0 = frozenset(i for i, s in enumerate(STATE_NAMES) if s.startswith("N|JF|")
                        and s.endswith("|RM0"))
_JAMMED_RM1 = frozenset(i for i, s in enumerate(STATE_NAMES) if s.startswith("N|JF|")
                        and s.endswith("|RM1"))


def sequence_at_jam(first_contingency, jam_detected_s: float | None,
                    transitions, within_s: float) -> dict[str, bool]:
    """What the CMA did around the jam of one flight, from what a campaign store keeps of it
    (the run's ``extra`` ``first_contingency`` ``[t, action]`` or None and ``jam_detected_s``,
    and its abstract transitions ``(s, a, s2, n)``, true states):

    - ``noop``: no action other than NoOp before the IMM's detection of the jam;
    - ``landpract``: ``noop``, and the first other action is LandPract, at most ``within_s``
      after the detection;
    - ``rm0``: the EOD too short for the original plan at the jam: the flight, still on its
      original plan with the motor jammed (``N|JF|..``), reached RM0 after at most ``within_s``
      decisions in ``N|JF|..|RM1`` (the 1 Hz decisions count the seconds).

    All False when no jam was detected."""
    if jam_detected_s is None:
        return {"noop": False, "landpract": False, "rm0": False}
    jam = float(jam_detected_s)
    first = None if first_contingency is None else (float(first_contingency[0]),
                                                    str(first_contingency[1]))
    noop = first is None or first[0] >= jam - 1e-9
    landpract = (noop and first is not None and first[1] == "LandPract"
                 and first[0] <= jam + within_s + 1e-9)
    reached = any(s in _JAMMED_RM0 or s2 in _JAMMED_RM0 for s, _, s2, _ in transitions)
    before = sum(int(n) for s, _, _, n in transitions if s in _JAMMED_RM1)
    return {"noop": bool(noop), "landpract": bool(landpract),
            "rm0": bool(reached and before <= within_s)}


@dataclasses.dataclass(frozen=True)
class CaseCriterion:
    """When a flight is the paper's case study ("CMA Case Study": a spall detected at ~161 s,
    NoOp through it, the motor's failure detected by the IMM at ~179 s, the EOD then too short
    for the flight plan, LandPract, a landing at the emergency site). Times in seconds of
    flight; the spall is fully observable (the abstraction shows SF from the first 1 Hz epoch
    after its onset), so its time is the onset's."""

    spall_s: tuple[float, float]
    jam_detected_s: tuple[float, float]
    landpract_within_s: float

    def lines(self) -> list[str]:
        """The criterion as printed, one line per part (:data:`CRITERION_PARTS`)."""
        (a, b), (c, d), w = self.spall_s, self.jam_detected_s, self.landpract_within_s
        return [f"spall: a spall starts at {a:g} s <= t <= {b:g} s (paper: detected at ~161 s)",
                f"jam: the IMM detects the motor's jam at {c:g} s <= t <= {d:g} s "
                "(paper: ~179 s)",
                "noop: every decision before the jam's detection is NoOp",
                f"rm0: the EOD falls short of the original plan (RM0) within {w:g} s of the "
                "detection",
                f"landpract: the first other action is LandPract, within {w:g} s of the detection",
                "landed: the flight ends landed at the LandPract site, safe"]

    def evaluate(self, outcome: dict[str, Any]) -> dict[str, bool]:
        """Which parts a flown scenario meets; ``outcome``: what
        :func:`uascma.cma.scenarios.scenario_outcome` returns for it (the run's row of a
        campaign store)."""
        x = outcome["extra"]
        spall = x["scenario"].get("spall_time_s")
        jam = x.get("jam_detected_s")
        seq = sequence_at_jam(x.get("first_contingency"), jam, outcome["transitions"],
                              self.landpract_within_s)
        acts = x.get("action_counts", {})
        return {
            "spall": spall is not None and self.spall_s[0] <= spall <= self.spall_s[1],
            "jam": jam is not None and self.jam_detected_s[0] <= jam <= self.jam_detected_s[1],
            "noop": seq["noop"], "rm0": seq["rm0"], "landpract": seq["landpract"],
            # landed on a LandPract plan: no LandASAP or Terminate was executed
            "landed": (x["exit_status"] == "landed" and bool(outcome["safe"])
                       and acts.get("LandPract", 0) > 0
                       and not acts.get("LandASAP") and not acts.get("Terminate")),
        }


#: the scenario (docs/cma.md)
CASE: dict[str, Any] = dict(seed=0, battery="G", soc_initial=0.7, spall_time_s=161.0, spall_rotor=2,
            jam_time_s=179.0, paris_c_scale=0.05, policy="true-mdp", p_obs=1.0)


@dataclasses.dataclass
class SeizeSpalledBearing:
    """A hook that seizes the spalled motor at ``time_s`` (a sudden jam before the spall's
    threshold), on the fault monitor's 0.05 s grid; the monitor's spall records the jam."""

    monitor: Any
    time_s: float
    period_s: float = 0.05
    done: bool = False

    def __call__(self, sim, t_s: float) -> None:
        sp = self.monitor.spall
        if self.done or sp is None or not sp.active or t_s + 1e-9 < self.time_s:
            return
        self.done = True
        if sp.jam_time_s is not None:
            return
        jam = sim.jammed.copy()
        jam[sp.rotor] = 1.0
        sim.set_rotor_health(jammed=jam)
        sp.jam_time_s = round(t_s, 9)
        sim.events.append((round(t_s, 9), f"motor {sp.rotor + 1} seized (sudden seizure of the "
                                          f"spalled bearing, spall {sp.spall_m * 1e3:.2f} mm)"))


def case_configs(case: dict[str, Any] | None = None) -> tuple[HifiConfig, FaultConfig]:
    """(hifi config, fault config) of the case study."""
    from uascma.hifi.config import load_config
    from uascma.hifi.diagnosis.faults import load_fault_config

    c = dict(CASE, **(case or {}))
    cfg = load_config().with_overrides(battery=c["battery"], seed=c["seed"])
    cfg = dataclasses.replace(cfg, packs=tuple(dataclasses.replace(p, soc_initial=c["soc_initial"])
                                               for p in cfg.packs))
    fc = load_fault_config()
    fc = dataclasses.replace(fc, bearing=dataclasses.replace(
        fc.bearing, paris_c=fc.bearing.paris_c * c["paris_c_scale"]))
    return cfg, fc


def run_case_study(out_dir=None, *, cache_dir=None, policy: str | None = None,
                   case: dict | None = None, config=None):
    """Fly the case study; with ``out_dir`` write ``flight.json`` (the ``fly --json`` record
    plus the reason, the events and the scenario) and the flight's data files (no figures:
    :func:`uascma.report.case_study.write_case_figures` draws them from what this returns).
    ``config``: the model config the policy is made for (default the paper's).
    Returns ``(record, monitor, executive, mission)``."""
    from uascma.cma.executive import fly_with_cma
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.policies import make_policy
    from uascma.policies.build import PolicySettings, default_cache_dir

    c = dict(CASE, **(case or {}))
    if policy is not None:
        c["policy"] = policy
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    cfg, fc = case_configs(c)
    mc = load_model_config(config)
    pol = make_policy(c["policy"], p_obs=c["p_obs"], battery=c["battery"], config=mc,
                      settings=PolicySettings(cache_dir=cache))
    pomdp = build_cma_pomdp(mc, p_obs=c["p_obs"], battery=c["battery"])
    box = {}

    def setup(sim, mon, mission):
        hook = SeizeSpalledBearing(mon, c["jam_time_s"])
        # after the monitor: the seizure falls just after that instant's IMM step and epoch,
        # so the abstraction sees it through the IMM's declaration, as in a real flight
        sim.hooks.insert(sim.hooks.index(mon) + 1, hook)
        box["hook"] = hook

    rec, mon, ex, mission = fly_with_cma(pol, pomdp, cache_dir=cache, config=cfg,
                                         out_dir=out_dir, setup=setup, fault_config=fc,
                                         spall_time_s=c["spall_time_s"],
                                         spall_rotor=c["spall_rotor"], p_obs=c["p_obs"])
    rec.extra["case_study"] = {k: c[k] for k in CASE}
    if out_dir is not None:
        d = Path(out_dir)
        from uascma.cma.executive import summary_document

        doc = dict(summary_document(rec), reason=rec.reason,
                   events=[[round(t, 3), e] for t, e in rec.events], case_study=rec.extra[
                       "case_study"])
        atomic_write_json(d / "flight.json", doc)
    return rec, mon, ex, mission
