"""The ``uascma fit`` and ``uascma robustness`` subcommands (registered by
:func:`uascma.cli.build_parser`): fitting the open numbers to the paper's fingerprints
(:mod:`uascma.analysis.fit`) and sweeping them over their plausible ranges
(:mod:`uascma.analysis.robustness`). Same conventions as the rest of the CLI: a user error is one
line and exit code 2, ``--json`` prints JSON, files are written atomically.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uascma.cli.common import CLIError, add_config_arg, print_json
from uascma.progress import ProgressEvent
from uascma.validate import out_dir, out_file


def _positive(flag: str, value: int) -> None:
    if value < 1:
        raise CLIError(f"{flag} {value}: must be >= 1")


# --- fit -------------------------------------------------------------------------------------

def _print_progress(event: ProgressEvent) -> None:
    """A fit's progress, one line on stderr per event: ``generation 3/10: best ...`` for the
    search, ``3/12 NAME: VERDICT ...`` for the checks of each parameter."""
    counts = (f"{event.unit} {event.done}/{event.total}:" if event.unit == "generation"
              else f"{event.done}/{event.total}")
    print(f"{counts} {event.note}", file=sys.stderr, flush=True)


def _cmd_fit_run(args: argparse.Namespace) -> int:
    from uascma.analysis.fit import FitSettings, fit

    for flag, value in (("--runs-per-cell", args.runs_per_cell), ("--popsize", args.popsize),
                        ("--maxiter", args.maxiter)):
        _positive(flag, value)
    settings = FitSettings(runs_per_cell=args.runs_per_cell, popsize=args.popsize,
                           maxiter=args.maxiter, seed=args.seed)
    doc = fit(args.out, base_path=args.config, settings=settings,
              progress=_print_progress)
    print(f"best objective {doc['search']['total']:.4f} after {doc['evaluations']} evaluations "
          f"({doc['elapsed_s']:.0f} s); wrote {Path(args.out) / 'paper-fit.toml'} and "
          f"{Path(args.out) / 'fit.json'}")
    return 0


def _fingerprint_settings(args: argparse.Namespace):
    from uascma.analysis.fit import FingerprintSettings

    _positive("--runs-per-cell", args.runs_per_cell)
    return FingerprintSettings(runs_per_cell=args.runs_per_cell, seed=args.seed)


def _cmd_fit_check(args: argparse.Namespace) -> int:
    from uascma.analysis.fit import PAPER_PMM, fingerprints, objective_value, orderings
    from uascma.configio import read_toml
    from uascma.model.config import load_model_config

    config = load_model_config(args.config)
    fp = fingerprints(config, _fingerprint_settings(args))
    ordered = orderings(read_toml(config.path))
    doc = {"config": config.path, "config_sha256": config.sha256, **fp.as_dict(),
           "objective": objective_value(fp.residuals), "orderings": ordered,
           "fit_targets": list(config.fit_targets)}
    if args.json:
        print_json(doc)
        return 0
    pmm = fp.p_minmax
    print(f"model {config.name!r} from {config.path}")
    print(f"P_MinMax (map-mdp, {pmm['runs']} runs, seed {args.seed}): mean {pmm['mean']:.4f}, "
          f"std {pmm['std']:.4f}, min {pmm['min']:.4f} (paper {PAPER_PMM['mean']}, "
          f"{PAPER_PMM['std']}, {PAPER_PMM['min']})")
    order = ", ".join(f"{r['action']} {r['q_value']:.4f}" for r in fp.worked_example)
    print(f"worked example N|NF|MM0|G|RM0: {order}")
    print("jam with MM0, RM1: " + ", ".join(
        f"{s} -> {a} (best landing - NoOp {fp.jam_margins[s]:+.3f})"
        for s, a in fp.jam_actions.items()))
    print(f"sensitivity quadrants differing from paper.toml: {fp.sensitivity_mismatches or 'none'}")
    print(f"case-study decisions wrong: {fp.case_study_mismatches or 'none'}")
    print(f"results-shape violations: {fp.shape_violations or 'none'}")
    print("residuals: " + ", ".join(f"{k} {v:.3g}" for k, v in fp.residuals.items()))
    print(f"objective {doc['objective']:.4f}")
    for o in ordered:
        shown = ", ".join(f"{v:.4g}" for v in o["values"].values())
        print(f"ordering {o['ordering']}: {'holds' if o['holds'] else 'BROKEN'} ({shown})")
    print(f"fitted to (never counted as reproduced): {', '.join(config.fit_targets) or 'none'}")
    return 0


def _cmd_fit_identify(args: argparse.Namespace) -> int:
    from uascma.analysis.fit import local_sensitivity
    from uascma.configio import read_toml
    from uascma.io import atomic_write_json
    from uascma.model.config import default_config_path, load_model_config, resolve_config_path

    if args.out.suffix.lower() != ".json":
        raise CLIError(f"--out {args.out}: the file name must end in .json")
    path = default_config_path() if args.config is None else resolve_config_path(args.config)
    load_model_config(path)  # one-line error for a bad config
    doc = local_sensitivity(read_toml(path), _fingerprint_settings(args),
                            progress=_print_progress)
    doc["config"] = str(path)
    atomic_write_json(args.out, doc)
    for row in doc["parameters"]:
        print(f"{row['parameter']:<28} {row['value']:<12.6g} {row['verdict']:<7} "
              f"objective change {row['objective_change']:.3g}"
              + (f"; changes {', '.join(row['discrete_changed'])}" if row["discrete_changed"]
                 else ""))
    print(f"wrote {args.out}")
    return 0


def _cmd_fit_profile(args: argparse.Namespace) -> int:
    from uascma.analysis.fit import FingerprintSettings, profile
    from uascma.configio import read_toml
    from uascma.io import atomic_write_json
    from uascma.model.config import default_config_path, load_model_config, resolve_config_path

    if args.out.suffix.lower() != ".json":
        raise CLIError(f"--out {args.out}: the file name must end in .json")
    _positive("--runs-per-cell", args.runs_per_cell)
    if args.points < 2:
        raise CLIError(f"--points {args.points}: must be >= 2")
    if not args.band > 0:
        raise CLIError(f"--band {args.band:g}: must be > 0")
    path = default_config_path() if args.config is None else resolve_config_path(args.config)
    load_model_config(path)  # one-line error for a bad config
    doc = profile(read_toml(path), FingerprintSettings(runs_per_cell=args.runs_per_cell,
                                                       seed=args.seed),
                  points=args.points, band=args.band,
                  progress=_print_progress)
    doc["config"] = str(path)
    atomic_write_json(args.out, doc)
    print(f"| parameter | fitted | the targets allow (objective within {args.band:g} of the "
          "profile's minimum) | at most | searched range (with the orderings) | band's ends "
          "| share of the bounds | verdict |")
    print("|---|---:|---|---|---|---|---:|---|")
    for row in doc["parameters"]:
        lo, hi = row["allowed"]
        olo, ohi = row["allowed_at_most"]
        rlo, rhi = row["range"]
        note = (" (and elsewhere)" if row["also_in_band_elsewhere"] else "") + (
            "" if row["fitted_in_band"] else " (around the profile's minimum)")
        print(f"| `{row['parameter']}` | {row['value']:.4g} | [{lo:.4g}, {hi:.4g}]{note} | "
              f"[{olo:.4g}, {ohi:.4g}] | [{rlo:.4g}, {rhi:.4g}] | {row['ends']} | "
              f"{row['share_of_bounds']:.2f} | {row['verdict']} |")
    print(f"wrote {args.out}")
    return 0


def _fit_command(fsub: argparse._SubParsersAction, name: str, help: str,
                 handler: Callable[[argparse.Namespace], int], *, runs: tuple[int, str],
                 out: tuple[Callable[[str], Any], str, str] | None = None,
                 seed_help: str = "seed of the runs (default %(default)s)"
                 ) -> argparse.ArgumentParser:
    """A ``uascma fit`` subcommand with the arguments they share: the config, ``--out`` (its
    type, metavar and help) when it writes one, ``--runs-per-cell`` (default and help) and
    ``--seed``."""
    cmd = fsub.add_parser(name, help=help)
    add_config_arg(cmd)
    if out is not None:
        out_type, metavar, out_help = out
        cmd.add_argument("--out", type=out_type, required=True, metavar=metavar, help=out_help)
    cmd.add_argument("--runs-per-cell", type=int, default=runs[0], metavar="N", help=runs[1])
    cmd.add_argument("--seed", type=int, default=0, metavar="S", help=seed_help)
    cmd.set_defaults(handler=handler)
    return cmd


def add_fit(sub: argparse._SubParsersAction) -> None:
    """``uascma fit run|check|identify|profile|claims``."""
    fit = sub.add_parser("fit", help="infer the paper's open numbers from its fingerprints")
    fsub = fit.add_subparsers(dest="fit_command", required=True, metavar="SUBCOMMAND",
                              parser_class=type(fit))
    run = _fit_command(fsub, "run", "search the open numbers (differential evolution); writes "
                       "DIR/paper-fit.toml, fit.json, evaluations.jsonl", _cmd_fit_run,
                       out=(out_dir, "DIR", "folder for the results (a rerun resumes from "
                            "evaluations.jsonl)"),
                       runs=(300, "map-mdp runs per (battery, P_o) cell inside the objective "
                             "(default 300)"),
                       seed_help="seed of the search and the runs (default %(default)s)")
    run.add_argument("--popsize", type=int, default=3, help="differential evolution's "
                     "population multiplier (default 3)")
    run.add_argument("--maxiter", type=int, default=10, help="generations (default 10)")

    check = _fit_command(fsub, "check", "every fingerprint of a config and its residual",
                         _cmd_fit_check, runs=(5000, "map-mdp runs per cell for P_MinMax "
                                               "(default 5000, the paper's)"))
    check.add_argument("--json", action="store_true", help="print the fingerprints as JSON")

    _fit_command(fsub, "identify", "local sensitivity of the fingerprints to every open "
                 "parameter (which ones they pin down)", _cmd_fit_identify,
                 out=(out_file, "FILE.json", "the sensitivities as JSON (an existing file is "
                      "replaced atomically; a folder, FIFO or device there is refused)"),
                 runs=(1000, "map-mdp runs per cell (default %(default)s)"))

    prof = _fit_command(fsub, "profile", "the objective along each searched number, the others "
                        "held: the interval the targets allow", _cmd_fit_profile,
                        out=(out_file, "FILE.json", "the profiles as JSON (an existing file is "
                             "replaced atomically; a folder, FIFO or device there is refused)"),
                        runs=(300, "map-mdp runs per cell (default %(default)s, the search's)"))
    prof.add_argument("--points", type=int, default=25, metavar="K",
                      help="values per parameter over its search range (default %(default)s)")
    prof.add_argument("--band", type=float, default=1.0, metavar="D",
                      help="the objective may exceed the profile's minimum by D inside the "
                           "allowed interval (default %(default)s)")
    add_fit_claims(fsub)


# --- robustness ------------------------------------------------------------------------------

def _cmd_robustness(args: argparse.Namespace) -> int:
    from uascma.analysis.robustness import load_robustness_spec, run_robustness, write_report
    from uascma.campaign.runner import default_workers
    from uascma.cli.common import campaign_progress_bar, check_executor_args
    from uascma.report.robustness import write_figures

    check_executor_args(args)
    spec = load_robustness_spec(args.spec)
    if not args.report_only:
        bar, progress = campaign_progress_bar(f"robustness {spec.name}", unit="model")
        try:
            counts = run_robustness(spec, args.out, workers=args.workers or default_workers(),
                                    scheduler=args.scheduler, dask_local=args.dask_local,
                                    force_new=args.force_new, progress=progress)
        finally:
            bar.close()
        print(f"{counts['run']} models evaluated, {counts['skipped']} already stored "
              f"(of {counts['models']})")
    doc = write_report(spec, args.out)
    write_figures(doc, args.out)  # drawn from the document (uascma.report is above analysis)
    print(f"wrote {Path(args.out) / 'robustness.md'} ({doc['models_done']} of "
          f"{doc['models_expected']} models" + (", with the heat map" if doc["sobol"] else
                                                 "; Sobol indices once every model is done")
          + ")")
    return 0


def add_robustness(sub: argparse._SubParsersAction) -> None:
    """``uascma robustness SPEC --out DIR``."""
    from uascma.cli.common import add_executor_args

    rob = sub.add_parser("robustness", help="how often each transition-matrix claim holds over "
                                            "the open numbers' plausible ranges (resumable)")
    rob.add_argument("spec", type=Path, metavar="SPEC.toml",
                     help="ranges spec (e.g. configs/robustness.toml)")
    rob.add_argument("--out", type=out_dir, required=True, metavar="DIR",
                     help="folder for the sweep (DIR/campaign) and its report; a rerun resumes")
    add_executor_args(rob)
    rob.add_argument("--force-new", action="store_true",
                     help="discard the models DIR holds and start again")
    rob.add_argument("--report-only", action="store_true",
                     help="write the report from the models stored so far, run nothing")
    rob.set_defaults(handler=_cmd_robustness)


def _cmd_fit_claims(args: argparse.Namespace) -> int:
    from uascma.analysis.fit import claims_markdown, mark_fitted
    from uascma.analysis.robustness import claims_at_config, load_robustness_spec
    from uascma.campaign.spec import load_spec

    if args.runs_per_cell is not None:
        _positive("--runs-per-cell", args.runs_per_cell)
    if args.sarsop_timeout is not None and not args.sarsop_timeout > 0:
        raise CLIError(f"--sarsop-timeout {args.sarsop_timeout}: must be > 0 seconds")
    spec = load_robustness_spec(args.spec)
    sizes = load_spec(args.sizes)  # the ledger's sizes: the paper campaign's
    if sizes.simulator != "tmat":
        raise CLIError(f"--sizes {args.sizes}: a transition-matrix campaign (simulator = "
                       f'"tmat") gives the sizes, not a {sizes.simulator!r} one')
    timeout = args.sarsop_timeout or sizes.sarsop_timeout_s
    configs = args.config or [None]
    docs = [mark_fitted(claims_at_config(
        spec, c, runs_per_cell=args.runs_per_cell or sizes.runs_per_cell,
        sarsop_timeout_s=timeout, p_obs=sizes.p_obs, steps=sizes.steps,
        sarsop_precision=sizes.sarsop_precision)) for c in configs]
    if args.json:
        print_json(docs)
        return 0
    print(claims_markdown(docs), end="")
    return 0


def add_fit_claims(fsub: argparse._SubParsersAction) -> None:
    """``uascma fit claims``."""
    claims = fsub.add_parser("claims", help="the ledger's transition-matrix claims of one or "
                                            "more configs, side by side, at the ledger's sizes; "
                                            "a config's fit targets show as fitted")
    claims.add_argument("--config", action="append", type=Path, metavar="F",
                        help="model config or packaged name; repeat for a side-by-side table "
                             "(default: the paper's)")
    claims.add_argument("--spec", type=Path, default=Path("configs/robustness.toml"),
                        metavar="SPEC.toml", help="which cells each claim reads (its "
                        "[evaluation] table: the figure's battery, the P_MinMax design, the "
                        "seed; default configs/robustness.toml)")
    claims.add_argument("--sizes", type=Path, default=Path("configs/paper-tmat.toml"),
                        metavar="CAMPAIGN.toml", help="the campaign whose sizes the claims are "
                        "decided at: runs per cell, steps, the figure's P_o, the SARSOP budget "
                        "(default configs/paper-tmat.toml, the paper's: 5000 runs of 100 steps)")
    claims.add_argument("--runs-per-cell", type=int, default=None, metavar="N",
                        help="runs per cell instead of the campaign's")
    claims.add_argument("--sarsop-timeout", type=float, default=None, metavar="S",
                        help="time limit of each SARSOP solve in seconds instead of the "
                             "campaign's")
    claims.add_argument("--json", action="store_true", help="print the claims as JSON")
    claims.set_defaults(handler=_cmd_fit_claims)
