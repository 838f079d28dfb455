"""Ground-station client (comms.gcs) against real SITL processes on loopback.

Two ``python -m vehicle_sim`` processes at speed-up 10 on free ports, one GroundStation
socket for both; every wait has a deadline, every process is stopped on every exit path.
"""
from __future__ import annotations

import signal
import threading
import time

import pytest

pytest.importorskip("pymavlink")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from autopilot.loop import Mode  # noqa: E402
from comms.gcs import (CommandError, GroundStation, LinkState, ParamError,  # noqa: E402
                       waypoint_items)
from vehicle_sim.process import SitlProcess  # noqa: E402

from _support import heartbeat_period, kinematic_mission, write_mission  # noqa: E402

MISSION = kinematic_mission("gcs-sitl", 60.0,
                            [(1, 0.0, -3.0, {"psi": 0.0, "u": 1.0}),
                             (2, 0.0, 3.0, {"psi": 0.0, "u": 1.0})],
                            path="""
                                start_m = [0.0, 0.0]
                                heading_rad = 0.0
                            """)

SPEEDUP = 10.0


@pytest.fixture(scope="module")
def sitls(tmp_path_factory):
    path = write_mission(tmp_path_factory.mktemp("gcs_sitl") / "m.toml", MISSION)
    procs = [SitlProcess(i, "--mission", str(path), speedup=SPEEDUP) for i in (1, 2)]
    try:
        for p in procs:
            p.start()
        gcs = GroundStation({p.vehicle_id: p.addr for p in procs}, heartbeat_hz=SPEEDUP)
        with gcs:
            gcs.wait_heartbeats(timeout=15.0)
            yield gcs, procs
    finally:
        for p in procs:
            p.stop()


def test_identity_and_telemetry(sitls):
    gcs, procs = sitls
    for vid in (1, 2):
        v = gcs.vehicle(vid)
        assert v.state is LinkState.OK
        assert v.mav_type == mavlink.MAV_TYPE_SUBMARINE
    m = gcs.wait_message(2, "LOCAL_POSITION_NED", 3.0)
    assert m is not None and m.y == pytest.approx(3.0, abs=0.01)


def test_params_against_sitl(sitls):
    gcs, _ = sitls
    params = gcs.param_list(1)
    assert "CRUISE_SPEED" in params and "FS_GCS_TIMEOUT" in params
    assert params["CRUISE_SPEED"].count == len(params)
    pv = gcs.param_set(1, "FS_GCS_TIMEOUT", 7.5)
    assert pv.value == pytest.approx(7.5)
    assert gcs.param_get(1, "FS_GCS_TIMEOUT").value == pytest.approx(7.5)
    with pytest.raises(ParamError) as ei:
        gcs.param_set(1, "CRUISE_SPEED", 50.0)
    assert "vehicle 1" in str(ei.value) and "out of range" in str(ei.value)
    assert gcs.param_get(1, "CRUISE_SPEED").value == pytest.approx(1.0)


def test_arm_start_and_converge(sitls):
    gcs, _ = sitls
    gcs.set_mode(1, Mode.PATH_FOLLOWING)
    gcs.arm(1)
    gcs.mission_start(1)
    m = gcs.wait_message(1, "NAV_CONTROLLER_OUTPUT", 30.0,
                         lambda m: abs(m.xtrack_error) < 0.1 and m.xtrack_error != 0.0)
    assert m is not None, "cross-track error never fell below 0.1 m"
    hb = gcs.wait_message(1, "HEARTBEAT", 2.0)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == Mode.PATH_FOLLOWING.value
    gcs.disarm(1)
    hb = gcs.wait_message(1, "HEARTBEAT", 2.0, lambda m: not m.base_mode & 128)
    assert hb is not None


def test_mission_roundtrip_and_refusal(sitls):
    gcs, _ = sitls
    items = waypoint_items([(0.0, 0.0), (20.0, 0.0), (20.0, 20.0)], speed_m_s=0.8)
    gcs.mission_upload(2, items)
    assert gcs.mission_download(2) == items
    gcs.set_mode(2, Mode.ABORT)
    with pytest.raises(CommandError) as ei:
        gcs.arm(2)
    assert "vehicle 2" in str(ei.value) and "DENIED" in str(ei.value) and "ABORT" in str(ei.value)
    gcs.set_mode(2, Mode.HOLD)


def test_killed_vehicle_lost_within_two_periods(sitls):
    gcs, procs = sitls
    link = gcs.vehicle(2)
    got = threading.Event()
    when: list[float] = []

    def on_change(sysid, old, new):
        if sysid == 2 and new is LinkState.LOST:
            when.append(time.monotonic())
            got.set()

    gcs.on_link_change(on_change)
    period = heartbeat_period(gcs, 2, intervals=8, timeout_s=5.0)
    assert period == pytest.approx(1.0 / SPEEDUP, rel=0.3)
    procs[1].proc.send_signal(signal.SIGKILL)
    assert got.wait(5.0)
    silence = when[0] - link.last_heartbeat_wall
    assert silence <= 2.0 * period, (silence, period)
    assert gcs.vehicle(1).state is LinkState.OK
    assert gcs.wait_message(1, "HEARTBEAT", 1.0) is not None
