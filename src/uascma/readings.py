"""The two readings of a safe flight, defined once for every simulator, store and report.

The paper counts safety in two ways, and every per-flight result carries both by name:

- ``safe``, the paper's "terminate action avoided, landing successful" (paper.tex l.438): the
  flight did not end by the Terminate action (parachute) and did not fail (no crash, collision,
  battery failure or other failure);
- ``no_failure``, the complement of the failure rate ("Safety rate is derived from compliment of
  failure rate of UAS simulated missions", l.444), failure being "when the UAS is unstable or the
  available battery voltage is below the threshold voltage" (l.431): a flight that ended under
  parachute did not fail.

So ``safe == no_failure and not terminated`` for every flight: a flight is safe in the paper's
reading exactly when it did not fail and was not terminated. A flight still in the air when its
simulation stopped (the step or time limit) did not fail and was not terminated, so it counts
in both readings (as the simulators have always counted it).

The simulators (:mod:`uascma.tmat.simulator`, :mod:`uascma.cma.executive`), the cell summaries,
the campaign store and its exports, the claims table and the report all take both flags from
:func:`outcomes` / :func:`safe_from` here, and the names and labels from :data:`READINGS`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: the readings, the paper's first: name -> what it counts (for help texts, tables and figures)
READINGS: dict[str, str] = {
    "safe": "safe flight in the paper's reading: terminate action avoided, landing successful "
            "(no Terminate, no failure)",
    "no_failure": "no failure: 1 - the failure rate (a Terminate under parachute is not a "
                  "failure)",
}

#: the readings' names in order, the paper's first
NAMES: tuple[str, ...] = tuple(READINGS)

#: short labels of the two rates for figure axes and table headers
LABELS: dict[str, str] = {
    "safe": "safe-flight rate (no Terminate, no failure: the paper's)",
    "no_failure": "no-failure rate (a Terminate is not a failure)",
}


def check_reading(reading: str) -> str:
    """``reading`` when it is one of :data:`NAMES`, else ``ValueError``."""
    if reading not in READINGS:
        raise ValueError(f"unknown safety reading {reading!r}: one of {NAMES}")
    return reading


def safe_from(no_failure: Any, terminated: Any) -> Any:
    """The paper's ``safe`` from the two flags it is made of: a bool for bools (or 0/1 ints),
    an int8 array for arrays."""
    if isinstance(no_failure, np.ndarray) or isinstance(terminated, np.ndarray):
        return (np.asarray(no_failure).astype(bool)
                & ~np.asarray(terminated).astype(bool)).astype(np.int8)
    return bool(no_failure) and not bool(terminated)


def safe_count(no_failure: int, terminated: int) -> int:
    """The paper's ``safe`` flights of a group from its counts of flights that did not fail and
    of terminated flights (every terminated flight did not fail: T and FL are distinct end
    states), for a summary that recorded only those two."""
    return max(0, int(no_failure) - int(terminated))


def outcomes(*, failed: Any, terminated: Any) -> dict[str, Any]:
    """Both readings of one flight (bools) or of many (int8 arrays) from whether it failed
    and whether it ended by the Terminate action: ``{"safe": ..., "no_failure": ...}``."""
    no_failure: np.ndarray | bool
    if isinstance(failed, np.ndarray) or isinstance(terminated, np.ndarray):
        no_failure = (~np.asarray(failed).astype(bool)).astype(np.int8)
    else:
        no_failure = not bool(failed)
    return {"safe": safe_from(no_failure, terminated), "no_failure": no_failure}


__all__ = ["LABELS", "NAMES", "READINGS", "check_reading", "outcomes", "safe_count",
           "safe_from"]
