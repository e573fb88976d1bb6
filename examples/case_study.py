"""Fly the paper's CMA case study in the high-fidelity simulator and print what happened.

    python examples/case_study.py [--out case-study] [--policy true-mdp] [--no-figures]

The default delivery over Manhattan with a bearing spall on rotor 2 at 161 s that seizes the
motor at 179 s: the IMM names the rotor, the hexacopter flies on as a quadrotor, the battery's
reachability margin falls below zero, and the CMA MDP answers with LandPract, the stored
landing from the nearest checkpoint ahead (docs/cma.md). With ``--policy noop`` the same flight
runs out of battery. Writes ``flight.json``, the time histories and the figures to ``--out``.
The first run builds the LandPract database (about 16 s) into ``--cache-dir``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import uascma
from uascma.report.case_study import write_case_figures


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("case-study"))
    parser.add_argument("--policy", default="true-mdp",
                        help="true-mdp (the paper's), obs-mdp, map-mdp, pomdp, qmdp or noop")
    parser.add_argument("--cache-dir", type=Path, default=None,
                        help="LandPract database and solved policies (default ~/.cache/uascma)")
    parser.add_argument("--no-figures", action="store_true")
    args = parser.parse_args(argv)
    record, monitor, executive, mission = uascma.run_case_study(
        args.out, cache_dir=args.cache_dir, policy=args.policy)
    if not args.no_figures:  # drawn from what the flight returned (uascma.report.case_study)
        write_case_figures(record, monitor, executive, mission, args.out)
    s = record.extra
    print(f"spall on rotor {s['spall_rotor']} at {s['spall_time_s']} s, motor seized at "
          f"{s['jam_time_s']} s, IMM declared rotor {s['detected_rotor']} at "
          f"{s['jam_detected_s']} s")
    previous = None
    for d in executive.decisions:  # one decision per second; print where the action changes
        if d.executed != previous:
            print(f"  {d.t_s:5.0f} s  {d.executed:<9}  state {d.state}")
            previous = d.executed
    site = s["landing_site"]
    where = f" on site {site['id']}, {site['touchdown_error_m']} m from the pad" if (
        site and "touchdown_error_m" in site) else ""
    print(f"{record.exit_status.value} at {record.flight_time_s:.1f} s{where}; safe: {s['safe']}, "
          f"original plan completed: {s['original_plan_completed']}")
    figures = sorted(p.name for p in args.out.glob("*.png"))
    print(f"wrote {args.out}/: flight.json, {len(figures)} figures")
    return {"exit_status": record.exit_status.value, "safe": s["safe"],
            "actions": [d.executed for d in executive.decisions], "figures": figures}


if __name__ == "__main__":
    main()
