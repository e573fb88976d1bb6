"""POMCP: per-decision speed (compiled against the interpreted loops) and convergence to SARSOP.

    python benchmarks/bench_pomcp.py [--speed-only] [--seeds 20] [--episodes 60]
                                     [--figure docs/figures/pomcp_convergence.png]
    python benchmarks/bench_pomcp.py --agreement-only

1. Speed. One decision from the initial belief and from beliefs met along a simulated flight of
   the CMA POMDP (P_o 0.8, battery P), 1000 simulations, the default settings of ``pomcp``:
   the median wall time of the compiled search (numba) and of the same loops interpreted
   (``compiled=False``: the same source, run by CPython) in the same process, and the ratio.
   The same for Tiger. A warm-up search loads the compiled kernels from their cache first.
2. Convergence. For Tiger and the CMA POMDP (P_o 0.8, battery P; P_o 0.6, battery P), against
   the number of simulations per decision: the root value estimate at ``b0`` (mean and standard
   error over ``--seeds`` searches) and the Monte Carlo discounted return of ``--episodes``
   episodes played by the POMCP agent (particle belief, the model's own dynamics, until a
   terminal state or ``discount**t < 1e-3``), with SARSOP's [lower, upper] bound at ``b0``
   (precision 1e-3, timeout 60 s) as a band. The figure goes to ``--figure``.
3. ``--agreement-only``: on the CMA model (P_o 0.8, battery P), the root Q-values at ``b0``
   with and without the MDP prior, and how many of POMCP's decisions over beliefs met in
   flights differ from SARSOP's for three exploration constants (the choice of the default).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from uascma.model.config import load_model_config
from uascma.model.pomdp import build_cma_pomdp
from uascma.model.states import END_STATES
from uascma.policies.build import (
    DEFAULT_POMCP_EXPLORATION,
    DEFAULT_POMCP_PRIOR_VISITS,
    DEFAULT_POMCP_SIMULATIONS,
)
from uascma.pomdp.pomcp import POMCPAgent, POMCPPlanner, POMCPSettings, stream_seed
from uascma.pomdp.toy_models import tiger_pomdp

CMA_CELLS = ((0.8, "P"), (0.6, "P"))


def cma_model(p_obs: float, battery: str):
    return build_cma_pomdp(load_model_config(), p_obs=p_obs, battery=battery)


def flying_mask(model) -> np.ndarray | None:
    if "E" not in model.states:
        return None
    return np.array([s not in END_STATES for s in model.states])


def settings_for(model, **kw) -> POMCPSettings:
    """The ``pomcp`` policy's defaults for the CMA model; plain POMCP for Tiger (where the
    MDP's Q-values, ~200, are no useful prior)."""
    prior = DEFAULT_POMCP_PRIOR_VISITS if "E" in model.states else 0
    exploration = DEFAULT_POMCP_EXPLORATION if "E" in model.states else 20.0
    base = {"simulations": DEFAULT_POMCP_SIMULATIONS, "prior_visits": prior,
            "exploration": exploration}
    base.update(kw)
    return POMCPSettings(**base)


def flight_beliefs(model, n: int, seed: int) -> list[np.ndarray]:
    """``n`` beliefs met along flights of the model under the MDP policy (exact filter)."""
    from uascma.pomdp.mdpsolvers import ValueIteration
    from uascma.pomdp.updater import DiscreteUpdater

    rng = np.random.default_rng(seed)
    actions = ValueIteration().solve(model.underlying_mdp()).actions
    t, o = model.dense_transitions(), model.dense_observations()
    updater = DiscreteUpdater(t, o, flying_mask(model))
    terminal = set(model.terminal)
    out = []
    while len(out) < n:
        s = int(rng.choice(model.n_states, p=model.initial_belief))
        b = model.initial_belief.copy()
        for _ in range(200):
            out.append(b.copy())
            a = int(actions[int(np.argmax(b))])
            s = int(rng.choice(model.n_states, p=t[a, s]))
            z = int(rng.choice(model.n_observations, p=o[a, s]))
            if s in terminal or (flying_mask(model) is not None and not flying_mask(model)[s]):
                break
            b = updater.update(b, a, z)
    return out[:n]


def time_decisions(planner: POMCPPlanner, beliefs: list[np.ndarray]) -> list[float]:
    times = []
    for k, b in enumerate(beliefs):
        r = planner.search(b, seed=stream_seed(99, k))
        times.append(r.seconds)
    return times


def speed(args) -> None:
    print(f"load average before: {os.getloadavg()}")
    for name, model in (("CMA P_o 0.8 battery P", cma_model(0.8, "P")), ("Tiger", tiger_pomdp())):
        beliefs = flight_beliefs(model, args.decisions, seed=1) if "E" in model.states else \
            [model.initial_belief] * args.decisions
        fast = POMCPPlanner(model, settings_for(model))
        slow = POMCPPlanner(model, settings_for(model, compiled=False))
        fast.search(model.initial_belief, seed=0)  # warm-up: load the compiled kernels
        t_fast = time_decisions(fast, beliefs)
        t_slow = time_decisions(slow, beliefs[: args.slow_decisions])
        med_f, med_s = float(np.median(t_fast)), float(np.median(t_slow))
        print(f"{name}: {DEFAULT_POMCP_SIMULATIONS} simulations per decision: compiled median "
              f"{1e3 * med_f:.2f} ms (max {1e3 * max(t_fast):.2f} ms over {len(t_fast)} "
              f"decisions), interpreted median {1e3 * med_s:.1f} ms (over {len(t_slow)}), "
              f"ratio {med_s / med_f:.0f}x", flush=True)
    print(f"load average after: {os.getloadavg()}")


def sarsop_bounds(model) -> tuple[float, float]:
    from uascma.pomdp.sarsop import SARSOPSolver

    SARSOPSolver().solve(tiger_pomdp())  # warm-up: load the compiled kernels
    _, info = SARSOPSolver(precision=1e-3, timeout=60.0).solve_info(model)
    return float(info.lower), float(info.upper)


def episode_return(agent: POMCPAgent, model, rng: np.random.Generator, t, o, horizon: int
                   ) -> float:
    agent.reset()
    s = int(rng.choice(model.n_states, p=model.initial_belief))
    g, w = 0.0, 1.0
    terminal = set(model.terminal)
    for _ in range(horizon):
        if s in terminal:
            break
        a = agent.act()
        g += w * model.rewards[s, a]
        w *= model.discount
        s = int(rng.choice(model.n_states, p=t[a, s]))
        z = int(rng.choice(model.n_observations, p=o[a, s]))
        agent.update(a, z)
    return g


def convergence(args) -> dict:
    models = [("Tiger", tiger_pomdp())] + [(f"CMA P_o {p} battery {b}", cma_model(p, b))
                                          for p, b in CMA_CELLS]
    budgets = [int(x) for x in args.budgets.split(",")]
    results = {}
    for name, model in models:
        lo, hi = sarsop_bounds(model)
        print(f"{name}: SARSOP bounds at b0 [{lo:.4f}, {hi:.4f}]", flush=True)
        t, o = model.dense_transitions(), model.dense_observations()
        horizon = math.ceil(math.log(1e-3) / math.log(model.discount))
        rows = []
        for n in budgets:
            planner = POMCPPlanner(model, settings_for(model, simulations=n))
            start = time.perf_counter()
            values = [planner.search(model.initial_belief, seed=stream_seed(1, k)).value
                      for k in range(args.seeds)]
            returns = []
            if n <= args.max_episode_budget:
                agent = POMCPAgent(POMCPPlanner(model, settings_for(model, simulations=n,
                                                                    seed=n)),
                                   keep=flying_mask(model))
                rng = np.random.default_rng(n)
                returns = [episode_return(agent, model, rng, t, o, horizon)
                           for _ in range(args.episodes)]
            row = (n, float(np.mean(values)), float(np.std(values, ddof=1) /
                                                    math.sqrt(len(values))),
                   float(np.mean(returns)) if returns else math.nan,
                   float(np.std(returns, ddof=1) / math.sqrt(len(returns))) if returns
                   else math.nan)
            rows.append(row)
            print(f"  {n:>7} sims: root value {row[1]:.4f} +- {row[2]:.4f}, MC return "
                  f"{row[3]:.4f} +- {row[4]:.4f} ({len(returns)} episodes) "
                  f"[{time.perf_counter() - start:.0f} s]", flush=True)
        results[name] = {"bounds": (lo, hi), "rows": rows}
    return results


def figure(results: dict, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.2 * len(results), 3.6), layout="constrained")
    axes = fig.subplots(1, len(results))
    for ax, (name, res) in zip(np.atleast_1d(axes), results.items(), strict=True):
        lo, hi = res["bounds"]
        rows = np.array(res["rows"])
        ax.axhspan(lo, hi, color="tab:green", alpha=0.3, label="SARSOP [lower, upper]")
        ax.axhline(lo, color="tab:green", lw=0.8)
        ax.axhline(hi, color="tab:green", lw=0.8)
        ax.errorbar(rows[:, 0], rows[:, 1], yerr=2 * rows[:, 2], marker="o", ms=3,
                    capsize=2, label="root value estimate (2 SE)")
        ok = np.isfinite(rows[:, 3])
        ax.errorbar(rows[ok, 0], rows[ok, 3], yerr=2 * rows[ok, 4], marker="s", ms=3,
                    capsize=2, label="Monte Carlo return (2 SE)")
        ax.set_xscale("log")
        ax.set_xlabel("simulations per decision")
        ax.set_ylabel("discounted value at b0")
        ax.set_title(name, fontsize=10)
        top = np.nanmax(np.r_[rows[:, 1] + 2 * rows[:, 2], hi])
        bottom = np.nanmin(np.r_[rows[ok, 3] - 2 * rows[ok, 4], rows[:, 1], lo])
        pad = 0.05 * (top - bottom)
        ax.set_ylim(bottom - pad, top + pad)
    np.atleast_1d(axes)[0].legend(fontsize=7, loc="best")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def agreement(args) -> None:
    """How the prior and ``c`` change POMCP's choices on the CMA model (P_o 0.8, battery P):
    the root ``Q`` at ``b0``, and the decisions that differ from SARSOP's over beliefs met in
    flights (and the sum of SARSOP's value lost by them, from its alpha vectors)."""
    from uascma.policies.policies import AlphaVectorBeliefPolicy
    from uascma.pomdp.sarsop import SARSOPSolver

    model = cma_model(0.8, "P")
    alpha = SARSOPSolver(precision=1e-3, timeout=60.0).solve(model)
    sarsop = AlphaVectorBeliefPolicy(alpha, model.available)

    def action_values(b: np.ndarray) -> np.ndarray:
        return np.array([(alpha.alphas[alpha.alpha_actions == a] @ b).max()
                         if (alpha.alpha_actions == a).any() else -np.inf
                         for a in range(model.n_actions)])

    print(f"SARSOP at b0: {np.round(action_values(model.initial_belief), 3)} "
          f"({', '.join(model.actions)})")
    for prior in (0, DEFAULT_POMCP_PRIOR_VISITS):
        for n in (1000, 10_000):
            r = POMCPPlanner(model, POMCPSettings(simulations=n, prior_visits=prior,
                                                  exploration=None)).search(
                model.initial_belief, seed=3)
            print(f"root Q at b0, prior {prior}, c 0.78, {n} simulations: "
                  f"{np.round(r.q_values, 3)}")
    beliefs = flight_beliefs(model, args.agreement_beliefs, seed=4)
    chosen = [int(sarsop.actions(None, b[None], None)[0]) for b in beliefs]
    for c in (None, 2.0, DEFAULT_POMCP_EXPLORATION):
        planner = POMCPPlanner(model, settings_for(model, exploration=c))
        differ, lost = 0, 0.0
        for k, b in enumerate(beliefs):
            a = planner.search(b, seed=k).action
            if a != chosen[k]:
                v = action_values(b)
                differ += 1
                lost += float(v.max() - v[a])
        print(f"c = {planner.exploration:.3g}: {differ} of {len(beliefs)} decisions differ from "
              f"SARSOP's (SARSOP value lost {lost:.3f})", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed-only", action="store_true")
    parser.add_argument("--decisions", type=int, default=60,
                        help="decisions timed on the compiled path")
    parser.add_argument("--slow-decisions", type=int, default=5,
                        help="decisions timed on the interpreted path")
    parser.add_argument("--budgets", default="10,30,100,300,1000,3000,10000,30000")
    parser.add_argument("--seeds", type=int, default=20, help="searches per budget")
    parser.add_argument("--episodes", type=int, default=60, help="episodes per budget")
    parser.add_argument("--max-episode-budget", type=int, default=3000,
                        help="largest budget that also plays episodes")
    parser.add_argument("--figure", type=Path, default=Path("docs/figures/pomcp_convergence.png"))
    parser.add_argument("--agreement-only", action="store_true",
                        help="only the prior / exploration comparison with SARSOP")
    parser.add_argument("--agreement-beliefs", type=int, default=400)
    args = parser.parse_args(argv)
    print(time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), f"python {sys.version.split()[0]}")
    if args.agreement_only:
        agreement(args)
        return 0
    speed(args)
    if args.speed_only:
        return 0
    results = convergence(args)
    figure(results, args.figure)
    print(f"load average at the end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
