"""Ground-station client (comms.gcs) against in-process fake vehicles.

The fake vehicle is the real vehicle-side MAVLink endpoint (comms.mavlink.VehicleEndpoint)
with a minimal handler, served from a thread on loopback; hooks drop chosen frames in
either direction to exercise the retries of each protocol. The real SITL process is
exercised in tests/test_gcs_sitl.py.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time

import pytest

pytest.importorskip("pymavlink")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from comms.gcs import (CommandError, GroundStation, LinkState, MissionTransferError,  # noqa: E402
                       ParamError, TlogWriter, Timing, UnreachableError, mission_result_name,
                       waypoint_items)
from comms.mavlink import CommandReply, VehicleEndpoint  # noqa: E402
from comms.mavlink_codec import VehicleSnapshot  # noqa: E402
from comms.mavlink_mission import MissionItem  # noqa: E402
from comms.mavlink_params import ParamSpec, ParamTable, ParamType  # noqa: E402

from _support import heartbeat_period  # noqa: E402

FAST = Timing(command_timeout_s=0.15, command_retries=3, param_timeout_s=0.2, param_retries=3,
              mission_timeout_s=0.3, mission_item_timeout_s=0.1, mission_retries=5,
              statustext_grace_s=0.2)


class FakeHandler:
    def __init__(self) -> None:
        self.mode = 0
        self.armed = False
        self.path_ok = False
        self.executed: list[int] = []
        self.t = 0.0

    def snapshot(self) -> VehicleSnapshot:
        return VehicleSnapshot(time_s=self.t, unix_time_us=int(time.time() * 1e6),
                               custom_mode=self.mode, mode_flags=0, armed=self.armed,
                               system_state=mavlink.MAV_STATE_STANDBY, x_m=1.0, y_m=2.0,
                               psi_rad=0.5, u_m_s=1.0, v_m_s=0.0, r_rad_s=0.0, vn_m_s=1.0,
                               ve_m_s=0.0, path_param=3.0)

    def on_command(self, req) -> CommandReply:
        self.executed.append(req.command)
        if req.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if req.params[0] == 1.0 and not self.path_ok:
                return CommandReply(mavlink.MAV_RESULT_DENIED, "Arming denied: no path loaded")
            self.armed = req.params[0] == 1.0
            return CommandReply(mavlink.MAV_RESULT_ACCEPTED)
        if req.command == mavlink.MAV_CMD_DO_SET_MODE:
            self.mode = int(req.params[1])
            return CommandReply(mavlink.MAV_RESULT_ACCEPTED)
        return CommandReply(mavlink.MAV_RESULT_UNSUPPORTED, "unsupported")

    def on_heartbeat(self, sysid, compid, mav_type) -> None:
        pass

    def mission_install(self, items):
        if any(it.command == mavlink.MAV_CMD_NAV_LAND for it in items):
            return mavlink.MAV_MISSION_UNSUPPORTED, "no landing under water"
        self.path_ok = bool(items)
        return mavlink.MAV_MISSION_ACCEPTED, ""

    def mission_set_current(self, seq):
        return None


class DroppingEndpoint(VehicleEndpoint):
    """Drops incoming frames of a type (``drop_in``) and outgoing ones (``drop_out``),
    each a dict type -> count still to drop."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.drop_in: dict[str, int] = {}
        self.drop_out: dict[str, int] = {}
        self.seen_in: list[tuple[str, int]] = []

    def handle_datagram(self, data, addr) -> None:
        p = mavlink.MAVLink(None)
        p.robust_parsing = True
        try:
            msgs = p.parse_buffer(data) or []
        except Exception:
            msgs = []
        for m in msgs:
            t = m.get_type()
            self.seen_in.append((t, getattr(m, "confirmation", -1)))
            if self.drop_in.get(t, 0) > 0:
                self.drop_in[t] -= 1
                return
        super().handle_datagram(data, addr)

    def _pack(self, msg) -> bytes:
        return super()._pack(msg)

    def send_to(self, msg, peer) -> None:
        t = msg.get_type() if hasattr(msg, "get_type") else msg.name
        if self.drop_out.get(t, 0) > 0:
            self.drop_out[t] -= 1
            return
        super().send_to(msg, peer)


class FakeVehicle:
    """A vehicle endpoint served from a thread: sim time = speedup x wall time."""

    def __init__(self, sysid: int, speedup: float = 10.0) -> None:
        self.handler = FakeHandler()
        specs = [ParamSpec("PF_K1", ParamType.REAL32, 1.5, 0.0, 10.0, "1/s", "gain"),
                 ParamSpec("FS_ACTION", ParamType.INT32, 0, 0, 2, "enum", "action",
                           ("warn", "hold", "abort")),
                 ParamSpec("SPEED", ParamType.REAL32, 1.0, 0.0, 5.0, "m/s", "speed")]
        self.params = ParamTable(specs)
        self.ep = DroppingEndpoint(sysid, self.handler, self.params,
                                   listen="udpin:127.0.0.1:0", mission_timeout_s=0.1,
                                   mission_retries=5)
        self.port = self.ep.port
        self.speedup = speedup
        self.running = threading.Event()
        self.running.set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        t0 = time.monotonic()
        dt = 0.02
        k = 0
        while not self._stop.is_set():
            k += 1
            deadline = t0 + k * dt / self.speedup
            if self.running.is_set():
                self.handler.t = k * dt
                self.ep.send_due(self.handler.t)
                self.ep.service(deadline)
            else:
                self._stop.wait(max(0.0, deadline - time.monotonic()))

    def __enter__(self) -> "FakeVehicle":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5)
        self.ep.close()


@pytest.fixture
def fleet():
    vs = [FakeVehicle(1), FakeVehicle(2)]
    for v in vs:
        v.__enter__()
    gcs = GroundStation({v.ep.sysid: ("127.0.0.1", v.port) for v in vs}, timing=FAST,
                        heartbeat_hz=20.0)
    gcs.start()
    try:
        gcs.wait_heartbeats(timeout=5.0)
        yield gcs, vs
    finally:
        gcs.close()
        for v in vs:
            v.__exit__()


def test_heartbeat_state_and_telemetry(fleet):
    gcs, vs = fleet
    link = gcs.vehicle(1)
    assert link.state is LinkState.OK
    m = gcs.wait_message(2, "LOCAL_POSITION_NED", 2.0)
    assert m is not None and m.x == pytest.approx(1.0) and m.y == pytest.approx(2.0)
    m = gcs.wait_message(1, "NAMED_VALUE_FLOAT", 2.0, lambda m: m.name == "PATH_TAU")
    assert m.value == pytest.approx(3.0)
    # heartbeats at 1 Hz of sim time at speed-up 10: a wall period near 0.1 s
    assert 0.05 < heartbeat_period(gcs, 1, intervals=4, timeout_s=3.0) < 0.2
    assert link.link_quality() == pytest.approx(1.0, abs=0.02)


def test_command_refused_names_vehicle_and_reason(fleet):
    gcs, vs = fleet
    with pytest.raises(CommandError) as ei:
        gcs.arm(1)
    msg = str(ei.value)
    assert "vehicle 1" in msg and "DENIED" in msg and "no path loaded" in msg
    assert ei.value.result.attempts == 1


def test_command_retry_after_lost_command(fleet):
    gcs, vs = fleet
    vs[0].ep.drop_in["COMMAND_LONG"] = 2
    res = gcs.set_mode(1, 3)
    assert res.accepted and res.attempts == 3
    confs = [c for t, c in vs[0].ep.seen_in if t == "COMMAND_LONG"]
    assert confs[-3:] == [0, 1, 2]
    assert vs[0].handler.mode == 3


def test_command_retry_after_lost_ack_executes_once(fleet):
    gcs, vs = fleet
    vs[0].ep.drop_out["COMMAND_ACK"] = 1
    n0 = vs[0].handler.executed.count(mavlink.MAV_CMD_DO_SET_MODE)
    res = gcs.set_mode(1, 4)
    assert res.accepted and res.attempts == 2
    assert vs[0].handler.executed.count(mavlink.MAV_CMD_DO_SET_MODE) == n0 + 1
    assert vs[0].ep.counters.duplicates == 1


def test_command_no_ack_gives_up_after_retries(fleet):
    gcs, vs = fleet
    vs[1].ep.drop_in["COMMAND_LONG"] = 10
    res = gcs.command_long(2, mavlink.MAV_CMD_DO_SET_MODE, (1, 2))
    assert res.result is None and res.attempts == FAST.command_retries + 1
    assert "vehicle 2" in res.describe() and "no acknowledgement" in res.describe()


def test_unsupported_command(fleet):
    gcs, vs = fleet
    res = gcs.command_long(1, mavlink.MAV_CMD_NAV_LAND)
    assert res.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_params_list_get_set_and_refusal(fleet):
    gcs, vs = fleet
    vs[0].ep.drop_out["PARAM_VALUE"] = 1      # one lost in the list: re-read by index
    params = gcs.param_list(1)
    assert list(params) == ["PF_K1", "FS_ACTION", "SPEED"]
    assert params["PF_K1"].value == pytest.approx(1.5)
    assert gcs.param_get(1, "SPEED").value == pytest.approx(1.0)
    pv = gcs.param_set(1, "PF_K1", 2.25)
    assert pv.value == pytest.approx(2.25) and vs[0].params.get("PF_K1") == 2.25
    pv = gcs.param_set(1, "FS_ACTION", 2)
    assert pv.value == 2 and pv.ptype == mavlink.MAV_PARAM_TYPE_INT32
    with pytest.raises(ParamError) as ei:
        gcs.param_set(1, "PF_K1", 50.0)
    msg = str(ei.value)
    assert "vehicle 1" in msg and "kept 2.25" in msg and "out of range" in msg
    with pytest.raises(ParamError, match="NOPE"):
        gcs.param_get(1, "NOPE")


def test_param_set_retry_after_lost_set(fleet):
    gcs, vs = fleet
    vs[1].ep.drop_in["PARAM_SET"] = 1
    pv = gcs.param_set(2, "SPEED", 2.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert pv.value == 2.0


def test_mission_upload_download_clear(fleet):
    gcs, vs = fleet
    items = waypoint_items([(0.0, 0.0), (10.0, 0.0), (10.0, 12.5)], speed_m_s=1.2)
    gcs.mission_upload(1, items)
    back = gcs.mission_download(1)
    assert back == items
    assert vs[0].handler.path_ok
    gcs.mission_clear(1)
    assert gcs.mission_download(1) == []


def test_mission_upload_with_lost_items_and_requests(fleet):
    gcs, vs = fleet
    items = waypoint_items([(0.0, 0.0), (5.0, 5.0), (9.0, 1.0), (14.0, 3.0)])
    vs[1].ep.drop_in["MISSION_ITEM_INT"] = 1
    vs[1].ep.drop_out["MISSION_REQUEST_INT"] = 1
    gcs.mission_upload(2, items)
    vs[1].ep.drop_out["MISSION_ITEM_INT"] = 2      # lost during the download: re-requested
    assert gcs.mission_download(2) == items


def test_mission_refused_keeps_result(fleet):
    gcs, vs = fleet
    bad = [MissionItem(0, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_LAND, 0, 1,
                       0.0, 0.0, 0.0, 0.0, 0, 0, 0.0)]
    with pytest.raises(MissionTransferError) as ei:
        gcs.mission_upload(1, bad)
    assert ei.value.result == mavlink.MAV_MISSION_UNSUPPORTED
    assert "vehicle 1" in str(ei.value) and "MAV_MISSION_UNSUPPORTED" in str(ei.value)
    assert mission_result_name(13) == "MAV_MISSION_INVALID_SEQUENCE"


def test_message_interval_changes_rate(fleet):
    gcs, vs = fleet
    gcs.set_message_interval(1, mavlink.MAVLINK_MSG_ID_ATTITUDE, None)
    assert vs[0].ep.interval_s[mavlink.MAVLINK_MSG_ID_ATTITUDE] is None
    gcs.set_message_interval(1, mavlink.MAVLINK_MSG_ID_ATTITUDE, 25.0)
    assert vs[0].ep.interval_s[mavlink.MAVLINK_MSG_ID_ATTITUDE] == pytest.approx(0.04)
    m = gcs.request_message(1, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert m.get_type() == "AUTOPILOT_VERSION"


def test_frozen_vehicle_lost_within_two_periods_and_regained(fleet):
    gcs, vs = fleet
    link = gcs.vehicle(2)
    events: list[tuple[int, LinkState, float]] = []
    ev = threading.Event()

    def on_change(sysid, old, new):
        events.append((sysid, new, time.monotonic()))
        ev.set()

    gcs.on_link_change(on_change)
    period = heartbeat_period(gcs, 2, intervals=5, timeout_s=3.0)
    vs[1].running.clear()                       # freeze
    assert ev.wait(5.0)
    sysid, state, t_lost = events[0]
    assert (sysid, state) == (2, LinkState.LOST)
    silence = t_lost - link.last_heartbeat_wall
    assert silence <= 2.0 * period, (silence, period)
    assert gcs.vehicle(1).state is LinkState.OK      # the other one carries on
    ev.clear()
    vs[1].running.set()                         # thaw
    assert ev.wait(5.0)
    assert events[-1][:2] == (2, LinkState.OK) and link.lost_count == 1


def test_unreachable_vehicle_named():
    with GroundStation({7: ("127.0.0.1", 9)}, timing=FAST) as gcs:
        with pytest.raises(UnreachableError) as ei:
            gcs.wait_heartbeats(timeout=0.3)
    assert "vehicle 7" in str(ei.value) and "127.0.0.1:9" in str(ei.value)


def test_bad_datagrams_counted_not_raised():
    with GroundStation([3]) as gcs:
        assert gcs.handle_datagram(b"\xfd\x09garbage" + bytes(range(40))) == 0
        assert gcs.handle_datagram(os.urandom(300)) >= 0
        assert gcs.rx_bad >= 1


def test_tlog_readable_by_mavlogdump(fleet, tmp_path):
    gcs, vs = fleet
    path = tmp_path / "x.tlog"
    w = TlogWriter(path)
    gcs.add_listener(lambda sysid, m, t: w.write(m.get_msgbuf()))
    for _ in range(3):
        assert gcs.wait_message(1, "HEARTBEAT", 2.0) is not None
    w.close()
    conn = mavutil.mavlink_connection(str(path))
    types = []
    while True:
        m = conn.recv_match()
        if m is None:
            break
        types.append(m.get_type())
    conn.close()
    assert types.count("HEARTBEAT") >= 3
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types",
                          "HEARTBEAT", str(path)], capture_output=True, text=True, timeout=60)
    if out.returncode != 0 and "No module named" in out.stderr:
        pytest.skip("mavlogdump not importable as a module")
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("HEARTBEAT") >= 3


def test_gcs_tlog_dir_both_directions(tmp_path):
    with FakeVehicle(4) as v:
        with GroundStation({4: ("127.0.0.1", v.port)}, tlog_dir=tmp_path, timing=FAST,
                           heartbeat_hz=10) as gcs:
            gcs.wait_heartbeats(timeout=5.0)
            gcs.set_mode(4, 1)
    conn = mavutil.mavlink_connection(str(tmp_path / "vehicle_4.tlog"))
    seen = set()
    while True:
        m = conn.recv_match()
        if m is None:
            break
        seen.add((m.get_srcSystem(), m.get_type()))
    conn.close()
    assert (4, "HEARTBEAT") in seen and (4, "COMMAND_ACK") in seen
    assert (255, "COMMAND_LONG") in seen and (255, "HEARTBEAT") in seen


def test_timing_validation():
    with pytest.raises(ValueError, match="command_timeout_s"):
        Timing(command_timeout_s=0)
    with pytest.raises(ValueError, match="mission_retries"):
        Timing(mission_retries=-1)
    with pytest.raises(ValueError, match="vehicle id"):
        GroundStation([0])
