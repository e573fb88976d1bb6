"""The transition-matrix simulator's commands: ``tmat run`` and ``tmat sweep``."""

from __future__ import annotations

import argparse

from uascma.cli.common import (
    MAX_COUNT,
    MAX_SEED,
    POMCP_FLAGS,
    SARSOP_FLAGS,
    CLIError,
    LazyBar,
    add_config_arg,
    add_pomcp_args,
    add_sarsop_args,
    campaign_progress_bar,
    policy_settings,
    print_json,
    refuse_options,
    refuse_planner_options,
)
from uascma.errors import UascmaError
from uascma.names import policies_taking
from uascma.validate import (
    P_OBS_RANGE,
    arg_int,
    arg_p_obs,
    arg_p_obs_list,
    out_dir,
)


def _cmd_tmat_run(args: argparse.Namespace) -> int:
    from uascma.campaign.runner import TMAT_RUN_STEPS_PER_S, check_duration
    from uascma.model.config import load_model_config
    from uascma.policies.build import default_cache_dir
    from uascma.tmat.cell import CellSpec, run_cell, validate_cell_arguments

    check_duration(f"tmat run: {args.runs:,} runs x {args.steps:,} steps",
                   args.runs * args.steps / TMAT_RUN_STEPS_PER_S, yes=args.yes)
    try:
        validate_cell_arguments(args.policy, args.p_obs, args.battery, args.runs, args.steps,
                                allow_unknown=True)
    except UascmaError as exc:
        raise CLIError(str(exc)) from None
    if args.policy not in policies_taking("pomcp"):
        refuse_options(args, POMCP_FLAGS, f"only --policy {' or '.join(policies_taking('pomcp'))}"
                                          f" plans online, not {args.policy}")
    refuse_planner_options(args, [args.policy])
    if args.policy not in policies_taking("sarsop"):
        refuse_options(args, (*SARSOP_FLAGS, "--no-cache"), f"only --policy "
                       f"{' or '.join(policies_taking('sarsop'))} is solved by SARSOP, not "
                       f"{args.policy}")
    config = load_model_config(args.config)
    settings = policy_settings(args, None if args.no_cache else default_cache_dir(),
                                verbose=not args.json)
    bar = LazyBar(f"tmat run {args.policy}", unit="run")  # shown for streamed runs only
    try:
        summary, _ = run_cell(CellSpec(args.policy, args.p_obs, args.battery), runs=args.runs,
                              steps=args.steps, seed=args.seed, config=config,
                              settings=settings, progress=bar.on_progress)
    finally:
        bar.close()
    if args.json:
        print_json(summary)
    else:
        s = summary
        print(f"{s['policy']} P_o={s['p_obs']} battery={s['battery']}: {s['runs']} runs x "
              f"{s['steps']} steps in {s['elapsed_s']:.2f} s")
        print(f"  original plan completed  {s['completion_rate']:.4f}  95% "
              f"[{s['completion_ci'][0]:.4f}, {s['completion_ci'][1]:.4f}]")
        print(f"  safe (paper's reading)   {s['safe_rate']:.4f}  95% "
              f"[{s['safe_ci'][0]:.4f}, {s['safe_ci'][1]:.4f}]")
        print(f"  no failure               {s['no_failure_rate']:.4f}  95% "
              f"[{s['no_failure_ci'][0]:.4f}, {s['no_failure_ci'][1]:.4f}]")
        print(f"  emergency landings {s['emergency_landing_rate']:.4f}, terminations "
              f"{s['termination_rate']:.4f}, failures {s['failure_rate']:.4f}")
        print(f"  mean reward {s['mean_reward']:.4f} +- {2 * s['reward_sem']:.4f} (2 SEM)")
        p = s["p_minmax"]
        print(f"  P_MinMax mean {p['mean']:.4f}, std {p['std']:.4f}, min {p['min']:.4f}")
    return 0


def _cmd_tmat_sweep(args: argparse.Namespace) -> int:
    from uascma.campaign.tmat_sweep import (
        SWEEP_POLICIES,
        pooled_p_minmax,
        run_sweep,
        sweep_spec,
    )
    from uascma.model.config import load_model_config
    from uascma.report.tmat import completion_vs_safety, reward_vs_pobs
    from uascma.tmat.cell import BATTERIES, PAPER_P_OBS, validate_cell_arguments

    policies = args.policies.split(",") if args.policies else SWEEP_POLICIES
    p_obs = args.p_obs or PAPER_P_OBS  # a list of floats in (0.5, 1] (arg_p_obs_list)
    batteries = args.battery.split(",") if args.battery else BATTERIES
    try:
        for battery in batteries:  # the cells' order: batteries, then P_o, then policies
            for p in p_obs:
                for policy in policies:
                    validate_cell_arguments(policy, p, battery, args.runs, args.steps)
    except UascmaError as exc:
        raise CLIError(str(exc)) from None
    if not policies_taking("pomcp", policies):
        refuse_options(args, POMCP_FLAGS, "the sweep has no pomcp policy (see --policies)")
    if not policies_taking("sarsop", policies):
        refuse_options(args, SARSOP_FLAGS, "the sweep has no pomdp policy (see --policies)")
    refuse_planner_options(args, policies)
    config = load_model_config(args.config)
    policy_settings(args, None, verbose=False)  # the --sarsop-* and --pomcp-* checks
    pomcp = {key: getattr(args, f"pomcp_{name}") for key, name in (
        ("simulations", "sims"), ("seconds", "seconds"), ("exploration", "exploration"),
        ("rollout", "rollout"), ("belief", "belief"), ("prior_visits", "prior_visits"))
        if getattr(args, f"pomcp_{name}") is not None}
    if "simulations" in pomcp:
        pomcp["simulations"] = int(pomcp["simulations"])  # checked integral above
    spec = sweep_spec(runs=args.runs, steps=args.steps, seed=args.seed,
                      model_config=None if args.config is None else config.path,
                      sarsop_precision=args.sarsop_precision,
                      sarsop_timeout_s=args.sarsop_timeout, pomcp=pomcp, policies=policies,
                      p_obs=p_obs, batteries=batteries)
    bar, progress = campaign_progress_bar("tmat sweep")
    try:
        summaries = run_sweep(spec, args.out, force_new=args.force_new, progress=progress,
                              log=bar.write)
    finally:
        bar.close()
    for battery in spec.batteries:
        completion_vs_safety(summaries, battery, args.out / f"completion_vs_safety_{battery}.png")
        reward_vs_pobs(summaries, battery, args.out / f"reward_vs_pobs_{battery}.png")
    print(f"wrote {args.out / 'results.csv'} and the figures ({len(summaries)} cells)")
    if "map-mdp" in spec.policies:
        p = pooled_p_minmax(summaries)
        print(f"map-mdp P_MinMax over {p['runs']} runs: mean {p['mean']:.4f}, std {p['std']:.4f}, "
              f"min {p['min']:.4f} (paper: 0.991, 0.031, 0.5073)")
    return 0


def _add_run_counts(parser: argparse.ArgumentParser, per: str = "") -> None:
    """``--runs``, ``--steps`` and ``--seed``."""
    each = f" per {per}" if per else ""
    parser.add_argument("--runs", type=arg_int(1, MAX_COUNT), default=5000, metavar="N",
                        help=f"simulated flights{each} (default %(default)s)")
    parser.add_argument("--steps", type=arg_int(1, MAX_COUNT), default=100, metavar="K",
                        help="decision steps of each flight at most (default %(default)s)")
    parser.add_argument("--seed", type=arg_int(0, MAX_SEED), default=0, metavar="S",
                        help="seed of the runs (default %(default)s)")


def add_tmat(sub: argparse._SubParsersAction) -> None:
    """Register ``tmat run`` and ``tmat sweep``."""
    from uascma.names import POLICY_NAMES

    tmat = sub.add_parser("tmat", help="transition-matrix simulations of the policies")
    tsub = tmat.add_subparsers(dest="tmat_command", required=True, metavar="COMMAND")
    run = tsub.add_parser("run", help="simulate one policy at one P_o and battery health")
    run.add_argument("--policy", required=True, metavar="NAME",
                     help=f"one of {', '.join(POLICY_NAMES)}")
    run.add_argument("--p-obs", type=arg_p_obs, required=True, metavar="P",
                     help=f"observation accuracy in {P_OBS_RANGE}")
    run.add_argument("--battery", default="G", metavar="G|M|P|unknown",
                     help="battery health (unknown: drawn from the config's prior, which is "
                          "also the policies' initial belief; default %(default)s)")
    _add_run_counts(run)
    run.add_argument("--json", action="store_true", help="print the summary as JSON")
    run.add_argument("--no-cache", action="store_true",
                     help="solve the POMDP policy afresh (default: cache it in "
                          "$UASCMA_CACHE_DIR or ~/.cache/uascma)")
    add_sarsop_args(run)
    add_pomcp_args(run)
    add_config_arg(run)
    run.add_argument("--yes", action="store_true",
                     help="run a simulation estimated at more than 4 core-hours (refused "
                          "without it)")
    run.set_defaults(handler=_cmd_tmat_run)

    sweep = tsub.add_parser("sweep", help="every policy x P_o x battery health (a campaign); "
                                          "table and figures")
    sweep.add_argument("--out", type=out_dir, required=True, metavar="DIR",
                       help="folder of the sweep's store, results.csv and figures (a rerun "
                            "resumes)")
    _add_run_counts(sweep, per="cell")
    sweep.add_argument("--policies", metavar="A,B",
                       help="comma-separated subset of policies (default: all but pomcp)")
    sweep.add_argument("--p-obs", metavar="P,Q", type=arg_p_obs_list,
                       help=f"comma-separated P_o values in {P_OBS_RANGE} "
                                                       "(default 1.0,0.9,0.8,0.7,0.6)")
    sweep.add_argument("--battery", metavar="G,M,P",
                       help="comma-separated battery healths (default G,M,P)")
    sweep.add_argument("--force-new", action="store_true",
                       help="discard a sweep of other settings in --out and start again")
    add_sarsop_args(sweep)
    add_pomcp_args(sweep)
    add_config_arg(sweep)
    sweep.set_defaults(handler=_cmd_tmat_sweep)

