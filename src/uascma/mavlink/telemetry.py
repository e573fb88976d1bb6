"""The vehicle's telemetry as the bridge holds it, and the CMA observation built from it.

:class:`Telemetry` takes decoded MAVLink messages (pymavlink's objects, read by duck typing: a
``get_type()``, ``get_srcSystem()``, ``get_srcComponent()`` and the message's fields) one by one
in :meth:`Telemetry.handle`. A message it cannot use is *dropped and counted* by reason in
:attr:`Telemetry.dropped`, never raised:

- ``malformed``: a frame pymavlink could not decode (``BAD_DATA``: bad CRC, truncated, garbage),
  or one whose fields are not what the message defines;
- ``foreign``: vehicle telemetry from a system other than the configured vehicle (a wrong or
  spoofed system id);
- ``out_of_range``: a value outside what the field can physically mean (NaN, a negative time,
  a latitude beyond 90 degrees, a battery above 100 %).

Messages of other types (parameters, a ground station's heartbeat, ...) are ignored and counted
in :attr:`Telemetry.ignored`.

:meth:`Telemetry.row` builds the CMA's view of the latest second (an
:class:`uascma.cma.abstraction.AbstractionRow`): FS from the mode and the accepted landing
commands (:func:`uascma.mavlink.protocol.flight_status`); MH ``JF`` when the autopilot flags its
motor outputs unhealthy (``SYS_STATUS``), ``SF`` while a motor's remaining life is reported
(``MOT_RUL``), else ``NF``; MM = 1 - T_REM / t_RUL (:func:`uascma.hifi.vehicle.motor.motor_margin`,
-inf for a failed motor); BH from the configuration (the policy is made for it); RM = 1 - T_REM /
T_EOD (:func:`uascma.hifi.vehicle.battery.reachability_margin`). The row's state is this
abstract state and its observation the state's reading at full accuracy
(``observation_matrix(1)``): the bridge sees what the telemetry says. When the telemetry is
older than the gap limit, or the prognosis values are missing (each value counts only as long as
it is not older than the gap limit either), :meth:`Telemetry.row` returns
None and says why (:attr:`Telemetry.gap_reason`): the executive then takes the second as one
without an observation (:class:`uascma.mavlink.bridge.BridgeExecutive`).
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from uascma.mavlink import protocol as P

#: message types the bridge reads (every other type is ignored)
TELEMETRY_TYPES = frozenset({"HEARTBEAT", "SYS_STATUS", "BATTERY_STATUS", "GLOBAL_POSITION_INT",
                             "NAMED_VALUE_FLOAT", "STATUSTEXT", "ESC_TELEMETRY_1_TO_4",
                             "ESC_TELEMETRY_5_TO_8", "COMMAND_ACK", "TIMESYNC"})
#: drop reasons of :attr:`Telemetry.dropped`
DROP_REASONS = ("malformed", "foreign", "out_of_range")


def _finite(*values: float) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


@dataclass
class VehicleIdentity:
    """The vehicle the bridge is configured for: system id and MAV_TYPE name."""

    system_id: int = 1
    vehicle_type: str = "HEXAROTOR"


@dataclass
class Telemetry:
    """The latest telemetry of the configured vehicle (see the module docstring).

    ``battery_health``: G, M or P (BH of the abstract state); ``gap_s``: telemetry older than this
    (s, on the ``now`` clock passed to :meth:`row`) is a gap.
    """

    identity: VehicleIdentity = field(default_factory=VehicleIdentity)
    battery_health: str = "G"
    gap_s: float = 3.0
    dropped: Counter = field(default_factory=Counter)
    ignored: int = 0
    accepted: int = 0
    family: str = "ardupilot"
    mode: str = ""
    armed: bool = False
    was_armed: bool = False
    vehicle_seen: bool = False
    vehicle_type: int | None = None
    motors_failed: bool = False
    landing_accepted: str | None = None
    values: dict[str, float] = field(default_factory=dict)
    received_at: dict[str, float] = field(default_factory=dict)
    battery: dict[str, float] = field(default_factory=dict)
    position: dict[str, float] = field(default_factory=dict)
    esc_rpm: dict[int, float] = field(default_factory=dict)
    texts: list[str] = field(default_factory=list)
    lockstep_announced: bool = False
    last_rx: float | None = None
    gap_reason: str = ""

    # ---- intake ----
    def drop(self, reason: str) -> None:
        """Count one dropped message under ``reason`` (one of :data:`DROP_REASONS`)."""
        self.dropped[reason] += 1

    @property
    def dropped_total(self) -> int:
        """Every message dropped so far."""
        return sum(self.dropped.values())

    def handle(self, msg: Any, now: float) -> str | None:
        """Take one decoded message received at ``now`` (s). Returns its type when it was used,
        None when it was dropped or ignored. Never raises for a bad message."""
        try:
            kind = msg.get_type()
        except Exception:
            self.drop("malformed")
            return None
        if kind == "BAD_DATA" or not isinstance(kind, str):
            self.drop("malformed")
            return None
        if kind not in TELEMETRY_TYPES:
            self.ignored += 1
            return None
        try:
            src = int(msg.get_srcSystem())
            comp = int(msg.get_srcComponent())
            used = self._take(kind, msg, src, comp, now)
        except (AttributeError, TypeError, ValueError, OverflowError, UnicodeError):
            self.drop("malformed")
            return None
        if used is None:
            return None
        self.accepted += 1
        return used

    def _from_vehicle(self, src: int) -> bool:
        if src == self.identity.system_id:
            return True
        self.drop("foreign")
        return False

    def _take(self, kind: str, m: Any, src: int, comp: int, now: float) -> str | None:
        if kind == "HEARTBEAT":
            if int(m.type) in (P.MAV_TYPE["GCS"], P.MAV_TYPE["ONBOARD_CONTROLLER"]) or \
                    int(m.autopilot) == P.MAV_AUTOPILOT_INVALID:
                self.ignored += 1  # a ground station or companion: not the vehicle
                return None
            if not self._from_vehicle(src):
                return None
            self.vehicle_seen = True
            self.vehicle_type = int(m.type)
            self.family = P.autopilot_family(int(m.autopilot))
            self.mode = P.mode_name(self.family, int(m.custom_mode))
            self.armed = bool(int(m.base_mode) & P.MAV_MODE_FLAG_SAFETY_ARMED)
            self.was_armed = self.was_armed or self.armed
        elif kind == "SYS_STATUS":
            if not self._from_vehicle(src):
                return None
            v, i, rem = int(m.voltage_battery), int(m.current_battery), int(m.battery_remaining)
            if not (-1 <= rem <= 100) or i < -1:
                self.drop("out_of_range")
                return None
            bit = P.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            present = int(m.onboard_control_sensors_present) & bit
            healthy = int(m.onboard_control_sensors_health) & bit
            self.motors_failed = bool(present and not healthy)
            if v != 65535:
                self.battery["voltage_v"] = v / 1000.0
            if i != -1:
                self.battery["current_a"] = i / 100.0
            if rem != -1:
                self.battery["remaining_pct"] = float(rem)
        elif kind == "BATTERY_STATUS":
            if not self._from_vehicle(src):
                return None
            rem, t_rem, i = int(m.battery_remaining), int(m.time_remaining), int(m.current_battery)
            cells = [int(c) for c in m.voltages]
            if not (-1 <= rem <= 100) or t_rem < 0 or i < -1 or any(
                    c != 65535 and c > 60000 for c in cells):
                self.drop("out_of_range")
                return None
            if t_rem > 0:
                self.battery["time_remaining_s"] = float(t_rem)
                self.received_at["time_remaining_s"] = now
            if i != -1:
                self.battery["current_a"] = i / 100.0
            known = [c for c in cells if c != 65535]
            if known:
                self.battery["voltage_v"] = sum(known) / 1000.0
            if rem != -1:
                self.battery["remaining_pct"] = float(rem)
        elif kind == "GLOBAL_POSITION_INT":
            if not self._from_vehicle(src):
                return None
            lat, lon = int(m.lat), int(m.lon)
            if abs(lat) > 900_000_000 or abs(lon) > 1_800_000_000:
                self.drop("out_of_range")
                return None
            self.position = {"lat_deg": lat * 1e-7, "lon_deg": lon * 1e-7,
                             "alt_m": int(m.alt) / 1000.0,
                             "relative_alt_m": int(m.relative_alt) / 1000.0,
                             "vn_m_s": int(m.vx) / 100.0, "ve_m_s": int(m.vy) / 100.0,
                             "vd_m_s": int(m.vz) / 100.0}
            self.received_at["position"] = now
        elif kind == "NAMED_VALUE_FLOAT":
            if not self._from_vehicle(src):
                return None
            name = m.name
            if isinstance(name, bytes):
                name = name.decode("ascii")
            name = str(name).rstrip("\x00")
            value = float(m.value)
            if name not in P.NAMED_VALUES:
                self.ignored += 1
                return None
            if not _finite(value) or not 0.0 <= value <= 1e7:
                self.drop("out_of_range")
                return None
            self.values[name] = value
            self.received_at[name] = now
        elif kind == "STATUSTEXT":
            if not self._from_vehicle(src):
                return None
            text = m.text
            if isinstance(text, bytes):
                text = text.decode("utf-8", errors="replace")
            text = str(text).rstrip("\x00")
            if not text.isprintable():
                self.drop("malformed")
                return None
            self.texts.append(text)
            del self.texts[:-50]
            self.lockstep_announced = self.lockstep_announced or text == P.LOCKSTEP_TEXT
        elif kind in ("ESC_TELEMETRY_1_TO_4", "ESC_TELEMETRY_5_TO_8"):
            if not self._from_vehicle(src):
                return None
            base = 0 if kind.endswith("1_TO_4") else 4
            for k, rpm in enumerate(m.rpm):
                self.esc_rpm[base + k + 1] = float(rpm)
        elif kind in ("COMMAND_ACK", "TIMESYNC"):
            if kind == "TIMESYNC" and src != self.identity.system_id:
                self.ignored += 1  # a station's own time synchronisation
                return None
            if not self._from_vehicle(src):
                return None
            if kind == "COMMAND_ACK":
                if int(m.result) not in P.MAV_RESULT:
                    self.drop("out_of_range")
                    return None
                self.note_ack(int(m.command), int(m.result))
            elif int(m.ts1) < 0:
                self.drop("out_of_range")
                return None
        self.last_rx = now
        return kind

    def note_ack(self, command: int, result: int) -> None:
        """An acknowledgement from the vehicle: an accepted landing command changes FS."""
        action = P.COMMAND_ACTION.get(command)
        if result == P.MAV_RESULT_ACCEPTED and action in ("LandPract", "LandASAP"):
            self.landing_accepted = action

    # ---- the CMA's view ----
    def flight_status(self) -> str:
        """FS now (:func:`uascma.mavlink.protocol.flight_status`)."""
        return P.flight_status(self.family, self.mode, self.landing_accepted)

    def fresh(self, name: str, now: float) -> bool:
        """Whether the value ``name`` (a prognosis value, ``time_remaining_s`` or ``position``)
        arrived at most the gap limit before ``now``: an older one counts as missing."""
        at = self.received_at.get(name)
        return at is not None and now - at <= self.gap_s

    def value(self, name: str, now: float) -> float | None:
        """The prognosis value ``name`` if it is fresh, else None."""
        return self.values[name] if self.fresh(name, now) else None

    def t_eod_s(self, now: float) -> float | None:
        """T_EOD, else the battery's own time remaining, else None (fresh values only)."""
        if self.fresh("T_EOD", now):
            return self.values["T_EOD"]
        if self.fresh("time_remaining_s", now):
            return self.battery["time_remaining_s"]
        return None

    def row(self, t_s: float, now: float):
        """The :class:`uascma.cma.abstraction.AbstractionRow` of the second ``t_s`` from the
        telemetry held at ``now``; None (and :attr:`gap_reason`) for a gap."""
        from uascma.cma.abstraction import AbstractionRow, abstract_state
        from uascma.hifi.vehicle.battery import reachability_margin
        from uascma.hifi.vehicle.motor import motor_margin

        self.gap_reason = ""
        if self.last_rx is None or not self.vehicle_seen:
            self.gap_reason = "no telemetry from the vehicle yet"
            return None
        age = now - self.last_rx
        if age > self.gap_s:
            self.gap_reason = f"no telemetry for {age:.1f} s (limit {self.gap_s:g} s)"
            return None
        t_eod, t_rem = self.t_eod_s(now), self.value("T_REM", now)
        if t_eod is None or t_rem is None:
            self.gap_reason = "no " + " and no ".join(
                n for n, v in (("T_EOD or battery time remaining", t_eod), ("T_REM", t_rem))
                if v is None)
            return None
        fs = self.flight_status()
        t_rul = self.value("MOT_RUL", now)  # sent while a motor degrades
        if self.motors_failed:
            mh, t_rul = "JF", 0.0
        elif t_rul is not None:
            mh = "SF"
        else:
            mh, t_rul = "NF", math.nan
        mm = motor_margin(t_rem, t_rul) if mh != "NF" else math.nan
        rm = reachability_margin(t_rem, t_eod)
        state = abstract_state(fs, mh, mm, self.battery_health, rm)
        fs_s, mh_s, mm_s, bh_s, rm_s = state.split("|")
        return AbstractionRow(float(t_s), state, observation_of(state), fs_s, mh_s, mm_s, bh_s,
                              rm_s, float(mm), float(rm), float(t_rul), float(t_eod),
                              float(t_rem))


@functools.cache
def observation_of(state: str) -> str:
    """The observation a state shows at full accuracy (``observation_matrix(1)``'s reading)."""
    from uascma.model.pomdp import OBSERVATION_NAMES, observation_matrix
    from uascma.model.states import STATE_INDEX

    return OBSERVATION_NAMES[int(observation_matrix(1.0)[STATE_INDEX[state]].argmax())]


__all__ = ["DROP_REASONS", "TELEMETRY_TYPES", "Telemetry", "VehicleIdentity", "observation_of"]
