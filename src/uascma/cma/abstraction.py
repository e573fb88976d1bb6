"""The abstraction from the continuous simulation to the CMA MDP's state and observation.

At the MDP epoch (1 Hz, paper "System Architecture") the simulation maps to the abstract state
(FS, MH, MM, BH, RM) with the paper's discretisation ("State Space Description"):

- FS from the plan being flown: the delivery plan is N, a LandASAP plan ELASAP, a LandPract plan
  ELPract (:func:`flight_status_of_plan`);
- MH: NF, SF once the spall has appeared (its occurrence is fully observable, paper), JF once
  the IMM has declared the jam (the paper feeds the IMM's diagnosis to the MDP as exact);
- MM: MM0 if MM = 1 - t_FlightTime / t_RUL < 0, else MM1 (a jammed motor has t_RUL = 0,
  MM = -inf, MM0);
- BH: the battery's health, constant in a flight (G, M, P);
- RM: RM0 if RM = 1 - t_FlightTime / t_EOD < 0, else RM1.

Values of MM and RM at or above 1 (t_FlightTime = 0 at the end of a plan) count as MM1 / RM1:
the paper's ranges 0 <= MM < 1 are the "enough margin" side. When the flight ends the state is
C (plan flown: completed or landed), T (terminated) or FL (failed: unstable, battery, collision).

The observation is drawn from ``uascma.model.pomdp.observation_matrix(P_o)`` - the very array
the POMDP is built from - for the state, so the logged observations follow the POMDP's model by
construction (the tests check it statistically).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uascma.cma import estimated
from uascma.model.pomdp import OBSERVATION_NAMES, observation_matrix
from uascma.model.states import STATE_INDEX, STATE_NAMES
from uascma.names import OBSERVATION_MODES


def flight_status_of_plan(kind: str) -> str:
    """FS of a plan kind: ``delivery`` -> N; a kind naming ASAP -> ELASAP; any other (an
    emergency landing when practical) -> ELPract."""
    k = kind.lower().replace("_", "").replace("-", "")
    if k == "delivery":
        return "N"
    if "asap" in k:
        return "ELASAP"
    return "ELPract"


def margin_level(value: float, name: str) -> str:
    """``<name>0`` if ``value < 0`` else ``<name>1`` (``name`` is ``MM`` or ``RM``)."""
    return f"{name}0" if value < 0.0 else f"{name}1"


def abstract_state(fs: str, mh: str, mm: float, bh: str, rm: float) -> str:
    """The transient state name for continuous margins ``mm``, ``rm`` (NaN counts as >= 0)."""
    return f"{fs}|{mh}|{margin_level(mm, 'MM')}|{bh}|{margin_level(rm, 'RM')}"


def terminal_state(exit_status: str) -> str:
    """C, T or FL for a flight's exit status value
    (``uascma.hifi.vehicle.flight.ExitStatus.value``)."""
    if exit_status in ("completed", "landed"):
        return "C"
    if exit_status == "terminated":
        return "T"
    return "FL"


@dataclass
class ObservationSampler:
    """Draws observations from the POMDP's observation model ``P(o | s')`` at accuracy ``p_obs``."""

    p_obs: float
    rng: np.random.Generator
    matrix: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.matrix = observation_matrix(self.p_obs)
        self._cum = np.cumsum(self.matrix, axis=1)

    def draw(self, state: str) -> str:
        """One observation name for the state name ``state``."""
        row = self._cum[STATE_INDEX[state]]
        k = int(np.searchsorted(row, self.rng.random() * row[-1], side="right"))
        return OBSERVATION_NAMES[min(k, len(OBSERVATION_NAMES) - 1)]


ABSTRACT_COLUMNS = ("t_s", "state", "observation", "FS", "MH", "MM", "BH", "RM",
                    "motor_margin", "reachability_margin", "t_rul_s", "t_eod_s",
                    "t_flight_remaining_s")


@dataclass
class AbstractionLog:
    """Per-epoch rows (``ABSTRACT_COLUMNS``) of the abstract state and the observation drawn."""

    rows: list[tuple] = field(default_factory=list)
    #: ``ABSTRACT_COLUMNS``, plus ``uascma.cma.estimated.ESTIMATED_COLUMNS`` in the estimated
    #: observation mode (:func:`observation_log`)
    columns: tuple[str, ...] = ABSTRACT_COLUMNS

    def append(self, row: tuple) -> None:
        """Add one second's row (in the order of ``ABSTRACT_COLUMNS``)."""
        self.rows.append(row)

    def column(self, name: str) -> list:
        """A column by name."""
        i = self.columns.index(name)
        return [r[i] for r in self.rows]

    def state_indices(self) -> np.ndarray:
        """State indices (``uascma.model.states.STATE_INDEX``) of the rows."""
        return np.array([STATE_INDEX[s] for s in self.column("state")], dtype=int)

    def observation_indices(self) -> np.ndarray:
        """Observation indices (``OBSERVATION_NAMES`` order) of the rows."""
        idx = {o: i for i, o in enumerate(OBSERVATION_NAMES)}
        return np.array([idx[o] for o in self.column("observation")], dtype=int)

    def to_csv(self, path) -> None:
        """Write the rows as CSV with a header."""
        with open(path, "w") as fh:
            fh.write(",".join(self.columns) + "\n")
            for r in self.rows:
                fh.write(",".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in r)
                         + "\n")


def record_epoch(log: AbstractionLog, sampler: ObservationSampler, t_s: float, fs: str, mh: str,
                 mm: float, bh: str, rm: float, t_rul_s: float, t_eod_s: float,
                 t_remaining_s: float, estimate: Any = None) -> str:
    """Map one epoch to the abstract state, draw its observation, log both; returns the state.

    ``estimate``: in the estimated observation mode, the epoch's
    :class:`uascma.hifi.diagnosis.estimators.EpochEstimate`; the observation is then read off it
    (:func:`uascma.cma.estimated.estimated_observation`) and the row gets the estimated columns.
    """
    s = abstract_state(fs, mh, mm, bh, rm)
    extra: tuple = ()
    if estimate is None:
        o = sampler.draw(s)
    else:
        o = estimated.estimated_observation(fs, estimate)
        extra = estimated.estimate_columns(s, estimate)
    f = s.split("|")
    log.append((t_s, s, o, f[0], f[1], f[2], f[3], f[4], float(mm), float(rm), float(t_rul_s),
                float(t_eod_s), float(t_remaining_s), *extra))
    return s


def record_end(log: AbstractionLog, sampler: ObservationSampler, t_s: float, exit_status: str
               ) -> str:
    """Log the terminal-path state the flight ended in (C, T or FL) and its observation."""
    s = terminal_state(exit_status)
    o = sampler.draw(s)
    nan = float("nan")
    log.append((t_s, s, o, "", "", "", "", "", nan, nan, nan, nan, nan)
               + ("",) * (len(log.columns) - len(ABSTRACT_COLUMNS)))
    return s


def observation_log(mode: str) -> AbstractionLog:
    """An empty log for observation mode ``synthetic`` (the paper's flips) or ``estimated``."""
    if mode == "synthetic":
        return AbstractionLog()
    if mode == "estimated":
        return AbstractionLog(columns=ABSTRACT_COLUMNS + estimated.ESTIMATED_COLUMNS)
    raise ValueError(f"observation mode must be one of {', '.join(OBSERVATION_MODES)}, "
                     f"not {mode!r}")


def observation_accuracy(log: AbstractionLog) -> dict:
    """Per factor (FS, MotorObs, RM, and all three), the fraction of the flight's epochs whose
    observation equals the true one (an estimated-mode log)."""
    return estimated.factor_accuracy(log.column("observation"), log.column("true_observation"))


__all__ = ["ABSTRACT_COLUMNS", "OBSERVATION_MODES", "STATE_NAMES", "AbstractionLog",
           "ObservationSampler", "abstract_state", "flight_status_of_plan", "margin_level",
           "observation_accuracy", "observation_log", "record_end", "record_epoch",
           "terminal_state"]
