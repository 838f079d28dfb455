"""Failsafes of a SITL vehicle, timed in simulation time: GCS heartbeat loss (warn, hold,
abort), geofence abort, thruster saturation report; latching, reporting and clearing.

The heartbeat-loss timing is judged on simulation time: the vehicle reports when it last
heard the ground station and when the failsafe fired; the test checks the first against
the simulation times it saw around its own last heartbeat, and the second against the
timeout (it must fire within one control period, 0.02 s, of it).
"""
from __future__ import annotations

import re

import pytest

from comms.gcs import VehicleSession, mavlink, vehicle_session, waypoint_items
from autopilot.failsafe import Failsafe
from vehicle_sim.process import SitlProcess

M = mavlink
DT = 0.02            # the default vehicle's control period, s
WPS = [(0.0, 10.0), (60.0, 10.0), (120.0, 40.0), (160.0, 0.0)]
_FIRED = re.compile(r"last GCS heartbeat t=([0-9.]+) s, timeout ([0-9.]+) s, fired t=([0-9.]+) s")


def _lose_gcs(g: VehicleSession, vid: int, timeout_s: float) -> tuple[float, float, float, float]:
    """Stop heartbeats after one last one; returns (sim time seen before it, the vehicle's
    record of it, an upper bound on it, the time the failsafe fired)."""
    assert g.param_set("FS_GCS_TIMEOUT", timeout_s).param_value == pytest.approx(timeout_s)
    g.heartbeats = False
    before = g.wait("ATTITUDE", timeout=3).time_boot_ms / 1000.0
    n = len(g.statustexts)
    g.heartbeat()
    g.send(M.MAVLink_command_long_message(vid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                          float(M.MAVLINK_MSG_ID_SYSTEM_TIME), 0, 0, 0, 0, 0, 0))
    # the requested SYSTEM_TIME follows its ACK at once (a periodic one may come before)
    g.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_REQUEST_MESSAGE, timeout=3)
    after = g.wait("SYSTEM_TIME", timeout=3).time_boot_ms / 1000.0
    txt = g.wait_statustext("Failsafe GCS_LOST", timeout=timeout_s + 5.0, since=n)
    last, timeout, fired = map(float, _FIRED.search(txt).groups())
    assert timeout == pytest.approx(timeout_s)
    return before, last, after, fired


def _check_timing(before, last, after, fired, timeout_s):
    assert before <= last + 1e-9 and last <= after + 1e-9, (before, last, after)
    late = fired - last - timeout_s
    assert -1e-9 <= late <= DT + 1e-6, f"fired {late:+.4f} s after the timeout"


def _regain(g: VehicleSession) -> None:
    n = len(g.statustexts)
    g.heartbeats = True
    g.heartbeat()
    g.wait_statustext("GCS heartbeat regained", timeout=3, since=n)
    g.wait("NAMED_VALUE_INT", lambda m: m.name == "FAILSAFE" and not m.value & Failsafe.GCS_LOST,
           timeout=3)


def test_gcs_loss_at_real_time_fires_within_one_period_and_warns_by_default():
    with SitlProcess(31, speedup=1.0) as proc, \
            vehicle_session(proc.addr, 31, heartbeat_hz=10) as g:
        g.wait("HEARTBEAT", timeout=5)
        assert g.param_get("FS_GCS_ACTION").param_value == 0          # warn
        before, last, after, fired = _lose_gcs(g, 31, 1.0)
        _check_timing(before, last, after, fired, 1.0)
        assert "action warn" in g.statustexts[-1]
        hb = g.wait("HEARTBEAT", lambda m: m.system_status == M.MAV_STATE_CRITICAL, timeout=3)
        assert hb.custom_mode == 19                                   # warn: mode unchanged (IDLE)
        g.wait("NAMED_VALUE_INT", lambda m: m.name == "FAILSAFE"
               and m.value & Failsafe.GCS_LOST, timeout=3)
        _regain(g)
        g.wait("HEARTBEAT", lambda m: m.system_status == M.MAV_STATE_STANDBY, timeout=3)


@pytest.fixture(scope="module")
def fast():
    with SitlProcess(32, speedup=20.0) as proc:
        yield proc


@pytest.fixture
def gcs(fast):
    with vehicle_session(fast.addr, 32, heartbeat_hz=20) as g:
        g.wait("HEARTBEAT", timeout=5)
        yield g
        g.heartbeats = True
        g.arm(False)
        g.param_set("FS_GCS_ACTION", 0, M.MAV_PARAM_TYPE_INT32)
        g.param_set("FENCE_RADIUS", 1000.0)
        g.param_set("PF_K4", 1.0)


def _follow(g: VehicleSession) -> None:
    """Follow WPS shifted to start where the vehicle is now."""
    here = g.wait("LOCAL_POSITION_NED", timeout=3)
    pts = [(x + here.x, y + here.y) for x, y in WPS]
    assert g.upload_mission(waypoint_items(pts)) == M.MAV_MISSION_ACCEPTED
    assert g.set_mode(3).result == M.MAV_RESULT_ACCEPTED
    assert g.arm(True).result == M.MAV_RESULT_ACCEPTED
    assert g.command_long(M.MAV_CMD_MISSION_START).result == M.MAV_RESULT_ACCEPTED


def test_gcs_loss_at_speedup_20_holds(gcs):
    _follow(gcs)
    assert gcs.param_set("FS_GCS_ACTION", 1, M.MAV_PARAM_TYPE_INT32).param_value == 1
    before, last, after, fired = _lose_gcs(gcs, 32, 5.0)
    _check_timing(before, last, after, fired, 5.0)
    assert "action hold" in gcs.statustexts[-1] or "action hold" in " ".join(gcs.statustexts[-3:])
    gcs.wait("HEARTBEAT", lambda m: m.custom_mode == 16
             and m.system_status == M.MAV_STATE_CRITICAL, timeout=3)
    _regain(gcs)
    hb = gcs.wait("HEARTBEAT", lambda m: m.system_status == M.MAV_STATE_ACTIVE, timeout=3)
    assert hb.custom_mode == 16                          # the action is not undone


def test_gcs_loss_abort_action(gcs):
    _follow(gcs)
    gcs.param_set("FS_GCS_ACTION", 2, M.MAV_PARAM_TYPE_INT32)
    before, last, after, fired = _lose_gcs(gcs, 32, 2.0)
    _check_timing(before, last, after, fired, 2.0)
    gcs.wait("HEARTBEAT", lambda m: m.custom_mode == 9
             and m.system_status == M.MAV_STATE_EMERGENCY, timeout=3)
    _regain(gcs)
    assert gcs.arm(True).result == M.MAV_RESULT_ACCEPTED      # still armed: no-op
    assert gcs.set_mode(16).result == M.MAV_RESULT_ACCEPTED    # leaving ABORT: select a mode


def test_leaving_the_geofence_aborts_and_clears_when_back(gcs):
    _follow(gcs)
    n = len(gcs.statustexts)
    assert gcs.param_set("FENCE_RADIUS", 25.0).param_value == 25.0
    txt = gcs.wait_statustext("Failsafe GEOFENCE", timeout=10, since=n)
    assert "> FENCE_RADIUS 25 m" in txt and "action ABORT" in txt
    hb = gcs.wait("HEARTBEAT", lambda m: m.custom_mode == 9, timeout=3)
    assert hb.system_status == M.MAV_STATE_EMERGENCY
    st = gcs.wait("SYS_STATUS", timeout=3)
    assert st.onboard_control_sensors_present & M.MAV_SYS_STATUS_GEOFENCE
    assert not st.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE
    gcs.wait("NAMED_VALUE_INT", lambda m: m.name == "FAILSAFE" and m.value & Failsafe.GEOFENCE,
             timeout=3)
    pos = gcs.wait("LOCAL_POSITION_NED", timeout=3)
    assert pos.x ** 2 + pos.y ** 2 > 25.0 ** 2
    n = len(gcs.statustexts)
    gcs.param_set("FENCE_RADIUS", 1000.0)
    gcs.wait_statustext("Back inside the geofence", timeout=3, since=n)
    st = gcs.wait("SYS_STATUS", lambda m: m.onboard_control_sensors_health
                  & M.MAV_SYS_STATUS_GEOFENCE, timeout=3)
    assert gcs.wait("HEARTBEAT", timeout=3).custom_mode == 9    # ABORT stays latched


def test_thruster_saturation_is_reported_after_its_time_and_cleared(gcs):
    _follow(gcs)
    gcs.param_set("FS_SAT_TIME", 1.0)
    n = len(gcs.statustexts)
    # a yaw-rate gain so stiff that the wheels stay at their limits (40: its demand stays
    # within the guard's envelope, 10 x the wheels' 18 N m; 1000 asked 1028 N m and tripped it)
    # the literal (4.x) law: the default bounded variant clips its forces to the wheels'
    # limits (issue 10), so it would never sit at them
    assert gcs.param_set("PF_VARIANT", 1.0).param_value == 1.0
    assert gcs.param_set("PF_K4", 40.0).param_value == 40.0
    txt = gcs.wait_statustext("Failsafe THRUST_SATURATION", timeout=10, since=n)
    held = float(re.search(r"at limit for ([0-9.]+) s", txt).group(1))
    assert 1.0 <= held <= 1.0 + DT + 1e-6
    st = gcs.wait("SYS_STATUS", lambda m: not m.onboard_control_sensors_health
                  & M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS, timeout=3)
    assert st.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    servo = gcs.wait("SERVO_OUTPUT_RAW", timeout=3)
    assert {servo.servo1_raw, servo.servo2_raw} & {1100, 1900}
    n = len(gcs.statustexts)
    gcs.param_set("PF_K4", 1.0)
    gcs.wait_statustext("Thruster saturation cleared", timeout=10, since=n)
    gcs.wait("NAMED_VALUE_INT",
             lambda m: m.name == "FAILSAFE" and not m.value & Failsafe.THRUST_SATURATION,
             timeout=3)
