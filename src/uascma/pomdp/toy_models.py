"""Small POMDPs built in code, for examples, benchmarks and tests of the solvers.

- :func:`tiger_pomdp`: the classic Tiger problem, with its listening accuracy and discount as
  arguments. At the defaults it is the model of ``examples/tiger.pomdp`` (the same file as
  ``tests/data/tiger.pomdp``, written for this project from the 1998 paper's definition;
  ``tests/test_toy_models.py`` checks that the two are equal, array for array), so code can
  have Tiger without a file; the POMCP docs' example and the SARSOP and POMCP benchmarks use it.
- :func:`random_pomdp`: a random tiny model from a seeded generator (sparse Dirichlet rows), on
  which the tests compare the solvers' bounds with exact value iteration and the benchmarks time
  the solvers.

Nothing here knows of drones, like the rest of :mod:`uascma.pomdp`.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from uascma.pomdp.tabular import TabularPOMDP


def tiger_pomdp(discount: float = 0.95, listen_accuracy: float = 0.85) -> TabularPOMDP:
    """The Tiger problem (Kaelbling, Littman & Cassandra 1998): listen (-1) or open a door
    (+10 for the free door, -100 for the tiger's); opening resets the tiger uniformly."""
    listen_t = np.eye(2)
    reset_t = np.full((2, 2), 0.5)
    p = listen_accuracy
    listen_o = np.array([[p, 1 - p], [1 - p, p]])
    reset_o = np.full((2, 2), 0.5)
    rewards = np.array([[-1.0, -100.0, 10.0], [-1.0, 10.0, -100.0]])
    return TabularPOMDP(
        transitions=tuple(sparse.csr_array(t) for t in (listen_t, reset_t, reset_t)),
        observations=tuple(sparse.csr_array(o) for o in (listen_o, reset_o, reset_o)),
        rewards=rewards, initial_belief=np.array([0.5, 0.5]), discount=discount,
        states=("tiger-left", "tiger-right"), actions=("listen", "open-left", "open-right"),
        observation_names=("obs-left", "obs-right"))


def random_pomdp(rng: np.random.Generator, n_states: int = 3, n_actions: int = 2,
                 n_observations: int = 2, discount: float = 0.7,
                 sparsity: float = 0.3) -> TabularPOMDP:
    """A random POMDP: each probability row is a Dirichlet draw with about ``sparsity`` of its
    entries zeroed; rewards uniform in ``[-1, 1]``; ``b0`` a Dirichlet draw."""

    def rows(n_rows: int, n_cols: int) -> np.ndarray:
        m = rng.dirichlet(np.ones(n_cols), size=n_rows)
        m[rng.random(m.shape) < sparsity] = 0.0
        empty = m.sum(axis=1) == 0
        m[empty, rng.integers(n_cols, size=int(empty.sum()))] = 1.0
        result: np.ndarray = m / m.sum(axis=1, keepdims=True)
        return result

    return TabularPOMDP(
        transitions=tuple(sparse.csr_array(rows(n_states, n_states)) for _ in range(n_actions)),
        observations=tuple(sparse.csr_array(rows(n_states, n_observations))
                           for _ in range(n_actions)),
        rewards=rng.uniform(-1.0, 1.0, size=(n_states, n_actions)),
        initial_belief=rng.dirichlet(np.ones(n_states)), discount=discount,
        states=tuple(f"s{i}" for i in range(n_states)),
        actions=tuple(f"a{i}" for i in range(n_actions)),
        observation_names=tuple(f"o{i}" for i in range(n_observations)))
