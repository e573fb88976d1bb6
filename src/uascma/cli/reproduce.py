"""``uascma reproduce``: the paper's results end to end."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uascma.cli.common import (
    LazyBar,
    add_executor_args,
    check_executor_args,
)
from uascma.progress import ProgressEvent
from uascma.validate import (
    out_dir,
    worker_count,
)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from uascma.hifi import compiled_flight
    from uascma.reproduce import reproduce, reproduce_configs

    compiled_flight.prebuild()  # the flights' kernels compile while the first steps run

    check_executor_args(args)
    shown: dict[str, LazyBar] = {}  # the progress display of the step running now

    def progress(event: ProgressEvent) -> None:
        if event.step not in shown:
            close()
            shown[event.step] = LazyBar(f"{event.step} campaign")
        shown[event.step].on_progress(event)

    def log(line: str) -> None:
        # above the running step's bar (a campaign logs its slow preparations while it runs)
        bar = next(iter(shown.values()), None)
        if bar is None:
            print(line, file=sys.stderr, flush=True)
        else:
            bar.write(line)

    def close() -> None:
        for bar in shown.values():
            bar.close()
        shown.clear()

    variants = None
    if args.counterfactuals is not None:  # a bad variant file is one error before anything runs
        from uascma.reproduce.counterfactuals import select_variants

        variants = select_variants(args.counterfactuals or None, args.only)
    elif args.only:
        from uascma.errors import UascmaError

        raise UascmaError("--only names variants of --counterfactuals; give --counterfactuals")
    options = dict(quick=args.quick, workers=worker_count(args.workers),
                   scheduler=args.scheduler, dask_local=args.dask_local, log=log,
                   progress=progress, specs={"tmat": args.tmat_spec, "hifi": args.hifi_spec})
    try:
        pages = (reproduce_configs(args.out, args.configs, **options) if args.configs
                 else [reproduce(args.out, **options)])
    finally:
        close()
    for page in pages:
        print(f"wrote {page} (and {page.parent / 'summary.md'})")
    if variants is not None:
        from uascma.report.counterfactuals import COUNTERFACTUALS
        from uascma.reproduce.counterfactuals import run_counterfactuals

        try:
            run_counterfactuals(args.out, variants, workers=options["workers"],
                                scheduler=args.scheduler, dask_local=args.dask_local, log=log,
                                progress=progress)
        finally:
            close()
        print(f"wrote {args.out / COUNTERFACTUALS / 'matrix.md'} (and matrix.json)")
    return 0


def _name_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"{text!r}: a comma-separated list of variant names")
    return names


def _config_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"{text!r}: a comma-separated list of model configs "
                                         "(packaged names or files), e.g. paper,paper-fit")
    return names


def add_reproduce(sub: argparse._SubParsersAction) -> None:
    """Register ``reproduce``: the paper's results end to end."""
    rep = sub.add_parser("reproduce", help="the paper's results end to end: MDP, POMDPs, both "
                                           "campaigns, the case study and the report")
    rep.add_argument("--out", type=out_dir, required=True, metavar="DIR",
                     help="folder for every result (a rerun resumes)")
    rep.add_argument("--quick", action="store_true",
                     help="small campaigns instead of the paper's sizes (the step times of the "
                          "published paper-size run: docs/paper-results.md)")
    rep.add_argument("--tmat-spec", type=Path, metavar="F",
                     help="transition-matrix campaign spec instead of configs/paper-tmat.toml "
                          "(quick-tmat.toml with --quick)")
    rep.add_argument("--hifi-spec", type=Path, metavar="F",
                     help="high-fidelity campaign spec instead of configs/paper-hifi.toml "
                          "(quick-hifi.toml with --quick)")
    rep.add_argument("--configs", type=_config_list, metavar="C[,C...]",
                     help="model configs to run every step under (packaged names such as "
                          "paper,paper-fit, or files); several each into DIR/NAME/, which "
                          "`python -m uascma.report.results DIR docs` publishes together "
                          "(default: the paper's, into DIR)")
    rep.add_argument("--counterfactuals", nargs="?", const="", type=str, metavar="FILE",
                     help="then run the variants of FILE (default the packaged "
                          "counterfactuals.toml), each changing one mechanism against "
                          "the run (its first config's), into DIR/counterfactuals/NAME/, and "
                          "write the claims x variants matrix DIR/counterfactuals/matrix.md "
                          "(docs/claims-api.md, 'Counterfactual runs'); a rerun resumes")
    rep.add_argument("--only", type=_name_list, metavar="NAME[,NAME...]",
                     help="with --counterfactuals: only these variants")
    add_executor_args(rep)
    rep.set_defaults(handler=_cmd_reproduce)

