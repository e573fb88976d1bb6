"""SARSOP's two value bounds: alpha vectors below, the sawtooth interpolation above.

Lower bound: ``V_L(b) = max_k alpha_k . b``, each vector the value of a conditional plan.

Upper bound (sawtooth, Hauskrecht 2000): from corner values ``c(s) >= V*(e_s)`` and points
``(b_i, v_i)`` with ``v_i >= V*(b_i)``, convexity of ``V*`` gives

    V_U(b) = c . b + min(0, min_i phi_i(b) (v_i - c . b_i)),
    phi_i(b) = min_{s: b_i(s) > 0} b(s) / b_i(s),

and we also take the minimum with the initialising alpha-vector bound ``max_a u_a . b`` (FIB).
Both formulas are positively homogeneous in ``b``, so they are evaluated directly on the
unnormalised joint vectors ``P(s', o | b, a)`` and give ``P(o | b, a) * V_U(b_ao)``.
"""

from __future__ import annotations

import numba as _numba
import numpy as np

#: A point is tested for domination by the newest this many points only (the later points
#: are the tighter ones): the test costs ``n_points * POINT_PRUNE_WINDOW``, not the square.
POINT_PRUNE_WINDOW = 1024

#: Entries of one dense block in the NumPy sawtooth kernel (memory bound per chunk).
_CHUNK_ENTRIES = 2_000_000


def _sawtooth_correction_numpy(queries: np.ndarray, indptr: np.ndarray, indices: np.ndarray,
                               data: np.ndarray, delta: np.ndarray,
                               masks: np.ndarray | None = None) -> np.ndarray:
    """``min(0, min_i phi_i(q) delta_i)`` for each row ``q`` of ``queries`` ``(M, S)``."""
    n_points = delta.shape[0]
    out = np.zeros(queries.shape[0])
    useful = np.flatnonzero(delta < 0.0)
    if n_points == 0 or useful.size == 0:
        return out
    starts = indptr[:-1]
    nnz = indices.shape[0]
    rows_per_chunk = max(1, _CHUNK_ENTRIES // max(nnz, 1))
    inverse = 1.0 / data
    for lo in range(0, queries.shape[0], rows_per_chunk):
        block = queries[lo:lo + rows_per_chunk][:, indices] * inverse  # (m, nnz)
        ratios = np.minimum.reduceat(block, starts, axis=1)  # (m, N)
        out[lo:lo + rows_per_chunk] = np.minimum(0.0, (ratios * delta).min(axis=1))
    return out


def _sawtooth_correction_loops(queries: np.ndarray, indptr: np.ndarray, indices: np.ndarray,
                               data: np.ndarray, delta: np.ndarray, masks: np.ndarray
                               ) -> np.ndarray:  # pragma: no cover
    # Same result as the NumPy kernel, written as loops for numba. A point whose support is
    # not inside the query's has phi = 0 and is skipped by a bitmask test (``masks[i]`` has
    # bit s set when b_i(s) > 0); otherwise it is abandoned as soon as its ratio can no longer
    # beat the best correction found so far.
    n_queries, n_states = queries.shape
    n_points = delta.shape[0]
    n_words = masks.shape[1]
    out = np.zeros(n_queries)
    query_mask = np.zeros(n_words, dtype=np.uint64)
    one = np.uint64(1)
    for m in range(n_queries):
        query_mask[:] = 0
        for s in range(n_states):
            if queries[m, s] > 0.0:
                query_mask[s >> 6] |= one << np.uint64(s & 63)
        best = 0.0
        for i in range(n_points):
            d = delta[i]
            if d >= 0.0:
                continue
            inside = True
            for w in range(n_words):
                if masks[i, w] & ~query_mask[w]:
                    inside = False
                    break
            if not inside:
                continue
            need = best / d  # phi must exceed this for phi * d < best
            ratio = np.inf
            for k in range(indptr[i], indptr[i + 1]):
                x = queries[m, indices[k]] / data[k]
                if x < ratio:
                    ratio = x
                    if ratio <= need:
                        break
            if ratio > need:
                best = ratio * d
        out[m] = best
    return out


_sawtooth_correction_compiled = _numba.njit(cache=True, nogil=True)(_sawtooth_correction_loops)


class AlphaVectorSet:
    """A growing set of lower-bound alpha vectors with their actions, and the plans behind them.

    Vectors are rows of ``vectors`` ``(K, S)`` (reward units); ``actions`` ``(K,)``; ``ids``
    ``(K,)`` numbers each vector for the rest of the solve (the ``k``-th vector ever added
    is ``k``, the initial ones first), so a vector can be named across the compactions of
    :meth:`add` and :meth:`keep`, which keep the order (``ids`` stay ascending).

    Each vector is the value of a conditional plan: take its action, then on observation ``o``
    follow the plan of vector ``successors[o]`` (an id; a backup's vector is
    ``R_a + gamma T_a sum_o O_ao alpha_{successors[o]}``; a blind vector is its own successor;
    ``-1``: unknown, for an initial vector of another kind). The search scores and prunes
    ``vectors`` only; every vector added also goes to a log that keeps it, with its action and
    successors, for as long as a kept vector's plan reaches it, so that :meth:`plan_vectors`
    can give a set *closed* under successors. The greedy policy of a closed set earns at least
    ``max_k alpha_k . b`` from every belief ``b`` (``alpha . b <= R(b, a) + gamma sum_o
    P(o | b, a) alpha_o . b_ao`` for the chosen vector, and the greedy choice at ``b_ao`` is
    worth at least ``alpha_o . b_ao``); the pruned set alone can lose that: a pruned successor
    may have been the only vector good at a ``b_ao`` never sampled.

    Args:
        vectors: ``(K0, S)`` initial vectors.
        actions: ``(K0,)`` their actions.
        successors: ``(K0, O)`` their successors' ids (default: unknown).
    """

    def __init__(self, vectors: np.ndarray, actions: np.ndarray,
                 successors: np.ndarray | None = None):
        vectors = np.atleast_2d(np.asarray(vectors, dtype=float))
        self._data = np.array(vectors, copy=True)
        self._actions = np.asarray(actions, dtype=np.int64).copy()
        self.size = vectors.shape[0]
        self._ids = np.arange(self.size, dtype=np.int64)
        self._next_id = self.size
        if successors is None:  # unknown: as -1, once the first backup says how many
            successors = np.zeros((self.size, 0), dtype=np.int64)
        succ = np.asarray(successors, dtype=np.int64)
        if succ.ndim != 2 or succ.shape[0] != self.size or np.any(succ >= self.size):
            raise ValueError(f"successors {succ.shape} for {self.size} initial vectors: one "
                             "row per vector, each an initial vector's id or -1")
        self._log = _PlanLog(self._data.copy(), self._actions.copy(), self._ids.copy(),
                             succ.copy())

    @property
    def vectors(self) -> np.ndarray:
        return self._data[:self.size]

    @property
    def actions(self) -> np.ndarray:
        return self._actions[:self.size]

    @property
    def ids(self) -> np.ndarray:
        return self._ids[:self.size]

    @property
    def logged(self) -> int:
        """How many vectors the plan log holds (the kept ones and those their plans reach)."""
        return self._log.size

    def values(self, beliefs: np.ndarray) -> np.ndarray:
        """``max_k alpha_k . q`` for each column of ``beliefs`` ``(S, M)``; shape ``(M,)``."""
        result: np.ndarray = (self.vectors @ beliefs).max(axis=0)
        return result

    def add(self, vector: np.ndarray, action: int, successors: np.ndarray) -> bool:
        """Add ``vector`` (of ``action``, then the plans of the vectors ``successors``, by
        id) unless an existing one dominates it pointwise; drop those it dominates.

        Returns whether the vector was added.
        """
        current = self.vectors
        if np.any(np.all(current >= vector, axis=1)):
            return False
        dominated = np.all(current <= vector, axis=1)
        if np.any(dominated):
            self.keep(np.flatnonzero(~dominated))
        if self.size == self._data.shape[0]:
            grow = max(16, self.size)
            self._data = np.vstack([self._data, np.empty((grow, self._data.shape[1]))])
            self._actions = np.concatenate([self._actions, np.empty(grow, dtype=np.int64)])
            self._ids = np.concatenate([self._ids, np.empty(grow, dtype=np.int64)])
        self._data[self.size] = vector
        self._actions[self.size] = action
        self._ids[self.size] = self._next_id
        self._log.append(vector, action, self._next_id, successors)
        self._next_id += 1
        self.size += 1
        return True

    def keep(self, indices: np.ndarray) -> None:
        """Keep only the vectors at ``indices`` (in that order)."""
        indices = np.asarray(indices, dtype=np.int64)
        kept = self._data[indices]
        acts = self._actions[indices]
        ids = self._ids[indices]
        self.size = kept.shape[0]
        self._data[:self.size] = kept
        self._actions[:self.size] = acts
        self._ids[:self.size] = ids

    def collect(self) -> None:
        """Forget the logged vectors no kept vector's plan reaches (they can never be needed
        again: a new vector's successors are kept vectors)."""
        self._log.keep(self._log.closure(self.ids))

    def plan_vectors(self) -> tuple[np.ndarray, np.ndarray]:
        """The kept vectors and every vector their plans reach (a set closed under
        successors), in id order: ``(vectors (K', S), actions (K',))``."""
        vectors, actions, _, _ = self.plans()
        return vectors, actions

    def plans(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`plan_vectors` with the vectors' ids ``(K',)`` and successors ``(K', O)``."""
        return self._log.rows(self._log.closure(self.ids))


class _PlanLog:
    """Every vector of an :class:`AlphaVectorSet` a kept vector's plan may reach, in id order
    (ascending), with its action and successors' ids."""

    def __init__(self, vectors: np.ndarray, actions: np.ndarray, ids: np.ndarray,
                 successors: np.ndarray):
        self._vectors, self._actions, self._ids, self._succ = vectors, actions, ids, successors
        self.size: int = vectors.shape[0]

    def append(self, vector: np.ndarray, action: int, vector_id: int,
               successors: np.ndarray) -> None:
        succ = np.asarray(successors, dtype=np.int64).reshape(-1)
        if self._succ.shape[1] == 0:  # the initial vectors' successors were not given
            self._succ = np.full((self._succ.shape[0], succ.shape[0]), -1, dtype=np.int64)
        if self.size == self._vectors.shape[0]:
            grow = max(16, self.size)
            self._vectors = np.vstack([self._vectors,
                                       np.empty((grow, self._vectors.shape[1]))])
            self._actions = np.concatenate([self._actions, np.empty(grow, dtype=np.int64)])
            self._ids = np.concatenate([self._ids, np.empty(grow, dtype=np.int64)])
            self._succ = np.vstack([self._succ, np.empty((grow, self._succ.shape[1]),
                                                         dtype=np.int64)])
        self._vectors[self.size] = vector
        self._actions[self.size] = action
        self._ids[self.size] = vector_id
        self._succ[self.size] = succ
        self.size += 1

    def rows(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Copies of the vectors, actions, ids and successors at ``rows``."""
        return (self._vectors[rows].copy(), self._actions[rows].copy(), self._ids[rows].copy(),
                self._succ[rows].copy())

    def closure(self, ids: np.ndarray) -> np.ndarray:
        """Rows (ascending) of the vectors ``ids`` and of every vector their plans reach."""
        return plan_closure(self._ids[:self.size], self._succ[:self.size], ids)

    def keep(self, rows: np.ndarray) -> None:
        n = rows.shape[0]
        self._vectors[:n] = self._vectors[rows]
        self._actions[:n] = self._actions[rows]
        self._ids[:n] = self._ids[rows]
        self._succ[:n] = self._succ[rows]
        self.size = n


def plan_closure(ids: np.ndarray, successors: np.ndarray, roots: np.ndarray) -> np.ndarray:
    """Rows of ``ids`` (ascending) reached from the vectors ``roots`` through ``successors``.

    A vector's successors were in the set when it was made, so their ids are smaller (a
    blind vector's is its own): one pass from the largest id down marks the closure. The
    compiled search's twin is :func:`.compiled.plan_closure`.
    """
    marked = np.zeros(ids.shape[0], dtype=bool)
    marked[np.searchsorted(ids, roots)] = True
    for row in range(ids.shape[0] - 1, -1, -1):
        if marked[row]:
            succ = successors[row]
            succ = succ[succ >= 0]
            if succ.size:
                marked[np.searchsorted(ids, succ)] = True
    rows: np.ndarray = np.flatnonzero(marked)
    return rows


class SawtoothUpperBound:
    """Sawtooth upper bound over belief points, with FIB (or any) upper vectors as corners.

    Args:
        upper_vectors: ``(A', S)`` vectors whose upper envelope bounds ``V*`` from above; the
            corner values are their maximum per state.
        compiled: use the compiled kernel; ``False`` (the default: the bound of the NumPy
            search) for the NumPy kernel.
    """

    def __init__(self, upper_vectors: np.ndarray, compiled: bool = False):
        self.upper_vectors = np.atleast_2d(np.asarray(upper_vectors, dtype=float))
        self.corners = self.upper_vectors.max(axis=0)
        self.compiled = compiled
        self._indptr_buf = np.zeros(1, dtype=np.int64)
        self._indices_buf = np.zeros(0, dtype=np.int64)
        self._data_buf = np.zeros(0)
        self._values_buf = np.zeros(0)
        self._delta_buf = np.zeros(0)
        self._n_words = (len(self.corners) + 63) // 64
        self._masks_buf = np.zeros((0, self._n_words), dtype=np.uint64)
        self._set_views(0, 0)
        self._pending: list[tuple[np.ndarray, np.ndarray, float]] = []
        self.n_points = 0

    def _set_views(self, n: int, nnz: int) -> None:
        """Point the working arrays at the first ``n`` points (``nnz`` entries) of the buffers."""
        self._indptr = self._indptr_buf[:n + 1]
        self._indices = self._indices_buf[:nnz]
        self._data = self._data_buf[:nnz]
        self._values = self._values_buf[:n]
        self._delta = self._delta_buf[:n]
        self._masks = self._masks_buf[:n]

    def add_point(self, support: np.ndarray, probabilities: np.ndarray, value: float) -> int:
        """Add the point ``(b, value)`` given by its support and probabilities; its index."""
        support = np.asarray(support, dtype=np.int64)
        probabilities = np.asarray(probabilities, dtype=float)
        # largest probabilities first: the ratio test of the kernel tends to break out early
        order = np.argsort(-probabilities, kind="stable")
        self._pending.append((support[order], probabilities[order], float(value)))
        self.n_points += 1
        return self.n_points - 1

    def set_value(self, index: int, value: float) -> None:
        """Lower the value of point ``index`` to ``value`` (values only ever decrease)."""
        self._flush()
        if value < self._values[index]:
            self._delta[index] += value - self._values[index]
            self._values[index] = value

    def _flush(self) -> None:
        if not self._pending:
            return
        n_old, nnz_old = self._values.shape[0], int(self._indptr[-1])
        sizes = np.array([p[0].shape[0] for p in self._pending], dtype=np.int64)
        n_new, nnz_new = n_old + sizes.shape[0], nnz_old + int(sizes.sum())
        # capacity doubling keeps appending amortised O(1) per entry
        if nnz_new > self._indices_buf.shape[0]:
            cap = max(2 * self._indices_buf.shape[0], nnz_new, 1024)
            self._indices_buf = np.resize(self._indices_buf, cap)
            self._data_buf = np.resize(self._data_buf, cap)
        if n_new + 1 > self._indptr_buf.shape[0]:
            cap = max(2 * self._indptr_buf.shape[0], n_new + 1, 256)
            self._indptr_buf = np.resize(self._indptr_buf, cap)
            self._values_buf = np.resize(self._values_buf, cap)
            self._delta_buf = np.resize(self._delta_buf, cap)
            grown = np.zeros((cap, self._n_words), dtype=np.uint64)
            grown[:self._masks_buf.shape[0]] = self._masks_buf
            self._masks_buf = grown
        self._indptr_buf[n_old + 1:n_new + 1] = nnz_old + np.cumsum(sizes)
        self._indices_buf[nnz_old:nnz_new] = np.concatenate([p[0] for p in self._pending])
        self._data_buf[nnz_old:nnz_new] = np.concatenate([p[1] for p in self._pending])
        values = np.array([p[2] for p in self._pending])
        corner_values = np.array([self.corners[p[0]] @ p[1] for p in self._pending])
        for j, (support, _, _) in enumerate(self._pending):
            row = self._masks_buf[n_old + j]
            row[:] = 0
            np.bitwise_or.at(row, support >> 6,
                             np.left_shift(np.uint64(1), (support & 63).astype(np.uint64)))
        self._values_buf[n_old:n_new] = values
        self._delta_buf[n_old:n_new] = values - corner_values
        self._pending.clear()
        self._set_views(n_new, nnz_new)

    def lower_corners(self, corners: np.ndarray) -> int:
        """Replace the corner values by ``min(old, corners)``; returns how many decreased.

        Every point's ``delta_i = v_i - c . b_i`` is recomputed for the new corners.
        """
        self._flush()
        improved = corners < self.corners
        if not np.any(improved):
            return 0
        self.corners = np.minimum(self.corners, corners)
        if self.n_points:
            weighted = self.corners[self._indices] * self._data
            corner_values = np.add.reduceat(weighted, self._indptr[:-1])
            self._delta[:] = self._values - corner_values
        return int(improved.sum())

    def prune_dominated(self, margin: float) -> np.ndarray:
        """Drop the points that cannot lower the bound anywhere; the old -> new index map.

        A point with ``delta_i >= 0`` never corrects. A point whose ``delta_i`` another point's
        correction at ``b_i`` undercuts by more than ``margin`` is undercut by it at every
        belief, because ``phi_j(b) >= phi_i(b) phi_j(b_i)`` (HSVI2's pruning of dominated
        upper-bound points, Smith & Simmons 2005): the bound is the same function without it.
        The candidates ``j`` are the :data:`POINT_PRUNE_WINDOW` newest points (fewer
        candidates prune less, never wrongly). Dropped points map to -1.

        Soundness over the rest of the solve. Proof of the inequality: ``b >= phi_i(b) b_i``
        entrywise, so ``b(s) / b_j(s) >= phi_i(b) b_i(s) / b_j(s) >= phi_i(b) phi_j(b_i)``.
        The domination lasts: a value only comes down (``delta_j`` falls); lowering the
        corners by ``d >= 0`` adds ``d . b_j`` to ``delta_j`` and ``d . b_i`` to ``delta_i``,
        and ``phi_j(b_i) d . b_j <= d . b_i`` since ``b_i >= phi_j(b_i) b_j``; a ``delta_i``
        that is ``>= 0`` stays so for the same reason; and if ``j`` is dropped later, the
        point that dominates ``j`` dominates ``i`` (apply the inequality twice). So no later
        change makes a dropped point useful again.
        """
        self._flush()
        n = self.n_points
        mapping = np.full(n, -1, dtype=np.int64)
        if n == 0:
            return mapping
        delta = self._delta
        keep = delta < 0.0
        beliefs = np.zeros((n, self.corners.shape[0]))
        rows = np.repeat(np.arange(n), np.diff(self._indptr))
        beliefs[rows, self._indices] = self._data
        first = max(0, n - POINT_PRUNE_WINDOW)  # the candidates: points first..n-1
        span = slice(self._indptr[first], self._indptr[-1])
        indices = self._indices[span]
        inverse = 1.0 / self._data[span]
        starts = self._indptr[first:-1] - self._indptr[first]
        rows_per_chunk = max(1, _CHUNK_ENTRIES // max(indices.shape[0], 1))
        for lo in range(0, n, rows_per_chunk):
            hi = min(lo + rows_per_chunk, n)
            ratios = np.minimum.reduceat(beliefs[lo:hi][:, indices] * inverse, starts,
                                         axis=1)  # (m, n - first): phi_j(b_i)
            corrections = ratios * delta[first:]
            rows = np.arange(max(lo, first), hi)
            corrections[rows - lo, rows - first] = np.inf  # not itself
            keep[lo:hi] &= ~(corrections.min(axis=1) < delta[lo:hi] - margin)
        kept = np.flatnonzero(keep)
        mapping[kept] = np.arange(kept.shape[0])
        if kept.shape[0] == n:
            return mapping
        sizes = np.diff(self._indptr)[kept]
        entries = np.concatenate([np.arange(self._indptr[i], self._indptr[i + 1])
                                  for i in kept]) if kept.shape[0] else np.zeros(0, np.int64)
        nnz = int(sizes.sum())
        self._indices_buf[:nnz] = self._indices[entries]
        self._data_buf[:nnz] = self._data[entries]
        self._indptr_buf[0] = 0
        self._indptr_buf[1:kept.shape[0] + 1] = np.cumsum(sizes)
        m = kept.shape[0]
        self._values_buf[:m] = self._values[kept]
        self._delta_buf[:m] = self._delta[kept]
        self._masks_buf[:m] = self._masks[kept]
        self.n_points = m
        self._set_views(m, nnz)
        return mapping

    def values(self, queries: np.ndarray) -> np.ndarray:
        """Upper bound for each row of ``queries`` ``(M, S)`` (beliefs or joint vectors)."""
        self._flush()
        queries = np.ascontiguousarray(queries, dtype=float)
        base: np.ndarray = np.minimum(queries @ self.corners,
                                      (queries @ self.upper_vectors.T).max(axis=1))
        if self.n_points == 0:
            return base
        # zero rows (impossible observations) have value 0 whatever the points say
        live = np.flatnonzero(queries.sum(axis=1) > 0.0)
        correction = np.zeros(queries.shape[0])
        if live.size:
            kernel = (_sawtooth_correction_compiled if self.compiled
                      else _sawtooth_correction_numpy)
            live_queries = queries if live.size == queries.shape[0] else queries[live]
            correction[live] = kernel(live_queries, self._indptr, self._indices, self._data,
                                      self._delta, self._masks)
        # the point term improves on the corner interpolation c . b, never on the FIB envelope
        result: np.ndarray = np.minimum(base, queries @ self.corners + correction)
        return result
