"""The MAVLink commands: ``uascma serve --mavlink CONNECTION`` (the CMA beside an autopilot),
``uascma replay LOG.tlog`` (its decisions over a recorded log) and the ``--mavlink`` flight of
``uascma fly`` (the simulator as a MAVLink vehicle). docs/mavlink.md is the guide.

pymavlink is imported only when one of them runs (the ``mavlink`` extra:
``pip install 'uascma[mavlink]'``).
"""

from __future__ import annotations

import argparse
import signal
from pathlib import Path

from uascma.validate import P_OBS_RANGE, arg_float, arg_int, arg_p_obs, check_p_obs, out_file

_VEHICLE_TYPES = ("QUADROTOR", "HEXAROTOR", "OCTOROTOR")


def _add_cma_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", metavar="NAME", default="map-mdp",
                   help="the CMA policy: true-mdp, obs-mdp, map-mdp, pomdp, qmdp, noop, "
                        "constrained-mdp (default map-mdp)")
    p.add_argument("--p-obs", metavar="P", type=arg_p_obs, default=1.0,
                   help=f"observation accuracy P_o the policy and the belief assume, in "
                        f"{P_OBS_RANGE} (default 1)")
    p.add_argument("--battery", choices=("G", "M", "P"), default="G",
                   help="the battery's health (BH of the CMA state; default G)")
    p.add_argument("--vehicle-system", metavar="N", type=arg_int(1, 255), default=1,
                   help="the vehicle's MAVLink system id; any other is refused (default 1)")
    p.add_argument("--vehicle-type", choices=_VEHICLE_TYPES, default="HEXAROTOR",
                   help="the vehicle's MAV_TYPE; any other is refused (default HEXAROTOR)")
    p.add_argument("--gap", metavar="S", type=arg_float(0.0, 3600.0, lo_open=True), default=3.0,
                   help="telemetry older than S seconds is a second without observation "
                        "(default 3)")
    p.add_argument("--seed", metavar="S", type=arg_int(0, 2**63 - 1), default=0,
                   help="the stream of a randomised policy (default 0)")
    p.add_argument("--config", metavar="F", type=Path, default=None,
                   help="hifi config whose map and mission frame the landing sites are in "
                        "(default: the packaged Manhattan delivery)")
    p.add_argument("--landing-sites", metavar="F", type=Path, default=None,
                   help="rooftop landing-site CSV, in the packaged file's columns (default: "
                        "the packaged Midtown sites); LandASAP lands at the nearest usable one "
                        "within reach")
    p.add_argument("--json", action="store_true", help="print the session summary as JSON")


def add_serve(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``serve``; the handler is :func:`cmd_serve`."""
    p = sub.add_parser("serve", help="run the CMA beside an autopilot over MAVLink "
                                     "(advisory unless --arm-commands)")
    p.add_argument("--mavlink", metavar="CONNECTION", required=True,
                   help="pymavlink connection string: udpin:127.0.0.1:14550, tcp:HOST:5760, "
                        "udpout:HOST:PORT, /dev/ttyUSB0,57600 ...")
    _add_cma_args(p)
    p.add_argument("--arm-commands", action="store_true",
                   help="send the actions' commands to the vehicle (without it the bridge only "
                        "prints and logs what it would send)")
    p.add_argument("--lockstep", action="store_true",
                   help="decide at the vehicle's TIMESYNC step markers instead of once a "
                        "wall-clock second (the simulated vehicle of uascma fly --mavlink, "
                        "which announces it: the bridge then switches by itself)")
    p.add_argument("--ack-timeout", metavar="S", type=arg_float(0.0, 60.0, lo_open=True),
                   default=1.0, help="wait S seconds for a command's acknowledgement (default 1)")
    p.add_argument("--retries", metavar="N", type=arg_int(0, 10), default=2,
                   help="resend an unacknowledged command up to N times (default 2)")
    p.add_argument("--wait", metavar="S", type=arg_float(0.0, 86400.0, lo_open=True),
                   default=60.0, help="wait up to S seconds for the vehicle's first heartbeat "
                                      "(default 60)")
    p.add_argument("--max-time", metavar="S", type=arg_float(0.0, 1e7, lo_open=True),
                   default=None, help="end the session after S seconds (default: when the "
                                      "vehicle disarms after its flight)")
    p.add_argument("--log", metavar="FILE", type=out_file, default=None,
                   help="write the decision log (JSON lines: every decision, its observation "
                        "and commands) to FILE")
    p.add_argument("--tlog", metavar="FILE", type=out_file, default=None,
                   help="record every message received as a telemetry log (.tlog)")
    p.set_defaults(handler=cmd_serve)
    return p


def add_replay(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``replay``; the handler is :func:`cmd_replay`."""
    p = sub.add_parser("replay", help="the CMA's decisions over a recorded MAVLink telemetry "
                                      "log (.tlog)")
    p.add_argument("tlog", metavar="LOG.tlog", type=Path, help="the telemetry log")
    _add_cma_args(p)
    p.add_argument("--out", metavar="FILE", type=out_file, default=None,
                   help="write the decision log (JSON lines) to FILE")
    p.set_defaults(handler=cmd_replay)
    return p


def add_mavlink(sub: argparse._SubParsersAction) -> None:
    """Register ``serve`` and ``replay``."""
    add_serve(sub)
    add_replay(sub)


def _executive(args: argparse.Namespace):
    from uascma.errors import UascmaError
    from uascma.mavlink.bridge import make_executive
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.policies import make_policy
    from uascma.policies.build import POLICY_NAMES, PolicySettings, default_cache_dir

    names = [n for n in POLICY_NAMES if n != "pomcp"]
    if args.policy not in names:
        raise UascmaError(f"--policy {args.policy!r}: expected one of {', '.join(names)}")
    mc = load_model_config()
    policy = make_policy(args.policy, p_obs=args.p_obs, battery=args.battery, config=mc,
                         settings=PolicySettings(cache_dir=default_cache_dir()))
    pomdp = build_cma_pomdp(mc, p_obs=args.p_obs, battery=args.battery)
    return make_executive(policy, pomdp, seed=args.seed)


def _sites(args: argparse.Namespace):
    from uascma.mavlink.landing import LandingSites

    return LandingSites.load(args.config, args.landing_sites)


def _settings(args: argparse.Namespace, **kw):
    from uascma.mavlink.bridge import BridgeSettings
    from uascma.mavlink.telemetry import VehicleIdentity

    return BridgeSettings(identity=VehicleIdentity(args.vehicle_system, args.vehicle_type),
                          battery_health=args.battery, gap_s=args.gap, **kw)


def _say(text: str) -> None:
    print(text, flush=True)


def _report(summary: dict, as_json: bool) -> None:
    from uascma.cli.common import print_json

    if as_json:
        print_json(summary)
        return
    drops = ", ".join(f"{k} {v}" for k, v in sorted(summary["messages_dropped"].items()))
    print(f"{summary['end']}: {summary['decisions']} decisions; actions: "
          + ", ".join(f"{t:g} s {c}" + ("" if c == e else f" (executed {e})")
                      for t, c, e in summary["actions"]))
    print(f"messages: {summary['messages_used']} used, {summary['messages_ignored']} ignored, "
          f"dropped: {drops or 'none'}; latency median {summary['latency_median_s'] * 1e3:.2f} "
          f"ms, 99th percentile {summary['latency_p99_s'] * 1e3:.2f} ms")


def _interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def cmd_serve(args: argparse.Namespace) -> int:
    """Run the bridge until the vehicle disarms after its flight (or ``--max-time``, Ctrl-C,
    SIGTERM: the log is kept, exit code 130)."""
    from uascma.mavlink.bridge import Bridge, DecisionLog
    from uascma.mavlink.vehicle import bound_address, connect

    ex = _executive(args)
    sites = _sites(args)
    settings = _settings(args, arm_commands=args.arm_commands, lockstep=args.lockstep,
                         ack_timeout_s=args.ack_timeout, retries=args.retries,
                         start_timeout_s=args.wait, max_time_s=args.max_time)
    conn = connect(args.mavlink, system_id=settings.system_id, component_id=191)
    tlog_part = None if args.tlog is None else args.tlog.with_name(args.tlog.name + ".part")
    log = tlog = None
    ok = False
    previous = signal.signal(signal.SIGTERM, _interrupt)  # a service's stop: as Ctrl-C
    try:
        log = DecisionLog(args.log)
        tlog = None if tlog_part is None else open(tlog_part, "wb")  # closed below
        addr = bound_address(conn)
        _say(f"bridge on {args.mavlink}" + (f" (bound to {addr[0]}:{addr[1]})" if addr else "")
             + (", lock-step" if args.lockstep else "") + ": waiting for the vehicle")
        summary = Bridge(conn, ex, settings, log, say=_say, tlog=tlog, sites=sites).run()
        ok = True
    finally:  # a session that never started leaves nothing; one that ran keeps its logs
        signal.signal(signal.SIGTERM, previous)
        conn.close()
        if tlog is not None:
            tlog.close()
            if ok and tlog_part is not None:
                tlog_part.replace(args.tlog)
        if tlog_part is not None and not ok:
            tlog_part.unlink(missing_ok=True)
        if log is not None and ok:
            log.close()
        elif log is not None:
            log.abort()
    _report(summary, args.json)
    return 130 if summary["end"] == "interrupted" else 0


def cmd_replay(args: argparse.Namespace) -> int:
    """Print (and with ``--out`` write) the decisions the CMA takes over a telemetry log."""
    from uascma.mavlink.bridge import DecisionLog
    from uascma.mavlink.replay import replay

    ex = _executive(args)
    sites = _sites(args)
    log = DecisionLog(args.out)
    ok = False
    try:
        summary = replay(args.tlog, ex, _settings(args), log, sites=sites,
                         say=lambda _t: None)  # every decision is printed below
        ok = True
    finally:
        if ok:
            log.close()
        else:
            log.abort()
    if args.json:
        _report({**summary, "decision_log": log.records[:-1]}, True)
        return 0
    for r in log.records[:-1]:
        tel = r["telemetry"]
        seen = (f"gap: {tel['gap']}" if "gap" in tel else
                f"MM {_num(tel['motor_margin'])} RM {_num(tel['reachability_margin'])} "
                f"t_EOD {_num(tel['t_eod_s'])} s")
        print(f"t={r['t_s']:g} s {r['observation']} ({seen}): {r['chosen']}"
              + ("" if r["chosen"] == r["executed"] else f" -> executed {r['executed']}"))
    _report(summary, False)
    return 0


def _num(v) -> str:
    if v is None:
        return "n/a"
    return str(v) if not isinstance(v, float) else f"{v:.3g}"


def cmd_fly_mavlink(args: argparse.Namespace) -> int:
    """``uascma fly --mavlink CONNECTION``: the CMA flight with its decisions taken by a bridge
    over MAVLink, in lock-step (:mod:`uascma.mavlink.vehicle`)."""
    from uascma.cli.common import (
        print_json,
        refuse_non_finite,
        refuse_options,
        write_flight_figures,
    )
    from uascma.cma.executive import prepare_cma_flight, summary_document
    from uascma.hifi.config import load_config
    from uascma.jitcache import announce_compilation
    from uascma.mavlink.vehicle import fly_vehicle
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.policies.build import default_cache_dir

    refuse_options(args, ("--policy", "--observation-model"),
                   "with --mavlink the decisions come from the bridge on the link")
    announce_compilation("fly")
    p_obs = 1.0 if args.p_obs is None else check_p_obs(args.p_obs, "--p-obs")
    cfg = load_config(args.config)
    health = cfg.with_overrides(battery=args.battery).battery_health
    pomdp = build_cma_pomdp(load_model_config(), p_obs=p_obs, battery=health)
    flight = prepare_cma_flight(None, pomdp, cache_dir=default_cache_dir(), config=cfg,
                                battery=args.battery, seed=args.seed,
                                wind_speed_m_s=args.wind_speed, spall_time_s=args.spall_time,
                                spall_rotor=args.spall_rotor, random_faults=args.random_faults,
                                battery_fade=args.battery_fade, p_obs=p_obs,
                                fault_config=args.faults_config, observation=args.observation,
                                sensor_quality=args.sensor_quality,
                                observation_hold_s=args.observation_hold,
                                landing_mode=args.landing or "redecide")
    rec, _vehicle = fly_vehicle(args.mavlink, flight, say=_say)
    refuse_non_finite(rec)
    if args.out is not None:
        rec.save(args.out)
        flight.monitor.save(args.out)
        flight.executive.save(args.out)
        write_flight_figures(rec, flight.mission, flight.monitor, args.out)
    s = summary_document(rec)
    if args.json:
        print_json(s)
    else:
        print(f"{s['exit_status']}: {s['flight_time_s']:.1f} s steered over MAVLink; original "
              f"plan completed: {s['original_plan_completed']}, safe: {s['safe']}, no failure: "
              f"{s['no_failure']}")
    return 0


__all__ = ["add_mavlink", "add_replay", "add_serve", "cmd_fly_mavlink", "cmd_replay",
           "cmd_serve"]
