"""What the bridge and the simulated vehicle say to each other in MAVLink, as plain numbers.

No pymavlink here (the numbers are MAVLink's, from its common and ardupilotmega message sets), so
the parsing, mapping and checking code imports without it and the command line stays fast.

**Actions to commands** (:data:`ACTION_COMMANDS`, :class:`Command`): each CMA action is one or
more standard commands (``COMMAND_LONG``, or ``COMMAND_INT`` for a position) tried in order
until one is accepted:

- NoOp: nothing (the mission goes on);
- LandPract: ``MAV_CMD_DO_LAND_START`` (switch the mission to its landing sequence: the landing
  plan uploaded with the delivery);
- LandASAP: at the landing site the bridge chose (:mod:`uascma.mavlink.landing`),
  :func:`land_at_site_commands`: ``MAV_CMD_NAV_LAND`` as ``COMMAND_INT`` in
  ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` with the site's latitude and longitude (degE7), else
  ``MAV_CMD_DO_REPOSITION`` to the site (the bridge sends the land-in-place ``NAV_LAND`` once the
  vehicle is over the pad), else the land-in-place command; without a site within reach only
  the land-in-place command: ``MAV_CMD_NAV_LAND`` (``COMMAND_LONG``) with latitude and
  longitude NaN (ArduPilot and PX4 land where they are; the simulator at the nearest safe site
  it knows);
- Terminate: ``MAV_CMD_DO_FLIGHTTERMINATION`` (param1 = 1), then, if that is refused,
  ``MAV_CMD_DO_PARACHUTE`` with ``PARACHUTE_RELEASE``.

**Flight status from the vehicle** (:func:`flight_status`): the mode in the heartbeat
(per autopilot: :data:`LAND_MODES`, :data:`MISSION_MODES`) and the accepted landing commands.

**The prognosis values** that MAVLink has no message for travel as ``NAMED_VALUE_FLOAT``
(:data:`NAMED_VALUES`): ``T_EOD`` (predicted time to end of discharge, s), ``T_REM`` (time left
on the plan being flown, s), ``MOT_RUL`` (remaining useful life of a degrading motor, s; sent
only while one is degrading). ``BATTERY_STATUS.time_remaining`` stands in for ``T_EOD`` when it
is absent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# ---- message-set numbers (MAVLink common / ardupilotmega) ----------------------------------
MAV_TYPE = {"GENERIC": 0, "FIXED_WING": 1, "QUADROTOR": 2, "GCS": 6, "HEXAROTOR": 13,
            "OCTOROTOR": 14, "ONBOARD_CONTROLLER": 18}
MAV_TYPE_NAME = {v: k for k, v in MAV_TYPE.items()}
MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5
MAV_STATE_EMERGENCY = 6
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_ONBOARD_COMPUTER = 191
MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS = 0x8000
MAV_SYS_STATUS_SENSOR_BATTERY = 0x2000000
MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6

MAV_CMD_NAV_LAND = 21
MAV_CMD_DO_REPOSITION = 192
MAV_CMD_DO_LAND_START = 189
MAV_CMD_DO_FLIGHTTERMINATION = 185
MAV_CMD_DO_PARACHUTE = 208
PARACHUTE_RELEASE = 2
COMMAND_NAMES = {MAV_CMD_NAV_LAND: "MAV_CMD_NAV_LAND",
                 MAV_CMD_DO_REPOSITION: "MAV_CMD_DO_REPOSITION",
                 MAV_CMD_DO_LAND_START: "MAV_CMD_DO_LAND_START",
                 MAV_CMD_DO_FLIGHTTERMINATION: "MAV_CMD_DO_FLIGHTTERMINATION",
                 MAV_CMD_DO_PARACHUTE: "MAV_CMD_DO_PARACHUTE"}

MAV_RESULT = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
              4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_IN_PROGRESS = 5

#: ``(command, params 1-7)`` tried in order for each action (see the module docstring)
ACTION_COMMANDS: dict[str, tuple[tuple[int, tuple[float, ...]], ...]] = {
    "NoOp": (),
    "LandPract": ((MAV_CMD_DO_LAND_START, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),),
    "LandASAP": ((MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, 0.0)),),
    "Terminate": ((MAV_CMD_DO_FLIGHTTERMINATION, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
                  (MAV_CMD_DO_PARACHUTE, (float(PARACHUTE_RELEASE), 0.0, 0.0, 0.0, 0.0, 0.0,
                                          0.0))),
}
#: the action a command carries out (the simulated vehicle's and the replay's reading); a
#: reposition is the first half of a LandASAP at a site (:func:`land_at_site_commands`)
COMMAND_ACTION = {cmd: action for action, cmds in ACTION_COMMANDS.items() for cmd, _ in cmds}
COMMAND_ACTION[MAV_CMD_DO_REPOSITION] = "LandASAP"

# ---- LandASAP at a site: COMMAND_INT ----------------------------------------------------------
#: ``COMMAND_INT``'s frame for a position: latitude and longitude in ``x``, ``y`` (degE7), the
#: altitude ``z`` in metres above the home position (the ``_INT`` variant, 6, is deprecated in
#: current MAVLink; its meaning in ``COMMAND_INT`` is the same)
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
#: ``MAV_CMD_DO_REPOSITION`` param2: switch to the mode that flies to the position (ArduPilot
#: GUIDED, PX4 Hold)
MAV_DO_REPOSITION_FLAGS_CHANGE_MODE = 1


@dataclass(frozen=True)
class Command:
    """One command as sent: ``COMMAND_LONG`` (``frame`` None; ``params`` are param1-7) or
    ``COMMAND_INT`` in ``frame`` (``params`` param1-4, ``x`` and ``y`` degE7, ``z`` m)."""

    command: int
    params: tuple[float, ...]
    frame: int | None = None
    x: int = 0
    y: int = 0
    z: float = 0.0

    @property
    def name(self) -> str:
        """The command's MAVLink name."""
        return COMMAND_NAMES[self.command]

    @property
    def message(self) -> str:
        """``COMMAND_LONG`` or ``COMMAND_INT``."""
        return "COMMAND_LONG" if self.frame is None else "COMMAND_INT"


def action_commands(action: str) -> tuple[Command, ...]:
    """The ``COMMAND_LONG`` commands of :data:`ACTION_COMMANDS` for ``action``."""
    return tuple(Command(c, p) for c, p in ACTION_COMMANDS[action])


def deg_e7(deg: float) -> int:
    """Degrees as MAVLink's integer degE7 (the nearest integer of 1e7 x degrees: 1.1 cm of
    latitude)."""
    return round(float(deg) * 1e7)


#: LandASAP's last resort: land where the vehicle is
LAND_IN_PLACE = Command(MAV_CMD_NAV_LAND, ACTION_COMMANDS["LandASAP"][0][1])


def land_at_site_commands(lat_deg: float, lon_deg: float, site_altitude_m: float,
                          cruise_altitude_m: float) -> tuple[Command, ...]:
    """LandASAP at the site (``lat_deg``, ``lon_deg``; pad ``site_altitude_m`` above the home
    level), tried in order: ``MAV_CMD_NAV_LAND`` as ``COMMAND_INT`` (param4 yaw NaN: the
    vehicle's own; ``z`` the pad's altitude), then ``MAV_CMD_DO_REPOSITION`` to the site at
    ``cruise_altitude_m`` (param1 -1: the default speed; param2 change mode; yaw NaN), then
    :data:`LAND_IN_PLACE` (``COMMAND_LONG``)."""
    x, y = deg_e7(lat_deg), deg_e7(lon_deg)
    frame = MAV_FRAME_GLOBAL_RELATIVE_ALT
    return (Command(MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, math.nan), frame, x, y,
                    float(site_altitude_m)),
            Command(MAV_CMD_DO_REPOSITION, (-1.0, float(MAV_DO_REPOSITION_FLAGS_CHANGE_MODE),
                                            0.0, math.nan), frame, x, y,
                    float(cruise_altitude_m)),
            LAND_IN_PLACE)

# ---- flight modes -----------------------------------------------------------------------------
#: ArduCopter's custom modes the bridge reads (``mode_name`` shows the rest by number)
ARDUCOPTER_MODES = {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER",
                    6: "RTL", 9: "LAND", 16: "POSHOLD", 17: "BRAKE", 21: "SMART_RTL"}
ARDUCOPTER_AUTO = 3
ARDUCOPTER_LAND = 9
#: PX4's custom mode: main mode in bits 16-23, sub mode (of AUTO) in bits 24-31
PX4_MAIN_AUTO = 4
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                8: "FOLLOW_TARGET", 9: "PRECLAND"}

#: modes in which the vehicle is landing where it is or at a site of its choice: ELASAP
LAND_MODES = {"ardupilot": frozenset({"LAND"}),
              "px4": frozenset({"AUTO.LAND", "AUTO.PRECLAND"})}
#: modes flying a planned return to a landing site: ELPract
RETURN_MODES = {"ardupilot": frozenset({"RTL", "SMART_RTL"}),
                "px4": frozenset({"AUTO.RTL"})}
#: the mission mode: N, or ELPract once the mission's landing sequence was accepted
MISSION_MODES = {"ardupilot": frozenset({"AUTO"}), "px4": frozenset({"AUTO.MISSION"})}

#: the STATUSTEXT with which the simulated vehicle announces lock-step (a log holding it is
#: replayed at its TIMESYNC step markers)
LOCKSTEP_TEXT = "lock-step: TIMESYNC ts1 is the simulated time"

#: NAMED_VALUE_FLOAT names of the prognosis (see the module docstring)
NAMED_VALUES = ("T_EOD", "T_REM", "MOT_RUL")


def autopilot_family(autopilot: int) -> str:
    """``ardupilot``, ``px4`` or ``generic`` for a heartbeat's ``autopilot`` field (a generic
    autopilot is read with ArduPilot's mode numbers)."""
    if autopilot == MAV_AUTOPILOT_PX4:
        return "px4"
    return "ardupilot" if autopilot in (MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_GENERIC) \
        else "generic"


def mode_name(family: str, custom_mode: int) -> str:
    """The flight mode's name for an autopilot family and a heartbeat's ``custom_mode``."""
    if family == "px4":
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        if main == PX4_MAIN_AUTO:
            return "AUTO." + PX4_AUTO_SUB.get(sub, str(sub))
        return {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD",
                7: "STABILIZED"}.get(main, f"MODE{main}")
    return ARDUCOPTER_MODES.get(custom_mode, f"MODE{custom_mode}")


def flight_status(family: str, mode: str, landing_accepted: str | None) -> str:
    """FS (N, ELPract, ELASAP) from the mode and the last landing command the vehicle accepted
    (``"LandPract"``, ``"LandASAP"`` or None).

    A land mode is ELASAP; a return mode ELPract; the mission mode N until its landing sequence
    was accepted (ELPract); an accepted LandASAP is ELASAP until the mode says otherwise. Any
    other mode is read as the last accepted landing, else N.
    """
    fam = family if family in LAND_MODES else "ardupilot"
    if mode in LAND_MODES[fam]:
        return "ELASAP"
    if mode in RETURN_MODES[fam]:
        return "ELPract"
    if landing_accepted == "LandASAP":
        return "ELASAP"
    if landing_accepted == "LandPract":
        return "ELPract"
    return "N"


__all__ = ["ACTION_COMMANDS", "COMMAND_ACTION", "COMMAND_NAMES", "LAND_IN_PLACE", "LOCKSTEP_TEXT",
           "MAV_RESULT", "MAV_TYPE", "NAMED_VALUES", "Command", "action_commands",
           "autopilot_family", "deg_e7", "flight_status", "land_at_site_commands", "mode_name"]
