"""What the bridge and the simulated vehicle say to each other in MAVLink, as plain numbers.

No pymavlink here (the numbers are MAVLink's, from its common and ardupilotmega message sets), so
the parsing, mapping and checking code imports without it and the command line stays fast.

**Actions to commands** (:data:`ACTION_COMMANDS`): each CMA action is one or more standard
``COMMAND_LONG`` commands tried in order until one is accepted:

- NoOp: nothing (the mission goes on);
- LandPract: ``MAV_CMD_DO_LAND_START`` (switch the mission to its landing sequence: the landing
  plan uploaded with the delivery);
- LandASAP: ``MAV_CMD_NAV_LAND`` with latitude and longitude NaN (land at the nearest safe site
  the vehicle knows; ArduPilot and PX4 land where they are);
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
MAV_CMD_DO_LAND_START = 189
MAV_CMD_DO_FLIGHTTERMINATION = 185
MAV_CMD_DO_PARACHUTE = 208
PARACHUTE_RELEASE = 2
COMMAND_NAMES = {MAV_CMD_NAV_LAND: "MAV_CMD_NAV_LAND",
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
#: the action a command carries out (the simulated vehicle's and the replay's reading)
COMMAND_ACTION = {cmd: action for action, cmds in ACTION_COMMANDS.items() for cmd, _ in cmds}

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


__all__ = ["ACTION_COMMANDS", "COMMAND_ACTION", "COMMAND_NAMES", "LOCKSTEP_TEXT", "MAV_RESULT",
           "MAV_TYPE", "NAMED_VALUES", "autopilot_family", "flight_status", "mode_name"]
