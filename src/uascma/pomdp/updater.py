"""The discrete Bayes filter, for one belief or a batch of beliefs at once.

``b'(s') = O[a][s', o] * sum_s b(s) T[a][s, s'] / P(o | b, a)``.

An observation that has probability zero under the current belief (possible when the model says
it cannot happen but the simulator produced it, or through rounding) would give ``0/0``. The
updater then falls back to the *predicted* belief ``sum_s b(s) T[a][s, :]`` (normalised), i.e. it
ignores the impossible observation, and counts the event in :attr:`DiscreteUpdater.fallbacks`;
it never returns NaN.

Conditioning on a known event. A simulator knows more than the model's observation: while a
run goes on, the flight has not ended. ``flying`` (a boolean mask over states) makes the filter
condition on that too, multiplying the observation likelihood by ``flying(s')``; the posterior
is then the model's posterior restricted to the flying states and renormalised. This commutes
with the model's own filter (end states are never left, so the flying part of a prediction
comes from the flying part of the belief alone) and it cannot change the action an
alpha-vector policy picks (the end-state components are the same in every vector); it keeps the
belief from drifting towards end states that "explain" unlikely observations.

The batched update groups the beliefs by (action, observation) and multiplies only the block of
``T[a]`` between the states the group's beliefs support and the states that can emit ``o``, so a
batch of concentrated beliefs costs far less than a dense ``(N, S) @ (S, S)`` product; the result
is the same as the one-at-a-time update (tested to 1e-12).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numba as _numba
import numpy as np
from numba import prange as _prange  # behaves as range when not compiled

from uascma.compiled import use_compiled
from uascma.jitcache import cache_twin
from uascma.pomdp.tabular import TabularPOMDP


@dataclass(eq=False)
class DiscreteUpdater:
    """Bayes filter for a tabular POMDP.

    Attributes:
        transitions: dense ``T[a, s, s']``, shape ``(A, S, S)``.
        observations: dense ``O[a, s', o]``, shape ``(A, S, O)``.
        flying: optional ``(S,)`` bool mask: condition every update on being in these states.
        fallbacks: number of updates that met a zero-probability observation so far.
    """

    transitions: np.ndarray
    observations: np.ndarray
    flying: np.ndarray | None = None
    fallbacks: int = field(default=0)

    def __post_init__(self) -> None:
        self._keep = (np.ones(self.transitions.shape[1]) if self.flying is None
                      else np.asarray(self.flying, dtype=float))
        self._likelihood = self.observations * self._keep[None, :, None]

    def _fallback(self, predicted: np.ndarray) -> np.ndarray:
        """The prediction (restricted to ``flying`` when that leaves any mass), normalised."""
        kept = predicted * self._keep
        totals = kept.sum(axis=-1, keepdims=True)
        base = np.where(totals > 0.0, kept, predicted)
        result: np.ndarray = base / base.sum(axis=-1, keepdims=True)
        return result

    @classmethod
    def for_pomdp(cls, pomdp: TabularPOMDP, flying: np.ndarray | None = None
                  ) -> DiscreteUpdater:
        """An updater with the POMDP's arrays made dense (small models)."""
        return cls(pomdp.dense_transitions(), pomdp.dense_observations(), flying)

    def predict(self, belief: np.ndarray, action: int) -> np.ndarray:
        """``sum_s b(s) T[a][s, :]`` for one belief ``(S,)``."""
        result: np.ndarray = belief @ self.transitions[action]
        return result

    def update(self, belief: np.ndarray, action: int, observation: int) -> np.ndarray:
        """The posterior belief ``(S,)`` after ``action`` and ``observation`` (indices)."""
        predicted = self.predict(belief, action)
        joint = predicted * self._likelihood[action, :, observation]
        total = joint.sum()
        if total > 0.0:
            result: np.ndarray = joint / total
            return result
        self.fallbacks += 1
        return self._fallback(predicted)

    def update_batch(self, beliefs: np.ndarray, actions: np.ndarray, observations: np.ndarray
                     ) -> np.ndarray:
        """Posterior beliefs ``(N, S)`` for beliefs ``(N, S)``, actions and observations ``(N,)``.

        Row ``i`` equals ``update(beliefs[i], actions[i], observations[i])``.
        """
        beliefs = np.asarray(beliefs, dtype=float)
        out = np.zeros_like(beliefs)
        n_o = self._likelihood.shape[2]
        keys = np.asarray(actions, dtype=np.int64) * n_o + np.asarray(observations, np.int64)
        order = np.argsort(keys, kind="stable")
        sorted_keys = keys[order]
        starts = np.flatnonzero(np.r_[True, sorted_keys[1:] != sorted_keys[:-1]])
        ends = np.r_[starts[1:], len(keys)]
        for start, end in zip(starts, ends, strict=True):
            rows = order[start:end]
            a, o = divmod(int(sorted_keys[start]), n_o)
            group = beliefs[rows]
            support = np.flatnonzero(group.any(axis=0))
            t_block = self.transitions[a][support]
            emit = self._likelihood[a, :, o]
            targets = np.flatnonzero(emit)
            joint = (group[:, support] @ t_block[:, targets]) * emit[targets]
            totals = joint.sum(axis=1)
            ok = totals > 0.0
            posterior = np.zeros((len(rows), beliefs.shape[1]))
            posterior[np.ix_(ok, targets)] = joint[ok] / totals[ok, None]
            if not ok.all():
                bad = ~ok
                self.fallbacks += int(bad.sum())
                posterior[bad] = self._fallback(group[bad][:, support] @ t_block)
            out[rows] = posterior
        return out




class BeliefModel(NamedTuple):
    """The model of a compiled belief update, as one record (numba passes it as its fields):
    the transition rows ``T[a, s, :]`` as CSR arrays (row ``a * S + s``), the observation
    probabilities ``obs_prob[a, s', o]`` and the states ``keep`` (bool, S) an impossible
    observation keeps."""

    indptr: np.ndarray
    indices: np.ndarray
    data: np.ndarray
    obs_prob: np.ndarray
    keep: np.ndarray


def _update_row_python(belief: np.ndarray, r: int, a: int, o: int, model: BeliefModel,
                       pred: np.ndarray, touched: np.ndarray, lo: int, hi: int
                       ) -> tuple[float, int, bool, int, int]:
    """Update ``belief[r]`` in place after action ``a`` and observation ``o`` (``model`` a
    :class:`BeliefModel`); returns
    ``(p_max, argmax, fell_back, lo, hi)``. The row's non-zero entries must lie in ``lo..hi``
    (``0, S - 1`` if unknown); the returned ``lo..hi`` bounds the updated row's (a belief
    tracked from update to update scans its few states, not all S). ``pred`` (S,) zeros and
    ``touched`` (S,) are scratch space (``pred`` is left all zeros again). One source for every
    compiled belief update: the batch kernel below and the transition-matrix simulator's run
    loop call it."""
    indptr, indices, data, obs_prob, keep = (model.indptr, model.indices, model.data,
                                             model.obs_prob, model.keep)
    n_s = belief.shape[1]
    n_touched = 0
    for s in range(lo, hi + 1):  # predict from the belief's non-zero entries, clearing them
        b = belief[r, s]
        if b != 0.0:
            belief[r, s] = 0.0
            base = a * n_s + s
            for k in range(indptr[base], indptr[base + 1]):
                j = indices[k]
                if pred[j] == 0.0:
                    touched[n_touched] = j
                    n_touched += 1
                pred[j] += b * data[k]
    total = 0.0
    for m in range(n_touched):
        j = touched[m]
        total += pred[j] * obs_prob[a, j, o]
    best = -1.0
    best_j = 0
    use_keep = True
    fell_back = False
    lo = belief.shape[1]
    hi = -1
    if total <= 0.0:  # impossible observation: keep the predicted belief
        fell_back = True
        total = 0.0
        for m in range(n_touched):
            total += pred[touched[m]] * keep[touched[m]]
        if total <= 0.0:  # nothing left in the kept states: the plain prediction
            use_keep = False
            for m in range(n_touched):
                total += pred[touched[m]]
    for m in range(n_touched):
        j = touched[m]
        if not fell_back:
            v = pred[j] * obs_prob[a, j, o] / total
        elif use_keep:
            v = pred[j] * keep[j] / total
        else:
            v = pred[j] / total
        belief[r, j] = v
        pred[j] = 0.0
        if v != 0.0:
            lo = min(lo, j)
            hi = max(hi, j)
        if v > best or (v == best and j < best_j):
            best = v
            best_j = j
    return best, best_j, fell_back, lo, hi


# numba's cache of a kernel is stamped with its own file only, not with the functions it
# calls: after editing this function in a checkout, also touch uascma/tmat/simulator.py
# (whose run kernel calls it) or delete the __pycache__/*.nbi files; an install or upgrade
# writes every file anew, which invalidates them all
update_row = _numba.njit(cache=True, nogil=True)(_update_row_python)


def _update_rows_python(belief: np.ndarray, rows: np.ndarray, actions: np.ndarray,
                        observations: np.ndarray, model: BeliefModel, p_max: np.ndarray,
                        argmax: np.ndarray, fallback: np.ndarray) -> None:
    """Reference loop of :meth:`CompiledUpdater.update_rows` (the kernel numba compiles).

    The model's record comes in built, once per updater (built per row in the inner loop it
    cost a fifth of the kernel's time)."""
    n_s = belief.shape[1]
    n_rows = rows.shape[0]
    n_chunks = min(n_rows, 64)
    for c in _prange(n_chunks):  # chunks run in parallel when compiled, one scratch each
        pred = np.zeros(n_s)
        touched = np.zeros(n_s, dtype=np.int64)
        for i in range(c * n_rows // n_chunks, (c + 1) * n_rows // n_chunks):
            p_max[i], argmax[i], fallback[i], _, _ = update_row(
                belief, rows[i], actions[i], observations[i], model, pred, touched, 0, n_s - 1)


# rows are independent: for large batches the compiled kernel spreads them over the cores;
# small batches run serially, where a parallel region per step costs more than it saves
# (and stalls whenever another process holds a core)
_update_rows_parallel = _numba.njit(cache=True, nogil=True, parallel=True)(
    cache_twin(_update_rows_python, "_parallel"))  # a cache entry of its own
_update_rows_serial = _numba.njit(cache=True, nogil=True)(_update_rows_python)

#: batches of at least this many rows use the parallel kernel
PARALLEL_ROWS = 16_384


@dataclass(eq=False)
class CompiledUpdater:
    """Bayes filter for many beliefs updated in place, one compiled loop over the rows.

    The same arithmetic as :class:`DiscreteUpdater`, row by row: predict through the sparse
    ``T[a]`` from the belief's non-zero entries, weight by ``O[a][:, o]``, normalise; the same
    fallback to the predicted belief for an impossible observation. It avoids the (N, S) copies
    of the grouped NumPy path, which is what limits the transition-matrix simulator.

    Attributes:
        transitions, observations, flying: as :class:`DiscreteUpdater`.
        compiled: run the compiled kernel (``False``: the same loop in Python, for tests;
            ``None``: the ``UASCMA_KERNELS`` switch, read when the updater is made).
    """

    transitions: np.ndarray
    observations: np.ndarray
    flying: np.ndarray | None = None
    compiled: bool | None = None
    fallbacks: int = 0

    def __post_init__(self) -> None:
        self._run_compiled = use_compiled(self.compiled)
        n_a, n_s, _ = self.transitions.shape
        from scipy import sparse

        stacked = sparse.csr_array(self.transitions.reshape(n_a * n_s, n_s))
        self._indptr = stacked.indptr.astype(np.int64)
        self._indices = stacked.indices.astype(np.int64)
        self._data = stacked.data.astype(np.float64)
        self._keep = (np.ones(n_s) if self.flying is None
                      else np.asarray(self.flying, dtype=np.float64))
        self._obs = np.ascontiguousarray(self.observations * self._keep[None, :, None],
                                         dtype=np.float64)
        self._model = BeliefModel(self._indptr, self._indices, self._data, self._obs, self._keep)

    def belief_model(self) -> BeliefModel:
        """The record the compiled row update (:func:`update_row`) reads, for a compiled loop
        that updates beliefs itself (the transition-matrix simulator's run loop): ``T[a]``
        stacked as CSR rows ``a * S + s``, ``O`` times the ``flying`` mask, and the mask (ones
        without one)."""
        return self._model

    def update(self, belief: np.ndarray, action: int, observation: int) -> np.ndarray:
        """The posterior belief ``(S,)`` after ``action`` and ``observation`` (a new array; the
        one-belief form of :meth:`update_rows`)."""
        out = np.array(belief, dtype=np.float64, ndmin=2)
        self.update_rows(out, np.zeros(1, dtype=np.int64), np.array([action]),
                         np.array([observation]))
        result: np.ndarray = out[0]
        return result

    def update_rows(self, belief: np.ndarray, rows: np.ndarray, actions: np.ndarray,
                    observations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Update ``belief[rows]`` in place.

        Returns:
            ``(p_max, map_state)``: each updated row's largest probability and its index (the
            lowest index among equal maxima, as ``numpy.argmax``).
        """
        if not self._run_compiled:
            kernel = _update_rows_python
        else:
            kernel = _update_rows_parallel if len(rows) >= PARALLEL_ROWS else _update_rows_serial
        p_max = np.zeros(len(rows))
        argmax = np.zeros(len(rows), dtype=np.int64)
        fallback = np.zeros(len(rows), dtype=np.bool_)
        kernel(belief, np.asarray(rows, dtype=np.int64), np.asarray(actions, dtype=np.int64),
               np.asarray(observations, dtype=np.int64), self._model, p_max, argmax, fallback)
        self.fallbacks += int(fallback.sum())
        return p_max, argmax
