"""The campaign commands: ``campaign run|status|export``, ``report``, ``compare``."""

from __future__ import annotations

import argparse
import contextlib
import sys
from functools import partial
from pathlib import Path

from uascma.cli.common import (
    CLIError,
    add_cluster_args,
    add_command,
    add_executor_args,
    campaign_progress_bar,
    check_executor_args,
    cluster_from_args,
    print_json,
    refuse_options,
)
from uascma.errors import UascmaError
from uascma.io import say
from uascma.names import DEFAULT_CONNECT_TIMEOUT_S, DEFAULT_NO_WORKER_TIMEOUT_S
from uascma.validate import (
    arg_float,
    out_dir,
    out_file,
    worker_count,
)


def _cmd_campaign_run(args: argparse.Namespace) -> int:
    check_executor_args(args)  # the executor flags first: a bad address costs nothing
    cluster = cluster_from_args(args)
    from uascma.campaign import load_spec, run_campaign
    from uascma.campaign.runner import Stopped, check_campaign_duration, check_campaign_size

    spec = load_spec(args.spec)
    check_campaign_size(spec)  # what cannot fit at all is refused, not asked about
    check_campaign_duration(spec, yes=args.yes)
    if spec.simulator == "hifi":
        from uascma.hifi import compiled_flight

        compiled_flight.prebuild()  # compiled while the policies are solved
    desc = f"campaign {spec.name}"
    if len(spec.name) > _NAME_IN_BAR:  # a long name is said once, not in every update
        say(f"{desc}")
        desc = "campaign"
    bar, progress = campaign_progress_bar(desc)
    try:
        counts = run_campaign(spec, args.out, workers=worker_count(args.workers),
                              scheduler=args.scheduler, dask_local=args.dask_local,
                              force_new=args.force_new, progress=_quietly(progress),
                              log=_quietly(bar.write), policy_cache=args.policy_cache,
                              connect_timeout=args.connect_timeout,
                              no_worker_timeout=args.no_worker_timeout, cluster=cluster,
                              on_workers=_quietly(partial(_show_workers, bar)))
    except Stopped as stop:
        _quietly(bar.close)()
        say(f"uascma: stopped by {stop.name}: the tasks finished before it are stored in "
             f"{args.out}; run the same command again to resume")
        return 128 + stop.signum
    finally:
        _quietly(bar.close)()
    print(f"{args.out}: {counts['run']} tasks run, {counts['skipped']} already done "
          f"({counts['tasks']} in all)")
    return 0


def _show_workers(bar, count: int) -> None:
    """The live Dask worker count, after the progress counts."""
    bar.set_postfix(f"{count} worker{'' if count == 1 else 's'}")


#: Longest campaign name the progress line repeats (a longer one is printed once above it).
_NAME_IN_BAR = 40


def _quietly(fn):
    """``fn`` (a progress update or line on stderr) with its output errors swallowed: a run
    whose stderr is full or closed goes on and stores its results."""
    def call(*args):
        with contextlib.suppress(OSError, ValueError):
            fn(*args)
    return call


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
        print_json({"name": spec.name, "runs": done, "of": total, "cells": rows})
    else:
        print(f"campaign {spec.name!r} ({spec.simulator}): {done}/{total} runs")
        for r in rows:
            mark = f", {r['errors']} errors" if r["errors"] else ""
            print(f"  {r['cell']:<24} {r['runs']:>6}/{r['of']}{mark}")
    return 0


def _cmd_campaign_export(args: argparse.Namespace) -> int:
    """Write the runs stored since the last export as new Parquet part files (one per cell)
    in OUT/runs, OUT/transitions and OUT/observations, each a dataset pandas, polars and
    DuckDB read as one table; OUT/manifest.json records what is exported
    (docs/campaigns.md, "Export"). The per-cell summary table is uascma report's
    (DIR/report/summary.md)."""
    from uascma.campaign.export import export_parquet

    result = export_parquet(args.dir, args.out, force=args.force,
                            log=lambda line: say(f"uascma: notice: {line}"))
    if result.export is None:
        print(f"{result.out}: nothing new to export (the {result.total_runs:,} runs stored are "
              "all exported); nothing written")
        return 0
    counts = ", ".join(f"{result.rows[t]:,} {t} rows" for t in result.rows if result.rows[t])
    print(f"{result.out}: export {result.export}: {result.runs:,} new runs of {result.cells} "
          f"cells ({counts}) in {len(result.files)} files; {result.total_runs:,} runs exported "
          "in all")
    return 0


def _add_export(csub: argparse._SubParsersAction) -> None:
    export = add_command(csub, "export", _cmd_campaign_export,
                         help="the campaign's runs (and a high-fidelity campaign's per-run "
                              "transition and observation counts) as Parquet files, adding what "
                              "is new")
    export.add_argument("dir", type=Path, metavar="DIR", help="a campaign folder")
    export.add_argument("--format", choices=("parquet",), default="parquet",
                        help="the file format (default parquet)")
    export.add_argument("--out", type=out_dir, metavar="OUT",
                        help="the export folder (default DIR/export); a rerun adds what is new")
    export.add_argument("--force", action="store_true",
                        help="start the export over: rewrite everything, also over an export "
                             "of another store")


def add_campaign(sub: argparse._SubParsersAction) -> None:
    """Register ``campaign run``, ``campaign status`` and ``campaign export``."""
    campaign = sub.add_parser("campaign", help="Monte Carlo campaigns (resumable)")
    csub = campaign.add_subparsers(dest="campaign_command", required=True, metavar="COMMAND")
    run = csub.add_parser("run", help="run or resume a campaign into a folder")
    run.add_argument("spec", type=Path, metavar="SPEC.toml",
                     help="the campaign spec (e.g. configs/quick.toml)")
    run.add_argument("--out", type=out_dir, required=True, metavar="DIR",
                     help="the campaign folder (results.sqlite; a rerun resumes)")
    add_executor_args(run)
    add_cluster_args(run)
    run.add_argument("--force-new", action="store_true",
                     help="discard what DIR holds and start again")
    run.add_argument("--policy-cache", type=out_dir, metavar="DIR2",
                     help="keep the solved POMDP policies in DIR2/policies (shared between "
                          "campaigns) instead of DIR/policies")
    run.add_argument("--yes", action="store_true",
                     help="run a campaign estimated at more than 4 core-hours or 100 000 tasks "
                          "(refused without it)")
    run.add_argument("--connect-timeout", type=arg_float(0.0, 3600.0, lo_open=True),
                     default=DEFAULT_CONNECT_TIMEOUT_S, metavar="S",
                     help="seconds the --scheduler has to answer (default "
                          f"{DEFAULT_CONNECT_TIMEOUT_S:g})")
    run.add_argument("--no-worker-timeout", type=arg_float(0.0, 86400.0, lo_open=True),
                     default=DEFAULT_NO_WORKER_TIMEOUT_S, metavar="S",
                     help="stop a Dask run whose scheduler has no worker for S seconds, at the "
                          f"start or with tasks left (default {DEFAULT_NO_WORKER_TIMEOUT_S:g})")
    run.set_defaults(handler=_cmd_campaign_run)
    status = csub.add_parser("status", help="progress per cell of a campaign folder")
    status.add_argument("dir", type=Path, metavar="DIR", help="a campaign folder")
    status.add_argument("--json", action="store_true", help="print the progress as JSON")
    status.set_defaults(handler=_cmd_campaign_status)
    _add_export(csub)


def _cmd_report(args: argparse.Namespace) -> int:
    from uascma.report.campaign import make_report
    from uascma.validate import prepare_output

    if (args.dir / "results.sqlite").is_file():  # else make_report says what the folder lacks
        try:
            prepare_output(args.dir / "report", folder=True, option="report")
        except UascmaError as exc:
            raise UascmaError(f"{exc}: the report is written in the campaign folder, which is "
                              "not writable here; copy the folder somewhere writable and run "
                              "the report there") from None
    path = make_report(args.dir)
    print(f"wrote {path} and {path.parent / 'summary.md'}")
    return 0


def add_report(sub: argparse._SubParsersAction) -> None:
    """Register ``report``: figures, tables and the HTML report of a campaign."""
    report = sub.add_parser("report", help="figures, tables and an HTML report of a campaign")
    report.add_argument("dir", type=Path, metavar="DIR",
                        help="a campaign folder; the report is written into it")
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
        refuse_options(args, ("--out",), "the table is written without --json only")
        print_json({"labels": list(labels), "cells": rows, "gaps": gap_summary(rows)})
    else:
        table = comparison_markdown(rows, labels)
        print(table, end="")
        if args.out is not None:
            atomic_write_text(args.out, table)
            print(f"wrote {args.out}", file=sys.stderr)
    return 0


def add_compare(sub: argparse._SubParsersAction) -> None:
    """Register ``compare``: two campaigns side by side."""
    cmp = sub.add_parser("compare", help="two campaigns side by side: rates per cell with 95 %% "
                                         "intervals and the gaps")
    cmp.add_argument("a", type=Path, metavar="DIR_A", help="the first campaign folder")
    cmp.add_argument("b", type=Path, metavar="DIR_B", help="the second campaign folder")
    cmp.add_argument("--labels", metavar="A,B", help="column names (default: the folders')")
    cmp.add_argument("--out", type=out_file, metavar="FILE.md", help="also write the table")
    cmp.add_argument("--json", action="store_true",
                     help="print the cells and the gaps as JSON (no table)")
    cmp.set_defaults(handler=_cmd_compare)

