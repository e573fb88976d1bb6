"""``uascma case-study``: the paper's CMA case study (:mod:`uascma.cma.case_study`)."""

from __future__ import annotations

import argparse

from uascma.validate import out_dir


def add_case_study_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``case-study``; the handler is :func:`cmd_case_study`."""
    p = sub.add_parser("case-study", help="the paper's CMA case study (spall, jam, LandPract)")
    p.add_argument("--out", metavar="DIR", type=out_dir, required=True,
                   help="folder for flight.json, the flight's files and the figures")
    p.add_argument("--policy", metavar="NAME", default=None,
                   help="policy (default true-mdp, the paper's CMA MDP)")
    p.add_argument("--no-figures", action="store_true", help="write only the flight's files")
    p.set_defaults(handler=cmd_case_study)
    return p


def cmd_case_study(args: argparse.Namespace) -> int:
    """Run the case study and print its sequence. The run holds the folder lock of ``--out``
    (:func:`uascma.lock.locked_output`) until its last file is written: a second run on the
    same folder is refused, naming the first."""
    from uascma.cma.case_study import run_case_study
    from uascma.errors import UascmaError
    from uascma.lock import locked_output
    from uascma.policies.build import POLICY_NAMES

    if args.policy is not None and args.policy not in POLICY_NAMES:
        raise UascmaError(f"--policy {args.policy!r}: expected one of {', '.join(POLICY_NAMES)}")
    with locked_output(args.out, what="case-study folder"):
        rec, mon, ex, mission = run_case_study(args.out, policy=args.policy)
        if not args.no_figures:
            from uascma.report.case_study import write_case_figures

            write_case_figures(rec, mon, ex, mission, args.out)
    s = rec.extra
    print(f"spall on rotor {s['spall_rotor']} at {s['spall_time_s']} s, jam at "
          f"{s['jam_time_s']} s, IMM declared rotor {s['detected_rotor']} at "
          f"{s['jam_detected_s']} s")
    prev = None
    for d in ex.decisions:
        if d.executed != prev:
            print(f"  {d.t_s:6.0f} s  {d.executed:<10} in {d.state}")
            prev = d.executed
    site = s.get("landing_site")
    print(f"{rec.exit_status.value} at {rec.flight_time_s:.1f} s"
          + (f" on site {site['id']}" if site else "")
          + f"; safe: {s['safe']}, no failure: {s['no_failure']}; wrote {args.out}")
    return 0
