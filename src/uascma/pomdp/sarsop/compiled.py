"""The SARSOP loop compiled with numba: trials, backups, sawtooth, belief tree and pruning.

The same algorithm as the NumPy path (:mod:`.sample`, :mod:`.backup`, :mod:`.bounds`,
:mod:`.prune`, :mod:`.tree`), step for step and with the same tie-breaking, so that the two
paths give the same bounds on the same model (tested). Everything lives in flat arrays that
Python allocates and grows; the kernels only read and write them, and stop to ask for more
room (:data:`STATUS_GROW`) rather than allocate. Time is not read inside the kernels: the
driver gives each call a budget of backups and converts it from the measured rate.

Layout (``S`` states, ``A`` actions, ``O`` observations):

- model: ``T[a]`` rows as one CSR over ``a * S + s`` (``t_ptr``, ``t_idx``, ``t_val``),
  ``obs`` ``(A, S, O)``, ``rewards`` ``(S, A)``, ``upper_vectors`` ``(A', S)`` (FIB);
- lower bound: ``alpha`` ``(K, S)``, ``alpha_action`` ``(K,)``, the transposed copy
  ``alpha_t`` ``(S, K)`` (scoring all vectors at a sparse belief is then a contiguous loop),
  a ``(K,)`` buffer of scores and the vectors' ids ``alpha_id`` ``(K,)`` (ascending); then
  the plan log (:class:`.bounds.AlphaVectorSet`): every vector added, kept until no kept
  vector's plan reaches it, as ``log_alpha`` ``(L, S)``, ``log_action``, ``log_id`` ``(L,)``
  (ascending) and ``log_succ`` ``(L, O)`` (the successors' ids);
- upper bound: ``corners`` ``(S,)`` and the sawtooth points as a CSR (``p_ptr``, ``p_idx``,
  ``p_val``, support sorted by decreasing probability) with ``p_value``, ``p_delta``
  ``= v_i - c . b_i`` and the support bitmasks ``p_mask`` ``(P, ceil(S / 64))``; points with
  the same support form a group (``g_mask``, linked list ``g_head``/``g_tail``/``p_next``,
  hash table ``g_table``), so a query tests a support once per group, not once per point
  (a few distinct supports carry thousands of points on the CMA model);
- tree: node beliefs as a CSR (support ascending), per-node bounds and cached backup results,
  children ``(N, A, O)``, an open-addressing hash table of node indices (rounded beliefs) and
  the successors' witnesses ``(N, A, O)`` (vector ids, as :attr:`.tree.BeliefNode.witnesses`).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

# the NumPy path's window (one number for both engines)
from uascma.pomdp.sarsop.bounds import POINT_PRUNE_WINDOW

_jit = numba.njit(cache=True, nogil=True)

# counters (int64 array ``cnt``)
N_NODES, NODE_NNZ, N_ALPHA, N_POINTS, POINT_NNZ = 0, 1, 2, 3, 4
TRIALS, BACKUPS, LAST_PRUNE, STALL_SINCE, MAX_PATH, N_GROUPS = 5, 6, 7, 8, 9, 10
LAST_CORNERS = 11  # backups at the last corner sweep
LAST_POINT_PRUNE = 12  # sawtooth points left by the last point prune
NEXT_ID = 13  # id of the next alpha vector added (as :attr:`.bounds.AlphaVectorSet.ids`)
N_LOG = 14  # vectors in the plan log
N_COUNTERS = 15

# float parameters (``par``)
GAMMA, SCALE, EPSILON, KAPPA, PRECISION, IMPROVE, PRUNE_GROWTH, STALL_UPPER = range(8)
CORNER_PERIOD = 8  # backups between periodic corner sweeps (<= 0: none)
POINT_PRUNE_GROWTH = 9  # prune dominated points when their number grew by this (< 0: never)
SKIP_ACTIONS = 10  # > 0: no lower-bound backup of actions whose upper Q is below the lower bound
SUCCESSORS = 11  # > 0: a prune also keeps the successors' witnesses
DESCENT = 12  # > 0: a trial also backs up the expanded nodes it passes on its way down
N_PARAMETERS = 13

#: why :func:`run` returned
STATUS_PRECISION, STATUS_BUDGET, STATUS_GROW, STATUS_CORNERS = 0, 1, 2, 3

#: as :data:`.prune._ENTRIES_PER_QUERY`
_ENTRIES_PER_QUERY = 8
#: a backup budget no trial reaches (a trial ends by its own tests, :func:`run`)
_NO_BACKUP_LIMIT = np.iinfo(np.int64).max // 4


#: belief entries agreeing to this many decimals are the same node (as :mod:`.tree`)
_KEY_SCALE = 1e12


@_jit
def _belief_key(x):
    return np.int64(np.rint(x * _KEY_SCALE))


@_jit
def _hash(idx, val, lo, hi):
    h = np.uint64(1469598103934665603)
    prime = np.uint64(1099511628211)
    for k in range(lo, hi):
        h = (h ^ np.uint64(idx[k])) * prime
        h = (h ^ np.uint64(_belief_key(val[k]))) * prime
    return h


@_jit
def _find_node(tree, idx, val, n):
    """Index of the node whose belief has support ``idx[:n]`` and values ``val[:n]``, or -1."""
    n_ptr, n_idx, n_val = tree[0], tree[1], tree[2]
    table = tree[14]
    mask = np.uint64(table.shape[0] - 1)
    slot = np.int64(_hash(idx, val, 0, n) & mask)
    while True:
        node = table[slot]
        if node < 0:
            return -1, slot
        lo, hi = n_ptr[node], n_ptr[node + 1]
        if hi - lo == n:
            same = True
            for k in range(n):
                if n_idx[lo + k] != idx[k] or _belief_key(n_val[lo + k]) != _belief_key(val[k]):
                    same = False
                    break
            if same:
                return node, slot
        slot = (slot + 1) & np.int64(mask)


@_jit
def rehash(tree, n_nodes):
    """Rebuild the hash table of ``tree`` (after it was reallocated)."""
    n_ptr, n_idx, n_val = tree[0], tree[1], tree[2]
    table = tree[14]
    table[:] = -1
    mask = np.uint64(table.shape[0] - 1)
    for node in range(n_nodes):
        lo, hi = n_ptr[node], n_ptr[node + 1]
        slot = np.int64(_hash(n_idx, n_val, lo, hi) & mask)
        while table[slot] >= 0:
            slot = (slot + 1) & np.int64(mask)
        table[slot] = node


@_jit
def add_node(tree, cnt, idx, val, n, lower, upper):
    """Node index of belief ``(idx[:n], val[:n])`` (support ascending), adding it if new.

    Returns -1 when the arrays are full (the caller stops and asks for room).
    """
    node, slot = _find_node(tree, idx, val, n)
    if node >= 0:
        return node
    n_ptr, n_idx, n_val, n_lower, n_upper, n_expanded, n_point = tree[:7]
    n_child = tree[13]
    table = tree[14]
    node = cnt[N_NODES]
    start = cnt[NODE_NNZ]
    if node + 1 >= n_lower.shape[0] or start + n > n_idx.shape[0]:
        return -1
    for k in range(n):
        n_idx[start + k] = idx[k]
        n_val[start + k] = val[k]
    n_ptr[node + 1] = start + n
    n_lower[node] = lower
    n_upper[node] = upper
    n_expanded[node] = 0
    n_point[node] = -1
    n_child[node, :, :] = -1
    tree[15][node, :, :] = -1
    table[slot] = node
    cnt[N_NODES] = node + 1
    cnt[NODE_NNZ] = start + n
    return node


@_jit
def _point_correction(upper, i, dense, best):
    """``min(best, phi_i(q) delta_i)``, stopping as soon as point ``i`` cannot beat ``best``."""
    p_ptr, p_idx, p_val, p_delta = upper[2], upper[3], upper[4], upper[6]
    d = p_delta[i]
    need = best / d  # phi must exceed this for phi * d < best
    ratio = np.inf
    for k in range(p_ptr[i], p_ptr[i + 1]):
        x = dense[p_idx[k]] / p_val[k]
        if x < ratio:
            ratio = x
            if ratio <= need:
                return best
    return ratio * d


@_jit
def _within(masks, row, qmask) -> bool:
    """Whether the support bitmask ``masks[row]`` lies within the query's ``qmask`` (W words):
    a sawtooth point (or group) corrects only queries whose support holds its own."""
    for w in range(qmask.shape[0]):
        if masks[row, w] & ~qmask[w]:
            return False
    return True


@_jit
def _upper_value(upper, cnt, q_idx, q_val, n, dense, qmask, hint=-1):
    """Sawtooth upper bound of the (unnormalised) sparse query ``(q_idx[:n], q_val[:n])``.

    ``dense`` ``(S,)`` must be zero and ``qmask`` ``(W,)`` zero on entry; both are left so.
    ``hint`` is a point likely to give the smallest correction (the query's own belief, when
    it is a point): evaluated first, it lets the others stop early. The result is the same.
    """
    corners, upper_vectors, p_delta = upper[0], upper[1], upper[6]
    corner_value = 0.0
    total = 0.0
    for k in range(n):
        corner_value += q_val[k] * corners[q_idx[k]]
        total += q_val[k]
    envelope = -np.inf
    for j in range(upper_vectors.shape[0]):
        v = 0.0
        for k in range(n):
            v += q_val[k] * upper_vectors[j, q_idx[k]]
        if v > envelope:
            envelope = v
    base = min(corner_value, envelope)
    if cnt[N_POINTS] == 0 or not total > 0.0:
        return base
    g_mask, g_head, p_next = upper[8], upper[9], upper[11]
    one = np.uint64(1)
    for k in range(n):
        s = q_idx[k]
        if q_val[k] > 0.0:
            dense[s] = q_val[k]
            qmask[s >> 6] |= one << np.uint64(s & 63)
    # phi_i(q) <= sum(q) for a normalised b_i, so a point with delta_i * sum(q) >= best cannot
    # improve on best (the factor absorbs the rounding of sum(b_i))
    reach = total * (1.0 + 1e-9)
    p_mask = upper[7]
    best = 0.0
    if hint >= 0 and p_delta[hint] < 0.0 and _within(p_mask, hint, qmask):
        best = _point_correction(upper, hint, dense, best)
    for g in range(cnt[N_GROUPS]):
        if not _within(g_mask, g, qmask):
            continue
        i = g_head[g]
        while i >= 0:
            d = p_delta[i]
            if d < 0.0 and d * reach < best:
                best = _point_correction(upper, i, dense, best)
            i = p_next[i]
    for k in range(n):
        dense[q_idx[k]] = 0.0
    qmask[:] = 0
    return min(base, corner_value + best)


@_jit
def _add_point(upper, cnt, idx, val, lo, hi, value):
    """Append the sawtooth point ``(b, value)``; its index, or -1 when the arrays are full."""
    corners, p_ptr, p_idx, p_val, p_value, p_delta, p_mask = (
        upper[0], upper[2], upper[3], upper[4], upper[5], upper[6], upper[7])
    i = cnt[N_POINTS]
    start = cnt[POINT_NNZ]
    n = hi - lo
    if i + 1 >= p_value.shape[0] or start + n > p_idx.shape[0]:
        return -1
    # largest probabilities first: the ratio test breaks out early
    order = np.argsort(-val[lo:hi], kind="mergesort")
    corner_value = 0.0
    p_mask[i, :] = 0
    one = np.uint64(1)
    for k in range(n):
        s = idx[lo + order[k]]
        p_idx[start + k] = s
        p_val[start + k] = val[lo + order[k]]
        corner_value += corners[s] * val[lo + order[k]]
        p_mask[i, s >> 6] |= one << np.uint64(s & 63)
    p_ptr[i + 1] = start + n
    p_value[i] = value
    p_delta[i] = value - corner_value
    _join_group(upper, cnt, i)
    cnt[N_POINTS] = i + 1
    cnt[POINT_NNZ] = start + n
    return i


@_jit
def _mask_hash(mask):
    h = np.uint64(1469598103934665603)
    prime = np.uint64(1099511628211)
    for w in range(mask.shape[0]):
        h = (h ^ mask[w]) * prime
    return h


@_jit
def _join_group(upper, cnt, i):
    """Append point ``i`` to the group of points with its support (created if new)."""
    p_mask, g_mask, g_head, g_tail, p_next, g_table = (
        upper[7], upper[8], upper[9], upper[10], upper[11], upper[12])
    p_next[i] = -1
    table_mask = np.uint64(g_table.shape[0] - 1)
    slot = np.int64(_mask_hash(p_mask[i]) & table_mask)
    n_words = p_mask.shape[1]
    while True:
        g = g_table[slot]
        if g < 0:
            g = cnt[N_GROUPS]
            g_mask[g, :] = p_mask[i, :]
            g_head[g] = i
            g_tail[g] = i
            g_table[slot] = g
            cnt[N_GROUPS] = g + 1
            return
        same = True
        for w in range(n_words):
            if g_mask[g, w] != p_mask[i, w]:
                same = False
                break
        if same:
            p_next[g_tail[g]] = i
            g_tail[g] = i
            return
        slot = (slot + 1) & np.int64(table_mask)


@_jit
def regroup(upper, cnt):
    """Rebuild the support groups of all points (after the arrays were reallocated)."""
    upper[12][:] = -1
    cnt[N_GROUPS] = 0
    for i in range(cnt[N_POINTS]):
        _join_group(upper, cnt, i)


@_jit
def lower_corners(upper, cnt, new_corners):
    """Corners become ``min(old, new_corners)``; every point's ``delta`` is recomputed."""
    corners, p_ptr, p_idx, p_val, p_value, p_delta = (
        upper[0], upper[2], upper[3], upper[4], upper[5], upper[6])
    improved = 0
    for s in range(corners.shape[0]):
        if new_corners[s] < corners[s]:
            corners[s] = new_corners[s]
            improved += 1
    if improved == 0:
        return 0
    for i in range(cnt[N_POINTS]):
        c = 0.0
        for k in range(p_ptr[i], p_ptr[i + 1]):
            c += corners[p_idx[k]] * p_val[k]
        p_delta[i] = p_value[i] - c
    return improved


@_jit
def _add_alpha(lower, cnt, vector, action, successors):
    """Add ``vector`` (of ``action``, then the plans of the vectors ``successors``, by id)
    unless one dominates it pointwise, dropping those it dominates (order kept); an added
    vector also goes to the plan log.

    Returns 1 if added, 0 if dominated, -1 when the arrays are full.
    """
    alpha, alpha_action, alpha_t = lower[0], lower[1], lower[2]
    size = cnt[N_ALPHA]
    n_s = vector.shape[0]
    for k in range(size):
        dominates = True
        for s in range(n_s):
            if alpha[k, s] < vector[s]:
                dominates = False
                break
        if dominates:
            return 0
    kept = 0
    for k in range(size):
        dominated = True
        for s in range(n_s):
            if alpha[k, s] > vector[s]:
                dominated = False
                break
        if not dominated:
            kept = _keep_vector(lower, k, kept)
    _compact_transposed(lower, kept, size)
    if kept >= alpha.shape[0] or cnt[N_LOG] >= lower[5].shape[0]:
        cnt[N_ALPHA] = kept
        return -1
    alpha[kept, :] = vector
    alpha_t[:, kept] = vector
    alpha_action[kept] = action
    lower[4][kept] = cnt[NEXT_ID]
    row = cnt[N_LOG]
    lower[5][row, :] = vector
    lower[6][row] = action
    lower[7][row] = cnt[NEXT_ID]
    lower[8][row, :] = successors
    cnt[N_LOG] += 1
    cnt[NEXT_ID] += 1
    cnt[N_ALPHA] = kept + 1
    return 1


@_jit
def _keep_vector(lower, k, kept):
    """Keep vector ``k`` as the ``kept``-th (``kept <= k``) in ``alpha``, ``alpha_action`` and
    ``alpha_id`` while they are compacted in order; the number kept with it."""
    alpha, alpha_action, alpha_id = lower[0], lower[1], lower[4]
    if kept != k:
        alpha[kept, :] = alpha[k, :]
        alpha_action[kept] = alpha_action[k]
        alpha_id[kept] = alpha_id[k]
    return kept + 1


@_jit
def _compact_transposed(lower, kept, size):
    """Rebuild the first ``kept`` columns of ``alpha_t`` from the rows of ``alpha`` after
    :func:`_keep_vector` kept ``kept`` of ``size`` vectors (nothing to do when it kept all)."""
    if kept == size:
        return
    alpha, alpha_t = lower[0], lower[2]
    for k in range(kept):
        for s in range(alpha.shape[1]):
            alpha_t[s, k] = alpha[k, s]


@_jit
def _scores(lower, cnt, idx, val, lo, hi):
    """``alpha_k . q`` for every vector into ``lower[3]``, ``q`` the sparse ``idx/val[lo:hi]``.

    Runs over the transposed copy so the inner loop over vectors is contiguous; the sum over
    the support is in the same order as a per-vector dot product.
    """
    alpha_t, scores = lower[2], lower[3]
    size = cnt[N_ALPHA]
    scores[:size] = 0.0
    for j in range(lo, hi):
        w = val[j]
        row = alpha_t[idx[j]]
        for k in range(size):
            scores[k] += row[k] * w


@_jit
def _first_best(values, n, tie):
    """Index of the first of ``values[:n]`` within ``tie`` of their maximum (as
    :func:`.backup.first_best`)."""
    top = values[0]
    for i in range(1, n):
        if values[i] > top:
            top = values[i]
    for i in range(n):
        if values[i] >= top - tie:
            return i
    return 0


@_jit
def _lower_value(lower, cnt, idx, val, lo, hi, tie):
    """``max_k alpha_k . b`` at the sparse belief ``idx/val[lo:hi]``, the first vector within
    ``tie`` of it, and that vector's value."""
    _scores(lower, cnt, idx, val, lo, hi)
    scores = lower[3]
    size = cnt[N_ALPHA]
    top = scores[0]
    for k in range(1, size):
        if scores[k] > top:
            top = scores[k]
    arg = _first_best(scores, size, tie)
    return top, arg, scores[arg]


@_jit
def _predict(model, tree, node, scratch):
    """Scatter ``sum_s b(s) T[a][s, :]`` into ``pred`` for every action; records the support."""
    pred, touched, n_touched, mark = scratch[0], scratch[1], scratch[2], scratch[3]
    for a in range(pred.shape[0]):
        n_touched[a] = _predict_action(model, tree, node, a, pred, mark, touched[a])


@_jit
def _predict_action(model, tree, node, a, pred, mark, support):
    """Scatter ``sum_s b(s) T[a][s, :]`` into ``pred[a]``, ``b`` the belief of ``node``; the
    states it reaches first (unmarked in ``mark[a]``) are marked and listed in ``support``, in
    the order reached; returns how many."""
    t_ptr, t_idx, t_val = model[0], model[1], model[2]
    n_ptr, n_idx, n_val = tree[0], tree[1], tree[2]
    n_s = pred.shape[1]
    count = 0
    for k in range(n_ptr[node], n_ptr[node + 1]):
        row = a * n_s + n_idx[k]
        p = n_val[k]
        for j in range(t_ptr[row], t_ptr[row + 1]):
            sp = t_idx[j]
            if mark[a, sp] == 0:
                mark[a, sp] = 1
                support[count] = sp
                count += 1
            pred[a, sp] += p * t_val[j]
    return count


@_jit
def _clear_prediction(scratch):
    pred, touched, n_touched, mark = scratch[0], scratch[1], scratch[2], scratch[3]
    for a in range(pred.shape[0]):
        for k in range(n_touched[a]):
            sp = touched[a, k]
            pred[a, sp] = 0.0
            mark[a, sp] = 0
        n_touched[a] = 0


@_jit
def _joint(model, scratch, a, o, q_idx, q_val):
    """``P(s', o | b, a)`` at the predicted states where it is positive; count and sum."""
    obs = model[3]
    pred, touched, n_touched = scratch[0], scratch[1], scratch[2]
    n = 0
    total = 0.0
    for k in range(n_touched[a]):
        sp = touched[a, k]
        v = pred[a, sp] * obs[a, sp, o]
        if v > 0.0:
            q_idx[n] = sp
            q_val[n] = v
            total += v
            n += 1
    return n, total


@_jit
def backup(model, lower, upper, tree, cnt, par, scratch, node):
    """Back up ``node``'s lower and upper bound (as :func:`.backup.backup`); False when full."""
    t_ptr, t_idx, t_val, obs, rewards = model[0], model[1], model[2], model[3], model[4]
    alpha, alpha_id = lower[0], lower[4]
    n_wit = tree[15]
    p_value, p_delta = upper[5], upper[6]
    (n_ptr, n_idx, n_val, n_lower, n_upper, n_expanded, n_point, n_rew, n_prob, n_cl, n_cu,
     n_ql, n_qu, n_child) = tree[:14]
    q_idx, q_val, dense, qmask, best_k, future, vector = (
        scratch[4], scratch[5], scratch[6], scratch[7], scratch[8], scratch[9], scratch[10])
    gamma, scale, tol = par[GAMMA], par[SCALE], par[IMPROVE]
    tie = tol * scale
    n_s, n_a = rewards.shape
    n_o = obs.shape[2]
    lo, hi = n_ptr[node], n_ptr[node + 1]
    if cnt[N_ALPHA] + 1 >= alpha.shape[0] or cnt[N_LOG] + 1 >= lower[5].shape[0] or \
            cnt[N_POINTS] + 1 >= p_value.shape[0] or \
            cnt[POINT_NNZ] + (hi - lo) > upper[3].shape[0]:
        return False
    _predict(model, tree, node, scratch)
    # actions already ruled out by an earlier upper bound (as :func:`.backup.stale_actions`)
    stale = np.zeros(n_a, dtype=np.bool_)
    if par[SKIP_ACTIONS] > 0.0 and n_expanded[node] != 0:
        n_stale = 0
        for a in range(n_a):
            stale[a] = n_qu[node, a] < n_lower[node] - tie
            n_stale += stale[a]
        if n_stale == n_a:
            stale[:] = False
    top_upper = -np.inf
    for a in range(n_a):
        if stale[a]:
            top_upper = max(top_upper, n_qu[node, a])
            continue
        r = 0.0
        for k in range(lo, hi):
            r += n_val[k] * rewards[n_idx[k], a]
        n_rew[node, a] = r
        child_upper_sum = 0.0
        for o in range(n_o):
            n, total = _joint(model, scratch, a, o, q_idx, q_val)
            n_prob[node, a, o] = total
            cu = 0.0
            if n > 0:
                child = n_child[node, a, o]
                hint = n_point[child] if child >= 0 else -1
                cu = _upper_value(upper, cnt, q_idx, q_val, n, dense, qmask, hint)
            n_cu[node, a, o] = cu
            child_upper_sum += cu
        n_qu[node, a] = r + gamma * child_upper_sum
        top_upper = max(top_upper, n_qu[node, a])
    for a in range(n_a):
        if stale[a] or (par[SKIP_ACTIONS] > 0.0 and n_qu[node, a] < n_lower[node] - tie
                        and n_qu[node, a] < top_upper - tie):
            # suboptimal here (as :func:`.backup.skipped_actions`): no lower-bound backup
            n_ql[node, a] = -np.inf
            for o in range(n_o):
                n_cl[node, a, o] = -np.inf
                best_k[a, o] = 0
                n_wit[node, a, o] = -1
            continue
        child_lower_sum = 0.0
        for o in range(n_o):
            n, total = _joint(model, scratch, a, o, q_idx, q_val)
            best, arg = 0.0, 0
            n_wit[node, a, o] = -1
            if n > 0:
                _, arg, best = _lower_value(lower, cnt, q_idx, q_val, 0, n, tie)
                n_wit[node, a, o] = alpha_id[arg]
            best_k[a, o] = arg
            n_cl[node, a, o] = best
            child_lower_sum += best
        n_ql[node, a] = n_rew[node, a] + gamma * child_lower_sum
    _clear_prediction(scratch)

    a_best = _first_best(n_ql[node], n_a, tie)
    for a in range(n_a):
        if a != a_best:  # the witnesses of the best action's successors only
            for o in range(n_o):
                n_wit[node, a, o] = -1
    if n_ql[node, a_best] > n_lower[node] + tol * scale or n_expanded[node] == 0:
        here = -1
        for o in range(n_o):
            if not n_prob[node, a_best, o] > 0.0:
                # impossible observation: any vector keeps the bound valid; take the one best
                # at the belief itself so the new vector stays good nearby
                if here < 0:
                    here = _lower_value(lower, cnt, n_idx, n_val, lo, hi, tie)[1]
                best_k[a_best, o] = here
        for sp in range(n_s):
            f = 0.0
            for o in range(n_o):
                f += obs[a_best, sp, o] * alpha[best_k[a_best, o], sp]
            future[sp] = f
        for s in range(n_s):
            row = a_best * n_s + s
            v = 0.0
            for j in range(t_ptr[row], t_ptr[row + 1]):
                v += t_val[j] * future[t_idx[j]]
            vector[s] = rewards[s, a_best] + gamma * v
        successors = scratch[12]
        for o in range(n_o):
            successors[o] = alpha_id[best_k[a_best, o]]
        if _add_alpha(lower, cnt, vector, a_best, successors) < 0:
            return False
        n_lower[node] = max(n_lower[node], n_ql[node, a_best])

    new_upper = n_qu[node, 0]
    for a in range(1, n_a):
        new_upper = max(new_upper, n_qu[node, a])
    if new_upper < n_upper[node]:
        n_upper[node] = new_upper
    n_upper[node] = max(n_upper[node], n_lower[node])  # round-off must not cross the bounds
    point = n_point[node]
    if point >= 0:
        value = n_upper[node]
        if value < p_value[point]:
            p_delta[point] += value - p_value[point]
            p_value[point] = value
    elif n_upper[node] < _upper_value(upper, cnt, n_idx[lo:hi], n_val[lo:hi], hi - lo, dense,
                                      qmask, -1) - tol * scale:
        n_point[node] = _add_point(upper, cnt, n_idx, n_val, lo, hi, n_upper[node])
    n_expanded[node] = 1
    cnt[BACKUPS] += 1
    return True


@_jit
def _refresh(lower, upper, tree, cnt, scratch, node):
    n_ptr, n_idx, n_val, n_lower, n_upper = tree[0], tree[1], tree[2], tree[3], tree[4]
    lo, hi = n_ptr[node], n_ptr[node + 1]
    n_lower[node] = max(n_lower[node], _lower_value(lower, cnt, n_idx, n_val, lo, hi, 0.0)[0])
    u = _upper_value(upper, cnt, n_idx[lo:hi], n_val[lo:hi], hi - lo, scratch[6], scratch[7],
                     tree[6][node])
    n_upper[node] = max(min(n_upper[node], u), n_lower[node])


@_jit
def _child(model, tree, cnt, scratch, node, a, o, lower_bound, upper_bound):
    """Node index of ``b_ao`` (added with the given bounds); -1 when the arrays are full."""
    obs = model[3]
    pred, mark = scratch[0], scratch[3]
    q_idx, q_val = scratch[4], scratch[5]
    count = _predict_action(model, tree, node, a, pred, mark, q_idx)
    support = np.sort(q_idx[:count])
    n = 0
    total = 0.0
    for k in range(count):
        sp = support[k]
        v = pred[a, sp] * obs[a, sp, o]
        pred[a, sp] = 0.0
        mark[a, sp] = 0
        if v > 0.0:
            q_idx[n] = sp
            q_val[n] = v
            total += v
            n += 1
    # entries that underflow to zero after normalising leave the support, as in the NumPy path
    m = 0
    for k in range(n):
        v = q_val[k] / total
        if v > 0.0:
            q_idx[m] = q_idx[k]
            q_val[m] = v
            m += 1
    return add_node(tree, cnt, q_idx, q_val, m, lower_bound, upper_bound)


@_jit
def _trial(model, lower, upper, tree, cnt, par, scratch, path, epsilon, max_depth,
           backup_limit):
    """One trial from the root (as :func:`.sample.sample_trial`); path length, or -1 if full."""
    n_lower, n_upper, n_expanded = tree[3], tree[4], tree[5]
    n_rew, n_prob, n_cl, n_cu, n_ql, n_qu, n_child = tree[7:14]
    gamma, kappa = par[GAMMA], par[KAPPA]
    tie = par[IMPROVE] * par[SCALE]
    n_a, n_o = n_prob.shape[1], n_prob.shape[2]
    target_low = n_lower[0]
    target_high = n_lower[0] + epsilon
    length = 0
    index, depth = 0, 0
    while depth <= max_depth and cnt[BACKUPS] < backup_limit:
        if n_expanded[index] == 0 or (depth > 0 and par[DESCENT] > 0.0):
            if not backup(model, lower, upper, tree, cnt, par, scratch, index):
                return -1
        elif depth > 0:
            _refresh(lower, upper, tree, cnt, scratch, index)
        excess = epsilon * gamma ** (-depth)
        if n_upper[index] - n_lower[index] <= kappa * excess:
            break
        if depth > 0 and n_upper[index] <= target_low and \
                n_upper[index] <= max(target_high, n_lower[index] + excess):
            break
        path[length] = index
        length += 1
        a = _first_best(n_qu[index], n_a, tie)
        best_q_lower = n_ql[index, 0]
        for b in range(1, n_a):
            best_q_lower = max(best_q_lower, n_ql[index, b])
        target_low = max(target_low, best_q_lower)
        target_high = max(target_high, best_q_lower + excess)
        gaps = scratch[11]
        possible = False
        for b in range(n_o):
            p = n_prob[index, a, b]
            gaps[b] = -np.inf
            if p > 0.0:
                gaps[b] = n_cu[index, a, b] - n_cl[index, a, b] - p * excess * (1.0 / gamma)
                possible = True
        if not possible:
            break
        o = _first_best(gaps, n_o, tie)
        p_o = n_prob[index, a, o]
        sum_low = 0.0
        sum_high = 0.0
        for b in range(n_o):
            sum_low += n_cl[index, a, b]
            sum_high += n_cu[index, a, b]
        others_low = sum_low - n_cl[index, a, o]
        others_high = sum_high - n_cu[index, a, o]
        target_low = ((target_low - n_rew[index, a]) / gamma - others_low) / p_o
        target_high = ((target_high - n_rew[index, a]) / gamma - others_high) / p_o
        child = n_child[index, a, o]
        if child < 0:
            child = _child(model, tree, cnt, scratch, index, a, o, n_cl[index, a, o] / p_o,
                           n_cu[index, a, o] / p_o)
            if child < 0:
                return -1
            n_child[index, a, o] = child
        index = child
        depth += 1
    return length


@_jit
def prune(lower, tree, cnt, par):
    """Keep only the vectors maximal at some tree belief, and with ``par[SUCCESSORS]`` those
    found best at a successor by its node's last backup (as
    :func:`.prune.prune_alpha_vectors`)."""
    n_ptr, n_idx, n_val = tree[0], tree[1], tree[2]
    n_wit = tree[15]
    size = cnt[N_ALPHA]
    ids = lower[4][:size]
    witness = np.zeros(size, dtype=np.bool_)
    tie = par[IMPROVE] * par[SCALE]
    for node in range(cnt[N_NODES]):
        arg = _lower_value(lower, cnt, n_idx, n_val, n_ptr[node], n_ptr[node + 1], tie)[1]
        witness[arg] = True
        if par[SUCCESSORS] <= 0.0:
            continue
        for a in range(n_wit.shape[1]):
            for o in range(n_wit.shape[2]):
                wanted = n_wit[node, a, o]
                if wanted >= 0:
                    k = np.searchsorted(ids, wanted)  # ids ascending
                    if k < size and ids[k] == wanted:
                        witness[k] = True
    kept = 0
    for k in range(size):
        if witness[k]:
            kept = _keep_vector(lower, k, kept)
    _compact_transposed(lower, kept, size)
    cnt[N_ALPHA] = kept
    return size - kept


@_jit
def plan_closure(ids, successors, roots):
    """Whether each row of ``ids`` (ascending) is reached from the vectors ``roots`` through
    ``successors`` (as :func:`.bounds.plan_closure`: one pass from the largest id down)."""
    n = ids.shape[0]
    marked = np.zeros(n, dtype=np.bool_)
    for r in range(roots.shape[0]):
        marked[np.searchsorted(ids, roots[r])] = True
    for row in range(n - 1, -1, -1):
        if marked[row]:
            for o in range(successors.shape[1]):
                wanted = successors[row, o]
                if wanted >= 0:
                    marked[np.searchsorted(ids, wanted)] = True
    return marked


@_jit
def corner_chunk(model, upper, cnt, par, scratch, lo, hi, out):
    """``max_a R(s, a) + gamma sum_o U(T[a][s, :] O[a][:, o])`` into ``out[s - lo]``."""
    t_ptr, t_idx, t_val, obs, rewards = model[0], model[1], model[2], model[3], model[4]
    q_idx, q_val, dense, qmask = scratch[4], scratch[5], scratch[6], scratch[7]
    gamma = par[GAMMA]
    n_s, n_a = rewards.shape
    n_o = obs.shape[2]
    for s in range(lo, hi):
        best = -np.inf
        for a in range(n_a):
            row = a * n_s + s
            future = 0.0
            for o in range(n_o):
                n = 0
                for j in range(t_ptr[row], t_ptr[row + 1]):
                    v = t_val[j] * obs[a, t_idx[j], o]
                    if v > 0.0:
                        q_idx[n] = t_idx[j]
                        q_val[n] = v
                        n += 1
                if n > 0:
                    future += _upper_value(upper, cnt, q_idx, q_val, n, dense, qmask)
            best = max(best, rewards[s, a] + gamma * future)
        out[s - lo] = best


class Limits(NamedTuple):
    """The limits of one :func:`run` call (its docstring): the trials' depth, the trials
    without progress before a corner sweep (``-1``: never), the counters' ``BACKUPS`` and
    ``TRIALS`` to stop at, and the free node and non-zero slots to keep."""

    max_depth: int
    stall_trials: int
    backup_limit: int
    trial_limit: int
    headroom_nodes: int
    headroom_nnz: int


@_jit
def run(model, lower, upper, tree, cnt, par, scratch, path, limits):
    """Trials until the root gap reaches the precision or a limit (``limits`` a
    :class:`Limits`); returns a ``STATUS_*``.

    ``backup_limit`` and ``trial_limit`` are absolute values of the counters, checked between
    trials (a trial is never cut short, so the slices a caller asks for leave the result
    unchanged; a slice may end up to one trial's backups past ``backup_limit``); the loop also
    stops before a trial when fewer than ``headroom_*`` free slots remain (``STATUS_GROW``),
    and when the corners are due a sweep (``STATUS_CORNERS``, done by the caller).
    """
    max_depth, stall_trials, backup_limit, trial_limit, headroom_nodes, headroom_nnz = limits
    n_lower, n_upper = tree[3], tree[4]
    alpha = lower[0]
    p_value, p_idx = upper[5], upper[3]
    n_idx = tree[1]
    while True:
        if n_upper[0] - n_lower[0] <= par[PRECISION]:
            return STATUS_PRECISION
        if cnt[BACKUPS] >= backup_limit or cnt[TRIALS] >= trial_limit:
            return STATUS_BUDGET
        if cnt[N_NODES] + headroom_nodes >= n_lower.shape[0] or \
                cnt[NODE_NNZ] + headroom_nnz > n_idx.shape[0] or \
                cnt[N_ALPHA] + headroom_nodes >= alpha.shape[0] or \
                cnt[N_LOG] + headroom_nodes >= lower[5].shape[0] or \
                cnt[N_POINTS] + headroom_nodes >= p_value.shape[0] or \
                cnt[POINT_NNZ] + headroom_nnz > p_idx.shape[0]:
            return STATUS_GROW
        target = par[EPSILON] * (n_upper[0] - n_lower[0])
        # a trial always runs to its end: the budget is checked between trials only, so that
        # where the caller cuts the search into slices (by a measured backup rate, which
        # depends on the machine and its load) never changes the result
        length = _trial(model, lower, upper, tree, cnt, par, scratch, path, target, max_depth,
                        _NO_BACKUP_LIMIT)
        if length < 0:
            return STATUS_GROW
        cnt[MAX_PATH] = max(cnt[MAX_PATH], length)
        for k in range(length - 1, -1, -1):
            if not backup(model, lower, upper, tree, cnt, par, scratch, path[k]):
                return STATUS_GROW
        cnt[TRIALS] += 1
        corners_due = False
        if n_upper[0] < par[STALL_UPPER] - 1e-3 * par[PRECISION]:
            par[STALL_UPPER] = n_upper[0]
            cnt[STALL_SINCE] = cnt[TRIALS]
        elif stall_trials >= 0 and cnt[TRIALS] - cnt[STALL_SINCE] >= stall_trials:
            corners_due = True
        if par[CORNER_PERIOD] > 0.0 and cnt[BACKUPS] - cnt[LAST_CORNERS] >= par[CORNER_PERIOD]:
            corners_due = True  # the periodic sweep (as the NumPy path)
        if corners_due:
            return STATUS_CORNERS  # the caller sweeps, then calls maybe_prune
        maybe_prune(lower, upper, tree, cnt, par, scratch)


@_jit
def maybe_prune(lower, upper, tree, cnt, par, scratch):
    """Prune the vectors when due (as :func:`.prune.prune_due`), then the sawtooth points
    (as :func:`.prune.points_due`)."""
    size, last = cnt[N_ALPHA], cnt[LAST_PRUNE]
    surplus = size - last
    pairs = tree[8].shape[1] * tree[8].shape[2]
    if size > (1.0 + par[PRUNE_GROWTH]) * last and \
            surplus * surplus * pairs * _ENTRIES_PER_QUERY >= cnt[NODE_NNZ] * size:
        prune(lower, tree, cnt, par)
        cnt[LAST_PRUNE] = cnt[N_ALPHA]
    if par[POINT_PRUNE_GROWTH] >= 0.0 and \
            cnt[N_POINTS] > (1.0 + par[POINT_PRUNE_GROWTH]) * cnt[LAST_POINT_PRUNE]:
        prune_points(upper, tree, cnt, par, scratch)
        cnt[LAST_POINT_PRUNE] = cnt[N_POINTS]


@_jit
def _dominated(upper, cnt, i, dense, qmask, margin):
    """Whether one of the :data:`POINT_PRUNE_WINDOW` newest points has a correction at ``b_i``
    below ``delta_i - margin`` (as :meth:`.bounds.SawtoothUpperBound.prune_dominated`)."""
    p_ptr, p_idx, p_val, p_delta, p_mask = upper[2], upper[3], upper[4], upper[6], upper[7]
    one = np.uint64(1)
    total = 0.0
    for k in range(p_ptr[i], p_ptr[i + 1]):
        s = p_idx[k]
        dense[s] = p_val[k]
        qmask[s >> 6] |= one << np.uint64(s & 63)
        total += p_val[k]
    reach = total * (1.0 + 1e-9)
    target = p_delta[i] - margin
    best = target
    n = cnt[N_POINTS]
    for j in range(max(0, n - POINT_PRUNE_WINDOW), n):
        d = p_delta[j]
        if j == i or not d < 0.0 or not d * reach < best:
            continue
        if _within(p_mask, j, qmask):
            best = _point_correction(upper, j, dense, best)
            if best < target:
                break
    for k in range(p_ptr[i], p_ptr[i + 1]):
        dense[p_idx[k]] = 0.0
    qmask[:] = 0
    return best < target


@_jit
def prune_points(upper, tree, cnt, par, scratch):
    """Drop the sawtooth points that cannot lower the bound anywhere (as
    :meth:`.bounds.SawtoothUpperBound.prune_dominated`); returns how many.

    A point with ``delta_i >= 0`` never corrects. A point whose ``delta_i`` another point's
    correction at ``b_i`` undercuts is undercut by it at every belief, since
    ``phi_j(b) >= phi_i(b) phi_j(b_i)``: the bound is the same function without it.
    ``n_point`` of the nodes whose point went is set to -1.
    """
    p_ptr, p_idx, p_val, p_value, p_delta, p_mask = (
        upper[2], upper[3], upper[4], upper[5], upper[6], upper[7])
    n_point = tree[6]
    dense, qmask = scratch[6], scratch[7]
    margin = par[IMPROVE] * par[SCALE]
    n = cnt[N_POINTS]
    keep = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        keep[i] = p_delta[i] < 0.0 and not _dominated(upper, cnt, i, dense, qmask, margin)
    new_index = np.full(n, -1, dtype=np.int64)
    kept = 0
    nnz = 0
    for i in range(n):
        if not keep[i]:
            continue
        lo, hi = p_ptr[i], p_ptr[i + 1]
        for k in range(lo, hi):
            p_idx[nnz + k - lo] = p_idx[k]
            p_val[nnz + k - lo] = p_val[k]
        nnz += hi - lo
        p_ptr[kept + 1] = nnz
        p_value[kept] = p_value[i]
        p_delta[kept] = p_delta[i]
        p_mask[kept, :] = p_mask[i, :]
        new_index[i] = kept
        kept += 1
    if kept == n:
        return 0
    cnt[N_POINTS] = kept
    cnt[POINT_NNZ] = nnz
    regroup(upper, cnt)
    for node in range(cnt[N_NODES]):
        if n_point[node] >= 0:
            n_point[node] = new_index[n_point[node]]
    return n - kept


@_jit
def upper_at(upper, cnt, idx, val, scratch):
    """Sawtooth value at the dense-free sparse belief ``(idx, val)``."""
    return _upper_value(upper, cnt, idx, val, idx.shape[0], scratch[6], scratch[7])


@_jit
def _fib_weights(t_ptr, t_idx, t_val, obs):
    """The non-zero ``T[a][s, s'] O[a][s', o]`` of each row ``a * S + s`` (row pointers,
    ``s'``, ``o``, weight; ``s'`` as stored in ``T``, then ``o`` ascending) and the observations
    each row reaches (pointers, ``o`` ascending): :func:`fib_vectors`'s sweep, precomputed."""
    n_a, n_s, n_o = obs.shape
    n_rows = n_a * n_s
    count = 0
    for a in range(n_a):
        for s in range(n_s):
            row = a * n_s + s
            for j in range(t_ptr[row], t_ptr[row + 1]):
                for o in range(n_o):
                    if t_val[j] * obs[a, t_idx[j], o] != 0.0:
                        count += 1
    f_ptr = np.zeros(n_rows + 1, np.int64)
    f_sp = np.empty(count, np.int64)
    f_o = np.empty(count, np.int64)
    f_w = np.empty(count)
    o_ptr = np.zeros(n_rows + 1, np.int64)
    o_list = np.empty(n_rows * n_o, np.int64)
    seen = np.zeros(n_o, dtype=np.bool_)
    k = 0
    m = 0
    for a in range(n_a):
        for s in range(n_s):
            row = a * n_s + s
            for j in range(t_ptr[row], t_ptr[row + 1]):
                sp = t_idx[j]
                for o in range(n_o):
                    w = t_val[j] * obs[a, sp, o]
                    if w != 0.0:
                        f_sp[k] = sp
                        f_o[k] = o
                        f_w[k] = w
                        seen[o] = True
                        k += 1
            f_ptr[row + 1] = k
            for o in range(n_o):
                if seen[o]:
                    o_list[m] = o
                    m += 1
                    seen[o] = False
            o_ptr[row + 1] = m
    return f_ptr, f_sp, f_o, f_w, o_ptr, o_list[:m]


@_jit
def fib_vectors(t_ptr, t_idx, t_val, obs, rewards, gamma, tolerance, max_sweeps):
    """QMDP then FIB value iteration (as :func:`uascma.pomdp.fib.fib_vectors`); ``(A, S)``.

    ``max_sweeps < 0`` means no cap. Same stopping rule and margins as the NumPy version.
    """
    n_s, n_a = rewards.shape
    n_o = obs.shape[2]
    value = np.empty(n_s)
    for s in range(n_s):
        value[s] = rewards[s].max()
    q = np.empty((n_a, n_s))
    while True:
        for a in range(n_a):
            for s in range(n_s):
                row = a * n_s + s
                v = 0.0
                for j in range(t_ptr[row], t_ptr[row + 1]):
                    v += t_val[j] * value[t_idx[j]]
                q[a, s] = rewards[s, a] + gamma * v
        residual = 0.0
        for s in range(n_s):
            nv = q[0, s]
            for a in range(1, n_a):
                nv = max(nv, q[a, s])
            residual = max(residual, abs(nv - value[s]))
            value[s] = nv
        margin = gamma * residual / (1.0 - gamma)
        if margin <= tolerance:
            break
    qmdp = q + margin
    q = qmdp.copy()
    new_q = np.empty_like(q)
    sweeps = 0
    # the weights T[a][s, s'] O[a][s', o] that are not zero, listed once per row (a, s) in
    # the order the sweep adds them (s' as stored, then o), with the observations they reach;
    # q is kept as (S, A) so that the innermost loop over the actions is contiguous. The sums
    # are the ones the plain loop over T and O does, term by term and in the same order.
    f_ptr, f_sp, f_o, f_w, o_ptr, o_list = _fib_weights(t_ptr, t_idx, t_val, obs)
    inner = np.zeros((n_o, n_a))
    q_t = np.ascontiguousarray(q.T)
    while True:
        for a in range(n_a):
            for s in range(n_s):
                row = a * n_s + s
                for k in range(f_ptr[row], f_ptr[row + 1]):
                    w = f_w[k]
                    o = f_o[k]
                    sp = f_sp[k]
                    for b in range(n_a):
                        inner[o, b] += w * q_t[sp, b]
                total = 0.0
                for m in range(o_ptr[row], o_ptr[row + 1]):
                    o = o_list[m]
                    total += inner[o].max()
                    inner[o, :] = 0.0
                new_q[a, s] = rewards[s, a] + gamma * total
        residual = 0.0
        for a in range(n_a):
            for s in range(n_s):
                residual = max(residual, abs(new_q[a, s] - q_t[s, a]))
                q_t[s, a] = new_q[a, s]
        sweeps += 1
        margin = gamma * residual / (1.0 - gamma)
        if margin <= tolerance or (max_sweeps >= 0 and sweeps >= max_sweeps):
            break
    q[:, :] = q_t.T
    return np.minimum(q + margin, qmdp)
