"""Monte Carlo evaluation of an alpha-vector policy on a tabular POMDP (batched episodes).

:func:`simulate_policy` flies ``n`` episodes of a policy from the model's ``b0`` with a Bayes
belief and returns the mean discounted return and its standard error: a check of a solver's
claims that needs no second solver (a SARSOP policy's simulated value lies within its bounds up
to the standard error, as ``tests/test_sarsop.py`` checks on Tiger and random models). It is for
small models given as a :class:`~uascma.pomdp.tabular.TabularPOMDP` (dense arrays); the CMA's
own policies are simulated by the transition-matrix simulator (:mod:`uascma.tmat`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.tabular import TabularPOMDP
from uascma.streams import stream


@dataclass(frozen=True)
class PolicyEstimate:
    """Discounted return of a policy from ``b0``: sample mean and its standard error."""

    mean: float
    standard_error: float
    n_episodes: int
    horizon: int


def _sample_rows(rng: np.random.Generator, probabilities: np.ndarray) -> np.ndarray:
    """One index per row of ``probabilities`` ``(N, K)``."""
    cumulative = probabilities.cumsum(axis=1)
    draws = rng.random((probabilities.shape[0], 1)) * cumulative[:, -1:]
    result: np.ndarray = np.minimum((cumulative < draws).sum(axis=1), probabilities.shape[1] - 1)
    return result


def simulate_policy(pomdp: TabularPOMDP, policy: AlphaVectorPolicy, n_episodes: int,
                    horizon: int, seed: int = 0) -> PolicyEstimate:
    """Discounted return of ``policy`` over ``n_episodes`` runs of ``horizon`` steps from ``b0``.

    The agent tracks its belief by Bayes' rule and acts with ``policy.actions``; the truncation
    after ``horizon`` steps changes the return by at most ``gamma^H max|R| / (1 - gamma)``.
    Uses dense arrays: small models only.
    """
    rng = stream(seed, "pomdp", "policy-evaluation")
    t = pomdp.dense_transitions()
    o = pomdp.dense_observations()
    r = np.asarray(pomdp.rewards)
    b0 = np.asarray(pomdp.initial_belief, dtype=float)
    beliefs = np.tile(b0 / b0.sum(), (n_episodes, 1))
    states = _sample_rows(rng, beliefs)
    returns = np.zeros(n_episodes)
    weight = 1.0
    for _ in range(horizon):
        actions = policy.actions(beliefs)
        returns += weight * r[states, actions]
        next_states = _sample_rows(rng, t[actions, states])
        observations = _sample_rows(rng, o[actions, next_states])
        predicted = np.einsum("ns,nst->nt", beliefs, t[actions])
        beliefs = predicted * o[actions, :, observations]
        beliefs /= beliefs.sum(axis=1, keepdims=True)
        states = next_states
        weight *= pomdp.discount
    return PolicyEstimate(float(returns.mean()),
                          float(returns.std(ddof=1) / np.sqrt(n_episodes)), n_episodes, horizon)
