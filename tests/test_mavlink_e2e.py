"""The bridge end to end over real UDP sockets on loopback: ``uascma serve --mavlink`` as a
separate process, the simulated vehicle ``uascma fly --mavlink`` in this one, lock-step
(docs/mavlink.md); the same with MAVProxy routing between them to two outputs; the refusal of a
vehicle that is not the configured one.

The flight is the spall-then-jam flight of docs/cma.md (spall on rotor 2 at 161 s, the bearing
seizes at 179.55 s) with the map-mdp policy at P_o = 1: LandPract at 161 s, LandASAP from
ELPract at 162 s, landed on a roof. Steered over MAVLink it must be the in-process flight of the
same seed, decision for decision, up to the landing site: the bridge commands the nearest usable
site within reach on the straight path (``COMMAND_INT`` ``NAV_LAND``), where the in-process
LandASAP keeps the best of its candidates planned around the buildings
(:func:`check_same_flight`).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from uascma.cli import main
from uascma.mavlink.bridge import read_decision_log

FLIGHT = ["--spall-time", "161", "--spall-rotor", "2", "--p-obs", "1.0", "--seed", "0"]
POLICY = "map-mdp"
#: generous: only so that a broken test cannot hang
TIMEOUT_S = 300


@pytest.fixture(scope="module")
def cache(uascma_cache):
    """The session's uascma cache for this process and the bridge's."""
    old = os.environ.get("UASCMA_CACHE_DIR")
    os.environ["UASCMA_CACHE_DIR"] = str(uascma_cache)
    yield uascma_cache
    if old is None:
        os.environ.pop("UASCMA_CACHE_DIR", None)
    else:
        os.environ["UASCMA_CACHE_DIR"] = old


def run_cli(*argv: str) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(list(argv))
    return code, out.getvalue()


@pytest.fixture(scope="module")
def in_process(cache) -> dict:
    """The in-process CMA flight (``uascma fly --policy``) of the same seed."""
    code, out = run_cli("fly", "--policy", POLICY, *FLIGHT, "--json")
    assert code == 0
    return json.loads(out)


def start_bridge(*extra: str, connection: str = "udpin:127.0.0.1:0"
                 ) -> tuple[subprocess.Popen, int]:
    """``uascma serve`` in a new process; returns it and the UDP port it is bound to (read from
    its first line: the readiness signal)."""
    proc = subprocess.Popen([sys.executable, "-m", "uascma.cli", "serve", "--mavlink",
                             connection, "--policy", POLICY, "--p-obs", "1", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ))
    line = proc.stdout.readline()
    m = re.search(r"bound to 127\.0\.0\.1:(\d+)", line)
    if m is None:
        proc.kill()
        raise AssertionError(f"no readiness line from the bridge: {line!r} "
                             f"{proc.stderr.read()!r}")
    return proc, int(m.group(1))


def finish(proc: subprocess.Popen) -> tuple[str, str]:
    try:
        out, err = proc.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"the bridge did not end: {out[-2000:]} {err[-2000:]}") from None
    assert proc.returncode == 0, out[-2000:] + err[-2000:]
    return out, err


def seq(actions) -> list[tuple[float, str]]:
    """``[(t, action), ...]`` with the times rounded to the microsecond."""
    return [(round(float(t), 6), a) for t, a in actions]


def check_same_flight(vehicle: dict, log: list[dict], reference: dict,
                      dropped: dict | None = None) -> None:
    """The flight steered over MAVLink is the in-process one: the same decisions (chosen and
    executed, second by second), the same outcome, the same landing site (the bridge chooses
    LandASAP's site as the in-process executive does, planned around the buildings with the
    map's city planner, from the position and T_EOD the telemetry carries) and the same
    flight to the end."""
    decisions = [r for r in log if "summary" not in r]
    expected = seq(reference["actions"])
    assert seq([r["t_s"], r["executed"]] for r in decisions) == expected
    assert seq([r["t_s"], r["chosen"]] for r in decisions) == expected
    assert seq(vehicle["actions"]) == expected
    for key in ("exit_status", "jam_time_s", "original_plan_completed", "safe", "no_failure",
                "landed_emergency", "terminated", "flight_time_s", "distance_m", "energy_wh"):
        assert vehicle[key] == reference[key], key
    changes = [(r["t_s"], r["executed"]) for r in decisions if r["executed"] != "NoOp"]
    assert changes == [(161.0, "LandPract"), (162.0, "LandASAP")]
    acked = [c for r in decisions for c in r["commands"]]
    assert acked == [{"command": "MAV_CMD_DO_LAND_START", "attempts": 1, "result": "ACCEPTED"},
                     {"command": "MAV_CMD_NAV_LAND", "attempts": 1, "result": "ACCEPTED",
                      "message": "COMMAND_INT"}]
    commanded = next(r["landing_site"] for r in decisions if r["executed"] == "LandASAP")
    landed = vehicle["landing_site"]
    assert commanded["id"] == landed["id"] == reference["landing_site"]["id"]
    assert landed["touchdown_error_m"] < landed["radius_m"]
    assert commanded["distance_m"] <= commanded["reach_m"] and commanded["rm"] > 0
    summary = log[-1]["summary"]
    assert summary["end"] == "vehicle disarmed"
    assert summary["messages_dropped"] == (dropped or {})


def hostile_datagrams(port: int) -> dict[str, int]:
    """Send the bridge garbage and another system's prognosis values; what it must count."""
    from pymavlink.dialects.v20 import ardupilotmega as M

    spoof = M.MAVLink(None, srcSystem=66, srcComponent=1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for k in range(5):
            s.sendto(b"not a MAVLink frame %d" % k, ("127.0.0.1", port))
            s.sendto(spoof.named_value_float_encode(0, b"T_REM", 1e4).pack(spoof),
                     ("127.0.0.1", port))
    return {"malformed": 5, "foreign": 5}


def test_loopback_flight_equals_the_in_process_cma_flight(in_process, cache, tmp_path):
    log_path = tmp_path / "decisions.jsonl"
    tlog = tmp_path / "flight.tlog"
    proc, port = start_bridge("--lockstep", "--arm-commands", "--log", str(log_path),
                              "--tlog", str(tlog))
    try:
        dropped = hostile_datagrams(port)  # before the vehicle: counted, dropped, no effect
        code, out = run_cli("fly", "--mavlink", f"udpout:127.0.0.1:{port}", *FLIGHT, "--json")
    finally:
        bridge_out, _ = finish(proc)
    assert code == 0
    check_same_flight(json.loads(out), read_decision_log(log_path), in_process, dropped)
    assert "161 s LandPract" in bridge_out and "162 s LandASAP" in bridge_out
    # what the bridge recorded replays to the same decisions (the garbage was not recorded)
    code, out = run_cli("replay", str(tlog), "--json")
    replayed = json.loads(out)
    assert code == 0 and replayed["decisions"] == len(read_decision_log(log_path)) - 1
    assert [r.get("landing_site") for r in replayed["decision_log"]] == [
        r.get("landing_site") for r in read_decision_log(log_path)[:-1]]
    assert [(r["t_s"], r["chosen"], r["executed"]) for r in replayed["decision_log"]] == [
        (r["t_s"], r["chosen"], r["executed"]) for r in read_decision_log(log_path)[:-1]]
    assert replayed["messages_dropped"] == {"foreign": 5}


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _mavproxy() -> str | None:
    found = Path(sys.executable).with_name("mavproxy.py")
    return str(found) if found.exists() else shutil.which("mavproxy.py")


def test_mavproxy_routes_the_vehicle_to_the_bridge_and_a_second_client(in_process, cache,
                                                                      tmp_path):
    mavproxy = _mavproxy()
    if mavproxy is None:
        # not in the test extra: MAVProxy's own requirements include OpenCV and VTK (650 MB),
        # which routing does not use; .ci/run installs it without them
        message = ("MAVProxy is not installed: pip install --no-deps 'MAVProxy>=1.8.70' "
                   "pynmeagps defusedxml pyserial (what .ci/run does)")
        if os.environ.get("UASCMA_REQUIRE_ORACLES", "") not in ("", "0"):
            pytest.fail(f"UASCMA_REQUIRE_ORACLES is set but {message}", pytrace=False)
        pytest.skip(message)
    from uascma.mavlink.vehicle import bound_address, connect

    log_path = tmp_path / "decisions.jsonl"
    # no --lockstep: the bridge switches to it on the simulated vehicle's announcement
    proc, bridge_port = start_bridge("--arm-commands", "--log", str(log_path))
    client = connect("udpin:127.0.0.1:0", system_id=200, component_id=190)
    client_port = bound_address(client)[1]
    seen: dict[str, int] = {}
    texts: list[str] = []
    stop = threading.Event()

    def read() -> None:  # the second client: a ground station that only listens
        while not stop.is_set():
            m = client.recv_match(blocking=True, timeout=0.2)
            if m is None or m.get_srcSystem() != 1:
                continue
            seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
            if m.get_type() == "STATUSTEXT":
                texts.append(m.text)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    master = _free_udp_port()
    router_log = open(tmp_path / "mavproxy.out", "w")  # closed below, after MAVProxy
    router = subprocess.Popen([sys.executable, mavproxy, f"--master=udpin:127.0.0.1:{master}",
                               f"--out=udpout:127.0.0.1:{bridge_port}",
                               f"--out=udpout:127.0.0.1:{client_port}", "--daemon",
                               "--non-interactive", "--default-modules=",
                               f"--state-basedir={tmp_path}"],
                              cwd=tmp_path, stdout=router_log, stderr=subprocess.STDOUT)
    try:
        code, out = run_cli("fly", "--mavlink", f"udpout:127.0.0.1:{master}", *FLIGHT,
                            "--json")
        bridge_out, _ = finish(proc)
    finally:
        stop.set()
        reader.join(timeout=10)
        client.close()
        router.terminate()
        try:
            router.wait(timeout=30)
        except subprocess.TimeoutExpired:
            router.kill()
            router.wait()
        router_log.close()
        if proc.poll() is None:
            proc.kill()
    assert code == 0
    assert "the vehicle runs in lock-step" in bridge_out
    log = read_decision_log(log_path)
    check_same_flight(json.loads(out), log, in_process)
    # the second client saw the whole flight: telemetry every second, the commands' answers
    assert seen.get("GLOBAL_POSITION_INT", 0) >= 200 and seen.get("HEARTBEAT", 0) >= 200
    assert seen.get("COMMAND_ACK", 0) >= 2
    assert any("flight over: landed" in t for t in texts)
    # MAVProxy's own telemetry log of the flight replays to the same decisions
    code, out = run_cli("replay", str(tmp_path / "mav.tlog"), "--json")
    assert code == 0
    replayed = json.loads(out)
    assert replayed["actions"] == [[1.0, "NoOp", "NoOp"], [161.0, "LandPract", "LandPract"],
                                   [162.0, "LandASAP", "LandASAP"], [163.0, "NoOp", "NoOp"]]
    assert replayed["decisions"] == len(log) - 1


def test_a_vehicle_that_is_not_the_configured_one_is_refused(cache, tmp_path):
    from uascma.mavlink import protocol as P
    from uascma.mavlink.vehicle import connect

    log_path = tmp_path / "decisions.jsonl"
    proc, port = start_bridge("--vehicle-system", "7", "--log", str(log_path), "--wait", "120")
    vehicle = connect(f"udpout:127.0.0.1:{port}", system_id=1, component_id=1)
    try:
        while proc.poll() is None:  # heartbeats until the bridge has answered by leaving
            vehicle.mav.heartbeat_send(P.MAV_TYPE["HEXAROTOR"], P.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                       0, 3, P.MAV_STATE_STANDBY)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=0.2)
    finally:
        vehicle.close()
    _out, err = proc.communicate(timeout=TIMEOUT_S)
    assert proc.returncode == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("uascma: error: ")
    assert "system 1, HEXAROTOR" in lines[0] and "configured for system 7" in lines[0]
    assert "refusing to start" in lines[0]
    assert not log_path.exists() and not list(tmp_path.glob("*.part"))


def test_a_live_session_decides_each_second_and_keeps_its_log_when_stopped(cache, tmp_path):
    """Wall-clock pacing (no --lockstep), advisory: a vehicle streaming its telemetry, the
    bridge deciding once a second; SIGTERM ends the session with its log and summary."""
    import signal
    import time

    from uascma.mavlink import protocol as P
    from uascma.mavlink.vehicle import connect

    log_path = tmp_path / "live.jsonl"
    part = log_path.with_name(log_path.name + ".part")
    proc, port = start_bridge("--log", str(log_path), "--gap", "30")
    vehicle = connect(f"udpout:127.0.0.1:{port}", system_id=1, component_id=1)
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while time.monotonic() < deadline and proc.poll() is None:
            mav = vehicle.mav
            mav.heartbeat_send(P.MAV_TYPE["HEXAROTOR"], P.MAV_AUTOPILOT_ARDUPILOTMEGA,
                               P.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | P.MAV_MODE_FLAG_SAFETY_ARMED,
                               P.ARDUCOPTER_AUTO, P.MAV_STATE_ACTIVE)
            mav.named_value_float_send(0, b"T_EOD", 300.0)
            mav.named_value_float_send(0, b"T_REM", 100.0)
            if part.exists() and part.read_text().count("\n") >= 2:
                break  # two decisions logged: stop the service
            vehicle.recv_match(blocking=True, timeout=0.1)  # the stream's pace, ~10 Hz
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=TIMEOUT_S)
    finally:
        vehicle.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    log = read_decision_log(log_path)
    assert log[-1]["summary"]["end"] == "interrupted"
    decisions = log[:-1]
    assert len(decisions) >= 2 and [r["t_s"] for r in decisions[:2]] == [1.0, 2.0]
    assert {r["observation"] for r in decisions} == {"N|MM1|RM1"}
    assert {r["executed"] for r in decisions} == {"NoOp"}
    assert "interrupted: " in out and not part.exists()
