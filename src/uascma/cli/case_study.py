"""``uascma case-study``: the paper's CMA case study (:mod:`uascma.campaign.case_study`, the
seeded draw; :mod:`uascma.cma.case_study`, the criterion and the case built by hand)."""

from __future__ import annotations

import argparse
import sys

from uascma.validate import out_dir


def _count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 1 <= n <= 1_000_000:
        raise argparse.ArgumentTypeError(f"{n}: expected 1 to 1000000")
    return n


def _seed(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 0 <= n < 2**63:
        raise argparse.ArgumentTypeError(f"{n}: expected 0 to 2**63 - 1")
    return n


def add_case_study_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``case-study``; the handler is :func:`cmd_case_study`."""
    p = sub.add_parser(
        "case-study", help="the paper's CMA case study (spall, jam, LandPract)",
        description="Fly the paper's CMA case study: by default the seeded draw of "
                    "configs/case-study.toml (its seed, drawn from the paper campaign's "
                    "models under the case's conditions); --search N scans seeds and prints "
                    "the criterion and each seed's result; --shares STORE the case's sequence "
                    "in a campaign's spall-then-jam flights; --case constructed flies the case "
                    "built by hand (spall at 161 s, slowed spall growth, seizure forced at "
                    "179 s, pack at 70 %).")
    p.add_argument("--out", metavar="DIR", type=out_dir, default=None,
                   help="folder for flight.json, the flight's files and the figures (with "
                        "--search: search.json)")
    p.add_argument("--case", choices=("drawn", "constructed"), default="drawn",
                   help="drawn (default): the seeded draw; constructed: the case built by hand")
    p.add_argument("--seed", metavar="S", type=_seed, default=None,
                   help="fly this seed of the draw (default the case-study file's)")
    p.add_argument("--search", metavar="N", type=_count, default=None,
                   help="scan seeds START..START+N-1 against the criterion")
    p.add_argument("--start", metavar="K", type=_seed, default=0,
                   help="first seed of --search (default 0)")
    p.add_argument("--shares", metavar="STORE", default=None,
                   help="the case's sequence over the spall-then-jam flights of a "
                        "high-fidelity campaign folder (read-only)")
    p.add_argument("--by-battery", action="store_true",
                   help="with --shares: one row per battery health too")
    p.add_argument("--spec", metavar="FILE", default=None,
                   help="case-study file (default the packaged configs/case-study.toml)")
    p.add_argument("--policy", metavar="NAME", default=None,
                   help="policy (default the case's: true-mdp, the paper's CMA MDP)")
    p.add_argument("--no-figures", action="store_true", help="write only the flight's files")
    p.set_defaults(handler=cmd_case_study)
    return p


def cmd_case_study(args: argparse.Namespace) -> int:
    """Run the case study (or the scan, or the shares) and print it. A flight holds the folder
    lock of ``--out`` (:func:`uascma.lock.locked_output`) until its last file is written: a
    second run on the same folder is refused, naming the first."""
    from uascma.errors import UascmaError
    from uascma.policies.build import POLICY_NAMES

    modes = [m for m, on in (("--search", args.search is not None),
                             ("--shares", args.shares is not None)) if on]
    if len(modes) > 1:
        raise UascmaError("--search and --shares: give one")
    if args.policy is not None and args.policy not in POLICY_NAMES:
        raise UascmaError(f"--policy {args.policy!r}: expected one of {', '.join(POLICY_NAMES)}")
    if args.case == "constructed" and (modes or args.seed is not None or args.spec):
        raise UascmaError("--case constructed is one flight built by hand: it takes no "
                          "--seed, --search, --shares or --spec")
    if args.shares is not None:
        return _shares(args)
    if args.search is not None:
        return _search(args)
    if args.out is None:
        raise UascmaError("--out DIR is needed to fly the case study")
    return _fly(args)


def _shares(args: argparse.Namespace) -> int:
    from uascma.campaign.case_study import load_case_spec, sequence_shares, shares_markdown

    within = load_case_spec(args.spec).criterion.landpract_within_s
    rows = sequence_shares(args.shares, within_s=within, by_battery=args.by_battery)
    print(f"spall-then-jam flights of {args.shares} (a spall drawn, the jam detected by the "
          f"IMM in flight); LandPract and RM0 within {within:g} s of the detection")
    print(shares_markdown(rows))
    return 0


def _search(args: argparse.Namespace) -> int:
    from uascma.campaign.case_study import load_case_spec, search
    from uascma.io import atomic_write_json

    case = load_case_spec(args.spec)
    print(f"case-study file {case.path}")
    print("conditions:")
    for line in case.conditions():
        print(f"  {line}")
    print("criterion (every part):")
    for line in case.criterion.lines():
        print(f"  {line}")
    print("seeds whose draw can meet the spall part are flown:", flush=True)
    result = search(case, range(args.start, args.start + args.search),
                    log=lambda line: print(f"  {line}", flush=True))
    for line in result.report_lines():
        print(line)
    if args.out is not None:
        from uascma.lock import locked_output

        with locked_output(args.out, what="case-study folder"):
            atomic_write_json(args.out / "search.json", result.as_dict())
        print(f"wrote {args.out / 'search.json'}")
    if result.first is not None and result.first != case.seed:
        print(f"note: the case-study file flies seed {case.seed}", file=sys.stderr)
    return 0


def _fly(args: argparse.Namespace) -> int:
    from uascma.lock import locked_output

    with locked_output(args.out, what="case-study folder"):
        if args.case == "constructed":
            from uascma.cma.case_study import run_case_study

            rec, mon, ex, mission = run_case_study(args.out, policy=args.policy)
        else:
            from uascma.campaign.case_study import load_case_spec, run_drawn_case

            rec, mon, ex, mission = run_drawn_case(args.out, seed=args.seed,
                                                   case=load_case_spec(args.spec),
                                                   policy=args.policy)
        if not args.no_figures:
            from uascma.report.case_study import write_case_figures

            write_case_figures(rec, mon, ex, mission, args.out)
    s = rec.extra
    cs = s["case_study"]
    if cs.get("case") == "drawn":
        sc = cs["scenario"]
        print(f"seed {cs['seed']} of {cs['case_spec']}: plan {sc.get('plan') or 'route'}, wind "
              f"{sc['wind_speed_m_s']:.1f} m/s from {sc['wind_from_deg']:.0f} deg")
        print("criterion: " + ", ".join(f"{p} {'met' if ok else 'NOT met'}"
                                        for p, ok in cs["criterion_met"].items()))
    else:
        print("the constructed case (built by hand: docs/cma.md)")
    jam = s.get("jam_detected_s")
    rotor = s.get("spall_rotor", cs.get("scenario", {}).get("spall_rotor"))
    print(f"spall on rotor {rotor} at {s.get('spall_time_s')} s, jam at "
          f"{s.get('jam_time_s')} s, IMM declared rotor {s.get('detected_rotor')} at "
          f"{jam} s")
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
