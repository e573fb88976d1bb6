"""Offline replay: the bridge's decisions over a recorded telemetry log (``uascma replay``).

A ``.tlog`` (what ``uascma serve --tlog`` writes, and MAVProxy, QGroundControl and Mission
Planner record: each message after an 8-byte microsecond time stamp) is read with pymavlink and
fed, in order, to the same :class:`uascma.mavlink.bridge.Bridge` decision code as a live session,
on the log's own clock. The decision instants are the lock-step markers when the log has them
(``TIMESYNC`` requests of the vehicle: a log recorded from our simulator), else one every
``period_s`` of log time from the vehicle's first heartbeat.

Nothing is sent. An action counts as executed when the log shows the vehicle accepting one of
its commands before the next decision instant (a command some station sent during the recorded
flight); otherwise it is executed as NoOp and noted. Over a log the bridge recorded itself, the
replay thus retakes the recorded session's decisions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from uascma.errors import UascmaError
from uascma.mavlink import protocol as P
from uascma.mavlink.bridge import Bridge, BridgeExecutive, BridgeSettings, Commander, DecisionLog

#: the largest log replayed (bytes)
MAX_LOG_BYTES = 256 * 2**20


class LogCommander(Commander):
    """Reads from the log whether the vehicle accepted the action's commands in the window of
    messages up to the next decision instant (:attr:`window`, set by the replay)."""

    def __init__(self) -> None:
        super().__init__()
        self.window: list[Any] = []
        self.system_id = 1

    def carry_out(self, action: str, t_s: float) -> tuple[bool, str]:
        """Done when the window holds the vehicle's acceptance of one of the commands."""
        wanted = {c for c, _ in P.ACTION_COMMANDS[action]}
        for m in self.window:
            if m.get_type() == "COMMAND_ACK" and int(m.command) in wanted and \
                    int(m.get_srcSystem()) == self.system_id:
                res = P.MAV_RESULT.get(int(m.result), str(m.result))
                self.records.append({"command": P.COMMAND_NAMES[int(m.command)],
                                     "result": res, "from": "log"})
                if int(m.result) == P.MAV_RESULT_ACCEPTED:
                    return True, ""
        text = " then ".join(P.COMMAND_NAMES[c] for c, _ in P.ACTION_COMMANDS[action])
        self.records.append({"advisory": text})
        return False, f"not in the log: would send {text}"


def read_tlog(path) -> list[Any]:
    """The messages of a telemetry log, in order (each with its log time ``_timestamp``); bad
    frames are kept as pymavlink's ``BAD_DATA`` messages (the replay counts them)."""
    import os

    from uascma.configio import read_regular_file

    read_regular_file(path, MAX_LOG_BYTES, what="telemetry log")  # a regular file, not too big
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    try:
        log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True,
                                         notimestamps=False)
    except (OSError, ValueError) as e:
        raise UascmaError(f"{path}: cannot read the telemetry log ({e})") from e
    out = []
    try:
        while True:
            try:
                m = log.recv_msg()
            except Exception:  # a record pymavlink refused outright: skipped like a bad frame
                continue
            if m is None:
                break
            out.append(m)
    finally:
        log.close()
    if not any(m.get_type() == "HEARTBEAT" for m in out):
        raise UascmaError(f"{path}: no MAVLink heartbeat in the file (not a telemetry log?)")
    return out


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def replay(path, executive: BridgeExecutive, settings: BridgeSettings, log: DecisionLog, *,
           say=print) -> dict[str, Any]:
    """Replay the log at ``path`` through the executive; returns the session summary (the
    decisions are in ``log`` and ``executive.decisions``)."""
    messages = read_tlog(Path(path))
    clock = _Clock()
    commander = LogCommander()
    commander.system_id = settings.identity.system_id
    bridge = Bridge(None, executive, settings, log, say=say, clock=clock)
    executive.commander = commander
    tel = bridge.telemetry
    ident = settings.identity

    def is_marker(m) -> bool:
        return (m.get_type() == "TIMESYNC" and int(m.tc1) == 0
                and int(m.get_srcSystem()) == ident.system_id)

    markers = [k for k, m in enumerate(messages) if is_marker(m)]
    lockstep = bool(markers)
    started = False
    t0 = None
    next_epoch = None
    k_marker = 0
    for k, m in enumerate(messages):
        clock.now = float(getattr(m, "_timestamp", 0.0) or 0.0)
        if not started and m.get_type() == "HEARTBEAT" and int(m.type) not in (
                P.MAV_TYPE["GCS"], P.MAV_TYPE["ONBOARD_CONTROLLER"]) and \
                int(m.autopilot) != P.MAV_AUTOPILOT_INVALID:
            bridge.check_vehicle(m)
            started = True
            t0 = clock.now
            next_epoch = t0 + settings.period_s
        if not lockstep and started and clock.now >= next_epoch:  # type: ignore[operator]
            commander.window = [x for x in messages[k:]
                                if float(getattr(x, "_timestamp", 0.0) or 0.0)
                                < next_epoch + settings.period_s]  # type: ignore[operator]
            bridge.decide(round(next_epoch - t0, 6), clock.now)  # type: ignore[operator]
            next_epoch += settings.period_s  # type: ignore[operator]
        tel.handle(m, clock.now)
        if lockstep and started and is_marker(m):
            k_marker += 1
            end = markers[k_marker] if k_marker < len(markers) else len(messages)
            commander.window = messages[k + 1:end]
            bridge.decide(int(m.ts1) / 1e9, clock.now)
        if bridge.ex.finished:
            break
    if not started:
        raise UascmaError(f"{path}: no heartbeat of a vehicle in the log")
    return bridge.finish("end of the log")


__all__ = ["LogCommander", "read_tlog", "replay"]
