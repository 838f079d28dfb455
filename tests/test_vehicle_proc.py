"""A coordinated SITL vehicle in process: a :class:`vehicle_sim.sitl.Sitl` with its
:class:`vehicle_sim.fleet_link.FleetLink` stepped directly, with a recording transport in
place of zenoh; what arrives goes through the acoustic channel model at this receiver."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

pytest.importorskip("zenoh")

from autopilot.loop import Mode  # noqa: E402
from comms.channel import DropCause  # noqa: E402
from comms.coordination import CoordRecord, encode  # noqa: E402
from comms.mavlink import CommandRequest  # noqa: E402
from comms.mavlink_codec import mavlink as M  # noqa: E402
from comms.zenoh_transport import Received, RecordKind  # noqa: E402
from vehicle_sim.mission import load_mission  # noqa: E402
from vehicle_sim.__main__ import build_setup  # noqa: E402
from vehicle_sim.fleet_link import FleetLink  # noqa: E402
from vehicle_sim.sitl import Sitl, SitlSettings  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


class _Transport:
    def __init__(self):
        self.sent = []

    def publish(self, rec, *, truth_xy=None):
        self.sent.append((rec, truth_xy))
        return 16


def _vehicle(tmp_path, vid: int, channel: str):
    text = (ROOT / "examples" / "fleet_pipeline.toml").read_text()
    head, tail = text.split("[channel]\n", 1)
    text = head + "[channel]\n" + channel + "\n" + tail.replace("message_period_s = 2.0", "", 1)
    f = tmp_path / "m.toml"
    f.write_text(text)
    mission = load_mission(f)
    spec = mission.vehicle(vid)
    cs = mission.coordination
    coord = FleetLink(vid, cs.graph.neighbours(vid), cs.channel.link, mission.seed,
                      speedup=0.0)
    tr = _Transport()
    coord.transport = tr
    setup = build_setup(mission, spec, has_path=True, coordinated=True, link=coord)
    s = Sitl(setup, SitlSettings(sysid=vid, listen="udpin:127.0.0.1:0", speedup=0.0))
    s.endpoint.statustext = lambda sev, text: None
    # as the supervisor does: IDLE, arm, MISSION_START (which enters COORDINATED)
    for cmd, p in ((M.MAV_CMD_DO_SET_MODE, (1.0, float(Mode.IDLE.value))),
                   (M.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)), (M.MAV_CMD_MISSION_START, ())):
        r = s.on_command(CommandRequest(cmd, p + (0.0,) * (7 - len(p)), (255, 190)))
        assert r.result == M.MAV_RESULT_ACCEPTED, r
    assert s.mode is Mode.COORDINATED
    return s, coord, tr


def _heard(coord, sender: int, seq: int, t: float, truth):
    rec = CoordRecord.at(sender, seq, t, 5.0)
    coord.on_record(Received(RecordKind.COORD, rec, f"fleet/fleet-pipeline/{sender}/coord",
                             encode(rec), time.monotonic(), truth))


def test_range_limit_uses_the_senders_attached_true_position(tmp_path):
    """AUV1 starts at (30, -30); with range_m = 15 a record from AUV2 sent at (20, -30)
    (10 m away) is delivered, one sent from (100, -30) (70 m) is dropped as RANGE, and one
    without the attachment counts as in range. AUV1's own records carry its position."""
    s, coord, tr = _vehicle(tmp_path, 1, "message_period_s = 2.0\nrange_m = 15.0")
    try:
        s.step()
        v = s.vehicle
        assert v.coord is not None and v.task.coordination.neighbours == (2,)
        _heard(coord, 2, 1, 0.0, (20.0, -30.0))
        s.step()
        _heard(coord, 2, 2, s.t, (100.0, -30.0))
        s.step()
        _heard(coord, 2, 3, s.t, None)
        for _ in range(10):
            s.step()
        st = coord.channel.totals(receiver=1)
        assert st.sent == 3 and st.dropped[DropCause.RANGE] == 1 and st.delivered == 2, st
        # the table admitted the newest delivered one (seq 3), never the dropped seq 2
        e = v.coord.table.entry(2)
        assert e.seq == 3 and e.accepted == 2 and e.value == 5.0
        # what AUV1 published (period 2 s, phase 0: at t = 0) carries its true position
        assert tr.sent and tr.sent[0][1] is not None
        x, y = tr.sent[0][1]
        assert abs(x - 30.0) < 0.5 and abs(y + 30.0) < 0.5
    finally:
        s.endpoint.close()
