"""What standard ground stations read of a vehicle, at the message level (raw pymavlink).

The conventions MAVProxy, MAVSDK and QGroundControl rely on (docs/mavlink.md, "Ground
stations"): the ArduPilot identity with ArduSub's mode numbers, GET_HOME_POSITION, the
PREARM_CHECK bit, no sensor claimed that is not sent, EXTENDED_SYS_STATE on request,
MISSION_CURRENT's mission_mode, an unsupported frame refused at its item, custom_sub_mode,
and the ground station's per-link sequence numbers. The peers themselves drive a vehicle
in tests/test_peers.py.
"""
from __future__ import annotations

import pytest

from comms.gcs import GroundStation, mavlink, waypoint_items
from comms.mavlink_mission import MissionItem, MissionServer
from vehicle_sim.process import SitlProcess

from _support import sitl_gcs

VID = 23
M = mavlink
HOME = (43.1, 5.9)
PREARM = M.MAV_SYS_STATUS_PREARM_CHECK


@pytest.fixture(scope="module")
def vehicle():
    with SitlProcess(VID, "--home", f"{HOME[0]},{HOME[1]}", speedup=5.0) as proc:
        yield proc


@pytest.fixture
def gcs(vehicle):
    yield from sitl_gcs(vehicle)


def test_identity_and_a_fresh_vehicle_in_manual(gcs):
    hb = gcs.wait("HEARTBEAT", timeout=3)
    # ArduPilot's id: every peer then carries parameters C-cast and names custom_mode
    # with ArduSub's table (MAV_TYPE_SUBMARINE); 19 is ArduSub's MANUAL = IDLE
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_SUBMARINE, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.custom_mode == 19 and hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    cur = gcs.wait("MISSION_CURRENT", timeout=3)
    # no path, not in a mission mode: 2 "suspended (not in mission mode)", as documented
    assert (cur.mission_state, cur.mission_mode) == (M.MISSION_STATE_NO_MISSION, 2)


def test_get_home_position_answered_with_home_position(gcs):
    ack = gcs.command_long(M.MAV_CMD_GET_HOME_POSITION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    home = gcs.wait("HOME_POSITION", timeout=3)
    assert (home.latitude, home.longitude) == (431000000, 59000000)


def test_no_gps_claimed_and_prearm_bit_follows_the_arming_rules(gcs):
    st = gcs.wait("SYS_STATUS", timeout=3)
    assert not st.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_GPS
    assert st.onboard_control_sensors_present & PREARM
    assert st.onboard_control_sensors_enabled & PREARM
    assert st.onboard_control_sensors_health & PREARM        # IDLE: arming would be accepted
    # PATH_FOLLOWING with a path, then the path cleared: arming would be denied
    assert gcs.upload_mission(waypoint_items([(0, 0), (20, 0)])) == M.MAV_MISSION_ACCEPTED
    assert gcs.set_mode(3).result == M.MAV_RESULT_ACCEPTED
    assert gcs.upload_mission([]) == M.MAV_MISSION_ACCEPTED
    st = gcs.wait("SYS_STATUS", lambda m: not m.onboard_control_sensors_health & PREARM,
                  timeout=3)
    assert st.onboard_control_sensors_present & PREARM
    assert gcs.arm(True).result == M.MAV_RESULT_DENIED
    assert gcs.set_mode(16).result == M.MAV_RESULT_ACCEPTED  # HOLD: armable again
    gcs.wait("SYS_STATUS", lambda m: m.onboard_control_sensors_health & PREARM, timeout=3)
    assert gcs.arm(True).result == M.MAV_RESULT_ACCEPTED


def test_extended_sys_state_requested_and_streamed(gcs):
    ack = gcs.command_long(M.MAV_CMD_REQUEST_MESSAGE,
                           float(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE))
    assert ack.result == M.MAV_RESULT_ACCEPTED
    m = gcs.wait("EXTENDED_SYS_STATE", timeout=3)
    assert (m.vtol_state, m.landed_state) == (M.MAV_VTOL_STATE_UNDEFINED,
                                              M.MAV_LANDED_STATE_UNDEFINED)
    ack = gcs.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL,
                           float(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE), 200000.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    for _ in range(3):
        gcs.wait("EXTENDED_SYS_STATE", timeout=3)
    gcs.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL,
                     float(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE), -1.0)


def test_set_mode_with_a_custom_sub_mode_is_refused_not_ignored(gcs):
    # PX4's encoding (MAVSDK's hold(): AUTO 4 + LOITER 3): accepting it would change
    # nothing, or the wrong thing (4 is GUIDED = PATH_TRACKING here)
    before = gcs.wait("HEARTBEAT", timeout=3).custom_mode
    n = len(gcs.statustexts)
    ack = gcs.command_long(M.MAV_CMD_DO_SET_MODE, float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                           9.0, 3.0)
    assert ack.result == M.MAV_RESULT_DENIED
    assert "custom_sub_mode 3 not supported" in gcs.wait_statustext("SET_MODE", since=n)
    assert gcs.wait("HEARTBEAT", timeout=3).custom_mode == before != 9


def test_unsupported_frame_refused_at_its_item(gcs):
    # three items, the first in a body frame: refused when item 0 arrives, item 1 never
    # requested (it used to be refused only after the last item)
    gcs.send(M.MAVLink_mission_count_message(VID, 1, 3, 0))
    req = gcs.wait("MISSION_REQUEST_INT", timeout=3)
    assert req.seq == 0
    bad = MissionItem(0, M.MAV_FRAME_BODY_FRD, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                      0.0, 0.0, 0.0, 0.0, 50000, 0, 0.0)
    gcs.send(bad.int_message(VID, 1))
    m = gcs.wait(("MISSION_REQUEST_INT", "MISSION_ACK"), timeout=3)
    assert m.get_type() == "MISSION_ACK" and m.type == M.MAV_MISSION_UNSUPPORTED_FRAME
    assert "item 0: frame 12 not supported" in gcs.wait_statustext("Mission upload refused")


def test_ground_station_numbers_each_link_on_its_own():
    """One sequence counter per vehicle link: each link (and its .tlog) sees 0, 1, 2, ...
    with no gap, whatever goes to the other vehicles (mavloss counted 20.8 % of the
    station's frames "lost" with one counter shared by every link)."""
    with GroundStation({1: ("127.0.0.1", 9), 2: ("127.0.0.1", 9)}, heartbeat_hz=0) as g:
        hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        seqs = {1: [], 2: []}
        for vid in (1, 2, 2, 1, 2, 1, 1):
            seqs[vid].append(g.send(vid, hb)[4])        # MAVLink 2: byte 4 is the seq
        g.send_heartbeat()                              # one frame per link, each its own
        assert seqs == {1: [0, 1, 2, 3], 2: [0, 1, 2]}
        assert g.pack(hb, 1)[4] == 5 and g.pack(hb, 2)[4] == 4


def test_first_upload_waits_for_the_vehicle_to_get_ready_without_stalling():
    """A vehicle not ready for an upload (loading the spline module beside its loop) asks
    for item 0 only once it is, and gives up within the upload's retry budget."""
    sent, texts, now = [], [], [0.0]
    ready = [False]
    srv = MissionServer(lambda items: (M.MAV_MISSION_ACCEPTED, ""), lambda seq: None,
                        lambda msg, peer: sent.append(msg), lambda sev, t: texts.append(t),
                        timeout_s=1.0, retries=2, clock=lambda: now[0],
                        prepare=lambda: ready[0])
    count = M.MAVLink_mission_count_message(VID, 1, 2, 0)
    count._header = M.MAVLink_header(count.id, 0, 0, 255, 190)   # what the parser sets
    srv.on_count(count, "gcs")
    assert sent == []                                   # not ready: nothing requested
    now[0] = 0.5
    srv.poll()
    assert sent == []
    ready[0] = True
    now[0] = 0.6
    srv.poll()
    assert [(m.get_type(), m.seq) for m in sent] == [("MISSION_REQUEST_INT", 0)]
    # never ready: not cancelled by the item timeouts (3 s here: the station's own
    # timeouts decide), cancelled after READY_WAIT_S = 30 s, with the reason
    sent.clear()
    ready[0] = False
    srv.on_count(count, "gcs")
    now[0] = 3.7
    srv.poll()
    assert sent == []
    now[0] = 30.7
    srv.poll()
    assert [(m.get_type(), m.type) for m in sent] == [("MISSION_ACK",
                                                       M.MAV_MISSION_OPERATION_CANCELLED)]
    assert "not ready for an upload in 30 s" in texts[-1]
