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
the distributions each run's scenario is drawn from (:class:`HifiCampaign`; every key optional)::

    [hifi]
    config = ""                        # simulator config (TOML); "" = the packaged hifi.toml
    fault_config = ""                  # fault config; "" = the packaged faults.toml
    landing_config = ""                # landing config; "" = the packaged landing.toml
    wind_speed_m_s = [2.0, 8.0]        # steady wind speed, uniform in [min, max]
    wind_from_deg = [0.0, 360.0]       # direction it blows from, uniform in [min, max]
    spall_probability = 0.5            # P(a spall occurs in a flight) (paper: 0.5)
    spall_onset_fraction = [0.15, 0.65]  # onset uniform in this fraction of the plan duration
    medium_fades = ["capacity", "power"] # battery health M: one of these fades, uniformly
    runs_per_task = 1                  # flights per task
    observation = "synthetic"          # or "estimated": the CMA observes its estimators (issue 17)

Either simulator's spec may name, at the top level, ``observation_model = "F.npz"``: a learned
observation model (``uascma calibrate --observations``, issue 17) that the cells' policies are
made for and, in a transition-matrix campaign, that the simulator draws observations from, in
place of the paper's model at the cell's P_o (which then only labels the cell).

A campaign with the online planner ``pomcp`` may set its budget in a ``[pomcp]`` table (every
key optional; the defaults of :class:`uascma.policies.PolicySettings`)::

    [pomcp]
    simulations = 1000                 # per decision (> 0, whole)
    seconds = 0.1                      # per decision (> 0); with simulations: whichever first
    exploration = 0.776                # UCB constant (>= 0)

A problem raises :class:`~uascma.errors.ConfigError` naming the file and the key.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from uascma import validate
from uascma.configio import read_toml
from uascma.errors import ConfigError
from uascma.names import OBSERVATION_MODES
from uascma.policies import POLICY_NAMES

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
    fade the pack has (uniform over ``medium_fades``; G has none, P both). Defaults: the paper
    gives P(spall) = 0.5 ("Policies and Policy Evaluation") and says wind speed and direction
    were varied without giving their ranges; 2-8 m/s from any direction is our assumption (a
    light-to-fresh breeze the 2.4 kg hexacopter flies in; ``docs/campaigns.md``). The onset
    window is the fault config's (``configs/faults.toml``).
    """

    config: str | None = None
    fault_config: str | None = None
    landing_config: str | None = None
    wind_speed_m_s: tuple[float, float] = (2.0, 8.0)
    wind_from_deg: tuple[float, float] = (0.0, 360.0)
    spall_probability: float = 0.5
    spall_onset_fraction: tuple[float, float] = (0.15, 0.65)
    medium_fades: tuple[str, ...] = MEDIUM_FADES
    runs_per_task: int = 1
    observation: str = "synthetic"

    def to_mapping(self) -> dict[str, Any]:
        """The ``[hifi]`` table."""
        out: dict[str, Any] = {
            "wind_speed_m_s": list(self.wind_speed_m_s),
            "wind_from_deg": list(self.wind_from_deg),
            "spall_probability": self.spall_probability,
            "spall_onset_fraction": list(self.spall_onset_fraction),
            "medium_fades": list(self.medium_fades), "runs_per_task": self.runs_per_task}
        if self.observation != "synthetic":
            out["observation"] = self.observation
        for key in ("config", "fault_config", "landing_config"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return out


@dataclass(frozen=True)
class PomcpCampaign:
    """The ``[pomcp]`` table: the online planner's budget (``None``: the default)."""

    simulations: int | None = None
    seconds: float | None = None
    exploration: float | None = None

    def policy_settings(self) -> dict[str, Any]:
        """The :class:`uascma.policies.PolicySettings` fields this table sets."""
        out: dict[str, Any] = {}
        if self.simulations is not None or self.seconds is not None:
            out["pomcp_simulations"] = self.simulations
            out["pomcp_seconds"] = self.seconds
        if self.exploration is not None:
            out["pomcp_exploration"] = self.exploration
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
        elif d["hifi"]["observation"] == "synthetic":  # so is a synthetic hifi spec's (issue 17)
            d["hifi"].pop("observation")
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

    @property
    def digest(self) -> str:
        """SHA-256 of the content: a changed spec has a different digest."""
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True,
                                         allow_nan=False).encode()).hexdigest()


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign spec file."""
    return parse_spec(read_toml(path), path=str(path))


def parse_spec(data: Mapping[str, Any], *, path: str = "<spec>") -> CampaignSpec:
    """Validate a parsed spec mapping."""

    def err(message: str, key: str) -> ConfigError:
        return ConfigError(message, key=key, path=path)

    top = {"name", "simulator", "policies", "p_obs", "batteries", "runs_per_cell",
           "master_seed", "tmat", "hifi", "solver", "model_config", "pomcp",
           "observation_model"}
    for key in data:
        if key not in top:
            raise err(f"unknown key (expected one of: {', '.join(sorted(top))})", key)
    for key in ("simulator", "policies", "p_obs", "batteries", "runs_per_cell", "master_seed"):
        if key not in data:
            raise err("missing", key)
    name = data.get("name", Path(path).stem)
    if not isinstance(name, str) or not name:
        raise err("must be a non-empty string", "name")
    simulator = data["simulator"]
    if simulator not in SIMULATORS:
        raise err(f"must be one of {', '.join(SIMULATORS)}, not {simulator!r}", "simulator")
    other = "tmat" if simulator == "hifi" else "hifi"
    if other in data:
        raise err(f"a {simulator!r} campaign has no [{other}] table", other)
    policies = _string_list(data["policies"], "policies", POLICY_NAMES, err)
    batteries = _string_list(data["batteries"], "batteries", BATTERIES, err)
    p_obs = data["p_obs"]
    if not isinstance(p_obs, list) or not p_obs:
        raise err("must be a non-empty list of numbers", "p_obs")
    values = []
    for i, p in enumerate(p_obs):
        values.append(validate.number(p, f"p_obs[{i}]", path=path, lo=0.5, hi=1.0,
                                      lo_open=True))
    if len(set(values)) != len(values):
        raise err("lists a value twice", "p_obs")
    runs = _positive_int(data["runs_per_cell"], "runs_per_cell", path)
    seed = validate.integer(data["master_seed"], "master_seed", path=path, lo=0, hi=2**63 - 1)

    tmat = data.get("tmat", {})
    if not isinstance(tmat, Mapping):
        raise err("must be a table", "tmat")
    for key in tmat:
        if key not in ("steps", "runs_per_task"):
            raise err("unknown key (expected one of: runs_per_task, steps)", f"tmat.{key}")
    steps = _positive_int(tmat.get("steps", 100), "tmat.steps", path)
    per_task = _positive_int(tmat.get("runs_per_task", 100), "tmat.runs_per_task", path)

    solver = data.get("solver", {})
    if not isinstance(solver, Mapping):
        raise err("must be a table", "solver")
    for key in solver:
        if key not in ("sarsop_precision", "sarsop_timeout_s"):
            raise err("unknown key (expected one of: sarsop_precision, sarsop_timeout_s)",
                      f"solver.{key}")
    precision = _positive_float(solver.get("sarsop_precision", 1e-3), "solver.sarsop_precision",
                                path)
    timeout = solver.get("sarsop_timeout_s", 60.0)
    if timeout is not None:
        timeout = _positive_float(timeout, "solver.sarsop_timeout_s", path)
    model_config = data.get("model_config")
    if model_config is not None and not isinstance(model_config, str):
        raise err("must be a path string", "model_config")
    if model_config is not None and not Path(model_config).is_absolute():
        model_config = str((Path(path).parent / model_config).resolve())
    hifi = _parse_hifi(data.get("hifi", {}), path, err) if simulator == "hifi" else None
    pomcp = _parse_pomcp(data["pomcp"], path, err) if "pomcp" in data else None
    obs_model = data.get("observation_model")
    if obs_model is not None and (not isinstance(obs_model, str) or not obs_model):
        raise err("must be a path string (an .npz of uascma calibrate --observations)",
                  "observation_model")
    if obs_model is not None and not Path(obs_model).is_absolute():
        obs_model = str((Path(path).parent / obs_model).resolve())
    return CampaignSpec(name, simulator, policies, tuple(values), batteries, runs, seed, steps,
                        per_task, precision, timeout, model_config, path, hifi, pomcp,
                        obs_model)


def _parse_pomcp(tab: Any, path: str, err) -> PomcpCampaign:
    if not isinstance(tab, Mapping):
        raise err("must be a table", "pomcp")
    for key in tab:
        if key not in ("simulations", "seconds", "exploration"):
            raise err("unknown key (expected one of: exploration, seconds, simulations)",
                      f"pomcp.{key}")
    sims = tab.get("simulations")
    if sims is not None:
        sims = _positive_int(sims, "pomcp.simulations", path)
    seconds = tab.get("seconds")
    if seconds is not None:
        seconds = _positive_float(seconds, "pomcp.seconds", path)
    c = tab.get("exploration")
    if c is not None:
        c = validate.number(c, "pomcp.exploration", path=path, lo=0.0)
    return PomcpCampaign(sims, seconds, c)


def _parse_hifi(tab: Any, path: str, err) -> HifiCampaign:
    if not isinstance(tab, Mapping):
        raise err("must be a table", "hifi")
    keys = {f for f in HifiCampaign.__dataclass_fields__}
    for key in tab:
        if key not in keys:
            raise err(f"unknown key (expected one of: {', '.join(sorted(keys))})", f"hifi.{key}")
    d = HifiCampaign()

    def interval(key: str, lo: float, hi: float) -> tuple[float, float]:
        value = tab.get(key, list(getattr(d, key)))
        if not isinstance(value, list) or len(value) != 2:
            raise err("must be a list [min, max] of two numbers", f"hifi.{key}")
        a, b = (validate.number(v, f"hifi.{key}", path=path) for v in value)  # finite
        if not lo <= a <= b <= hi:
            raise err(f"[{a:g}, {b:g}] is not an interval inside [{lo:g}, {hi:g}] with "
                      "min <= max", f"hifi.{key}")
        return a, b

    def config_path(key: str) -> str | None:
        value = tab.get(key, "")
        if not isinstance(value, str):
            raise err("must be a path string", f"hifi.{key}")
        if value and not Path(value).is_absolute():
            value = str((Path(path).parent / value).resolve())
        return value or None
    p = validate.number(tab.get("spall_probability", d.spall_probability),
                        "hifi.spall_probability", path=path, lo=0.0, hi=1.0)
    fades = _string_list(tab.get("medium_fades", list(d.medium_fades)), "hifi.medium_fades",
                         MEDIUM_FADES, err)
    mode = tab.get("observation", d.observation)
    if mode not in OBSERVATION_MODES:
        raise err(f"must be one of {', '.join(OBSERVATION_MODES)}, not {mode!r}",
                  "hifi.observation")
    return HifiCampaign(
        observation=mode,
        config=config_path("config"), fault_config=config_path("fault_config"),
        landing_config=config_path("landing_config"),
        wind_speed_m_s=interval("wind_speed_m_s", 0.0, 30.0),
        wind_from_deg=interval("wind_from_deg", 0.0, 360.0),
        spall_probability=float(p),
        spall_onset_fraction=interval("spall_onset_fraction", 0.0, 1.0),
        medium_fades=fades,
        runs_per_task=_positive_int(tab.get("runs_per_task", d.runs_per_task),
                                    "hifi.runs_per_task", path))


def _string_list(value, key, allowed, err) -> tuple[str, ...]:
    if not isinstance(value, list) or not value:
        raise err("must be a non-empty list", key)
    for i, v in enumerate(value):
        if v not in allowed:
            raise err(f"{v!r} is not one of {', '.join(allowed)}", f"{key}[{i}]")
    if len(set(value)) != len(value):
        raise err("lists a value twice", key)
    return tuple(value)


#: Largest count (runs per cell, steps, runs per task) a spec may ask for; the campaign's total
#: is also checked against the memory budget when it starts (``runner.check_campaign_size``).
MAX_COUNT = 10**12


def _positive_int(value, key, path) -> int:
    if isinstance(value, int) and not isinstance(value, bool) and value <= 0:
        raise ConfigError(f"must be an integer > 0, not {value!r}", key=key, path=path)
    return validate.integer(value, key, path=path, lo=1, hi=MAX_COUNT)


def _positive_float(value, key, path) -> float:
    return validate.number(value, key, path=path, lo=0.0, lo_open=True)
