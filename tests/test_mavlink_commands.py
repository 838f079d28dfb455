"""Command protocol and telemetry of a SITL vehicle, at the message level.

One vehicle process (default vehicle: no path) at speed-up 20 for the module; each test
puts it in the state it needs. Negative checks ("X was not sent") use a marker: a later
request whose answer must arrive after anything the vehicle would have sent first (one
socket, loopback, in order).
"""
from __future__ import annotations

import math
from collections import defaultdict

import pytest

from comms.mavlink_codec import MSG_ID_PROTOCOL_VERSION
from comms.gcs import VehicleSession, mavlink, waypoint_items
from vehicle_sim.process import SitlProcess

from _support import sitl_gcs

VID = 21
M = mavlink


@pytest.fixture(scope="module")
def vehicle():
    with SitlProcess(VID, speedup=20.0) as proc:
        yield proc


@pytest.fixture
def gcs(vehicle):
    yield from sitl_gcs(vehicle)


def _marker(g: VehicleSession) -> list:
    """Everything received up to the answer of a PROTOCOL_VERSION request."""
    got = []
    g.send(M.MAVLink_command_long_message(VID, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                          float(MSG_ID_PROTOCOL_VERSION), 0, 0, 0, 0, 0, 0))
    while True:
        m = g.wait(tuple(_ALL), None, timeout=3)
        got.append(m)
        if m.get_type() == "PROTOCOL_VERSION":
            return got


_ALL = {"HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME", "ATTITUDE", "LOCAL_POSITION_NED",
        "GLOBAL_POSITION_INT", "NAV_CONTROLLER_OUTPUT", "SERVO_OUTPUT_RAW", "MISSION_CURRENT",
        "NAMED_VALUE_FLOAT", "NAMED_VALUE_INT", "VFR_HUD", "STATUSTEXT", "COMMAND_ACK",
        "AUTOPILOT_VERSION", "PROTOCOL_VERSION", "PARAM_VALUE", "MESSAGE_INTERVAL"}


def test_arm_denied_without_a_path_says_why(gcs):
    # a fresh vehicle is in IDLE; PATH_FOLLOWING is refused without a path...
    assert gcs.set_mode(3).result == M.MAV_RESULT_DENIED
    # ...so select it with one, then clear the mission: the mode stays, arming is denied
    assert gcs.upload_mission(waypoint_items([(0, 0), (20, 0)])) == M.MAV_MISSION_ACCEPTED
    assert gcs.set_mode(3).result == M.MAV_RESULT_ACCEPTED
    assert gcs.upload_mission([]) == M.MAV_MISSION_ACCEPTED
    n = len(gcs.statustexts)
    ack = gcs.arm(True)
    assert ack.result == M.MAV_RESULT_DENIED
    assert "Arming denied: PATH_FOLLOWING: no path loaded" in gcs.wait_statustext(
        "Arming denied", since=n)
    hb = gcs.wait("HEARTBEAT", timeout=3)
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_set_mode_long_int_and_legacy_and_arm_in_hold(gcs):
    n = len(gcs.statustexts)
    assert gcs.set_mode(16).result == M.MAV_RESULT_ACCEPTED
    gcs.wait_statustext("Mode HOLD", since=n)
    hb = gcs.wait("HEARTBEAT", lambda m: m.custom_mode == 16, timeout=3)
    assert hb.base_mode & M.MAV_MODE_FLAG_STABILIZE_ENABLED
    ack = gcs.arm(True)                              # HOLD needs no path
    assert ack.result == M.MAV_RESULT_ACCEPTED
    hb = gcs.wait("HEARTBEAT", lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=3)
    assert hb.system_status == M.MAV_STATE_ACTIVE
    # a path mode without a path is refused, armed or not
    ack = gcs.set_mode(4)
    assert ack.result == M.MAV_RESULT_DENIED
    assert "no path loaded" in gcs.wait_statustext("Mode PATH_TRACKING refused")
    # unknown custom mode, and a base mode without the custom flag
    assert gcs.set_mode(42).result == M.MAV_RESULT_DENIED
    ack = gcs.command_long(M.MAV_CMD_DO_SET_MODE, 0.0, 1.0)
    assert ack.result == M.MAV_RESULT_DENIED
    # COMMAND_INT
    ack = gcs.command_int(M.MAV_CMD_DO_SET_MODE, float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), 19.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    gcs.wait("HEARTBEAT", lambda m: m.custom_mode == 19, timeout=3)
    # legacy SET_MODE, acknowledged with its message id
    gcs.send(M.MAVLink_set_mode_message(VID, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 16))
    ack = gcs.wait("COMMAND_ACK", lambda m: m.command == M.MAVLINK_MSG_ID_SET_MODE, timeout=3)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    gcs.wait("HEARTBEAT", lambda m: m.custom_mode == 16, timeout=3)
    assert gcs.arm(False).result == M.MAV_RESULT_ACCEPTED
    gcs.wait("HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=3)


def test_unknown_command_is_unsupported(gcs):
    assert gcs.command_long(M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command_int(M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_UNSUPPORTED


def test_request_message_autopilot_and_protocol_version(gcs):
    ack = gcs.command_long(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    assert ack.result == M.MAV_RESULT_ACCEPTED
    av = gcs.wait("AUTOPILOT_VERSION", timeout=3)
    for cap in (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST):
        assert av.capabilities & cap
    assert av.uid == VID
    ack = gcs.command_long(M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    pv = gcs.wait("PROTOCOL_VERSION", timeout=3)
    assert (pv.version, pv.min_version, pv.max_version) == (200, 200, 200)
    ack = gcs.command_long(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_HOME_POSITION))
    assert ack.result == M.MAV_RESULT_ACCEPTED
    gcs.wait("HOME_POSITION", timeout=3)
    assert gcs.command_long(M.MAV_CMD_REQUEST_MESSAGE, 9999.0).result == M.MAV_RESULT_UNSUPPORTED


def test_retransmission_is_acknowledged_not_executed_twice(gcs):
    def request(confirmation):
        gcs.send(M.MAVLink_command_long_message(
            VID, 1, M.MAV_CMD_REQUEST_MESSAGE, confirmation,
            float(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION), 0, 0, 0, 0, 0, 0))

    _marker(gcs)
    request(0)
    request(1)          # a retransmission of the same command
    got = _marker(gcs)
    acks = [m for m in got if m.get_type() == "COMMAND_ACK"
            and m.command == M.MAV_CMD_REQUEST_MESSAGE]
    versions = [m for m in got if m.get_type() == "AUTOPILOT_VERSION"]
    assert len(acks) == 3                       # two requests and the marker
    assert all(a.result == M.MAV_RESULT_ACCEPTED for a in acks)
    assert len(versions) == 1                   # executed once
    request(0)          # a new command (confirmation 0) executes again
    got = _marker(gcs)
    assert len([m for m in got if m.get_type() == "AUTOPILOT_VERSION"]) == 1


def test_change_speed_and_nan_parameter_counted(gcs):
    ack = gcs.command_long(M.MAV_CMD_DO_CHANGE_SPEED, 1.0, 0.7, -1.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert abs(gcs.param_get("CRUISE_SPEED").param_value - 0.7) < 1e-6
    assert gcs.command_long(M.MAV_CMD_DO_CHANGE_SPEED, 1.0, 99.0).result == M.MAV_RESULT_DENIED
    before = gcs.wait("SYS_STATUS", timeout=3)
    ack = gcs.command_long(M.MAV_CMD_DO_CHANGE_SPEED, 1.0, math.nan)
    assert ack.result == M.MAV_RESULT_DENIED
    after = gcs.wait("SYS_STATUS", lambda m: m.errors_comm > before.errors_comm, timeout=3)
    assert after.errors_count4 == before.errors_count4 + 1     # the non-finite counter
    assert abs(gcs.param_get("CRUISE_SPEED").param_value - 0.7) < 1e-6


def _intervals_ms(g: VehicleSession, mtype: str, n: int) -> list[int]:
    ts = [g.wait(mtype, timeout=3).time_boot_ms for _ in range(n)]
    return [b - a for a, b in zip(ts, ts[1:])]


def test_default_rates_in_simulation_time(gcs):
    """Each stream's documented rate, from ``time_boot_ms`` over 20 s of sim time."""
    counts: dict[str, int] = defaultdict(int)
    start = gcs.wait("SYSTEM_TIME", timeout=3).time_boot_ms
    while True:
        m = gcs.wait(tuple(_ALL), None, timeout=3)
        t = m.get_type()
        if t == "SYSTEM_TIME" and m.time_boot_ms >= start + 20_000:
            break
        counts[t] += 1
    expected = {"HEARTBEAT": 1, "SYS_STATUS": 1, "SYSTEM_TIME": 1, "ATTITUDE": 10,
                "LOCAL_POSITION_NED": 10, "GLOBAL_POSITION_INT": 5,
                "NAV_CONTROLLER_OUTPUT": 5, "SERVO_OUTPUT_RAW": 5, "MISSION_CURRENT": 1,
                "NAMED_VALUE_FLOAT": 30, "NAMED_VALUE_INT": 3, "VFR_HUD": 2}  # 6 names at 5 Hz
    for name, hz in expected.items():
        assert abs(counts[name] - 20 * hz) <= max(1, 0.05 * 20 * hz), (name, counts[name])


def test_set_get_message_interval(gcs):
    att = float(M.MAVLINK_MSG_ID_ATTITUDE)
    assert gcs.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 20000.0).result == \
        M.MAV_RESULT_ACCEPTED
    gcs.drain(0.05)
    assert set(_intervals_ms(gcs, "ATTITUDE", 6)[1:]) == {20}     # 50 Hz of sim time
    assert gcs.command_long(M.MAV_CMD_GET_MESSAGE_INTERVAL, att).result == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("MESSAGE_INTERVAL", timeout=3).interval_us == 20000
    assert gcs.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1.0).result == \
        M.MAV_RESULT_ACCEPTED
    _marker(gcs)
    t0 = gcs.wait("SYSTEM_TIME", timeout=3).time_boot_ms
    seen = []
    while True:                                  # 3 s of sim time with ATTITUDE off
        m = gcs.wait(("ATTITUDE", "SYSTEM_TIME"), timeout=3)
        if m.get_type() == "ATTITUDE":
            seen.append(m)
        elif m.time_boot_ms >= t0 + 3000:
            break
    assert seen == []
    gcs.command_long(M.MAV_CMD_GET_MESSAGE_INTERVAL, att)
    assert gcs.wait("MESSAGE_INTERVAL", timeout=3).interval_us == -1
    assert gcs.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0.0).result == \
        M.MAV_RESULT_ACCEPTED                      # back to the default, 10 Hz
    gcs.drain(0.05)
    assert set(_intervals_ms(gcs, "ATTITUDE", 5)[1:]) == {100}
    ack = gcs.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999.0, 1000.0)
    assert ack.result == M.MAV_RESULT_DENIED


def test_statustext_longer_than_50_characters_is_chunked(gcs):
    gcs.set_mode(4)           # refused: the reason is longer than 50 characters
    ack = gcs.wait("STATUSTEXT", lambda m: m.chunk_seq == 1, timeout=3)
    assert ack.id > 0
