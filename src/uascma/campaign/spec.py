"""Campaign specs (TOML), validated on load like the model config.

A campaign is a grid of *cells* (policy x P_o x battery health), ``runs_per_cell`` runs each,
on one simulator, from one master seed. Example::

    name = "quick"
    simulator = "tmat"            # "tmat" (transition matrix) or "hifi" (high fidelity)
    policies = ["true-mdp", "obs-mdp", "map-mdp", "pomdp", "noop"]
    p_obs = [1.0, 0.8, 0.6]
    batteries = ["G", "M", "P"]
    runs_per_cell = 200
    master_seed = 2023

    [tmat]
    steps = 100                   # decisions per run (paper: 100)
    runs_per_task = 100           # runs simulated together in one task

    [solver]
    sarsop_precision = 1e-3
    sarsop_timeout_s = 60

A high-fidelity campaign (``simulator = "hifi"``) has a ``[hifi]`` table instead of ``[tmat]``:
the distributions each run's scenario is drawn from (:class:`HifiCampaign`; the three config
paths optional, ``spall_*`` optional: absent, the fault config's ``[spall]``)::

    [hifi]
    config = ""                        # simulator config (TOML); "" = the packaged hifi.toml
    fault_config = ""                  # fault config; "" = the packaged faults.toml
    landing_config = ""                # landing config; "" = the packaged landing.toml
    wind_speed_m_s = [2.0, 8.0]        # steady wind speed, uniform in [min, max]
    wind_from_deg = [0.0, 360.0]       # direction it blows from, uniform in [min, max]
    spall_probability = 0.5            # P(a spall occurs in a flight); default the fault config's
    spall_onset_fraction = [0.15, 0.65]  # onset uniform in this fraction of the plan duration
                                       # (default the fault config's [spall] onset window)
    medium_fades = ["capacity", "power"] # battery health M: one of these fades, uniformly
    runs_per_task = 1                  # flights per task
    observation = "synthetic"          # or "estimated": the CMA observes its estimators
                                       # (docs/observations.md); optional, default the fault
                                       # config's [abstraction] one
    plans = "all"                      # or ["name", ...]: each flight flies one of the simulator
                                       # config's [plans], uniformly; optional, default its [route]
    low_voltage_probability = 0.15     # P(a sudden low-voltage event in a flight), at a time and
                                       # on a pack of the fault config's [low_voltage_event];
                                       # optional, default none
    profile = "paper"                  # GNC/diagnosis profile: "paper" or "uascma" (docs/
                                       # faults.md); optional, default the configs' own settings
    spall_process = "random"           # or "deterministic": how a spall grows to the jam
                                       # (docs/faults.md); optional, default the fault
                                       # config's [spall] process
    observation_hold_s = 1.0           # synthetic readings: mean time (s, >= 1) between fresh
                                       # draws of a reading's error, same accuracy P_o each
                                       # second; optional, default 1: independent (the paper's;
                                       # docs/terminations.md)
    landing = "redecide"               # or "commit": a landing once chosen is flown to its end
                                       # (Terminate still allowed); optional, default redecide
                                       # (the paper's; docs/terminations.md)

Either simulator's spec may name, at the top level, ``observation_model = "F.npz"``: a learned
observation model (``uascma calibrate --observations``, docs/observations.md) that the cells'
policies are made for and, in a transition-matrix campaign, that the simulator draws observations
from, in place of the paper's model at the cell's P_o (which then only labels the cell).

A campaign with the online planner ``pomcp`` may set its budget in a ``[pomcp]`` table (every
key optional; the defaults of :class:`uascma.policies.PolicySettings`)::

    [pomcp]
    simulations = 1000                 # per decision (> 0, whole)
    seconds = 0.1                      # per decision (> 0); with simulations: whichever first
    exploration = 0.776                # UCB constant (>= 0)
    rollout = "mdp"                    # default policy of the rollouts: "mdp" or "random"
    belief = "particle"                # "particle", or "exact" (the simulator's belief at the root)
    prior_visits = 20                  # new nodes start at the MDP's Q-values as if tried K times

Every number is required (:data:`SCHEMA`, :mod:`uascma.schema`: the schema holds no defaults,
docs/reliability.md "Configuration"); the ``[solver]`` and ``[pomcp]`` keys may be left out
for the solvers' own settings. A problem raises :class:`~uascma.errors.ConfigError` naming the
file and the dotted key.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

from uascma import schema
from uascma.configio import read_toml
from uascma.errors import ConfigError
from uascma.names import GNC_PROFILE_NAMES, LANDING_MODES, OBSERVATION_MODES, SPALL_PROCESSES
from uascma.persist import json_digest
from uascma.policies import POLICY_NAMES, PolicySettings

SIMULATORS = ("tmat", "hifi")
BATTERIES = ("G", "M", "P")
#: the single fades battery health M may mean (``uascma.hifi.vehicle.degradation``)
MEDIUM_FADES = ("capacity", "power")


@dataclass(frozen=True)
class HifiCampaign:
    """How a high-fidelity campaign draws each run's scenario (``[hifi]``).

    Every run draws, from its own stream of the master seed: the steady wind speed (m/s) and the
    direction it blows from (degrees clockwise from north), each uniform in its range; whether a
    bearing spall occurs (``spall_probability``), its onset (uniform in ``spall_onset_fraction``
    of the nominal plan's duration) and its rotor (uniform); for battery health M which single
    fade the pack has (uniform over ``medium_fades``; G has none, P both). Defaults: the spall
    probability and onset window are the fault config's (``configs/faults.toml`` ``[spall]``,
    P(spall) = 0.5 from the paper's "Policies and Policy Evaluation"): ``None`` here, set only
    where a spec overrides them. The paper says wind speed and direction were varied without
    giving their ranges; 2-8 m/s from any direction is our assumption (a light-to-fresh breeze
    the 2.4 kg hexacopter flies in; ``docs/campaigns.md``). ``plans``: the flight plans of the
    simulator config's ``[plans]`` a run draws one of, uniformly (a tuple of names, or ``"all"``;
    ``None``: every run flies the config's ``[route]``); ``low_voltage_probability``: P(a sudden
    low-voltage event in a run; ``None``: no run has one), its time and pack drawn as the fault
    config's ``[low_voltage_event]`` says (docs/hifi.md, "Flight plans").
    """

    config: str | None
    fault_config: str | None
    landing_config: str | None
    wind_speed_m_s: tuple[float, float]
    wind_from_deg: tuple[float, float]
    spall_probability: float | None
    spall_onset_fraction: tuple[float, float] | None
    medium_fades: tuple[str, ...]
    runs_per_task: int
    observation: str | None
    plans: tuple[str, ...] | str | None = None
    low_voltage_probability: float | None = None
    #: the GNC/diagnosis profile the flights fly (``uascma.hifi.config.GNC_PROFILES``); None:
    #: the simulator and fault configs' own settings
    profile: str | None = None
    spall_process: str | None = None
    #: the synthetic readings' mean time (s) between fresh draws of their errors
    #: (:class:`uascma.cma.abstraction.PersistentObservationSampler`); None: drawn afresh every
    #: second, the paper's independent readings (a spec's 1 is read as None)
    observation_hold_s: float | None = None
    #: the executive's treatment of a landing already chosen (``commit``); None: ``redecide``,
    #: the paper's (a spec's "redecide" is read as None)
    landing: str | None = None

    def to_mapping(self) -> dict[str, Any]:
        """The ``[hifi]`` table."""
        out: dict[str, Any] = {
            "wind_speed_m_s": list(self.wind_speed_m_s),
            "wind_from_deg": list(self.wind_from_deg),
            "medium_fades": list(self.medium_fades), "runs_per_task": self.runs_per_task}
        if self.spall_probability is not None:  # else the fault config's
            out["spall_probability"] = self.spall_probability
        if self.spall_onset_fraction is not None:
            out["spall_onset_fraction"] = list(self.spall_onset_fraction)
        if self.observation is not None:  # else the fault config's
            out["observation"] = self.observation
        if self.plans is not None:  # else the simulator config's [route]
            out["plans"] = self.plans if isinstance(self.plans, str) else list(self.plans)
        if self.low_voltage_probability is not None:  # else no sampled event
            out["low_voltage_probability"] = self.low_voltage_probability
        if self.profile is not None:  # else the configs' own settings
            out["profile"] = self.profile
        if self.spall_process is not None:  # else the fault config's
            out["spall_process"] = self.spall_process
        if self.observation_hold_s is not None:  # else independent readings
            out["observation_hold_s"] = self.observation_hold_s
        if self.landing is not None:  # else redecide
            out["landing"] = self.landing
        for key in ("config", "fault_config", "landing_config"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return out


@dataclass(frozen=True)
class PomcpCampaign:
    """The ``[pomcp]`` table: the online planner's budget and search (``None``: the default)."""

    simulations: int | None = None
    seconds: float | None = None
    exploration: float | None = None
    rollout: str | None = None
    belief: str | None = None
    prior_visits: int | None = None

    def policy_settings(self) -> dict[str, Any]:
        """The :class:`uascma.policies.PolicySettings` fields this table sets."""
        out: dict[str, Any] = {}
        if self.simulations is not None or self.seconds is not None:
            out["pomcp_simulations"] = self.simulations
            out["pomcp_seconds"] = self.seconds
        for key in ("exploration", "rollout", "belief", "prior_visits"):
            if getattr(self, key) is not None:
                out[f"pomcp_{key}"] = getattr(self, key)
        return out


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign spec."""

    name: str
    simulator: str
    policies: tuple[str, ...]
    p_obs: tuple[float, ...]
    batteries: tuple[str, ...]
    runs_per_cell: int
    master_seed: int
    steps: int
    runs_per_task: int
    sarsop_precision: float
    sarsop_timeout_s: float | None
    model_config: str | None
    path: str = "<spec>"
    hifi: HifiCampaign | None = None
    pomcp: PomcpCampaign | None = None
    observation_model: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """The spec's content (without where it was read from)."""
        d = asdict(self)
        d.pop("path")
        if d["hifi"] is None:  # a transition-matrix spec's digest is what it always was
            d.pop("hifi")
        else:  # so is a hifi spec's without the optional keys
            for key in ("observation", "plans", "low_voltage_probability", "profile",
                        "spall_process", "observation_hold_s", "landing"):
                if d["hifi"][key] is None:
                    d["hifi"].pop(key)
        if d["observation_model"] is None:
            d.pop("observation_model")
        if d["pomcp"] is None:  # so is a spec's without a [pomcp] table
            d.pop("pomcp")
        return d

    @property
    def task_size(self) -> int:
        """Runs per task: ``[tmat] runs_per_task`` or ``[hifi] runs_per_task``."""
        return self.hifi.runs_per_task if self.hifi is not None else self.runs_per_task

    def to_mapping(self) -> dict[str, Any]:
        """The spec in the form of the TOML file: ``parse_spec(spec.to_mapping()) == spec``."""
        out: dict[str, Any] = {
            "name": self.name, "simulator": self.simulator, "policies": list(self.policies),
            "p_obs": list(self.p_obs), "batteries": list(self.batteries),
            "runs_per_cell": self.runs_per_cell, "master_seed": self.master_seed,
            "solver": {"sarsop_precision": self.sarsop_precision,
                       "sarsop_timeout_s": self.sarsop_timeout_s},
        }
        if self.hifi is None:
            out["tmat"] = {"steps": self.steps, "runs_per_task": self.runs_per_task}
        else:
            out["hifi"] = self.hifi.to_mapping()
        if self.model_config is not None:
            out["model_config"] = self.model_config
        if self.pomcp is not None:
            out["pomcp"] = {k: v for k, v in asdict(self.pomcp).items() if v is not None}
        if self.observation_model is not None:
            out["observation_model"] = self.observation_model
        return out

    @cached_property
    def digest(self) -> str:
        """SHA-256 of the content: a changed spec has a different digest (computed once: every
        task of a worker asks for it)."""
        return json_digest(self.as_dict())


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign spec file."""
    return parse_spec(read_toml(path), path=str(path))


#: Largest count (runs per cell, steps, runs per task) a spec may ask for; the campaign's total
#: is also checked against the memory budget when it starts (``runner.check_campaign_size``).
MAX_COUNT = 10**12

#: Most ``p_obs`` values a spec may list (a grid of 1000 P_o is already finer than any figure
#: shows; the list is checked, expanded into tasks and sent with every task).
MAX_P_OBS_VALUES = 1000

#: Longest campaign ``name`` (characters): it is shown in the progress line and the report.
MAX_NAME_LENGTH = 200

#: The policies a spec's ``observation_model`` changes: those that read observations or the
#: belief (``true-mdp`` and ``constrained-mdp`` act on the true state, ``noop`` on nothing).
OBSERVATION_MODEL_POLICIES: tuple[str, ...] = ("obs-mdp", "map-mdp", "pomdp", "qmdp", "pomcp",
                                               "despot", "pomcpow")


_PLAN_NAME_LIST = schema.List(min_len=1, max_len=1000, unique=True,
                              item=schema.Str(nonempty=True))


@dataclass(frozen=True)
class _PlanNames(schema.Field):
    """``[hifi] plans``: ``"all"``, or a list of plan names (each is checked against the
    simulator config's ``[plans]`` when the configs are loaded:
    :func:`uascma.cma.scenarios.campaign_plans`)."""

    def describe(self) -> str:
        """What the field takes (see :meth:`uascma.schema.Field.describe`)."""
        return "'all' or " + _PLAN_NAME_LIST.describe()

    def check(self, value: Any, key: str, path: str | None) -> tuple[str, ...] | str:
        """The checked value (see :meth:`uascma.schema.Field.check`)."""
        if value == "all":
            return "all"
        if not isinstance(value, list) or not 1 <= len(value) <= (_PLAN_NAME_LIST.max_len or 0):
            raise self.fail(value, key, path)
        return tuple(_PLAN_NAME_LIST.check(value, key, path))


def _count(doc: str) -> schema.Int:
    return schema.Int(doc=doc, unit="-", ge=1, le=MAX_COUNT)


def _pair(doc: str, unit: str, lo: float, hi: float, **kw: Any) -> schema.List:
    return schema.List(doc=doc + " [min, max], uniform", min_len=2, max_len=2,
                       item=schema.Num(unit=unit, ge=lo, le=hi), **kw)


def _path(doc: str) -> schema.Str:
    return schema.Str(doc=doc + "; relative to the spec; absent or '': the packaged one",
                      optional=True)


#: The schema of a campaign spec. Every number is required; the optional keys name no number
#: of their own: ``name`` (absent: the file's stem), ``model_config`` and the ``[hifi]`` config
#: paths (absent: the packaged files), ``[solver]`` and ``[pomcp]`` keys (absent: the solvers'
#: own settings, :class:`uascma.policies.PolicySettings`) and ``hifi.spall_probability`` /
#: ``hifi.spall_onset_fraction`` (absent: the fault config's ``[spall]``).
SCHEMA = schema.Table(fields={
    "name": schema.Str(doc="the campaign's name; absent: the file's stem", optional=True,
                       nonempty=True),
    "simulator": schema.Str(doc="tmat (transition matrix) or hifi (high fidelity)",
                            choices=SIMULATORS),
    "policies": schema.List(doc="policies of the grid", min_len=1, max_len=len(POLICY_NAMES),
                            unique=True, item=schema.Str(choices=POLICY_NAMES)),
    "p_obs": schema.List(doc="observation accuracies P_o of the grid", min_len=1,
                         max_len=MAX_P_OBS_VALUES, unique=True,
                         item=schema.PObs()),
    "batteries": schema.List(doc="battery healths of the grid", min_len=1,
                             max_len=len(BATTERIES), unique=True,
                             item=schema.Str(choices=BATTERIES)),
    "runs_per_cell": _count("runs per cell"),
    "master_seed": schema.Int(doc="master seed of every run's stream", ge=0, le=2**63 - 1),
    "model_config": _path("decision-model config (TOML or a packaged name)"),
    "observation_model": schema.Str(doc="a learned observation model (.npz of uascma calibrate "
                                    "--observations) the cells' policies are made for; "
                                    "relative to the spec; absent: the paper's at the cell's "
                                    "P_o", optional=True, nonempty=True),
    "tmat": schema.Table(doc="a 'tmat' campaign's simulation", optional=True, fields={
        "steps": _count("decisions per run (paper: 100)"),
        "runs_per_task": _count("runs simulated together in one task"),
    }),
    "hifi": schema.Table(doc="a 'hifi' campaign's scenario distributions", optional=True,
                         fields={
        "config": _path("simulator config"),
        "fault_config": _path("fault config"),
        "landing_config": _path("landing config"),
        "wind_speed_m_s": _pair("steady wind speed", "m/s", 0.0, 30.0),
        "wind_from_deg": _pair("direction the wind blows from", "deg", 0.0, 360.0),
        "spall_probability": schema.Prob(doc="P(a spall occurs in a flight); absent: the "
                                         "fault config's", optional=True),
        "spall_onset_fraction": _pair("spall onset, fraction of the plan's duration", "-", 0.0,
                                      1.0, optional=True),
        "medium_fades": schema.List(doc="what BH = M means, one drawn uniformly", min_len=1,
                                    max_len=len(MEDIUM_FADES), unique=True,
                                    item=schema.Str(choices=MEDIUM_FADES)),
        "runs_per_task": _count("flights per task"),
        "observation": schema.Str(doc="what the CMA observes: synthetic (the paper's flips) or "
                                  "estimated (the flight's estimators, docs/observations.md); "
                                  "absent: the fault config's", choices=OBSERVATION_MODES,
                                  optional=True),
        "plans": _PlanNames(doc="the simulator config's [plans] a run draws one of: 'all' or "
                            "their names; absent: its [route]", optional=True),
        "low_voltage_probability": schema.Prob(doc="P(a sudden low-voltage event in a flight), "
                                               "time and pack from the fault config's "
                                               "[low_voltage_event]; absent: none",
                                               optional=True),
        "profile": schema.Str(doc="GNC/diagnosis profile of the flights (docs/faults.md); "
                              "absent: the simulator and fault configs' own settings",
                              choices=GNC_PROFILE_NAMES, optional=True),
        "spall_process": schema.Str(doc="how a spall grows to the jam: deterministic or random "
                                    "(docs/faults.md); absent: the fault config's [spall] "
                                    "process", choices=SPALL_PROCESSES, optional=True),
        "observation_hold_s": schema.Num(doc="synthetic readings: mean time between fresh draws "
                                         "of a reading's error (same accuracy P_o each second; "
                                         "docs/terminations.md); absent or 1: independent "
                                         "readings", unit="s", ge=1.0, optional=True),
        "landing": schema.Str(doc="what the executive does with a landing already chosen: "
                              "redecide (the CMA stays active) or commit (flown to its end, "
                              "Terminate still allowed); absent: redecide",
                              choices=LANDING_MODES, optional=True),
    }),
    "solver": schema.Table(doc="how the POMDP policies are solved; absent: the solver's own "
                           "settings (uascma.policies.PolicySettings)", optional=True, fields={
        "sarsop_precision": schema.Num(doc="SARSOP's target gap at the root", unit="reward",
                                       gt=0.0, optional=True),
        "sarsop_timeout_s": schema.Num(doc="SARSOP's time limit", unit="s", gt=0.0,
                                       optional=True),
    }),
    "pomcp": schema.Table(doc="the online planner's budget; absent: its defaults",
                          optional=True, fields={
        "simulations": schema.Int(doc="simulations per decision", unit="-", ge=1, le=MAX_COUNT,
                                  optional=True),
        "seconds": schema.Num(doc="seconds per decision", unit="s", gt=0.0, optional=True),
        "exploration": schema.Num(doc="UCB exploration constant", unit="-", ge=0.0,
                                  optional=True),
        "rollout": schema.Str(doc="default policy of the rollouts", choices=("mdp", "random"),
                              optional=True),
        "belief": schema.Str(doc="the root's belief: particles, or the simulator's exact one",
                             choices=("particle", "exact"), optional=True),
        "prior_visits": schema.Int(doc="new nodes start at the MDP's Q-values as if tried K "
                                   "times", unit="-", ge=0, le=MAX_COUNT, optional=True),
    }),
})

#: ``steps`` and ``runs_per_task`` of a 'hifi' spec, which has no ``[tmat]``: not used by its
#: runs, kept in the spec's digest as they always were (so stores written before resume).
_HIFI_TMAT_FIELDS = (100, 100)


def parse_spec(data: Mapping[str, Any], *, path: str = "<spec>") -> CampaignSpec:
    """Validate a parsed spec mapping (:data:`SCHEMA`)."""

    def err(message: str, key: str) -> ConfigError:
        return ConfigError(message, key=key, path=path)

    simulator = data.get("simulator") if isinstance(data, Mapping) else None
    if simulator in SIMULATORS:  # the wrong table is named before anything inside it
        other = "tmat" if simulator == "hifi" else "hifi"
        if other in data:
            raise err(f"a {simulator!r} campaign has no [{other}] table", other)
    d = schema.check(SCHEMA, data, path)
    simulator = d["simulator"]
    if d[simulator] is None:
        raise err(f"missing (a {simulator!r} campaign has a [{simulator}] table)", simulator)
    name = d["name"] if d["name"] is not None else Path(path).stem
    if len(name) > MAX_NAME_LENGTH:
        raise err(f"{len(name):,} characters; a campaign's name has at most {MAX_NAME_LENGTH}",
                  "name")
    if simulator == "tmat":
        steps, per_task = d["tmat"]["steps"], d["tmat"]["runs_per_task"]
    else:
        steps, per_task = _HIFI_TMAT_FIELDS
    model_config = d["model_config"]
    if model_config is not None and not Path(model_config).is_absolute():
        model_config = str((Path(path).parent / model_config).resolve())
    hifi = _parse_hifi(d["hifi"], path) if simulator == "hifi" else None
    pomcp = PomcpCampaign(**d["pomcp"]) if d["pomcp"] is not None else None
    solver = d["solver"] or {}
    own = PolicySettings()
    precision = solver.get("sarsop_precision")
    precision = own.sarsop_precision if precision is None else precision
    timeout = solver.get("sarsop_timeout_s")
    timeout = own.sarsop_timeout if timeout is None else timeout
    obs_model = d["observation_model"]
    if obs_model is not None:
        if not obs_model.lower().endswith(".npz"):
            raise err(f"{obs_model!r}: an observation model is a .npz file (uascma calibrate "
                      "--observations)", "observation_model")
        if not set(d["policies"]) & set(OBSERVATION_MODEL_POLICIES):
            raise err("no policy of the spec uses it (the spec's: "
                      f"{', '.join(d['policies'])}); only "
                      f"{', '.join(OBSERVATION_MODEL_POLICIES)} would: remove the key or add "
                      "one of them", "observation_model")
    if obs_model is not None and not Path(obs_model).is_absolute():
        obs_model = str((Path(path).parent / obs_model).resolve())
    return CampaignSpec(name, simulator, tuple(d["policies"]), tuple(d["p_obs"]),
                        tuple(d["batteries"]), d["runs_per_cell"], d["master_seed"], steps,
                        per_task, precision, timeout,
                        model_config, path, hifi, pomcp, obs_model)


def _parse_hifi(tab: dict[str, Any], path: str) -> HifiCampaign:
    def config_path(key: str) -> str | None:
        value = tab[key] or ""
        if value and not Path(value).is_absolute():
            value = str((Path(path).parent / value).resolve())
        return value or None

    fault_config = config_path("fault_config")
    # absent spall keys stay None: the draw takes the fault config's [spall] (one home for the
    # numbers; uascma.hifi.diagnosis.faults.FaultPlan.draw)
    onset = tab["spall_onset_fraction"]
    return HifiCampaign(
        config=config_path("config"), fault_config=fault_config,
        landing_config=config_path("landing_config"),
        wind_speed_m_s=schema.interval(tab["wind_speed_m_s"], "hifi.wind_speed_m_s", path),
        wind_from_deg=schema.interval(tab["wind_from_deg"], "hifi.wind_from_deg", path),
        spall_probability=tab["spall_probability"],
        spall_onset_fraction=(None if onset is None else
                              schema.interval(onset, "hifi.spall_onset_fraction", path)),
        medium_fades=tuple(tab["medium_fades"]),
        runs_per_task=tab["runs_per_task"], observation=tab["observation"],
        plans=tab["plans"], low_voltage_probability=tab["low_voltage_probability"],
        profile=tab["profile"], spall_process=tab["spall_process"],
        # the defaults are read as absent: a spec naming them is the same campaign (digest)
        observation_hold_s=(None if tab["observation_hold_s"] in (None, 1.0)
                            else float(tab["observation_hold_s"])),
        landing=None if tab["landing"] in (None, "redecide") else tab["landing"])
