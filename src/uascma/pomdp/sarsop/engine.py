"""Driver of the compiled SARSOP loop (:mod:`.compiled`): owns and grows its arrays, keeps time.

The kernels never allocate and never read the clock: each :func:`.compiled.run` call gets a
budget of backups, converted from the measured backup rate so that a call lasts at most
:data:`_SLICE_S`; between calls this driver checks the deadline, grows full arrays, sweeps the
corners when the upper bound stalls, and prints the progress row.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from scipy import sparse

from uascma.jitcache import Deadline
from uascma.pomdp.beliefs import CompiledPOMDP
from uascma.pomdp.sarsop import compiled as k

#: Longest stretch of solving between two clock reads (seconds).
_SLICE_S = 0.05
#: Starting capacity of nodes, alpha vectors and sawtooth points (grown by doubling).
INITIAL_CAPACITY = 1024
#: Entries per belief reserved at the start (beliefs are sparse on large models).
_INITIAL_ENTRIES_PER_BELIEF = 64
#: Dense query entries per chunk of the corner sweep (as :func:`.backup.backup_corners`).
_CORNER_CHUNK_ENTRIES = 4_000_000
#: Trial backups never reach this (no budget).
_UNLIMITED = np.iinfo(np.int64).max // 4


def stacked_transitions(model: CompiledPOMDP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``T[a]`` rows as one CSR over ``a * S + s``: ``(indptr, indices, data)``, no zeros."""
    stacked = sparse.csr_array(sparse.vstack(list(model.transitions), format="csr"))
    stacked.eliminate_zeros()
    stacked.sort_indices()
    return (stacked.indptr.astype(np.int64), stacked.indices.astype(np.int64),
            stacked.data.astype(float))


def _grown(array: np.ndarray, rows: int, fill: float = 0) -> np.ndarray:
    out = np.full((rows, *array.shape[1:]), fill, dtype=array.dtype)
    n = min(rows, array.shape[0])
    out[:n] = array[:n]
    return out


class _Counter:
    """A read-only ``int`` attribute of a :class:`CompiledSearch`: entry ``index`` of its
    counters ``cnt`` (the kernels' ``TRIALS``, ``BACKUPS``, ...)."""

    def __init__(self, index: int) -> None:
        self.index = index

    def __get__(self, search: CompiledSearch, owner: type | None = None) -> int:
        return int(search.cnt[self.index])


class CompiledSearch:
    """The belief tree and both bounds of one SARSOP solve, as arrays for the kernels.

    Args:
        model: the compiled POMDP.
        lower_init: ``(K0, S)`` lower-bounding vectors, with ``lower_actions`` ``(K0,)`` and
            their plans' successors ``lower_successors`` ``(K0, O)`` (ids; ``-1``: unknown).
        upper_init: ``(A', S)`` upper-bounding vectors (the sawtooth corners are their max).
        parameters: ``gamma, scale, epsilon, kappa, precision, improvement tolerance, prune
            growth, corner period, point prune growth, skip actions, keep successor
            witnesses, descent backups`` as in
            :class:`.solver.SARSOPSolver`.
    """

    def __init__(self, model: CompiledPOMDP, lower_init: np.ndarray, lower_actions: np.ndarray,
                 lower_successors: np.ndarray, upper_init: np.ndarray, *, scale: float,
                 epsilon: float, kappa: float, precision: float, improvement: float,
                 prune_growth: float, max_depth: int,
                 corner_stall_trials: int | None, corner_period: float | None = None,
                 point_prune_growth: float | None = None, skip_actions: bool = False,
                 keep_successor_witnesses: bool = False, descent_backups: bool = False):
        n_s, n_a, n_o = model.n_states, model.n_actions, model.n_observations
        self.n_states = n_s
        self.model = (*stacked_transitions(model), np.ascontiguousarray(model.observations),
                      np.ascontiguousarray(model.rewards))
        self.max_depth = int(max_depth)
        self.stall_trials = -1 if corner_stall_trials is None else int(corner_stall_trials)
        self.cnt = np.zeros(k.N_COUNTERS, dtype=np.int64)
        self.par = np.zeros(k.N_PARAMETERS)
        self.par[[k.GAMMA, k.SCALE, k.EPSILON, k.KAPPA, k.PRECISION, k.IMPROVE,
                  k.PRUNE_GROWTH]] = (model.discount, scale, epsilon, kappa, precision,
                                      improvement, prune_growth)
        self.par[k.CORNER_PERIOD] = -1.0 if corner_period is None else corner_period * n_s
        self.par[k.POINT_PRUNE_GROWTH] = -1.0 if point_prune_growth is None else \
            point_prune_growth
        self.par[k.SKIP_ACTIONS] = 1.0 if skip_actions else 0.0
        self.par[k.SUCCESSORS] = 1.0 if keep_successor_witnesses else 0.0
        self.par[k.DESCENT] = 1.0 if descent_backups else 0.0
        cap = INITIAL_CAPACITY
        entries = cap * min(n_s, _INITIAL_ENTRIES_PER_BELIEF)
        lower_init = np.atleast_2d(np.asarray(lower_init, dtype=float))
        k0 = lower_init.shape[0]
        alpha = np.zeros((max(cap, 2 * k0), n_s))
        alpha[:k0] = lower_init
        alpha_action = np.zeros(alpha.shape[0], dtype=np.int64)
        alpha_action[:k0] = lower_actions
        alpha_id = np.zeros(alpha.shape[0], dtype=np.int64)
        alpha_id[:k0] = np.arange(k0)
        self.cnt[k.N_ALPHA] = k0
        self.cnt[k.NEXT_ID] = k0
        log_succ = np.full((alpha.shape[0], n_o), -1, dtype=np.int64)
        log_succ[:k0] = lower_successors
        self.cnt[k.N_LOG] = k0
        self.lower = (alpha, alpha_action, np.ascontiguousarray(alpha.T),
                      np.zeros(alpha.shape[0]), alpha_id, alpha.copy(), alpha_action.copy(),
                      alpha_id.copy(), log_succ)
        upper_vectors = np.ascontiguousarray(np.atleast_2d(np.asarray(upper_init, dtype=float)))
        n_words = (n_s + 63) // 64
        # the compiled kernels' tuples of arrays (uascma.pomdp.sarsop.compiled)
        self.upper: tuple[np.ndarray, ...]
        self.tree: tuple[np.ndarray, ...]
        self.upper = (upper_vectors.max(axis=0), upper_vectors, np.zeros(cap + 1, np.int64),
                      np.zeros(entries, np.int64), np.zeros(entries), np.zeros(cap),
                      np.zeros(cap), np.zeros((cap, n_words), np.uint64),
                      np.zeros((cap, n_words), np.uint64), np.zeros(cap, np.int64),
                      np.zeros(cap, np.int64), np.zeros(cap, np.int64),
                      np.full(self._table_size(cap), -1, np.int64))
        self.tree = (np.zeros(cap + 1, np.int64), np.zeros(entries, np.int64),
                     np.zeros(entries), np.zeros(cap), np.zeros(cap), np.zeros(cap, np.int8),
                     np.full(cap, -1, np.int64), np.zeros((cap, n_a)),
                     np.zeros((cap, n_a, n_o)), np.zeros((cap, n_a, n_o)),
                     np.zeros((cap, n_a, n_o)), np.zeros((cap, n_a)), np.zeros((cap, n_a)),
                     np.full((cap, n_a, n_o), -1, np.int64),
                     np.full(self._table_size(cap), -1, np.int64),
                     np.full((cap, n_a, n_o), -1, np.int64))
        self.scratch = (np.zeros((n_a, n_s)), np.zeros((n_a, n_s), np.int64),
                        np.zeros(n_a, np.int64), np.zeros((n_a, n_s), np.int8),
                        np.zeros(n_s, np.int64), np.zeros(n_s), np.zeros(n_s),
                        np.zeros(n_words, np.uint64), np.zeros((n_a, n_o), np.int64),
                        np.zeros(n_s), np.zeros(n_s), np.zeros(n_o), np.zeros(n_o, np.int64))
        self.path = np.zeros(self.max_depth + 2, np.int64)
        b0 = model.initial_belief
        support = np.flatnonzero(b0 > 0.0)
        root_lower = float(np.max(lower_init @ b0))
        root_upper = float(min(b0 @ self.upper[0], np.max(upper_vectors @ b0)))
        k.add_node(self.tree, self.cnt, support.astype(np.int64), b0[support].copy(),
                   support.shape[0], root_lower, root_upper)
        self.cnt[k.LAST_PRUNE] = k0
        self.par[k.STALL_UPPER] = root_upper
        self.corner_sweeps = 0

    @staticmethod
    def _table_size(capacity: int) -> int:
        return 1 << int(np.ceil(np.log2(max(4 * capacity, 16))))

    # ------------------------------------------------------------------ read-outs
    @property
    def root_lower(self) -> float:
        return float(self.tree[3][0])

    @property
    def root_upper(self) -> float:
        return float(self.tree[4][0])

    trials = _Counter(k.TRIALS)
    backups = _Counter(k.BACKUPS)
    n_beliefs = _Counter(k.N_NODES)
    n_points = _Counter(k.N_POINTS)
    n_alpha = _Counter(k.N_ALPHA)

    def alpha_vectors(self) -> tuple[np.ndarray, np.ndarray]:
        """The lower bound's vectors ``(K, S)`` and actions ``(K,)`` (copies)."""
        n = self.n_alpha
        return self.lower[0][:n].copy(), self.lower[1][:n].copy()

    def _plan_rows(self) -> np.ndarray:
        n, n_log = self.n_alpha, int(self.cnt[k.N_LOG])
        marked = k.plan_closure(self.lower[7][:n_log], self.lower[8][:n_log],
                                self.lower[4][:n].copy())
        rows: np.ndarray = np.flatnonzero(marked)
        return rows

    def plan_vectors(self) -> tuple[np.ndarray, np.ndarray]:
        """The kept vectors and every vector their plans reach, in id order (as
        :meth:`.bounds.AlphaVectorSet.plan_vectors`): ``(vectors, actions)``, copies."""
        vectors, actions, _, _ = self.plans()
        return vectors, actions

    def plans(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`plan_vectors` with the vectors' ids ``(K',)`` and successors ``(K', O)``."""
        rows = self._plan_rows()
        vectors, actions, ids, successors = (array[rows].copy() for array in self.lower[5:])
        return vectors, actions, ids, successors

    def _collect(self) -> None:
        """Forget the logged vectors no kept vector's plan reaches."""
        rows = self._plan_rows()
        n = rows.shape[0]
        for array in self.lower[5:]:
            array[:n] = array[rows]
        self.cnt[k.N_LOG] = n

    # ------------------------------------------------------------------ growth
    def _headroom(self) -> tuple[int, int]:
        nodes = max(64, 2 * int(self.cnt[k.MAX_PATH]) + 8)
        n_ptr = self.tree[0]
        n = self.n_beliefs
        widest = int(np.max(np.diff(n_ptr[:n + 1]))) if n else 1
        return nodes, nodes * min(self.n_states, 2 * widest)

    def _grow(self) -> None:
        nodes, entries = self._headroom()
        cnt = self.cnt
        # alpha vectors
        alpha, alpha_action, _, _, alpha_id = self.lower[:5]
        log = self.lower[5:]
        if cnt[k.N_ALPHA] + nodes + 1 >= alpha.shape[0]:
            rows = max(2 * alpha.shape[0], int(cnt[k.N_ALPHA]) + 2 * nodes)
            alpha = _grown(alpha, rows)
            self.lower = (alpha, _grown(alpha_action, rows), np.ascontiguousarray(alpha.T),
                          np.zeros(rows), _grown(alpha_id, rows), *log)
        # the plan log: first forget what no plan reaches, then grow if that is not enough
        if cnt[k.N_LOG] + nodes + 1 >= log[0].shape[0]:
            self._collect()
            if cnt[k.N_LOG] + nodes + 1 >= 0.5 * log[0].shape[0]:
                rows = max(2 * log[0].shape[0], int(cnt[k.N_LOG]) + 2 * nodes)
                log = (_grown(log[0], rows), _grown(log[1], rows), _grown(log[2], rows),
                       _grown(log[3], rows, -1))
                self.lower = (*self.lower[:5], *log)
        # sawtooth points
        upper = list(self.upper)
        if cnt[k.N_POINTS] + nodes + 1 >= upper[5].shape[0]:
            rows = max(2 * upper[5].shape[0], int(cnt[k.N_POINTS]) + 2 * nodes)
            upper[2] = _grown(upper[2], rows + 1)
            for i in range(5, 12):
                upper[i] = _grown(upper[i], rows)
            upper[12] = np.full(self._table_size(rows), -1, np.int64)
            k.regroup(tuple(upper), cnt)
        if cnt[k.POINT_NNZ] + entries + 1 > upper[3].shape[0]:
            size = max(2 * upper[3].shape[0], int(cnt[k.POINT_NNZ]) + 2 * entries)
            upper[3], upper[4] = _grown(upper[3], size), _grown(upper[4], size)
        self.upper = tuple(upper)
        # tree
        tree = list(self.tree)
        if cnt[k.N_NODES] + nodes + 1 >= tree[3].shape[0]:
            rows = max(2 * tree[3].shape[0], int(cnt[k.N_NODES]) + 2 * nodes)
            tree[0] = _grown(tree[0], rows + 1)
            for i in (3, 4, 5, 7, 8, 9, 10, 11, 12):
                tree[i] = _grown(tree[i], rows)
            tree[6] = _grown(tree[6], rows, -1)
            tree[13] = _grown(tree[13], rows, -1)
            tree[15] = _grown(tree[15], rows, -1)
            tree[14] = np.full(self._table_size(rows), -1, np.int64)
            k.rehash(tuple(tree), cnt[k.N_NODES])
        if cnt[k.NODE_NNZ] + entries + 1 > tree[1].shape[0]:
            size = max(2 * tree[1].shape[0], int(cnt[k.NODE_NNZ]) + 2 * entries)
            tree[1], tree[2] = _grown(tree[1], size), _grown(tree[2], size)
        self.tree = tuple(tree)

    # ------------------------------------------------------------------ corners
    def _sweep_corners(self, out_of_time: Callable[[], bool]) -> float:
        """One corner sweep (as :func:`.backup.backup_corners`); the largest decrease."""
        n_s = self.n_states
        n_o = self.model[3].shape[2]
        chunk = max(1, _CORNER_CHUNK_ENTRIES // max(1, n_s * n_o))
        decrease = 0.0
        for lo in range(0, n_s, chunk):
            hi = min(lo + chunk, n_s)
            best = np.empty(hi - lo)
            k.corner_chunk(self.model, self.upper, self.cnt, self.par, self.scratch, lo, hi,
                           best)
            corners = self.upper[0]
            decrease = max(decrease, float(np.max(corners[lo:hi] - best)))
            new = corners.copy()
            new[lo:hi] = best
            k.lower_corners(self.upper, self.cnt, new)
            if out_of_time():
                break
        return max(decrease, 0.0)

    # ------------------------------------------------------------------ the loop
    def search(self, *, deadline: Deadline | None, max_trials: int | None, max_sweeps: int,
               progress: Callable[[], None] | None = None,
               progress_interval: float = 1.0) -> str:
        """Run trials until the root gap reaches the precision (``"precision"``) or a limit
        (``"timeout"``: the deadline, on the search's work and not on compiling, or
        ``max_trials``). ``progress`` is called every ``progress_interval`` seconds."""
        if deadline is not None and deadline.timeout is None:
            deadline = None

        def out_of_time() -> bool:
            return deadline is not None and deadline.passed()

        trial_limit = _UNLIMITED if max_trials is None else int(max_trials)
        rate = None  # backups per second, measured
        last_print = -np.inf
        while True:
            now = time.perf_counter()
            if progress is not None and now - last_print >= progress_interval:
                progress()
                last_print = now
            if deadline is None and progress is None:
                limit = _UNLIMITED
            else:
                left = None if deadline is None else deadline.remaining()
                window = _SLICE_S if left is None else min(_SLICE_S, left)
                if progress is not None:
                    window = min(window, progress_interval)
                per_s = 2000.0 if rate is None else rate
                limit = self.backups + max(1, int(per_s * max(window, 0.0)))
            nodes, entries = self._headroom()
            done_before, t0 = self.backups, time.perf_counter()
            status = k.run(self.model, self.lower, self.upper, self.tree, self.cnt, self.par,
                           self.scratch, self.path, k.Limits(
                               max_depth=self.max_depth, stall_trials=self.stall_trials,
                               backup_limit=limit, trial_limit=trial_limit,
                               headroom_nodes=nodes, headroom_nnz=entries))
            spent = time.perf_counter() - t0
            if self.backups > done_before and spent > 0:
                measured = (self.backups - done_before) / spent
                rate = measured if rate is None else 0.5 * (rate + measured)
            if status == k.STATUS_PRECISION:
                return "precision"
            if status == k.STATUS_GROW:
                self._grow()
            elif status == k.STATUS_CORNERS:
                for _ in range(max_sweeps):
                    self.corner_sweeps += 1
                    if self._sweep_corners(out_of_time) <= self.par[k.PRECISION] or \
                            out_of_time():
                        break
                self.par[k.STALL_UPPER] = self.root_upper
                self.cnt[k.STALL_SINCE] = self.cnt[k.TRIALS]
                self.cnt[k.LAST_CORNERS] = self.cnt[k.BACKUPS]
                k.maybe_prune(self.lower, self.upper, self.tree, self.cnt, self.par, self.scratch)
            if self.trials >= trial_limit or out_of_time():
                if self.root_upper - self.root_lower <= self.par[k.PRECISION]:
                    return "precision"
                return "timeout"

    def prune(self) -> None:
        """Drop the vectors not maximal at any tree belief."""
        k.prune(self.lower, self.tree, self.cnt, self.par)
