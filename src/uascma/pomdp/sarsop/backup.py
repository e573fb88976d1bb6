"""Point-based backup of both bounds at one belief node (Bellman update on the belief simplex).

Lower bound: for the best action the new vector is
``alpha = R[:, a] + gamma T[a] sum_o O[a][:, o] * alpha_{k(o)}``, ``k(o)`` the vector maximal
at ``b_ao`` (Pineau et al. 2003, eq. 5). Upper bound: ``max_a R(b, a) + gamma sum_o
P(o | b, a) V_U(b_ao)`` with ``V_U`` the sawtooth bound.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import overload

import numpy as np

from uascma.pomdp.beliefs import CompiledPOMDP
from uascma.pomdp.sarsop.bounds import AlphaVectorSet, SawtoothUpperBound
from uascma.pomdp.sarsop.tree import BeliefNode

#: A new alpha vector is kept only if it raises the node's lower bound by more than this
#: fraction of the reward scale; smaller gains are round-off. Also the width of a tie: every
#: choice takes the first candidate within this fraction of the best (:func:`first_best`), so
#: that round-off (the summation order of NumPy against the compiled loops) cannot change it.
_IMPROVEMENT_TOLERANCE = 1e-12


@overload
def first_best(values: np.ndarray, tie: float, axis: None = None) -> int: ...
@overload
def first_best(values: np.ndarray, tie: float, axis: int) -> np.ndarray: ...
def first_best(values: np.ndarray, tie: float, axis: int | None = None) -> int | np.ndarray:
    """Index of the first entry within ``tie`` of the maximum (along ``axis``)."""
    values = np.asarray(values)
    if axis is None:
        return int(np.argmax(values >= values.max() - tie))
    best: np.ndarray = np.argmax(values >= values.max(axis=axis, keepdims=True) - tie, axis=axis)
    return best


def skipped_actions(q_upper: np.ndarray, lower: float, tie: float) -> np.ndarray:
    """The actions whose upper bound ``Q_U(b, a)`` is below the lower bound ``V_L(b)``.

    Soundness. ``V_L(b)`` is a valid lower bound (the node's stored value, or at a first
    backup the best alpha vector at ``b``), and ``Q_U`` is computed from the sawtooth, a valid
    upper bound, so ``Q*(b, a) <= Q_U(b, a) < V_L(b) <= V*(b)``: the action is not optimal at
    ``b``, and its backed-up lower ``Q_L(b, a) <= Q*(b, a) < V_L(b)`` could not raise the
    node's bound, so leaving it out changes no bound. Its lower ``Q`` becomes ``-inf``, a
    valid bound, and both bounds stay monotone. The trial follows the action of the largest
    ``Q_U``, which the second condition never skips (``tie`` keeps round-off from deciding).
    """
    result: np.ndarray = (q_upper < lower - tie) & (q_upper < q_upper.max() - tie)
    return result


def stale_actions(node: BeliefNode, n_actions: int, tie: float) -> np.ndarray:
    """The actions an earlier backup's ``Q_U(b, a)`` already put below ``V_L(b)``.

    Soundness. The stored ``Q_U(b, a)`` was computed from a valid upper bound and ``Q*`` does
    not change, so it still bounds ``Q*(b, a)``; ``V_L(b)`` only rises. So once
    ``Q_U(b, a) < V_L(b)`` the action stays not optimal at ``b`` for the rest of the solve:
    a fresh ``Q_U(b, a)`` could only be lower, and the node's upper bound ``max_a Q_U`` is
    taken over the others (whose maximum is at least ``V*(b) >= V_L(b)``), so neither bound
    of it needs a backup. None are skipped if all would be, which valid bounds rule out but
    round-off might not. Progress: every backup still backs up the action the trial follows.
    """
    if not node.expanded:
        return np.zeros(n_actions, dtype=bool)
    assert node.q_upper is not None  # set by the backup that expanded it
    stale: np.ndarray = node.q_upper < node.lower - tie
    return stale if not stale.all() else np.zeros(n_actions, dtype=bool)


def backup(model: CompiledPOMDP, node: BeliefNode, lower: AlphaVectorSet,
           upper: SawtoothUpperBound, scale: float, skip_actions: bool = False) -> None:
    """Back up ``node``'s lower and upper bound, adding an alpha vector and a sawtooth point.

    ``scale`` is the reward range ``(Rmax - Rmin) / (1 - gamma)``, used for tolerances.
    ``skip_actions``: no lower-bound backup of the :func:`skipped_actions` (their lower ``Q``
    is ``-inf``).
    """
    n_s, n_a, n_o = model.n_states, model.n_actions, model.n_observations
    gamma = model.discount
    belief = node.dense(n_s)
    joint = model.joint_all(belief)  # (S, A*O)
    rows = np.flatnonzero(joint.any(axis=1))
    joint_rows = joint[rows]
    probability = joint_rows.sum(axis=0)
    rewards = belief[node.support] @ model.rewards[node.support]

    vectors = lower.vectors
    scores = vectors[:, rows] @ joint_rows  # (K, A*O): P(o|b,a) alpha_k . b_ao
    tie = _IMPROVEMENT_TOLERANCE * scale
    best = first_best(scores, tie, axis=0)
    child_lower = scores[best, np.arange(scores.shape[1])].reshape(n_a, n_o)
    q_lower = rewards + gamma * child_lower.sum(axis=1)
    # the vector found best at each possible b_ao, by id (kept by the pruning)
    witnesses = np.where(probability > 0.0, lower.ids[best], -1).reshape(n_a, n_o)

    queries = np.zeros((n_a * n_o, n_s))
    queries[:, rows] = joint_rows.T
    child_upper = upper.values(queries).reshape(n_a, n_o)
    q_upper = rewards + gamma * child_upper.sum(axis=1)

    if skip_actions:
        stale = stale_actions(node, n_a, tie)
        if stale.any():  # their upper bounds stay as they were (the compiled path skips them)
            assert node.child_upper is not None and node.q_upper is not None  # expanded
            child_upper[stale] = node.child_upper[stale]
            q_upper[stale] = node.q_upper[stale]
        skipped = stale | skipped_actions(q_upper, node.lower, tie)
        child_lower[skipped] = -np.inf
        q_lower[skipped] = -np.inf
        witnesses[skipped] = -1
    a_best = first_best(q_lower, tie)
    witnesses[np.arange(n_a) != a_best] = -1  # the witnesses of the best action's successors
    if q_lower[a_best] > node.lower + _IMPROVEMENT_TOLERANCE * scale or not node.expanded:
        chosen = best.reshape(n_a, n_o)[a_best].copy()
        unseen = probability.reshape(n_a, n_o)[a_best] <= 0.0
        if np.any(unseen):
            # observations impossible here: any vector keeps the bound valid; take the one
            # best at the belief itself so the new vector stays good nearby
            chosen[unseen] = first_best(vectors[:, node.support] @ node.probabilities, tie)
        future = np.einsum("so,os->s", model.observations[a_best], vectors[chosen])
        alpha = model.rewards[:, a_best] + gamma * (model.transitions[a_best] @ future)
        lower.add(alpha, a_best, lower.ids[chosen])
        node.lower = max(node.lower, float(q_lower[a_best]))

    new_upper = float(q_upper.max())
    if new_upper < node.upper:
        node.upper = new_upper
    node.upper = max(node.upper, node.lower)  # round-off must not cross the bounds
    if node.point >= 0:
        upper.set_value(node.point, node.upper)
    elif node.upper < float(upper.values(belief[None, :])[0]) - _IMPROVEMENT_TOLERANCE * scale:
        node.point = upper.add_point(node.support, node.probabilities, node.upper)

    node.expanded = True
    node.rewards = rewards
    node.obs_probability = probability.reshape(n_a, n_o)
    node.child_lower = child_lower
    node.child_upper = child_upper
    node.q_lower = q_lower
    node.q_upper = q_upper
    node.witnesses = witnesses
    if node.children is None:
        node.children = np.full((n_a, n_o), -1, dtype=np.int64)


#: Dense query entries per chunk of the corner sweep (memory bound).
_CORNER_CHUNK_ENTRIES = 4_000_000


def backup_corners(model: CompiledPOMDP, upper: SawtoothUpperBound,
                   out_of_time: Callable[[], bool] = lambda: False) -> float:
    """Back up the upper bound at every corner belief ``e_s``; returns the largest decrease.

    ``U(e_s) <= max_a R(s, a) + gamma sum_o P(o | s, a) U(b_aso)``: the Bellman operator is
    monotone with fixed point ``V*``, so from an upper bound ``U >= V*`` it gives
    ``HU >= V*``, and ``min(U(e_s), HU(e_s))`` is a valid corner (a sweep never raises one).
    The corners start at the initialiser's values (FIB) and are never sampled, so without
    this sweep a loose initialiser (QMDP) would cap how far the sawtooth can come down near
    them. States are done in chunks, each complete over all actions before it is applied, so
    stopping early on ``out_of_time`` leaves a valid bound.
    """
    n_s, n_a, n_o = model.n_states, model.n_actions, model.n_observations
    gamma = model.discount
    chunk = max(1, _CORNER_CHUNK_ENTRIES // max(1, n_s * n_o))
    decrease = 0.0
    for lo in range(0, n_s, chunk):
        hi = min(lo + chunk, n_s)
        best = np.full(hi - lo, -np.inf)
        for a in range(n_a):
            rows = model.transitions[a][lo:hi].toarray()  # (k, S) next-state distributions
            joint = rows[:, :, None] * model.observations[a][None, :, :]  # (k, S, O)
            queries = joint.transpose(0, 2, 1).reshape(-1, n_s)
            future = upper.values(queries).reshape(hi - lo, n_o).sum(axis=1)
            best = np.maximum(best, model.rewards[lo:hi, a] + gamma * future)
        decrease = max(decrease, float(np.max(upper.corners[lo:hi] - best)))
        corners = upper.corners.copy()
        corners[lo:hi] = best
        upper.lower_corners(corners)
        if out_of_time():
            break
    return max(decrease, 0.0)
