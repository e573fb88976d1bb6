"""One SARSOP trial: selective deep sampling of the belief tree (Kurniawati, Hsu & Lee 2008).

From the root, follow the action with the highest upper bound and the observation with the
largest weighted excess gap, carrying the targets ``L`` and ``U`` that the child's bounds must
reach for the root to gain (the paper's Algorithm 3). A path stops where the node's gap is below
``kappa * eps * gamma^-t``, or where its upper bound is already below the target ``L`` and its
bounds within ``max(U, V_L + eps gamma^-t)``; the paper's learnt value prediction is replaced by
the upper bound, as in NativeSARSOP.jl.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from uascma.pomdp.beliefs import CompiledPOMDP
from uascma.pomdp.sarsop.backup import _IMPROVEMENT_TOLERANCE, backup, first_best
from uascma.pomdp.sarsop.bounds import AlphaVectorSet, SawtoothUpperBound
from uascma.pomdp.sarsop.tree import BeliefTree


def refresh(model: CompiledPOMDP, tree: BeliefTree, index: int, lower: AlphaVectorSet,
            upper: SawtoothUpperBound) -> None:
    """Tighten a node's stored bounds with the current alpha vectors and sawtooth points."""
    node = tree.nodes[index]
    node.lower = max(node.lower, float(np.max(lower.vectors[:, node.support]
                                              @ node.probabilities)))
    belief = node.dense(model.n_states)
    node.upper = max(min(node.upper, float(upper.values(belief[None, :])[0])), node.lower)


def sample_trial(model: CompiledPOMDP, tree: BeliefTree, lower: AlphaVectorSet,
                 upper: SawtoothUpperBound, epsilon: float, kappa: float, max_depth: int,
                 scale: float, out_of_time: Callable[[], bool],
                 skip_actions: bool = False,
                 descent_backups: bool = False) -> tuple[list[int], int]:
    """Run one trial from the root; returns the visited node indices (root first), backups done.

    ``epsilon`` is the target gap at the root (reward units); ``scale`` the reward range. A
    node reached for the first time is backed up before the path leaves it (its action and
    observation are chosen from the backup's ``Q`` values); with ``descent_backups`` every
    node below the root is, as APPL's ``pomdpsol`` does, so that the choice and the targets use
    the bounds the path's earlier backups left, and on a model whose beliefs recur along one
    path (machine.POMDP) the values travel the cycle twice per trial. Otherwise a node already
    expanded only has its stored bounds refreshed and keeps the ``Q`` of its last backup.
    """
    gamma = model.discount
    tie = _IMPROVEMENT_TOLERANCE * scale
    root = tree.nodes[0]
    target_low = root.lower
    target_high = root.lower + epsilon
    path: list[int] = []
    backups = 0
    index, depth = 0, 0
    while depth <= max_depth and not out_of_time():
        node = tree.nodes[index]
        if not node.expanded or (descent_backups and depth > 0):
            backup(model, node, lower, upper, scale, skip_actions)
            backups += 1
        elif depth > 0:
            refresh(model, tree, index, lower, upper)
        excess = epsilon * gamma ** (-depth)
        if node.upper - node.lower <= kappa * excess:
            break
        if depth > 0 and node.upper <= target_low and \
                node.upper <= max(target_high, node.lower + excess):
            break
        path.append(index)
        # a backed-up node: its per-action arrays are set
        assert (node.q_upper is not None and node.q_lower is not None
                and node.obs_probability is not None and node.child_upper is not None
                and node.child_lower is not None and node.rewards is not None
                and node.children is not None)
        a = first_best(node.q_upper, tie)
        best_q_lower = float(node.q_lower.max())
        target_low = max(target_low, best_q_lower)
        target_high = max(target_high, best_q_lower + excess)
        probability = node.obs_probability[a]
        weighted_gap = node.child_upper[a] - node.child_lower[a] - probability * excess * \
            (1.0 / gamma)
        weighted_gap = np.where(probability > 0.0, weighted_gap, -np.inf)
        o = first_best(weighted_gap, tie)
        p_o = float(probability[o])
        if p_o <= 0.0:
            break
        others_low = float(node.child_lower[a].sum() - node.child_lower[a, o])
        others_high = float(node.child_upper[a].sum() - node.child_upper[a, o])
        target_low = ((target_low - node.rewards[a]) / gamma - others_low) / p_o
        target_high = ((target_high - node.rewards[a]) / gamma - others_high) / p_o
        child = int(node.children[a, o])
        if child < 0:
            column = model.joint_all(node.dense(model.n_states))[:, a * model.n_observations + o]
            child_belief = column / column.sum()
            child, _ = tree.find_or_add(child_belief, float(node.child_lower[a, o] / p_o),
                                        float(node.child_upper[a, o] / p_o))
            node.children[a, o] = child
        index = child
        depth += 1
    return path, backups
