"""The ``uascma fly`` subcommand: one high-fidelity delivery flight.

``uascma fly [--config F] [--battery G|M|P] [--seed S] [--wind-speed V] [--json] [--out DIR]``
and the fault flags ``[--spall-time T --spall-rotor K] [--random-faults]
[--battery-fade none|power|capacity|both] [--p-obs P] [--faults-config F]`` (every flight runs
the fault layer of :mod:`uascma.hifi.diagnosis.faults`: IMM, prognosis, 1 Hz MDP abstraction);
``--profile uascma|paper`` flies a GNC/diagnosis profile (:data:`uascma.hifi.config.GNC_PROFILES`)
over the two configs.
``--json`` prints the flight summary; ``--out`` writes ``flight.json``, ``log.csv`` (10 Hz),
``seconds.csv`` (1 Hz: EOD, remaining flight time, RM) and the figures. Bad input raises a
ConfigError, which the CLI turns into one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from uascma.cli.common import (  # print_json: strict JSON (no NaN), lists kept short
    print_json,
    refuse_non_finite,
    write_flight_figures,
)
from uascma.names import GNC_PROFILE_NAMES, LANDING_MODES, OBSERVATION_MODES
from uascma.validate import P_OBS_RANGE, arg_float, arg_int, check_p_obs, out_dir


def add_fly_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``fly`` on a subparsers object; the handler is :func:`cmd_fly`."""
    fly = sub.add_parser("fly", help="fly the high-fidelity package-delivery simulation")
    fly.add_argument("--config", metavar="F", type=Path, default=None,
                     help="simulator config (TOML); default: uascma/configs/hifi.toml")
    fly.add_argument("--battery", metavar="G|M|P", default=None,
                     help="battery health: G (good), M (one fade), P (both fades); "
                          "default: the config's")
    fly.add_argument("--seed", metavar="S", type=arg_int(0, 2**63 - 1), default=None,
                     help="seed of the run (wind); default: the config's")
    fly.add_argument("--wind-speed", metavar="V", type=arg_float(0.0, 60.0), default=None,
                     help="steady wind speed (m/s, >= 0); default: the config's")
    fly.add_argument("--spall-time", metavar="T", type=arg_float(0.0, 1e6), default=None,
                     help="a motor-bearing spall appears at T s and grows to a jam (default: none)")
    fly.add_argument("--spall-rotor", metavar="K", type=int, default=None,
                     help="the rotor (1-6) with the spall; default 1")
    fly.add_argument("--random-faults", action="store_true",
                     help="draw the spall from configs/faults.toml (P = 0.5, rotor, onset)")
    fly.add_argument("--battery-fade", metavar="none|power|capacity|both", default=None,
                     help="battery fades (sets BH: none G, one M, both P); not with --battery")
    fly.add_argument("--p-obs", metavar="P", type=float, default=None,  # checked by the command
                     help=f"observation accuracy P_o of the logged MDP observations, in "
                          f"{P_OBS_RANGE}")
    fly.add_argument("--policy", metavar="NAME", default=None,
                     help="fly with the CMA executive in the loop: true-mdp, obs-mdp, map-mdp, "
                          "pomdp, qmdp, noop, constrained-mdp, pomcp, despot or pomcpow "
                          "(uascma.cma.executive)")
    fly.add_argument("--faults-config", metavar="F", type=Path, default=None,
                     help="fault config (TOML); default: uascma/configs/faults.toml")
    fly.add_argument("--profile", metavar="NAME", default=None,
                     help="GNC/diagnosis profile: " + " or ".join(GNC_PROFILE_NAMES)
                          + " (paper: no rotor-speed feedback, IMM at 10 Hz; docs/faults.md); "
                          "default: the configs' own settings")
    fly.add_argument("--observation", choices=OBSERVATION_MODES, default=None,
                     help="the CMA's observations: synthetic (the paper's flips at P_o) or "
                          "estimated (from the flight's estimators; reference path); "
                          "default: the fault config's")
    fly.add_argument("--observation-model", metavar="F.npz", type=Path, default=None,
                     help="with --policy: make the policy for this learned observation model "
                          "(uascma calibrate --observations) instead of the paper's at --p-obs")
    fly.add_argument("--observation-hold", metavar="S", type=arg_float(1.0), default=None,
                     help="synthetic observations: mean time (s, >= 1) between fresh draws of "
                          "a reading's error, the accuracy P_o each second unchanged; default "
                          "1: drawn afresh every second, the paper's (docs/terminations.md)")
    fly.add_argument("--landing", choices=LANDING_MODES, default=None,
                     help="with --policy: what the executive does with a landing already "
                          "chosen: redecide (the CMA stays active with the reduced action set, "
                          "the paper's; default) or commit (flown to its end, Terminate still "
                          "allowed; docs/terminations.md)")
    fly.add_argument("--sensor-quality", metavar="Q", type=arg_float(1e-3, 1e3), default=None,
                     help="estimated mode: divide every sensor noise level by Q; default: the "
                          "fault config's [sensors] sensor_quality")
    fly.add_argument("--json", action="store_true", help="print the flight summary as JSON")
    fly.add_argument("--out", metavar="DIR", type=out_dir, default=None,
                     help="write time histories and figures into DIR")
    fly.add_argument("--mavlink", metavar="CONNECTION", default=None,
                     help="be a MAVLink vehicle on CONNECTION (a pymavlink connection string): "
                          "publish the telemetry, take the CMA's commands from a `uascma serve "
                          "--lockstep` bridge (docs/mavlink.md)")
    from uascma.cli.pomcp import add_pomcp_arguments

    add_pomcp_arguments(fly)
    fly.set_defaults(handler=cmd_fly)
    return fly


def cmd_fly(args: argparse.Namespace) -> int:
    """Run one flight; exit code 0 whatever the flight's outcome (it is in the summary).

    With ``--out DIR`` the run holds ``DIR``'s folder lock (:func:`uascma.lock.locked_output`)
    from before the flight until its last file is written: a second run on the same folder is
    refused at once, naming the first, instead of mixing two flights' rows in one log.
    """
    from uascma.lock import locked_output

    with locked_output(args.out, what="flight folder"):
        return _cmd_fly(args)


def _cmd_fly(args: argparse.Namespace) -> int:
    from uascma.cli.common import POMCP_FLAGS, refuse_options, refuse_planner_options
    from uascma.hifi import compiled_flight
    from uascma.names import policies_taking

    if args.policy not in policies_taking("pomcp"):
        refuse_options(args, POMCP_FLAGS, f"only --policy {' or '.join(policies_taking('pomcp'))}"
                       " plans online"
                       + ("" if args.policy is None else f", not {args.policy}"))
    refuse_planner_options(args, [args.policy])
    if args.policy is None:
        refuse_options(args, ("--observation-model",), "the policy is made for it: give "
                       "--policy")
    if args.policy is None and args.mavlink is None:
        refuse_options(args, ("--landing",), "it is the CMA executive's: give --policy")
    if args.mavlink is not None and args.profile is not None:
        from uascma.errors import UascmaError

        raise UascmaError("--profile is not available with --mavlink (the vehicle flies the "
                          "configs' own settings: give them in --config and --faults-config)")
    _apply_profile(args)  # an unknown profile is refused before anything runs
    compiled_flight.prebuild()  # a first flight compiles its kernels while it plans the mission
    if args.mavlink is not None:  # the decisions come from a bridge on the link
        from uascma.cli.mavlink import cmd_fly_mavlink

        return cmd_fly_mavlink(args)
    if args.policy is not None:
        return _cmd_fly_cma(args)
    from uascma.cma.abstraction import attach_abstraction
    from uascma.hifi.diagnosis.faults import ESTIMATED_SUMMARY_KEYS, FAULT_SUMMARY_KEYS
    from uascma.hifi.fault_flights import fly_with_faults
    from uascma.hifi.mission import summary_json
    from uascma.jitcache import announce_compilation

    announce_compilation("fly")  # the first flight of an install compiles its kernels
    flown = {}

    def setup(_sim, mon, mission) -> None:
        # the MDP state and observation of each second: abstract.csv
        attach_abstraction(mon, observation_hold_s=args.observation_hold)
        flown["mission"] = mission  # for the figures of --out, drawn after the flight

    rec, mon = fly_with_faults(args.hifi_config, battery=args.battery, seed=args.seed,
                               wind_speed_m_s=args.wind_speed, out_dir=args.out,
                               spall_time_s=args.spall_time, spall_rotor=args.spall_rotor,
                               random_faults=args.random_faults, battery_fade=args.battery_fade,
                               p_obs=args.p_obs, fault_config=args.fault_config,
                               observation=args.observation,
                               sensor_quality=args.sensor_quality, setup=setup)
    refuse_non_finite(rec)
    if args.out is not None:
        write_flight_figures(rec, flown["mission"], mon, args.out)
    s = summary_json(rec)
    s.update({k: rec.extra[k] for k in FAULT_SUMMARY_KEYS})
    s.update({k: rec.extra[k] for k in ESTIMATED_SUMMARY_KEYS if k in rec.extra})
    s.update(_profile_summary(args))
    if args.json:
        print_json(s)
    else:
        print(f"{s['exit_status']}: {s['flight_time_s']:.1f} s, {s['distance_m']:.0f} m, "
              f"{s['energy_wh']:.2f} Wh, min voltage {s['min_voltage_v']:.2f} V, max tracking "
              f"error {s['max_tracking_error_m']:.2f} m, final SoC {s['final_soc']:.3f} "
              f"({s['realtime_factor']:.0f}x real time)")
        if s["jam_time_s"] is not None:
            print(f"spall on rotor {rec.extra['spall_rotor']} at {s['spall_time_s']} s, jam at "
                  f"{s['jam_time_s']} s, IMM declared rotor {s['detected_rotor']} at "
                  f"{s['jam_detected_s']} s")
        if args.profile is not None:
            print(f"profile {args.profile}: " + ", ".join(
                f"{k} = {v}" for k, v in s["profile_settings"].items()))
        if args.out is not None:
            print(f"wrote {args.out}")
    return 0


def _apply_profile(args: argparse.Namespace) -> None:
    """Set ``args.hifi_config`` and ``args.fault_config``, what the flight is built from: with
    ``--profile``, the loaded ``--config`` and ``--faults-config`` with the profile applied
    (:func:`uascma.hifi.config.apply_profile`; an unknown name is a ConfigError naming the
    valid ones); without it, the two paths as given."""
    args.hifi_config, args.fault_config = args.config, args.faults_config
    if args.profile is None:
        return
    from uascma.hifi.config import apply_profile, load_config
    from uascma.hifi.diagnosis.faults import load_fault_config

    args.hifi_config, args.fault_config = apply_profile(
        args.profile, load_config(args.config), load_fault_config(args.faults_config),
        key="--profile")


def _profile_summary(args: argparse.Namespace) -> dict:
    """What ``--json`` adds with ``--profile``: its name and the settings it flew with."""
    if args.profile is None:
        return {}
    from uascma.hifi.config import gnc_profile

    return {"profile": args.profile, "profile_settings": gnc_profile(args.profile).settings()}


def _cmd_fly_cma(args: argparse.Namespace) -> int:
    """``uascma fly --policy NAME``: the flight with the CMA executive (uascma.cma.executive)."""
    from uascma.cma.executive import fly_with_cma, summary_document
    from uascma.errors import UascmaError
    from uascma.hifi.config import load_config
    from uascma.hifi.vehicle.degradation import FADE_CHOICES, BatteryFade
    from uascma.jitcache import announce_compilation
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp
    from uascma.policies import make_policy
    from uascma.policies.build import POLICY_NAMES, PolicySettings, default_cache_dir
    from uascma.policies.online import pomcp_options

    announce_compilation("fly")
    if args.policy not in POLICY_NAMES:
        raise UascmaError(f"--policy {args.policy!r}: expected one of {', '.join(POLICY_NAMES)}")
    p_obs = 1.0 if args.p_obs is None else check_p_obs(args.p_obs, "--p-obs")
    cfg = args.hifi_config if args.profile is not None else load_config(args.config)
    if args.battery_fade is not None:
        if args.battery_fade not in FADE_CHOICES:
            raise UascmaError(f"--battery-fade must be one of {', '.join(FADE_CHOICES)}, "
                              f"not {args.battery_fade!r}")
        health = BatteryFade.from_name(args.battery_fade, cfg.fade["power_fade_resistance_scale"],
                                       cfg.fade["capacity_fade_scale"]).battery_health
    else:
        health = cfg.with_overrides(battery=args.battery).battery_health
    cache = default_cache_dir()
    mc = load_model_config()
    om = None
    if args.observation_model is not None:
        from uascma.model.observations import load_observation_model

        om = load_observation_model(args.observation_model)
    policy = make_policy(args.policy, p_obs=p_obs, battery=health, config=mc,
                         settings=PolicySettings(cache_dir=cache, **pomcp_options(args)),
                         observation_model=om)
    pomdp = build_cma_pomdp(mc, p_obs=p_obs, battery=health, observation_model=om)
    rec, mon, _, mission = fly_with_cma(policy, pomdp, cache_dir=cache, config=cfg,
                                        out_dir=args.out, battery=args.battery, seed=args.seed,
                                        wind_speed_m_s=args.wind_speed,
                                        spall_time_s=args.spall_time,
                                        spall_rotor=args.spall_rotor,
                                        random_faults=args.random_faults,
                                        battery_fade=args.battery_fade, p_obs=p_obs,
                                        fault_config=args.fault_config,
                                        observation=args.observation,
                                        sensor_quality=args.sensor_quality,
                                        observation_hold_s=args.observation_hold,
                                        landing_mode=args.landing or "redecide")
    refuse_non_finite(rec)
    if args.out is not None:
        write_flight_figures(rec, mission, mon, args.out)
    s = summary_document(rec)
    s.update(_profile_summary(args))
    if args.json:
        print_json(s)
    else:
        changes = [f"{t:g} s {a}" for (t, a), prev in zip(s["actions"], [None] + s["actions"],
                                                          strict=False)
                   if prev is None or prev[1] != a]
        site = s["landing_site"]
        print(f"{s['exit_status']}: {s['flight_time_s']:.1f} s with policy {s['policy']} "
              f"(P_o {p_obs:g}); original plan completed: {s['original_plan_completed']}, safe: "
              f"{s['safe']}, no failure: {s['no_failure']}"
              + (f", landing site {site['id']}" if site and s["landed_emergency"] else ""))
        print("actions: " + ", ".join(changes))
        if args.out is not None:
            print(f"wrote {args.out}")
    return 0
