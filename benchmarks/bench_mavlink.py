"""The MAVLink bridge's telemetry-in to command-out time per decision, over a real UDP socket.

    python benchmarks/bench_mavlink.py [--repeat 3] [--policy map-mdp --policy qmdp]

Each run is the lock-step flight of docs/mavlink.md: ``uascma serve --mavlink
udpin:127.0.0.1:0 --lockstep --arm-commands`` as its own process and the spall-then-jam flight
``uascma fly --mavlink ... --spall-time 161 --spall-rotor 2 --p-obs 1`` as another (230
decisions; LandPract at 161 s and LandASAP at 162 s, each a command acknowledged by the vehicle).

The time measured is the bridge's, per decision, on one clock (``latency_s`` of its decision
log): from the arrival of the second's last telemetry message (the vehicle's ``TIMESYNC`` step
marker, which follows the heartbeat, status, battery, position, ESC and prognosis messages of
that second) to the first command written to the socket, or for a NoOp to the end of the
decision (the step answer follows at once). It covers decoding nothing more than the marker,
building the CMA state from the telemetry held, the belief update, the policy call and the
command's encoding; the acknowledgement's round trip is not in it. Also printed: the wall time of
a whole flight and the load average before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

FLIGHT = ["--spall-time", "161", "--spall-rotor", "2", "--p-obs", "1", "--seed", "0"]


def one_flight(policy: str, folder: Path) -> tuple[list[dict], float]:
    """The decision log of one lock-step flight and its wall time (s)."""
    log = folder / f"{policy}-{time.monotonic_ns()}.jsonl"
    bridge = subprocess.Popen([sys.executable, "-m", "uascma.cli", "serve", "--mavlink",
                               "udpin:127.0.0.1:0", "--lockstep", "--arm-commands", "--policy",
                               policy, "--p-obs", "1", "--log", str(log)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = bridge.stdout.readline()
    port = re.search(r"bound to 127\.0\.0\.1:(\d+)", line)
    if port is None:
        bridge.kill()
        raise SystemExit(f"the bridge did not start: {line} {bridge.stderr.read()}")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "uascma.cli", "fly", "--mavlink",
                    f"udpout:127.0.0.1:{port.group(1)}", *FLIGHT, "--json"], check=True,
                   stdout=subprocess.DEVNULL)
    bridge.communicate(timeout=300)
    wall = time.perf_counter() - t0
    if bridge.returncode != 0:
        raise SystemExit(f"the bridge failed (exit {bridge.returncode})")
    records = [json.loads(x) for x in log.read_text().splitlines()]
    return [r for r in records if "summary" not in r], wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--policy", action="append", default=None)
    args = ap.parse_args()
    policies = args.policy or ["map-mdp"]
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as tmp:
        for policy in policies:
            one_flight(policy, Path(tmp))  # warm: the policy and the flight's caches
            decisions: list[dict] = []
            walls = []
            for _ in range(args.repeat):
                d, w = one_flight(policy, Path(tmp))
                decisions += d
                walls.append(w)
            lat = np.array([r["latency_s"] for r in decisions]) * 1e6
            cmd = np.array([r["latency_s"] for r in decisions if r["commands"]]) * 1e6
            print(f"{policy}: {len(decisions)} decisions in {args.repeat} flights; "
                  f"telemetry-in to command-out per decision: median {np.median(lat):.0f} us, "
                  f"99th percentile {np.quantile(lat, 0.99):.0f} us, max {lat.max():.0f} us; "
                  f"the {len(cmd)} decisions that sent a command: median {np.median(cmd):.0f} "
                  f"us, max {cmd.max():.0f} us; flight wall time median "
                  f"{np.median(walls):.2f} s")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
