"""The high-fidelity simulator as a MAVLink vehicle (``uascma fly ... --mavlink CONNECTION``).

The flight is the CMA flight of ``uascma fly --policy`` (:func:`uascma.cma.executive.
prepare_cma_flight`) with its decisions left to the outside (``policy=None``): every CMA
second the executive observes, and the command the bridge sends is carried out by that same
executive (:meth:`uascma.cma.executive.CMAExecutive.act`) at that same instant, so a flight
steered over MAVLink is the in-process one when the decisions are the same.

The vehicle speaks as an ArduPilot copter (``autopilot`` ARDUPILOTMEGA, ``type`` from the
airframe's rotor count, system id 1, component 1): mode AUTO while it flies the delivery or a
LandPract landing plan, LAND while it flies a LandASAP plan. Each CMA second it publishes
(:meth:`MavlinkVehicle.publish_second`) ``HEARTBEAT``, ``SYS_STATUS`` (battery; motor outputs
unhealthy once the IMM has declared a rotor failed), ``BATTERY_STATUS`` (pack voltage, current,
remaining capacity, ``time_remaining`` = t_EOD), ``GLOBAL_POSITION_INT``, ``ESC_TELEMETRY_1_TO_4``
and ``5_TO_8`` (rotor speed, current), the prognosis values ``T_EOD``, ``T_REM`` and, while a
motor degrades, ``MOT_RUL`` (``NAMED_VALUE_FLOAT``), and a ``STATUSTEXT`` for every event of the
flight (fault, plan switch, termination); that is the usual 1 Hz stream rate of a ground link,
in simulated time.

**Lock-step.** The simulator runs far faster than real time, so it paces itself on the bridge:
after a second's telemetry it sends ``TIMESYNC`` (``tc1`` 0, ``ts1`` the simulated time in ns) and
waits until the bridge answers it (``tc1`` non-zero, same ``ts1``), carrying out the commands that
arrive meanwhile; a second without a command is a NoOp. It announces the mode once, before the
flight, with the ``STATUSTEXT`` :data:`uascma.mavlink.protocol.LOCKSTEP_TEXT`. The bridge is the
first system whose heartbeat says it is an onboard controller; only its ``TIMESYNC`` answers count
(a ground station or MAVProxy on the same link may answer too). Commands it does not know are
answered ``UNSUPPORTED`` (so is ``MAV_CMD_DO_REPOSITION``); a second command in the same second
``DENIED`` (one decision a second). A ``COMMAND_INT`` ``MAV_CMD_NAV_LAND`` lands at the usable
site within whose radius its position falls, the executive's LandASAP choosing among that site
only (planned around the buildings as usual); one that points at no usable site is ``DENIED``.
The ``COMMAND_LONG`` ``NAV_LAND`` (no position) is the executive's own LandASAP.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from uascma.errors import UascmaError
from uascma.mavlink import protocol as P
from uascma.model.states import ACTION_INDEX

_ROTOR_TYPES = {4: "QUADROTOR", 6: "HEXAROTOR", 8: "OCTOROTOR"}


def vehicle_type_name(n_rotors: int) -> str:
    """The MAV_TYPE name of an airframe with ``n_rotors`` rotors."""
    return _ROTOR_TYPES.get(int(n_rotors), "GENERIC")


def mavutil():
    """pymavlink's ``mavutil`` with MAVLink 2 (``MAVLINK20``, pymavlink's switch, set for it
    unless the environment has it: the battery's ``time_remaining`` and the other extension
    fields exist in MAVLink 2 only). A missing pymavlink is a :class:`uascma.errors.UascmaError`
    naming the extra."""
    import os

    os.environ.setdefault("MAVLINK20", "1")
    try:
        from pymavlink import mavutil as util
    except ImportError as e:
        raise UascmaError("the MAVLink commands need pymavlink: pip install "
                          "'uascma[mavlink]'") from e
    return util


def connect(connection: str, *, system_id: int, component_id: int):
    """A pymavlink connection (MAVLink 2, ardupilotmega message set, robust parsing: a bad frame
    becomes a ``BAD_DATA`` message instead of an exception); ``DEVICE,BAUD`` opens a serial
    device at that rate. A connection string pymavlink cannot open is a
    :class:`uascma.errors.UascmaError`."""
    util = mavutil()
    device, baud = connection, 115200
    head, _, tail = connection.rpartition(",")
    if head and tail.isdigit():  # a serial device with its baud rate: /dev/ttyUSB0,57600
        device, baud = head, int(tail)
    try:
        conn = util.mavlink_connection(device, baud=baud, source_system=system_id,
                                          source_component=component_id, dialect="ardupilotmega",
                                          robust_parsing=True, autoreconnect=False)
    except (OSError, ValueError, IndexError) as e:
        raise UascmaError(f"--mavlink {connection!r}: cannot open the connection ({e})") from e
    except ImportError as e:  # a serial link without pyserial (pymavlink does not require it)
        raise UascmaError(f"--mavlink {connection!r}: a serial link needs pyserial: pip install "
                          f"'uascma[mavlink]' ({e})") from e
    if conn is None:
        raise UascmaError(f"--mavlink {connection!r}: not a pymavlink connection string")
    return conn


def bound_address(conn) -> tuple[str, int] | None:
    """The local (host, port) a UDP or TCP connection is bound to (None for others)."""
    sock: Any = getattr(conn, "port", None)  # a socket, or what the errors below catch
    try:
        host, port = sock.getsockname()[:2]
    except (AttributeError, OSError, TypeError, ValueError):
        return None
    return str(host), int(port)


class MavlinkVehicle:
    """The simulated vehicle on a connection ``conn`` for a :class:`uascma.cma.executive.
    CMAFlight` built with ``policy=None`` (see the module docstring). ``timeout_s``: how long
    (wall-clock s) to wait for the bridge at start and at each step."""

    def __init__(self, conn, flight, *, timeout_s: float = 60.0, say=print) -> None:
        self.conn, self.flight, self.timeout_s, self.say = conn, flight, timeout_s, say
        sim = flight.sim
        self.type = P.MAV_TYPE[vehicle_type_name(sim.airframe.n_rotors)]
        self.frame = flight.mission.frame
        self.bridge: tuple[int, int] | None = None
        self._events_sent = 0
        self._acted: dict[tuple[int, bool], int] = {}
        self._last_heartbeat = -math.inf
        self.commands: list[tuple[float, str, str]] = []
        self.ignored = 0

    # ---- sending ----
    def _mode(self) -> int:
        from uascma.cma.abstraction import flight_status_of_plan

        fs = flight_status_of_plan(self.flight.sim.plan.kind)
        return P.ARDUCOPTER_LAND if fs == "ELASAP" else P.ARDUCOPTER_AUTO

    def heartbeat(self, armed: bool = True, status: int = P.MAV_STATE_ACTIVE) -> None:
        """One ``HEARTBEAT``."""
        base = P.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (P.MAV_MODE_FLAG_SAFETY_ARMED if armed
                                                      else 0)
        self.conn.mav.heartbeat_send(self.type, P.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                     self._mode(), status)

    def statustext(self, text: str, severity: int = P.MAV_SEVERITY_INFO) -> None:
        """One ``STATUSTEXT`` (cut to the field's 50 characters)."""
        self.conn.mav.statustext_send(severity, text.encode("ascii", "replace")[:50])

    def publish_second(self, t_s: float) -> None:
        """The telemetry of the CMA second ``t_s`` (see the module docstring)."""
        sim, row = self.flight.sim, self.flight.abstraction.latest()
        mav = self.conn.mav
        ms = round(t_s * 1000) & 0xFFFFFFFF
        jammed = row is not None and row.MH == "JF"
        degrading = row is not None and row.MH in ("SF", "JF")
        self.heartbeat(status=P.MAV_STATE_CRITICAL if degrading else P.MAV_STATE_ACTIVE)
        v = float(sim.battery.out[0])
        i = float(sim.battery.out[1])
        soc = float(sim.battery.soc)
        rem = int(min(max(round(soc * 100), 0), 100))
        sensors = P.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | P.MAV_SYS_STATUS_SENSOR_BATTERY
        health = sensors & ~(P.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS if jammed else 0)
        mv = int(min(max(round(v * 1000), 0), 65534))
        ca = int(min(max(round(i * 100), -1), 32767))
        mav.sys_status_send(sensors, sensors, health, 0, mv, ca, rem, 0, 0, 0, 0, 0, 0)
        t_eod = row.t_eod_s if row is not None else float(sim.t_eod_s)
        t_rem = row.t_flight_remaining_s if row is not None else float(sim.t_remaining_s)
        cells = [mv] + [65535] * 9
        t_eod_int = int(min(max(t_eod, 0), 2**31 - 1)) if math.isfinite(t_eod) else 0
        mav.battery_status_send(0, 0, 1, 32767, cells, ca, -1, -1, rem, t_eod_int, 1)
        p, vel = sim.position_m, sim.velocity_m_s
        lon, lat = self.frame.to_lonlat(p[0], p[1])
        mav.global_position_int_send(ms, round(float(lat) * 1e7),
                                     round(float(lon) * 1e7), round(p[2] * 1000),
                                     round(p[2] * 1000), _cm(vel[1]), _cm(vel[0]),
                                     _cm(-vel[2]), 65535)
        rpm = sim.rotor_speeds_rad_s * 60.0 / (2 * math.pi)
        cur = sim.motor_currents_a()
        n = len(rpm)
        for base, send in ((0, mav.esc_telemetry_1_to_4_send), (4, mav.esc_telemetry_5_to_8_send)):
            if base >= n:
                break
            k = range(base, min(base + 4, n))
            pad = 4 - len(k)
            send([0] * 4, [int(mv / 10)] * len(k) + [0] * pad,
                 [int(min(max(cur[j] * 100, 0), 65535)) for j in k] + [0] * pad,
                 [0] * 4, [int(min(max(rpm[j], 0), 65535)) for j in k] + [0] * pad, [0] * 4)
        for name, value in (("T_EOD", t_eod), ("T_REM", t_rem)):
            if math.isfinite(value):
                mav.named_value_float_send(ms, name.encode(), float(value))
        if degrading and row is not None and math.isfinite(row.t_rul_s):
            mav.named_value_float_send(ms, b"MOT_RUL", float(max(row.t_rul_s, 0.0)))
        self._send_events()

    def _send_events(self) -> None:
        events = self.flight.sim.events
        for t, text in events[self._events_sent:]:
            self.statustext(f"{t:.2f} s {text}", P.MAV_SEVERITY_WARNING)
        self._events_sent = len(events)

    # ---- receiving ----
    def _recv(self, timeout: float):
        try:
            msg = self.conn.recv_msg()
        except Exception:
            self.ignored += 1
            return None
        if msg is None:
            self.conn.select(min(max(timeout, 0.0), 0.2))
        return msg

    def wait_for_bridge(self) -> None:
        """Send heartbeats until a bridge (an onboard controller) answers with its own."""
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            self._tick()
            msg = self._recv(0.2)
            if msg is None or msg.get_type() != "HEARTBEAT":
                continue
            if int(msg.type) == P.MAV_TYPE["ONBOARD_CONTROLLER"]:
                self.bridge = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
                return
        raise UascmaError(f"no bridge (an onboard controller's heartbeat) on the link within "
                          f"{self.timeout_s:g} s")

    def _tick(self) -> None:
        now = time.monotonic()
        if now - self._last_heartbeat >= 0.5:
            self._last_heartbeat = now
            self.heartbeat()

    def _site_at(self, msg):
        """The landing site a positioned ``COMMAND_INT`` ``NAV_LAND`` points at: the executive's
        usable site nearest to it, if the point is within that site's radius; else None."""
        if int(msg.frame) not in (P.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                  P.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            return None
        sites = self.flight.executive.landing.sites
        if not sites:
            return None
        x, y = self.frame.to_local(int(msg.y) * 1e-7, int(msg.x) * 1e-7)
        d = np.hypot(np.array([s.x_m for s in sites]) - float(x),
                     np.array([s.y_m for s in sites]) - float(y))
        k = int(np.argmin(d))
        return sites[k] if d[k] <= sites[k].radius_m else None

    def _act(self, action: str, site=None):
        """The executive's decision of this second: ``action``; a LandASAP at ``site`` chooses
        among that site only (planned around the buildings as the executive's own)."""
        ex = self.flight.executive
        if site is None:
            return ex.act(self.flight.sim, ACTION_INDEX[action])
        landing = ex.landing
        ex.landing = dataclasses.replace(landing, sites=[site])
        try:
            return ex.act(self.flight.sim, ACTION_INDEX[action])
        finally:
            ex.landing = landing

    def _command(self, msg, t_s: float) -> None:
        """Answer a ``COMMAND_LONG`` or ``COMMAND_INT`` addressed to this vehicle: a
        ``COMMAND_INT`` ``NAV_LAND`` lands at the site it points at (refused when it points at
        no usable site); other ``COMMAND_INT`` commands (a reposition) are not supported."""
        from uascma.model.states import ACTIONS

        sysid = self.conn.mav.srcSystem
        if int(msg.target_system) not in (0, sysid) or int(msg.target_component) not in (0, 1):
            return
        cmd = int(msg.command)
        positioned = msg.get_type() == "COMMAND_INT"
        action = P.COMMAND_ACTION.get(cmd)
        if positioned and cmd != P.MAV_CMD_NAV_LAND:
            action = None
        key = (cmd, positioned)
        ex = self.flight.executive
        site = self._site_at(msg) if positioned and action is not None else None
        if action is None:
            result = P.MAV_RESULT_UNSUPPORTED
        elif key in self._acted:
            result = self._acted[key]  # a resend of a command carried out: the same answer
        elif ex.pending is None:
            result = P.MAV_RESULT_DENIED  # this second's decision is taken already
        elif positioned and site is None:
            result = P.MAV_RESULT_DENIED
            self.statustext("NAV_LAND: no landing site at that position",
                            P.MAV_SEVERITY_WARNING)
        else:
            d = self._act(action, site)
            result = P.MAV_RESULT_ACCEPTED if d.executed == action else P.MAV_RESULT_DENIED
            self._acted[key] = result
            self.commands.append((t_s, action, P.MAV_RESULT[result]))
            if d.note:
                self.statustext(f"{action}: {d.note}"[:50], P.MAV_SEVERITY_WARNING)
            assert d.executed in ACTIONS
        self.conn.mav.command_ack_send(cmd, result, 0, 0, msg.get_srcSystem(),
                                       msg.get_srcComponent())

    def step(self, t_s: float) -> None:
        """The lock-step handshake of the second ``t_s`` (see the module docstring)."""
        ts1 = round(t_s * 1e9)
        self._acted = {}
        self.conn.mav.timesync_send(0, ts1)
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            msg = self._recv(0.2)
            if msg is None:
                continue
            kind = msg.get_type()
            src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
            if kind in ("COMMAND_LONG", "COMMAND_INT"):
                self._command(msg, t_s)
            elif kind == "TIMESYNC" and src == self.bridge and int(msg.tc1) != 0 \
                    and int(msg.ts1) == ts1:
                break
        else:
            raise UascmaError(f"the bridge did not answer the step at t = {t_s:g} s within "
                              f"{self.timeout_s:g} s (the simulated vehicle runs in lock-step: "
                              "uascma serve --lockstep)")
        ex = self.flight.executive
        if ex.pending is not None:
            ex.act(self.flight.sim, ACTION_INDEX["NoOp"])

    def fly(self):
        """Fly the flight in lock-step with the bridge; returns the finished record."""
        self.wait_for_bridge()
        self.statustext(P.LOCKSTEP_TEXT)  # what a replay of a recording of this flight reads
        flight = self.flight
        ex = flight.executive
        steps = flight.sim.steps()
        while True:
            try:
                next(steps)
            except StopIteration as stop:
                rec = stop.value
                break
            if ex.pending is not None:
                self.publish_second(ex.pending.t_s)
                self.step(ex.pending.t_s)
        flight.finish(rec)
        self._send_events()
        self.statustext(f"flight over: {rec.exit_status.value} at {rec.flight_time_s:.2f} s")
        for _ in range(3):
            self.heartbeat(armed=False, status=P.MAV_STATE_STANDBY)
        return rec


def _cm(v: float) -> int:
    return int(np.clip(round(float(v) * 100), -32768, 32767))


def fly_vehicle(connection: str, flight, *, timeout_s: float = 60.0, say=print) -> Any:
    """Open ``connection`` (system 1, component 1) and fly ``flight`` over it (lock-step);
    returns ``(record, vehicle)``."""
    conn = connect(connection, system_id=1, component_id=P.MAV_COMP_ID_AUTOPILOT1)
    try:
        v = MavlinkVehicle(conn, flight, timeout_s=timeout_s, say=say)
        rec = v.fly()
    finally:
        conn.close()
    return rec, v


__all__ = ["MavlinkVehicle", "bound_address", "connect", "fly_vehicle", "mavutil",
           "vehicle_type_name"]
