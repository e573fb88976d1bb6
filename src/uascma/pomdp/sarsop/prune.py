"""Pruning of the lower bound's alpha vectors on the sampled beliefs (and their successors).

A vector is kept if it is maximal at some belief of the tree (pointwise dominated vectors are
already refused by :meth:`AlphaVectorSet.add`). SARSOP's delta-dominance keeps a vector if it is
maximal within a delta-neighbourhood of a sampled belief; taking the neighbourhood as the
sampled beliefs themselves (delta = 0) is the strictest form and never lowers the bound at
any tree node, so the anytime bound at ``b0`` stays monotone.

It can be too strict: a backup scores every vector at every successor ``b_ao`` of its node, and
a node's ``Q_L(b, a)`` sums the best values there, but most successors are never sampled (on a
model with 30 observations, nearly all). Once their best vectors are pruned, the next backup
of the node finds less than the last one did and its vector stops improving: the lower bound
stalls (TagAvoid, aloha.10). With ``successors`` a prune also keeps the vector each node's last
backup found best at each successor of its best action (:attr:`.tree.BeliefNode.witnesses`), so
it never drops a vector a backup's best action relied on; the price is larger vector sets.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from uascma.pomdp.sarsop.backup import first_best
from uascma.pomdp.sarsop.bounds import AlphaVectorSet, SawtoothUpperBound
from uascma.pomdp.sarsop.tree import BeliefTree


def tree_beliefs(tree: BeliefTree) -> sparse.csr_array:
    """All node beliefs as a sparse ``(N, S)`` matrix."""
    supports = [node.support for node in tree.nodes]
    indptr = np.concatenate([[0], np.cumsum([s.shape[0] for s in supports])])
    return sparse.csr_array((np.concatenate([n.probabilities for n in tree.nodes]),
                             np.concatenate(supports), indptr),
                            shape=(len(tree.nodes), tree.n_states))


#: Typical number of states in a ``b_ao`` scored at a backup, relative to the 2 the balance
#: of :func:`prune_due` assumes per vector and action-observation pair.
_ENTRIES_PER_QUERY = 8


def prune_due(size: int, last_size: int, growth: float, belief_entries: int,
              action_observations: int) -> bool:
    """Whether to prune ``size`` vectors, ``last_size`` after the previous prune.

    A prune scores every vector at every tree belief (cost ``~ belief_entries * size``); each
    backup since then scored about ``size - last_size`` surplus vectors at every
    action-observation pair, ``~ (size - last_size)^2 / 2 * action_observations * entries``
    in all. Pruning once the two balance (and the count grew by ``growth``) keeps the
    pruning from dominating on large trees, where a fixed fraction prunes after every trial.
    """
    surplus = size - last_size
    return size > (1.0 + growth) * last_size and \
        surplus * surplus * action_observations * _ENTRIES_PER_QUERY >= belief_entries * size


def successor_witnesses(tree: BeliefTree) -> np.ndarray:
    """The ids of the vectors the last backups found best at the nodes' successors, sorted."""
    found = [node.witnesses.ravel() for node in tree.nodes if node.witnesses is not None]
    ids = np.unique(np.concatenate(found)) if found else np.zeros(0, dtype=np.int64)
    kept: np.ndarray = ids[ids >= 0]
    return kept


def prune_alpha_vectors(lower: AlphaVectorSet, tree: BeliefTree, tie: float = 0.0,
                        successors: bool = False) -> int:
    """Drop the vectors not maximal at any tree belief, and with ``successors`` not a
    successor's witness either (:func:`successor_witnesses`); returns how many were dropped.

    At each belief the witness is the first vector within ``tie`` of the best.
    """
    beliefs = tree_beliefs(tree)
    scores = beliefs @ lower.vectors.T  # (N, K)
    witnesses = np.unique(first_best(scores, tie, axis=1))
    if successors:
        at_successors = np.flatnonzero(np.isin(lower.ids, successor_witnesses(tree)))
        witnesses = np.union1d(witnesses, at_successors)
    dropped = lower.size - witnesses.shape[0]
    if dropped > 0:
        lower.keep(witnesses)
        lower.collect()
    return int(dropped)


def prune_points(upper: SawtoothUpperBound, tree: BeliefTree, margin: float) -> int:
    """Drop the dominated sawtooth points (:meth:`.SawtoothUpperBound.prune_dominated`);
    nodes whose point went no longer have one. Returns how many were dropped."""
    before = upper.n_points
    mapping = upper.prune_dominated(margin)
    if upper.n_points != before:
        for node in tree.nodes:
            if node.point >= 0:
                node.point = int(mapping[node.point])
    return before - upper.n_points
