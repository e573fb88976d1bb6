"""The loop of the sparse policy simulator (:func:`uascma.pomdp.evaluation.simulate_sparse`),
written once and compiled by numba.

The functions are plain Python over NumPy arrays; numba compiles the same source
(:func:`uascma.streams.compiled_copies`) and ``compiled=False`` runs it interpreted: the
reference the compiled path is checked against (the same returns to the last bit,
tests/test_evaluation.py).

One episode keeps its belief dense (``belief``, ``(S,)``) with the list of its nonzero states
(``support``), so that a step costs the support's work, not ``S^2``:

- the action is the one of the alpha vector best at the belief, ``argmax_k alpha_k . b``, summed
  over the support from the transposed vectors ``alphas_t`` ``(S, K)`` (the first best on a tie,
  as :meth:`uascma.pomdp.policy.AlphaVectorPolicy.actions`);
- the next state is drawn from ``T[a][s, :]`` and the observation from ``O[a][s', :]`` (CSR rows
  with cumulative probabilities, :func:`uascma.pomdp.online.csr_cumulative`);
- the belief is predicted through the rows ``T[a][s, :]`` of the support (CSR with the
  probabilities, ``t_val``), weighted by ``P(o | s', a)`` from the dense ``obs`` ``(A, S, O)``
  and normalised.

Episodes that share a history share its belief to the last bit, and beliefs that settle
(a localised robot, a repeated listen) come back: the action found at a belief is kept in a
hash table (``memo_keys`` ``(C, 2)``, ``memo_actions`` ``(C,)``, ``C`` a power of two) under two
independent 64-bit hashes of the belief's states and values' bits, so a belief met again costs
its hashing, not ``K`` dot products. A table three-quarters full takes no new entries. The
memo never changes an action (a false match needs both 64-bit hashes to collide).

Each episode draws from its own SplitMix64 stream (``seeds[e]``), so that the episodes can run
in any order and on any number of threads with the same returns.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from uascma import streams
from uascma.pomdp import pomcp_kernel
from uascma.pomdp.pomcp_kernel import Rows, next_uniform, sample_row
from uascma.streams import splitmix64_mix

_SALT = np.uint64(0xD1B54A32D192ED03)


class Model(NamedTuple):
    """The model's arrays: ``T[a][s, :]`` rows ``a S + s`` (cumulative, ``t``; their
    probabilities, ``t_val``), ``O[a][s', :]`` rows ``a S + s'`` (cumulative, ``o``), the dense
    ``obs`` ``(A, S, O)``, ``rewards`` ``(S, A)`` and the discount."""

    t: Rows
    t_val: np.ndarray
    o: Rows
    obs: np.ndarray
    rewards: np.ndarray
    discount: float


class Policy(NamedTuple):
    """The vectors, transposed ``alphas_t`` ``(S, K)``, and their actions ``(K,)``."""

    alphas_t: np.ndarray
    actions: np.ndarray


class Start(NamedTuple):
    """``b0``'s nonzero states ``idx``, their probabilities ``val`` and cumulative ``cum`` (last
    ``inf``)."""

    idx: np.ndarray
    val: np.ndarray
    cum: np.ndarray


class Work(NamedTuple):
    """One thread's work arrays: the dense ``belief`` and ``nxt`` (the prediction) ``(S,)``;
    ``scores`` ``(K,)``; ``support``, ``next_support`` and ``seen`` ``(S,)`` int; the memo
    ``memo_keys`` ``(C, 2)``, ``memo_actions`` ``(C,)`` (``-1``: empty) and ``memo_used`` (one
    element). All zero (``memo_actions`` -1) on entry."""

    belief: np.ndarray
    nxt: np.ndarray
    scores: np.ndarray
    support: np.ndarray
    next_support: np.ndarray
    seen: np.ndarray
    memo_keys: np.ndarray
    memo_actions: np.ndarray
    memo_used: np.ndarray


def best_action(policy, work, n_support):
    """The action of the vector best at the belief (the first best on a tie)."""
    alphas_t = policy.alphas_t
    belief, support, scores = work.belief, work.support, work.scores
    n_k = alphas_t.shape[1]
    for k in range(n_k):
        scores[k] = 0.0
    for i in range(n_support):
        s = support[i]
        w = belief[s]
        for k in range(n_k):
            scores[k] += w * alphas_t[s, k]
    best = 0
    for k in range(1, n_k):
        if scores[k] > scores[best]:
            best = k
    return policy.actions[best]


def memo_action(policy, work, n_support):
    """:func:`best_action`, looked up in (and added to) the memo (the module docstring)."""
    bits = work.belief.view(np.uint64)
    support = work.support
    memo_keys, memo_actions, memo_used = work.memo_keys, work.memo_actions, work.memo_used
    h1 = np.uint64(0)
    h2 = np.uint64(0)
    for i in range(n_support):
        s = support[i]
        x = splitmix64_mix(np.uint64(s) * _SALT + bits[s])
        h1 += x
        h2 += splitmix64_mix(x ^ _SALT)
    mask = memo_actions.shape[0] - 1
    slot = np.int64(h1 & np.uint64(mask))
    while memo_actions[slot] >= 0:
        if memo_keys[slot, 0] == h1 and memo_keys[slot, 1] == h2:
            return memo_actions[slot]
        slot = (slot + 1) & mask
    a = best_action(policy, work, n_support)
    if 4 * (memo_used[0] + 1) <= 3 * memo_actions.shape[0]:
        memo_keys[slot, 0] = h1
        memo_keys[slot, 1] = h2
        memo_actions[slot] = a
        memo_used[0] += 1
    return a


def update(model, work, n_support, a, o):
    """Bayes' rule on the belief: its support's rows predicted, weighted by ``P(o | s', a)``,
    normalised. Returns the new support's size."""
    t_ptr, t_idx = model.t.ptr, model.t.idx
    t_val, obs = model.t_val, model.obs
    belief, nxt = work.belief, work.nxt
    support, next_support, seen = work.support, work.next_support, work.seen
    n_s = belief.shape[0]
    n_next = 0
    for i in range(n_support):
        x = support[i]
        w = belief[x]
        belief[x] = 0.0
        base = a * n_s + x
        for k in range(t_ptr[base], t_ptr[base + 1]):
            y = t_idx[k]
            if seen[y] == 0:
                seen[y] = 1
                next_support[n_next] = y
                n_next += 1
            nxt[y] += w * t_val[k]
    norm = 0.0
    n_new = 0
    for i in range(n_next):
        y = next_support[i]
        seen[y] = 0
        p = nxt[y] * obs[a, y, o]
        nxt[y] = 0.0
        if p > 0.0:
            belief[y] = p
            support[n_new] = y
            n_new += 1
            norm += p
    for i in range(n_new):
        belief[support[i]] /= norm
    return n_new


def episodes(first, last, seeds, model, policy, start, horizon, returns, work):
    """The discounted returns of episodes ``first`` to ``last - 1`` into ``returns`` (episode
    ``e`` draws from the SplitMix64 stream seeded ``seeds[e]``); ``work`` is the thread's
    (:class:`Work`), left as it was given but for the memo."""
    rewards = model.rewards
    n_s = rewards.shape[0]
    belief, support = work.belief, work.support
    rng = seeds[0:1].copy()
    for e in range(first, last):
        rng[0] = seeds[e]
        n_sup = start.idx.shape[0]
        for i in range(n_sup):
            support[i] = start.idx[i]
            belief[start.idx[i]] = start.val[i]
        u = next_uniform(rng)
        j = 0
        while start.cum[j] <= u:
            j += 1
        s = start.idx[j]
        total = 0.0
        weight = 1.0
        for _ in range(horizon):
            a = memo_action(policy, work, n_sup)
            total += weight * rewards[s, a]
            weight *= model.discount
            s = sample_row(model.t.ptr, model.t.idx, model.t.cum, a * n_s + s, next_uniform(rng))
            o = sample_row(model.o.ptr, model.o.idx, model.o.cum, a * n_s + s, next_uniform(rng))
            n_sup = update(model, work, n_sup, a, o)
        returns[e] = total
        for i in range(n_sup):
            belief[support[i]] = 0.0
    return 0


_NAMES = ("best_action", "memo_action", "update", "episodes")


def _compile() -> dict[str, Any]:
    """Compiled copies of the loops, calling the compiled SplitMix64 and row sampler."""
    return streams.compiled_copies(globals(), _NAMES,
                                   pomcp_kernel.callees("next_uniform", "sample_row"))


#: ``{name: compiled function}``
COMPILED = _compile()
#: ``{name: plain-Python function}``, the same loops interpreted (``compiled=False``)
PYTHON = {name: globals()[name] for name in _NAMES}
