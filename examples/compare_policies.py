"""Compare the paper's policies on the transition-matrix simulator at one observability.

    python examples/compare_policies.py [--runs 5000] [--p-obs 0.8] [--battery P]
                                        [--policies true-mdp,obs-mdp,...,pomcp]
"""

from __future__ import annotations

import argparse

from uascma.metrics import mean_with_sem, wilson_interval
from uascma.model.pomdp import build_cma_pomdp
from uascma.policies import POLICY_NAMES, PolicySettings, make_policy
from uascma.tmat import TransitionMatrixSimulator

#: the paper's five policies and QMDP
DEFAULT_POLICIES = ("true-mdp", "obs-mdp", "map-mdp", "pomdp", "qmdp", "noop")


def main(argv=None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5000)
    parser.add_argument("--p-obs", type=float, default=0.8)
    parser.add_argument("--battery", default="P")
    parser.add_argument("--sarsop-timeout", type=float, default=30.0)
    parser.add_argument("--policies", default=",".join(DEFAULT_POLICIES),
                        help="comma-separated names of uascma.policies.POLICY_NAMES (default: "
                             "the paper's five and QMDP; the online planners search at every "
                             "decision and take minutes)")
    args = parser.parse_args(argv)
    simulator = TransitionMatrixSimulator(build_cma_pomdp(p_obs=args.p_obs, battery=args.battery))
    settings = PolicySettings(sarsop_precision=1e-2, sarsop_timeout=args.sarsop_timeout)
    rewards = {}
    print(f"P_o = {args.p_obs}, battery {args.battery}, {args.runs} runs x 100 steps")
    names = [name.strip() for name in args.policies.split(",") if name.strip()]
    unknown = sorted(set(names) - set(POLICY_NAMES))
    if unknown or not names:
        parser.error(f"--policies: {', '.join(unknown) or 'none given'}; choose from "
                     f"{', '.join(POLICY_NAMES)}")
    for name in names:
        policy = make_policy(name, p_obs=args.p_obs, battery=args.battery, settings=settings)
        runs = simulator.simulate(policy, runs=args.runs, steps=100, seed=0)
        done = wilson_interval(int(runs.completed_original.sum()), len(runs))
        safe = wilson_interval(int(runs.safe.sum()), len(runs))  # no Terminate, no failure
        no_failure = wilson_interval(int(runs.no_failure.sum()), len(runs))
        reward = mean_with_sem(runs.reward)
        rewards[name] = reward.mean
        print(f"  {name:<9} completion {done.rate:.3f} [{done.low:.3f}, {done.high:.3f}]  "
              f"safe {safe.rate:.3f} [{safe.low:.3f}, {safe.high:.3f}]  "
              f"no failure {no_failure.rate:.3f}  "
              f"reward {reward.mean:6.2f} +- {2 * reward.sem:.2f}")
    return rewards


if __name__ == "__main__":
    main()
