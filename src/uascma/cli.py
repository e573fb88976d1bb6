"""The ``uascma`` command line.

Every error a user can cause (bad config, bad model file, bad argument) prints one line
``uascma: error: ...`` on stderr and exits with code 2, with no traceback.

Command groups are added by ``_add_<group>`` functions, one per group; each subcommand's handler
takes the parsed arguments and returns the process exit code.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from uascma import __version__
from uascma.errors import UascmaError
from uascma.validate import (
    arg_float,
    arg_float_list,
    arg_int,
    out_dir,
    out_file,
    prepare_outputs,
    worker_count,
)

EXIT_USAGE = 2
#: Largest run or step count the command line accepts (the memory budget may refuse less).
MAX_COUNT = 10**12
#: Largest seed (the simulators' seeds are unsigned 64-bit; 63 bits keep every platform happy).
MAX_SEED = 2**63 - 1
#: Largest --workers / --dask-local accepted at all (above the core count a warning is printed).
MAX_WORKERS = 1024


class CLIError(UascmaError):
    """A bad command-line argument."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _print_json(data: object) -> None:
    from uascma.io import dumps

    print(dumps(data, indent=2))


def _add_config_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="F", type=Path, default=None,
                        help="model config (TOML); default: the paper's "
                             "(uascma/configs/paper.toml)")


# --- model -----------------------------------------------------------------------------------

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
        _print_json(info)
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


def _add_model(sub: argparse._SubParsersAction) -> None:
    model = sub.add_parser("model", help="inspect the CMA decision model")
    msub = model.add_subparsers(dest="model_command", required=True, metavar="COMMAND")
    info = msub.add_parser("info", help="counts, names, discount and the consistency check")
    _add_config_arg(info)
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(handler=_cmd_model_info)


# --- solve -----------------------------------------------------------------------------------

MDP_SOLVERS = ("vi", "pi", "lp")


def _mdp_solver(name: str):
    from uascma.pomdp.mdpsolvers import LinearProgram, PolicyIteration, ValueIteration

    return {"vi": ValueIteration(), "pi": PolicyIteration(), "lp": LinearProgram()}[name]


def _cmd_solve_mdp(args: argparse.Namespace) -> int:
    from uascma.io import atomic_write_json
    from uascma.model.mdp import load_cma_mdp
    from uascma.report.mdp import explain_state, policy_document, policy_table

    mdp = load_cma_mdp(args.config)
    if args.explain is not None and args.explain not in mdp.states:
        from uascma.model.states import CMAState

        try:
            CMAState.parse(args.explain)
        except ValueError as exc:
            raise CLIError(f"--explain: {exc}") from None
    policy, info = _mdp_solver(args.algorithm).solve_info(mdp)
    result = policy_document(mdp, policy, info)
    if args.explain is not None:
        rows = explain_state(policy, mdp.available, args.explain)
        if args.json:
            _print_json({"state": args.explain, "q_values": rows})
        else:
            print(f"Q-values in {args.explain} (discount {mdp.discount}):")
            for r in rows:
                mark = "  <- optimal" if r["optimal"] else ""
                print(f"  {r['action']:<11}{r['q_value']:>10.4f}{mark}")
    elif args.json:
        _print_json(result)
    else:
        print(policy_table(policy))
        print(f"\n{info.algorithm}: {info.iterations} iterations, Bellman residual "
              f"{info.bellman_residual:.2e}, policy loss <= {info.policy_loss_bound:.2e}")
    if args.out is not None:
        atomic_write_json(args.out, result)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _add_solve(sub: argparse._SubParsersAction) -> argparse._SubParsersAction:
    solve = sub.add_parser("solve", help="solve the MDP or a POMDP")
    ssub = solve.add_subparsers(dest="solve_command", required=True, metavar="MODEL")
    mdp = ssub.add_parser("mdp", help="optimal MDP policy (value iteration by default)")
    _add_config_arg(mdp)
    mdp.add_argument("--algorithm", choices=MDP_SOLVERS, default="vi",
                     help="vi: value iteration, pi: policy iteration, lp: linear program (HiGHS)")
    mdp.add_argument("--json", action="store_true", help="print the policy as JSON")
    mdp.add_argument("--out", metavar="FILE", type=out_file, help="also write the JSON to FILE")
    mdp.add_argument("--explain", metavar="STATE",
                     help="print the Q-value of every available action in STATE "
                          "(e.g. 'N|NF|MM0|G|RM0')")
    mdp.set_defaults(handler=_cmd_solve_mdp)

    pomdp = ssub.add_parser("pomdp", help="solve a POMDP (a .pomdp file or the CMA POMDP)")
    pomdp.add_argument("file", nargs="?", metavar="FILE.pomdp", type=Path,
                       help="a Cassandra .pomdp file (.gz accepted); or use --p-obs")
    _add_cma_pomdp_args(pomdp, required=False)
    pomdp.add_argument("--solver", choices=POMDP_SOLVERS, default="sarsop")
    pomdp.add_argument("--precision", metavar="E", type=arg_float(), default=1e-3,
                       help="SARSOP: stop when upper - lower <= E at b0 (default 1e-3)")
    pomdp.add_argument("--timeout", metavar="S", type=arg_float(), default=None,
                       help="SARSOP: stop after S seconds (default: none)")
    pomdp.add_argument("--json", action="store_true", help="print the bounds as JSON")
    pomdp.add_argument("--quiet", action="store_true", help="no progress table")
    pomdp.add_argument("--out", metavar="POLICY", type=out_file,
                       help="write the policy: .npz (uascma) or .policy/.xml (APPL)")
    pomdp.set_defaults(handler=_cmd_solve_pomdp)
    return ssub


POMDP_SOLVERS = ("sarsop", "qmdp", "fib")


def _add_cma_pomdp_args(parser: argparse.ArgumentParser, *, required: bool) -> None:
    parser.add_argument("--p-obs", metavar="P", type=arg_float(), required=required,
                        help="build the CMA POMDP with observation accuracy P in [0.5, 1]")
    parser.add_argument("--battery", choices=("G", "M", "P", "unknown"), default="G",
                        help="battery health of the CMA POMDP's initial belief (default G)")
    _add_config_arg(parser)


def _cma_pomdp_from_args(args: argparse.Namespace):
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp

    if not 0.5 <= args.p_obs <= 1.0:
        raise CLIError(f"--p-obs {args.p_obs}: the observation accuracy must be in [0.5, 1]")
    return build_cma_pomdp(load_model_config(args.config), p_obs=args.p_obs,
                           battery=args.battery)


def _pomdp_from_args(args: argparse.Namespace):
    """The model to solve: a .pomdp file, or the CMA POMDP built from --p-obs."""
    if (args.file is None) == (args.p_obs is None):
        raise CLIError("give either FILE.pomdp or --p-obs P (not both)")
    if args.file is not None:
        from uascma.pomdp.cassandra import read_pomdp

        return read_pomdp(args.file)
    return _cma_pomdp_from_args(args)


def _cmd_solve_pomdp(args: argparse.Namespace) -> int:
    from uascma.pomdp.fib import FIBSolver
    from uascma.pomdp.qmdp import QMDPSolver
    from uascma.pomdp.sarsop import SARSOPSolver

    if args.out is not None and args.out.suffix.lower() not in (".npz", ".policy", ".xml"):
        raise CLIError(f"--out {args.out}: use a .npz, .policy or .xml file name")
    if not args.precision > 0:
        raise CLIError(f"--precision {args.precision}: must be > 0")
    if args.timeout is not None and not args.timeout > 0:
        raise CLIError(f"--timeout {args.timeout}: must be > 0 seconds")
    pomdp = _pomdp_from_args(args)
    if args.solver == "sarsop":
        solver = SARSOPSolver(precision=args.precision, timeout=args.timeout,
                              verbose=not args.quiet)
    else:
        solver = QMDPSolver() if args.solver == "qmdp" else FIBSolver()
    policy, info = solver.solve_info(pomdp)
    result = info.as_dict()
    if args.json:
        _print_json(result)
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


# --- export ----------------------------------------------------------------------------------

def _cmd_export_model(args: argparse.Namespace) -> int:
    import numpy as np

    from uascma.io import atomic_write
    from uascma.model.mdp import load_cma_mdp

    if args.out.suffix != ".npz":
        raise CLIError(f"--out {args.out}: the file name must end in .npz")
    mdp = load_cma_mdp(args.config)

    def write(tmp: Path) -> None:
        with tmp.open("wb") as fh:
            np.savez(fh, T=mdp.transitions, R=mdp.rewards, available=mdp.available,
                     discount=np.float64(mdp.discount), states=np.array(mdp.states, dtype=str),
                     actions=np.array(mdp.actions, dtype=str))

    atomic_write(args.out, write)
    print(f"wrote {args.out}: T {mdp.transitions.shape}, R {mdp.rewards.shape}, "
          f"discount {mdp.discount}")
    return 0


def _add_export(sub: argparse._SubParsersAction) -> argparse._SubParsersAction:
    export = sub.add_parser("export", help="export a model as plain arrays or a file format")
    esub = export.add_subparsers(dest="export_command", required=True, metavar="WHAT")
    model = esub.add_parser("model", help="the MDP as .npz: T (AxSxS), R (SxA), available, "
                                          "discount, states, actions")
    _add_config_arg(model)
    model.add_argument("--out", metavar="FILE.npz", type=out_file, required=True)
    model.set_defaults(handler=_cmd_export_model)
    pomdp = esub.add_parser("pomdp", help="the CMA POMDP as a Cassandra .pomdp file")
    _add_cma_pomdp_args(pomdp, required=True)
    pomdp.add_argument("--out", metavar="FILE.pomdp", type=out_file, required=True)
    pomdp.set_defaults(handler=_cmd_export_pomdp)
    return esub


def _cmd_export_pomdp(args: argparse.Namespace) -> int:
    from uascma.model.pomdp import for_cassandra
    from uascma.pomdp.cassandra import write_pomdp

    pomdp = _cma_pomdp_from_args(args)
    write_pomdp(for_cassandra(pomdp), args.out)
    print(f"wrote {args.out}: {pomdp.n_states} states, {pomdp.n_actions} actions, "
          f"{pomdp.n_observations} observations, P_o {args.p_obs}, battery {args.battery}")
    return 0


# --- sensitivity -----------------------------------------------------------------------------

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


def _add_sensitivity(sub: argparse._SubParsersAction) -> None:
    sens = sub.add_parser("sensitivity", help="the paper's reward-sensitivity picture")
    _add_config_arg(sens)
    sens.add_argument("--out", metavar="FIG.png", type=out_file, required=True)
    sens.add_argument("--flight-status", choices=("N", "ELPract", "ELASAP"), default="N")
    sens.set_defaults(handler=_cmd_sensitivity)


# --- fly (high-fidelity simulator; the subcommand lives in uascma.hifi.cli_fly) ---------------

def _add_fly(sub: argparse._SubParsersAction) -> None:
    from uascma.hifi.cli_fly import add_fly_parser

    add_fly_parser(sub)


# --- case-study (the paper's CMA case study; lives in uascma.hifi.case_study) ----------------

def _add_case_study(sub: argparse._SubParsersAction) -> None:
    from uascma.hifi.case_study import add_case_study_parser

    add_case_study_parser(sub)


# --- tmat ------------------------------------------------------------------------------------

def _policy_settings(args: argparse.Namespace, cache_dir: Path | None, *, verbose: bool):
    from uascma.policies import PolicySettings

    if not args.sarsop_precision > 0:
        raise CLIError(f"--sarsop-precision {args.sarsop_precision}: must be > 0")
    if args.sarsop_timeout is not None and not args.sarsop_timeout > 0:
        raise CLIError(f"--sarsop-timeout {args.sarsop_timeout}: must be > 0 seconds")
    from uascma.policies.online import pomcp_options

    return PolicySettings(sarsop_precision=args.sarsop_precision,
                          sarsop_timeout=args.sarsop_timeout, cache_dir=cache_dir,
                          verbose=verbose, **pomcp_options(args))


def _cmd_tmat_run(args: argparse.Namespace) -> int:
    from uascma.model.config import load_model_config
    from uascma.policies.build import default_cache_dir
    from uascma.tmat.sweep import CellSpec, run_cell, validate_cell_arguments

    try:
        validate_cell_arguments(args.policy, args.p_obs, args.battery, args.runs, args.steps,
                                allow_unknown=True)
    except UascmaError as exc:
        raise CLIError(str(exc)) from None
    config = load_model_config(args.config)
    settings = _policy_settings(args, None if args.no_cache else default_cache_dir(),
                                verbose=not args.json)
    bar = _LazyBar(f"tmat run {args.policy}", unit="run")  # shown for streamed runs only
    try:
        summary, _ = run_cell(CellSpec(args.policy, args.p_obs, args.battery), runs=args.runs,
                              steps=args.steps, seed=args.seed, config=config,
                              settings=settings, progress=bar)
    finally:
        bar.close()
    if args.json:
        _print_json(summary)
    else:
        s = summary
        print(f"{s['policy']} P_o={s['p_obs']} battery={s['battery']}: {s['runs']} runs x "
              f"{s['steps']} steps in {s['elapsed_s']:.2f} s")
        print(f"  original plan completed  {s['completion_rate']:.4f}  95% "
              f"[{s['completion_ci'][0]:.4f}, {s['completion_ci'][1]:.4f}]")
        print(f"  safe flights             {s['safety_rate']:.4f}  95% "
              f"[{s['safety_ci'][0]:.4f}, {s['safety_ci'][1]:.4f}]")
        print(f"  emergency landings {s['emergency_landing_rate']:.4f}, terminations "
              f"{s['termination_rate']:.4f}, failures {s['failure_rate']:.4f}")
        print(f"  mean reward {s['mean_reward']:.4f} +- {2 * s['reward_sem']:.4f} (2 SEM)")
        p = s["p_minmax"]
        print(f"  P_MinMax mean {p['mean']:.4f}, std {p['std']:.4f}, min {p['min']:.4f}")
    return 0


def _cmd_tmat_sweep(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from uascma.model.config import load_model_config
    from uascma.report.tmat import completion_vs_safety, reward_vs_pobs
    from uascma.tmat.sweep import (
        pooled_p_minmax,
        run_sweep,
        sweep_cells,
        validate_cell_arguments,
    )

    policies = args.policies.split(",") if args.policies else None
    p_obs = args.p_obs  # a list of floats in (0.5, 1] (arg_float_list), or None
    batteries = args.battery.split(",") if args.battery else None
    kwargs = {k: v for k, v in (("policies", policies), ("p_obs", p_obs),
                                ("batteries", batteries)) if v}
    cells = sweep_cells(**kwargs)
    try:
        for cell in cells:
            validate_cell_arguments(cell.policy, cell.p_obs, cell.battery, args.runs, args.steps)
    except UascmaError as exc:
        raise CLIError(str(exc)) from None
    config = load_model_config(args.config)
    settings = _policy_settings(args, args.out, verbose=False)
    bars = []  # the bar appears with the first cell (a refused sweep prints one error line)

    def progress(cell, skipped):
        if not bars:
            bars.append(tqdm(total=len(cells), unit="cell", desc="tmat sweep", file=sys.stderr))
        bars[0].set_postfix_str(f"{cell.name}{' (done before)' if skipped else ''}")
        bars[0].update(1)

    try:
        summaries = run_sweep(args.out, runs=args.runs, steps=args.steps, seed=args.seed,
                              cells=cells, config=config, settings=settings, progress=progress)
    finally:
        for bar in bars:
            bar.close()
    for battery in sorted({c.battery for c in cells}, key="GMP".index):
        completion_vs_safety(summaries, battery, args.out / f"completion_vs_safety_{battery}.png")
        reward_vs_pobs(summaries, battery, args.out / f"reward_vs_pobs_{battery}.png")
    print(f"wrote {args.out / 'results.csv'} and the figures ({len(summaries)} cells)")
    if any(c.policy == "map-mdp" for c in cells):
        p = pooled_p_minmax(summaries)
        print(f"map-mdp P_MinMax over {p['runs']} runs: mean {p['mean']:.4f}, std {p['std']:.4f}, "
              f"min {p['min']:.4f} (paper: 0.991, 0.031, 0.5073)")
    return 0


def _add_sarsop_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sarsop-precision", type=arg_float(), default=1e-3, metavar="E",
                        help="target gap of the SARSOP solves (default 1e-3)")
    parser.add_argument("--sarsop-timeout", type=arg_float(), default=60.0, metavar="S",
                        help="time limit of each SARSOP solve in seconds (default 60)")


def _add_pomcp_args(parser: argparse.ArgumentParser) -> None:
    from uascma.cli_pomcp import add_pomcp_arguments

    add_pomcp_arguments(parser)


def _add_tmat(sub: argparse._SubParsersAction) -> None:
    from uascma.names import POLICY_NAMES

    tmat = sub.add_parser("tmat", help="transition-matrix simulations of the policies")
    tsub = tmat.add_subparsers(dest="tmat_command", required=True, metavar="COMMAND")
    run = tsub.add_parser("run", help="simulate one policy at one P_o and battery health")
    run.add_argument("--policy", required=True, metavar="NAME",
                     help=f"one of {', '.join(POLICY_NAMES)}")
    run.add_argument("--p-obs", type=arg_float(), required=True, metavar="P",
                     help="observation accuracy in (0.5, 1]")
    run.add_argument("--battery", default="G", metavar="G|M|P|unknown",
                     help="battery health (unknown: drawn from the config's prior, which is "
                          "also the policies' initial belief)")
    run.add_argument("--runs", type=arg_int(1, MAX_COUNT), default=5000, metavar="N")
    run.add_argument("--steps", type=arg_int(1, MAX_COUNT), default=100, metavar="K")
    run.add_argument("--seed", type=arg_int(0, MAX_SEED), default=0, metavar="S")
    run.add_argument("--json", action="store_true")
    run.add_argument("--no-cache", action="store_true",
                     help="solve the POMDP policy afresh (default: cache it in "
                          "$UASCMA_CACHE_DIR or ~/.cache/uascma)")
    _add_sarsop_args(run)
    _add_pomcp_args(run)
    _add_config_arg(run)
    run.set_defaults(handler=_cmd_tmat_run)

    sweep = tsub.add_parser("sweep", help="every policy x P_o x battery health; table and figures")
    sweep.add_argument("--out", type=out_dir, required=True, metavar="DIR")
    sweep.add_argument("--runs", type=arg_int(1, MAX_COUNT), default=5000, metavar="N")
    sweep.add_argument("--steps", type=arg_int(1, MAX_COUNT), default=100, metavar="K")
    sweep.add_argument("--seed", type=arg_int(0, MAX_SEED), default=0, metavar="S")
    sweep.add_argument("--policies", metavar="A,B", help="comma-separated subset of policies")
    sweep.add_argument("--p-obs", metavar="P,Q", type=arg_float_list(0.5, 1.0, lo_open=True),
                       help="comma-separated P_o values "
                                                       "(default 1.0,0.9,0.8,0.7,0.6)")
    sweep.add_argument("--battery", metavar="G,M,P", help="comma-separated battery healths")
    _add_sarsop_args(sweep)
    _add_pomcp_args(sweep)
    _add_config_arg(sweep)
    sweep.set_defaults(handler=_cmd_tmat_sweep)


# --- campaign --------------------------------------------------------------------------------

def _cmd_campaign_run(args: argparse.Namespace) -> int:
    from uascma.campaign import load_spec, run_campaign

    spec = load_spec(args.spec)
    _check_executor_args(args)
    bar, progress = _campaign_progress_bar(f"campaign {spec.name}")
    try:
        counts = run_campaign(spec, args.out, workers=worker_count(args.workers),
                              scheduler=args.scheduler, dask_local=args.dask_local,
                              force_new=args.force_new, progress=progress, log=bar.write,
                              policy_cache=args.policy_cache)
    finally:
        bar.close()
    print(f"{args.out}: {counts['run']} tasks run, {counts['skipped']} already done "
          f"({counts['tasks']} in all)")
    return 0


def _cmd_campaign_status(args: argparse.Namespace) -> int:
    from uascma.campaign.runner import campaign_tasks
    from uascma.campaign.spec import parse_spec
    from uascma.campaign.store import open_existing

    with open_existing(args.dir) as store:
        meta = store.campaign_meta()
        spec = parse_spec(meta["spec"])
        counts = store.counts()
    cells = sorted({t.cell for t in campaign_tasks(spec)}, key=lambda c: c)
    total = done = 0
    rows = []
    for cell in cells:
        c = counts.get(cell, {"runs": 0, "errors": 0})
        total += spec.runs_per_cell
        done += c["runs"]
        rows.append({"cell": cell, "runs": c["runs"], "of": spec.runs_per_cell,
                     "errors": c["errors"]})
    if args.json:
        _print_json({"name": spec.name, "runs": done, "of": total, "cells": rows})
    else:
        print(f"campaign {spec.name!r} ({spec.simulator}): {done}/{total} runs")
        for r in rows:
            mark = f", {r['errors']} errors" if r["errors"] else ""
            print(f"  {r['cell']:<24} {r['runs']:>6}/{r['of']}{mark}")
    return 0


def _campaign_progress_bar(desc: str):
    """A tqdm bar on stderr (tasks, with the ETA) and the ``progress(done, total)`` that
    drives it. The bar appears at the first progress call, so that a run refused before it
    starts (a locked folder, a bad spec) prints its one error line only."""
    bar = _LazyBar(desc)
    return bar, bar


class _LazyBar:
    def __init__(self, desc: str, unit: str = "task"):
        self.desc = desc
        self.unit = unit
        self._bar = None

    def _get(self):
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(unit=self.unit, desc=self.desc, file=sys.stderr)
        return self._bar

    def __call__(self, done: int, total: int) -> None:
        bar = self._get()
        bar.total = total
        bar.n = done
        bar.refresh()

    def write(self, line: str) -> None:
        self._get().write(line)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _check_executor_args(args: argparse.Namespace) -> None:
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers {args.workers}: must be >= 1")
    if args.dask_local is not None and args.dask_local < 1:
        raise CLIError(f"--dask-local {args.dask_local}: must be >= 1")
    if args.scheduler is not None and not args.scheduler.startswith(("tcp://", "tls://")):
        raise CLIError(f"--scheduler {args.scheduler}: expected tcp://HOST:PORT")


def _add_executor_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", type=arg_int(1, MAX_WORKERS), default=None, metavar="N",
                        help="local worker processes (default: one per core)")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help="an existing Dask scheduler")
    parser.add_argument("--dask-local", type=arg_int(1, MAX_WORKERS), metavar="N",
                        help="start a Dask LocalCluster with N workers (dashboard link printed)")


def _add_campaign(sub: argparse._SubParsersAction) -> None:
    campaign = sub.add_parser("campaign", help="Monte Carlo campaigns (resumable)")
    csub = campaign.add_subparsers(dest="campaign_command", required=True, metavar="COMMAND")
    run = csub.add_parser("run", help="run or resume a campaign into a folder")
    run.add_argument("spec", type=Path, metavar="SPEC.toml")
    run.add_argument("--out", type=out_dir, required=True, metavar="DIR")
    _add_executor_args(run)
    run.add_argument("--force-new", action="store_true",
                     help="discard what DIR holds and start again")
    run.add_argument("--policy-cache", type=out_dir, metavar="DIR2",
                     help="keep the solved POMDP policies in DIR2/policies (shared between "
                          "campaigns) instead of DIR/policies")
    run.set_defaults(handler=_cmd_campaign_run)
    status = csub.add_parser("status", help="progress per cell of a campaign folder")
    status.add_argument("dir", type=Path, metavar="DIR")
    status.add_argument("--json", action="store_true")
    status.set_defaults(handler=_cmd_campaign_status)


def _cmd_report(args: argparse.Namespace) -> int:
    from uascma.report.campaign import make_report

    path = make_report(args.dir)
    print(f"wrote {path} and {path.parent / 'summary.md'}")
    return 0


def _add_report(sub: argparse._SubParsersAction) -> None:
    report = sub.add_parser("report", help="figures, tables and an HTML report of a campaign")
    report.add_argument("dir", type=Path, metavar="DIR")
    report.set_defaults(handler=_cmd_report)


def _cmd_compare(args: argparse.Namespace) -> int:
    from uascma.io import atomic_write_text
    from uascma.report.compare import (
        campaign_summaries,
        comparison_markdown,
        comparison_rows,
        gap_summary,
    )

    labels = tuple(args.labels.split(",")) if args.labels else (args.a.name, args.b.name)
    if len(labels) != 2 or not all(labels):
        raise CLIError(f"--labels {args.labels!r}: expected two names, A,B")
    a, _ = campaign_summaries(args.a)
    b, _ = campaign_summaries(args.b)
    rows = comparison_rows(a, b)
    if not rows:
        raise UascmaError(f"{args.a} and {args.b} have no cell (battery, policy, P_o) in common")
    if args.json:
        _print_json({"labels": list(labels), "cells": rows, "gaps": gap_summary(rows)})
    else:
        table = comparison_markdown(rows, labels)
        print(table, end="")
        if args.out is not None:
            atomic_write_text(args.out, table)
            print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _add_compare(sub: argparse._SubParsersAction) -> None:
    cmp = sub.add_parser("compare", help="two campaigns side by side: rates per cell with 95 %% "
                                         "intervals and the gaps")
    cmp.add_argument("a", type=Path, metavar="DIR_A")
    cmp.add_argument("b", type=Path, metavar="DIR_B")
    cmp.add_argument("--labels", metavar="A,B", help="column names (default: the folders')")
    cmp.add_argument("--out", type=out_file, metavar="FILE.md", help="also write the table")
    cmp.add_argument("--json", action="store_true")
    cmp.set_defaults(handler=_cmd_compare)


# --- reproduce (the paper's results end to end) ----------------------------------------------

def _cmd_reproduce(args: argparse.Namespace) -> int:
    from uascma.reproduce import reproduce

    _check_executor_args(args)
    bars: dict[str, tuple] = {}

    def progress(step: str, done: int, total: int) -> None:
        if step not in bars:
            bars[step] = _campaign_progress_bar(f"{step} campaign")
        bars[step][1](done, total)

    def log(line: str) -> None:
        for bar, _ in bars.values():
            bar.close()
        bars.clear()
        print(line, file=sys.stderr, flush=True)

    try:
        page = reproduce(args.out, quick=args.quick, workers=worker_count(args.workers),
                         scheduler=args.scheduler, dask_local=args.dask_local, log=log,
                         progress=progress,
                         specs={"tmat": args.tmat_spec, "hifi": args.hifi_spec})
    finally:
        for bar, _ in bars.values():
            bar.close()
    print(f"wrote {page} (and {page.parent / 'summary.md'})")
    return 0


def _add_reproduce(sub: argparse._SubParsersAction) -> None:
    rep = sub.add_parser("reproduce", help="the paper's results end to end: MDP, POMDPs, both "
                                           "campaigns, the case study and the report")
    rep.add_argument("--out", type=out_dir, required=True, metavar="DIR",
                     help="folder for every result (a rerun resumes)")
    rep.add_argument("--quick", action="store_true",
                     help="small campaigns (minutes) instead of the paper's sizes (hours)")
    rep.add_argument("--tmat-spec", type=Path, metavar="F",
                     help="transition-matrix campaign spec instead of configs/paper-tmat.toml "
                          "(quick-tmat.toml with --quick)")
    rep.add_argument("--hifi-spec", type=Path, metavar="F",
                     help="high-fidelity campaign spec instead of configs/paper-hifi.toml "
                          "(quick-hifi.toml with --quick)")
    _add_executor_args(rep)
    rep.set_defaults(handler=_cmd_reproduce)


# --- main ------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    """The full argument parser."""
    parser = _Parser(prog="uascma", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"uascma {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)
    _add_model(sub)
    solve_sub = _add_solve(sub)
    _add_export(sub)
    _add_sensitivity(sub)
    _add_fly(sub)
    _add_case_study(sub)
    _add_tmat(sub)
    _add_campaign(sub)
    _add_report(sub)
    _add_compare(sub)
    _add_reproduce(sub)
    from uascma import cli_analysis  # verify, solve cmdp, calibrate

    cli_analysis.add_solve_cmdp(solve_sub)
    cli_analysis.add_verify(sub)
    cli_analysis.add_calibrate(sub)
    from uascma import cli_fit  # fit, robustness

    cli_fit.add_fit(sub)
    cli_fit.add_robustness(sub)
    from uascma.claims.cli import add_claims_parser  # the claims ledger (issue 14)

    add_claims_parser(sub)
    return parser


def _expected_failure(exc: BaseException) -> str | None:
    """The one-line message of an expected failure (a path, a store, a decode error), or
    ``None`` for a bug (which keeps its traceback)."""
    if isinstance(exc, UascmaError):
        return str(exc)
    if isinstance(exc, BrokenPipeError):
        return "the output was closed before everything was written (broken pipe)"
    if isinstance(exc, OSError):
        where = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
        return f"{where + ': ' if where else ''}{exc.strerror or exc}"
    if isinstance(exc, UnicodeError):
        return f"not valid text: {exc}"
    if isinstance(exc, RecursionError):
        return "the input is nested too deeply"
    if isinstance(exc, MemoryError):
        return "out of memory (set UASCMA_MEMORY_BUDGET lower to be refused earlier)"
    json = sys.modules.get("json")
    if json is not None and isinstance(exc, json.JSONDecodeError):
        return f"not valid JSON: {exc}"
    sqlite3 = sys.modules.get("sqlite3")
    if sqlite3 is not None and isinstance(exc, sqlite3.Error):
        return f"result store (SQLite): {exc}"
    zipfile = sys.modules.get("zipfile")
    if zipfile is not None and isinstance(exc, zipfile.BadZipFile):
        return f"not a valid .npz/zip file: {exc}"
    return None


def _quiet_stdout() -> None:
    """After a broken pipe: send what is left of stdout to /dev/null (no error at exit)."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # pragma: no cover - stdout is not a file
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 ok, 1 a check failed, 2 bad input).

    Every expected failure (bad argument or config, a path that cannot be read or written, a
    corrupt store or file, a broken pipe) is one line ``uascma: error: ...`` on stderr and exit
    code 2; output locations are checked before the work starts.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (one line, already printed), --help, --version
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    try:
        prepare_outputs(args)
        return int(args.handler(args))
    except KeyboardInterrupt:
        print("uascma: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        message = _expected_failure(exc)
        if message is None:
            raise
        if isinstance(exc, BrokenPipeError):
            _quiet_stdout()
        print(f"uascma: error: {' '.join(message.split())}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
