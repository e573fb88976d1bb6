"""The online planners against SARSOP's bounds: return and time per decision.

    python benchmarks/bench_online.py [--episodes 200] [--models tiger,rocksample,cma]
                                      [--planners sarsop,pomcp,despot,pomcpow]
                                      [--scales 1] [--seconds S] [--sarsop-timeout 30]
                                      [--out table.md] [--quick]

For each model (Tiger; RockSample(5,7) from tests/data; the CMA POMDP at P_o 0.6 and 0.8 with
battery G, M and P) SARSOP is solved first (precision 1e-3, ``--sarsop-timeout``): its lower
and upper bound at ``b0``. Then each online planner plays ``--episodes`` episodes in the
model's own dynamics with the exact Bayes belief (:class:`uascma.pomdp.online.ExactBeliefAgent`,
conditioned on the flight going on for the CMA model), each until a terminal state or the step
where ``discount**t`` falls below 1e-3 (a tail of at most 0.1 % of the value): the mean
discounted return, its standard error, the margin ``(return - SARSOP lower) / SE`` and the
median and largest wall time of a decision (one core: the planners are single-threaded).
"Within 1 SE" means the return is at least SARSOP's lower bound minus one standard error.

Settings: every planner at its defaults with a fixed budget per decision (:data:`BUDGETS`, per
planner and model; ``--budgets`` sets one per planner for every model), POMCP with the
``pomcp`` policy's CMA defaults (MDP prior, ``c`` = 4) on the CMA model and plain POMCP
(``c`` = 20) elsewhere, as ``benchmarks/bench_pomcp.py``; POMCPOW with
the CMA's ``c`` = 4 on the CMA model (its one-step reward range, 1.57, starves NoOp there as it
does POMCP's, ``uascma.names.DEFAULT_POMCP_EXPLORATION``).
``--scales 0.25,1,4`` plays every planner at each multiple of its budget (return against time
per decision). ``--seconds 0.04`` gives every online planner a wall-time budget per decision
instead of a count (each searches until the time is spent, so a decision's time is bounded by
construction and what varies is the work done in it, with the machine's load). ``--quick`` runs
two Tiger episodes per planner with tiny budgets and a 2 s SARSOP: what the test suite runs
(the table's shape, not its numbers).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RS57 = ROOT / "tests" / "data" / "RockSample_5_7.pomdp.gz"
CMA_CELLS = tuple((p, b) for p in (0.6, 0.8) for b in ("G", "M", "P"))
PLANNERS = ("sarsop", "pomcp", "despot", "pomcpow")
#: per-decision budgets of the table (simulations; DESPOT: trials of its 500 scenarios), per
#: model: each chosen to keep a decision under 50 ms on this machine's one core
BUDGETS = {"sarsop": {}, "pomcp": {"tiger": 1000, "rocksample": 1000, "cma": 1000},
           "despot": {"tiger": 300, "rocksample": 50, "cma": 50},
           "pomcpow": {"tiger": 5000, "rocksample": 5000, "cma": 2000}}


def kind(model) -> str:
    """``cma``, ``rocksample`` or ``tiger``: which row of :data:`BUDGETS` a model takes."""
    if "E" in model.states:
        return "cma"
    return "rocksample" if model.n_states > 2 else "tiger"


def models(names: list[str]) -> list[tuple[str, object]]:
    from uascma.pomdp.toy_models import tiger_pomdp

    out: list[tuple[str, object]] = []
    for name in names:
        if name == "tiger":
            out.append(("Tiger", tiger_pomdp()))
        elif name == "rocksample":
            import gzip

            from uascma.pomdp.cassandra import parse_pomdp

            out.append(("RockSample(5,7)", parse_pomdp(gzip.open(RS57, "rt").read())))
        elif name == "cma":
            from uascma.model.config import load_model_config
            from uascma.model.pomdp import build_cma_pomdp

            config = load_model_config()
            for p, b in CMA_CELLS:
                out.append((f"CMA P_o {p} battery {b}",
                            build_cma_pomdp(config, p_obs=p, battery=b)))
        else:
            raise SystemExit(f"bench_online: unknown model {name!r} (tiger, rocksample, cma)")
    return out


def keep_mask(model) -> np.ndarray | None:
    from uascma.model.states import END_STATES

    if "E" not in model.states:
        return None
    return np.array([s not in END_STATES for s in model.states])


class SARSOPAgent:
    """SARSOP's policy played like the online agents: the action of the best vector at the
    exact belief (the reference row, and the other half of the paired differences)."""

    def __init__(self, policy, model, keep):
        from uascma.pomdp.updater import DiscreteUpdater

        self.policy = policy
        self.model = model
        self._updater = DiscreteUpdater.for_pomdp(model, keep)
        self.belief = np.asarray(model.initial_belief, dtype=float)

    def reset(self) -> None:
        self.belief = np.asarray(self.model.initial_belief, dtype=float)

    def act(self) -> int:
        return int(self.policy.action(self.belief))

    def update(self, action: int, observation: int) -> None:
        self.belief = self._updater.update(self.belief, action, observation)


def planner(name: str, model, budget: int | None, seed: int, seconds: float | None = None,
            scenarios: int | None = None):
    """The online planner ``name`` of ``model``: ``budget`` simulations (DESPOT: trials) per
    decision, or, with ``seconds``, that wall time per decision and no count; ``scenarios``:
    DESPOT's ``K`` (``None``: its default)."""
    from uascma.names import DEFAULT_POMCP_EXPLORATION, DEFAULT_POMCP_PRIOR_VISITS
    from uascma.pomdp.despot import DESPOTPlanner, DESPOTSettings
    from uascma.pomdp.pomcp import POMCPPlanner, POMCPSettings
    from uascma.pomdp.pomcpow import POMCPOWPlanner, POMCPOWSettings

    if name == "pomcp":
        cma = "E" in model.states
        return POMCPPlanner(model, POMCPSettings(
            simulations=None if seconds else budget, seconds=seconds, belief="exact", seed=seed,
            prior_visits=DEFAULT_POMCP_PRIOR_VISITS if cma else 0,
            exploration=DEFAULT_POMCP_EXPLORATION if cma else 20.0))
    if name == "despot":
        extra = {} if scenarios is None else {"scenarios": scenarios}
        return DESPOTPlanner(model, DESPOTSettings(trials=None if seconds else budget,
                                                   seconds=seconds, seed=seed, **extra))
    if name == "pomcpow":  # the CMA's exploration constant, as pomcp's (uascma.names)
        return POMCPOWPlanner(model, POMCPOWSettings(
            simulations=None if seconds else budget, seconds=seconds, seed=seed,
            exploration=DEFAULT_POMCP_EXPLORATION if "E" in model.states else None))
    raise SystemExit(f"bench_online: unknown planner {name!r} ({', '.join(PLANNERS)})")


def sarsop(model, timeout: float):
    """SARSOP's policy and its bounds at ``b0`` (precision 1e-3)."""
    from uascma.pomdp.sarsop import SARSOPSolver

    policy, info = SARSOPSolver(precision=1e-3, timeout=timeout).solve_info(model)
    return policy, float(info.lower), float(info.upper), float(info.time_s)


def run(args) -> list[dict]:
    from uascma.pomdp.online import ExactBeliefAgent, play_episode

    rows = []
    override = {}
    for item in args.budgets.split(",") if args.budgets else []:
        key, value = item.split("=")
        override[key] = int(value)
    scales = [float(x) for x in args.scales.split(",")]
    for mname, model in models(args.models.split(",")):
        base = {p: override.get(p, BUDGETS[p].get(kind(model), 0)) for p in BUDGETS}
        policy, lo, hi, t_sarsop = sarsop(model, args.sarsop_timeout)
        print(f"{mname}: SARSOP [{lo:.4f}, {hi:.4f}] in {t_sarsop:.1f} s", flush=True)
        reference = None
        runs = [(p, 1.0) for p in args.planners.split(",") if p == "sarsop"] + [
            (p, k) for p in args.planners.split(",") if p != "sarsop" for k in scales]
        for pname, scale in runs:
            budgets = {p: max(1, round(b * scale)) for p, b in base.items()}
            if pname == "sarsop":
                agent = SARSOPAgent(policy, model, keep_mask(model))
            else:
                p = planner(pname, model, budgets[pname], seed=args.seed,
                            seconds=args.seconds, scenarios=args.despot_scenarios)
                agent = ExactBeliefAgent(p, keep_mask(model))
                p.search(model.initial_belief, 0)  # warm-up: load the kernels
            start = time.perf_counter()
            returns, times = [], []
            for e in range(args.episodes):  # episode e's true states: its own stream
                episode = play_episode(agent, model, np.random.default_rng([args.seed, e]),
                                       tolerance=1e-3)
                returns.append(episode.discounted_return)
                times.extend(episode.decision_seconds)
            g = np.asarray(returns)
            if pname == "sarsop":
                reference = g
            se = float(g.std(ddof=1) / math.sqrt(len(g))) if len(g) > 1 else math.nan
            row = {"model": mname, "planner": pname, "budget": budgets[pname],
                   "seconds": args.seconds,
                   "sarsop_lower": lo, "sarsop_upper": hi, "mean": float(g.mean()), "se": se,
                   "margin": (float(g.mean()) - lo) / se if se and se > 0 else math.nan,
                   "median_ms": 1e3 * float(np.median(times)) if times else math.nan,
                   "max_ms": 1e3 * float(np.max(times)) if times else math.nan,
                   "episodes": len(g), "decisions": len(times),
                   "wall_s": time.perf_counter() - start,
                   "paired": math.nan, "paired_se": math.nan,
                   "scenarios": args.despot_scenarios if pname == "despot" else None}
            if reference is not None and pname != "sarsop" and len(g) > 1:
                d = g - reference
                row["paired"] = float(d.mean())
                row["paired_se"] = float(d.std(ddof=1) / math.sqrt(len(d)))
            row["within_1se"] = bool(row["mean"] + se >= lo) if se == se else False
            rows.append(row)
            label = ("offline" if pname == "sarsop" else f"{1e3 * args.seconds:g} ms"
                     if args.seconds else budgets[pname])
            print(f"  {pname:>8} ({label}): {row['mean']:.3f} +- {se:.3f} "
                  f"(margin {row['margin']:+.2f} SE; minus SARSOP's policy {row['paired']:+.3f} "
                  f"+- {row['paired_se']:.3f}), decision median {row['median_ms']:.2f} ms "
                  f"max {row['max_ms']:.2f} ms, {len(times)} decisions in {row['wall_s']:.0f} s",
                  flush=True)
    return rows


def table(rows: list[dict]) -> str:
    lines = ["| model | planner | budget | return +- SE | SARSOP [lower, upper] | margin (SE) "
             "| within 1 SE | minus SARSOP's policy (paired) | decision median / max (ms) |",
             "|---|---|---:|---:|---|---:|---|---:|---:|"]
    for r in rows:
        unit = {"despot": " trials", "sarsop": ""}.get(r["planner"], " sims")
        budget = ("offline" if r["planner"] == "sarsop"
                  else f"{1e3 * r['seconds']:g} ms" if r["seconds"] else f"{r['budget']}{unit}")
        if r.get("scenarios") is not None:
            budget += f", K {r['scenarios']}"
        paired = ("" if r["paired"] != r["paired"]
                  else f"{r['paired']:+.3f} +- {r['paired_se']:.3f}")
        lines.append(f"| {r['model']} | {r['planner']} | {budget} | "
                     f"{r['mean']:.3f} +- {r['se']:.3f} | [{r['sarsop_lower']:.4f}, "
                     f"{r['sarsop_upper']:.4f}] | {r['margin']:+.2f} | "
                     f"{'yes' if r['within_1se'] else 'no'} | {paired} | "
                     f"{r['median_ms']:.2f} / {r['max_ms']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--models", default="tiger,rocksample,cma")
    parser.add_argument("--planners", default=",".join(PLANNERS))
    parser.add_argument("--budgets", default="",
                        help="per-planner budgets for every model, e.g. despot=300,pomcpow=2000 "
                             "(default: BUDGETS, per model)")
    parser.add_argument("--sarsop-timeout", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--scales", default="1",
                        help="budgets times these factors, e.g. 0.25,1,4: a row each (return "
                             "against decision time)")
    parser.add_argument("--seconds", type=float, default=None,
                        help="a wall-time budget per decision (s) for every online planner, "
                             "instead of the count budgets")
    parser.add_argument("--despot-scenarios", type=int, default=None,
                        help="DESPOT's number of sampled scenarios K (default: its own, 500)")
    parser.add_argument("--out", type=Path, default=None, help="write the table here")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds > 0):
        parser.error(f"--seconds must be a positive number of seconds, not {args.seconds}")
    if args.despot_scenarios is not None and args.despot_scenarios < 1:
        parser.error(f"--despot-scenarios must be at least 1, not {args.despot_scenarios}")
    if args.quick:
        args.episodes, args.models = 2, "tiger"  # SARSOP stops at 1e-3 within 1 s
        args.budgets = args.budgets or "pomcp=50,despot=10,pomcpow=50"
    print(f"load average before: {os.getloadavg()}", flush=True)
    rows = run(args)
    print(f"load average after: {os.getloadavg()}", flush=True)
    text = table(rows)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
