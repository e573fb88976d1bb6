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

**The seam with the simulator.** The fault monitor (``uascma.hifi``, which knows nothing of the
MDP) computes the physics of every epoch - plan kind, motor health label, MM, RM, t_RUL,
t_EOD, remaining plan time, BH: one :class:`uascma.hifi.diagnosis.epochs.Epoch` - and hands it
to the :class:`~uascma.hifi.diagnosis.epochs.EpochObserver` it was given. :class:`Abstraction`
is that observer here: :func:`attach_abstraction` builds one for a monitor and attaches it
before the flight; its observations are drawn from the stream the monitor reserves for them
(``FaultMonitor.observation_seed``, the monitor's named stream ``observations``,
:mod:`uascma.streams`). At each epoch it maps the physics to the abstract state
(:func:`abstract_state`), asks its :class:`ObservationSource` for the observation and appends
one :class:`AbstractionRow` to its :class:`AbstractionLog`, at the same instant, before the
CMA executive's hook of that second reads it (:meth:`Abstraction.latest`).

**A second observation source** plugs in at :class:`ObservationSource` (the protocols of
:mod:`uascma.cma.sources`, which both sources implement): an object with ``draw(state, epoch)``
returning an observation name. :class:`ObservationSampler` flips the true
state with the POMDP's ``P(o | s')`` (it ignores the epoch); an estimated source would build the
observation from the epoch's estimated quantities instead (the monitor then puts its
estimators' outputs in the :class:`~uascma.hifi.diagnosis.epochs.Epoch`). Pass it as
``attach_abstraction(monitor, source=...)``: the state, the log, the CSV and the executive are
unchanged. An observer that needs more than a different draw implements the
:class:`~uascma.hifi.diagnosis.epochs.EpochObserver` protocol itself.

**The estimated observation mode** (docs/observations.md) is that second source:
:class:`uascma.cma.estimated.EstimatedObservation` reads the observation off the estimates the
monitor puts in each epoch (``Epoch.estimate``, from :mod:`uascma.hifi.diagnosis.estimators`).
A source with ``columns`` (a :class:`RecordingSource`) also logs per epoch what it read
(``record(state, epoch)``): the log's extra columns after ``ABSTRACT_COLUMNS``
(:attr:`AbstractionLog.columns`), the true observation among them, from which
:func:`observation_accuracy` scores the flight. :func:`attach_abstraction` picks it for a
monitor whose ``observation`` is ``estimated``.
"""

from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, cast

import numpy as np

from uascma.cma import estimated
from uascma.cma.sources import ObservationSource, RecordingSource
from uascma.errors import UascmaError
from uascma.hifi.diagnosis.epochs import Epoch
from uascma.io import atomic_open
from uascma.model.pomdp import OBSERVATION_NAMES, observation_matrix
from uascma.model.states import END_STATES, STATE_INDEX, STATE_NAMES
from uascma.validate import check_p_obs


@functools.cache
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
    """Draws observations from the POMDP's observation model ``P(o | s')`` at accuracy ``p_obs``
    (the :class:`ObservationSource` of the paper: the true state, flipped)."""

    p_obs: float
    rng: np.random.Generator
    matrix: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.matrix = observation_matrix(self.p_obs)
        # each state's cumulative row as a list: bisect_right on it is searchsorted(side="right")
        # on the array, without NumPy's per-call overhead (one draw per second of flight)
        self._cum = np.cumsum(self.matrix, axis=1).tolist()

    def draw(self, state: str, epoch: Epoch | None = None) -> str:
        """One observation name for the state name ``state`` (``epoch`` is not used)."""
        row = self._cum[STATE_INDEX[state]]
        k = bisect.bisect_right(row, self.rng.random() * row[-1])
        return OBSERVATION_NAMES[min(k, len(OBSERVATION_NAMES) - 1)]


@dataclass
class PersistentObservationSampler:
    """The paper's observation model with time-correlated misreadings: the synthetic source of
    a flight whose ``observation_hold_s`` is above one epoch (docs/terminations.md, "Persistent
    readings").

    Each of the two noisy readings (the motor margin and RM; FS and a jam are read exactly, as
    in :func:`uascma.model.pomdp.observation_matrix`) has an error indicator that is a two-state
    Markov chain: each epoch, with probability ``r = epoch_s / hold_s``, the indicator is drawn
    afresh (wrong with probability ``1 - p_obs``), otherwise it keeps its value. Its stationary
    error probability is ``1 - p_obs`` (the first epoch draws from it), so every epoch's reading
    is wrong with the same marginal probability as the paper's; an error run lasts
    ``1 / (r p_obs)`` epochs on average (``hold_s / p_obs`` seconds) and the indicator's
    correlation after ``k`` epochs is ``(1 - r)^k``. The two indicators are independent of each
    other. With ``hold_s`` equal to the epoch every reading is drawn afresh: the paper's
    independent readings (:func:`synthetic_source` returns an :class:`ObservationSampler` then).

    The terminal-path states (C, T, FL) emit an observation of ``observation_matrix``'s row,
    drawn independently. The POMDP's filter and the policies still assume independent readings.
    """

    p_obs: float
    rng: np.random.Generator
    hold_s: float
    epoch_s: float = 1.0
    #: the current error indicators (motor reading, RM reading); None before the first epoch
    errors: list[bool] | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        check_p_obs(self.p_obs, "observation accuracy P_o =")
        check_observation_hold(self.hold_s)
        if not (math.isfinite(self.epoch_s) and self.epoch_s > 0.0):
            raise ValueError(f"epoch {self.epoch_s!r} s: a positive time")
        #: probability per epoch that an indicator is drawn afresh
        self.redraw = min(1.0, self.epoch_s / self.hold_s)
        self._terminal = ObservationSampler(self.p_obs, self.rng)

    def step(self) -> list[bool]:
        """Advance both error indicators by one epoch; returns them (motor, RM)."""
        q = 1.0 - self.p_obs
        if self.errors is None:
            self.errors = [bool(self.rng.random() < q), bool(self.rng.random() < q)]
        else:
            for k in range(2):
                if self.rng.random() < self.redraw:
                    self.errors[k] = bool(self.rng.random() < q)
        return self.errors

    def draw(self, state: str, epoch: Epoch | None = None) -> str:
        """The observation name for the state name ``state`` (an end state: one drawn from its
        row of the observation matrix, the indicators untouched)."""
        if state in END_STATES:
            return self._terminal.draw(state, epoch)
        wrong_motor, wrong_rm = self.step()
        fs, mh, mm, _bh, rm = state.split("|")
        if mh == "JF":
            motor = "JF"
        elif mh == "SF":
            motor = _FLIP[mm] if wrong_motor else mm
        else:  # NF: the healthy motor reads MM1 unless the reading is wrong
            motor = "MM0" if wrong_motor else "MM1"
        return f"{fs}|{motor}|{_FLIP[rm] if wrong_rm else rm}"


_FLIP = {"RM0": "RM1", "RM1": "RM0", "MM0": "MM1", "MM1": "MM0"}


def synthetic_source(p_obs: float, rng: np.random.Generator, hold_s: float | None = None,
                     epoch_s: float = 1.0) -> ObservationSource:
    """The paper's synthetic observations at ``p_obs`` on ``rng``: an
    :class:`ObservationSampler` (readings drawn afresh every epoch: the paper's, and the
    default) when ``hold_s`` is None or at most one epoch, else a
    :class:`PersistentObservationSampler` whose misreadings persist ``hold_s`` seconds on
    average between fresh draws."""
    if hold_s is None or check_observation_hold(hold_s) <= epoch_s:
        return ObservationSampler(p_obs, rng)
    return PersistentObservationSampler(p_obs, rng, hold_s, epoch_s)


#: The smallest observation hold (s): one epoch of the 1 Hz abstraction, independent readings
MIN_OBSERVATION_HOLD_S = 1.0


def check_observation_hold(hold_s: Any, *, key: str = "observation hold") -> float:
    """``hold_s`` as a float if it is a finite number of seconds >= 1, else a
    :class:`~uascma.errors.UascmaError` naming ``key``."""
    if (isinstance(hold_s, bool) or not isinstance(hold_s, int | float)
            or not math.isfinite(hold_s) or hold_s < MIN_OBSERVATION_HOLD_S):
        raise UascmaError(f"{key} {hold_s!r}: the mean time (s) between fresh draws of a "
                          f"reading's error must be a finite number >= "
                          f"{MIN_OBSERVATION_HOLD_S:g} (1: independent readings)")
    return float(hold_s)


class AbstractionRow(NamedTuple):
    """One epoch's row of the abstraction (the columns of ``abstract.csv``): time, state and
    observation names, the state's five features (empty strings in the terminal row), the
    margins and times behind them (NaN in the terminal row)."""

    t_s: float
    state: str
    observation: str
    FS: str
    MH: str
    MM: str
    BH: str
    RM: str
    motor_margin: float
    reachability_margin: float
    t_rul_s: float
    t_eod_s: float
    t_flight_remaining_s: float

    @property
    def terminal(self) -> bool:
        """Whether this is the row of the end state (C, T or FL)."""
        return not self.FS


ABSTRACT_COLUMNS = AbstractionRow._fields


@dataclass
class AbstractionLog:
    """Per-epoch :class:`AbstractionRow` records of the abstract state and the observation;
    with ``extra_columns`` (a :class:`RecordingSource`'s), each row's values of those in
    :attr:`extra` (the same length as :attr:`rows`)."""

    rows: list[AbstractionRow] = field(default_factory=list)
    extra_columns: tuple[str, ...] = ()
    extra: list[tuple] = field(default_factory=list)

    @property
    def columns(self) -> tuple[str, ...]:
        """``ABSTRACT_COLUMNS`` then the extra columns (the header of ``abstract.csv``)."""
        return ABSTRACT_COLUMNS + self.extra_columns

    def append(self, row: AbstractionRow, extra: tuple = ()) -> None:
        """Add one epoch's row (and its ``extra_columns`` values)."""
        if len(extra) != len(self.extra_columns):
            raise ValueError(f"{len(extra)} extra values for the columns {self.extra_columns}")
        self.rows.append(row)
        if self.extra_columns:
            self.extra.append(tuple(extra))

    def column(self, name: str) -> list:
        """A column by name (one of :attr:`columns`)."""
        if name in ABSTRACT_COLUMNS:
            return [getattr(r, name) for r in self.rows]
        if name in self.extra_columns:
            i = self.extra_columns.index(name)
            return [e[i] for e in self.extra]
        raise KeyError(f"no column {name!r}; columns: {', '.join(self.columns)}")

    def state_indices(self) -> np.ndarray:
        """State indices (``uascma.model.states.STATE_INDEX``) of the rows."""
        return np.array([STATE_INDEX[r.state] for r in self.rows], dtype=int)

    def observation_indices(self) -> np.ndarray:
        """Observation indices (``OBSERVATION_NAMES`` order) of the rows."""
        idx = {o: i for i, o in enumerate(OBSERVATION_NAMES)}
        return np.array([idx[r.observation] for r in self.rows], dtype=int)

    def to_csv(self, path) -> None:
        """Write the rows as CSV with a header (atomically: :func:`uascma.io.atomic_open`)."""
        with atomic_open(path, "w") as fh:
            fh.write(",".join(self.columns) + "\n")
            extra = self.extra if self.extra_columns else [()] * len(self.rows)
            for r, e in zip(self.rows, extra, strict=True):
                fh.write(",".join(f"{v:.6g}" if isinstance(v, float) else str(v)
                                  for v in (*r, *e)) + "\n")


def record_epoch(log: AbstractionLog, source: ObservationSource, epoch: Epoch) -> str:
    """Map one epoch to the abstract state, draw its observation, log both; returns the state."""
    mm, rm = epoch.motor_margin, epoch.reachability_margin
    s = abstract_state(flight_status_of_plan(epoch.plan_kind), epoch.motor_health, mm,
                       epoch.battery_health, rm)
    o = source.draw(s, epoch)
    fs, mh, mm_level, bh, rm_level = s.split("|")
    log.append(AbstractionRow(epoch.t_s, s, o, fs, mh, mm_level, bh, rm_level, float(mm), float(rm),
                              float(epoch.t_rul_s), float(epoch.t_eod_s),
                              float(epoch.t_remaining_s)),
               # a source whose log has extra columns is a RecordingSource
               cast(RecordingSource, source).record(s, epoch) if log.extra_columns else ())
    return s


def record_end(log: AbstractionLog, source: ObservationSource, t_s: float, exit_status: str
               ) -> str:
    """Log the terminal-path state the flight ended in (C, T or FL) and its observation."""
    s = terminal_state(exit_status)
    o = source.draw(s, None)
    nan = float("nan")
    log.append(AbstractionRow(t_s, s, o, "", "", "", "", "", nan, nan, nan, nan, nan),
               ("",) * len(log.extra_columns))
    return s


def observation_accuracy(log: AbstractionLog) -> dict[str, Any]:
    """Per factor (FS, MotorObs, RM, and all three), the fraction of the flight's epochs whose
    observation equals the true one (a log with the ``true_observation`` column: the estimated
    mode's; :func:`uascma.cma.estimated.factor_accuracy`)."""
    return estimated.factor_accuracy(log.column("observation"), log.column("true_observation"))


@dataclass
class Abstraction:
    """The decision layer's observer of a flight's fault monitor
    (:class:`uascma.hifi.diagnosis.epochs.EpochObserver`): each epoch's abstract state and
    observation, in :attr:`log` (see the module docstring). Build it with
    :func:`attach_abstraction`."""

    source: ObservationSource
    log: AbstractionLog = field(default_factory=AbstractionLog)

    def __post_init__(self) -> None:
        columns = tuple(getattr(self.source, "columns", ()))  # a RecordingSource's
        if columns and not self.log.extra_columns:
            if self.log.rows:
                raise ValueError("a recording source needs a log without rows")
            self.log.extra_columns = columns

    def on_epoch(self, epoch: Epoch) -> None:
        """Log the epoch's state and observation."""
        record_epoch(self.log, self.source, epoch)

    def on_end(self, t_s: float, exit_status: str) -> None:
        """Log the end state (C, T or FL) and its observation."""
        record_end(self.log, self.source, t_s, exit_status)

    def latest(self) -> AbstractionRow | None:
        """The last row logged (None before the first epoch)."""
        return self.log.rows[-1] if self.log.rows else None

    def epoch_states(self) -> list[tuple[float, str]]:
        """``(t_s, state)`` of every epoch of the flight (not the end state)."""
        return [(r.t_s, r.state) for r in self.log.rows if not r.terminal]

    def save(self, out_dir) -> list[Path]:
        """Write ``abstract.csv`` (the log's :attr:`~AbstractionLog.columns`)."""
        p = Path(out_dir) / "abstract.csv"
        self.log.to_csv(p)
        return [p]

    def summary(self) -> dict[str, Any]:
        """The flight summary's additions: ``observation_accuracy``
        (:func:`observation_accuracy`) when the log has the true observation (the estimated
        mode), else nothing."""
        if "true_observation" not in self.log.extra_columns:
            return {}
        return {"observation_accuracy": observation_accuracy(self.log)}


def attach_abstraction(monitor, source: ObservationSource | None = None, *,
                       observation_hold_s: float | None = None) -> Abstraction:
    """Attach a new :class:`Abstraction` to a fault monitor
    (:class:`uascma.hifi.diagnosis.faults.FaultMonitor`) before its flight; returns it.

    ``source`` (default: the synthetic observations at the monitor's ``p_obs`` on the
    monitor's observation stream, ``monitor.observation_seed.generator()``:
    :func:`synthetic_source` with ``observation_hold_s`` and the monitor's epoch, an
    :class:`ObservationSampler` for None, the paper's independent readings; when the monitor
    runs its estimators, ``observation`` ``estimated``, an
    :class:`uascma.cma.estimated.EstimatedObservation` reading them, with that sampler for the
    end state, and no hold).
    """
    if monitor.observer is not None:
        raise ValueError("the fault monitor has an observer already")
    if source is None:
        rng = monitor.observation_seed.generator()
        if getattr(monitor, "observation", "synthetic") == "estimated":
            if observation_hold_s is not None and observation_hold_s != 1.0:
                raise UascmaError(f"observation hold {observation_hold_s!r} s: the estimated "
                                  "observations are the estimators' own readings; a hold "
                                  "applies to the synthetic ones only")
            source = estimated.EstimatedObservation(terminal=ObservationSampler(monitor.p_obs,
                                                                                rng))
        else:
            rate = float(getattr(getattr(monitor, "cfg", None), "abstraction_rate_hz", 1.0))
            source = synthetic_source(monitor.p_obs, rng, observation_hold_s, 1.0 / rate)
    elif observation_hold_s is not None:
        raise ValueError("an observation hold is for the default source only")
    ab = Abstraction(source)
    monitor.observer = ab
    return ab


__all__ = ["ABSTRACT_COLUMNS", "MIN_OBSERVATION_HOLD_S", "STATE_NAMES", "Abstraction",
           "AbstractionLog", "AbstractionRow",
           "ObservationSampler", "ObservationSource", "PersistentObservationSampler",
           "RecordingSource", "abstract_state", "attach_abstraction", "check_observation_hold",
           "flight_status_of_plan", "margin_level", "observation_accuracy", "record_end",
           "record_epoch", "synthetic_source", "terminal_state"]
