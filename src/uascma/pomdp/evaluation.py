"""Monte Carlo evaluation of an alpha-vector policy on a tabular POMDP (batched episodes).

:func:`simulate_policy` flies ``n`` episodes of a policy from the model's ``b0`` with a Bayes
belief and returns the mean discounted return and its standard error: a check of a solver's
claims that needs no second solver (a SARSOP policy's simulated value lies within its bounds up
to the standard error, as ``tests/test_sarsop.py`` checks on Tiger and random models). It is for
small models given as a :class:`~uascma.pomdp.tabular.TabularPOMDP` (dense arrays); the CMA's
own policies are simulated by the transition-matrix simulator (:mod:`uascma.tmat`).

:func:`simulate_sparse` is the same estimate for large models: each episode's belief keeps its
nonzero states only, its steps run compiled (:mod:`.evaluation_kernel`) and the episodes are
spread over threads. Its cost grows with the belief's support times the policy's vectors, not
with ``S^2`` (``benchmarks/bench_appl.py`` simulates the policies of the benchmark models with
it).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from uascma.compiled import use_compiled
from uascma.pomdp import evaluation_kernel
from uascma.pomdp.online import csr_cumulative
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.tabular import TabularPOMDP
from uascma.streams import splitmix64_outputs, stream, stream_word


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


def _row_values(matrix: sparse.sparray, ptr: np.ndarray) -> np.ndarray:
    """The probabilities of :func:`~uascma.pomdp.online.csr_cumulative`'s entries of
    ``matrix``, in its order (its column-0 entry of an empty row: 1)."""
    m = sparse.csr_array(matrix)
    m.eliminate_zeros()
    m.sort_indices()
    counts = np.diff(m.indptr)
    values = np.ones(int(ptr[-1]))
    offsets = np.arange(m.nnz) - np.repeat(m.indptr[:-1], counts)
    values[np.repeat(ptr[:-1], counts) + offsets] = m.data
    return values


def simulate_sparse(pomdp: TabularPOMDP, policy: AlphaVectorPolicy, n_episodes: int,
                    horizon: int, seed: int = 0, *, compiled: bool | None = None,
                    threads: int | None = None, memo_size: int = 1 << 18) -> PolicyEstimate:
    """:func:`simulate_policy`'s estimate with sparse beliefs, compiled, over threads.

    Each episode starts in a state drawn from ``b0``, acts with the vector best at its belief
    (as :meth:`AlphaVectorPolicy.actions`) and updates the belief by Bayes' rule over its
    nonzero states only; episode ``e`` draws from its own SplitMix64 stream, so the returns do
    not depend on ``threads`` (default: the CPUs this process may use, at most 8). The
    episodes differ from :func:`simulate_policy`'s (another generator), the estimate does not.
    A thread keeps the actions of up to ``memo_size`` beliefs it has met (about 32 bytes each),
    so a belief met again is not scored again: the returns are the same with any
    ``memo_size``. ``compiled=False`` runs the same loop interpreted (slow: for checks);
    ``None`` follows ``UASCMA_KERNELS`` (:func:`uascma.compiled.use_compiled`).
    """
    if n_episodes < 2:
        raise ValueError(f"n_episodes must be >= 2 (a standard error), got {n_episodes}")
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    if memo_size < 1:
        raise ValueError(f"memo_size must be >= 1, got {memo_size}")
    slots = 1 << max(2, int(np.ceil(np.log2(4 * memo_size / 3))))
    if policy.alphas.shape[1] != pomdp.n_states:
        raise ValueError(f"the policy has {policy.alphas.shape[1]} states, the model "
                         f"{pomdp.n_states}")
    kernel = (evaluation_kernel.COMPILED if use_compiled(compiled)
              else evaluation_kernel.PYTHON)["episodes"]
    stacked_t = sparse.vstack(list(pomdp.transitions), format="csr")
    t_rows = csr_cumulative(stacked_t)
    model = evaluation_kernel.Model(
        t_rows, _row_values(stacked_t, t_rows.ptr),
        csr_cumulative(sparse.vstack(list(pomdp.observations), format="csr")),
        np.ascontiguousarray(pomdp.dense_observations(), dtype=np.float64),
        np.ascontiguousarray(pomdp.rewards, dtype=np.float64), float(pomdp.discount))
    alphas_t = np.ascontiguousarray(policy.alphas.T, dtype=np.float64)
    vectors = evaluation_kernel.Policy(alphas_t,
                                       np.ascontiguousarray(policy.alpha_actions, dtype=np.int64))
    b0 = np.asarray(pomdp.initial_belief, dtype=np.float64)
    b0_idx = np.flatnonzero(b0 > 0.0).astype(np.int64)
    b0_val = b0[b0_idx] / b0[b0_idx].sum()
    b0_cum = np.cumsum(b0_val)
    b0_cum[-1] = np.inf
    start = evaluation_kernel.Start(b0_idx, b0_val, b0_cum)
    seeds = splitmix64_outputs(stream_word(seed, "pomdp", "sparse-policy-evaluation"),
                               n_episodes)
    returns = np.zeros(n_episodes)
    n_s, n_k = pomdp.n_states, alphas_t.shape[1]
    if threads is None:
        threads = min(8, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                      else os.cpu_count() or 1)
    chunks = max(1, min(int(threads), n_episodes)) if use_compiled(compiled) else 1
    bounds = np.linspace(0, n_episodes, chunks + 1).astype(int)

    def run(i: int) -> None:
        work = evaluation_kernel.Work(
            belief=np.zeros(n_s), nxt=np.zeros(n_s), scores=np.zeros(n_k),
            support=np.zeros(n_s, dtype=np.int64), next_support=np.zeros(n_s, dtype=np.int64),
            seen=np.zeros(n_s, dtype=np.int64), memo_keys=np.zeros((slots, 2), dtype=np.uint64),
            memo_actions=np.full(slots, -1, dtype=np.int64),
            memo_used=np.zeros(1, dtype=np.int64))
        with np.errstate(over="ignore"):  # the interpreted hashes wrap modulo 2**64
            kernel(int(bounds[i]), int(bounds[i + 1]), seeds, model, vectors, start,
                   int(horizon), returns, work)

    if chunks == 1:
        run(0)
    else:
        with ThreadPoolExecutor(chunks) as pool:
            list(pool.map(run, range(chunks)))
    return PolicyEstimate(float(returns.mean()),
                          float(returns.std(ddof=1) / np.sqrt(n_episodes)), n_episodes, horizon)
