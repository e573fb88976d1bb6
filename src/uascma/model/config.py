"""Loading and validating the CMA model config (TOML).

The default config is the paper's model, shipped with the package
(``uascma/configs/paper.toml``). :func:`load_model_config` validates everything on load: unknown
or missing keys, numbers of the wrong type, probabilities outside [0, 1], distributions that do
not sum to 1, factor rows that name unknown values or leave a parent combination uncovered. A
problem raises :class:`~uascma.errors.ConfigError` naming the file, the dotted key and the
problem; nothing is partially loaded.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uascma import validate
from uascma.configio import packaged_config_path, read_toml_bytes
from uascma.errors import ConfigError
from uascma.model.factors import Factor, FactorError
from uascma.model.states import ACTIONS, END_STATES, FEATURES, FLIGHT_ACTIONS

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
    return parse_model_config(data, path=str(path),
                              sha256=hashlib.sha256(raw_bytes).hexdigest())


def parse_model_config(data: Mapping[str, Any], *, path: str = "<config>",
                       sha256: str = "") -> ModelConfig:
    """Validate an already-parsed config mapping (see :func:`load_model_config`)."""
    v = _Validator(path)
    v.keys(data, "", required={"discount", "reward", "factors", "initial"},
           optional={"name", "description"})
    name = v.string(data, "name", "", default=Path(path).stem)
    description = v.string(data, "description", "", default="")

    disc = v.table(data, "discount", "")
    v.keys(disc, "discount", required={"value", "source"})
    discount = v.number(disc, "value", "discount")
    if not 0.0 <= discount < 1.0:
        raise v.error("discount must be in [0, 1)", "discount.value")
    discount_source = v.string(disc, "source", "discount")

    reward = _parse_reward(v, v.table(data, "reward", ""))
    factors = _parse_factors(v, v.table(data, "factors", ""))
    initial = _parse_initial(v, v.table(data, "initial", ""))
    return ModelConfig(name, description, discount, discount_source, reward, factors, initial,
                       path, sha256)


def _parse_reward(v: _Validator, table: Mapping[str, Any]) -> RewardConfig:
    v.keys(table, "reward", required={"source", "unavailable_action_penalty", "f_E", "w_E",
                                      "f_A", "w_A", "w_S", "f_S"})
    source = v.string(table, "source", "reward")
    penalty = v.number(table, "unavailable_action_penalty", "reward")
    if penalty <= 0.0:
        raise v.error("must be > 0 (an unavailable action must earn strictly less than NoOp)",
                      "reward.unavailable_action_penalty")
    f_E = v.number_map(table, "f_E", "reward", END_STATES)
    w_E = v.number_map(table, "w_E", "reward", END_STATES)
    if f_E["E"] * w_E["E"] != 0.0:
        raise v.error("E is absorbing and must pay zero reward (f_E.E * w_E.E = 0)", "reward.w_E.E")
    f_A = v.number_map(table, "f_A", "reward", ACTIONS)
    w_A = v.number_map(table, "w_A", "reward", ACTIONS)
    w_S = v.number_map(table, "w_S", "reward", tuple(FEATURES))
    f_S_table = v.table(table, "f_S", "reward")
    v.keys(f_S_table, "reward.f_S", required=set(FEATURES))
    f_S = {feature: v.number_map(f_S_table, feature, "reward.f_S", values)
           for feature, values in FEATURES.items()}
    return RewardConfig(f_E, w_E, f_A, w_A, w_S, f_S, penalty, source)


def _parse_factors(v: _Validator, table: Mapping[str, Any]) -> dict[str, Factor]:
    v.keys(table, "factors", required=set(FACTOR_SPECS))
    factors = {}
    for name, (parents, child) in FACTOR_SPECS.items():
        where = f"factors.{name}"
        spec = v.table(table, name, "factors")
        v.keys(spec, where, required={"source", "parents", "rows"})
        source = v.string(spec, "source", where)
        given = spec["parents"]
        if not isinstance(given, list) or list(given) != list(parents):
            raise v.error(f"parents must be {list(parents)} (the model's structure), "
                          f"not {given!r}", f"{where}.parents")
        rows = v.table(spec, "rows", where)
        try:
            factors[name] = Factor.from_rows(
                name, parents, [VARIABLE_DOMAINS[p] for p in parents], child, rows, source)
        except FactorError as exc:
            key = f"{where}.rows" + (f".{exc.row_key!r}" if exc.row_key else "")
            raise v.error(str(exc), key) from None
    return factors


def _parse_initial(v: _Validator, table: Mapping[str, Any]) -> InitialConfig:
    v.keys(table, "initial", required={"source", "state", "battery_health_prior"})
    source = v.string(table, "source", "initial")
    state = v.string(table, "state", "initial")
    parts = state.split("|")
    expected = ("N", "NF", "MM1", "*", "RM1")
    if len(parts) != len(FEATURES) or any(
        part != "*" and part not in values for part, values in zip(parts, FEATURES.values(),
                                                                   strict=False)
    ):
        raise v.error(f"must be a transient state pattern such as {'|'.join(expected)!r}, "
                      f"not {state!r}", "initial.state")
    if parts[3] != "*" or "*" in parts[:3] + parts[4:]:
        raise v.error("the battery health (4th feature) must be '*' and the others given; the "
                      "battery health comes from the run or the prior", "initial.state")
    prior = v.number_map(table, "battery_health_prior", "initial", FEATURES["BH"])
    for k, p in prior.items():
        if not 0.0 <= p <= 1.0:
            raise v.error(f"probability {p!r} is outside [0, 1]",
                          f"initial.battery_health_prior.{k}")
    if abs(sum(prior.values()) - 1.0) > 1e-9:
        raise v.error(f"sums to {sum(prior.values()):.12g}, not 1", "initial.battery_health_prior")
    return InitialConfig(state, prior, source)


class _Validator:
    """Small helpers that raise one :class:`ConfigError` naming the file and the dotted key."""

    def __init__(self, path: str):
        self.path = path

    def error(self, message: str, key: str) -> ConfigError:
        return ConfigError(message, key=key, path=self.path)

    @staticmethod
    def _join(where: str, key: str) -> str:
        return f"{where}.{key}" if where else key

    def keys(self, table: Mapping[str, Any], where: str, *, required: set[str],
             optional: frozenset[str] | set[str] = frozenset()) -> None:
        for key in table:
            if key not in required and key not in optional:
                allowed = ", ".join(sorted(required | set(optional)))
                raise self.error(f"unknown key (expected one of: {allowed})",
                                 self._join(where, key))
        for key in sorted(required):
            if key not in table:
                raise self.error("missing", self._join(where, key))

    def table(self, data: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
        value = data[key]
        if not isinstance(value, Mapping):
            raise self.error(f"must be a table, not {type(value).__name__}", self._join(where, key))
        return value

    def string(self, data: Mapping[str, Any], key: str, where: str, default: str | None = None
               ) -> str:
        if key not in data and default is not None:
            return default
        value = data[key]
        if not isinstance(value, str):
            raise self.error(f"must be a string, not {value!r}", self._join(where, key))
        return value

    def number(self, data: Mapping[str, Any], key: str, where: str) -> float:
        return validate.number(data[key], self._join(where, key), path=self.path)

    def number_map(self, data: Mapping[str, Any], key: str, where: str,
                   names: tuple[str, ...]) -> dict[str, float]:
        table = self.table(data, key, where)
        here = self._join(where, key)
        self.keys(table, here, required=set(names))
        return {name: self.number(table, name, here) for name in names}
