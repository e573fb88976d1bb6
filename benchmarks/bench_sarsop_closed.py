"""What the greedy policy of SARSOP's lower bound earns: the pruned set against the closed set.

SARSOP returns alpha vectors; a user flies their greedy policy. Each vector is the value of a
plan whose successors are other vectors; the pruning keeps the vectors best at the sampled
beliefs and can drop a successor that was the only one good at a belief never sampled, so the
pruned set's greedy policy may earn less than the bound it reports. The closed set
(``SARSOPSolver(closed_policy=True)``, the default) adds every vector the kept ones' plans
reach, which guarantees the bound. Both come from the same search: the closed solve runs to
the time limit, the pruned one to the same number of trials.

For each model: the vectors of each set, the lower bound at ``b0``, the simulated return of
each greedy policy (mean and 95 % interval over the same episodes, truncated where the rest
can move a return by at most 1e-3 reward units, or at ``--max-horizon`` with that bound
shown), the share of the beliefs reached by the closed policy's episodes at which the two
policies decide differently (beliefs on the model's declared terminal states left out: there
the episode is over and every action is the same), and the time of one decision (``actions``
on one belief).

Usage::

    .venv/bin/python benchmarks/bench_sarsop_closed.py [--timeout 10] [--episodes 1000]
    .venv/bin/python benchmarks/bench_sarsop_closed.py --quick
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from uascma.model.pomdp import build_cma_pomdp
from uascma.pomdp.cassandra import read_pomdp
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.sarsop import SARSOPSolver
from uascma.pomdp.tabular import TabularPOMDP
from uascma.streams import stream

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data"
#: vendored benchmark models (tests/data/SOURCES.md)
FILES = ("tiger.pomdp", "4x3.95.POMDP", "aloha.10.POMDP", "RockSample_4_4.pomdp",
         "mini-hall2.pomdp")
#: the CMA POMDP's cells
CMA_CELLS = ((0.6, "P"), (0.8, "P"), (0.6, "G"), (1.0, "G"))


def _horizon(pomdp: TabularPOMDP, max_horizon: int) -> tuple[int, float]:
    """Steps after which the rest moves a return by at most 1e-3 (capped), and that bound."""
    rewards = np.asarray(pomdp.rewards)
    worst = float(np.max(np.abs(rewards))) / (1.0 - pomdp.discount)
    need = 1 if worst <= 1e-3 else math.ceil(math.log(1e-3 / worst) / math.log(pomdp.discount))
    horizon = min(need, max_horizon)
    return horizon, pomdp.discount ** horizon * worst


def _episodes(pomdp: TabularPOMDP, flown: AlphaVectorPolicy, other: AlphaVectorPolicy,
              n: int, horizon: int, seed: int) -> tuple[np.ndarray, int, int]:
    """Discounted returns of ``flown`` over ``n`` episodes, and at how many of the beliefs they
    reach before the episode is over ``other`` decides differently (of how many)."""
    rng = stream(seed, "benchmarks", "sarsop-closed")
    t, o = pomdp.dense_transitions(), pomdp.dense_observations()
    r = np.asarray(pomdp.rewards)
    b0 = np.asarray(pomdp.initial_belief, dtype=float)
    beliefs = np.tile(b0 / b0.sum(), (n, 1))
    states = rng.choice(b0.shape[0], size=n, p=b0 / b0.sum())
    live = np.ones(b0.shape[0], dtype=bool)
    live[list(pomdp.terminal)] = False
    returns, weight, differ, reached = np.zeros(n), 1.0, 0, 0
    for _ in range(horizon):
        actions = flown.actions(beliefs)
        on = beliefs[:, live].sum(axis=1) > 1e-12
        differ += int(np.count_nonzero((other.actions(beliefs) != actions) & on))
        reached += int(np.count_nonzero(on))
        returns += weight * r[states, actions]
        cum = np.cumsum(t[actions, states], axis=1)
        states = np.minimum((cum < rng.random((n, 1))).sum(axis=1), cum.shape[1] - 1)
        cum = np.cumsum(o[actions, states], axis=1)
        obs = np.minimum((cum < rng.random((n, 1))).sum(axis=1), cum.shape[1] - 1)
        beliefs = np.einsum("ns,nst->nt", beliefs, t[actions]) * o[actions, :, obs]
        beliefs /= beliefs.sum(axis=1, keepdims=True)
        weight *= pomdp.discount
    return returns, differ, reached


def _decision_us(policy: AlphaVectorPolicy, belief: np.ndarray, repeats: int = 200) -> float:
    start = time.perf_counter()
    for _ in range(repeats):
        policy.actions(belief[None, :])
    return (time.perf_counter() - start) / repeats * 1e6


def _interval(returns: np.ndarray) -> str:
    half = 1.96 * returns.std(ddof=1) / math.sqrt(returns.shape[0])
    mean = returns.mean()
    return f"{mean:.4f} [{mean - half:.4f}, {mean + half:.4f}]"


def row(name: str, pomdp: TabularPOMDP, timeout: float, episodes: int, max_horizon: int,
        seed: int) -> dict[str, Any]:
    """One model's figures (see the module's docstring)."""
    closed, info = SARSOPSolver(precision=1e-3, timeout=timeout).solve_info(pomdp)
    pruned, pruned_info = SARSOPSolver(precision=1e-3, max_trials=info.iterations,
                                       closed_policy=False).solve_info(pomdp)
    horizon, tail = _horizon(pomdp, max_horizon)
    closed_returns, differ, reached = _episodes(pomdp, closed, pruned, episodes, horizon, seed)
    pruned_returns, _, _ = _episodes(pomdp, pruned, closed, episodes, horizon, seed)
    b0 = np.asarray(pomdp.initial_belief, dtype=float)
    return {"model": name, "pruned": pruned.n_vectors, "closed": closed.n_vectors,
            "lower": info.lower, "pruned_lower": pruned_info.lower, "upper": info.upper,
            "horizon": horizon, "tail": tail,
            "pruned_return": _interval(pruned_returns), "closed_return": _interval(closed_returns),
            "pruned_mean": float(pruned_returns.mean()),
            "closed_mean": float(closed_returns.mean()),
            "differ": differ / max(reached, 1),
            "pruned_us": _decision_us(pruned, b0), "closed_us": _decision_us(closed, b0)}


def models(quick: bool) -> list[tuple[str, TabularPOMDP]]:
    """The models measured: the vendored files, then the CMA cells (quick: two files, one cell)."""
    chosen = []
    for name in (FILES[1:3] if quick else FILES):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            chosen.append((name, read_pomdp(DATA / name)))
    for p_obs, battery in CMA_CELLS[:1] if quick else CMA_CELLS:
        chosen.append((f"cma_p{p_obs:g}_{battery}", build_cma_pomdp(p_obs=p_obs,
                                                                     battery=battery)))
    return chosen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds per solve")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--max-horizon", type=int, default=6000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--quick", action="store_true",
                        help="two files and one CMA cell, 1 s solves, 100 episodes")
    args = parser.parse_args()
    if args.quick:
        args.timeout, args.episodes = 1.0, 100
    load = os.getloadavg()[0]
    print(f"# bench_sarsop_closed: Python {platform.python_version()}, numpy {np.__version__}, "
          f"load average {load:.2f}, {args.timeout:g} s solves, {args.episodes} episodes")
    print("| model | vectors pruned / closed | lower / upper | horizon (rest at most) | "
          "pruned return [95 % CI] | closed return [95 % CI] | decisions differ | "
          "decision us pruned / closed |")
    print("|---|---:|---|---:|---|---|---:|---:|")
    for name, pomdp in models(args.quick):
        r = row(name, pomdp, args.timeout, args.episodes, args.max_horizon, args.seed)
        print(f"| {r['model']} | {r['pruned']} / {r['closed']} | {r['lower']:.4f} / "
              f"{r['upper']:.4f} | {r['horizon']} ({r['tail']:.2g}) | {r['pruned_return']} | "
              f"{r['closed_return']} | {100 * r['differ']:.2f} % | "
              f"{r['pruned_us']:.0f} / {r['closed_us']:.0f} |", flush=True)
    print(f"# load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
