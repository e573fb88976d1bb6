"""The CMA executive in the high-fidelity loop: a 1 Hz decision hook of :class:`FlightSim`.

Every second (the MDP epoch, paper "System Architecture") :class:`CMAExecutive`

1. reads the true state and observation of that second from the flight's abstraction
   (:class:`uascma.cma.abstraction.Abstraction`, the observer of the fault monitor
   :class:`uascma.hifi.diagnosis.faults.FaultMonitor`, which logs them at the same instant, just
   before);
2. updates the belief with the action executed a second ago and this observation
   (:class:`uascma.pomdp.updater.DiscreteUpdater`, conditioned on the flight still going, as the
   transition-matrix simulator does);
3. asks the policy (a :class:`uascma.policies.policies.Policy`: the
   ``actions(states, beliefs, observations, map_states)`` batch interface; the executive never
   builds or solves one) for an action, and checks it against the action set of the current
   flight status (N: all four; ELPract: NoOp, Terminate, LandASAP; ELASAP: NoOp, Terminate). An
   unavailable choice is replaced by NoOp and counted (``masked``);
4. executes it: NoOp keeps the plan; LandPract takes the nearest checkpoint not yet passed, the
   stored trajectory of largest RM under the EOD predicted for it, and hands the rest of the
   nominal plan to that checkpoint followed by the stored landing to the GNC
   (``FlightSim.set_plan``; plan kind ``landpract``, which the abstraction reads as ELPract);
   LandASAP runs the footprint planner from the vehicle's state and the current EOD (plan kind
   ``landasap``: ELASAP); Terminate computes the parachute descent and ends the flight.

A landing action that cannot be carried out (no stored trajectory ahead and no re-plan, no site in
the footprint) is executed as NoOp, noted, and not retried for ``retry_after_s``. Every action
handler returns an :class:`ActionResult`.

A landing already chosen (``landing_mode``, :data:`uascma.names.LANDING_MODES`): ``redecide``
(the default, the paper's case study: "the CMA-MDP is still active but its available action set
is reduced") lets the policy escalate from ELPract to LandASAP; ``commit`` flies a landing once
chosen to its end: during ELPract and ELASAP a LandASAP choice is executed as NoOp, with a note
(counted in ``kept_landings``), and Terminate stays available, as in the paper's action sets of
both statuses.

What the executive drives is typed by three protocols: the :class:`Simulator` (the part of
:class:`uascma.hifi.vehicle.flight.FlightSim` it reads and commands), the policy
(:class:`uascma.policies.policies.Policy`) and the :class:`AbstractionSource` (the state and
observation of the latest epoch).

Definitions of the outcome flags (the transition-matrix simulator's, :mod:`uascma.tmat.simulator`):
*original flight plan completed*: the flight reached C on the nominal (delivery) plan, never
diverted (exit status ``completed``); *landed at an emergency site*: C on a LandPract or LandASAP
plan (``landed``); *terminated*: T; *no_failure*: the flight did not reach FL (unstable,
battery, collision); *safe*: the paper's reading, no failure and not terminated
(:mod:`uascma.readings`).

:func:`fly_with_cma` is the thin runner ``uascma fly --policy`` uses: the fault layer's flight
(:func:`uascma.hifi.fault_flights.fly_with_faults`) with the executive added.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from uascma.cma.abstraction import Abstraction, AbstractionRow, attach_abstraction
from uascma.errors import ConfigError, UascmaError
from uascma.hifi.contingency.config import LandingConfig, load_landing_config
from uascma.hifi.contingency.footprint import SiteTable, plan_landasap, site_table
from uascma.hifi.contingency.landpract import load_or_build, load_profile_w, per_second_mean, splice
from uascma.hifi.contingency.parachute import parachute_descent
from uascma.hifi.diagnosis.faults import ESTIMATED_SUMMARY_KEYS, FAULT_SUMMARY_KEYS
from uascma.hifi.fault_flights import prepare_fault_flight
from uascma.hifi.mission import flight_stream, summary_json
from uascma.hifi.mission_cache import mission_sites
from uascma.hifi.vehicle import kernel_paths
from uascma.hifi.vehicle.airframe import Airframe
from uascma.hifi.vehicle.battery import Battery
from uascma.hifi.vehicle.flight import FlightSettings, HeightMap
from uascma.hifi.vehicle.trajectory import Trajectory
from uascma.io import atomic_open
from uascma.model.pomdp import OBSERVATION_NAMES
from uascma.model.states import (
    ACTION_INDEX,
    ACTIONS,
    AVAILABLE_ACTIONS,
    END_STATES,
    STATE_INDEX,
    STATE_NAMES,
)
from uascma.names import LANDING_MODES
from uascma.policies.policies import Policy
from uascma.pomdp.updater import DiscreteUpdater
from uascma.readings import outcomes

NOOP = ACTION_INDEX["NoOp"]
TERMINATE = ACTION_INDEX["Terminate"]
LANDASAP = ACTION_INDEX["LandASAP"]
LANDPRACT = ACTION_INDEX["LandPract"]
OBSERVATION_INDEX = {o: i for i, o in enumerate(OBSERVATION_NAMES)}
FLYING_MASK = np.array([s not in END_STATES for s in STATE_NAMES])

#: plan kinds the executive hands to the GNC (``abstraction.flight_status_of_plan`` reads them)
LANDPRACT_KIND = "landpract"
LANDASAP_KIND = "landasap"

#: what ``uascma fly --policy`` adds to the flight summary
CMA_SUMMARY_KEYS = ("policy", "original_plan_completed", "safe", "no_failure",
                    "landed_emergency", "terminated", "landing_site", "parachute_touchdown_m",
                    "actions", "masked_actions", "belief_fallbacks")


def outcome_flags(exit_status: str) -> dict[str, bool]:
    """The transition-matrix simulator's outcome flags for a flight's exit status value."""
    return {
        "original_plan_completed": exit_status == "completed",
        "landed_emergency": exit_status == "landed",
        "terminated": exit_status == "terminated",
        **outcomes(failed=exit_status not in ("completed", "landed", "terminated", "running"),
                   terminated=exit_status == "terminated"),
    }


class Simulator(Protocol):
    """What the executive reads of and commands to the flight
    (:class:`uascma.hifi.vehicle.flight.FlightSim` is one)."""

    airframe: Airframe
    battery: Battery
    settings: FlightSettings
    heightmap: HeightMap | None
    plan: Trajectory
    working: np.ndarray
    wind_mean_m_s: np.ndarray
    t_eod_s: float
    events: list[tuple[float, str]]

    @property
    def position_m(self) -> np.ndarray:
        """(3,) position, m."""
        ...

    @property
    def velocity_m_s(self) -> np.ndarray:
        """(3,) velocity, m/s."""
        ...

    @property
    def plan_time_s(self) -> float:
        """Time along the plan being flown, s."""
        ...

    def predicted_load_w(self) -> np.ndarray:
        """Predicted battery power each second of the rest of the plan, W."""
        ...

    def set_plan(self, plan: Trajectory) -> None:
        """Hand a new plan to the GNC."""
        ...

    def terminate(self, reason: str = ...) -> None:
        """End the flight (flight termination)."""
        ...


class AbstractionSource(Protocol):
    """Where the executive reads each second's true state and observation
    (:class:`uascma.cma.abstraction.Abstraction` is one)."""

    def latest(self) -> AbstractionRow | None:
        """The row of the latest epoch (None before the first)."""
        ...


@dataclass(frozen=True)
class ActionResult:
    """What an action handler did: the action executed (index into ``ACTIONS``: the one asked,
    or NoOp when it could not be carried out), the note saying why not (empty when it was), and
    for a landing the plan handed to the GNC and the site's record."""

    executed: int
    note: str = ""
    plan: Trajectory | None = None
    site: dict[str, Any] | None = None


@dataclass
class LandingContext:
    """What the landing actions need: the usable sites, the LandPract database, a city planner
    (or None: LandASAP then uses obstacle-free trajectories, LandPract cannot re-plan) and the
    landing config (:class:`uascma.hifi.contingency.config.LandingConfig`)."""

    sites: list
    database: Any
    planner: Any
    config: Any
    _sites_table: Any = field(default=None, init=False, repr=False, compare=False)

    @property
    def sites_table(self) -> SiteTable:
        """:func:`uascma.hifi.contingency.footprint.site_table` of :attr:`sites`, made on first
        use (LandASAP ranks the sites by it at every query)."""
        if self._sites_table is None or len(self._sites_table.x_m) != len(self.sites):
            self._sites_table = site_table(self.sites)
        return self._sites_table


@dataclass
class Decision:
    """One decision: time, true state, observation, MAP state and its probability, the policy's
    choice, what was executed and a note when they differ."""

    t_s: float
    state: str
    observation: str
    map_state: str
    p_map: float
    chosen: str
    executed: str
    note: str = ""


@dataclass(frozen=True)
class PendingDecision:
    """A decision instant observed and not yet acted on: time (s), true state, observation and
    MAP state (indices into ``STATE_NAMES`` / ``OBSERVATION_NAMES``), true flight status."""

    t_s: float
    state: int
    observation: int
    flight_status: str
    map_state: int


def plan_load_w(sim: Simulator, traj: Trajectory) -> np.ndarray:
    """Predicted battery power (W) each second of ``traj`` flown with the sim's working rotors
    (the model ``FlightSim`` predicts its EOD with)."""

    return per_second_mean(load_profile_w(traj, sim.airframe, int(sim.working.sum()),
                                          sim.wind_mean_m_s), traj.dt_s)


@dataclass
class CMAExecutive:
    """The 1 Hz CMA decision hook (see the module docstring).

    ``policy``: a policy object, or None for decisions taken from outside (each second the hook
    only calls :meth:`observe` and leaves the decision :attr:`pending`; the caller, between two
    chunks of ``FlightSim.steps``, calls :meth:`act`); ``updater``: the Bayes filter of the
    POMDP the policy was made for; ``initial_belief`` (S,); ``abstraction``: where the true
    state and observation of each second are read (:func:`prepare_cma_flight` passes the
    :class:`uascma.cma.abstraction.Abstraction` attached to the flight's fault monitor);
    ``landing``: a :class:`LandingContext`; ``policy_rng``: where a randomised policy (one with
    ``uses_random_stream``, such as ``constrained-mdp``) gets its uniform each decision, so that
    its choices depend on the flight's seed only (:func:`prepare_cma_flight` passes a stream of
    the flight's seed).
    """

    policy: Policy | None
    updater: DiscreteUpdater
    initial_belief: np.ndarray
    abstraction: AbstractionSource
    landing: LandingContext
    policy_rng: np.random.Generator | None = None
    retry_after_s: float = 10.0
    period_s: float = 1.0
    landing_mode: str = "redecide"
    belief: np.ndarray = field(init=False)
    decisions: list[Decision] = field(init=False, default_factory=list)
    masked: int = field(init=False, default=0)
    #: landing choices executed as NoOp because a landing was under way (``commit``)
    kept_landings: int = field(init=False, default=0)
    landing_choice: dict | None = field(init=False, default=None)
    parachute: Any = field(init=False, default=None)
    timings_s: dict[str, list[float]] = field(init=False, default_factory=dict)
    pending: PendingDecision | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        check_landing_mode(self.landing_mode)
        self.belief = np.asarray(self.initial_belief, dtype=float).copy()
        self._prev = NOOP
        self._failed_at: dict[int, float] = {}
        self._done = False
        self._eod_kernels = kernel_paths.get()  # the UASCMA_KERNELS switch
        if self.policy is not None:  # a policy that keeps state per flight (pomcp) starts afresh
            self.policy.reset()

    # ---- the hook ----
    def __call__(self, sim: Simulator, t_s: float) -> None:
        if self.finished:
            return
        t0 = time.perf_counter()
        p = self.observe(t_s)
        if self.policy is None:
            return  # an external decision: the caller calls act() before the next chunk
        extra = {}
        if self.policy.uses_random_stream and self.policy_rng is not None:
            extra["uniforms"] = self.policy_rng.random(1)
        a = int(np.asarray(self.policy.actions(np.array([p.state]), self.belief[None, :],
                                               np.array([p.observation]),
                                               np.array([p.map_state]), **extra))[0])
        self.timings_s.setdefault("decide", []).append(time.perf_counter() - t0)
        self.act(sim, a)

    def observe(self, t_s: float) -> PendingDecision:
        """Read the abstraction of ``t_s`` and update the belief with the action executed a
        second ago; the decision of ``t_s`` is then :attr:`pending` until :meth:`act`."""
        row = self.abstraction.latest()
        if row is None or abs(row.t_s - t_s) > 1e-6 or row.terminal:
            raise RuntimeError(f"CMA executive at {t_s} s: no abstraction for this second (the "
                               "fault monitor must run before the executive at the same instant)")
        s, o, fs = STATE_INDEX[row.state], OBSERVATION_INDEX[row.observation], row.FS
        self.belief = self.updater.update(self.belief, self._prev, o)
        m = int(np.argmax(self.belief))
        self.pending = PendingDecision(float(t_s), s, o, fs, m)
        return self.pending

    def act(self, sim: Simulator, action: int) -> Decision:
        """Carry out ``action`` (index into ``ACTIONS``) for the :attr:`pending` decision.

        A choice outside the flight status's action set is replaced by NoOp and counted in
        :attr:`masked`; a landing action that cannot be carried out is executed as NoOp (see the
        module docstring). Returns the logged :class:`Decision`.
        """
        p = self.pending
        if p is None:
            raise RuntimeError("no pending decision: act() follows the executive's call of "
                               "this second")
        self.pending = None
        a = int(action)
        chosen = ACTIONS[a]
        note = ""
        if chosen not in AVAILABLE_ACTIONS[p.flight_status]:
            self.masked += 1
            note = f"{chosen} not available in {p.flight_status}: NoOp"
            a = NOOP
        elif (self.landing_mode == "commit" and p.flight_status != "N"
              and a not in (NOOP, TERMINATE)):
            self.kept_landings += 1
            note = f"{chosen}: the landing under way is flown to its end (commit): NoOp"
            a = NOOP
        r = self.execute_action(sim, p.t_s, a)
        note = note or r.note
        d = Decision(p.t_s, STATE_NAMES[p.state], OBSERVATION_NAMES[p.observation],
                     STATE_NAMES[p.map_state], float(self.belief[p.map_state]), chosen,
                     ACTIONS[r.executed], note)
        self.decisions.append(d)
        assert ACTIONS[r.executed] in AVAILABLE_ACTIONS[p.flight_status]
        self._prev = r.executed
        return d

    @property
    def last_executed(self) -> int:
        """The action (index into ``ACTIONS``) executed at the previous decision (NoOp before
        the first): the one the next belief update predicts with."""
        return self._prev

    @property
    def finished(self) -> bool:
        """Whether a Terminate was carried out (no decision follows)."""
        return self._done

    def mark_finished(self) -> None:
        """No decision follows (a Terminate was carried out by :meth:`execute_action`)."""
        self._done = True

    # ---- the actions ----
    def execute_action(self, sim: Simulator, t_s: float, a: int) -> ActionResult:
        """Carry out action ``a`` decided at ``t_s`` on ``sim`` (the masked choice of
        :meth:`act`): LandPract and LandASAP plan and fly to a site, Terminate opens the
        parachute; a landing that cannot be carried out (or one that failed less than
        ``retry_after_s`` ago) is executed as NoOp with a note. The extension point of an
        executive that acts elsewhere than in a simulator (the MAVLink bridge sends commands)."""
        if a == NOOP:
            return ActionResult(NOOP)
        last = self._failed_at.get(a)
        if last is not None and t_s - last < self.retry_after_s:
            return ActionResult(NOOP, f"{ACTIONS[a]} failed at {last:g} s, not retried yet: NoOp")
        if a == TERMINATE:
            return self._terminate(sim, t_s)
        fn = self._landpract if a == LANDPRACT else self._landasap
        t0 = time.perf_counter()
        r = fn(sim, t_s)
        self.timings_s.setdefault(ACTIONS[a], []).append(time.perf_counter() - t0)
        if r.plan is None:
            self._failed_at[a] = t_s
            return r
        info = r.site
        assert info is not None
        sim.set_plan(r.plan)
        self.landing_choice = info
        sim.events.append((t_s, f"CMA {ACTIONS[a]}: to site {info['id']} ({info['how']}, "
                                f"RM {info['planned_rm']:.3f})"))
        return r

    @staticmethod
    def _cannot(a: int, why: str) -> ActionResult:
        """The result of a landing action ``a`` that cannot be carried out: NoOp."""
        return ActionResult(NOOP, f"{ACTIONS[a]}: {why}: NoOp")

    def _terminate(self, sim: Simulator, t_s: float) -> ActionResult:
        d = parachute_descent(sim.position_m, sim.velocity_m_s, sim.airframe,
                              self.landing.config.parachute, wind_m_s=sim.wind_mean_m_s,
                              heightmap=sim.heightmap)
        self.parachute = d
        self.mark_finished()
        sim.terminate(f"CMA Terminate: parachute, touchdown at "
                      f"({d.touchdown_m[0]:.1f}, {d.touchdown_m[1]:.1f}, {d.touchdown_m[2]:.1f}) m "
                      f"after {d.descent_time_s:.1f} s")
        return ActionResult(TERMINATE)

    def _eod_s(self, sim: Simulator, load_w: np.ndarray) -> float:
        st = sim.settings
        return sim.battery.time_to_eod_s(load_w, 1.0, st.eod_step_s, st.eod_horizon_s,
                                         kernels=self._eod_kernels)

    def _site_info(self, site, how: str, action: str, traj: Trajectory, t_eod: float,
                   **extra) -> dict:
        return dict(action=action, id=site.id, source=site.source, x_m=round(site.x_m, 2),
                    y_m=round(site.y_m, 2), altitude_m=round(site.altitude_m, 2),
                    radius_m=site.radius_m, risk=site.risk, how=how,
                    plan_duration_s=round(traj.duration_s, 2), t_eod_s=round(t_eod, 2),
                    planned_rm=round(1.0 - traj.duration_s / t_eod, 4) if t_eod > 0
                    else float("-inf"), **extra)

    def _landpract(self, sim: Simulator, t_s: float) -> ActionResult:
        db = self.landing.database
        n_off = 0 if bool(sim.working.all()) else 1
        t_plan = sim.plan_time_s
        cp = db.nearest_checkpoint(sim.position_m, t_plan)
        entries = db.entries_from(cp.index)
        if not entries:
            return self._cannot(LANDPRACT, f"no stored trajectory from checkpoint {cp.index}")
        lead = cp.plan_time_s - t_plan
        dist = float(np.linalg.norm(cp.position_m - sim.position_m))
        if lead >= -sim.plan.dt_s:
            head = sim.predicted_load_w()[: max(math.ceil(lead), 0)]

            def t_eod_at_checkpoint(e) -> float:
                # the EOD at the checkpoint, flying the nominal plan there, then the landing
                return self._eod_s(sim, np.concatenate([head, e.load_w[n_off]])) - max(lead, 0.0)

            choice = db.query(sim.position_m, t_eod_at_checkpoint, plan_time_s=t_plan)
            traj = splice(sim.plan, t_plan, choice)
            if traj is not None:
                traj = Trajectory(traj.samples, traj.dt_s, kind=LANDPRACT_KIND,
                                  meta=dict(traj.meta))
                t_eod = self._eod_s(sim, plan_load_w(sim, traj))
                return ActionResult(LANDPRACT, plan=traj, site=self._site_info(
                    choice.entry.site, "stored trajectory from the checkpoint ahead",
                    "LandPract", traj, t_eod, checkpoint=cp.index,
                    checkpoint_m=[round(float(v), 2) for v in cp.position_m],
                    distance_to_checkpoint_m=round(dist, 2), lead_s=round(lead, 2),
                    stored_flight_time_s=round(choice.entry.flight_time_s, 2),
                    stored_rm_at_checkpoint=round(choice.reachability_margin, 4)))
        # every checkpoint is behind: fly from here to the best stored site of the nearest one
        choice = db.query(sim.position_m, lambda e: self._eod_s(sim, e.load_w[n_off]))
        planner = self.landing.planner
        if planner is None:
            return self._cannot(LANDPRACT, "past the last checkpoint and no planner to re-plan")
        site = choice.entry.site
        tgt = site.position_m + np.array([0.0, 0.0, self.landing.config.sites.touchdown_height_m])
        try:
            traj = planner.plan(sim.position_m, tgt,
                                exempt_buildings=() if site.building is None
                                else (site.building,),
                                initial_velocity_m_s=sim.velocity_m_s, kind=LANDPRACT_KIND,
                                key_prefix="landpract")
        except ConfigError as e:
            return self._cannot(LANDPRACT, f"re-plan to site {site.id} failed ({e})")
        t_eod = self._eod_s(sim, plan_load_w(sim, traj))
        return ActionResult(LANDPRACT, plan=traj, site=self._site_info(
            site, "re-planned to the nearest checkpoint's best site", "LandPract", traj, t_eod,
            checkpoint=cp.index, checkpoint_m=[round(float(v), 2) for v in cp.position_m],
            distance_to_checkpoint_m=round(dist, 2)))

    def _landasap(self, sim: Simulator, t_s: float) -> ActionResult:
        lc = self.landing.config
        t_eod = float(sim.t_eod_s)
        if not t_eod > 0:
            return self._cannot(LANDASAP, "no energy left (t_EOD <= 0)")
        ch = plan_landasap(sim.position_m, sim.velocity_m_s, t_eod, self.landing.sites,
                           lc.footprint, planner=self.landing.planner,
                           touchdown_height_m=lc.sites.touchdown_height_m,
                           sites_table=self.landing.sites_table)
        if ch is None:
            return self._cannot(LANDASAP, "no plannable landing site inside the footprint")
        traj = Trajectory(ch.trajectory.samples, ch.trajectory.dt_s, kind=LANDASAP_KIND,
                          meta=dict(ch.trajectory.meta))
        t_eod2 = self._eod_s(sim, plan_load_w(sim, traj))
        return ActionResult(LANDASAP, plan=traj, site=self._site_info(
            ch.site, "footprint planner", "LandASAP", traj, t_eod2,
            sites_in_footprint=len(ch.candidates), footprint_t_eod_s=round(t_eod, 2)))

    # ---- results ----
    def summary(self, record) -> dict[str, Any]:
        """The JSON additions of ``uascma fly --policy`` (keys :data:`CMA_SUMMARY_KEYS`)."""
        flags = outcome_flags(record.exit_status.value)
        site = None
        if self.landing_choice is not None and record.exit_status.value == "landed":
            site = dict(self.landing_choice)
            end = record.log[-1, 1:4]
            site["touchdown_error_m"] = round(float(np.hypot(end[0] - site["x_m"],
                                                             end[1] - site["y_m"])), 3)
        elif self.landing_choice is not None:
            site = dict(self.landing_choice, reached=False)
        chute = None
        if self.parachute is not None:
            chute = [round(float(v), 2) for v in self.parachute.touchdown_m]
        return {
            "policy": ("external" if self.policy is None
                       else getattr(self.policy, "name", type(self.policy).__name__)),
            **{k: flags[k] for k in ("original_plan_completed", "safe", "no_failure",
                                     "landed_emergency", "terminated")},
            "landing_site": site,
            "parachute_touchdown_m": chute,
            "actions": [[round(d.t_s, 3), d.executed] for d in self.decisions],
            "masked_actions": self.masked,
            "belief_fallbacks": int(self.updater.fallbacks),
        }

    def save(self, out_dir) -> Path:
        """Write ``cma.csv``: every decision (time, state, observation, MAP state and its
        probability, chosen and executed action, note)."""
        p = Path(out_dir) / "cma.csv"
        with atomic_open(p, "w") as fh:  # no truncated file under its name on a full disk
            fh.write("t_s,state,observation,map_state,p_map,chosen,executed,note\n")
            for d in self.decisions:
                fh.write(f"{d.t_s:g},{d.state},{d.observation},{d.map_state},{d.p_map:.6g},"
                         f"{d.chosen},{d.executed},\"{d.note}\"\n")
        return p


# ---- building the landing context and the runner ----------------------------------------------

_CONTEXTS: dict[tuple, LandingContext] = {}


def landing_context(cfg, mission, cache_dir, landing_config=None, *,
                    with_planner: bool = True) -> LandingContext:
    """Usable sites (Castagno + flat roofs), the LandPract database (from ``cache_dir`` or built
    once, ~16 s) and the mission's city planner; cached per process."""

    lc = (landing_config if isinstance(landing_config, LandingConfig)
          else load_landing_config(landing_config))
    key = (id(mission), lc, str(cache_dir), tuple(np.asarray(cfg.wind.mean_m_s).round(9)),
           with_planner)
    if key in _CONTEXTS:
        return _CONTEXTS[key]
    sites = mission_sites(mission, lc, cfg.planner.clearance_m, cfg.planner.vertical_clearance_m)
    db = load_or_build(Path(cache_dir) / "landpract", mission.plan, sites,
                       lambda: mission.city_planner, cfg.airframe, lc.landpract, lc.sites,
                       cfg.planner, cfg.wind.mean_m_s)
    ctx = LandingContext(sites, db, mission.city_planner if with_planner else None, lc)
    _CONTEXTS[key] = ctx
    return ctx


@dataclass
class CMAFlight:
    """A delivery flight with the fault layer and the CMA executive, built and not yet flown.

    ``faults``: the :class:`uascma.hifi.fault_flights.FaultFlight` (its ``sim``, ``monitor``,
    ``mission``, ``config``); ``executive``: the :class:`CMAExecutive`, the sim's last hook;
    ``abstraction``: the monitor's observer the executive reads.
    Fly it with ``sim.run()`` or step it with ``sim.steps()``, then :meth:`finish` the record.
    """

    faults: Any
    executive: CMAExecutive
    abstraction: Abstraction

    @property
    def sim(self):
        """The :class:`uascma.hifi.vehicle.flight.FlightSim`."""
        return self.faults.sim

    @property
    def monitor(self):
        """The flight's :class:`uascma.hifi.diagnosis.faults.FaultMonitor`."""
        return self.faults.monitor

    @property
    def mission(self):
        """The flight's :class:`uascma.hifi.mission.Mission`."""
        return self.faults.mission

    def finish(self, record) -> None:
        """Add the fault layer's and the executive's JSON additions to ``record.extra``."""
        self.faults.finish(record)
        record.extra.update(self.executive.summary(record))


def check_landing_mode(mode: Any, *, key: str = "landing") -> str:
    """``mode`` if it is one of :data:`uascma.names.LANDING_MODES`, else a
    :class:`~uascma.errors.UascmaError` naming ``key``."""
    if mode not in LANDING_MODES:
        raise UascmaError(f"{key} {mode!r}: expected one of {', '.join(LANDING_MODES)}")
    return str(mode)


def prepare_cma_flight(policy, pomdp, *, cache_dir, config=None, landing_config=None,
                       setup: Callable | None = None, forecast_config=None,
                       observation_hold_s: float | None = None, landing_mode: str = "redecide",
                       **fault_kwargs) -> CMAFlight:
    """Build the flight :func:`fly_with_cma` flies, without flying it (same arguments).

    ``policy=None`` leaves every decision to the caller (:meth:`CMAExecutive.act` between the
    chunks of ``sim.steps()``): the loop of :class:`uascma.envs.CMAHighFidelityEnv`.
    """

    ff = prepare_fault_flight(config, **fault_kwargs)
    ctx = landing_context(ff.config if forecast_config is None else forecast_config, ff.mission,
                          cache_dir, landing_config)
    # the policy's own stream: the flight's named stream "policy" (uascma.hifi.mission)
    policy_rng = flight_stream(ff.config.seed, "policy").generator()
    abstraction = attach_abstraction(ff.monitor, observation_hold_s=observation_hold_s)
    ex = CMAExecutive(policy, DiscreteUpdater.for_pomdp(pomdp, FLYING_MASK),
                      pomdp.initial_belief, abstraction, ctx, policy_rng=policy_rng,
                      landing_mode=landing_mode)
    ff.sim.hooks.append(ex)  # after the monitor: it reads the abstraction's row of the instant
    if setup is not None:
        setup(ff.sim, ff.monitor, ff.mission)
    return CMAFlight(ff, ex, abstraction)


def fly_with_cma(policy, pomdp, *, cache_dir, config=None, out_dir=None,
                 landing_config=None, setup: Callable | None = None,
                 forecast_config=None, observation_hold_s: float | None = None,
                 landing_mode: str = "redecide", **fault_kwargs):
    """Fly the delivery with the fault layer and the CMA executive in the loop.

    ``policy``: a policy object (:func:`uascma.policies.make_policy`); ``pomdp``: the CMA POMDP
    it was made for (its transitions, observations and initial belief drive the belief; its P_o
    must be the flight's ``p_obs``); ``cache_dir``: where the LandPract database is kept;
    ``fault_kwargs``: :func:`uascma.hifi.fault_flights.fly_with_faults` arguments (battery, seed,
    spall_time_s, p_obs, ...); ``setup(sim, monitor, mission)``: runs before the flight (after
    the executive is attached); ``out_dir``: where to write the flight's, the monitor's and the
    executive's files (no figures: :func:`uascma.report.flight.write_figures` draws those of
    ``uascma fly --out``); ``forecast_config``: the
    config whose steady wind the LandPract database is planned for (default: the flight's own,
    overrides included; a Monte Carlo campaign passes the forecast so that one database serves
    flights in every wind it draws); ``observation_hold_s``: the synthetic readings' mean
    time between fresh draws of their errors (None or 1: independent each second, the paper's;
    :class:`uascma.cma.abstraction.PersistentObservationSampler`); ``landing_mode``: what the
    executive does with a landing already chosen (:data:`uascma.names.LANDING_MODES`). Returns
    ``(record,
    monitor, executive, mission)``; the record's ``extra`` holds the JSON additions of the
    fault layer and of the executive.
    """
    flight = prepare_cma_flight(policy, pomdp, cache_dir=cache_dir, config=config,
                                landing_config=landing_config, setup=setup,
                                forecast_config=forecast_config,
                                observation_hold_s=observation_hold_s,
                                landing_mode=landing_mode, **fault_kwargs)
    rec = flight.sim.run()
    flight.finish(rec)
    mon, ex = flight.monitor, flight.executive
    if out_dir is not None:
        rec.save(out_dir)
        mon.save(out_dir)
        ex.save(out_dir)
    return rec, mon, ex, flight.mission


def summary_document(rec) -> dict[str, Any]:
    """The ``uascma fly --policy --json`` document: the flight summary, the fault keys and the
    CMA keys."""

    s = summary_json(rec)
    s.update({k: rec.extra[k] for k in FAULT_SUMMARY_KEYS})
    s.update({k: rec.extra[k] for k in ESTIMATED_SUMMARY_KEYS if k in rec.extra})
    s.update({k: rec.extra[k] for k in CMA_SUMMARY_KEYS})
    return json.loads(json.dumps(s, default=float))


__all__ = [
    "CMA_SUMMARY_KEYS",
    "FLYING_MASK",
    "AbstractionSource",
    "ActionResult",
    "CMAExecutive",
    "CMAFlight",
    "Decision",
    "LandingContext",
    "PendingDecision",
    "Simulator",
    "check_landing_mode",
    "fly_with_cma",
    "landing_context",
    "outcome_flags",
    "plan_load_w",
    "prepare_cma_flight",
    "summary_document",
]
