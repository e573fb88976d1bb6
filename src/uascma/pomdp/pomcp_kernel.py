"""The loops of POMCP (:mod:`uascma.pomdp.pomcp`), written once and compiled by numba.

Every function here is plain Python over NumPy arrays; numba compiles the same source (the
pattern of :mod:`uascma.pomdp.updater`), and :class:`uascma.pomdp.pomcp.POMCPPlanner` with
``compiled=False`` runs it interpreted: the reference the compiled path is checked against
(identical trees and decisions for the same seed, tests/test_pomcp.py) and the baseline of
``benchmarks/bench_pomcp.py``.

Randomness is a SplitMix64 generator (Steele, Lea and Flood 2014; the package's one
implementation, :mod:`uascma.streams`) whose state is a one-element ``uint64`` array, so that
the interpreted and the compiled loops draw the same numbers.

The tree is a set of arrays indexed by history node ``h`` (node 0 is the root):
``h_visits[h]``, ``h_mask[h, a]`` (actions allowed at the node), ``q_visits[h, a]``,
``q_value[h, a]`` (running mean of the discounted return after ``a`` at ``h``) and
``child[h, a, o]`` (the node of history ``h a o``, ``-1`` while unexpanded). A distribution row
(``T[a][s, :]`` at row ``a S + s``, ``O[a][s', :]`` at row ``a S + s'``) is stored as CSR with
cumulative probabilities whose last entry per row is ``inf`` (rounding never falls off a row).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from uascma import streams
from uascma.streams import splitmix64_next, unit_double

# ---- the kernels' records (numba passes each as its fields; every kernel unpacks them
# first, so its loop is the code it was with one argument each) ----


class Rows(NamedTuple):
    """Distribution rows as CSR with cumulative probabilities (the module docstring)."""

    ptr: np.ndarray
    idx: np.ndarray
    cum: np.ndarray


class Search(NamedTuple):
    """The model and the settings of a search: rewards ``(S, A)``, available actions, terminal
    states, the rollout policy (``rollout_actions[s]``, or uniform when ``random_rollout``),
    the discount, the depth, the UCB constant and the prior (``q_prior[s, a]`` counted as
    ``prior_visits`` tries)."""

    rewards: np.ndarray
    available: np.ndarray
    terminal: np.ndarray
    rollout_actions: np.ndarray
    random_rollout: bool
    discount: float
    max_depth: int
    exploration: float
    q_prior: np.ndarray
    prior_visits: int


class Tree(NamedTuple):
    """The tree's arrays (the module docstring), its ``counters`` ``[n_nodes, n_records]`` and
    the records of every simulation's first step ``(a, o, s')``."""

    h_visits: np.ndarray
    h_mask: np.ndarray
    q_visits: np.ndarray
    q_value: np.ndarray
    child: np.ndarray
    counters: np.ndarray
    rec_a: np.ndarray
    rec_o: np.ndarray
    rec_s: np.ndarray


class Path(NamedTuple):
    """Scratch of one simulation's path (``max_depth + 1`` each): nodes, actions, rewards."""

    h: np.ndarray
    a: np.ndarray
    r: np.ndarray


def next_uniform(rng):
    """The next uniform in [0, 1) of the SplitMix64 stream ``rng`` (one ``uint64``)."""
    return unit_double(splitmix64_next(rng))


def sample_row(ptr, idx, cum, row, u):
    """Column drawn from CSR row ``row`` with the uniform ``u`` (inverse CDF)."""
    k = ptr[row]
    while cum[k] <= u:
        k += 1
    return idx[k]


def _select(h, s, h_visits, h_mask, q_visits, q_value, available, exploration):
    """UCB1 over the actions allowed at ``h`` for state ``s``: an untried one first (lowest
    index), else the largest ``Q + c sqrt(ln N(h) / N(h, a))``. When the node's mask and the
    state's actions do not meet (a model whose action sets are not observable), the state's
    own actions are used: the simulation never takes an unavailable action."""
    n_a = available.shape[1]
    any_allowed = False
    for a in range(n_a):
        if h_mask[h, a] and available[s, a]:
            any_allowed = True
            break
    log_n = math.log(h_visits[h]) if h_visits[h] > 0 else 0.0
    best = -1
    best_v = -math.inf
    for a in range(n_a):
        ok = (h_mask[h, a] and available[s, a]) if any_allowed else available[s, a]
        if not ok:
            continue
        n = q_visits[h, a]
        if n == 0:
            return a
        v = q_value[h, a] + exploration * math.sqrt(log_n / n)
        if v > best_v:
            best_v = v
            best = a
    return best


def _random_action(available, s, rng):
    n_a = available.shape[1]
    count = 0
    for a in range(n_a):
        if available[s, a]:
            count += 1
    k = int(next_uniform(rng) * count)
    for a in range(n_a):
        if available[s, a]:
            if k == 0:
                return a
            k -= 1
    return 0


def rollout(s, depth, search, t_rows, rng):
    """Discounted return of the default policy from ``s`` at ``depth`` until ``max_depth`` or a
    terminal state: ``rollout_actions[s]`` (the MDP policy), or a uniform available action
    (``search`` a :class:`Search`, ``t_rows`` the transitions' :class:`Rows`)."""
    max_depth, discount, rewards, available, terminal = (
        search.max_depth, search.discount, search.rewards, search.available, search.terminal)
    rollout_actions, random_rollout = search.rollout_actions, search.random_rollout
    t_ptr, t_idx, t_cum = t_rows
    n_s = rewards.shape[0]
    g = 0.0
    w = 1.0
    while depth < max_depth and not terminal[s]:
        a = _random_action(available, s, rng) if random_rollout else rollout_actions[s]
        g += w * rewards[s, a]
        w *= discount
        s = sample_row(t_ptr, t_idx, t_cum, a * n_s + s, next_uniform(rng))
        depth += 1
    return g


def simulate(n_sims, root_states, root_cum, t_rows, o_rows, search, tree, rng, path):
    """Run ``n_sims`` POMCP simulations from the root (Silver and Veness 2010, Algorithm 1).

    Each simulation draws a root state from ``root_states`` with cumulative weights
    ``root_cum``, descends the tree by UCB while the histories it meets exist, expands the first
    new history ``h a o`` and estimates it by a rollout, then backs the discounted return up the
    path. With ``prior_visits > 0`` a new node starts every available action at
    ``q_prior[s', a]`` (the MDP's Q-values of the state that created it) as if it had been tried
    ``prior_visits`` times; otherwise an untried action is tried first. ``counters`` =
    ``[n_nodes, n_records]``; the caller leaves room for ``n_sims`` more
    nodes and records. Every simulation's first step ``(a, o, s')`` is recorded (``rec_*``):
    the particles of the root's children, from which the real belief update draws.

    Records: ``t_rows``, ``o_rows`` the transitions' and the observations' :class:`Rows`,
    ``search`` a :class:`Search`, ``tree`` a :class:`Tree`, ``path`` a :class:`Path`.
    """
    t_ptr, t_idx, t_cum = t_rows
    o_ptr, o_idx, o_cum = o_rows
    rewards, available, terminal = search.rewards, search.available, search.terminal
    discount, max_depth, exploration = search.discount, search.max_depth, search.exploration
    q_prior, prior_visits = search.q_prior, search.prior_visits
    h_visits, h_mask, q_visits, q_value, child, counters, rec_a, rec_o, rec_s = tree
    path_h, path_a, path_r = path
    n_s = rewards.shape[0]
    for _ in range(n_sims):
        s = root_states[sample_row_dense(root_cum, next_uniform(rng))]
        h = 0
        depth = 0
        leaf = 0.0
        while True:
            if depth >= max_depth or terminal[s]:
                break
            if h > 0:  # the node's mask: the actions of every state that reached it
                meet = False
                for a in range(available.shape[1]):
                    if h_mask[h, a] and available[s, a]:
                        meet = True
                        break
                if meet:
                    for a in range(available.shape[1]):
                        h_mask[h, a] = h_mask[h, a] and available[s, a]
            a = _select(h, s, h_visits, h_mask, q_visits, q_value, available, exploration)
            s2 = sample_row(t_ptr, t_idx, t_cum, a * n_s + s, next_uniform(rng))
            o = sample_row(o_ptr, o_idx, o_cum, a * n_s + s2, next_uniform(rng))
            path_h[depth] = h
            path_a[depth] = a
            path_r[depth] = rewards[s, a]
            if depth == 0:
                r = counters[1]
                rec_a[r] = a
                rec_o[r] = o
                rec_s[r] = s2
                counters[1] = r + 1
            depth += 1
            c = child[h, a, o]
            if c < 0:  # expand, then estimate the new history by a rollout
                c = counters[0]
                counters[0] = c + 1
                child[h, a, o] = c
                for b in range(available.shape[1]):
                    h_mask[c, b] = available[s2, b]
                    if prior_visits > 0 and available[s2, b]:
                        q_value[c, b] = q_prior[s2, b]
                        q_visits[c, b] = prior_visits
                        h_visits[c] += prior_visits
                leaf = rollout(s2, depth, search, t_rows, rng)
                break
            h = c
            s = s2
        g = leaf
        for d in range(depth - 1, -1, -1):
            g = path_r[d] + discount * g
            hh = path_h[d]
            aa = path_a[d]
            h_visits[hh] += 1
            q_visits[hh, aa] += 1
            q_value[hh, aa] += (g - q_value[hh, aa]) / q_visits[hh, aa]


def sample_row_dense(cum, u):
    """Index drawn with the uniform ``u`` from cumulative weights ``cum`` (last entry inf)."""
    k = 0
    while cum[k] <= u:
        k += 1
    return k


def propagate(prev, action, observation, n_draws, keep, t_rows, o_rows, rng, out, n_have,
              n_target):
    """Rejection reinvigoration: push particles drawn uniformly from ``prev`` through
    ``T[action]``, draw an observation from ``O[action]`` and keep the successor when it equals
    ``observation`` and ``keep[s']``; at most ``n_draws`` draws, until ``out`` holds
    ``n_target`` particles. Returns the new count (starting from ``n_have``); ``t_rows``,
    ``o_rows``: the transitions' and the observations' :class:`Rows`."""
    t_ptr, t_idx, t_cum = t_rows
    o_ptr, o_idx, o_cum = o_rows
    n_s = keep.shape[0]
    n_prev = prev.shape[0]
    for _ in range(n_draws):
        if n_have >= n_target:
            break
        s = prev[min(int(next_uniform(rng) * n_prev), n_prev - 1)]
        s2 = sample_row(t_ptr, t_idx, t_cum, action * n_s + s, next_uniform(rng))
        o = sample_row(o_ptr, o_idx, o_cum, action * n_s + s2, next_uniform(rng))
        if o == observation and keep[s2]:
            out[n_have] = s2
            n_have += 1
    return n_have


def predict(prev, action, n_states, t_ptr, t_idx, t_cum, rng, out):
    """``out[i]`` ~ ``T[action][prev[i], :]``: the predicted particles."""
    for i in range(prev.shape[0]):
        out[i] = sample_row(t_ptr, t_idx, t_cum, action * n_states + prev[i], next_uniform(rng))


#: the functions that call each other, in the order they are compiled
_NAMES = ("next_uniform", "sample_row", "sample_row_dense", "_select", "_random_action",
          "rollout", "simulate", "propagate", "predict")


def _compile() -> dict[str, Any]:
    """Compiled copies of the loops, each calling the compiled copies of the others."""
    return streams.compiled_copies(globals(), _NAMES, streams.compiled())  # SplitMix64's too


#: ``{name: compiled function}``
COMPILED = _compile()
#: ``{name: plain-Python function}``, the same loops interpreted (``compiled=False``)
PYTHON = {name: globals()[name] for name in _NAMES}


def callees(*names: str) -> dict[str, Any]:
    """SplitMix64's compiled functions and this kernel's compiled ``names``: what a kernel that
    samples with them passes to :func:`uascma.streams.compiled_copies`."""
    return {**streams.compiled(), **{name: COMPILED[name] for name in names}}
