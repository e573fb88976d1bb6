"""Loading and validating the CMA model config (TOML).

The default config is the paper's model, shipped with the package
(``uascma/configs/paper.toml``). :func:`load_model_config` validates everything on load (the file
against :data:`SCHEMA`, :mod:`uascma.schema`): unknown or missing keys, numbers of the wrong type
or not finite, probabilities outside [0, 1], distributions that do not sum to 1, factor rows
that name unknown values or leave a parent combination uncovered. A problem raises
:class:`~uascma.errors.ConfigError` naming the file, the dotted key and the problem; nothing is
partially loaded.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uascma import schema
from uascma.configio import packaged_config_path, read_toml_bytes
from uascma.errors import ConfigError
from uascma.model.factors import Factor, FactorError
from uascma.model.states import ACTIONS, END_STATES, FEATURES, FLIGHT_ACTIONS
from uascma.persist import sha256_hex

logger = logging.getLogger(__name__)

#: Name of the default config shipped with the package.
DEFAULT_CONFIG = "paper.toml"
#: Model configs shipped with the package, selectable by name (``--config paper-fit``).
PACKAGED_MODEL_CONFIGS: tuple[str, ...] = ("paper", "paper-fit")

#: Domains of the variables a factor may have as parent.
VARIABLE_DOMAINS: dict[str, tuple[str, ...]] = {
    **FEATURES,
    "A": FLIGHT_ACTIONS,
    "FS_next": FEATURES["FS"],
}

#: The factors of the DDN: parents (fixed by the model's structure) and child domain (``None``
#: for an event probability).
FACTOR_SPECS: dict[str, tuple[tuple[str, ...], tuple[str, ...] | None]] = {
    "motor_health": (("MH",), FEATURES["MH"]),
    "motor_margin": (("A", "MH", "MM"), FEATURES["MM"]),
    "reachability_margin": (("A", "MH", "BH", "RM"), FEATURES["RM"]),
    "completion": (("FS_next",), None),
    "control_failure": (("FS", "MH"), None),
    "energy_failure": (("FS", "RM"), None),
}


@dataclass(frozen=True)
class RewardConfig:
    """The paper's reward R(S, A) = R(S) + R(A) (Eqs. 3-9), as validated numbers."""

    f_E: dict[str, float]
    w_E: dict[str, float]
    f_A: dict[str, float]
    w_A: dict[str, float]
    w_S: dict[str, float]
    f_S: dict[str, dict[str, float]]
    unavailable_action_penalty: float
    source: str


@dataclass(frozen=True)
class InitialConfig:
    """How a flight starts: a state pattern with ``*`` for the battery health, and its prior."""

    state: str
    battery_health_prior: dict[str, float]
    source: str


@dataclass(frozen=True)
class ModelConfig:
    """A validated CMA model config."""

    name: str
    description: str
    discount: float
    discount_source: str
    reward: RewardConfig
    factors: dict[str, Factor]
    initial: InitialConfig
    path: str
    sha256: str
    #: The claims-ledger claims this config's numbers were fitted to (its ``[fit]`` table's
    #: ``targets``, written by ``uascma fit run``); empty for a config that was not fitted. A
    #: claim listed here is met by construction under this config, so it is never counted as
    #: reproduced by it.
    fit_targets: tuple[str, ...] = ()
    #: The fit's fingerprints behind :attr:`fit_targets` (``[fit]``'s ``fingerprints``).
    fit_fingerprints: tuple[str, ...] = ()

    @property
    def sources(self) -> dict[str, str]:
        """Where each part's numbers come from, keyed by config section."""
        out = {"discount": self.discount_source, "reward": self.reward.source,
               "initial": self.initial.source}
        out.update({f"factors.{k}": f.source for k, f in self.factors.items()})
        return out


def default_config_path() -> Path:
    """Path of the paper's config shipped with the package."""
    return packaged_config_path(DEFAULT_CONFIG)


def resolve_config_path(path: str | Path) -> Path:
    """``path`` itself, or the packaged config it names (``paper-fit``, ``paper-fit.toml``) when
    no such file exists and the name has no folder part."""
    path = Path(path)
    if path.exists() or path.parent != Path("."):
        return path
    name = path.name[:-5] if path.name.endswith(".toml") else path.name
    if name in PACKAGED_MODEL_CONFIGS:
        return packaged_config_path(f"{name}.toml")
    return path


def load_model_config(path: str | Path | None = None) -> ModelConfig:
    """Load and validate a model config; the paper's when ``path`` is ``None``.

    Raises:
        ConfigError: the file is missing, is not TOML, or fails validation; the message names the
            file and the dotted key.
    """
    path = default_config_path() if path is None else resolve_config_path(path)
    data, raw_bytes = read_toml_bytes(path)
    digest = sha256_hex(raw_bytes)
    logger.debug("model config %s (SHA-256 %s)", path, digest[:16])
    return parse_model_config(data, path=str(path), sha256=digest)


def _numbers(names: tuple[str, ...], doc: str, field: schema.Field | None = None
             ) -> schema.Table:
    return schema.Table(doc=doc, fields={n: field or schema.Num(unit="-") for n in names})


def _factor_schema(name: str) -> schema.Table:
    parents, child = FACTOR_SPECS[name]
    row = schema.Prob(doc="event probability per step") if child is None else schema.Map(
        doc="distribution over " + ", ".join(child), value=schema.Prob(), min_len=1)
    return schema.Table(fields={
        "source": schema.Str(doc="where the numbers come from", nonempty=True),
        "parents": schema.List(doc=f"the model's structure: {list(parents)}",
                               item=schema.Str()),
        "rows": schema.Map(doc="rows keyed by the parents' values joined with '|'", value=row,
                           min_len=1),
    })


#: The schema of a model config (every key required but ``name``, ``description`` and ``fit``).
SCHEMA = schema.Table(fields={
    "name": schema.Str(doc="the model's name; absent: the file's stem", optional=True,
                       nonempty=True),
    "description": schema.Str(doc="one line about the model; absent: none", optional=True),
    "discount": schema.Table(fields={
        "value": schema.Num(doc="discount factor", unit="-", ge=0.0, lt=1.0),
        "source": schema.Str(doc="where it comes from", nonempty=True),
    }),
    "reward": schema.Table(fields={
        "source": schema.Str(doc="where the weights come from", nonempty=True),
        "unavailable_action_penalty": schema.Num(
            doc="subtracted from R(s, NoOp) for an unavailable action", unit="reward", gt=0.0),
        "f_E": _numbers(END_STATES, "f_E(S) per end state"),
        "w_E": _numbers(END_STATES, "final weight w_E(S) per end state"),
        "f_A": _numbers(ACTIONS, "f_A(A) per action"),
        "w_A": _numbers(ACTIONS, "final weight w_A(A) per action"),
        "w_S": _numbers(tuple(FEATURES), "weight w_S per state feature"),
        "f_S": schema.Table(fields={f: _numbers(values, f"f_S per value of {f}")
                                    for f, values in FEATURES.items()}),
    }),
    "factors": schema.Table(fields={name: _factor_schema(name) for name in FACTOR_SPECS}),
    "initial": schema.Table(fields={
        "source": schema.Str(doc="where it comes from", nonempty=True),
        "state": schema.Str(doc="transient state pattern with '*' for the battery health"),
        "battery_health_prior": _numbers(FEATURES["BH"], "prior of the battery health",
                                         schema.Prob()),
    }),
    "fit": schema.Table(optional=True, doc="written by `uascma fit run` into the config it "
                        "fits (docs/fit.md); absent: the numbers were not fitted", fields={
        "targets": schema.List(doc="the claims-ledger claim ids the fit's fingerprints are "
                               "(met by construction, so never counted as reproduced)",
                               item=schema.Str(nonempty=True), unique=True),
        "fingerprints": schema.List(doc="the fingerprints the numbers were fitted to "
                                    "(uascma.analysis.fit)", item=schema.Str(nonempty=True),
                                    unique=True),
    }),
})


def parse_model_config(data: Mapping[str, Any], *, path: str = "<config>",
                       sha256: str = "") -> ModelConfig:
    """Validate an already-parsed config mapping (see :func:`load_model_config`)."""
    d = schema.check(SCHEMA, data, path)

    def error(message: str, key: str) -> ConfigError:
        return ConfigError(message, key=key, path=path)

    name = d["name"] if d["name"] is not None else Path(path).stem
    description = d["description"] if d["description"] is not None else ""
    reward = _parse_reward(d["reward"], error)
    factors = _parse_factors(d["factors"], error)
    initial = _parse_initial(d["initial"], error)
    fit = d["fit"] or {"targets": [], "fingerprints": []}
    return ModelConfig(name, description, d["discount"]["value"], d["discount"]["source"],
                       reward, factors, initial, path, sha256,
                       fit_targets=tuple(fit["targets"]),
                       fit_fingerprints=tuple(fit["fingerprints"]))


def _parse_reward(t: dict[str, Any], error: Callable[[str, str], ConfigError]) -> RewardConfig:
    if t["f_E"]["E"] * t["w_E"]["E"] != 0.0:
        raise error("E is absorbing and must pay zero reward (f_E.E * w_E.E = 0)", "reward.w_E.E")
    return RewardConfig(t["f_E"], t["w_E"], t["f_A"], t["w_A"], t["w_S"], t["f_S"],
                        t["unavailable_action_penalty"], t["source"])


def _parse_factors(table: dict[str, Any], error: Callable[[str, str], ConfigError]
                   ) -> dict[str, Factor]:
    factors = {}
    for name, (parents, child) in FACTOR_SPECS.items():
        where = f"factors.{name}"
        spec = table[name]
        if spec["parents"] != list(parents):
            raise error(f"parents must be {list(parents)} (the model's structure), "
                        f"not {spec['parents']!r}", f"{where}.parents")
        try:
            factors[name] = Factor.from_rows(
                name, parents, [VARIABLE_DOMAINS[p] for p in parents], child, spec["rows"],
                spec["source"])
        except FactorError as exc:
            key = f"{where}.rows"
            raise error(str(exc), schema.join(key, exc.row_key) if exc.row_key else key) from None
    return factors


def _parse_initial(t: dict[str, Any], error: Callable[[str, str], ConfigError]) -> InitialConfig:
    state = t["state"]
    parts = state.split("|")
    expected = ("N", "NF", "MM1", "*", "RM1")
    if len(parts) != len(FEATURES) or any(
        part != "*" and part not in values for part, values in zip(parts, FEATURES.values(),
                                                                   strict=False)
    ):
        raise error(f"must be a transient state pattern such as {'|'.join(expected)!r}, "
                    f"not {state!r}", "initial.state")
    if parts[3] != "*" or "*" in parts[:3] + parts[4:]:
        raise error("the battery health (4th feature) must be '*' and the others given; the "
                    "battery health comes from the run or the prior", "initial.state")
    prior = t["battery_health_prior"]
    if abs(sum(prior.values()) - 1.0) > 1e-9:
        raise error(f"sums to {sum(prior.values()):.12g}, not 1", "initial.battery_health_prior")
    return InitialConfig(state, prior, t["source"])
