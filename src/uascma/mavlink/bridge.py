"""The MAVLink bridge: the CMA executive once a second on a vehicle's live telemetry.

The bridge is a thin layer over :class:`uascma.cma.executive.CMAExecutive`:

- the executive's abstraction is a :class:`TelemetrySource` whose row of each second
  :class:`uascma.mavlink.telemetry.Telemetry` builds from the vehicle's messages;
- the executive's belief update, policy call, action-set mask, retry rule and decision record
  are its own; only the *execution* of an action differs (:class:`BridgeExecutive`): instead of
  handing a plan to a simulator, a :class:`Commander` sends the action's MAVLink commands
  (:data:`uascma.mavlink.protocol.ACTION_COMMANDS`; a LandASAP at the nearest usable landing
  site within reach, :mod:`uascma.mavlink.landing`). An action is executed when the vehicle
  accepted one of its commands; a refusal or a missing acknowledgement (after the retries) is
  executed as NoOp and noted, the belief is filtered with that NoOp, and the policy decides again
  the next second from what the telemetry then shows (an unchanged state asks again, a worse one
  escalates);
- a second without an observation (a telemetry gap longer than the limit, or missing prognosis
  values) is filtered as one: the belief is predicted with the executed action and conditioned
  on flying, and the policy is asked with the MAP state of that prediction and the observation
  the prediction makes most likely.

Two ways to pace the decisions (:class:`BridgeSettings.lockstep`):

- *live* (a real vehicle, a SITL): a decision every ``period_s`` of wall-clock time, on the
  telemetry held at that instant (its latency is up to one telemetry message period);
- *lock-step* (the simulator of :mod:`uascma.mavlink.vehicle`, which runs far faster than real
  time; ``--lockstep``, or on the vehicle's announcement
  :data:`uascma.mavlink.protocol.LOCKSTEP_TEXT`): the vehicle ends each CMA second's telemetry with
  a ``TIMESYNC`` request whose ``ts1`` is the simulated time (ns) and waits; the bridge decides for
  that second on the telemetry received up to it, sends its command (and waits for its
  acknowledgement), then answers the ``TIMESYNC`` (same ``ts1``): "done, no more commands for this
  second". The decision then acts at the very instant the in-process executive would (no latency).

Every decision, with the observation it was built from and the commands sent, goes to a
:class:`DecisionLog` (JSON lines).
"""

from __future__ import annotations

import json
import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uascma.cma.executive import (
    FLYING_MASK,
    NOOP,
    TERMINATE,
    ActionResult,
    CMAExecutive,
    PendingDecision,
)
from uascma.errors import UascmaError
from uascma.mavlink import protocol as P
from uascma.mavlink.telemetry import Telemetry, VehicleIdentity
from uascma.model.states import ACTIONS, STATE_NAMES
from uascma.streams import stream


@dataclass
class BridgeSettings:
    """How the bridge runs: the vehicle's identity, the battery health the policy is made for,
    the gap limit (s), whether it may command (``arm_commands``; otherwise it only advises),
    lock-step or live pacing, the acknowledgement timeout (s) and retries of a command, the
    decision period (s), how long to wait for the vehicle's first heartbeat (s), and in
    lock-step how long the vehicle may stay silent before the session is given up (s)."""

    identity: VehicleIdentity = field(default_factory=VehicleIdentity)
    battery_health: str = "G"
    gap_s: float = 3.0
    arm_commands: bool = False
    lockstep: bool = False
    ack_timeout_s: float = 1.0
    retries: int = 2
    period_s: float = 1.0
    start_timeout_s: float = 60.0
    silence_timeout_s: float = 60.0
    max_time_s: float | None = None
    system_id: int = 245


class TelemetrySource:
    """The executive's :class:`uascma.cma.executive.AbstractionSource`: the row the bridge built
    for the second being decided (None for a second without an observation)."""

    def __init__(self) -> None:
        self.row = None
        self.flight_status = "N"
        self.gap_reason = ""

    def latest(self):
        """The row of the second being decided."""
        return self.row


@dataclass
class BridgeExecutive(CMAExecutive):
    """:class:`uascma.cma.executive.CMAExecutive` whose actions are MAVLink commands
    (``commander``, a :class:`Commander`), and which takes a second without an observation as
    the module docstring says."""

    commander: Any = None

    def observe(self, t_s: float) -> PendingDecision:
        """The executive's own update, or for a second without an observation the prediction
        conditioned on flying."""
        if self.abstraction.latest() is not None:
            return super().observe(t_s)
        predicted = self.updater.predict(self.belief, self.last_executed)
        kept = predicted * FLYING_MASK
        base = kept if kept.sum() > 0.0 else predicted
        self.belief = base / base.sum()
        m = int(np.argmax(self.belief))
        o = int(np.argmax(self.belief @ self.updater.observations[self.last_executed]))
        fs = getattr(self.abstraction, "flight_status", STATE_NAMES[m].split("|")[0])
        self.pending = PendingDecision(float(t_s), m, o, fs, m)
        return self.pending

    def execute_action(self, sim, t_s: float, a: int) -> ActionResult:
        """Send action ``a``'s commands; executed when the vehicle accepted one of them, else
        NoOp with the reason as note (module docstring)."""
        if a == NOOP:
            return ActionResult(NOOP)
        done, note = self.commander.carry_out(ACTIONS[a], t_s)
        if not done:
            return ActionResult(NOOP, note)
        if a == TERMINATE:
            self.mark_finished()
        return ActionResult(a, note)


# ---- carrying out an action -----------------------------------------------------------------

class Commander(ABC):
    """Carries out an action: ``carry_out(action, t_s) -> (done, note)``; what it sent goes in
    :attr:`records` (one dict per command) and the time of the first command in
    :attr:`first_out` (clock seconds, None if it sent nothing).

    ``landing``: where LandASAP gets its site (``() -> (SiteChoice | None, why)``, set by the
    bridge from :meth:`uascma.mavlink.landing.LandingSites.choose` on the latest telemetry;
    None: no site database, land in place); the site of the decision is :attr:`site` (its
    record) and why there is none :attr:`site_note`."""

    def __init__(self) -> None:
        self.records: list[dict[str, Any]] = []
        self.first_out: float | None = None
        self.landing: Callable[[], tuple[Any, str]] | None = None
        self.site: dict[str, Any] | None = None
        self.site_note = ""

    def start_decision(self) -> None:
        """Forget the previous decision's commands."""
        self.records = []
        self.first_out = None
        self.site = None
        self.site_note = ""

    def commands_for(self, action: str) -> tuple[tuple[P.Command, ...], Any]:
        """The commands of ``action`` and, for a LandASAP at a site, the
        :class:`uascma.mavlink.landing.SiteChoice` (:func:`uascma.mavlink.protocol.
        land_at_site_commands`); a LandASAP without a site within reach lands in place, with
        :attr:`site_note` saying why."""
        if action != "LandASAP":
            return P.action_commands(action), None
        choice, why = (None, "no landing-site database") if self.landing is None \
            else self.landing()
        if choice is None:
            self.site_note = f"no landing site: {why}; landing where it is"
            return (P.LAND_IN_PLACE,), None
        self.site = choice.record()
        return P.land_at_site_commands(choice.lat_deg, choice.lon_deg, choice.altitude_m,
                                       choice.cruise_altitude_m), choice

    @abstractmethod
    def carry_out(self, action: str, t_s: float) -> tuple[bool, str]:
        """Carry out ``action`` (a name of ``ACTIONS``) decided at ``t_s``: whether it was
        done, and the note saying why not (or, done, what it was short of: a LandASAP in
        place)."""


def _commands_text(commands: tuple[P.Command, ...]) -> str:
    return " then ".join(c.name + (f" ({c.message})" if c.frame is not None else "")
                         for c in commands)


class AdvisoryCommander(Commander):
    """Sends nothing: says what it would send (the bridge without ``--arm-commands``)."""

    def __init__(self, say: Callable[[str], None]) -> None:
        super().__init__()
        self.say = say

    def carry_out(self, action: str, t_s: float) -> tuple[bool, str]:
        """Say and record what would be sent; never done."""
        commands, choice = self.commands_for(action)
        text = _commands_text(commands) + ("" if choice is None else
                                           f" to site {choice.site_id} ({choice.lat_deg:.7f}, "
                                           f"{choice.lon_deg:.7f})")
        self.records.append({"advisory": text})
        self.say(f"t={t_s:g} s: advisory: {action} would send {text}")
        return False, f"advisory only: would send {text}"


class LinkCommander(Commander):
    """Sends each command as ``COMMAND_LONG`` or ``COMMAND_INT`` (:class:`uascma.mavlink.
    protocol.Command`) to the vehicle, waits for its ``COMMAND_ACK`` (``ack_timeout_s``), resends
    on a missing or temporarily-rejected acknowledgement (up to ``retries`` times; a
    ``COMMAND_LONG`` with its confirmation counter raised), and stops at the first command of the
    action that is accepted.

    A LandASAP whose ``MAV_CMD_DO_REPOSITION`` was accepted (the vehicle refused the positioned
    ``NAV_LAND``) is finished by :meth:`follow_up`: once the vehicle is over the pad (within the
    site's radius) the land-in-place ``NAV_LAND`` is sent."""

    def __init__(self, conn, identity: VehicleIdentity, receive: Callable[[float], Any],
                 clock: Callable[[], float], ack_timeout_s: float, retries: int,
                 target_component: int = P.MAV_COMP_ID_AUTOPILOT1) -> None:
        super().__init__()
        self.conn, self.identity, self.receive, self.clock = conn, identity, receive, clock
        self.ack_timeout_s, self.retries = ack_timeout_s, retries
        self.target_component = target_component
        #: the site a reposition is flying to (a SiteChoice), until its landing is accepted
        self.approach: Any = None

    def _transmit(self, c: P.Command, attempt: int) -> None:
        mav, sysid, comp = self.conn.mav, self.identity.system_id, self.target_component
        if c.frame is None:
            mav.command_long_send(sysid, comp, c.command, attempt, *c.params)
        else:
            mav.command_int_send(sysid, comp, c.frame, c.command, 0, 0, *c.params, c.x, c.y,
                                 c.z)

    def _send(self, c: P.Command) -> tuple[int | None, int]:
        for attempt in range(self.retries + 1):
            if self.first_out is None:
                self.first_out = self.clock()
            self._transmit(c, attempt)
            deadline = self.clock() + self.ack_timeout_s
            while True:
                left = deadline - self.clock()
                if left <= 0:
                    break
                msg = self.receive(left)
                if msg is None or msg.get_type() != "COMMAND_ACK" or \
                        int(msg.command) != c.command:
                    continue
                result = int(msg.result)
                if result == P.MAV_RESULT_IN_PROGRESS:
                    deadline = self.clock() + self.ack_timeout_s
                    continue
                if result == P.MAV_RESULT_TEMPORARILY_REJECTED:
                    break
                return result, attempt + 1
        return None, self.retries + 1

    def _try(self, commands: tuple[P.Command, ...]) -> tuple[P.Command | None, list[str]]:
        """Send ``commands`` in order until one is accepted (recorded); returns it (or None)
        and why the others were not."""
        why: list[str] = []
        for c in commands:
            result, attempts = self._send(c)
            text = "no acknowledgement" if result is None else P.MAV_RESULT[result]
            rec: dict[str, Any] = {"command": c.name, "attempts": attempts, "result": text}
            if c.frame is not None:
                rec["message"] = c.message
            self.records.append(rec)
            if result == P.MAV_RESULT_ACCEPTED:
                return c, why
            why.append(f"{c.name}{' (' + c.message + ')' if c.frame is not None else ''}: "
                       f"{text} after {attempts} attempt(s)")
        return None, why

    def carry_out(self, action: str, t_s: float) -> tuple[bool, str]:
        """Send the action's commands in order until one is accepted."""
        commands, choice = self.commands_for(action)
        if action == "Terminate":
            self.approach = None
        done, why = self._try(commands)
        if done is None:
            return False, f"{action} not carried out ({'; '.join(why)}): NoOp"
        if choice is not None and done.command == P.MAV_CMD_DO_REPOSITION:
            self.approach = choice
            return True, (f"{'; '.join(why)}: repositioning to site {choice.site_id}, the "
                          "landing follows over the pad")
        if choice is not None and done is P.LAND_IN_PLACE:
            return True, f"{'; '.join(why)}: landing where it is"
        return True, self.site_note

    def follow_up(self, position: dict[str, float] | None) -> str:
        """The second half of a LandASAP by reposition: once ``position`` (the telemetry's) is
        within the site's radius of it, send the land-in-place ``NAV_LAND``; returns a note
        (empty when there was nothing to do)."""
        site = self.approach
        if site is None or not position:
            return ""
        from uascma.mavlink.landing import horizontal_distance_m

        d = horizontal_distance_m(position["lat_deg"], position["lon_deg"], site.lat_deg,
                                  site.lon_deg)
        if d > site.radius_m:
            return ""
        done, why = self._try((P.LAND_IN_PLACE,))
        if done is None:
            return f"over site {site.site_id}: {'; '.join(why)}"
        self.approach = None
        return f"over site {site.site_id} ({d:.1f} m from its centre): landing"


# ---- the decision log -----------------------------------------------------------------------

def _plain(v: Any) -> Any:
    """``v`` with non-finite floats as null (NaN) or "inf"/"-inf": strict JSON."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, (np.floating, np.integer)):
        return _plain(v.item())
    return v


class DecisionLog:
    """Decisions as JSON lines, written to ``PATH.part`` as they happen and renamed to ``PATH``
    when the session ends (:meth:`close`); :meth:`abort` removes the partial file. ``path=None``
    keeps the records in memory only (:attr:`records`)."""

    def __init__(self, path: Path | None) -> None:
        self.path = None if path is None else Path(path)
        self.records: list[dict[str, Any]] = []
        self._fh = None
        if self.path is not None:
            self._part = self.path.with_name(self.path.name + ".part")
            self._fh = open(self._part, "w")

    def write(self, record: dict[str, Any]) -> None:
        """Add one record (flushed at once)."""
        rec = _plain(record)
        self.records.append(rec)
        if self._fh is not None:
            self._fh.write(json.dumps(rec, allow_nan=False) + "\n")
            self._fh.flush()

    def close(self) -> None:
        """Finish the log: ``PATH.part`` becomes ``PATH``."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
            assert self.path is not None  # a log being written has its path
            self._part.replace(self.path)

    def abort(self) -> None:
        """Drop the partial log (a session that never started)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
            self._part.unlink(missing_ok=True)


def read_decision_log(path) -> list[dict[str, Any]]:
    """The records of a decision log (one JSON object a line)."""
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


# ---- the bridge -------------------------------------------------------------------------------

class Bridge:
    """One session of the bridge on a pymavlink connection ``conn`` (see the module docstring).

    ``executive``: a :class:`BridgeExecutive` (its ``abstraction`` a :class:`TelemetrySource`;
    :func:`make_executive` builds one); ``log``: a :class:`DecisionLog`; ``say``: where the
    one-line reports go; ``tlog``: an open binary file that receives every message the bridge
    reads, as a telemetry log (``.tlog``: an 8-byte big-endian microsecond time stamp before
    each message as pymavlink encoded it); ``sites``: the
    :class:`uascma.mavlink.landing.LandingSites` LandASAP chooses its site from (None: LandASAP
    lands where the vehicle is).
    """

    def __init__(self, conn, executive: BridgeExecutive, settings: BridgeSettings,
                 log: DecisionLog, *, say: Callable[[str], None] = print, tlog=None,
                 clock: Callable[[], float] = time.monotonic, sites=None) -> None:
        self.conn, self.ex, self.settings, self.log = conn, executive, settings, log
        self.say, self.tlog, self.clock = say, tlog, clock
        self.sites = sites
        source = executive.abstraction
        self.source: TelemetrySource = source  # type: ignore[assignment]  # make_executive's
        self.telemetry = Telemetry(settings.identity, settings.battery_health, settings.gap_s)
        if settings.arm_commands:
            executive.commander = LinkCommander(conn, settings.identity, self.receive, clock,
                                                settings.ack_timeout_s, settings.retries)
        else:
            executive.commander = AdvisoryCommander(say)
        self.attach(executive.commander)
        self.latencies_s: list[float] = []
        self._last_heartbeat = -math.inf
        self._t0: float | None = None

    def attach(self, commander: Commander) -> None:
        """Give ``commander`` LandASAP's site choice on this bridge's telemetry (none without
        a site database)."""
        if self.sites is None:
            commander.landing = None
            return
        tel = self.telemetry

        def landing():
            now = self.clock()
            fresh = tel.position if tel.fresh("position", now) else None
            return self.sites.choose(fresh, tel.t_eod_s(now))
        commander.landing = landing

    # ---- the link ----
    def _read(self, timeout: float):
        """The next message off the link (recorded in the tlog), or None after waiting up to
        ``timeout`` s; a frame pymavlink's parser refuses outright is counted as malformed."""
        self._heartbeat()
        try:
            msg = self.conn.recv_msg()
        except Exception:
            self.telemetry.drop("malformed")
            return None
        if msg is None:
            self.conn.select(max(min(timeout, 0.2), 0.0))
            return None
        if self.tlog is not None and msg.get_type() != "BAD_DATA":
            self.tlog.write(int(time.time() * 1e6).to_bytes(8, "big") + bytes(msg.get_msgbuf()))
        return msg

    def receive(self, timeout: float):
        """Read one message (waiting up to ``timeout`` s), hand it to the telemetry and return
        it when the telemetry used it (None otherwise)."""
        msg = self._read(timeout)
        if msg is None:
            return None
        return msg if self.telemetry.handle(msg, self.clock()) is not None else None

    def _heartbeat(self, force: bool = False) -> None:
        now = self.clock()
        if force or now - self._last_heartbeat >= 1.0:
            self._last_heartbeat = now
            self.conn.mav.heartbeat_send(P.MAV_TYPE["ONBOARD_CONTROLLER"],
                                         P.MAV_AUTOPILOT_INVALID, 0, 0, P.MAV_STATE_ACTIVE)

    def wait_for_vehicle(self) -> None:
        """Wait for the first autopilot heartbeat; refuse a vehicle whose system id or type is
        not the configured one (:class:`uascma.errors.UascmaError`)."""
        deadline = self.clock() + self.settings.start_timeout_s
        while self.clock() < deadline:
            msg = self._read(0.1)
            if msg is None:
                continue
            if msg.get_type() != "HEARTBEAT" or int(msg.type) in (
                    P.MAV_TYPE["GCS"], P.MAV_TYPE["ONBOARD_CONTROLLER"]) or \
                    int(msg.autopilot) == P.MAV_AUTOPILOT_INVALID:
                self.telemetry.handle(msg, self.clock())
                continue
            self.check_vehicle(msg)
            self.telemetry.handle(msg, self.clock())
            self.say(f"vehicle: system {msg.get_srcSystem()}, "
                     f"{P.MAV_TYPE_NAME.get(int(msg.type), msg.type)}, "
                     f"{self.telemetry.family}, mode {self.telemetry.mode}; "
                     + ("commands armed" if self.settings.arm_commands else "advisory only"))
            return
        raise UascmaError(f"no vehicle heartbeat within {self.settings.start_timeout_s:g} s")

    def check_vehicle(self, msg) -> None:
        """Refuse (:class:`uascma.errors.UascmaError`) an autopilot heartbeat whose system id or
        vehicle type is not the configured one."""
        ident = self.settings.identity
        sysid, vtype = int(msg.get_srcSystem()), int(msg.type)
        type_name = P.MAV_TYPE_NAME.get(vtype, f"type {vtype}")
        if sysid != ident.system_id or type_name != ident.vehicle_type:
            raise UascmaError(
                f"the vehicle on the link is system {sysid}, {type_name}; the bridge is "
                f"configured for system {ident.system_id}, {ident.vehicle_type}: refusing "
                "to start (--vehicle-system, --vehicle-type)")

    # ---- one decision ----
    def decide(self, t_s: float, t_in: float) -> dict[str, Any] | None:
        """Run the executive for the second ``t_s`` on the telemetry held now; ``t_in``: when
        the telemetry that triggered it arrived (clock s). Returns the logged record (None once
        the flight was terminated)."""
        if self.ex.finished:
            return None
        tel = self.telemetry
        row = tel.row(t_s, self.clock())
        self.source.row = row
        self.source.flight_status = tel.flight_status()
        cmd = self.ex.commander
        cmd.start_decision()
        follow = getattr(cmd, "follow_up", None)
        landing_note = follow(tel.position if tel.fresh("position", self.clock()) else None) \
            if follow is not None else ""
        n = len(self.ex.decisions)
        self.ex(None, t_s)  # type: ignore[arg-type]  # no simulator: the link's vehicle
        if len(self.ex.decisions) == n:
            return None
        d = self.ex.decisions[-1]
        out = self.ex.commander.first_out
        latency = (out if out is not None else self.clock()) - t_in
        self.latencies_s.append(latency)
        obs: dict[str, Any]
        obs = ({k: getattr(row, k) for k in ("FS", "MH", "MM", "BH", "RM", "motor_margin",
                                              "reachability_margin", "t_rul_s", "t_eod_s",
                                              "t_flight_remaining_s")}
               if row is not None else {"gap": tel.gap_reason, "FS": self.source.flight_status})
        obs.update(mode=tel.mode, **{k: round(v, 3) for k, v in tel.battery.items()})
        if tel.position:
            obs["position"] = {k: round(v, 7) for k, v in tel.position.items()}
        if tel.esc_rpm:
            obs["esc_rpm"] = [tel.esc_rpm[k] for k in sorted(tel.esc_rpm)]
        rec = {"t_s": d.t_s, "state": d.state, "observation": d.observation,
               "map_state": d.map_state, "p_map": round(d.p_map, 6), "chosen": d.chosen,
               "executed": d.executed, "note": d.note, "telemetry": obs,
               "commands": list(cmd.records), "latency_s": round(latency, 6)}
        if cmd.site is not None:
            rec["landing_site"] = cmd.site
        if landing_note:
            rec["landing"] = landing_note
            self.say(f"t={d.t_s:g} s: LandASAP {landing_note}")
        self.log.write(rec)
        if d.chosen != "NoOp" or d.note:
            at = "" if cmd.site is None else f" at site {cmd.site['id']}"
            self.say(f"t={d.t_s:g} s {d.observation}: {d.chosen} -> executed {d.executed}{at}"
                     + (f" ({d.note})" if d.note else ""))
        return rec

    # ---- the session ----
    def run(self) -> dict[str, Any]:
        """Wait for the vehicle, then decide until it disarms after its flight, the lock-step
        vehicle goes silent, a Terminate was carried out, or ``max_time_s``. Returns the
        session's summary (also the log's last record)."""
        st = self.settings
        self.wait_for_vehicle()
        t0 = self.clock()
        next_epoch = t0 + st.period_s
        last_msg = t0
        end = "vehicle disarmed"
        try:
            end = self._loop(t0, next_epoch, last_msg) or end
        except KeyboardInterrupt:
            end = "interrupted"
        return self.finish(end)

    def _loop(self, t0: float, next_epoch: float, last_msg: float) -> str | None:
        st = self.settings
        end = None
        while True:
            if not st.lockstep and self.telemetry.lockstep_announced:
                st.lockstep = True  # the simulated vehicle: it waits for the step answers
                self.say("the vehicle runs in lock-step: deciding at its TIMESYNC step markers")
            now = self.clock()
            if st.max_time_s is not None and now - t0 >= st.max_time_s:
                end = f"time limit of {st.max_time_s:g} s"
                break
            wait = 0.2 if st.lockstep else max(min(next_epoch - now, 0.2), 0.0)
            msg = self.receive(wait)
            now = self.clock()
            if msg is not None:
                last_msg = now
                kind = msg.get_type()
                if st.lockstep and kind == "TIMESYNC" and int(msg.tc1) == 0:
                    self.decide(int(msg.ts1) / 1e9, now)
                    self.conn.mav.timesync_send(time.monotonic_ns(), int(msg.ts1))
            elif st.lockstep and now - last_msg > st.silence_timeout_s:
                end = f"no message from the vehicle for {st.silence_timeout_s:g} s"
                break
            if not st.lockstep and now >= next_epoch:
                self.decide(round(next_epoch - t0, 6), now)
                next_epoch += st.period_s * max(math.floor((now - next_epoch) / st.period_s)
                                                + 1, 1)
            if self.telemetry.was_armed and not self.telemetry.armed:
                break
            if self.ex.finished:
                end = "flight termination carried out"
                break
        return end

    def finish(self, end: str) -> dict[str, Any]:
        """The summary record: why the session ended, decisions, action changes, messages used,
        ignored and dropped (by reason), the decision latencies (median, 99th percentile)."""
        tel = self.telemetry
        lat = np.asarray(self.latencies_s) if self.latencies_s else np.zeros(1)
        summary = {"end": end, "decisions": len(self.ex.decisions),
                   "actions": _changes(self.ex.decisions), "messages_used": tel.accepted,
                   "messages_ignored": tel.ignored, "messages_dropped": dict(tel.dropped),
                   "latency_median_s": round(float(np.median(lat)), 6),
                   "latency_p99_s": round(float(np.quantile(lat, 0.99)), 6),
                   "status_texts": tel.texts[-10:]}
        self.log.write({"summary": summary})
        return summary


def _changes(decisions) -> list[list]:
    """``[[t, chosen, executed], ...]`` at every change of the chosen or executed action."""
    out: list[list] = []
    prev = None
    for d in decisions:
        key = (d.chosen, d.executed)
        if key != prev:
            out.append([d.t_s, d.chosen, d.executed])
        prev = key
    return out


def make_executive(policy, pomdp, *, seed: int | None = None) -> BridgeExecutive:
    """A :class:`BridgeExecutive` for ``policy`` and the CMA POMDP ``pomdp`` it was made for
    (its filter conditioned on flying, as in the simulator; ``seed``: a randomised policy's
    stream is the named stream ``(seed, "mavlink", "policy")`` of :mod:`uascma.streams`; None:
    fresh entropy)."""
    from uascma.pomdp.updater import DiscreteUpdater

    return BridgeExecutive(policy, DiscreteUpdater.for_pomdp(pomdp, FLYING_MASK),
                           pomdp.initial_belief, TelemetrySource(),
                           None,  # type: ignore[arg-type]  # no simulator: the link's vehicle
                           policy_rng=(np.random.default_rng() if seed is None
                                       else stream(seed, "mavlink", "policy")),
                           retry_after_s=0.0)


__all__ = ["AdvisoryCommander", "Bridge", "BridgeExecutive", "BridgeSettings", "Commander",
           "DecisionLog", "LinkCommander", "TelemetrySource", "make_executive",
           "read_decision_log"]
