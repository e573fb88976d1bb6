"""One Monte Carlo flight of a high-fidelity campaign: its scenario draw and its outcome.

A *scenario* is what varies from run to run in the paper's high-fidelity evaluation ("Results":
wind speed and direction, battery health, the failed motor, the observation noise): the steady
wind, whether and when a bearing spall starts and on which rotor, which fade a pack of medium
health has, and the seed of the flight's own streams (turbulence and gusts, sensors, the
observations drawn at accuracy ``P_o``), and, where the campaign asks for them, which of the
simulator config's flight plans it flies and whether (when, on which pack) a sudden low-voltage
event strikes. :func:`draw_scenario` draws one from a run's named streams
(:mod:`uascma.streams`);
:func:`fly_scenario` flies it with a given policy in the loop
(:func:`uascma.cma.executive.fly_with_cma`)
and returns the run's outcome in the transition-matrix simulator's terms, with the abstract
transitions ``(s, a, s')`` the flight went through (the input of ``uascma calibrate``).

This module knows nothing of campaigns: the caller (``uascma.campaign.runner``) chooses the
stream of each run from the master seed and the run index, so a run's scenario is the same
for every policy and P_o (common random numbers: the policies are compared on the same flights).

The LandPract database is planned before the flight for the *forecast* wind (the simulator
config's steady wind), not the wind the run draws: the stored landings are computed once per
route, as the paper's are, and flown in whatever wind the day brings.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from uascma.cma.abstraction import AbstractionLog
from uascma.cma.executive import fly_with_cma, landing_context
from uascma.errors import ConfigError
from uascma.hifi.config import apply_profile, load_config
from uascma.hifi.contingency.config import load_landing_config
from uascma.hifi.diagnosis.faults import (
    FaultConfig,
    FaultPlan,
    check_vehicle,
    load_fault_config,
    with_spall_process,
)
from uascma.hifi.mission import build_mission
from uascma.model.pomdp import OBSERVATION_INDEX
from uascma.model.states import ACTION_INDEX, STATE_INDEX
from uascma.readings import outcomes
from uascma.streams import Stream

if TYPE_CHECKING:
    from uascma.cma.executive import Decision

#: the named streams a scenario is drawn from, under the run's stream (:func:`draw_scenario`)
SCENARIO_STREAMS = ("flight-seed", "wind", "spall", "fade", "plan", "low-voltage")

#: fades by battery health (M: one of the campaign's ``medium_fades``)
_FADES = {"G": ("none",), "P": ("both",)}


@dataclass(frozen=True)
class ScenarioDistribution:
    """Where scenarios are drawn from (SI units; degrees clockwise from north for directions).

    ``spall_probability`` and ``spall_onset_fraction``: ``None`` is the fault config's
    (``configs/faults.toml`` ``[spall]``, the one source of their defaults; a campaign spec's
    ``[hifi]`` table overrides them)."""

    wind_speed_m_s: tuple[float, float] = (2.0, 8.0)
    wind_from_deg: tuple[float, float] = (0.0, 360.0)
    spall_probability: float | None = None
    spall_onset_fraction: tuple[float, float] | None = None
    medium_fades: tuple[str, ...] = ("capacity", "power")
    #: P(a sudden low-voltage event in a flight); None: none (its time window and the factor on
    #: the pack's resistance are the fault config's ``[low_voltage_event]``)
    low_voltage_probability: float | None = None


@dataclass(frozen=True)
class Scenario:
    """One run's draw: ``spall_rotor`` is 1-based (None: no spall); ``battery_fade`` one of
    ``none | power | capacity | both``; ``plan``: the simulator config's flight plan it flies
    (None: its ``[route]``); ``low_voltage_time_s`` / ``low_voltage_pack`` (1-based): the sudden
    low-voltage event (None: none)."""

    seed: int
    wind_speed_m_s: float
    wind_from_deg: float
    spall_rotor: int | None
    spall_time_s: float | None
    battery_fade: str
    plan: str | None = None
    low_voltage_time_s: float | None = None
    low_voltage_pack: int | None = None

    def as_dict(self) -> dict[str, Any]:
        """The scenario as plain JSON values (the plan and low-voltage keys only when set, so a
        scenario without them reads as it always did)."""
        d = dataclasses.asdict(self)
        for key in ("plan", "low_voltage_time_s", "low_voltage_pack"):
            if d[key] is None:
                d.pop(key)
        return d

    @property
    def first_fault_s(self) -> float | None:
        """When the first fault starts (the spall's onset or the low-voltage event), or None."""
        times = [t for t in (self.spall_time_s, self.low_voltage_time_s) if t is not None]
        return min(times) if times else None


def draw_scenario(dist: ScenarioDistribution, battery: str, streams: Stream, *,
                  plan_duration_s: float | Mapping[str, float], n_rotors: int,
                  fault_config: FaultConfig, n_packs: int = 2) -> Scenario:
    """Draw one scenario for a flight of battery health ``battery`` (G, M or P).

    ``streams``: the run's stream (:class:`uascma.streams.Stream`); each variable is drawn from
    its own named stream under it (:data:`SCENARIO_STREAMS`): ``flight-seed`` (the flight's
    seed), ``wind`` (speed, then direction), ``spall`` (the fault draw
    :meth:`~uascma.hifi.diagnosis.faults.FaultPlan.draw` with the distribution's spall
    probability and onset window or ``fault_config``'s), ``fade`` (a medium pack's fade, drawn
    even for G and P), ``plan`` (drawn even when there is one) and ``low-voltage``
    (occurrence, time and pack, drawn even when the distribution has none). So a run's wind,
    spall, plan and seed do not depend on the battery health, on the distribution of the other
    variables or on a variable added later. ``plan_duration_s``: the duration of the one plan
    every run flies, or the flight plans a run draws one of, uniformly (name -> duration, in
    the config's order). The spall and the low-voltage event fall at a fraction of the drawn
    plan's duration (the fault config's ``[low_voltage_event]`` window for the event, uniform;
    its pack uniform over ``n_packs``). The scenario numbers its rotor and pack 1..n, as users
    see them (the fault draw's are 0-based).
    """
    if battery not in ("G", "M", "P"):
        raise ValueError(f"battery health must be G, M or P, not {battery!r}")
    seed = int(streams.child("flight-seed").generator().integers(2**31 - 1))
    rng = streams.child("wind").generator()
    speed = float(rng.uniform(*dist.wind_speed_m_s))
    direction = float(rng.uniform(*dist.wind_from_deg)) % 360.0
    # the onset as a fraction of the plan (the plan is drawn below): fraction x duration is the
    # one multiplication FaultPlan.draw makes with the duration itself
    spall = FaultPlan.draw(fault_config, 1.0, n_rotors, streams.child("spall").generator(),
                           probability=dist.spall_probability,
                           onset_fraction=dist.spall_onset_fraction)
    rng = streams.child("fade").generator()
    medium = dist.medium_fades[int(rng.integers(len(dist.medium_fades)))]
    fade = medium if battery == "M" else _FADES[battery][0]
    plans: dict[str | None, float] = ({k: v for k, v in plan_duration_s.items()}
                                      if isinstance(plan_duration_s, Mapping)
                                      else {None: float(plan_duration_s)})
    names = list(plans)
    rng = streams.child("plan").generator()
    name = names[min(int(rng.random() * len(names)), len(names) - 1)]
    duration = plans[name]
    lv = fault_config.low_voltage
    rng = streams.child("low-voltage").generator()
    lv_occurs = rng.random() < (dist.low_voltage_probability or 0.0)
    lv_time = duration * rng.uniform(lv.onset_min_fraction, lv.onset_max_fraction)
    lv_pack = int(rng.integers(n_packs)) + 1
    low = ((round(float(lv_time), 3), lv_pack) if lv_occurs else (None, None))
    if spall.spall_rotor is None:
        return Scenario(seed, speed, direction, None, None, fade, name, *low)
    assert spall.spall_onset_s is not None  # a spall has its onset
    return Scenario(seed, speed, direction, spall.spall_rotor + 1,
                    round(float(spall.spall_onset_s * duration), 3), fade, name, *low)


def scenario_config(config, scenario: Scenario):
    """The simulator config with the scenario's flight plan and steady wind."""
    config = config.with_plan(scenario.plan)
    wind = dataclasses.replace(config.wind, speed_m_s=scenario.wind_speed_m_s,
                               from_deg=scenario.wind_from_deg)
    return dataclasses.replace(config, wind=wind)


def scenario_fault_config(fault_config: FaultConfig, scenario: Scenario) -> FaultConfig:
    """The fault config with the scenario's sudden low-voltage event, if it has one (its time
    and pack; the factor on the resistance is the config's)."""
    if scenario.low_voltage_time_s is None:
        return fault_config
    low = dataclasses.replace(fault_config.low_voltage, enabled=True,
                              time_s=scenario.low_voltage_time_s,
                              pack=int(scenario.low_voltage_pack or 1))
    return dataclasses.replace(fault_config, low_voltage=low)


def margins(rec, first_fault_s: float | None) -> dict[str, float | None]:
    """The reachability margin (paper Eq. 2) of a flight at take-off (the first 1 Hz EOD
    update) and at its first fault (the last update at or before it; None without a fault)."""
    t = rec.second("t_s")
    rm = rec.second("reachability_margin")
    if len(t) == 0:
        return {"rm_takeoff": None, "rm_first_fault": None}
    at_fault = None
    if first_fault_s is not None:
        k = int(np.searchsorted(t, first_fault_s + 1e-9, side="right")) - 1
        at_fault = None if k < 0 else round(float(rm[k]), 4)
    return {"rm_takeoff": round(float(rm[0]), 4), "rm_first_fault": at_fault}


def abstract_transitions(log: AbstractionLog, decisions: Sequence[Decision]
                         ) -> list[tuple[int, int, int, int]]:
    """The flight's abstract transitions as ``(s, a, s2, count)``: the state logged each second
    (``log``: the flight's :class:`uascma.cma.abstraction.AbstractionLog`), the action executed
    in it (the executive's ``decisions``), and the state logged a second later (the last one the
    end state C, T or FL the flight ended in)."""
    rows = log.rows
    counts: Counter = Counter()
    for k, d in enumerate(decisions[: len(rows) - 1]):
        if abs(rows[k].t_s - d.t_s) > 1e-6 or rows[k].state != d.state:
            raise RuntimeError(f"decision {k} at {d.t_s} s does not match the abstraction's row "
                               f"at {rows[k].t_s} s")
        counts[(STATE_INDEX[d.state], ACTION_INDEX[d.executed],
                STATE_INDEX[rows[k + 1].state])] += 1
    return [(s, a, s2, n) for (s, a, s2), n in sorted(counts.items())]


def abstract_observations(log: AbstractionLog) -> list[tuple[int, int, int]]:
    """The flight's ``(s, o, count)``: the observation made in each in-flight state (rows of an
    estimated-mode log only, the one with the ``true_observation`` column; the end states' are
    not observations of the estimators)."""
    if "true_observation" not in log.columns:
        return []
    counts: Counter = Counter()
    for s, o, t in zip(log.column("state"), log.column("observation"),
                       log.column("true_observation"), strict=True):
        if t:
            counts[(STATE_INDEX[s], OBSERVATION_INDEX[o])] += 1
    return [(s, o, n) for (s, o), n in sorted(counts.items())]


def fly_scenario(policy, pomdp, scenario: Scenario, *, p_obs: float, config, fault_config,
                 landing_config, cache_dir, observation: str | None = None,
                 observation_hold_s: float | None = None, landing_mode: str = "redecide"
                 ) -> dict[str, Any]:
    """Fly one scenario with ``policy`` in the loop; returns the run's outcome.

    ``pomdp``: the CMA POMDP the policy was made for (its rewards score the run, as the
    transition-matrix simulator scores one: the undiscounted sum of ``R(s_t, a_t)`` over the
    decisions plus the reward of the end state reached). ``config``: the simulator config
    (:class:`uascma.hifi.config.HifiConfig`; its wind is the forecast the LandPract database is
    planned for). Keys of the result: the outcome flags ``completed_original``,
    ``landed_emergency``, ``terminated``, ``failed``, ``safe``, ``no_failure`` (0/1: the two
    readings of a safe flight, :mod:`uascma.readings`), ``steps`` (decisions),
    ``reward``, ``p_minmax`` (the smallest probability of the belief's most likely state over the
    decisions), ``transitions`` (:func:`abstract_transitions`) and ``extra`` (the scenario, the
    exit status and reason, flight time, landing site, actions taken); ``observations``
    (:func:`abstract_observations`; empty in the synthetic mode) and, in the estimated
    observation mode (``observation="estimated"``, docs/observations.md; None: the fault
    config's), the flight's per-factor observation accuracy in ``extra``.
    ``observation_hold_s`` and ``landing_mode``: :func:`uascma.cma.executive.fly_with_cma`'s
    (a campaign spec's ``[hifi] observation_hold_s`` and ``landing``).
    """

    flight = fly_scenario_flight(policy, pomdp, scenario, p_obs=p_obs, config=config,
                                 fault_config=fault_config, landing_config=landing_config,
                                 cache_dir=cache_dir, observation=observation,
                                 observation_hold_s=observation_hold_s,
                                 landing_mode=landing_mode)
    return scenario_outcome(pomdp, scenario, flight[0], flight[2])


def fly_scenario_flight(policy, pomdp, scenario: Scenario, *, p_obs: float, config, fault_config,
                        landing_config, cache_dir, observation: str | None = None,
                        observation_hold_s: float | None = None,
                        landing_mode: str = "redecide", out_dir=None,
                        monitor_as_hook: bool = False) -> tuple[Any, Any, Any, Any]:
    """The flight of :func:`fly_scenario` itself: ``(record, monitor, executive, mission)`` of
    :func:`uascma.cma.executive.fly_with_cma` (``out_dir``: where it writes the flight's files;
    ``monitor_as_hook``: the fault monitor as a Python hook, the compiled loop's reference). A
    flight that ended in a non-finite state raises ``RuntimeError``."""

    flight_cfg = scenario_config(config, scenario)
    rec, mon, executive, mission = fly_with_cma(
        policy, pomdp, cache_dir=cache_dir, config=flight_cfg,
        forecast_config=config.with_plan(scenario.plan), landing_config=landing_config,
        fault_config=scenario_fault_config(fault_config, scenario), seed=scenario.seed,
        p_obs=p_obs, battery_fade=scenario.battery_fade, spall_time_s=scenario.spall_time_s,
        spall_rotor=scenario.spall_rotor, observation=observation,
        observation_hold_s=observation_hold_s, landing_mode=landing_mode, out_dir=out_dir,
        monitor_as_hook=monitor_as_hook)
    if rec.exit_status.value == "error-non-finite":  # stored as an error run, never as flown
        raise RuntimeError(f"the flight ended at t = {rec.flight_time_s:.3f} s: {rec.reason}")
    return rec, mon, executive, mission


def scenario_outcome(pomdp, scenario: Scenario, rec, executive) -> dict[str, Any]:
    """A flown scenario's outcome (the result of :func:`fly_scenario`, whose docstring lists
    its keys) from its record and executive."""

    x = rec.extra
    log = executive.abstraction.log
    transitions = abstract_transitions(log, executive.decisions)
    rewards = pomdp.rewards
    reward = sum(n * float(rewards[s, a]) for s, a, _, n in transitions)
    end = STATE_INDEX[log.rows[-1].state] if log.rows else None
    if end in _END_INDICES:
        reward += float(rewards[end, 0])
    p_map = [float(np.max(pomdp.initial_belief))] + [d.p_map for d in executive.decisions]
    actions = Counter(d.executed for d in executive.decisions)
    extra = {
        "scenario": scenario.as_dict(),
        "exit_status": rec.exit_status.value,
        "reason": rec.reason,
        "flight_time_s": round(float(rec.flight_time_s), 3),
        "landing_site": None if x.get("landing_site") is None else x["landing_site"].get("id"),
        "jam_time_s": x.get("jam_time_s"),
        "jam_detected_s": x.get("jam_detected_s"),
        **{k: x[k] for k in ("bearing_paris_c", "seizure_spall_m") if k in x},  # random process
        "masked_actions": int(x.get("masked_actions", 0)),
        "first_contingency": next(([round(d.t_s, 3), d.executed] for d in executive.decisions
                                   if d.executed != "NoOp"), None),
        "action_counts": dict(sorted(actions.items())),
        **margins(rec, scenario.first_fault_s),
    }
    if "observation_accuracy" in x:
        extra["observation_accuracy"] = x["observation_accuracy"]
    no_failure = bool(x["no_failure"])
    return {
        "completed_original": int(bool(x["original_plan_completed"])),
        "landed_emergency": int(bool(x["landed_emergency"])),
        "terminated": int(bool(x["terminated"])),
        "failed": int(not no_failure),
        **{k: int(v) for k, v in outcomes(failed=not no_failure,
                                          terminated=x["terminated"]).items()},
        "steps": len(executive.decisions),
        "reward": reward,
        "p_minmax": min(p_map),
        "transitions": transitions,
        "observations": abstract_observations(log),
        "extra": extra,
    }


_END_INDICES = frozenset(STATE_INDEX[s] for s in ("C", "T", "FL"))

__all__ = ["CampaignFlights", "Scenario", "ScenarioDistribution", "abstract_observations",
           "abstract_transitions", "campaign_plans", "check_campaign_configs", "draw_scenario",
           "fly_scenario", "fly_scenario_flight", "margins", "scenario_config",
           "scenario_fault_config", "scenario_outcome"]


@dataclass
class CampaignFlights:
    """What every flight of a high-fidelity campaign shares, loaded once per worker: the
    simulator, fault and landing configs, the scenario distribution and the planned mission.

    This is the campaign layer's one door to the simulator (:mod:`uascma.campaign` imports no
    physics): it draws a run's scenario (:meth:`draw`), flies it (:meth:`fly`) and builds the
    LandPract database before the runs start (:meth:`prepare`). ``hifi`` in :meth:`load` is
    any object with the fields of a campaign spec's ``[hifi]`` table
    (:class:`uascma.campaign.spec.HifiCampaign`). ``observation``: the flights' observation
    mode (``synthetic`` or ``estimated``, docs/observations.md; None: the fault config's)."""

    config: Any
    fault_config: FaultConfig
    landing_config: Any
    distribution: ScenarioDistribution
    mission: Any
    observation: str | None = None
    #: the missions of the flight plans a run draws one of (name -> Mission, the config's
    #: order); empty: every run flies ``mission``, the config's ``[route]``
    missions: dict[str, Any] = dataclasses.field(default_factory=dict)
    #: the synthetic readings' mean time between fresh draws of their errors (s; None:
    #: independent each second) and the executive's landing mode (``[hifi]
    #: observation_hold_s`` and ``landing``; :func:`fly_scenario`)
    observation_hold_s: float | None = None
    landing_mode: str = "redecide"

    @classmethod
    def load(cls, hifi: Any) -> CampaignFlights:
        """Load the configs a ``[hifi]`` table names, with its GNC/diagnosis ``profile`` applied
        (:func:`uascma.hifi.config.apply_profile`; absent: the configs' own settings), and plan
        the missions (cached on disk: each flight plan is planned once, by the first process
        that needs it)."""

        cfg, fc = _campaign_configs(hifi)
        lv_p = getattr(hifi, "low_voltage_probability", None)
        dist = ScenarioDistribution(hifi.wind_speed_m_s, hifi.wind_from_deg,
                                    hifi.spall_probability, hifi.spall_onset_fraction,
                                    hifi.medium_fades, lv_p)
        if lv_p is not None:  # sampled per flight: the config's fixed-time event is not flown
            fc = dataclasses.replace(fc, low_voltage=dataclasses.replace(fc.low_voltage,
                                                                         enabled=False))
        missions = {n: build_mission(cfg.with_plan(n)) for n in campaign_plans(hifi, cfg)}
        return cls(cfg, fc,
                   load_landing_config(hifi.landing_config), dist, build_mission(cfg),
                   getattr(hifi, "observation", None), missions,
                   getattr(hifi, "observation_hold_s", None),
                   getattr(hifi, "landing", None) or "redecide")

    def draw(self, battery: str, streams: Stream) -> Scenario:
        """Run's scenario for battery health ``battery`` from the run's stream."""
        durations: float | dict[str, float] = (
            {n: m.plan.duration_s for n, m in self.missions.items()} if self.missions
            else self.mission.plan.duration_s)
        return draw_scenario(self.distribution, battery, streams, plan_duration_s=durations,
                             n_rotors=self.config.airframe.n_rotors,
                             fault_config=self.fault_config, n_packs=len(self.config.packs))

    def fly(self, policy, pomdp, scenario: Scenario, *, p_obs: float, cache_dir
            ) -> dict[str, Any]:
        """Fly ``scenario`` with ``policy`` in the loop (:func:`fly_scenario`)."""
        return fly_scenario(policy, pomdp, scenario, p_obs=p_obs, config=self.config,
                            fault_config=self.fault_config, landing_config=self.landing_config,
                            cache_dir=cache_dir, observation=self.observation,
                            observation_hold_s=self.observation_hold_s,
                            landing_mode=self.landing_mode)

    def flight(self, policy, pomdp, scenario: Scenario, *, p_obs: float, cache_dir,
               out_dir=None, monitor_as_hook: bool = False) -> tuple[Any, Any, Any, Any]:
        """Fly ``scenario`` as :meth:`fly` does, returning the flight itself
        (:func:`fly_scenario_flight`: record, monitor, executive, mission)."""
        return fly_scenario_flight(policy, pomdp, scenario, p_obs=p_obs, config=self.config,
                                   fault_config=self.fault_config,
                                   landing_config=self.landing_config, cache_dir=cache_dir,
                                   observation=self.observation, out_dir=out_dir,
                                   monitor_as_hook=monitor_as_hook)

    def prepare(self, cache_dir) -> None:
        """Build (or load) the LandPract databases the flights share (one per flight plan),
        before the runs start."""

        if not self.missions:
            landing_context(self.config, self.mission, cache_dir, self.landing_config)
        for name, mission in self.missions.items():
            landing_context(self.config.with_plan(name), mission, cache_dir,
                            self.landing_config)


def _campaign_configs(hifi: Any) -> tuple[Any, FaultConfig]:
    """The simulator and fault configs of a ``[hifi]`` table, its spall process and GNC/diagnosis
    profile applied, checked against each other."""
    cfg, fc = apply_profile(getattr(hifi, "profile", None), load_config(hifi.config),
                            with_spall_process(load_fault_config(hifi.fault_config),
                                               getattr(hifi, "spall_process", None)),
                            key="hifi.profile")
    check_vehicle(fc, len(cfg.packs), cfg.path)
    return cfg, fc


def check_campaign_configs(hifi: Any) -> None:
    """Load the simulator, fault and landing configs a ``[hifi]`` table names (its profile
    applied), so that a bad one is one :class:`~uascma.errors.ConfigError` before a campaign
    writes anything."""

    cfg, fc = _campaign_configs(hifi)
    load_landing_config(hifi.landing_config)
    campaign_plans(hifi, cfg)
    observation = getattr(hifi, "observation", None) or fc.observation
    if getattr(hifi, "observation_hold_s", None) is not None and observation == "estimated":
        raise ConfigError("a hold applies to the synthetic observations; this campaign's are "
                          "estimated (the estimators' own readings)", key="hifi.observation_hold_s")


def campaign_plans(hifi: Any, cfg) -> tuple[str, ...]:
    """The flight plans a ``[hifi]`` table's runs draw from: its ``plans`` (``"all"``: every
    plan of the simulator config ``cfg``, in its order; absent: none, the config's ``[route]``).

    Raises:
        ConfigError: ``hifi.plans`` names a plan the config does not have (naming it and the
            config's plans), or is ``"all"`` of a config without ``[plans]``.
    """
    plans = getattr(hifi, "plans", None)
    if plans is None:
        return ()
    known = cfg.plan_names
    if plans == "all":
        if not known:
            raise ConfigError(f"'all' of a simulator config without [plans] ({cfg.path})",
                              key="hifi.plans")
        return known
    for name in plans:
        if name not in known:
            raise ConfigError(f"unknown flight plan {name!r}; the simulator config "
                              f"({cfg.path}) has {', '.join(known) or 'no [plans]'}",
                              key="hifi.plans")
    return tuple(plans)
