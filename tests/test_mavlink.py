"""The MAVLink bridge's parts (uascma.mavlink): the telemetry and the observation built from it,
flight status per autopilot, the commands with their acknowledgements, retries and refusals,
advisory mode, telemetry gaps, a fuzz of the message handling, the replay of a recorded log and
the command line's errors. The end-to-end flights over real sockets are in
tests/test_mavlink_e2e.py.

The links here are in memory on a fake clock (:class:`FakeLink`): frames encoded and decoded by
pymavlink, the bridge's own code in between, so that every test is exact and takes no real time.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from uascma.cli import main
from uascma.mavlink import protocol as P
from uascma.mavlink.bridge import (
    Bridge,
    BridgeSettings,
    DecisionLog,
    LinkCommander,
    make_executive,
    read_decision_log,
)
from uascma.mavlink.telemetry import Telemetry, VehicleIdentity, observation_of
from uascma.model.config import load_model_config
from uascma.model.pomdp import build_cma_pomdp
from uascma.model.states import ACTION_INDEX

DATA = Path(__file__).parent / "data"
TLOG = DATA / "mavlink-spall30.tlog"


# ---- an in-memory link on a fake clock ----------------------------------------------------------

class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def decoder() -> M.MAVLink:
    d = M.MAVLink(None)
    d.robust_parsing = True
    return d


class FakeLink:
    """What :class:`uascma.mavlink.bridge.Bridge` needs of a pymavlink connection: scripted
    incoming frames ``(t, bytes)`` delivered once the clock reaches ``t``; everything the bridge
    sends decoded into :attr:`sent`; ``answer(command_long) -> [frames]`` plays the vehicle."""

    def __init__(self, clock: Clock, script=(), answer=None) -> None:
        self.clock = clock
        self.incoming = sorted(script, key=lambda x: x[0])
        self.dec, self._sent_dec = decoder(), decoder()
        self.ready: list = []
        self.sent: list = []
        self.answer = answer
        self.mav = M.MAVLink(self, srcSystem=245, srcComponent=191)

    def write(self, buf) -> None:
        for m in self._sent_dec.parse_buffer(bytes(buf)) or []:
            self.sent.append(m)
            if m.get_type() in ("COMMAND_LONG", "COMMAND_INT") and self.answer is not None:
                for reply in self.answer(m):
                    self.incoming.insert(0, (self.clock.now, reply))

    def recv_msg(self):
        while not self.ready and self.incoming and self.incoming[0][0] <= self.clock.now:
            self.ready.extend(self.dec.parse_buffer(self.incoming.pop(0)[1]) or [])
        return self.ready.pop(0) if self.ready else None

    def select(self, timeout: float) -> None:
        self.clock.now += max(timeout, 1e-6)

    def commands(self) -> list[tuple[int, int]]:
        """``(command, confirmation)`` of every COMMAND_LONG sent."""
        return [(m.command, m.confirmation) for m in self.sent if m.get_type() == "COMMAND_LONG"]


VEHICLE = M.MAVLink(None, srcSystem=1, srcComponent=1)


def heartbeat(mode: int = P.ARDUCOPTER_AUTO, *, armed: bool = True, vtype: int = 13,
              autopilot: int = P.MAV_AUTOPILOT_ARDUPILOTMEGA, enc=VEHICLE) -> bytes:
    base = P.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (P.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return enc.heartbeat_encode(vtype, autopilot, base, mode, 4).pack(enc)


def named(name: str, value: float, enc=VEHICLE) -> bytes:
    return enc.named_value_float_encode(0, name.encode(), value).pack(enc)


def sys_status(*, jammed: bool = False, remaining: int = 80, enc=VEHICLE) -> bytes:
    bit = P.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    return enc.sys_status_encode(bit, bit, 0 if jammed else bit, 0, 15000, 1500, remaining,
                                 0, 0, 0, 0, 0, 0).pack(enc)


def second(*, t_eod: float = 300.0, t_rem: float = 100.0, rul: float | None = None,
           jammed: bool = False, mode: int = P.ARDUCOPTER_AUTO, enc=VEHICLE) -> bytes:
    """One second of the vehicle's telemetry (what uascma.mavlink.vehicle publishes)."""
    out = heartbeat(mode, enc=enc) + sys_status(jammed=jammed, enc=enc)
    out += named("T_EOD", t_eod, enc) + named("T_REM", t_rem, enc)
    if rul is not None:
        out += named("MOT_RUL", rul, enc)
    return out


def feed(tel: Telemetry, data: bytes, now: float = 0.0) -> list:
    msgs = decoder().parse_buffer(data) or []
    for m in msgs:
        tel.handle(m, now)
    return msgs


class Always:
    """A scripted policy: the same action every second."""

    uses_belief = uses_random_stream = uses_run_ids = False

    def __init__(self, action: str) -> None:
        self.a = ACTION_INDEX[action]
        self.name = f"always-{action}"

    def actions(self, states, beliefs, observations, map_states, **_):
        return np.full(len(states), self.a)

    def action(self, belief_or_state=None) -> int:
        return self.a

    def reset(self) -> None:
        pass


@pytest.fixture(scope="module")
def pomdp():
    return build_cma_pomdp(load_model_config(), p_obs=1.0, battery="G")


def bridge_on(link: FakeLink, pomdp, policy, **kw) -> Bridge:
    return Bridge(link, make_executive(policy, pomdp), BridgeSettings(**kw), DecisionLog(None),
                  say=lambda _t: None, clock=link.clock)


# ---- the telemetry and the observation ----------------------------------------------------------

def test_flight_status_per_autopilot():
    fs = P.flight_status
    assert fs("ardupilot", "AUTO", None) == "N"
    assert fs("ardupilot", "AUTO", "LandPract") == "ELPract"
    assert fs("ardupilot", "LAND", None) == "ELASAP"
    assert fs("ardupilot", "RTL", None) == "ELPract"
    assert fs("ardupilot", "AUTO", "LandASAP") == "ELASAP"
    px4 = {name: (P.PX4_MAIN_AUTO << 16) | (sub << 24) for sub, name in P.PX4_AUTO_SUB.items()}
    assert P.mode_name("px4", px4["MISSION"]) == "AUTO.MISSION"
    assert fs("px4", P.mode_name("px4", px4["MISSION"]), None) == "N"
    assert fs("px4", P.mode_name("px4", px4["LAND"]), None) == "ELASAP"
    assert fs("px4", P.mode_name("px4", px4["RTL"]), None) == "ELPract"
    assert P.autopilot_family(P.MAV_AUTOPILOT_PX4) == "px4"
    assert P.mode_name("ardupilot", 9) == "LAND" and P.mode_name("ardupilot", 99) == "MODE99"


@pytest.mark.parametrize(("kw", "state"), [
    ({}, "N|NF|MM1|G|RM1"),
    ({"t_rem": 350.0}, "N|NF|MM1|G|RM0"),
    ({"rul": 500.0}, "N|SF|MM1|G|RM1"),
    ({"rul": 50.0}, "N|SF|MM0|G|RM1"),
    ({"rul": 50.0, "jammed": True}, "N|JF|MM0|G|RM1"),
    ({"mode": P.ARDUCOPTER_LAND, "t_rem": 20.0}, "ELASAP|NF|MM1|G|RM1"),
])
def test_the_row_is_the_abstraction_of_the_telemetry(kw, state):
    tel = Telemetry(battery_health="G")
    feed(tel, second(**kw))
    row = tel.row(5.0, 0.0)
    assert row.state == state and row.observation == observation_of(state)
    assert row.t_s == 5.0 and row.BH == "G"
    t_rem = kw.get("t_rem", 100.0)
    assert row.reachability_margin == pytest.approx(1 - t_rem / 300.0, rel=1e-6)
    if "rul" in kw and not kw.get("jammed"):
        assert row.motor_margin == pytest.approx(1 - t_rem / kw["rul"], rel=1e-6)
    if kw.get("jammed"):
        assert row.motor_margin == -math.inf
    assert tel.dropped_total == 0


def test_accepted_landing_commands_set_the_flight_status():
    tel = Telemetry()
    feed(tel, second())
    ack = VEHICLE.command_ack_encode(P.MAV_CMD_DO_LAND_START, P.MAV_RESULT_DENIED).pack(VEHICLE)
    feed(tel, ack)
    assert tel.flight_status() == "N"  # refused: no change
    feed(tel, VEHICLE.command_ack_encode(P.MAV_CMD_DO_LAND_START, 0).pack(VEHICLE))
    assert tel.row(1.0, 0.0).state.startswith("ELPract|")


def test_battery_time_remaining_stands_in_for_t_eod():
    tel = Telemetry()
    bat = VEHICLE.battery_status_encode(0, 0, 1, 32767, [15000] + [65535] * 9, 1500, -1, -1,
                                        70, 250, 1).pack(VEHICLE)
    feed(tel, heartbeat() + sys_status() + bat + named("T_REM", 100.0))
    row = tel.row(1.0, 0.0)
    assert row.t_eod_s == 250.0 and row.state == "N|NF|MM1|G|RM1"
    assert tel.battery["voltage_v"] == 15.0 and tel.battery["remaining_pct"] == 70.0


def test_gaps_and_missing_prognosis_have_no_row():
    tel = Telemetry(gap_s=2.0)
    assert tel.row(1.0, 0.0) is None and "no telemetry" in tel.gap_reason
    feed(tel, heartbeat() + sys_status() + named("T_EOD", 300.0), now=10.0)
    assert tel.row(11.0, 11.0) is None and tel.gap_reason == "no T_REM"
    feed(tel, named("T_REM", 100.0), now=10.5)
    assert tel.row(12.0, 11.9) is not None
    assert tel.row(13.0, 12.6) is None and tel.gap_reason.startswith("no telemetry for 2.1 s")
    # a value that stopped coming is missing once it is older than the limit, even while the
    # rest of the telemetry still comes
    feed(tel, heartbeat() + named("T_REM", 100.0) + named("MOT_RUL", 40.0), now=12.4)
    assert tel.row(14.0, 12.5) is None and tel.gap_reason == "no T_EOD or battery time remaining"
    feed(tel, named("T_EOD", 300.0), now=13.0)
    assert tel.row(14.0, 13.0).MH == "SF"
    feed(tel, heartbeat() + named("T_REM", 100.0) + named("T_EOD", 300.0), now=15.0)
    assert tel.row(15.0, 15.0).MH == "NF"  # the motor's remaining life is no longer reported


# ---- the bridge: a live session on a fake clock -------------------------------------------------

def test_a_telemetry_gap_is_a_second_without_observation_not_a_crash(pomdp):
    clock = Clock()
    script = [(0.5 * k, second()) for k in range(7)]  # 0 - 3 s, then silence
    script.append((8.5, heartbeat(armed=False)))  # the vehicle disarms: the session ends
    link = FakeLink(clock, script)
    from uascma.policies import make_policy

    policy = make_policy("map-mdp", p_obs=1.0, battery="G", config=load_model_config())
    bridge = bridge_on(link, pomdp, policy, gap_s=2.0)
    summary = bridge.run()
    recs = bridge.log.records[:-1]
    assert [r["t_s"] for r in recs] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    seen = [r for r in recs if "gap" not in r["telemetry"]]
    gaps = [r for r in recs if "gap" in r["telemetry"]]
    assert [r["t_s"] for r in seen] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert all(r["telemetry"]["gap"].startswith("no telemetry for") for r in gaps)
    assert {r["observation"] for r in seen} == {"N|MM1|RM1"}
    # the belief is predicted through the gap; the nominal state stays the MAP state
    assert {r["map_state"] for r in recs} == {"N|NF|MM1|G|RM1"}
    assert {r["executed"] for r in recs} == {"NoOp"}
    assert summary["end"] == "vehicle disarmed" and summary["decisions"] == 8
    assert link.commands() == []


def _vehicle_answers(*results):
    """A vehicle that answers the n-th COMMAND_LONG with ``results[n]`` (None: silence)."""
    queue = list(results)

    def answer(m):
        r = queue.pop(0) if queue else None
        return [] if r is None else [VEHICLE.command_ack_encode(m.command, r).pack(VEHICLE)]
    return answer


def _armed_bridge(pomdp, action: str, answer, **kw) -> tuple[Bridge, FakeLink]:
    link = FakeLink(Clock(), answer=answer)
    bridge = bridge_on(link, pomdp, Always(action), arm_commands=True, ack_timeout_s=0.5,
                       retries=2, **kw)
    feed(bridge.telemetry, second(rul=50.0))  # N|SF|MM0: LandPract is available
    return bridge, link


def test_a_missing_acknowledgement_is_retried_then_executed_as_noop(pomdp):
    bridge, link = _armed_bridge(pomdp, "LandPract", _vehicle_answers(None, None, None))
    rec = bridge.decide(1.0, link.clock())
    assert link.commands() == [(P.MAV_CMD_DO_LAND_START, 0), (P.MAV_CMD_DO_LAND_START, 1),
                               (P.MAV_CMD_DO_LAND_START, 2)]
    assert rec["chosen"] == "LandPract" and rec["executed"] == "NoOp"
    assert "no acknowledgement after 3 attempt(s)" in rec["note"]
    assert rec["commands"] == [{"command": "MAV_CMD_DO_LAND_START", "attempts": 3,
                                "result": "no acknowledgement"}]


def test_a_refusal_is_noop_and_the_next_decision_asks_again(pomdp):
    bridge, link = _armed_bridge(pomdp, "LandPract",
                                 _vehicle_answers(P.MAV_RESULT_DENIED, P.MAV_RESULT_ACCEPTED))
    first = bridge.decide(1.0, link.clock())
    assert first["executed"] == "NoOp" and "DENIED after 1 attempt(s)" in first["note"]
    assert bridge.ex.last_executed == ACTION_INDEX["NoOp"]  # the belief is filtered with the NoOp
    feed(bridge.telemetry, second(rul=50.0))
    again = bridge.decide(2.0, link.clock())
    assert again["executed"] == "LandPract" and again["note"] == ""
    assert bridge.telemetry.flight_status() == "ELPract"  # the accepted landing plan


def test_a_temporary_rejection_is_retried(pomdp):
    bridge, link = _armed_bridge(pomdp, "LandASAP", _vehicle_answers(
        P.MAV_RESULT_TEMPORARILY_REJECTED, P.MAV_RESULT_ACCEPTED))
    rec = bridge.decide(1.0, link.clock())
    assert rec["executed"] == "LandASAP"
    assert rec["commands"] == [{"command": "MAV_CMD_NAV_LAND", "attempts": 2,
                                "result": "ACCEPTED"}]
    assert [c for c, _ in link.commands()] == [P.MAV_CMD_NAV_LAND] * 2


def test_terminate_falls_back_to_the_parachute_and_ends_the_decisions(pomdp):
    bridge, link = _armed_bridge(pomdp, "Terminate", _vehicle_answers(
        P.MAV_RESULT_UNSUPPORTED, P.MAV_RESULT_ACCEPTED))
    rec = bridge.decide(1.0, link.clock())
    assert rec["executed"] == "Terminate"
    assert [c["command"] for c in rec["commands"]] == ["MAV_CMD_DO_FLIGHTTERMINATION",
                                                       "MAV_CMD_DO_PARACHUTE"]
    sent = [m for m in link.sent if m.get_type() == "COMMAND_LONG"]
    assert sent[0].param1 == 1.0 and sent[1].param1 == float(P.PARACHUTE_RELEASE)
    assert bridge.ex.finished and bridge.decide(2.0, link.clock()) is None


def test_without_arm_commands_the_bridge_only_advises(pomdp):
    said: list[str] = []
    link = FakeLink(Clock(), answer=_vehicle_answers(P.MAV_RESULT_ACCEPTED))
    bridge = Bridge(link, make_executive(Always("LandPract"), pomdp), BridgeSettings(),
                    DecisionLog(None), say=said.append, clock=link.clock)
    feed(bridge.telemetry, second(rul=50.0))
    rec = bridge.decide(1.0, link.clock())
    assert link.commands() == []
    assert rec["chosen"] == "LandPract" and rec["executed"] == "NoOp"
    assert rec["note"] == "advisory only: would send MAV_CMD_DO_LAND_START"
    assert any("advisory: LandPract would send MAV_CMD_DO_LAND_START" in s for s in said)


def test_a_vehicle_of_another_system_or_type_is_refused(pomdp):
    from uascma.errors import UascmaError

    for frame, what in ((heartbeat(enc=M.MAVLink(None, srcSystem=7, srcComponent=1)),
                         "system 7, HEXAROTOR"), (heartbeat(vtype=2), "system 1, QUADROTOR")):
        link = FakeLink(Clock(), [(0.0, frame)])
        bridge = bridge_on(link, pomdp, Always("NoOp"))
        with pytest.raises(UascmaError, match=f"{what}; the bridge is configured for system 1, "
                                              "HEXAROTOR: refusing to start"):
            bridge.wait_for_vehicle()
    gcs = heartbeat(vtype=6, autopilot=P.MAV_AUTOPILOT_INVALID,
                    enc=M.MAVLink(None, srcSystem=255, srcComponent=190))
    link = FakeLink(Clock(), [(0.0, gcs), (0.1, heartbeat())])
    bridge_on(link, pomdp, Always("NoOp")).wait_for_vehicle()  # a ground station is not it


# ---- fuzz: random, truncated, out-of-range and foreign frames -----------------------------------

FOREIGN = M.MAVLink(None, srcSystem=66, srcComponent=1)


def _out_of_range() -> list[bytes]:
    e = M.MAVLink(None, srcSystem=1, srcComponent=1)
    return [
        e.named_value_float_encode(0, b"T_EOD", float("nan")).pack(e),
        e.named_value_float_encode(0, b"T_REM", -5.0).pack(e),
        e.named_value_float_encode(0, b"MOT_RUL", float("inf")).pack(e),
        e.sys_status_encode(0, 0, 0, 0, 15000, 1500, 120, 0, 0, 0, 0, 0, 0).pack(e),
        e.battery_status_encode(0, 0, 1, 0, [61000] + [65535] * 9, 100, -1, -1, 50, 10, 1
                                ).pack(e),
        e.battery_status_encode(0, 0, 1, 0, [15000] + [65535] * 9, 100, -1, -1, 50, -3, 1
                                ).pack(e),
        e.global_position_int_encode(0, 950_000_000, 0, 0, 0, 0, 0, 0, 0).pack(e),
        e.command_ack_encode(P.MAV_CMD_NAV_LAND, 77).pack(e),
    ]


def _foreign() -> list[bytes]:
    e = FOREIGN
    return [heartbeat(enc=e), sys_status(enc=e), named("T_EOD", 1.0, e), named("T_REM", 900.0, e),
            e.command_ack_encode(P.MAV_CMD_DO_LAND_START, 0).pack(e),
            e.statustext_encode(2, b"spoofed").pack(e)]


BAD = {"out_of_range": _out_of_range(), "foreign": _foreign()}
GOOD = second()

item = st.one_of(
    st.binary(min_size=1, max_size=300).map(lambda b: ("junk", b)),
    st.tuples(st.sampled_from(_out_of_range() + _foreign() + [GOOD]), st.integers(1, 60)).map(
        lambda fk: ("truncated", fk[0][:max(1, min(fk[1], len(fk[0]) - 1))])),
    st.sampled_from(BAD["out_of_range"]).map(lambda b: ("out_of_range", b)),
    st.sampled_from(BAD["foreign"]).map(lambda b: ("foreign", b)),
    st.tuples(st.sampled_from(BAD["out_of_range"]), st.integers(0, 200), st.integers(0, 255)).map(
        lambda t: ("flipped", t[0][:t[1] % len(t[0])] + bytes([t[2]])
                   + t[0][t[1] % len(t[0]) + 1:])),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(item, min_size=1, max_size=25))
def test_fuzz_bad_messages_are_counted_and_dropped(items):
    tel = Telemetry()
    feed(tel, GOOD)
    before = tel.row(1.0, 0.0)
    dec = decoder()
    decoded = 0
    expected: dict[bytes, str] = {b: k for k, frames in BAD.items() for b in frames}
    for _kind, data in items:
        for m in dec.parse_buffer(data) or []:
            decoded += 1
            counts = dict(tel.dropped)
            used = tel.handle(m, 0.0)
            raw = bytes(m.get_msgbuf()) if m.get_type() != "BAD_DATA" else None
            if m.get_type() == "BAD_DATA":
                assert used is None and tel.dropped["malformed"] == counts.get("malformed", 0) + 1
            elif raw in expected:  # a bad frame that arrived whole: dropped for its reason
                reason = expected[raw]
                assert used is None and tel.dropped[reason] == counts.get(reason, 0) + 1
    # every message decoded is used, ignored or dropped (and counted): none is lost
    assert tel.accepted + tel.ignored + tel.dropped_total == decoded + len(feed(Telemetry(), GOOD))
    # nothing dropped reached the state: the second built from it is unchanged
    if all(k in BAD for k, _ in items):
        assert tel.row(1.0, 0.0) == before


def test_every_whole_bad_frame_is_dropped_for_its_reason_and_changes_nothing():
    tel = Telemetry()
    feed(tel, GOOD)
    before, used = tel.row(1.0, 0.0), tel.accepted
    for frames in BAD.values():
        for f in frames:
            feed(tel, f)
    assert dict(tel.dropped) == {"out_of_range": len(BAD["out_of_range"]),
                                 "foreign": len(BAD["foreign"])}
    assert tel.accepted == used and tel.row(1.0, 0.0) == before


def test_fuzz_through_the_bridge_link_counts_parser_failures(pomdp):
    class Raising(FakeLink):
        def recv_msg(self):
            if self.incoming and self.incoming[0][1] == b"boom":
                self.incoming.pop(0)
                raise ValueError("a parser error")
            return super().recv_msg()

    # the frame start in the garbage swallows the next second (pymavlink reads its length
    # from it): that second is lost whole, counted as malformed, the one after gets through
    link = Raising(Clock(), [(0.0, b"boom"), (0.0, b"\xfd\x09garbage"), (0.0, GOOD),
                             (0.0, b"boom"), (0.0, GOOD)])
    bridge = bridge_on(link, pomdp, Always("NoOp"))
    for _ in range(30):
        bridge.receive(0.1)
    tel = bridge.telemetry
    assert tel.dropped["malformed"] >= 3 and set(tel.dropped) == {"malformed"}
    assert tel.row(1.0, link.clock()).state == "N|NF|MM1|G|RM1"


# ---- replay ----------------------------------------------------------------------------------

def test_replay_prints_and_writes_the_decision_sequence(tmp_path, capsys, monkeypatch,
                                                        uascma_cache):
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(uascma_cache))
    out = tmp_path / "replay.jsonl"
    assert main(["replay", str(TLOG), "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    decisions = [ln for ln in lines if ln.startswith("t=")]
    assert len(decisions) == 57
    assert decisions[0].startswith("t=1 s N|MM1|RM1 (MM n/a RM ")
    assert decisions[29].startswith("t=30 s N|MM0|RM1 (MM -16.2 RM 0.392") and \
        decisions[29].endswith(": LandPract")
    assert decisions[30].startswith("t=31 s ELPract|MM0|RM1") and \
        decisions[30].endswith(": LandASAP")
    assert all(d.endswith(": NoOp") for d in decisions[:29] + decisions[31:])
    assert "JF" in decisions[-1]  # the bearing seized before touchdown
    assert lines[-2].startswith("end of the log: 57 decisions; actions: 1 s NoOp, 30 s "
                                "LandPract, 31 s LandASAP, 32 s NoOp")
    log = read_decision_log(out)
    assert [r["executed"] for r in log[:-1] if r["executed"] != "NoOp"] == ["LandPract",
                                                                          "LandASAP"]
    assert log[29]["commands"] == [{"command": "MAV_CMD_DO_LAND_START", "result": "ACCEPTED",
                                    "from": "log"}]
    assert log[-1]["summary"]["messages_dropped"] == {}
    json.dumps(log)  # strict JSON (no NaN)
    assert main(["replay", str(TLOG), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["decisions"] == 57 and len(doc["decision_log"]) == 57


def test_replay_of_an_autopilot_log_decides_every_second_of_log_time(tmp_path, capsys,
                                                                     monkeypatch, uascma_cache):
    """A log without the lock-step announcement (an autopilot's, recorded by a ground station):
    one decision per second of log time; the autopilot's own TIMESYNC requests are no steps; a
    stretch without telemetry is a gap."""
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(uascma_cache))
    enc = M.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = 1_700_000_000.0
    records = []
    for k in range(12):  # 2 Hz for 6 s, then silence until 11 s, then disarmed
        t = t0 + 0.5 * k
        frames = [enc.heartbeat_encode(13, 3, 129, 3, 4), enc.named_value_float_encode(
            0, b"T_EOD", 300.0), enc.named_value_float_encode(0, b"T_REM", 100.0),
            enc.timesync_encode(0, 123_456_789 + k)]
        records += [(t, f.pack(enc)) for f in frames]
    records.append((t0 + 11.2, enc.heartbeat_encode(13, 3, 1, 3, 3).pack(enc)))
    log = tmp_path / "autopilot.tlog"
    log.write_bytes(b"".join(int(t * 1e6).to_bytes(8, "big") + b for t, b in records))
    assert main(["replay", str(log), "--gap", "2", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    recs = doc["decision_log"]
    assert [r["t_s"] for r in recs] == [float(k) for k in range(1, 12)]
    assert [("gap" in r["telemetry"]) for r in recs] == [False] * 7 + [True] * 4
    assert {r["observation"] for r in recs[:7]} == {"N|MM1|RM1"}


def test_replay_refuses_a_log_of_another_vehicle(cli_error, uascma_cache, monkeypatch):
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(uascma_cache))
    cli_error(["replay", str(TLOG), "--vehicle-system", "3"], "configured for system 3")
    cli_error(["replay", str(TLOG), "--vehicle-type", "QUADROTOR"], "refusing to start")


def test_bad_input_is_one_line_and_exit_2(cli_error, tmp_path, uascma_cache, monkeypatch):
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(uascma_cache))
    text = tmp_path / "notes.tlog"
    text.write_text("not a telemetry log\n" * 20)
    cli_error(["replay", str(text)], "no MAVLink heartbeat")
    cli_error(["replay", str(tmp_path / "missing.tlog")], "missing.tlog")
    cli_error(["replay", str(TLOG), "--policy", "pomcp"], "--policy 'pomcp'")
    cli_error(["replay", str(TLOG), "--p-obs", "0.3"], "--p-obs")
    cli_error(["replay", str(TLOG), "--landing-sites", str(tmp_path / "none.csv")], "none.csv")
    (tmp_path / "bad.csv").write_text("osm_id,gps.lat\n1,2\n")
    cli_error(["replay", str(TLOG), "--landing-sites", str(tmp_path / "bad.csv")], "bad.csv")
    cli_error(["serve", "--mavlink", "udpin:127.0.0.1:0", "--config", str(tmp_path / "no.toml")],
              "no.toml")
    cli_error(["serve", "--mavlink", "udpin:127.0.0.1:0", "--retries", "-1"], "--retries")
    cli_error(["serve", "--mavlink", "udpin:999.1.1.1:5", "--wait", "1"], "--mavlink")
    cli_error(["serve", "--mavlink", str(tmp_path / "no-such-port,57600")],
              "cannot open the connection")
    cli_error(["fly", "--mavlink", "udpout:127.0.0.1:9", "--policy", "map-mdp"],
              "the decisions come from the bridge")


@pytest.mark.parametrize("argv", [("serve", "--help"), ("replay", "--help"),
                                  ("fly", "--help"), ("--help",)])
def test_mavlink_help_imports_neither_pymavlink_nor_numpy(argv):
    probe = ("import contextlib, io, sys\nfrom uascma.cli import main\n"
             "with contextlib.redirect_stdout(io.StringIO()):\n    main(sys.argv[1:])\n"
             "print(sorted(m for m in ('pymavlink', 'numpy', 'uascma.mavlink.bridge') "
             "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"


def test_link_commander_stops_at_the_first_accepted_command():
    link = FakeLink(Clock(), answer=_vehicle_answers(P.MAV_RESULT_ACCEPTED))
    c = LinkCommander(link, VehicleIdentity(), lambda t: _recv(link, t), link.clock, 0.5, 2)
    assert c.carry_out("Terminate", 3.0) == (True, "")
    assert link.commands() == [(P.MAV_CMD_DO_FLIGHTTERMINATION, 0)]
    assert c.first_out == 0.0


def _recv(link: FakeLink, timeout: float):
    m = link.recv_msg()
    if m is None:
        link.select(timeout)
    return m


def test_the_simulated_vehicle_answers_commands_as_the_executive_carried_them_out():
    from types import SimpleNamespace

    from uascma.cma.executive import Decision
    from uascma.mavlink.vehicle import MavlinkVehicle
    from uascma.model.states import ACTIONS

    class Executive:  # what the vehicle uses of CMAExecutive: the pending decision and act()
        def __init__(self) -> None:
            self.pending = True
            self.acted: list[str] = []

        def act(self, sim, a: int) -> Decision:
            self.pending = None
            self.acted.append(ACTIONS[a])
            masked = ACTIONS[a] == "LandPract"  # as in ELPract: not available, NoOp
            return Decision(1.0, "s", "o", "s", 1.0, ACTIONS[a],
                            "NoOp" if masked else ACTIONS[a], "masked" if masked else "")

    link = FakeLink(Clock())
    link.mav = M.MAVLink(link, srcSystem=1, srcComponent=1)
    flight = SimpleNamespace(executive=Executive(), sim=SimpleNamespace(
        airframe=SimpleNamespace(n_rotors=6)), mission=SimpleNamespace(frame=None))
    v = MavlinkVehicle(link, flight)
    bridge = M.MAVLink(None, srcSystem=245, srcComponent=191)

    def command(cmd: int, confirmation: int = 0) -> int:
        m = decoder().parse_buffer(bridge.command_long_encode(
            1, 1, cmd, confirmation, 1, 0, 0, 0, 0, 0, 0).pack(bridge))[0]
        v._command(m, 1.0)
        acks = [s for s in link.sent if s.get_type() == "COMMAND_ACK"]
        assert acks[-1].command == cmd and acks[-1].target_system == 245
        return acks[-1].result

    assert command(P.MAV_CMD_DO_LAND_START) == P.MAV_RESULT_DENIED  # masked by the executive
    flight.executive.pending = True
    v._acted = {}
    assert command(P.MAV_CMD_NAV_LAND) == P.MAV_RESULT_ACCEPTED
    assert command(P.MAV_CMD_NAV_LAND, 1) == P.MAV_RESULT_ACCEPTED  # a resend: same answer
    assert command(P.MAV_CMD_DO_FLIGHTTERMINATION) == P.MAV_RESULT_DENIED  # one a second
    assert command(400) == P.MAV_RESULT_UNSUPPORTED  # arm/disarm: not the CMA's
    assert flight.executive.acted == ["LandPract", "LandASAP"]
    assert v.commands == [(1.0, "LandPract", "DENIED"), (1.0, "LandASAP", "ACCEPTED")]


# ---- LandASAP at the nearest usable site within reach ------------------------------------------

FRAME_ORIGIN = (40.75, -73.99)  # lat, lon of the local frame of the test sites


def _sites(*placed):
    """A LandingSites database of sites ``(id, x_m, y_m, altitude_m, risk)`` (radius 5 m)."""
    from uascma.hifi.contingency.config import default_landing_config
    from uascma.hifi.world.city import LocalFrame
    from uascma.hifi.world.landing_sites import LandingSite
    from uascma.mavlink.landing import LandingSites

    lc = default_landing_config()
    sites = [LandingSite(i, x, y, alt, 5.0, risk, 0, "test") for i, x, y, alt, risk in placed]
    return LandingSites(LocalFrame(*FRAME_ORIGIN), sites, lc.footprint,
                        lc.sites.touchdown_height_m)


def _position(db, x_m: float, y_m: float, alt_m: float = 60.0, ve: float = 0.0,
              vn: float = 0.0) -> dict:
    lon, lat = db.frame.to_lonlat(x_m, y_m)
    return {"lat_deg": float(lat), "lon_deg": float(lon), "relative_alt_m": alt_m,
            "ve_m_s": ve, "vn_m_s": vn}


def test_landasap_chooses_the_nearest_usable_site_within_reach():
    db = _sites(("far", 900.0, 0.0, 20.0, 0.1), ("near", 0.0, -300.0, 20.0, 0.5),
                ("nearest", 150.0, 150.0, 20.0, 0.5))
    choice, why = db.choose(_position(db, 0.0, 0.0), 300.0)
    assert why == "" and choice.site_id == "nearest"
    assert choice.distance_m == pytest.approx(math.hypot(150.0, 150.0), abs=0.01)
    assert choice.sites_in_reach == 3 and choice.distance_m <= choice.reach_m
    # the reachable range: the footprint at T_EOD, never beyond the top speed times T_EOD
    assert choice.reach_m <= db.footprint.max_speed_m_s * 300.0 + 1e-6
    lon, lat = db.frame.to_lonlat(150.0, 150.0)
    assert (choice.lat_deg, choice.lon_deg) == pytest.approx((float(lat), float(lon)), abs=1e-9)
    assert 0.0 < choice.reachability_margin < 1.0
    assert choice.cruise_altitude_m == 60.0  # above the roof already: the same altitude
    rec = choice.record()
    assert {"id", "lat_deg", "lon_deg", "distance_m", "reach_m"} <= set(rec)


def test_a_site_farther_than_the_range_is_never_chosen():
    db = _sites(("beyond", 400.0, 0.0, 20.0, 0.0))
    t_eod = 30.0  # 270 m at the 9 m/s top speed: 400 m is out of reach
    assert 400.0 > db.footprint.max_speed_m_s * t_eod
    choice, why = db.choose(_position(db, 0.0, 0.0), t_eod)
    assert choice is None
    assert why.startswith("no usable landing site within reach (reach ")
    # at T_EOD 45 s: out of reach from rest (it takes 4.5 s to reach 9 m/s: 385 m), within
    # reach flying towards it at top speed (405 m), and never beyond 9 m/s x T_EOD
    assert db.choose(_position(db, 0.0, 0.0), 45.0)[0] is None
    choice, _ = db.choose(_position(db, 0.0, 0.0, ve=9.0), 45.0)
    assert choice is not None and choice.site_id == "beyond"
    assert choice.distance_m <= choice.reach_m <= 9.0 * 45.0 + 1e-6
    assert db.choose(None, 300.0) == (None, "no position from the vehicle")
    assert db.choose(_position(db, 0.0, 0.0), None) == (None, "no T_EOD")


def test_deg_e7_rounds_to_the_nearest_integer():
    assert P.deg_e7(40.74896451) == 407489645
    assert P.deg_e7(40.74896456) == 407489646
    assert P.deg_e7(-73.99067099) == -739906710
    assert P.deg_e7(0.0) == 0 and P.deg_e7(-90.0) == -900000000


def _position_frames(db, x_m: float, y_m: float, alt_m: float = 60.0) -> bytes:
    pos = _position(db, x_m, y_m, alt_m)
    return VEHICLE.global_position_int_encode(
        0, P.deg_e7(pos["lat_deg"]), P.deg_e7(pos["lon_deg"]), round(alt_m * 1000),
        round(alt_m * 1000), 0, 0, 0, 65535).pack(VEHICLE)


def _landasap_bridge(pomdp, db, answer, **kw) -> tuple[Bridge, FakeLink]:
    link = FakeLink(Clock(), answer=answer)
    bridge = Bridge(link, make_executive(Always("LandASAP"), pomdp),
                    BridgeSettings(arm_commands=True, ack_timeout_s=0.5, retries=1, **kw),
                    DecisionLog(None), say=lambda _t: None, clock=link.clock, sites=db)
    feed(bridge.telemetry, second(rul=50.0) + _position_frames(db, 0.0, 0.0))
    return bridge, link


def test_landasap_is_nav_land_as_command_int_at_the_site(pomdp):
    db = _sites(("roof", 100.0, 50.0, 30.0, 0.2))
    bridge, link = _landasap_bridge(pomdp, db, _vehicle_answers(P.MAV_RESULT_ACCEPTED))
    rec = bridge.decide(1.0, link.clock())
    assert rec["executed"] == "LandASAP" and rec["note"] == ""
    sent = [m for m in link.sent if m.get_type() in ("COMMAND_LONG", "COMMAND_INT")]
    assert len(sent) == 1 and sent[0].get_type() == "COMMAND_INT"
    m = sent[0]
    lon, lat = db.frame.to_lonlat(100.0, 50.0)
    assert (m.command, m.frame) == (P.MAV_CMD_NAV_LAND, P.MAV_FRAME_GLOBAL_RELATIVE_ALT)
    assert (m.x, m.y) == (round(float(lat) * 1e7), round(float(lon) * 1e7))
    assert math.isnan(m.param4) and m.z == pytest.approx(30.0)
    assert (m.target_system, m.target_component) == (1, 1)
    assert rec["commands"] == [{"command": "MAV_CMD_NAV_LAND", "attempts": 1,
                                "result": "ACCEPTED", "message": "COMMAND_INT"}]
    site = rec["landing_site"]
    assert site["id"] == "roof" and site["lat_deg"] == round(float(lat), 7)
    assert site["distance_m"] == pytest.approx(math.hypot(100.0, 50.0), abs=0.01)
    assert site["distance_m"] <= site["reach_m"]
    assert bridge.telemetry.flight_status() == "ELASAP"


def test_a_refused_command_int_falls_back_to_reposition_then_land_over_the_pad(pomdp):
    db = _sites(("roof", 100.0, 50.0, 30.0, 0.2))
    bridge, link = _landasap_bridge(pomdp, db, _vehicle_answers(
        P.MAV_RESULT_UNSUPPORTED, P.MAV_RESULT_ACCEPTED, P.MAV_RESULT_ACCEPTED))
    rec = bridge.decide(1.0, link.clock())
    assert rec["executed"] == "LandASAP"
    assert [(c["command"], c["result"]) for c in rec["commands"]] == [
        ("MAV_CMD_NAV_LAND", "UNSUPPORTED"), ("MAV_CMD_DO_REPOSITION", "ACCEPTED")]
    assert "repositioning to site roof" in rec["note"]
    repo = [m for m in link.sent if m.get_type() == "COMMAND_INT"][-1]
    assert repo.command == P.MAV_CMD_DO_REPOSITION and repo.param1 == -1.0
    assert repo.param2 == P.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE and math.isnan(repo.param4)
    assert repo.z == pytest.approx(60.0)  # the vehicle's altitude, above the 31 m touchdown
    assert bridge.telemetry.flight_status() == "ELASAP"  # the accepted reposition
    # on the way: nothing more is sent
    feed(bridge.telemetry, second(rul=50.0) + _position_frames(db, 60.0, 30.0), link.clock())
    rec = bridge.decide(2.0, link.clock())
    assert "landing" not in rec and not [c for c in rec["commands"]
                                         if c["command"] == "MAV_CMD_NAV_LAND"]
    # over the pad (within its radius): the land-in-place NAV_LAND
    feed(bridge.telemetry, second(rul=50.0) + _position_frames(db, 102.0, 51.0), link.clock())
    rec = bridge.decide(3.0, link.clock())
    assert rec["landing"].startswith("over site roof") and rec["landing"].endswith(": landing")
    last = [m for m in link.sent if m.get_type() in ("COMMAND_LONG", "COMMAND_INT")][-1]
    assert last.get_type() == "COMMAND_LONG" and last.command == P.MAV_CMD_NAV_LAND
    assert math.isnan(last.param5) and math.isnan(last.param6)
    assert bridge.ex.commander.approach is None


def test_a_vehicle_that_refuses_both_positioned_forms_lands_in_place(pomdp):
    db = _sites(("roof", 100.0, 50.0, 30.0, 0.2))
    bridge, link = _landasap_bridge(pomdp, db, _vehicle_answers(
        P.MAV_RESULT_DENIED, P.MAV_RESULT_UNSUPPORTED, P.MAV_RESULT_ACCEPTED))
    rec = bridge.decide(1.0, link.clock())
    assert rec["executed"] == "LandASAP" and rec["note"].endswith(": landing where it is")
    assert [c["result"] for c in rec["commands"]] == ["DENIED", "UNSUPPORTED", "ACCEPTED"]


def test_no_site_within_reach_lands_in_place_with_a_note(pomdp):
    db = _sites(("beyond", 5000.0, 0.0, 30.0, 0.2))
    bridge, link = _landasap_bridge(pomdp, db, _vehicle_answers(P.MAV_RESULT_ACCEPTED))
    rec = bridge.decide(1.0, link.clock())
    assert rec["executed"] == "LandASAP" and "landing_site" not in rec
    assert rec["note"].startswith("no landing site: no usable landing site within reach")
    assert rec["note"].endswith("landing where it is")
    sent = [m for m in link.sent if m.get_type() in ("COMMAND_LONG", "COMMAND_INT")]
    assert [m.get_type() for m in sent] == ["COMMAND_LONG"]
    assert sent[0].command == P.MAV_CMD_NAV_LAND and math.isnan(sent[0].param5)


def test_advisory_landasap_names_the_site_it_would_command(pomdp):
    db = _sites(("roof", 100.0, 50.0, 30.0, 0.2))
    said: list[str] = []
    link = FakeLink(Clock())
    bridge = Bridge(link, make_executive(Always("LandASAP"), pomdp), BridgeSettings(),
                    DecisionLog(None), say=said.append, clock=link.clock, sites=db)
    feed(bridge.telemetry, second(rul=50.0) + _position_frames(db, 0.0, 0.0))
    rec = bridge.decide(1.0, link.clock())
    assert link.sent == [] or all(m.get_type() == "HEARTBEAT" for m in link.sent)
    assert rec["executed"] == "NoOp" and "to site roof" in rec["note"]
    assert rec["note"].startswith("advisory only: would send MAV_CMD_NAV_LAND (COMMAND_INT)")


def test_the_replay_of_the_vendored_log_records_the_site_landasap_chooses(uascma_cache,
                                                                         monkeypatch, capsys):
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(uascma_cache))
    assert main(["replay", str(TLOG), "--json"]) == 0
    recs = json.loads(capsys.readouterr().out)["decision_log"]
    (asap,) = [r for r in recs if r["executed"] == "LandASAP"]
    assert asap["t_s"] == 31.0
    assert asap["commands"] == [{"command": "MAV_CMD_NAV_LAND", "result": "ACCEPTED",
                                 "from": "log"}]
    site = asap["landing_site"]
    assert site["id"].startswith(("roof:", "castagno:"))
    assert site["distance_m"] <= site["reach_m"] and site["rm"] > 0


def test_the_simulated_vehicle_lands_at_the_site_a_command_int_points_at():
    from types import SimpleNamespace

    from uascma.cma.executive import Decision, LandingContext
    from uascma.mavlink.vehicle import MavlinkVehicle
    from uascma.model.states import ACTIONS

    db = _sites(("a", 100.0, 50.0, 30.0, 0.2), ("b", -200.0, 10.0, 30.0, 0.2))

    class Executive:
        def __init__(self) -> None:
            self.pending = True
            self.landing = LandingContext(db.sites, None, None, None)
            self.seen: list[list[str]] = []

        def act(self, sim, a: int) -> Decision:
            self.pending = None
            self.seen.append([s.id for s in self.landing.sites])
            return Decision(1.0, "s", "o", "s", 1.0, ACTIONS[a], ACTIONS[a])

    link = FakeLink(Clock())
    link.mav = M.MAVLink(link, srcSystem=1, srcComponent=1)
    ex = Executive()
    flight = SimpleNamespace(executive=ex, sim=SimpleNamespace(
        airframe=SimpleNamespace(n_rotors=6)), mission=SimpleNamespace(frame=db.frame))
    v = MavlinkVehicle(link, flight)
    bridge = M.MAVLink(None, srcSystem=245, srcComponent=191)

    def land_at(x_m: float, y_m: float) -> int:
        pos = _position(db, x_m, y_m)
        m = decoder().parse_buffer(bridge.command_int_encode(
            1, 1, P.MAV_FRAME_GLOBAL_RELATIVE_ALT, P.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0,
            math.nan, P.deg_e7(pos["lat_deg"]), P.deg_e7(pos["lon_deg"]), 30.0).pack(bridge))[0]
        v._command(m, 1.0)
        return [s for s in link.sent if s.get_type() == "COMMAND_ACK"][-1].result

    assert land_at(40.0, 40.0) == P.MAV_RESULT_DENIED  # no site there
    assert ex.seen == [] and ex.pending is True
    assert land_at(-199.0, 11.0) == P.MAV_RESULT_ACCEPTED  # within site b's radius
    assert ex.seen == [["b"]]  # the executive's LandASAP chose among that site only
    assert [s.id for s in ex.landing.sites] == ["a", "b"]  # and has all of them again
    assert v.commands == [(1.0, "LandASAP", "ACCEPTED")]


def test_a_serial_link_without_pyserial_is_one_line_naming_it(tmp_path, cli_error, monkeypatch):
    # pymavlink imports pyserial only when a serial device is opened, and does not require it
    monkeypatch.setitem(sys.modules, "serial", None)  # import serial -> ImportError
    cli_error(["serve", "--mavlink", str(tmp_path / "ttyUSB9,57600")], "needs pyserial")
