"""The models :mod:`uascma.pomdp.toy_models` builds in code: Tiger is the vendored file's model
(``tests/data/tiger.pomdp``, written for this project from the 1998 paper's definition,
``tests/data/SOURCES.md``), and the random models are valid and reproducible."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse

from benchfiles import VENDORED
from uascma.pomdp.cassandra import read_pomdp
from uascma.pomdp.tabular import TabularPOMDP, check_pomdp
from uascma.pomdp.toy_models import random_pomdp, tiger_pomdp


def same_model(a: TabularPOMDP, b: TabularPOMDP, atol: float = 0.0) -> bool:
    """Every name and number the .pomdp format carries is equal, the probabilities within
    ``atol`` (0: exactly)."""
    return (a.states == b.states and a.actions == b.actions
            and a.observation_names == b.observation_names and a.discount == b.discount
            and np.array_equal(a.initial_belief, b.initial_belief)
            and np.array_equal(a.rewards, b.rewards)
            and all(x.shape == y.shape
                    and np.allclose(sparse.csr_array(x).toarray(), sparse.csr_array(y).toarray(),
                                    rtol=0.0, atol=atol)
                    for xs, ys in ((a.transitions, b.transitions),
                                   (a.observations, b.observations))
                    for x, y in zip(xs, ys, strict=True)))


def test_tiger_is_the_vendored_file():
    vendored = read_pomdp(VENDORED / "tiger.pomdp")
    assert "tiger.pomdp" in (VENDORED / "SOURCES.md").read_text()  # its source is recorded
    # the builder's wrong-hearing probability is 1 - 0.85, which in binary is 0.15 plus one unit
    # in the last place; the file's 0.15 reads as the double nearest 0.15: equal to 1e-16
    assert same_model(tiger_pomdp(), vendored, atol=1e-16)
    built = tiger_pomdp().observations[0].toarray()
    assert built[0, 1] == 1 - 0.85 and vendored.observations[0].toarray()[0, 1] == 0.15
    # the comparison can fail: another accuracy or discount is another model
    assert not same_model(tiger_pomdp(listen_accuracy=0.8), vendored)
    assert not same_model(tiger_pomdp(discount=0.9), vendored)


@pytest.mark.parametrize("seed", range(5))
def test_random_models_are_valid_and_reproducible(seed):
    a = random_pomdp(np.random.default_rng(seed), n_states=4, n_actions=3, n_observations=2)
    b = random_pomdp(np.random.default_rng(seed), n_states=4, n_actions=3, n_observations=2)
    check_pomdp(a)
    assert same_model(a, b)
    assert (a.n_states, a.n_actions, a.n_observations) == (4, 3, 2)
