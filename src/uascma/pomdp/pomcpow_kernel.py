"""The loops of POMCPOW (:mod:`uascma.pomdp.pomcpow`), written once and compiled by numba.

As in :mod:`uascma.pomdp.pomcp_kernel` (whose sampling, UCB-free helpers and rollout this
module calls), every function is plain Python over NumPy arrays; numba compiles the same
source and :class:`uascma.pomdp.pomcpow.POMCPOWPlanner` with ``compiled=False`` runs it
interpreted, the reference the compiled path is checked against.

The tree: history nodes ``h`` (node 0 is the root) with ``h_visits[h]``, ``h_mask[h, a]``
(actions allowed at the node), ``added[h, a]`` (the actions progressive widening has let in),
``n_added[h]``, ``q_visits[h, a]``, ``q_value[h, a]``, ``n_obs[h, a]`` (observation children of
``h a``) and ``child[h, a, o]`` (the node of history ``h a o``, ``-1`` while absent) with
``obs_count[c]``, how often the generative model produced the observation of node ``c``. Each
node below the root holds a *weighted* collection of states (its belief, Sunberg and
Kochenderfer 2018): a block ``p_lo[c]``, ``p_n[c]``, ``p_cap[c]`` of the global arrays
``p_state``, ``p_weight``, and the block's largest weight ``p_wmax[c]`` (states are drawn by
rejection against it). A full block moves to a block twice its size at the end of the arrays;
``counters`` = ``[n_nodes, n_particle_slots]``.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from uascma import streams
from uascma.pomdp import pomcp_kernel
from uascma.pomdp.pomcp_kernel import next_uniform, rollout, sample_row, sample_row_dense


class Widening(NamedTuple):
    """Progressive widening: a node lets in a new action while its number of actions is at most
    ``k_action * N(h)**alpha_action`` (in the order ``action_order``), and an action node a new
    observation while its number is at most ``k_observation * N(ha)**alpha_observation``."""

    k_action: float
    alpha_action: float
    k_observation: float
    alpha_observation: float
    action_order: np.ndarray


class Leaf(NamedTuple):
    """How a new node is estimated: a rollout of the POMCP kernel's default policy (``search``,
    a :class:`uascma.pomdp.pomcp_kernel.Search`) or, when ``use_values``, ``values[s']``, the
    value from the new node's state on (an exact policy value such as the best blind
    action's)."""

    search: Any
    use_values: bool
    values: np.ndarray


class Undo(NamedTuple):
    """What a simulation changed on its way down, per step (``max_depth + 1`` each), so that
    a simulation stopped for room leaves the tree and the random stream as they were: the node
    each step reached, whether it counted a generated observation there, whether it added a
    particle, and the node's largest weight before."""

    node: np.ndarray
    counted: np.ndarray
    appended: np.ndarray
    wmax: np.ndarray


class Tree(NamedTuple):
    """The tree's arrays (the module docstring)."""

    h_visits: np.ndarray
    h_mask: np.ndarray
    added: np.ndarray
    n_added: np.ndarray
    q_visits: np.ndarray
    q_value: np.ndarray
    n_obs: np.ndarray
    child: np.ndarray
    obs_count: np.ndarray
    p_lo: np.ndarray
    p_n: np.ndarray
    p_cap: np.ndarray
    p_wmax: np.ndarray
    p_state: np.ndarray
    p_weight: np.ndarray
    counters: np.ndarray


def widen_actions(h, s, widening, tree, available):
    """Let one more action in at ``h`` when progressive widening allows it: the first action of
    ``action_order`` allowed at ``h`` and available in ``s`` that is not in yet."""
    n = tree.n_added[h]
    if n > 0 and n > widening.k_action * max(tree.h_visits[h], 1) ** widening.alpha_action:
        return
    for i in range(widening.action_order.shape[0]):
        a = widening.action_order[i]
        if not tree.added[h, a] and tree.h_mask[h, a] and available[s, a]:
            tree.added[h, a] = True
            tree.n_added[h] = n + 1
            return


def select_action(h, s, tree, available, exploration):
    """UCB1 over the actions let in at ``h`` that ``s`` allows (an untried one first); if none
    is let in for ``s``, the first action ``s`` allows (the simulation never takes an
    unavailable action)."""
    log_n = math.log(tree.h_visits[h]) if tree.h_visits[h] > 0 else 0.0
    best = -1
    best_v = -math.inf
    for a in range(available.shape[1]):
        if not (tree.added[h, a] and available[s, a]):
            continue
        n = tree.q_visits[h, a]
        if n == 0:
            return a
        v = tree.q_value[h, a] + exploration * math.sqrt(log_n / n)
        if v > best_v:
            best_v = v
            best = a
    if best < 0:
        for a in range(available.shape[1]):
            if available[s, a]:
                tree.added[h, a] = True
                tree.n_added[h] += 1
                return a
    return best


def pick_observation(h, a, tree, u):
    """An observation child of ``h a`` drawn with probability proportional to how often the
    generative model produced it (``u`` a uniform)."""
    total = 0
    for o in range(tree.child.shape[2]):
        c = tree.child[h, a, o]
        if c >= 0:
            total += tree.obs_count[c]
    target = u * total
    acc = 0.0
    last = -1
    for o in range(tree.child.shape[2]):
        c = tree.child[h, a, o]
        if c >= 0:
            acc += tree.obs_count[c]
            last = o
            if target < acc:
                return o
    return last


def room(c, tree):
    """Slots an append to node ``c`` needs (0 when its block has space)."""
    if tree.p_cap[c] == 0:
        return 4
    if tree.p_n[c] < tree.p_cap[c]:
        return 0
    return 2 * tree.p_cap[c]


def append_particle(c, s, w, tree):
    """Add state ``s`` with weight ``w`` to node ``c``'s collection (moving a full block; the
    caller checked :func:`room`)."""
    need = room(c, tree)
    if need > 0:
        lo = tree.counters[1]
        for i in range(tree.p_n[c]):
            tree.p_state[lo + i] = tree.p_state[tree.p_lo[c] + i]
            tree.p_weight[lo + i] = tree.p_weight[tree.p_lo[c] + i]
        tree.p_lo[c] = lo
        tree.p_cap[c] = need
        tree.counters[1] = lo + need
    j = tree.p_lo[c] + tree.p_n[c]
    tree.p_state[j] = s
    tree.p_weight[j] = w
    tree.p_n[c] += 1
    if w > tree.p_wmax[c]:
        tree.p_wmax[c] = w


def draw_particle(c, tree, rng):
    """A state of node ``c``'s collection drawn with probability proportional to its weight
    (rejection against the block's largest weight; the block holds a positive weight)."""
    n = tree.p_n[c]
    lo = tree.p_lo[c]
    while True:
        i = min(int(next_uniform(rng) * n), n - 1)
        if next_uniform(rng) * tree.p_wmax[c] < tree.p_weight[lo + i]:
            return tree.p_state[lo + i]


def simulate(n_sims, root_states, root_cum, t_rows, o_rows, o_prob, leaf, widening, tree,
             rng, path, undo):
    """Run up to ``n_sims`` POMCPOW simulations from the root (Sunberg and Kochenderfer 2018,
    Algorithm 1, with the tree's path kept in ``path``, a
    :class:`uascma.pomdp.pomcp_kernel.Path`). Returns ``(simulations run, status)``: status 0
    the budget ran out, 2 the node arrays are full, 3 the particle arrays need room; the
    caller grows them and calls again. A simulation stopped for room is undone (``undo``, an
    :class:`Undo`: its counts, its particles, the random stream), so the tree is the one
    ample arrays would give."""
    t_ptr, t_idx, t_cum = t_rows
    o_ptr, o_idx, o_cum = o_rows
    search = leaf.search
    rewards, available, terminal = search.rewards, search.available, search.terminal
    discount, max_depth, exploration = search.discount, search.max_depth, search.exploration
    path_h, path_a, path_r = path
    n_s = rewards.shape[0]
    n_a = rewards.shape[1]
    done = 0
    while done < n_sims:
        if tree.counters[0] + 1 > tree.h_visits.shape[0]:  # a simulation adds one node
            return done, 2
        saved = rng[0]
        s = root_states[sample_row_dense(root_cum, next_uniform(rng))]
        h = 0
        depth = 0
        value = 0.0
        aborted = False
        while True:
            if depth >= max_depth or terminal[s]:
                break
            if h > 0:  # the node's mask: the actions of every state that reached it
                meet = False
                for a in range(n_a):
                    if tree.h_mask[h, a] and available[s, a]:
                        meet = True
                        break
                if meet:
                    for a in range(n_a):
                        tree.h_mask[h, a] = tree.h_mask[h, a] and available[s, a]
            widen_actions(h, s, widening, tree, available)
            a = select_action(h, s, tree, available, exploration)
            s2 = sample_row(t_ptr, t_idx, t_cum, a * n_s + s, next_uniform(rng))
            o = sample_row(o_ptr, o_idx, o_cum, a * n_s + s2, next_uniform(rng))
            limit = widening.k_observation * max(tree.q_visits[h, a], 1) ** \
                widening.alpha_observation
            generated = tree.n_obs[h, a] <= limit or tree.n_obs[h, a] == 0
            if not generated:
                o = pick_observation(h, a, tree, next_uniform(rng))
            c = tree.child[h, a, o]
            new = c < 0
            w = o_prob[a, s2, o]
            need = 4 if new else (room(c, tree) if w > 0.0 else 0)
            if tree.counters[1] + need > tree.p_state.shape[0]:
                aborted = True
                break
            if new:
                c = tree.counters[0]
                tree.counters[0] = c + 1
                tree.child[h, a, o] = c
                tree.n_obs[h, a] += 1
                for b in range(n_a):
                    tree.h_mask[c, b] = available[s2, b]
            undo.node[depth] = c
            undo.counted[depth] = generated
            undo.appended[depth] = w > 0.0
            undo.wmax[depth] = tree.p_wmax[c]
            if generated:
                tree.obs_count[c] += 1
            if w > 0.0:
                append_particle(c, s2, w, tree)
            path_h[depth] = h
            path_a[depth] = a
            path_r[depth] = rewards[s, a]
            depth += 1
            if new:
                if leaf.use_values:
                    value = leaf.values[s2] if depth < max_depth and not terminal[s2] else 0.0
                else:
                    value = rollout(s2, depth, search, t_rows, rng)
                break
            h = c
            s = draw_particle(c, tree, rng) if tree.p_n[c] > 0 else s2
        if aborted:  # undo the steps taken (no node was added) and the draws
            for d in range(depth):
                c = undo.node[d]
                if undo.counted[d]:
                    tree.obs_count[c] -= 1
                if undo.appended[d]:
                    tree.p_n[c] -= 1
                tree.p_wmax[c] = undo.wmax[d]
            rng[0] = saved
            return done, 3
        g = value
        for d in range(depth - 1, -1, -1):
            g = path_r[d] + discount * g
            hh = path_h[d]
            aa = path_a[d]
            tree.h_visits[hh] += 1
            tree.q_visits[hh, aa] += 1
            tree.q_value[hh, aa] += (g - tree.q_value[hh, aa]) / tree.q_visits[hh, aa]
        done += 1
    return done, 0


#: the functions that call each other, in the order they are compiled
_NAMES = ("widen_actions", "select_action", "pick_observation", "room", "append_particle",
          "draw_particle", "simulate")


def _compile() -> dict[str, Any]:
    """Compiled copies of the loops, each calling the compiled copies of the others (and of
    the POMCP kernel's sampling and rollout)."""
    callees = pomcp_kernel.callees("next_uniform", "sample_row", "sample_row_dense", "rollout",
                                   "_random_action")
    return streams.compiled_copies(globals(), _NAMES, callees)


#: ``{name: compiled function}``
COMPILED = _compile()
#: ``{name: plain-Python function}``, the same loops interpreted (``compiled=False``)
PYTHON = {name: globals()[name] for name in _NAMES}
