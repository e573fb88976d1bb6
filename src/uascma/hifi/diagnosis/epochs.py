"""What the fault monitor knows at each decision epoch, and who it tells.

Every epoch (1 s, the decision model's step) :class:`uascma.hifi.diagnosis.faults.FaultMonitor`
computes the physics of the flight at that instant - the plan being flown, the motor's health
(no fault, a spall growing, the IMM's declared failure), the motor margin from the prognosis of
t_RUL, the reachability margin from t_EOD, the remaining plan time, the battery's health - and
hands it, as one :class:`Epoch`, to the :class:`EpochObserver` it was given (if any). When the
flight ends it tells the observer how.

This is the seam between the simulator and the decision layer: the monitor (``hifi``) knows
nothing of MDP states or observations; an observer (the decision layer's,
:class:`uascma.cma.abstraction.Abstraction`) maps the epoch to the abstract state and produces
the observation. The monitor reserves one random stream for its observer,
:attr:`~uascma.hifi.diagnosis.faults.FaultMonitor.observation_seed`, independent of the sensor
stream, so that whatever the observer draws changes no physics.

In the ``estimated`` observation mode (docs/observations.md) the monitor also runs the flight's own
estimators (:mod:`uascma.hifi.diagnosis.estimators`) and the epoch carries their reading,
:attr:`Epoch.estimate` (None in the paper's synthetic mode): the observer builds the observation
from it instead of flipping the true state.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

if TYPE_CHECKING:
    from uascma.hifi.diagnosis.estimators import EpochEstimate

#: the motor health labels of :attr:`Epoch.motor_health`
MOTOR_HEALTH = ("NF", "SF", "JF")


class Epoch(NamedTuple):
    """The physics of one epoch (SI units; a record, built once a second on the compiled
    layer's return to Python, hence a light one).

    ``plan_kind``: :attr:`uascma.hifi.vehicle.trajectory.Trajectory.kind` of the plan flown
    (``delivery`` or an emergency landing's kind); ``motor_health``: ``NF`` no fault, ``SF`` a
    spall is growing (its occurrence is known), ``JF`` the IMM has declared a rotor failed;
    ``motor_margin`` 1 - t_remaining / t_RUL (-inf for a failed motor);
    ``reachability_margin`` 1 - t_remaining / t_EOD (-inf without energy); ``t_rul_s`` the
    prognosis of the faulty motor's remaining life under the plan's predicted load (the healthy
    life without a spall, 0 once declared); ``t_eod_s`` the predicted time to end of discharge;
    ``t_remaining_s`` the plan's remaining time; ``battery_health`` G, M or P; ``estimate``
    what the flight's estimators say at this epoch
    (:class:`uascma.hifi.diagnosis.estimators.EpochEstimate`, the estimated observation mode),
    None when they do not run.
    """

    t_s: float
    plan_kind: str
    motor_health: str
    motor_margin: float
    reachability_margin: float
    t_rul_s: float
    t_eod_s: float
    t_remaining_s: float
    battery_health: str
    estimate: EpochEstimate | None = None


class EpochObserver(Protocol):
    """Receives the monitor's epochs in time order, then the flight's end."""

    def on_epoch(self, epoch: Epoch) -> None:
        """One epoch, at the instant the monitor computed it (before any later hook of the
        same instant runs)."""
        ...

    def on_end(self, t_s: float, exit_status: str) -> None:
        """The flight ended at ``t_s`` with ``exit_status``
        (:class:`uascma.hifi.vehicle.flight.ExitStatus` value)."""
        ...

    def save(self, out_dir: Path) -> list[Path]:
        """Write what it recorded into ``out_dir`` (the monitor's :meth:`save` calls it)."""
        ...

    def summary(self) -> dict[str, Any]:
        """What it adds to the flight's JSON summary once the flight has ended (the monitor's
        :meth:`~uascma.hifi.diagnosis.faults.FaultMonitor.finish` merges it; may be empty)."""
        ...


__all__ = ["MOTOR_HEALTH", "Epoch", "EpochObserver"]
