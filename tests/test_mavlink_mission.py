"""Mission protocol: items to paths (unit level) and a SITL vehicle (message level).

The vehicle runs at speed-up 40 with a short upload timeout (0.2 s wall, 2 retries) so
that the partial-upload case ends quickly; the default (1.5 s, 5) is the same code.
"""
from __future__ import annotations

import math

import pytest

from comms.mavlink_codec import LocalGeo
from comms.gcs import mavlink, waypoint_items
from comms.mavlink_mission import MissionItem
from vehicle_sim.mission_plan import PlanKind, build_plan
from vehicle_sim.process import SitlProcess

from _support import sitl_gcs

M = mavlink
VID = 23
WPS = [(0.0, 10.0), (60.0, 10.0), (120.0, 40.0), (160.0, 0.0)]


def _item(seq, command, *, frame=M.MAV_FRAME_LOCAL_NED, p=(0.0, 0.0, 0.0, 0.0), x=0, y=0,
          z=0.0):
    return MissionItem(seq, frame, command, 0, 1, *p, x, y, z)


def _fields(m):
    return (m.seq, m.frame, m.command, m.autocontinue, m.param1, m.param2, m.param3,
            m.param4, m.x, m.y, m.z, m.mission_type)


# --- items -> path (no process) ------------------------------------------------------
def test_waypoints_become_a_spline_through_them():
    plan, res, why, _ = build_plan(waypoint_items(WPS), LocalGeo())
    assert res == M.MAV_MISSION_ACCEPTED and plan.kind is PlanKind.WAYPOINTS
    for (x, y), k in zip(WPS, plan.knots):
        px, py = plan.path.position(k)
        assert math.hypot(px - x, py - y) < 1e-9
    assert plan.wp_seqs == (0, 1, 2, 3) and plan.tau_end == plan.knots[-1]


def test_global_frame_and_loiter_and_speed_items():
    geo = LocalGeo(43.0, 5.0)
    lat, lon = geo.to_global(100.0, -50.0)
    items = [_item(0, M.MAV_CMD_DO_CHANGE_SPEED, frame=M.MAV_FRAME_MISSION,
                   p=(1.0, 0.6, -1.0, 0.0)),
             _item(1, M.MAV_CMD_NAV_LOITER_TURNS, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                   p=(2.0, 0.0, -15.0, 0.0), x=round(lat * 1e7), y=round(lon * 1e7))]
    plan, res, why, _ = build_plan(items, geo, vehicle_xy=(0.0, 0.0))
    assert res == M.MAV_MISSION_ACCEPTED, why
    assert plan.kind is PlanKind.LOITER and plan.initial_speed == 0.6
    assert plan.path.R == 15.0 and plan.path.dir == -1              # counter-clockwise
    assert abs(plan.path.cx - 100.0) < 0.02 and abs(plan.path.cy + 50.0) < 0.02
    assert abs(plan.tau_end - 4.0 * math.pi) < 1e-12                # two turns
    x0, y0 = plan.path.position(0.0)                                # starts on the vehicle's side
    assert math.hypot(x0, y0) < math.hypot(100.0, -50.0)


@pytest.mark.parametrize("items, result, needle", [
    ([_item(0, M.MAV_CMD_NAV_WAYPOINT)], M.MAV_MISSION_INVALID, "at least 2"),
    (waypoint_items([(0, 0), (0, 0), (5, 5)]), M.MAV_MISSION_INVALID, "repeat"),
    (waypoint_items([(0, 0)]) + [_item(1, M.MAV_CMD_NAV_LAND)], M.MAV_MISSION_UNSUPPORTED,
     "NAV_LAND"),
    ([_item(0, M.MAV_CMD_NAV_WAYPOINT, frame=M.MAV_FRAME_BODY_FRD)] + waypoint_items([(5, 5)], start_seq=1),
     M.MAV_MISSION_UNSUPPORTED_FRAME, "frame"),
    ([_item(0, M.MAV_CMD_NAV_WAYPOINT, frame=M.MAV_FRAME_GLOBAL_INT, x=910000000)],
     M.MAV_MISSION_INVALID_PARAM5_X, "latitude"),
    (waypoint_items(WPS) + [_item(4, M.MAV_CMD_DO_CHANGE_SPEED, p=(1.0, math.nan, 0, 0))],
     M.MAV_MISSION_INVALID_PARAM2, "speed nan"),
    ([_item(0, M.MAV_CMD_NAV_LOITER_TURNS, p=(1.0, 0.0, 0.1, 0.0))],
     M.MAV_MISSION_INVALID_PARAM3, "radius"),
    (waypoint_items([(0, 0), (5000, 0)]), M.MAV_MISSION_DENIED, "FENCE_RADIUS 1000"),
    (waypoint_items(WPS) + [_item(4, M.MAV_CMD_NAV_LOITER_TURNS, p=(1, 0, 10, 0))],
     M.MAV_MISSION_UNSUPPORTED, "not both"),
])
def test_refused_missions_name_the_item_and_result(items, result, needle):
    plan, res, why, _ = build_plan(items, LocalGeo(), fence_radius_m=1000.0)
    assert plan is None and res == result and needle in why


# --- a vehicle --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def vehicle():
    with SitlProcess(VID, "--mission-timeout", "0.2", "--mission-retries", "2",
                     speedup=40.0) as proc:
        yield proc


@pytest.fixture
def gcs(vehicle):
    yield from sitl_gcs(vehicle)


def _download_fields(g):
    return [_fields(m) for m in g.download_mission()]


def test_upload_then_download_identical_local_and_global(gcs):
    items = waypoint_items(WPS)
    assert gcs.upload_mission(items) == M.MAV_MISSION_ACCEPTED
    assert _download_fields(gcs) == [_fields(i) for i in items]
    cur = gcs.wait("MISSION_CURRENT", timeout=3)
    assert cur.total == 4 and cur.mission_state == M.MISSION_STATE_NOT_STARTED
    geo = LocalGeo(0.0, 0.0)
    pts = [geo.to_global(x, y) for x, y in WPS]
    gitems = [MissionItem(i, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                          0.0, 2.0, 0.0, 0.0, round(la * 1e7), round(lo * 1e7), -3.0)
              for i, (la, lo) in enumerate(pts)]
    assert gcs.upload_mission(gitems) == M.MAV_MISSION_ACCEPTED
    assert _download_fields(gcs) == [_fields(i) for i in gitems]
    # the float MISSION_ITEM form of the download gives the same coordinates
    gcs.send(M.MAVLink_mission_request_message(VID, 1, 2, 0))
    m = gcs.wait("MISSION_ITEM", timeout=3)
    assert abs(m.x - gitems[2].x * 1e-7) < 1e-7 and abs(m.y - gitems[2].y * 1e-7) < 1e-7


def _old(g):
    items = waypoint_items(WPS)
    assert g.upload_mission(items) == M.MAV_MISSION_ACCEPTED
    return [_fields(i) for i in items]


def test_out_of_sequence_upload_leaves_the_old_mission(gcs):
    old = _old(gcs)
    new = waypoint_items([(0, 0), (30, 0), (60, 5)])
    gcs.send(M.MAVLink_mission_count_message(VID, 1, 3, 0))
    req = gcs.wait("MISSION_REQUEST_INT", timeout=3)
    assert req.seq == 0
    gcs.send(new[1].int_message(VID, 1))                 # item 1 instead of 0
    ack = gcs.wait("MISSION_ACK", timeout=3)
    assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE
    assert _download_fields(gcs) == old


def test_cancelled_upload_leaves_the_old_mission(gcs):
    old = _old(gcs)
    new = waypoint_items([(0, 0), (30, 0), (60, 5)])
    gcs.send(M.MAVLink_mission_count_message(VID, 1, 3, 0))
    gcs.wait("MISSION_REQUEST_INT", lambda m: m.seq == 0, timeout=3)
    gcs.send(new[0].int_message(VID, 1))
    gcs.wait("MISSION_REQUEST_INT", lambda m: m.seq == 1, timeout=3)
    n = len(gcs.statustexts)
    gcs.send(M.MAVLink_mission_ack_message(VID, 1, M.MAV_MISSION_OPERATION_CANCELLED, 0))
    assert "cancelled by the ground station after 1 of 3" in gcs.wait_statustext(
        "cancelled", since=n)
    assert _download_fields(gcs) == old


def test_partial_upload_times_out_with_retries_and_keeps_the_old_mission(gcs):
    old = _old(gcs)
    new = waypoint_items([(0, 0), (30, 0), (60, 5)])
    gcs.send(M.MAVLink_mission_count_message(VID, 1, 3, 0))
    gcs.wait("MISSION_REQUEST_INT", lambda m: m.seq == 0, timeout=3)
    gcs.send(new[0].int_message(VID, 1))
    requests = 0
    while True:                                          # then say nothing
        m = gcs.wait(("MISSION_REQUEST_INT", "MISSION_ACK"), timeout=3)
        if m.get_type() == "MISSION_ACK":
            break
        assert m.seq == 1
        requests += 1
    assert requests == 1 + 2                             # the request and 2 retries
    assert m.type == M.MAV_MISSION_OPERATION_CANCELLED
    assert _download_fields(gcs) == old


@pytest.mark.parametrize("bad, result", [
    (waypoint_items([(0, 0), (0, 0), (5, 5)]), M.MAV_MISSION_INVALID),
    (waypoint_items([(0, 0)]) + [_item(1, M.MAV_CMD_NAV_LAND)], M.MAV_MISSION_UNSUPPORTED),
    (waypoint_items([(0, 0), (5000, 0)]), M.MAV_MISSION_DENIED),
])
def test_malformed_upload_answers_its_result_and_keeps_the_old_mission(gcs, bad, result):
    old = _old(gcs)
    assert gcs.upload_mission(bad) == result
    assert _download_fields(gcs) == old


def test_nan_item_is_refused_and_counted(gcs):
    old = _old(gcs)
    before = gcs.wait("SYS_STATUS", timeout=3)
    bad = waypoint_items(WPS) + [_item(4, M.MAV_CMD_DO_CHANGE_SPEED, p=(1.0, math.inf, 0, 0))]
    assert gcs.upload_mission(bad) == M.MAV_MISSION_INVALID_PARAM2
    gcs.wait("SYS_STATUS", lambda m: m.errors_count4 > before.errors_count4, timeout=3)
    assert _download_fields(gcs) == old


def test_fence_and_rally_uploads_unsupported_but_clear_all_works(gcs):
    _old(gcs)
    assert gcs.set_mode(3).result == M.MAV_RESULT_ACCEPTED   # PATH_FOLLOWING, with a path
    gcs.send(M.MAVLink_mission_count_message(VID, 1, 1, M.MAV_MISSION_TYPE_FENCE))
    assert gcs.wait("MISSION_ACK", timeout=3).type == M.MAV_MISSION_UNSUPPORTED
    gcs.send(M.MAVLink_mission_clear_all_message(VID, 1, M.MAV_MISSION_TYPE_ALL))
    assert gcs.wait("MISSION_ACK", timeout=3).type == M.MAV_MISSION_ACCEPTED
    assert gcs.download_mission() == []
    gcs.wait("MISSION_CURRENT", lambda m: m.total == 0
             and m.mission_state == M.MISSION_STATE_NO_MISSION, timeout=3)
    assert gcs.arm(True).result == M.MAV_RESULT_DENIED       # PF again has no path


def test_follow_a_waypoint_path_to_the_end(gcs):
    """Upload, select PF, arm, start: the cross-track error falls below 0.1 m, every
    waypoint is reached in order and the vehicle holds at the end."""
    _old(gcs)
    assert gcs.set_mode(3).result == M.MAV_RESULT_ACCEPTED
    assert gcs.arm(True).result == M.MAV_RESULT_ACCEPTED
    assert gcs.command_long(M.MAV_CMD_MISSION_START).result == M.MAV_RESULT_ACCEPTED
    reached = []
    best = math.inf
    while True:
        m = gcs.wait(("NAV_CONTROLLER_OUTPUT", "MISSION_ITEM_REACHED"), timeout=5)
        if m.get_type() == "MISSION_ITEM_REACHED":
            reached.append(m.seq)
            continue
        best = min(best, abs(m.xtrack_error))
        if best < 0.1:
            break
    assert best < 0.1
    cur = gcs.wait("MISSION_CURRENT", timeout=3)
    assert cur.mission_state == M.MISSION_STATE_ACTIVE and cur.mission_mode == 1
    while len(reached) < 4:
        reached.append(gcs.wait("MISSION_ITEM_REACHED", timeout=15).seq)
    assert reached == [0, 1, 2, 3]
    gcs.wait_statustext("Mission complete", timeout=5)
    gcs.wait("HEARTBEAT", lambda m: m.custom_mode == 16, timeout=3)     # HOLD
    gcs.wait("MISSION_CURRENT", lambda m: m.mission_state == M.MISSION_STATE_COMPLETE,
             timeout=3)


def test_set_current_moves_the_target_to_that_leg(gcs):
    _old(gcs)
    gcs.send(M.MAVLink_mission_set_current_message(VID, 1, 2))
    gcs.wait("MISSION_CURRENT", lambda m: m.seq == 2, timeout=3)
    ack = gcs.command_long(M.MAV_CMD_DO_SET_MISSION_CURRENT, 3.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    gcs.wait("MISSION_CURRENT", lambda m: m.seq == 3, timeout=3)
    assert gcs.command_long(M.MAV_CMD_DO_SET_MISSION_CURRENT, 9.0).result == M.MAV_RESULT_DENIED


def test_loiter_circle_at_the_item_speed(gcs):
    """NAV_LOITER_TURNS 20 m north of the vehicle, radius 12 m, after DO_CHANGE_SPEED
    0.8 m/s: the vehicle ends up on the circle, moving at 0.8 m/s."""
    here = gcs.wait("LOCAL_POSITION_NED", timeout=3)
    cx, cy = here.x + 20.0, here.y
    items = [_item(0, M.MAV_CMD_DO_CHANGE_SPEED, frame=M.MAV_FRAME_MISSION, p=(1, 0.8, -1, 0)),
             _item(1, M.MAV_CMD_NAV_LOITER_TURNS, p=(0.0, 0.0, 12.0, 0.0),
                   x=round(cx * 1e4), y=round(cy * 1e4))]
    assert gcs.upload_mission(items) == M.MAV_MISSION_ACCEPTED
    assert abs(gcs.param_get("CRUISE_SPEED").param_value - 0.8) < 1e-6
    assert gcs.set_mode(3).result == M.MAV_RESULT_ACCEPTED
    assert gcs.arm(True).result == M.MAV_RESULT_ACCEPTED
    t0 = gcs.wait("LOCAL_POSITION_NED", timeout=3).time_boot_ms
    while True:
        m = gcs.wait("LOCAL_POSITION_NED", timeout=3)
        if m.time_boot_ms > t0 + 120_000:
            break
    radius = math.hypot(m.x - cx, m.y - cy)
    speed = math.hypot(m.vx, m.vy)
    assert abs(radius - 12.0) < 0.2, radius
    assert abs(speed - 0.8) < 0.05, speed
