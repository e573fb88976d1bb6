"""An observation model learned from flights: ``P(o | s')`` per factor with credible intervals.

Input: ``C[s', o]``, how often a flight in state ``s'`` observed ``o``
(:meth:`uascma.campaign.store.ResultStore.observation_counts`, recorded by high-fidelity flights
in the estimated observation mode, docs/observations.md). The model keeps the paper's structure
(:mod:`uascma.model.pomdp`, "Observation Probabilities"): FS is observed exactly, BH never, and
the motor and RM readings are independent given the state, each depending only on its own
features:

- ``MotorObs`` (MM0, MM1, JF) given the motor's condition ``NF``, ``SF|MM0``, ``SF|MM1`` or
  ``JF`` (the paper: NF reads MM1 with P_o, SF the true MM with P_o, JF exactly);
- ``RMObs`` (RM0, RM1) given ``RM0`` or ``RM1`` (the paper: right with P_o).

Each row gets a Dirichlet prior centred on the paper's row at ``prior_p_obs`` with
``prior_strength`` pseudo-counts, and the counts of the factor's child marginalised over the
rest of the state and observation (exact under the independence above); the model is the
posterior mean, each entry's central credible interval that of its Beta marginal (the same
arithmetic as :class:`uascma.model.calibrate.FactorEstimate`). :meth:`ObservationModel.matrix`
assembles the ``(112, 18)`` matrix the POMDP builder takes (``build_cma_pomdp(...,
observation_model=...)``); end states emit uniformly, as in the paper's model.

The file (:meth:`ObservationModel.save`, ``.npz``) holds the counts, the prior and the matrix.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uascma.errors import ModelFileError, UascmaError
from uascma.io import atomic_write_bytes, load_npz
from uascma.model.calibrate import FactorEstimate
from uascma.model.pomdp import OBSERVATION_NAMES
from uascma.model.states import END_STATES, STATE_NAMES

MOTOR_CONDITIONS = ("NF", "SF|MM0", "SF|MM1", "JF")
MOTOR_READINGS = ("MM0", "MM1", "JF")
RM_CONDITIONS = ("RM0", "RM1")
RM_READINGS = ("RM0", "RM1")
FORMAT = "uascma-observation-model-1"


class ObservationModelError(UascmaError):
    """An observation model file that is missing, corrupt or not one."""


class ObservationModelFileError(ModelFileError, ObservationModelError):
    """The observation model file cannot be read: missing, not a regular file (a FIFO, a
    device), too large (:func:`uascma.io.load_npz`) or not an ``.npz`` archive."""


def motor_condition(state: str) -> str:
    """The motor row of a transient state name."""
    _fs, mh, mm, _bh, _rm = state.split("|")
    return f"SF|{mm}" if mh == "SF" else mh


def factor_counts(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Marginal counts from ``C[s', o]`` (112 x 18): motor ``(4, 3)``, RM ``(2, 2)`` and the FS
    confusion ``(3, 3)`` (rows: true FS; FS is modelled as exact, the counts check it)."""
    c = np.asarray(counts)
    if c.shape != (len(STATE_NAMES), len(OBSERVATION_NAMES)):
        raise ValueError(f"counts must be (112, 18), not {c.shape}")
    motor = np.zeros((len(MOTOR_CONDITIONS), len(MOTOR_READINGS)), dtype=np.int64)
    rm = np.zeros((len(RM_CONDITIONS), len(RM_READINGS)), dtype=np.int64)
    fs_names = ("N", "ELPract", "ELASAP")
    fs = np.zeros((3, 3), dtype=np.int64)
    for s, name in enumerate(STATE_NAMES):
        if name in END_STATES:
            continue
        f, _mh, _mm, _bh, r = name.split("|")
        i_m = MOTOR_CONDITIONS.index(motor_condition(name))
        i_r = RM_CONDITIONS.index(r)
        for o, oname in enumerate(OBSERVATION_NAMES):
            n = int(c[s, o])
            if n == 0:
                continue
            of, om, orm = oname.split("|")
            motor[i_m, MOTOR_READINGS.index(om)] += n
            rm[i_r, RM_READINGS.index(orm)] += n
            fs[fs_names.index(f), fs_names.index(of)] += n
    return motor, rm, fs


def paper_rows(p_obs: float) -> tuple[np.ndarray, np.ndarray]:
    """The paper's motor ``(4, 3)`` and RM ``(2, 2)`` rows at accuracy ``p_obs``."""
    q = 1.0 - p_obs
    motor = np.array([[q, p_obs, 0.0], [p_obs, q, 0.0], [q, p_obs, 0.0], [0.0, 0.0, 1.0]])
    rm = np.array([[p_obs, q], [q, p_obs]])
    return motor, rm


def _matrix(motor: np.ndarray, rm: np.ndarray) -> np.ndarray:
    obs = np.zeros((len(STATE_NAMES), len(OBSERVATION_NAMES)))
    index = {o: i for i, o in enumerate(OBSERVATION_NAMES)}
    for s, name in enumerate(STATE_NAMES):
        if name in END_STATES:
            obs[s] = 1.0 / len(OBSERVATION_NAMES)
            continue
        f, _mh, _mm, _bh, r = name.split("|")
        pm = motor[MOTOR_CONDITIONS.index(motor_condition(name))]
        pr = rm[RM_CONDITIONS.index(r)]
        for i, m in enumerate(MOTOR_READINGS):
            for j, o in enumerate(RM_READINGS):
                obs[s, index[f"{f}|{m}|{o}"]] += pm[i] * pr[j]
    return obs


@dataclass
class ObservationModel:
    """The learned factors (see the module docstring)."""

    motor: FactorEstimate
    rm: FactorEstimate
    fs_counts: np.ndarray
    prior_p_obs: float
    source: str = ""

    @classmethod
    def from_counts(cls, counts: np.ndarray, *, prior_strength: float = 2.0,
                    prior_p_obs: float = 0.9, source: str = "") -> ObservationModel:
        """Estimate from ``C[s', o]`` (112 x 18)."""
        if not prior_strength > 0:
            raise UascmaError(f"the prior strength must be > 0, not {prior_strength}")
        if not 0.0 <= prior_p_obs <= 1.0:
            raise UascmaError(f"the prior's P_o must be in [0, 1], not {prior_p_obs}")
        m, r, f = factor_counts(counts)
        pm, pr = paper_rows(prior_p_obs)
        motor = FactorEstimate("MotorObs", ("motor",), (MOTOR_CONDITIONS,), MOTOR_READINGS,
                               False, pm, float(prior_strength), m.astype(float))
        rm = FactorEstimate("RMObs", ("RM",), (RM_CONDITIONS,), RM_READINGS, False, pr,
                            float(prior_strength), r.astype(float))
        return cls(motor, rm, f, float(prior_p_obs), source)

    def matrix(self) -> np.ndarray:
        """``P(o | s')`` as the dense ``(112, 18)`` array of the POMDP."""
        return _matrix(self.motor.posterior_mean, self.rm.posterior_mean)

    def effective_accuracies(self, level: float = 0.95) -> dict[str, Any]:
        """Per condition, the probability of the right reading (the paper's P_o for that row)
        with its credible interval and the row's count; and the asymmetry: the missed-detection
        and false-alarm probabilities of the motor reading, the optimistic and pessimistic error
        of RM."""
        out: dict[str, Any] = {}
        right_motor = {"NF": "MM1", "SF|MM0": "MM0", "SF|MM1": "MM1", "JF": "JF"}
        for est, right, conds, reads in (
                (self.motor, right_motor, MOTOR_CONDITIONS, MOTOR_READINGS),
                (self.rm, {"RM0": "RM0", "RM1": "RM1"}, RM_CONDITIONS, RM_READINGS)):
            mean = est.posterior_mean
            lo, hi = est.credible_interval(level)
            for i, c in enumerate(conds):
                j = reads.index(right[c])
                out[f"{est.name}|{c}"] = {
                    "p_right": float(mean[i, j]), "interval": [float(lo[i, j]), float(hi[i, j])],
                    "n": int(est.counts[i].sum()),
                    "readings": {r: float(mean[i, k]) for k, r in enumerate(reads)}}
        return out

    def save(self, path: str | Path) -> Path:
        """Write the ``.npz`` (atomically: a temporary file renamed into place)."""
        p = Path(path)
        buf = io.BytesIO()
        np.savez(buf, format=np.array(FORMAT), motor_counts=self.motor.counts,
                 rm_counts=self.rm.counts, fs_counts=self.fs_counts,
                 prior_strength=np.array(self.motor.prior_strength),
                 prior_p_obs=np.array(self.prior_p_obs), matrix=self.matrix(),
                 source=np.array(self.source))
        return atomic_write_bytes(p, buf.getvalue())


def load_observation_model(path: str | Path) -> np.ndarray:
    """The ``(112, 18)`` matrix of an observation model file, checked (each row a
    distribution); a bad file raises :class:`ObservationModelError` naming it."""
    p = Path(path)
    try:  # a regular file whose arrays fit the memory budget (never /dev/zero nor a FIFO)
        z = load_npz(p, what="observation model", error=ObservationModelFileError)
        if str(z["format"]) != FORMAT:
            raise ObservationModelError(f"{p}: not an observation model ({z['format']})")
        obs = np.asarray(z["matrix"], dtype=float)
    except ObservationModelError:
        raise
    except (OSError, ValueError, KeyError) as exc:
        raise ObservationModelError(f"{p}: cannot read the observation model ({exc})") from None
    if obs.shape != (len(STATE_NAMES), len(OBSERVATION_NAMES)) or not np.all(np.isfinite(obs)):
        raise ObservationModelError(f"{p}: the matrix must be finite and (112, 18)")
    if np.any(obs < 0) or not np.allclose(obs.sum(axis=1), 1.0, atol=1e-9):
        raise ObservationModelError(f"{p}: a row of the matrix is not a distribution")
    return obs


def paper_matrix_check(p_obs: float) -> np.ndarray:
    """The paper's matrix built by this module's assembly (equals
    :func:`uascma.model.pomdp.observation_matrix`; the tests check it)."""
    return _matrix(*paper_rows(p_obs))


__all__ = ["MOTOR_CONDITIONS", "MOTOR_READINGS", "RM_CONDITIONS", "RM_READINGS",
           "ObservationModel", "ObservationModelError", "factor_counts", "load_observation_model",
           "motor_condition", "paper_matrix_check", "paper_rows"]
