"""Optional bridge to the probabilistic model checker Storm, through stormpy (GPL-3.0).

``pip install uascma[verify]`` installs stormpy; nothing else in the package needs it. The
functions build Storm's explicit sparse models from our arrays (a DTMC from a chain's matrix, an
MDP from ``T[a, s, s']`` with one row group per state holding its available actions) and evaluate
PCTL queries on them, so that the linear solves of :mod:`uascma.pomdp.markov` can be checked
against an independent tool. Written against the stormpy 2.0 API (``stormpy.models``,
``stormpy.datastructures``, results read with ``get_value``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy import sparse

from uascma.errors import UascmaError


def stormpy_module() -> Any:
    """The imported ``stormpy``; :class:`UascmaError` with the install hint when it is absent."""
    try:
        import stormpy
    except ImportError:
        raise UascmaError("stormpy is not installed: pip install 'uascma[verify]' "
                          "(Storm's Python bindings, GPL-3.0)") from None
    return stormpy


def _labelling(stormpy: Any, n: int, labels: Mapping[str, np.ndarray], initial_state: int
               ) -> Any:
    labelling = stormpy.models.StateLabeling(n)
    labelling.add_label("init")
    labelling.add_label_to_state("init", int(initial_state))
    for name, mask in labels.items():
        labelling.add_label(name)
        for s in np.flatnonzero(mask):
            labelling.add_label_to_state(name, int(s))
    return labelling


def build_dtmc(transitions: np.ndarray | sparse.sparray, labels: Mapping[str, np.ndarray],
               initial_state: int, state_rewards: np.ndarray | None = None) -> Any:
    """A Storm DTMC from a row-stochastic ``(n, n)`` matrix, state labels and one state reward
    model called ``"reward"`` (collected on every visit)."""
    stormpy = stormpy_module()
    m = sparse.csr_array(transitions, dtype=float)
    matrix = stormpy.datastructures.build_sparse_matrix(m.toarray())
    components = stormpy.models.SparseModelComponents(
        transition_matrix=matrix,
        state_labeling=_labelling(stormpy, m.shape[0], labels, initial_state))
    if state_rewards is not None:
        components.reward_models = {"reward": stormpy.models.SparseRewardModel(
            optional_state_reward_vector=[float(r) for r in state_rewards])}
    return stormpy.models.SparseDtmc(components)


def build_mdp(transitions: np.ndarray, available: np.ndarray, labels: Mapping[str, np.ndarray],
              initial_state: int) -> Any:
    """A Storm MDP from ``T[a, s, s']`` keeping, for each state, only its available actions."""
    stormpy = stormpy_module()
    t = np.asarray(transitions, dtype=float)
    n_a, n_s, _ = t.shape
    rows: list[np.ndarray] = []
    groups: list[int] = []
    for s in range(n_s):
        groups.append(len(rows))
        rows.extend(t[a, s] for a in range(n_a) if available[s, a])
    matrix = stormpy.datastructures.build_sparse_matrix(np.array(rows), groups)
    components = stormpy.models.SparseModelComponents(
        transition_matrix=matrix, state_labeling=_labelling(stormpy, n_s, labels, initial_state))
    return stormpy.models.SparseMdp(components)


def exact_solver_environment() -> Any:
    """A Storm environment with direct solvers: sparse LU (Eigen) for linear systems and policy
    iteration for MDPs. Storm's default (value iteration to a relative 1e-6) would leave
    differences of that order against our linear solves."""
    from stormpy import environments

    env = environments.Environment()
    solver = env.solver()
    solver.set_linear_equation_solver_type(environments.EquationSolverType.EIGEN)
    solver.min_max().method = environments.MinMaxMethod.POLICY_ITERATION
    return env


def check(model: Any, formula: str, state: int | None = None) -> float:
    """The value of a PCTL query such as ``Pmax=? [F "failure"]`` in ``state`` (default: the
    initial state), with :func:`exact_solver_environment`."""
    stormpy = stormpy_module()
    prop = stormpy.parse_properties(formula)[0]
    result = stormpy.model_checking(model, prop, environment=exact_solver_environment())
    return float(result.get_value(int(model.initial_states[0]) if state is None else state))
