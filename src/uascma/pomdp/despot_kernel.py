"""The loops of DESPOT (:mod:`uascma.pomdp.despot`), written once and compiled by numba.

As in :mod:`uascma.pomdp.pomcp_kernel`, every function is plain Python over NumPy arrays;
numba compiles the same source and :class:`uascma.pomdp.despot.DESPOTPlanner` with
``compiled=False`` runs it interpreted, the reference the compiled path is checked against.

A *scenario* ``k`` is a start state and a fixed sequence of uniforms ``u[k, d, 0]`` (the
transition at depth ``d``) and ``u[k, d, 1]`` (the observation): stepping a scenario through
an action is deterministic, so a node of the tree is the set of scenarios whose simulated
histories agree with the node's action-observation history. The scenarios of a node are a
contiguous range of *slots* ``slot_k[i]`` (scenario), ``slot_s[i]`` (its state at the node).

The tree is a set of arrays indexed by belief node ``b`` (node 0 is the root): its depth, its
slot range, its default bounds ``l0[b]``, ``u0[b]`` and its current bounds ``lower[b]``,
``upper[b]`` (the regularised ones ``ell[b]``, ``mu[b]``), its parent, whether it is expanded,
its action mask, and per action the weighted reward ``reward[b, a]`` (its regularised value
``rho[b, a] = reward[b, a] - lambda``) and the children ``child[b, a, o]`` (``-1``: no scenario
took that observation). Every value is *weighted*: a node at depth ``d`` with ``n`` of the ``K``
scenarios counts ``gamma**d n / K`` times its per-scenario mean, so a node's value is the sum of
its action's reward and its children's values (Ye, Somani, Hsu and Lee, JAIR 2017, section 4).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from uascma import streams
from uascma.pomdp import pomcp_kernel
from uascma.pomdp.pomcp_kernel import next_uniform, sample_row


class Model(NamedTuple):
    """The model and the settings of a search: rewards ``(S, A)``, available actions, the
    transitions' and the observations' rows (:class:`uascma.pomdp.pomcp_kernel.Rows`), the
    default bounds' vectors by state (``lower_by_state`` ``(S, M)``: a node's default lower
    bound is the best of the ``M`` vectors summed over its scenarios' states;
    ``upper_by_state`` likewise), the discount,
    the depth limit, the number of scenarios, the regularisation ``lam``, the target gap
    fraction ``xi`` and whether every action is available everywhere."""

    rewards: np.ndarray
    available: np.ndarray
    t_rows: Any
    o_rows: Any
    lower_by_state: np.ndarray
    upper_by_state: np.ndarray
    discount: float
    max_depth: int
    n_scenarios: int
    lam: float
    xi: float
    #: every action is available in every state (no node's mask needs its scenarios read)
    all_available: bool


class Tree(NamedTuple):
    """The tree's arrays (the module docstring); ``counters`` = ``[n_nodes, n_slots]``;
    ``scratch_s``, ``scratch_o``, ``scratch_n`` are work space of ``K``, ``K`` and ``O``."""

    depth: np.ndarray
    slot_lo: np.ndarray
    slot_n: np.ndarray
    l0: np.ndarray
    u0: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    ell: np.ndarray
    mu: np.ndarray
    parent: np.ndarray
    expanded: np.ndarray
    mask: np.ndarray
    reward: np.ndarray
    child: np.ndarray
    slot_k: np.ndarray
    slot_s: np.ndarray
    counters: np.ndarray
    scratch_s: np.ndarray
    scratch_o: np.ndarray
    scratch_n: np.ndarray


def fill_uniforms(u, rng):
    """Fill ``u`` ``(K, D, 2)`` from the SplitMix64 stream ``rng``, scenario by scenario."""
    for k in range(u.shape[0]):
        for d in range(u.shape[1]):
            u[k, d, 0] = next_uniform(rng)
            u[k, d, 1] = next_uniform(rng)


def best_sum(vectors_t, slot_s, lo, n):
    """``max_m sum_i vectors_t[slot_s[lo + i], m]`` over the ``n`` slots from ``lo``: the
    vectors by state (``(S, M)``), each state's row read once, each ``m``'s sum in slot
    order."""
    n_m = vectors_t.shape[1]
    totals = np.zeros(n_m)
    for i in range(lo, lo + n):
        row = vectors_t[slot_s[i]]
        for m in range(n_m):
            totals[m] += row[m]
    best = -np.inf
    for m in range(n_m):
        if totals[m] > best:
            best = totals[m]
    return best


def init_node(b, depth, lo, n, parent, model, tree):
    """Make node ``b`` at ``depth`` over the ``n`` slots from ``lo``: its default bounds
    (weighted), its current bounds equal to them and its action mask (the actions available in
    every state of its scenarios; if none is, the first scenario's)."""
    weight = model.discount ** depth / model.n_scenarios
    low = weight * best_sum(model.lower_by_state, tree.slot_s, lo, n)
    up = weight * best_sum(model.upper_by_state, tree.slot_s, lo, n)
    if up < low:
        up = low
    tree.depth[b] = depth
    tree.slot_lo[b] = lo
    tree.slot_n[b] = n
    tree.l0[b] = low
    tree.u0[b] = up
    tree.lower[b] = low
    tree.upper[b] = up
    tree.ell[b] = low
    tree.mu[b] = max(up - model.lam, low)
    tree.parent[b] = parent
    tree.expanded[b] = False
    n_a = model.available.shape[1]
    if model.all_available:
        for a in range(n_a):
            tree.mask[b, a] = True
        return
    any_allowed = False
    for a in range(n_a):
        ok = True
        for i in range(lo, lo + n):
            if not model.available[tree.slot_s[i], a]:
                ok = False
                break
        tree.mask[b, a] = ok
        any_allowed = any_allowed or ok
    if not any_allowed:
        for a in range(n_a):
            tree.mask[b, a] = model.available[tree.slot_s[lo], a]


def room_for(b, model, tree):
    """Whether the arrays have room to expand ``b`` (its children and their slots)."""
    n = tree.slot_n[b]
    n_a = model.available.shape[1]
    n_o = tree.child.shape[2]
    need_nodes = n_a * min(n_o, n)
    need_slots = n_a * n
    return (tree.counters[0] + need_nodes <= tree.depth.shape[0]
            and tree.counters[1] + need_slots <= tree.slot_s.shape[0])


def expand(b, model, tree, u):
    """Step every scenario of ``b`` through every allowed action (its uniforms at ``b``'s
    depth), group the results by observation into new children, in observation order."""
    rewards, t_rows, o_rows = model.rewards, model.t_rows, model.o_rows
    t_ptr, t_idx, t_cum = t_rows
    o_ptr, o_idx, o_cum = o_rows
    n_s = rewards.shape[0]
    n_a = rewards.shape[1]
    n_o = tree.child.shape[2]
    d = tree.depth[b]
    lo = tree.slot_lo[b]
    n = tree.slot_n[b]
    weight = model.discount ** d / model.n_scenarios
    for a in range(n_a):
        for o in range(n_o):
            tree.child[b, a, o] = -1
        if not tree.mask[b, a]:
            tree.reward[b, a] = -np.inf
            continue
        total = 0.0
        for o in range(n_o):
            tree.scratch_n[o] = 0
        for i in range(n):
            k = tree.slot_k[lo + i]
            s = tree.slot_s[lo + i]
            total += rewards[s, a]
            s2 = sample_row(t_ptr, t_idx, t_cum, a * n_s + s, u[k, d, 0])
            o = sample_row(o_ptr, o_idx, o_cum, a * n_s + s2, u[k, d, 1])
            tree.scratch_s[i] = s2
            tree.scratch_o[i] = o
            tree.scratch_n[o] += 1
        tree.reward[b, a] = weight * total
        start = tree.counters[1]
        for o in range(n_o):  # each observation's range of slots, in observation order
            count = tree.scratch_n[o]
            tree.scratch_n[o] = start
            start += count
        for i in range(n):
            o = tree.scratch_o[i]
            j = tree.scratch_n[o]
            tree.slot_k[j] = tree.slot_k[lo + i]
            tree.slot_s[j] = tree.scratch_s[i]
            tree.scratch_n[o] = j + 1
        first = tree.counters[1]
        for o in range(n_o):
            end = tree.scratch_n[o]
            if end > first:
                c = tree.counters[0]
                tree.counters[0] = c + 1
                tree.child[b, a, o] = c
                init_node(c, d + 1, first, end - first, b, model, tree)
                first = end
        tree.counters[1] = start
    tree.expanded[b] = True


def action_value(b, a, tree, which, lam):
    """The weighted value of ``a`` at ``b`` from its reward and its children's ``which``
    bound: 0 lower, 1 upper, 2 regularised lower, 3 regularised upper (the regularised ones
    charge ``lam`` for the action's node)."""
    total = tree.reward[b, a]
    if which >= 2:
        total -= lam
    for o in range(tree.child.shape[2]):
        c = tree.child[b, a, o]
        if c >= 0:
            if which == 0:
                total += tree.lower[c]
            elif which == 1:
                total += tree.upper[c]
            elif which == 2:
                total += tree.ell[c]
            else:
                total += tree.mu[c]
    return total


def backup(b, model, tree):
    """Recompute the bounds of ``b`` and of every node above it from their children."""
    n_a = model.available.shape[1]
    lam = model.lam
    while b >= 0:
        if tree.expanded[b]:
            best_l = -np.inf
            best_u = -np.inf
            best_ell = -np.inf
            best_mu = -np.inf
            for a in range(n_a):
                if not tree.mask[b, a]:
                    continue
                best_l = max(best_l, action_value(b, a, tree, 0, lam))
                best_u = max(best_u, action_value(b, a, tree, 1, lam))
                best_ell = max(best_ell, action_value(b, a, tree, 2, lam))
                best_mu = max(best_mu, action_value(b, a, tree, 3, lam))
            tree.lower[b] = max(tree.l0[b], best_l)
            tree.upper[b] = max(best_u, tree.lower[b])
            tree.ell[b] = max(tree.l0[b], best_ell)
            tree.mu[b] = max(best_mu, tree.ell[b])
        b = tree.parent[b]


def excess(b, tree, model):
    """The weighted excess uncertainty ``E(b) = mu(b) - ell(b) - xi |Phi_b| / K (mu(b0) -
    ell(b0))`` that a trial descends by."""
    return (tree.mu[b] - tree.ell[b]
            - model.xi * tree.slot_n[b] / model.n_scenarios * (tree.mu[0] - tree.ell[0]))


def trials(n_trials, model, tree, u, gap_tolerance):
    """Run up to ``n_trials`` anytime trials from the root (JAIR 2017, Algorithm 4: descend by
    the largest regularised upper bound and the child of largest excess uncertainty, expanding
    the leaves met, until the depth limit or no excess uncertainty is left; then back up the
    path). Returns ``(trials run, status)``: status 0 the budget ran out, 1 the root's gap is
    at most ``gap_tolerance``, 2 the arrays need room: the trial that met the full arrays is
    neither backed up nor counted (the nodes it expanded are the ones it expands again), so
    the caller grows them and calls again and the tree is the one ample arrays would give."""
    n_a = model.available.shape[1]
    n_o = tree.child.shape[2]
    done = 0
    while done < n_trials:
        if tree.mu[0] - tree.ell[0] <= gap_tolerance:
            return done, 1
        b = 0
        status = 0
        while tree.depth[b] < model.max_depth and excess(b, tree, model) > 0.0:
            if not tree.expanded[b]:
                if not room_for(b, model, tree):
                    status = 2
                    break
                expand(b, model, tree, u)
            best_a = -1
            best_v = -np.inf
            for a in range(n_a):
                if tree.mask[b, a]:
                    v = action_value(b, a, tree, 3, model.lam)
                    if v > best_v:
                        best_v = v
                        best_a = a
            best_c = -1
            best_e = -np.inf
            for o in range(n_o):
                c = tree.child[b, best_a, o]
                if c >= 0:
                    e = excess(c, tree, model)
                    if e > best_e:
                        best_e = e
                        best_c = c
            if best_c < 0:
                break
            b = best_c
        if status == 2:  # not backed up: the same trial runs again once there is room
            return done, 2
        backup(b, model, tree)
        done += 1
    return done, 0


#: the functions that call each other, in the order they are compiled
_NAMES = ("fill_uniforms", "best_sum", "init_node", "room_for", "expand",
          "action_value", "backup", "excess", "trials")


def _compile() -> dict[str, Any]:
    """Compiled copies of the loops, each calling the compiled copies of the others."""
    return streams.compiled_copies(globals(), _NAMES,
                                   pomcp_kernel.callees("next_uniform", "sample_row"))


#: ``{name: compiled function}``
COMPILED = _compile()
#: ``{name: plain-Python function}``, the same loops interpreted (``compiled=False``)
PYTHON = {name: globals()[name] for name in _NAMES}
