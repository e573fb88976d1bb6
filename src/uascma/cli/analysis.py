"""The analysis subcommands of the ``uascma`` CLI: ``verify``, ``solve cmdp`` and ``calibrate``.

They live here rather than in :mod:`uascma.cli` so that the groups can evolve separately;
:func:`uascma.cli.build_parser` registers them with :func:`add_verify`, :func:`add_solve_cmdp`
and :func:`add_calibrate`. Same conventions: every user error is a :class:`UascmaError` (one line,
exit code 2), ``--json`` prints JSON, files are written atomically.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from uascma.cli.common import (
    CLIError,
    add_command,
    add_config_arg,
    print_json,
    refuse_options,
)
from uascma.validate import P_OBS_RANGE, arg_float, arg_int, arg_p_obs, out_file

BATTERY_HEALTHS = ("G", "M", "P")

#: the paper's observabilities the trade-off figure shows the observation-based policies at
FIGURE_P_OBS = (1.0, 0.9, 0.8, 0.6)


def _check_max_failure(value: float | None, flag: str = "--max-failure") -> None:
    if value is not None and not 0.0 <= value <= 1.0:
        raise CLIError(f"{flag} {value}: a probability bound must be in [0, 1]")


# --- verify ----------------------------------------------------------------------------------

def _cmd_verify(args: argparse.Namespace) -> int:
    """Build the Markov chain a policy induces on the model and compute, exactly,
    P(failure), P(termination), P(original plan completed), P(safe emergency landing) and
    the expected undiscounted reward, over the whole flight and within --steps decisions.
    Belief-based policies (map-mdp, pomdp, qmdp) do not induce a finite chain and are
    refused."""
    from uascma.analysis.verify import storm_verification, verify_policy
    from uascma.model.config import load_model_config

    _check_max_failure(args.max_failure)
    if args.policy != "obs-mdp":
        refuse_options(args, ("--p-obs",), f"only obs-mdp observes, not {args.policy}")
    if args.policy != "constrained-mdp":
        refuse_options(args, ("--max-failure",), f"only constrained-mdp has a bound, not "
                                                 f"{args.policy}")
    if args.steps is not None and args.steps < 1:
        raise CLIError(f"--steps {args.steps}: must be >= 1")
    config = load_model_config(args.config)
    kwargs = {"battery": args.battery, "p_obs": args.p_obs, "config": config,
              "max_failure": args.max_failure}
    whole = verify_policy(args.policy, steps=None, **kwargs)
    bounded = verify_policy(args.policy, steps=args.steps or 100, **kwargs)
    storm = None
    if args.storm:
        storm = storm_verification(args.policy, battery=args.battery, p_obs=args.p_obs,
                                   config=config)
    if args.json:
        doc: dict[str, Any] = (bounded if args.steps is not None else whole).as_json()
        if storm is not None:
            doc["storm"] = storm
        print_json(doc)
        return 0
    where = f" at P_o = {args.p_obs:g}" if whole.p_obs is not None else ""
    print(f"{args.policy}{where}, battery {args.battery}, from N|NF|MM1|{args.battery}|RM1: "
          f"exact, on the {whole.chain_states}-state chain the policy induces")
    rows = (("P(failure)", "p_failure"), ("P(termination)", "p_terminate"),
            ("P(original plan completed)", "p_complete"),
            ("P(safe emergency landing)", "p_safe_landing"),
            ("expected reward (undiscounted)", "expected_reward"))
    k = bounded.steps
    header = f"  {'':<32}{'whole flight':>14}{f'within {k} steps':>18}"
    if storm is not None:
        header += f"{'Storm, whole':>16}"
    print(header)
    for label, key in rows:
        line = f"  {label:<32}{getattr(whole, key):>14.6g}{getattr(bounded, key):>18.6g}"
        if storm is not None:
            line += f"{storm[key]:>16.6g}"
        print(line)
    print(f"  {'P(still flying)':<32}{0.0:>14.6g}{bounded.p_flying:>18.6g}")
    if storm is not None:
        print(f"  over every policy (Storm): Pmin=? [F \"failure\"] = "
              f"{storm['p_failure_min']:.6g}, Pmax=? [F \"failure\"] = "
              f"{storm['p_failure_max']:.6g}")
    return 0


def add_verify(sub: argparse._SubParsersAction) -> None:
    """Register ``uascma verify``."""
    from uascma.names import VERIFIABLE_POLICIES

    verify = add_command(sub, "verify", _cmd_verify,
                         help="exact outcome probabilities of a policy (the chain it induces)")
    verify.add_argument("--policy", required=True, metavar="NAME",
                        help=f"one of {', '.join(VERIFIABLE_POLICIES)}")
    verify.add_argument("--battery", choices=BATTERY_HEALTHS, default="G",
                        help="battery health of the initial state (default G)")
    verify.add_argument("--p-obs", type=arg_p_obs, metavar="P", default=None,
                        help=f"observation accuracy in {P_OBS_RANGE} (obs-mdp only)")
    verify.add_argument("--steps", type=arg_int(1, 10**12), metavar="K", default=None,
                        help="also within K decisions (the tmat step limit; the text output "
                             "shows 100 by default); with --json, print the K-step numbers")
    verify.add_argument("--max-failure", type=arg_float(), metavar="D", default=None,
                        help="constrained-mdp's bound on P(failure) (default 1e-3)")
    verify.add_argument("--storm", action="store_true",
                        help="also compute the numbers with Storm (pip install 'uascma[verify]')")
    verify.add_argument("--json", action="store_true",
                        help="print {p_failure, p_terminate, p_complete, p_safe_landing, "
                             "expected_reward} (whole flight, or --steps K)")
    add_config_arg(verify)


# --- solve cmdp ------------------------------------------------------------------------------

def _tradeoff(args: argparse.Namespace, config) -> None:
    import numpy as np

    from uascma.analysis.verify import failure_bounds, tradeoff_curve, verify_policy
    from uascma.report.verify import tradeoff_figure

    bounds = failure_bounds(battery=args.battery, config=config)
    top = max(bounds.p_failure_max, 1e-6)
    deltas = np.concatenate([[0.0], np.geomspace(1e-6, top, 40)])
    curve = tradeoff_curve(deltas, battery=args.battery, config=config)
    points = []
    for name in ("true-mdp", "noop"):
        v = verify_policy(name, battery=args.battery, config=config)
        points.append({"policy": name, **v.as_json()})
    for p in FIGURE_P_OBS:
        v = verify_policy("obs-mdp", battery=args.battery, p_obs=p, config=config)
        points.append({"policy": "obs-mdp", "p_obs": p, **v.as_json()})
    if args.monte_carlo_runs:
        points.extend(_monte_carlo_points(args, config))
    tradeoff_figure(curve, points, args.tradeoff_figure, battery=args.battery)
    print(f"wrote {args.tradeoff_figure} ({len(curve)} bounds from 0 to {top:.4g}, "
          f"{len(points)} policy points)", file=sys.stderr)


def _monte_carlo_points(args: argparse.Namespace, config) -> list[dict]:
    from uascma.metrics import wilson_interval
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.policies import PolicySettings, make_policy
    from uascma.policies.build import default_cache_dir
    from uascma.tmat import TransitionMatrixSimulator

    settings = PolicySettings(cache_dir=default_cache_dir())
    points = []
    for name in ("map-mdp", "pomdp"):
        for p in FIGURE_P_OBS:
            policy = make_policy(name, p_obs=p, battery=args.battery, config=config,
                                 settings=settings)
            pomdp = build_cma_pomdp(config, p_obs=p, battery=args.battery)
            r = TransitionMatrixSimulator(pomdp).simulate(
                policy, runs=args.monte_carlo_runs, steps=args.monte_carlo_steps, seed=0)
            n = len(r)
            fail = wilson_interval(int(r.failed.sum()), n)
            comp = wilson_interval(int(r.completed_original.sum()), n)
            points.append({"policy": name, "p_obs": p, "monte_carlo": True,
                           "p_failure": fail.rate, "failure_ci": fail.as_list(),
                           "p_complete": comp.rate, "completion_ci": comp.as_list()})
    return points


def _cmd_solve_cmdp(args: argparse.Namespace) -> int:
    """Maximise P(original plan completed) subject to P(failure) <= DELTA over the whole
    flight, by the occupation-measure linear program of constrained MDPs (HiGHS). The
    policy may randomise; it is verified on the chain it induces. Used by the simulators as
    policy 'constrained-mdp'."""
    from uascma.analysis.verify import verify_policy
    from uascma.io import atomic_write_json
    from uascma.model.config import load_model_config
    from uascma.model.states import ACTIONS, STATE_NAMES
    from uascma.policies.constrained import ConstrainedMDPPolicy, solve_constrained
    from uascma.pomdp.cmdp import CMDPInfeasibleError

    if args.max_failure is None and args.tradeoff_figure is None:
        raise CLIError("give --max-failure DELTA (and/or --tradeoff-figure FILE)")
    _check_max_failure(args.max_failure)
    if args.tradeoff_figure is not None and args.tradeoff_figure.suffix.lower() not in (
            ".png", ".svg", ".pdf"):
        raise CLIError(f"--tradeoff-figure {args.tradeoff_figure}: use a .png, .svg or .pdf "
                       "file name")
    if args.tradeoff_figure is None:
        refuse_options(args, ("--monte-carlo-runs", "--monte-carlo-steps"),
                       "the Monte Carlo points are drawn on --tradeoff-figure only")
    if args.monte_carlo_runs < 0 or args.monte_carlo_steps < 1:
        raise CLIError("--monte-carlo-runs must be >= 0 and --monte-carlo-steps >= 1")
    config = load_model_config(args.config)
    if args.tradeoff_figure is not None:
        _tradeoff(args, config)
    if args.max_failure is None:
        return 0
    try:
        probs, solution, info = solve_constrained(config, battery=args.battery,
                                                  max_failure=args.max_failure)
    except CMDPInfeasibleError as exc:
        raise CLIError(f"--max-failure {args.max_failure} is infeasible: the minimum "
                       f"achievable P(failure) is {exc.minimum[0]:.6g}") from None
    policy = ConstrainedMDPPolicy(probs, info)
    verified = verify_policy("constrained-mdp", battery=args.battery, config=config,
                             policy=policy)
    visited = [s for s in range(len(STATE_NAMES)) if solution.visited[s]]
    doc = {
        **info.as_dict(),
        "verified": verified.as_json(),
        "policy": {STATE_NAMES[s]: {ACTIONS[a]: float(probs[s, a])
                                    for a in range(len(ACTIONS)) if probs[s, a] > 0}
                   for s in range(len(STATE_NAMES))},
        "visited_states": [STATE_NAMES[s] for s in visited],
        "config": config.path,
        "config_sha256": config.sha256,
    }
    if args.json:
        print_json(doc)
    else:
        print(f"constrained MDP, battery {args.battery}: maximise P(original plan completed) "
              f"s.t. P(failure) <= {args.max_failure:g} (whole flight, from "
              f"N|NF|MM1|{args.battery}|RM1)")
        print(f"  LP optimum: P(complete) = {info.p_complete:.6g}, P(failure) = "
              f"{info.p_failure:.6g}")
        v = verified
        print(f"  verified on the induced chain: P(complete) = {v.p_complete:.6g}, P(failure) "
              f"= {v.p_failure:.6g}, P(terminate) = {v.p_terminate:.6g}, P(safe landing) = "
              f"{v.p_safe_landing:.6g}, expected reward = {v.expected_reward:.6g}")
        print("  policy in the states it visits:")
        for s in visited:
            acts = ", ".join(f"{ACTIONS[a]} {probs[s, a]:.4g}" for a in range(len(ACTIONS))
                             if probs[s, a] > 0)
            mark = "   <- randomised" if STATE_NAMES[s] in info.randomised_states else ""
            print(f"    {STATE_NAMES[s]:<22}{acts}{mark}")
    if args.out is not None:
        atomic_write_json(args.out, doc)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


def add_solve_cmdp(solve_subparsers: argparse._SubParsersAction) -> None:
    """Register ``uascma solve cmdp`` under the ``solve`` group's subparsers."""
    cmdp = add_command(solve_subparsers, "cmdp", _cmd_solve_cmdp,
                       help="safety-constrained policy: max completion s.t. P(failure) <= delta")
    cmdp.add_argument("--max-failure", type=arg_float(), metavar="DELTA", default=None,
                      help="bound on P(failure), in [0, 1]")
    cmdp.add_argument("--battery", choices=BATTERY_HEALTHS, default="G",
                      help="battery health of the initial state (default G)")
    cmdp.add_argument("--json", action="store_true", help="print the solution as JSON")
    cmdp.add_argument("--out", type=out_file, metavar="FILE", help="also write the JSON to FILE")
    cmdp.add_argument("--tradeoff-figure", type=out_file, metavar="FILE",
                      help="draw completion vs failure as DELTA varies, with the paper's "
                           "policies, into FILE (.png, .svg, .pdf)")
    cmdp.add_argument("--monte-carlo-runs", type=arg_int(0, 10**12), default=0, metavar="N",
                      help="with --tradeoff-figure: also show map-mdp and pomdp (not "
                           "verifiable exactly) from N transition-matrix runs (default 0: none)")
    cmdp.add_argument("--monte-carlo-steps", type=arg_int(1, 10**12), default=2000, metavar="K",
                      help="step limit of those runs (default 2000, the whole flight in "
                           "practice)")
    add_config_arg(cmdp)


# --- calibrate -------------------------------------------------------------------------------

def _cmd_calibrate_observations(args: argparse.Namespace) -> int:
    """``uascma calibrate --observations DIR --out F.npz``: the observation model."""
    from uascma.campaign.store import open_existing
    from uascma.model.observations import ObservationModel
    from uascma.model.pomdp import OBSERVATION_NAMES
    from uascma.model.states import STATE_NAMES

    k = 2.0 if args.prior_strength is None else args.prior_strength
    if not k > 0:
        raise CLIError(f"--prior-strength {k}: must be > 0")
    if not 0.0 <= args.prior_p_obs <= 1.0:
        raise CLIError(f"--prior-p-obs {args.prior_p_obs}: must be in [0, 1]")
    if args.out.suffix.lower() != ".npz":
        raise CLIError(f"--out {args.out}: the observation model is a .npz file")
    with open_existing(args.dir) as store:
        counts = store.observation_counts(len(STATE_NAMES), len(OBSERVATION_NAMES),
                                          policy=args.policy, battery=args.battery,
                                          p_obs=args.p_obs)
    if counts.sum() == 0:
        raise CLIError(f"{args.dir}: the store holds no observations"
                       + (" for that selection" if (args.policy or args.battery or args.p_obs)
                          else
                          " (only hifi campaigns with [hifi] observation = \"estimated\" "
                          "record them)"))
    model = ObservationModel.from_counts(counts, prior_strength=k, prior_p_obs=args.prior_p_obs,
                                         source=str(args.dir))
    model.save(args.out)
    acc = model.effective_accuracies()
    if args.json:
        print_json({"observations": int(counts.sum()), "prior_strength": k,
                    "prior_p_obs": args.prior_p_obs, "factors": acc})
    else:
        print(f"{int(counts.sum())} observations; prior: the paper's rows at P_o "
              f"{args.prior_p_obs:g}, {k:g} pseudo-counts per row")
        print(f"{'factor | true condition':<24} {'n':>7}  {'P(right)':>8}  95 % interval     "
              "readings")
        for key, v in acc.items():
            lo, hi = v["interval"]
            reads = ", ".join(f"{r} {p:.4f}" for r, p in v["readings"].items())
            print(f"{key:<24} {v['n']:>7}  {v['p_right']:>8.4f}  [{lo:.4f}, {hi:.4f}]  {reads}")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    if args.observations:
        return _cmd_calibrate_observations(args)
    refuse_options(args, ("--prior-p-obs",), "the prior of the observation model: only with "
                   "--observations")
    if args.prior_strength is None:
        args.prior_strength = 100.0
    from uascma.campaign.store import open_existing
    from uascma.model.calibrate import calibrate_from_counts, write_calibrated_config
    from uascma.model.config import load_model_config
    from uascma.model.states import ACTIONS, STATE_NAMES

    if not args.prior_strength > 0:
        raise CLIError(f"--prior-strength {args.prior_strength}: must be > 0")
    if args.out.suffix.lower() != ".toml":
        raise CLIError(f"--out {args.out}: the calibrated model is a .toml config")
    config = load_model_config(args.config)
    with open_existing(args.dir) as store:
        counts = store.transition_counts(len(STATE_NAMES), len(ACTIONS), policy=args.policy,
                                         battery=args.battery, p_obs=args.p_obs)
    if counts.sum() == 0:
        raise CLIError(f"{args.dir}: the store holds no abstract transitions"
                       + (" for that selection" if (args.policy or args.battery or args.p_obs)
                          else " (transition-matrix campaigns do not record them)"))
    result = calibrate_from_counts(config, counts, prior_strength=args.prior_strength)
    write_calibrated_config(result, args.out, source=str(args.dir))
    report = result.report()
    if args.json:
        print_json(report)
    else:
        print(result.report_text())
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def add_calibrate(sub: argparse._SubParsersAction) -> None:
    """Register ``uascma calibrate``."""
    cal = sub.add_parser(
        "calibrate", help="estimate the model's factors from a campaign's abstract transitions",
        description="Estimate every factor of the decision network from the abstract "
                    "transitions (s, a, s') a campaign stored, with a Dirichlet prior centred on "
                    "the config's rows, write the calibrated model as an ordinary config, and "
                    "report per factor the transitions the config forbids or under-weights.")
    cal.add_argument("dir", type=Path, metavar="DIR", help="a campaign folder (results.sqlite)")
    cal.add_argument("--out", type=out_file, required=True, metavar="MODEL.toml",
                     help="the calibrated model config (.toml); with --observations the "
                          "observation model (.npz)")
    cal.add_argument("--observations", action="store_true",
                     help="estimate the observation model P(o | s') per factor instead, from "
                          "the observations of a hifi campaign in the estimated observation "
                          "mode; solvers take it with --observation-model")
    cal.add_argument("--prior-p-obs", type=arg_float(), default=0.9, metavar="P",
                     help="with --observations: the prior rows are the paper's at this P_o "
                          "(default 0.9)")
    cal.add_argument("--prior-strength", type=arg_float(), default=None, metavar="K",
                     help="pseudo-counts of the prior per factor row (default 100; with "
                          "--observations 2)")
    cal.add_argument("--policy", default=None, metavar="NAME", help="only runs of this policy")
    cal.add_argument("--battery", choices=BATTERY_HEALTHS, default=None,
                     help="only runs with this battery health")
    cal.add_argument("--p-obs", type=arg_p_obs, default=None, metavar="P",
                     help=f"only runs at this observation accuracy (in {P_OBS_RANGE})")
    cal.add_argument("--json", action="store_true", help="print the mismatch report as JSON")
    add_config_arg(cal)
    cal.set_defaults(handler=_cmd_calibrate)
