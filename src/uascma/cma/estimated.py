"""Observations from the flight's own estimators: the ``estimated`` observation mode
(docs/observations.md).

In the paper's (synthetic) mode the observation is the true abstract state's observation
flipped at random with probability ``1 - P_o`` (:class:`uascma.cma.abstraction.
ObservationSampler`). In the estimated mode it is the POMDP observation ``FS|MotorObs|RM`` read
off the estimators of :mod:`uascma.hifi.diagnosis.estimators` (their
:class:`~uascma.hifi.diagnosis.estimators.EpochEstimate`, which the fault monitor puts in each
:class:`~uascma.hifi.diagnosis.epochs.Epoch` as ``Epoch.estimate``) with the same thresholds
the abstraction applies to the truth:

- FS: the plan being flown (known to the vehicle; exact, as in the paper);
- MotorObs: ``JF`` once the IMM has declared the jam; otherwise ``MM0`` if the spall indicator
  fires and the motor margin from the estimated spall's RUL distribution is negative; otherwise
  ``MM1`` (so a vibration false alarm reads like the paper's NF ``MM0`` flip, a missed detection
  like its SF ``MM1`` flip);
- RM: ``RM0`` if the reachability margin from the EOD predicted on the estimated battery state
  is negative, else ``RM1``.

:func:`true_observation` is the observation a perfect sensor gives (the synthetic mode at
``P_o = 1``); :func:`factor_accuracy` compares the two per factor over a flight's log
(:func:`uascma.cma.abstraction.observation_accuracy`). :class:`EstimatedObservation` is the
abstraction's :class:`~uascma.cma.sources.ObservationSource` of this mode (chosen by
:func:`uascma.cma.abstraction.attach_abstraction` for a monitor whose ``observation`` is
``estimated``); it records :data:`ESTIMATED_COLUMNS` each epoch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from uascma.cma.sources import ObservationSource
from uascma.model.states import END_STATES

if TYPE_CHECKING:
    from uascma.hifi.diagnosis.epochs import Epoch

#: the columns the estimated mode adds to ``abstract.csv`` (after ``ABSTRACT_COLUMNS``)
ESTIMATED_COLUMNS = ("true_observation", "soc_est", "soc_sigma", "t_eod_est_s",
                     "reachability_margin_est", "vibration_m_s2", "spall_detected",
                     "spall_est_m", "t_rul_est_s", "motor_margin_est")

#: the observed factors (``FS|MotorObs|RM``), in the order of the observation names
FACTORS = ("FS", "MotorObs", "RM")


def _level(value: float, name: str) -> str:
    return f"{name}0" if value < 0.0 else f"{name}1"


def estimated_observation(fs: str, est: Any) -> str:
    """The observation name for flight status ``fs`` and an
    :class:`uascma.hifi.diagnosis.estimators.EpochEstimate`."""
    if est.jam_declared:
        motor = "JF"
    elif est.spall_detected:
        motor = _level(est.motor_margin, "MM")
    else:
        motor = "MM1"
    return f"{fs}|{motor}|{_level(est.reachability_margin, 'RM')}"


def true_observation(state: str) -> str:
    """What a perfect sensor observes in a transient state (FS, the motor reading, RM); ``""``
    for the end states (they emit no information, :mod:`uascma.model.pomdp`)."""
    if state in END_STATES:
        return ""
    fs, mh, mm, _bh, rm = state.split("|")
    motor = "JF" if mh == "JF" else (mm if mh == "SF" else "MM1")
    return f"{fs}|{motor}|{rm}"


def estimate_columns(state: str, est: Any) -> tuple:
    """The ``ESTIMATED_COLUMNS`` values of one epoch."""
    return (true_observation(state), float(est.soc), float(est.soc_sigma), float(est.t_eod_s),
            float(est.reachability_margin), float(est.vibration_m_s2),
            int(bool(est.spall_detected)), float(est.spall_m), float(est.t_rul_s),
            float(est.motor_margin))


@dataclass
class EstimatedObservation:
    """The estimated mode's observation source (:class:`uascma.cma.sources.
    RecordingSource`): each epoch's observation is :func:`estimated_observation` of the epoch's
    estimate; the end state's (which the estimators do not observe) is ``terminal``'s draw
    (the paper's sampler on the monitor's observation stream, as in the synthetic mode)."""

    terminal: ObservationSource
    columns: tuple[str, ...] = ESTIMATED_COLUMNS

    def draw(self, state: str, epoch: Epoch | None = None) -> str:
        """The observation of ``epoch`` (its ``estimate`` is required); ``epoch`` None: the
        end state's."""
        if epoch is None:
            return self.terminal.draw(state, None)
        if epoch.estimate is None:
            raise ValueError("the estimated observation needs the epoch's estimate (a fault "
                             "monitor with observation = 'estimated')")
        return estimated_observation(state.split("|", 1)[0], epoch.estimate)

    def record(self, state: str, epoch: Epoch) -> tuple:
        """The :data:`ESTIMATED_COLUMNS` values of ``epoch`` (:func:`estimate_columns`)."""
        return estimate_columns(state, epoch.estimate)


def factor_accuracy(observed: Sequence[str], true: Sequence[str]) -> dict[str, float | None]:
    """Fraction of epochs each factor of ``observed`` equals that of ``true`` (pairs whose true
    observation is ``""``, the end states, are skipped); None without any epoch."""
    pairs = [(o.split("|"), t.split("|")) for o, t in zip(observed, true, strict=True) if t]
    out: dict[str, float | None] = {}
    for k, f in enumerate(FACTORS):
        out[f] = (sum(o[k] == t[k] for o, t in pairs) / len(pairs)) if pairs else None
    out["all"] = (sum(o == t for o, t in pairs) / len(pairs)) if pairs else None
    out["epochs"] = len(pairs)
    return out


__all__ = ["ESTIMATED_COLUMNS", "FACTORS", "EstimatedObservation", "estimate_columns",
           "estimated_observation", "factor_accuracy", "true_observation"]
