"""The decision-model commands: ``model info``, ``solve mdp|pomdp``, ``export model|pomdp``,
``sensitivity``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uascma.cli.common import (
    CLIError,
    add_cma_pomdp_args,
    add_config_arg,
    cma_pomdp_from_args,
    print_json,
    refuse_options,
)
from uascma.jitcache import DEADLINE_CLOCKS
from uascma.names import DEFAULT_SARSOP_PRECISION
from uascma.pomdp.registry import MDP_SOLVERS, POMDP_SOLVERS, taking
from uascma.validate import (
    arg_float,
    out_file,
)


def _cmd_model_info(args: argparse.Namespace) -> int:
    from uascma.model.config import load_model_config
    from uascma.model.mdp import build_cma_mdp
    from uascma.pomdp.tabular import check_mdp

    config = load_model_config(args.config)
    mdp = build_cma_mdp(config, check=False)
    report = check_mdp(mdp)
    info = {
        "config": config.path,
        "config_sha256": config.sha256,
        "name": config.name,
        "n_states": mdp.n_states,
        "n_actions": mdp.n_actions,
        "discount": mdp.discount,
        "states": list(mdp.states),
        "actions": list(mdp.actions),
        "available": {s: [a for a, ok in zip(mdp.actions, row, strict=True) if ok]
                      for s, row in zip(mdp.states, mdp.available, strict=True)},
        "consistency": report.as_dict(),
        "sources": config.sources,
    }
    if args.json:
        print_json(info)
    else:
        print(f"model {config.name!r} from {config.path}")
        print(f"  {mdp.n_states} states ({mdp.n_states - 4} transient + C, T, FL, E), "
              f"{mdp.n_actions} actions, discount {mdp.discount}")
        print(f"  actions: {', '.join(mdp.actions)}")
        print(f"  states:  {', '.join(mdp.states[:3])}, ..., {', '.join(mdp.states[-4:])}")
        print(f"  consistency check: {'passed' if report.ok else 'FAILED'}"
              f" (rows sum to 1 within 1e-9, no negatives, absorbing: "
              f"{', '.join(report.absorbing_states)})")
        for problem in report.problems:
            print(f"    - {problem}")
        print("  sources:")
        for key, source in config.sources.items():
            print(f"    {key}: {' '.join(source.split())}")
    return 0 if report.ok else 1


def add_model(sub: argparse._SubParsersAction) -> None:
    """Register ``model info``."""
    model = sub.add_parser("model", help="inspect the CMA decision model")
    msub = model.add_subparsers(dest="model_command", required=True, metavar="COMMAND")
    info = msub.add_parser("info", help="counts, names, discount and the consistency check")
    add_config_arg(info)
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(handler=_cmd_model_info)


def _solver_help(entries: dict) -> str:
    """``name: summary`` of each solver, for an option's help."""
    return "; ".join(f"{name}: {e.summary}" for name, e in entries.items())


def _cmd_solve_mdp(args: argparse.Namespace) -> int:
    from uascma.io import atomic_write_json
    from uascma.model.mdp import load_cma_mdp
    from uascma.pomdp.mdpsolvers import MDPPolicy, SolveInfo, explain_state
    from uascma.protocols import solve_info
    from uascma.report.mdp import policy_document, policy_table

    mdp = load_cma_mdp(args.config)
    if args.explain is not None and args.explain not in mdp.states:
        from uascma.model.states import CMAState

        try:
            CMAState.parse(args.explain)
        except ValueError as exc:
            raise CLIError(f"--explain: {exc}") from None
    policy, info = solve_info(MDP_SOLVERS[args.algorithm].make(), mdp)
    assert isinstance(policy, MDPPolicy) and isinstance(info, SolveInfo)  # an MDP solver's
    result = policy_document(mdp, policy, info)
    if args.explain is not None:
        rows = explain_state(policy, mdp.available, args.explain)
        if args.json:
            print_json({"state": args.explain, "q_values": rows})
        else:
            print(f"Q-values in {args.explain} (discount {mdp.discount}):")
            for r in rows:
                mark = "  <- optimal" if r["optimal"] else ""
                print(f"  {r['action']:<11}{r['q_value']:>10.4f}{mark}")
    elif args.json:
        print_json(result)
    else:
        print(policy_table(policy))
        print(f"\n{info.algorithm}: {info.iterations} iterations, Bellman residual "
              f"{info.bellman_residual:.2e}, policy loss <= {info.policy_loss_bound:.2e}")
    if args.out is not None:
        atomic_write_json(args.out, result)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


def add_solve(sub: argparse._SubParsersAction) -> argparse._SubParsersAction:
    """Register ``solve mdp`` and ``solve pomdp``; returns the ``solve`` subparsers (``solve
    cmdp`` joins them)."""
    solve = sub.add_parser("solve", help="solve the MDP or a POMDP")
    ssub = solve.add_subparsers(dest="solve_command", required=True, metavar="MODEL")
    mdp = ssub.add_parser("mdp", help="optimal MDP policy (value iteration by default)")
    add_config_arg(mdp)
    mdp.add_argument("--algorithm", choices=tuple(MDP_SOLVERS), default=next(iter(MDP_SOLVERS)),
                     help=f"{_solver_help(MDP_SOLVERS)} (default %(default)s)")
    mdp.add_argument("--json", action="store_true", help="print the policy as JSON")
    mdp.add_argument("--out", metavar="FILE", type=out_file, help="also write the JSON to FILE")
    mdp.add_argument("--explain", metavar="STATE",
                     help="print the Q-value of every available action in STATE "
                          "(e.g. 'N|NF|MM0|G|RM0')")
    mdp.set_defaults(handler=_cmd_solve_mdp)

    pomdp = ssub.add_parser("pomdp", help="solve a POMDP (a .pomdp file or the CMA POMDP)")
    pomdp.add_argument("file", nargs="?", metavar="FILE.pomdp", type=Path,
                       help="a Cassandra .pomdp file (.gz accepted); or use --p-obs")
    add_cma_pomdp_args(pomdp, required=False)
    pomdp.add_argument("--observation-model", metavar="F.npz", type=Path, default=None,
                       help="the CMA POMDP with this learned observation model (uascma "
                            "calibrate --observations) instead of the paper's at --p-obs")
    pomdp.add_argument("--solver", choices=tuple(POMDP_SOLVERS),
                       default=next(iter(POMDP_SOLVERS)),
                       help=f"{_solver_help(POMDP_SOLVERS)} (default %(default)s)")
    pomdp.add_argument("--precision", metavar="E", type=arg_float(),
                       default=DEFAULT_SARSOP_PRECISION, help="SARSOP: stop when upper - lower "
                       f"<= E at b0 (default {DEFAULT_SARSOP_PRECISION:g})")
    pomdp.add_argument("--timeout", metavar="S", type=arg_float(), default=None,
                       help="SARSOP: stop after S seconds of search; compiling the kernels, on "
                            "a first run, does not count (default: none)")
    pomdp.add_argument("--timeout-clock", choices=DEADLINE_CLOCKS, default="wall",
                       help="SARSOP: what --timeout counts, wall seconds or this process's CPU "
                            "seconds (as APPL's pomdpsol --timeout does; default %(default)s)")
    pomdp.add_argument("--json", action="store_true", help="print the bounds as JSON")
    pomdp.add_argument("--quiet", action="store_true",
                       help="no SARSOP progress table (uascma -q, before the command, silences "
                            "notices)")
    pomdp.add_argument("--out", metavar="POLICY", type=out_file,
                       help="write the policy: .npz (uascma) or .policy/.xml (APPL)")
    pomdp.set_defaults(handler=_cmd_solve_pomdp)
    return ssub


def _pomdp_from_args(args: argparse.Namespace):
    """The model to solve: a .pomdp file, or the CMA POMDP built from --p-obs (or with a learned
    observation model)."""
    if args.observation_model is not None:
        from uascma.model.config import load_model_config
        from uascma.model.observations import load_observation_model
        from uascma.model.pomdp import build_cma_pomdp

        if args.file is not None or args.p_obs is not None:
            raise CLIError("--observation-model builds the CMA POMDP: no FILE.pomdp or --p-obs")
        return build_cma_pomdp(load_model_config(args.config), p_obs=1.0, battery=args.battery,
                               observation_model=load_observation_model(args.observation_model))
    if (args.file is None) == (args.p_obs is None):
        raise CLIError("give either FILE.pomdp or --p-obs P (not both)")
    if args.file is not None:
        from uascma.pomdp.cassandra import read_pomdp

        refuse_options(args, ("--battery", "--config"), f"{args.file} is the whole model "
                       "(they build the CMA POMDP of --p-obs)")
        return read_pomdp(args.file)
    return cma_pomdp_from_args(args)


#: the options of ``solve pomdp`` that set a solver's settings (uascma.pomdp.registry.SETTINGS)
_SETTING_OPTIONS = {"--precision": "precision", "--timeout": "timeout",
                    "--timeout-clock": "timeout_clock", "--quiet": "verbose"}


def _cmd_solve_pomdp(args: argparse.Namespace) -> int:
    from uascma.pomdp.policy import AlphaVectorPolicy
    from uascma.pomdp.solve_info import SolveInfo
    from uascma.protocols import solve_info

    if args.out is not None and args.out.suffix.lower() not in (".npz", ".policy", ".xml"):
        raise CLIError(f"--out {args.out}: use a .npz, .policy or .xml file name")
    if not args.precision > 0:
        raise CLIError(f"--precision {args.precision}: must be > 0")
    if args.timeout is not None and not args.timeout > 0:
        raise CLIError(f"--timeout {args.timeout}: must be > 0 seconds")
    entry = POMDP_SOLVERS[args.solver]
    for flag, setting in _SETTING_OPTIONS.items():
        if setting not in entry.settings:
            takers = " or ".join(taking(POMDP_SOLVERS, setting))
            refuse_options(args, (flag,), f"only --solver {takers} takes it, not {args.solver}")
    pomdp = _pomdp_from_args(args)
    solver = entry.make(precision=args.precision, timeout=args.timeout,
                        timeout_clock=args.timeout_clock, verbose=not args.quiet)
    policy, info = solve_info(solver, pomdp)
    # every offline POMDP solver's
    assert isinstance(policy, AlphaVectorPolicy) and isinstance(info, SolveInfo)
    result = info.as_dict()
    if args.json:
        print_json(result)
    else:
        print(f"{args.solver}: V*(b0) in [{info.lower:.6g}, {info.upper:.6g}] "
              f"(gap {info.gap:.3g}) after {info.time_s:.3g} s, stopped by {info.stopped_by}; "
              f"{info.alpha_vectors} alpha vectors, {info.beliefs} beliefs")
    if args.out is not None:
        if args.out.suffix.lower() == ".npz":
            policy.save(args.out)
        else:
            policy.save_appl(args.out)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _cmd_export_model(args: argparse.Namespace) -> int:
    import numpy as np

    from uascma.io import atomic_open
    from uascma.model.mdp import load_cma_mdp

    if args.out.suffix != ".npz":
        raise CLIError(f"--out {args.out}: the file name must end in .npz")
    mdp = load_cma_mdp(args.config)
    with atomic_open(args.out, "wb") as fh:
        np.savez(fh, T=mdp.transitions, R=mdp.rewards, available=mdp.available,
                 discount=np.float64(mdp.discount), states=np.array(mdp.states, dtype=str),
                 actions=np.array(mdp.actions, dtype=str))
    print(f"wrote {args.out}: T {mdp.transitions.shape}, R {mdp.rewards.shape}, "
          f"discount {mdp.discount}")
    return 0


def add_export(sub: argparse._SubParsersAction) -> argparse._SubParsersAction:
    """Register ``export model`` and ``export pomdp``."""
    export = sub.add_parser("export", help="export a model as plain arrays or a file format")
    esub = export.add_subparsers(dest="export_command", required=True, metavar="WHAT")
    model = esub.add_parser("model", help="the MDP as .npz: T (AxSxS), R (SxA), available, "
                                          "discount, states, actions")
    add_config_arg(model)
    model.add_argument("--out", metavar="FILE.npz", type=out_file, required=True,
                       help="the .npz file to write")
    model.set_defaults(handler=_cmd_export_model)
    pomdp = esub.add_parser("pomdp", help="the CMA POMDP as a Cassandra .pomdp file")
    add_cma_pomdp_args(pomdp, required=True)
    pomdp.add_argument("--out", metavar="FILE.pomdp", type=out_file, required=True,
                       help="the .pomdp file to write")
    pomdp.set_defaults(handler=_cmd_export_pomdp)
    return esub


def _cmd_export_pomdp(args: argparse.Namespace) -> int:
    from uascma.model.pomdp import for_cassandra
    from uascma.pomdp.cassandra import write_pomdp

    pomdp = cma_pomdp_from_args(args)
    write_pomdp(for_cassandra(pomdp), args.out)
    print(f"wrote {args.out}: {pomdp.n_states} states, {pomdp.n_actions} actions, "
          f"{pomdp.n_observations} observations, P_o {args.p_obs}, battery {args.battery}")
    return 0


def _cmd_sensitivity(args: argparse.Namespace) -> int:
    from uascma.model.mdp import load_cma_mdp
    from uascma.pomdp.mdpsolvers import ValueIteration
    from uascma.report.mdp import sensitivity_figure, sensitivity_grid

    if args.out.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise CLIError(f"--out {args.out}: use a .png, .svg or .pdf file name")
    mdp = load_cma_mdp(args.config)
    policy = ValueIteration().solve(mdp)
    sensitivity_figure(policy, args.out, flight_status=args.flight_status)
    grid = sensitivity_grid(policy, args.flight_status)
    for (bh, mh), quads in grid.items():
        cells = ", ".join(f"{mm}/{rm}: {a}" for (mm, rm), a in quads.items())
        print(f"BH={bh} MH={mh}: {cells}")
    print(f"wrote {args.out}")
    return 0


def add_sensitivity(sub: argparse._SubParsersAction) -> None:
    """Register ``sensitivity``: the paper's reward-sensitivity picture."""
    sens = sub.add_parser("sensitivity", help="the paper's reward-sensitivity picture")
    add_config_arg(sens)
    sens.add_argument("--out", metavar="FIG.png", type=out_file, required=True,
                      help="the figure to write (.png, .svg or .pdf)")
    sens.add_argument("--flight-status", choices=("N", "ELPract", "ELASAP"), default="N",
                      help="the flight status the picture is drawn for: N (nominal), ELPract or "
                           "ELASAP (emergency landing) (default %(default)s)")
    sens.set_defaults(handler=_cmd_sensitivity)

