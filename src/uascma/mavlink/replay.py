"""Offline replay: the bridge's decisions over a recorded telemetry log (``uascma replay``).

A ``.tlog`` (what ``uascma serve --tlog`` writes, and MAVProxy, QGroundControl and Mission
Planner record: each message after an 8-byte microsecond time stamp) is read with pymavlink and
fed, in order, to the same :class:`uascma.mavlink.bridge.Bridge` decision code as a live session,
on the log's own clock. The decision instants are the lock-step markers (the vehicle's
``TIMESYNC`` requests) in a log of a lock-step flight (one in which the vehicle announced it,
:data:`uascma.mavlink.protocol.LOCKSTEP_TEXT`: our simulator), else one every ``period_s`` of
log time from the vehicle's first heartbeat (an autopilot's own ``TIMESYNC`` requests are no
step markers).

Nothing is sent. An action counts as executed when the log shows the vehicle accepting one of
its commands before the next decision instant (a command some station sent during the recorded
flight); otherwise it is executed as NoOp and noted. Over a log the bridge recorded itself, the
replay thus retakes the recorded session's decisions.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from uascma.errors import UascmaError
from uascma.mavlink import protocol as P
from uascma.mavlink.bridge import Bridge, BridgeExecutive, BridgeSettings, Commander, DecisionLog

#: the largest log replayed (bytes)
MAX_LOG_BYTES = 128 * 2**20


class LogCommander(Commander):
    """Reads from the log whether the vehicle accepted the action's commands in the window of
    messages up to the next decision instant (:attr:`window`, set by the replay)."""

    def __init__(self) -> None:
        super().__init__()
        self.window: list[Any] = []
        self.system_id = 1

    def carry_out(self, action: str, t_s: float) -> tuple[bool, str]:
        """Done when the window holds the vehicle's acceptance of one of the commands (for a
        LandASAP: a landing or a reposition, whatever its position; the site the bridge would
        have chosen goes in the decision log)."""
        commands, _choice = self.commands_for(action)
        wanted = {c.command for c in commands}
        if action == "LandASAP":
            wanted |= {P.MAV_CMD_NAV_LAND, P.MAV_CMD_DO_REPOSITION}
        for m in self.window:
            if m.get_type() == "COMMAND_ACK" and int(m.command) in wanted and \
                    int(m.get_srcSystem()) == self.system_id:
                res = P.MAV_RESULT.get(int(m.result), str(m.result))
                self.records.append({"command": P.COMMAND_NAMES[int(m.command)],
                                     "result": res, "from": "log"})
                if int(m.result) == P.MAV_RESULT_ACCEPTED:
                    return True, self.site_note
        text = " then ".join(c.name for c in commands)
        self.records.append({"advisory": text})
        return False, f"not in the log: would send {text}"


def iter_tlog(path) -> Iterator[Any]:
    """The messages of a telemetry log, in order, read as they are needed (each with its log
    time ``_timestamp``); bad frames come as pymavlink's ``BAD_DATA`` messages (the replay
    counts them)."""
    from uascma.mavlink.vehicle import mavutil

    try:
        log = mavutil().mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True,
                                         notimestamps=False)
    except (OSError, ValueError) as e:
        raise UascmaError(f"{path}: cannot read the telemetry log ({e})") from e
    try:
        while True:
            try:
                m = log.recv_msg()
            except Exception:  # a record pymavlink refused outright: skipped like a bad frame
                continue
            if m is None:
                return
            yield m
    finally:
        log.close()


class _Lookahead:
    """A message stream with a look-ahead buffer (the messages up to the next decision)."""

    def __init__(self, messages: Iterator[Any]) -> None:
        self.messages = messages
        self.buffer: deque = deque()

    def pop(self):
        if self.buffer:
            return self.buffer.popleft()
        return next(self.messages, None)

    def until(self, stop) -> list[Any]:
        """The buffered messages before the first for which ``stop(m)`` holds (or the end)."""
        out: list[Any] = []
        for m in self.buffer:
            if stop(m):
                return out
            out.append(m)
        for m in self.messages:
            self.buffer.append(m)
            if stop(m):
                return out
            out.append(m)
        return out


def _stamp(m) -> float:
    return float(getattr(m, "_timestamp", 0.0) or 0.0)


def _text(m) -> str:
    t = m.text
    return (t.decode("utf-8", "replace") if isinstance(t, bytes) else str(t)).rstrip("\x00")


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def replay(path, executive: BridgeExecutive, settings: BridgeSettings, log: DecisionLog, *,
           say=print, sites=None) -> dict[str, Any]:
    """Replay the log at ``path`` through the executive; returns the session summary (the
    decisions are in ``log`` and ``executive.decisions``). ``sites``: the
    :class:`uascma.mavlink.landing.LandingSites` a LandASAP's site is chosen from, as live."""
    ident = settings.identity

    def from_vehicle(m) -> bool:
        return int(m.get_srcSystem()) == ident.system_id

    def is_marker(m) -> bool:
        return m.get_type() == "TIMESYNC" and int(m.tc1) == 0 and from_vehicle(m)

    def is_vehicle_heartbeat(m) -> bool:
        return (m.get_type() == "HEARTBEAT" and int(m.type) not in (
            P.MAV_TYPE["GCS"], P.MAV_TYPE["ONBOARD_CONTROLLER"])
            and int(m.autopilot) != P.MAV_AUTOPILOT_INVALID)

    from uascma.configio import read_regular_file

    read_regular_file(path, MAX_LOG_BYTES, what="telemetry log")  # a regular file, not too big
    # a first pass: is it a log of a lock-step flight, and is there a vehicle at all
    lockstep = heartbeat = False
    for m in iter_tlog(Path(path)):
        heartbeat = heartbeat or m.get_type() == "HEARTBEAT"
        if m.get_type() == "STATUSTEXT" and from_vehicle(m) and _text(m) == P.LOCKSTEP_TEXT:
            lockstep = True
    if not heartbeat:
        raise UascmaError(f"{path}: no MAVLink heartbeat in the file (not a telemetry log?)")
    clock = _Clock()
    commander = LogCommander()
    commander.system_id = ident.system_id
    bridge = Bridge(None, executive, settings, log, say=say, clock=clock, sites=sites)
    executive.commander = commander
    bridge.attach(commander)
    tel = bridge.telemetry
    stream = _Lookahead(iter_tlog(Path(path)))
    t0: float | None = None  # the first vehicle heartbeat's time, and the next decision's
    next_epoch: float | None = None
    while (m := stream.pop()) is not None:
        t_m = _stamp(m)
        while not lockstep and t0 is not None and next_epoch is not None and next_epoch <= t_m:
            clock.now = next_epoch  # decide at the instant, on what had arrived by then
            horizon = next_epoch + settings.period_s
            commander.window = [m, *stream.until(lambda x, h=horizon: _stamp(x) >= h)]
            bridge.decide(round(next_epoch - t0, 6), clock.now)
            next_epoch += settings.period_s
        clock.now = t_m
        if t0 is None and is_vehicle_heartbeat(m):
            bridge.check_vehicle(m)
            t0 = clock.now
            next_epoch = t0 + settings.period_s
        tel.handle(m, clock.now)
        if lockstep and t0 is not None and is_marker(m):
            commander.window = stream.until(is_marker)  # up to the next step
            bridge.decide(int(m.ts1) / 1e9, clock.now)
        if bridge.ex.finished:
            break
    if t0 is None:
        raise UascmaError(f"{path}: no heartbeat of a vehicle in the log")
    return bridge.finish("end of the log")


__all__ = ["LogCommander", "iter_tlog", "replay"]
