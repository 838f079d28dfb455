"""MAVSDK-Python (the ``mavsdk`` wheel, 4.x: libmavsdk in process, no mavsdk_server)
driving one auv-sitl vehicle; run as a child process by tests/test_peers.py, so that a
crash of the C++ library cannot take pytest with it.

``python _peer_mavsdk.py PORT SYSID``: connects with ``udpout://127.0.0.1:PORT`` (MAVSDK
speaks first, the vehicle answers the address it heard from) and prints one JSON object
per step on stdout: ``{"step": name, ...figures}``; a failed call gives ``"error"``. Mode
changes the test needs to observe through MAVSDK are made with a comms.gcs session beside
it (MAVSDK cannot set this vehicle's modes: see tests/test_peers.py).
"""
from __future__ import annotations

import json
import sys
import time

from mavsdk.component_type import ComponentType
from mavsdk.mavsdk import Configuration, Mavsdk
from mavsdk.plugins.action.action import Action
from mavsdk.plugins.mission.mission import Mission, MissionItem, MissionPlan
from mavsdk.plugins.param.param import Param
from mavsdk.plugins.telemetry.telemetry import Telemetry

from comms.gcs import vehicle_session

#: Waypoints, degrees: 20 m north of home, then 20 m east of that (home 0, 0).
WAYPOINTS = ((0.00018, 0.0), (0.00018, 0.00018))
#: Our custom modes and what MAVSDK should decode them as (copter table, docs/mavlink.md).
MODES = (16, 19, 9)


def out(step: str, **kw) -> None:
    print(json.dumps({"step": step, **kw}), flush=True)


def attempt(step: str, fn, **kw) -> object:
    try:
        r = fn()
    except Exception as exc:      # MAVSDK raises its *Error types with the result name
        out(step, error=str(exc), **kw)
        return None
    out(step, result=str(r), **kw)
    return r


def wait_for(fn, want, timeout_s: float = 5.0):
    """Poll ``fn()`` until it returns ``want`` (or the deadline); its last value."""
    deadline = time.monotonic() + timeout_s
    v = fn()
    while v != want and time.monotonic() < deadline:
        time.sleep(0.05)
        v = fn()
    return v


def wait_change(fn, old, timeout_s: float = 3.0):
    """Poll ``fn()`` until it differs from ``old`` (or the deadline); its last value."""
    deadline = time.monotonic() + timeout_s
    v = fn()
    while v == old and time.monotonic() < deadline:
        time.sleep(0.05)
        v = fn()
    return v


def main() -> int:
    port, sysid = int(sys.argv[1]), int(sys.argv[2])
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        m.add_any_connection(f"udpout://127.0.0.1:{port}")
        s = m.first_autopilot(15.0)
        if s is None:
            out("connect", error="no autopilot within 15 s")
            return 1
        out("connect", sysid=s.get_system_id(), autopilot=int(s.autopilot_type()),
            vehicle=int(s.vehicle_type()), version=m.version())
        param, action, mission, tel = Param(s), Action(s), Mission(s), Telemetry(s)
        allp = param.get_all_params()
        out("list", ints={p.name: p.value for p in allp.int_params},
            floats={p.name: p.value for p in allp.float_params})
        attempt("set_int", lambda: param.set_param_int("FS_GCS_ACTION", 2))
        attempt("get_int", lambda: param.get_param_int("FS_GCS_ACTION"))
        attempt("set_float", lambda: param.set_param_float("FS_GCS_TIMEOUT", 6.5))
        attempt("get_float", lambda: param.get_param_float("FS_GCS_TIMEOUT"))
        attempt("set_int_back", lambda: param.set_param_int("FS_GCS_ACTION", 0))
        wait_for(lambda: tel.health().is_armable, True, 3.0)    # after a SYS_STATUS
        h = tel.health()
        out("health", is_armable=h.is_armable, is_home_position_ok=h.is_home_position_ok,
            is_local_position_ok=h.is_local_position_ok,
            is_global_position_ok=h.is_global_position_ok)
        home = tel.home()
        out("home", lat=home.latitude_deg, lon=home.longitude_deg)
        items = [MissionItem(latitude_deg=la, longitude_deg=lo, relative_altitude_m=0.0,
                             is_fly_through=True) for la, lo in WAYPOINTS]
        attempt("upload", lambda: mission.upload_mission(MissionPlan(items)))
        plan = attempt("download", mission.download_mission)
        if plan is not None:
            out("downloaded", items=[[it.latitude_deg, it.longitude_deg]
                                     for it in plan.mission_items])
        # modes set beside MAVSDK, read back through it
        with vehicle_session(("127.0.0.1", port), sysid, heartbeat_hz=2) as g:
            g.wait("HEARTBEAT", timeout=5)
            seen = {}
            name = tel.flight_mode().name
            for mode in MODES + (3, 4):       # each decodes differently from the one before
                ack = g.set_mode(mode)
                g.wait("HEARTBEAT", lambda hb, mode=mode: hb.custom_mode == mode, timeout=5)
                name = wait_change(lambda: tel.flight_mode().name, name)
                seen[mode] = [int(ack.result), name]
            out("modes", seen=seen)
            g.set_mode(16)
            g.wait("HEARTBEAT", lambda hb: hb.custom_mode == 16, timeout=5)
        attempt("arm", action.arm)
        out("armed", armed=wait_for(tel.armed, True))
        name = tel.flight_mode().name
        if attempt("start_mission", mission.start_mission) is not None:
            name = wait_change(lambda: tel.flight_mode().name, name)
        out("after_start", flight_mode=name)
        if attempt("hold", action.hold) is not None:
            name = wait_change(lambda: tel.flight_mode().name, name)
        out("after_hold", flight_mode=name)
        attempt("disarm", action.disarm)
        out("disarmed", armed=wait_for(tel.armed, False))
        attempt("clear", mission.clear_mission)
        plan = attempt("download_after_clear", mission.download_mission)
        if plan is not None:
            out("downloaded_after_clear", items=len(plan.mission_items))
        out("done")
        return 0
    finally:
        m.destroy()


if __name__ == "__main__":
    sys.exit(main())
