"""The reachability margins the flight plans give, and the low-voltage events of a campaign.

Makes the tables and the figure of docs/hifi.md, "Flight plans":

    python docs/hifi/plan_margins.py                      # the paper campaign's draws
    python docs/hifi/plan_margins.py --store plans-demo   # and a campaign store's events

Without ``--store`` it draws the scenarios of the paper campaign (``configs/paper-hifi.toml``:
35 runs per battery health, the draws every policy and P_o share) and, for each, computes the
reachability margin RM (paper Eq. 2) from the EOD predictor: at take-off (the battery, wind and
plan of the draw, no flight flown) and at the first fault (the flight flown without faults up to
the spall's onset or the low-voltage event, whichever is first, and RM read there). It prints the
distribution per battery health in RM levels and writes ``docs/hifi/plan_margins.png`` (the
plans on the map, the RM distributions) and ``docs/hifi/plan_margins.json``.

With ``--store DIR`` it also counts, per cell of that campaign, the flights with a sudden
low-voltage event and what became of them, and the RM levels recorded by the flights themselves
(``rm_takeoff``, ``rm_first_fault`` of each run's details).
"""

from __future__ import annotations

import argparse
import json
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
#: the RM levels of the tables (upper bounds, the last open)
LEVELS = (("RM < 0", 0.0), ("0 <= RM < 0.1", 0.1), ("0.1 <= RM < 0.3", 0.3), ("RM >= 0.3", None))


def level(rm: float) -> str:
    """The RM level of a margin."""
    for name, hi in LEVELS:
        if hi is None or rm < hi:
            return name
    raise AssertionError(rm)


def paper_draws(spec_path: Path) -> list[dict]:
    """Every draw of the campaign with its RM at take-off and at the first fault."""
    from uascma.campaign.runner import run_stream
    from uascma.campaign.spec import load_spec
    from uascma.cma.scenarios import CampaignFlights, scenario_config
    from uascma.hifi.fault_flights import prepare_fault_flight

    spec = load_spec(spec_path)
    flights = CampaignFlights.load(spec.hifi)
    out = []
    for battery in spec.batteries:
        for run in range(spec.runs_per_cell):
            sc = flights.draw(battery, run_stream(spec, run))
            cfg = scenario_config(flights.config, sc)

            def flight(sc=sc, cfg=cfg):
                return prepare_fault_flight(cfg, battery_fade=sc.battery_fade, seed=sc.seed,
                                            fault_config=flights.fault_config).sim

            sim = flight()
            sim.update_eod()
            row = {"battery": battery, "run": run, "plan": sc.plan, "fade": sc.battery_fade,
                   "rm_takeoff": float(sim.reachability_margin), "first_fault_s":
                   sc.first_fault_s, "low_voltage": sc.low_voltage_time_s is not None,
                   "spall": sc.spall_rotor is not None, "rm_first_fault": None}
            if sc.first_fault_s is not None:
                rec = flight().run(max_time_s=sc.first_fault_s)
                t, rm = rec.second("t_s"), rec.second("reachability_margin")
                k = int(np.searchsorted(t, sc.first_fault_s + 1e-9, side="right")) - 1
                row["rm_first_fault"] = float(rm[max(k, 0)])
            out.append(row)
            print(f"{battery} run {run:2d} {sc.plan:28s} {sc.battery_fade:8s} "
                  f"RM {row['rm_takeoff']:+.2f} -> {row['rm_first_fault']}", flush=True)
    return out


def level_table(rows: list[dict], key: str) -> str:
    """Markdown: RM levels per battery health (counts of the rows with ``key`` set)."""
    lines = ["| BH | " + " | ".join(n for n, _ in LEVELS) + " | median | min | max |",
             "|---|" + "---|" * (len(LEVELS) + 3)]
    for b in "GMP":
        vals = [r[key] for r in rows if r["battery"] == b and r[key] is not None]
        if not vals:
            continue
        c = Counter(level(v) for v in vals)
        lines.append(f"| {b} | " + " | ".join(str(c.get(n, 0)) for n, _ in LEVELS)
                     + f" | {np.median(vals):.2f} | {min(vals):.2f} | {max(vals):.2f} |")
    return "\n".join(lines)


def plan_table(spec_path: Path) -> str:
    """Markdown: each plan's length, duration and RM at take-off per fade (forecast wind)."""
    from uascma.campaign.spec import load_spec
    from uascma.cma.scenarios import CampaignFlights
    from uascma.hifi.fault_flights import prepare_fault_flight

    flights = CampaignFlights.load(load_spec(spec_path).hifi)
    cfg = flights.config
    lines = ["| plan | length (km) | duration (s) | payload (kg) | initial SoC | RM at take-off: "
             "G | M (capacity) | M (power) | P |", "|---|---|---|---|---|---|---|---|---|"]
    for name, mission in flights.missions.items():
        p = cfg.flight_plan(name)
        pos = mission.plan.positions
        length = float(np.linalg.norm(np.diff(pos, axis=0), axis=1).sum()) / 1000.0
        rms = []
        for fade in ("none", "capacity", "power", "both"):
            sim = prepare_fault_flight(cfg.with_plan(name), battery_fade=fade, seed=0,
                                       fault_config=flights.fault_config).sim
            sim.update_eod()
            rms.append(f"{sim.reachability_margin:.2f}")
        lines.append(f"| `{name}` | {length:.2f} | {mission.plan.duration_s:.0f} | "
                     f"{p.payload_kg:g} | {p.soc_initial:g} | " + " | ".join(rms) + " |")
    return "\n".join(lines)


def store_tables(folder: Path) -> tuple[str, list[dict]]:
    """Markdown: per cell, flights, those with a low-voltage event and their outcomes."""
    from uascma.campaign.store import ResultStore

    with ResultStore(folder) as store:
        rows = store.rows()
    cells: dict[tuple, Counter] = defaultdict(Counter)
    margins = []
    for r in rows:
        x = r["extra"] or {}
        sc = x.get("scenario", {})
        key = (r["policy"], r["p_obs"], r["battery"])
        c = cells[key]
        c["flights"] += 1
        if x.get("rm_takeoff") is not None:
            margins.append({"battery": r["battery"], "rm_takeoff": x["rm_takeoff"],
                            "rm_first_fault": x.get("rm_first_fault")})
        if sc.get("low_voltage_time_s") is None:
            continue
        c["lv"] += 1
        c["lv_completed"] += int(bool(r["completed_original"]))
        c["lv_landed"] += int(bool(r["landed_emergency"]))
        c["lv_terminated"] += int(bool(r["terminated"]))
        c["lv_failed"] += int(bool(r["failed"]))
    lines = ["| policy | P_o | BH | flights | with a low-voltage event | of those: completed | "
             "landed | terminated | failed |", "|---|---|---|---|---|---|---|---|---|"]
    for (pol, po, b), c in sorted(cells.items()):
        lines.append(f"| {pol} | {po:g} | {b} | {c['flights']} | {c['lv']} | "
                     f"{c['lv_completed']} | {c['lv_landed']} | {c['lv_terminated']} | "
                     f"{c['lv_failed']} |")
    return "\n".join(lines), margins


def figure(draws: list[dict], spec_path: Path, path: Path) -> None:
    """The plans on the map (left) and RM at take-off and at the first fault per BH (right)."""
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure

    from uascma.campaign.spec import load_spec
    from uascma.cma.scenarios import CampaignFlights
    from uascma.hifi.mission import build_mission
    from uascma.io import save_figure
    from uascma.report.flight import add_map_attribution

    flights = CampaignFlights.load(load_spec(spec_path).hifi)
    base = build_mission(flights.config)
    fig = Figure(figsize=(13, 6))
    ax, bx = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.25, 1]})
    city = base.city
    polys = [np.asarray(p.exterior.coords) for p in city.polygons]
    pc = PolyCollection(polys, facecolors="0.8", edgecolors="0.6", linewidths=0.1)
    ax.add_collection(pc)
    xs, ys = [], []
    for k, (name, m) in enumerate(flights.missions.items()):
        pos = m.plan.positions
        lon, lat = m.frame.to_lonlat(pos[:, 0], pos[:, 1])
        x, y = base.frame.to_local(lon, lat)
        ax.plot(x, y, lw=1.6, color=f"C{k}", label=name)
        ax.plot(x[0], y[0], "^", color=f"C{k}", ms=7)
        ax.plot(x[-1], y[-1], "*", color=f"C{k}", ms=10)
        xs += [float(np.min(x)), float(np.max(x))]
        ys += [float(np.min(y)), float(np.max(y))]
    ax.set_xlim(min(xs) - 200.0, max(xs) + 200.0)
    ax.set_ylim(min(ys) - 200.0, max(ys) + 200.0)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title("Flight plans (start ^, destination *)")
    ax.legend(loc="lower right", fontsize=7)
    for i, b in enumerate("GMP"):
        for j, (key, marker) in enumerate((("rm_takeoff", "o"), ("rm_first_fault", "x"))):
            vals = [r[key] for r in draws if r["battery"] == b and r[key] is not None]
            jitter = np.random.default_rng(i * 2 + j).uniform(-0.12, 0.12, len(vals))
            bx.plot(np.full(len(vals), i + (j - 0.5) * 0.35) + jitter, vals, marker,
                    color=f"C{j}", ms=4, alpha=0.7,
                    label=None if i else ("at take-off" if j == 0 else "at the first fault"))
    for y in (0.0, 0.1, 0.3):
        bx.axhline(y, color="0.5", lw=0.6, ls=":")
    bx.set_xticks(range(3), ["G", "M", "P"])
    bx.set_xlabel("battery health")
    bx.set_ylabel("reachability margin RM (Eq. 2)")
    bx.set_title("RM of the paper campaign's draws (35 per BH)")
    bx.legend(fontsize=8)
    add_map_attribution(fig, city)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--spec", type=Path, default=REPO / "configs" / "paper-hifi.toml")
    ap.add_argument("--store", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=HERE)
    args = ap.parse_args()
    print(plan_table(args.spec))
    draws = paper_draws(args.spec)
    doc: dict = {"draws": draws}
    print("\nRM at take-off\n" + level_table(draws, "rm_takeoff"))
    print("\nRM at the first fault\n" + level_table(draws, "rm_first_fault"))
    lv = Counter(r["battery"] for r in draws if r["low_voltage"])
    print(f"\nlow-voltage events per BH: {dict(lv)}; plans: "
          f"{dict(Counter(r['plan'] for r in draws if r['battery'] == 'G'))}")
    figure(draws, args.spec, args.out / "plan_margins.png")
    if args.store is not None:
        table, margins = store_tables(args.store)
        print("\n" + table)
        print("\nstore: RM at take-off\n" + level_table(margins, "rm_takeoff"))
        print("\nstore: RM at the first fault\n" + level_table(margins, "rm_first_fault"))
        doc["store"] = {"folder": args.store.name, "margins": margins}
    (args.out / "plan_margins.json").write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
