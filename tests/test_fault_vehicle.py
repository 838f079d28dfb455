"""Fault injection at one vehicle (issue 11, the vehicle's side): SIGTERM storms, the most
costly datagrams, command floods, spoofed peers, and the counters of refused input.

Most tests drive a real :class:`vehicle_sim.sitl.Sitl` in this process on a fake wall
clock, feeding datagrams straight to its endpoint's ``handle_datagram`` (as the socket
would) and reading the replies from real loopback sockets: the figures (frames handled,
replies, bytes, counters) are then exact, whatever the machine's load. Two use real
``auv-sitl`` processes: the SIGTERM storms and the spoofed peers against a ground
station's telemetry. The timed acceptance figures (late control steps and the
PARAM_REQUEST_READ latency under a 1000-datagram/s flood) are measured by
``bench/soak.py --flood`` and reported in RELIABILITY.md, not asserted here.
"""
from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from comms.gcs import vehicle_session
from comms.mavlink import VehicleEndpoint
from comms.mavlink_limits import LinkLimits
from comms.mavlink_codec import STREAM_BY_ID, mavlink
from vehicle_sim.__main__ import build_setup, default_mission
from vehicle_sim.mission import parse_mission
from vehicle_sim.process import SitlProcess
from vehicle_sim.sitl import Sitl, SitlSettings

M = mavlink
VID = 7


def _sys_status(snap):
    """The SYS_STATUS the vehicle would send for ``snap``, as a one-item list."""
    return STREAM_BY_ID[M.MAVLINK_MSG_ID_SYS_STATUS].encode(snap, None)
LIMITS = LinkLimits()
#: The 12 bytes of the issue: a MAVLink 2 frame of unknown message id 0xabcdef.
UNKNOWN_ID_FRAME = bytes.fromhex("fd000000 00c8beef cdab0000".replace(" ", ""))
#: Message types the vehicle sends as telemetry (broadcast), not as a reply.
TELEMETRY = {"HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME", "ATTITUDE", "LOCAL_POSITION_NED",
             "GLOBAL_POSITION_INT", "NAV_CONTROLLER_OUTPUT", "SERVO_OUTPUT_RAW",
             "MISSION_CURRENT", "NAMED_VALUE_FLOAT", "NAMED_VALUE_INT", "VFR_HUD",
             "STATUSTEXT"}


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


class Station:
    """A loopback UDP socket standing for a sender: it packs frames (system 255 or
    ``sysid``) and counts what the vehicle sent back, by message type."""

    def __init__(self, sysid: int = 255) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.addr = self.sock.getsockname()
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True
        self.bytes_by_type: dict[str, int] = {}
        self.msgs: list = []
        self.sent_bytes = 0

    def frame(self, msg) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return buf

    def send(self, ep: VehicleEndpoint, data: bytes) -> None:
        self.sent_bytes += len(data)
        ep.handle_datagram(data, self.addr)

    def drain(self) -> list:
        new = []
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                break
            for m in self.parser.parse_buffer(data) or []:
                t = m.get_type()
                self.bytes_by_type[t] = self.bytes_by_type.get(t, 0) + len(m.get_msgbuf())
                new.append(m)
        self.msgs.extend(new)
        return new

    def reply_bytes(self) -> int:
        return sum(n for t, n in self.bytes_by_type.items() if t not in TELEMETRY)

    def of_type(self, t: str) -> list:
        return [m for m in self.msgs if m.get_type() == t]

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def rig():
    """A default vehicle (no path) on a fake wall clock, and a ground station that has
    sent its HEARTBEAT."""
    clock = FakeClock()
    mission = parse_mission(default_mission(VID))
    setup = build_setup(mission, mission.vehicle(VID), has_path=False)
    s = Sitl(setup, SitlSettings(sysid=VID, listen="udpin:127.0.0.1:0"), clock=clock)
    gcs = Station()
    gcs.send(s.endpoint, gcs.frame(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 4, 3)))
    stations = [gcs]
    try:
        yield s, clock, gcs, stations
    finally:
        s.endpoint.close()
        for st in stations:
            st.close()


def _periods(s: Sitl, clock: FakeClock, n: int) -> None:
    for _ in range(n):
        clock.t += s.dt
        s.step()


def _wait_until_uploads_are_taken(s: Sitl) -> None:
    """An upload waits for the path library's import (done beside the loop); without this
    wait a mission test passed only after another test had imported it."""
    deadline = time.monotonic() + 60
    while not s.mission_prepare():
        assert time.monotonic() < deadline, "the warm import did not finish in 60 s"
        time.sleep(0.01)


def _costly(st: Station, make, limit: int = 8190) -> tuple[bytes, int]:
    """As many frames of ``make()`` as fit ``limit`` bytes; the datagram and its frame count."""
    parts, size = [], 0
    while True:
        f = st.frame(make())
        if size + len(f) > limit:
            return b"".join(parts), len(parts)
        parts.append(f)
        size += len(f)


# --------------------------------------------------------------------------------------
# 3. bounded work per input
# --------------------------------------------------------------------------------------
def test_one_datagram_of_585_param_list_requests_is_one_paced_list(rig):
    s, clock, gcs, stations = rig
    ep = s.endpoint
    atk = Station(200)
    stations.append(atk)
    data, n = _costly(atk, lambda: M.MAVLink_param_request_list_message(VID, 1))
    assert n == 585 and len(data) <= 8190          # the datagram
    f0 = ep.counters.rx_frames
    atk.send(ep, data)
    assert ep.counters.rx_frames - f0 == LIMITS.frames_per_datagram     # 16 of 585 parsed
    assert ep.counters.rejected["rate_limited"] == 1                    # the rest, once
    assert ep.counters.duplicates == LIMITS.frames_per_datagram - 1     # one list
    first = [m for m in atk.drain() if m.get_type() == "PARAM_VALUE"]
    # at once: what the first request's own 14 bytes earned (8 x 14 = 112 B: 3 values)
    assert len(first) == int(14 * LIMITS.reply_credit_per_byte // len(first[0].get_msgbuf()))
    _periods(s, clock, 10)
    atk.drain()
    values = atk.of_type("PARAM_VALUE")
    n_params = len(s.params)
    size = len(values[0].get_msgbuf())
    # as far as the 16 handled frames earned (16 x 14 B x 8), each value once ...
    earned = int(LIMITS.frames_per_datagram * 14 * LIMITS.reply_credit_per_byte // size)
    assert earned < n_params
    assert sorted(v.param_index for v in values) == list(range(earned))
    # ... and the rest once the sender is heard again (one HEARTBEAT)
    atk.send(ep, atk.frame(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 4, 3)))
    _periods(s, clock, 2)
    atk.drain()
    values = atk.of_type("PARAM_VALUE")
    assert sorted(v.param_index for v in values) == list(range(n_params))   # each once
    amplification = atk.reply_bytes() / atk.sent_bytes
    print(f"{n_params} values, {atk.reply_bytes()} B for {atk.sent_bytes} B: "
          f"amplification {amplification:.3f}")
    assert amplification < 0.3          # was 1.02 MB for 8190 B (125 times)


COSTLY = {
    "PARAM_REQUEST_LIST": lambda: M.MAVLink_param_request_list_message(VID, 1),
    "PARAM_REQUEST_READ": lambda: M.MAVLink_param_request_read_message(VID, 1, b"", 3),
    "REQUEST_MESSAGE AUTOPILOT_VERSION": lambda: M.MAVLink_command_long_message(
        VID, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
        0, 0, 0, 0, 0, 0),
    "REQUEST_MESSAGE SYS_STATUS": lambda: M.MAVLink_command_long_message(
        VID, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_SYS_STATUS, 0, 0, 0, 0, 0, 0),
    "MISSION_REQUEST_LIST": lambda: M.MAVLink_mission_request_list_message(VID, 1, 0),
    "PARAM_SET refused": lambda: M.MAVLink_param_set_message(VID, 1, b"FENCE_RADIUS",
                                                             -5.0, 9),
}


@pytest.mark.parametrize("kind", sorted(COSTLY))
def test_a_flood_of_costly_datagrams_is_bounded_and_the_gcs_is_answered(rig, kind):
    """1000 datagrams per second for 1 s of the kind's most costly datagram (as many
    frames as fit 8190 bytes), one control period every 20 ms; a PARAM_REQUEST_READ of
    the ground station every 100 ms is answered at once."""
    s, clock, gcs, stations = rig
    ep = s.endpoint
    atk = Station(200)
    stations.append(atk)
    data, n_frames = _costly(atk, COSTLY[kind])     # the same bytes each time
    f0, st0 = ep.counters.rx_frames, ep.statustexts_sent
    reads = answered = 0
    for ms in range(1000):
        clock.t += 0.001
        atk.send(ep, data)
        if ms % 100 == 50:
            reads += 1
            gcs.send(ep, gcs.frame(M.MAVLink_param_request_read_message(VID, 1, b"", 2)))
            answered += any(m.get_type() == "PARAM_VALUE" and m.param_index == 2
                            for m in gcs.drain())
        if ms % 20 == 19:
            s.step()
        if ms % 50 == 0:
            atk.drain()
    atk.drain()
    handled = ep.counters.rx_frames - f0 - reads
    # its first datagram (from the shared budget), then its own burst and 1 s of its rate
    bound = LIMITS.frames_per_datagram + LIMITS.frames_burst + 1.0 * LIMITS.frames_per_s
    amplification = atk.reply_bytes() / atk.sent_bytes
    print(f"{kind}: {handled} frames handled of {1000 * n_frames}, "
          f"{atk.reply_bytes()} reply bytes for {atk.sent_bytes} B "
          f"(amplification {amplification:.4f}), {ep.statustexts_sent - st0} STATUSTEXT")
    assert answered == reads == 10
    assert handled <= bound
    assert ep.counters.rejected["rate_limited"] >= 1000 - handled / LIMITS.frames_per_datagram
    assert amplification < 0.05
    # what the flood made the vehicle broadcast to the others (refusals) is bounded too
    assert gcs.reply_bytes() <= LIMITS.reply_bytes_burst + 1.0 * LIMITS.reply_bytes_per_s + 2000


def test_amplification_of_each_request_sent_one_per_datagram_is_under_10(rig):
    """Each request sent alone in its datagram, 1000 per second for 0.5 s: reply bytes over
    request bytes (the list of parameters is paced and not restarted while in progress)."""
    s, clock, gcs, stations = rig
    ep = s.endpoint
    for kind, make in sorted(COSTLY.items()):
        atk = Station(200)
        stations.append(atk)
        for ms in range(500):
            clock.t += 0.001
            atk.send(ep, atk.frame(make()))
            if ms % 20 == 19:
                s.step()
                atk.drain()
        _periods(s, clock, 10)
        atk.drain()
        amplification = atk.reply_bytes() / atk.sent_bytes
        print(f"{kind}: {atk.reply_bytes()} B for {atk.sent_bytes} B: {amplification:.2f}")
        assert amplification < 10, kind


LONE = dict(COSTLY, **{
    "MISSION_COUNT 1 (requests retransmitted)": lambda: M.MAVLink_mission_count_message(
        VID, 1, 1, 0),
    "MISSION_REQUEST_INT 0": lambda: M.MAVLink_mission_request_int_message(VID, 1, 0, 0),
    "SET_MESSAGE_INTERVAL": lambda: M.MAVLink_command_long_message(
        VID, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE, 1e5,
        0, 0, 0, 0, 0),
})


@pytest.mark.parametrize("kind", sorted(LONE))
def test_a_lone_request_from_a_new_address_is_answered_with_under_10_times_its_bytes(rig, kind):
    """The issue's Deliver 3: the amplification of ANY request under 10. One frame, in one
    datagram, from an address never heard before (as a forged source address would be),
    then 10 s with nothing more from it: everything sent back to that address but
    telemetry, over the bytes it sent. A lone PARAM_REQUEST_LIST was answered with the
    whole list (14 B -> 1.7 kB of PARAM_VALUE, 120 times); the reply credit bounds it."""
    s, clock, gcs, stations = rig
    _wait_until_uploads_are_taken(s)      # MISSION_COUNT is answered at once
    atk = Station(200)
    stations.append(atk)
    atk.send(s.endpoint, atk.frame(LONE[kind]()))
    for _ in range(10):
        _periods(s, clock, int(1.0 / s.dt))
        atk.drain()
    amplification = atk.reply_bytes() / atk.sent_bytes
    print(f"{kind}: {atk.reply_bytes()} B for {atk.sent_bytes} B: {amplification:.2f}")
    assert atk.reply_bytes() > 0, "the request must still be answered"
    assert amplification < 10, kind


def test_a_ground_station_heartbeating_at_1_hz_gets_the_whole_list_and_stays_under_10(rig):
    """The credit paces a list; it does not refuse it: a station that sends only its 1 Hz
    HEARTBEAT after the request gets every value once, within seconds, and the whole
    conversation's reply bytes stay under 10 times what it sent."""
    s, clock, gcs, stations = rig
    ep = s.endpoint
    st = Station(201)
    stations.append(st)
    hb = lambda: st.frame(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 4, 3))
    st.send(ep, hb())
    st.send(ep, st.frame(M.MAVLink_param_request_list_message(VID, 1)))
    n_params = len(s.params)
    seconds = 0
    while len(st.of_type("PARAM_VALUE")) < n_params:
        assert seconds < 20, f"{len(st.of_type('PARAM_VALUE'))} of {n_params} after 20 s"
        _periods(s, clock, int(1.0 / s.dt))
        st.drain()
        st.send(ep, hb())
        seconds += 1
    assert sorted(v.param_index for v in st.of_type("PARAM_VALUE")) == list(range(n_params))
    # 21-byte heartbeats earn 168 B (4 values) a second: the list of 50 in about 12 s
    assert seconds <= 15
    assert st.reply_bytes() / st.sent_bytes < 10
    # the station's PARAM_REQUEST_READ of what is missing earns its own answer at once
    st2 = Station(202)
    stations.append(st2)
    st2.send(ep, st2.frame(M.MAVLink_param_request_list_message(VID, 1)))
    for i in range(n_params):
        st2.send(ep, st2.frame(M.MAVLink_param_request_read_message(VID, 1, b"", i)))
    _periods(s, clock, 2)
    st2.drain()
    assert {v.param_index for v in st2.of_type("PARAM_VALUE")} == set(range(n_params))


def test_on_a_signed_link_the_list_goes_out_at_its_pace_without_credit():
    """Signed (every accepted frame validly signed, replays refused), a source address
    cannot be forged: the list is not held to the credit, 8 values per control period."""
    clock = FakeClock()
    key = bytes(range(32))
    mission = parse_mission(default_mission(VID))
    setup = build_setup(mission, mission.vehicle(VID), has_path=False)
    s = Sitl(setup, SitlSettings(sysid=VID, listen="udpin:127.0.0.1:0", signing_key=key),
             clock=clock)
    st = Station()
    try:
        st.mav.signing.secret_key = key
        st.mav.signing.link_id = 0
        st.mav.signing.sign_outgoing = True
        st.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        st.send(s.endpoint, st.frame(M.MAVLink_param_request_list_message(VID, 1)))
        n_params = len(s.params)
        per = LIMITS.param_values_per_period
        _periods(s, clock, -(-n_params // per))
        st.drain()
        assert s.endpoint.counters.rejected["signature"] == 0
        assert sorted(v.param_index for v in st.of_type("PARAM_VALUE")) == list(range(n_params))
    finally:
        s.endpoint.close()
        st.close()


# --------------------------------------------------------------------------------------
# 4. command de-duplication
# --------------------------------------------------------------------------------------
def test_8000_distinct_commands_at_1000_per_s_are_bounded_work(rig):
    s, clock, gcs, stations = rig
    ep = s.endpoint
    acks0 = len(gcs.of_type("COMMAND_ACK"))
    rl0 = ep.counters.rejected["rate_limited"]
    for i in range(8000):
        clock.t += 0.001
        gcs.send(ep, gcs.frame(M.MAVLink_command_long_message(
            VID, 1, M.MAV_CMD_USER_1, 1, float(i), 0, 0, 0, 0, 0, 0)))
        if i % 20 == 19:
            s.step()
            gcs.drain()
    gcs.drain()
    acks = len(gcs.of_type("COMMAND_ACK")) - acks0
    limited = ep.counters.rejected["rate_limited"] - rl0
    print(f"8000 commands in 8 s: {acks} executed, {limited} over budget, "
          f"{len(ep._recent)} remembered")
    assert acks + limited == 8000
    assert acks <= LIMITS.commands_burst + 8.0 * LIMITS.commands_per_s + 1
    assert acks >= 8.0 * LIMITS.commands_per_s * 0.9       # the budget is used, not lost
    assert len(ep._recent) <= LIMITS.dedupe_entries          # bounded memory
    assert gcs.of_type("COMMAND_ACK")[-1].result == M.MAV_RESULT_UNSUPPORTED


def test_a_retransmitted_command_is_recognised_after_thousands_of_others(rig):
    s, clock, gcs, stations = rig
    ep = s.endpoint
    for i in range(3000):
        clock.t += 0.01                       # 100 per second: within every budget
        gcs.send(ep, gcs.frame(M.MAVLink_command_long_message(
            VID, 1, M.MAV_CMD_USER_1, 0, float(i), 0, 0, 0, 0, 0, 0)))
    assert len(ep._recent) <= LIMITS.dedupe_entries
    gcs.drain()
    n_acks = len(gcs.of_type("COMMAND_ACK"))
    assert n_acks == 3000
    d0 = ep.counters.duplicates
    gcs.send(ep, gcs.frame(M.MAVLink_command_long_message(
        VID, 1, M.MAV_CMD_USER_1, 1, 2999.0, 0, 0, 0, 0, 0, 0)))   # confirmation 1
    gcs.drain()
    assert ep.counters.duplicates == d0 + 1
    assert len(gcs.of_type("COMMAND_ACK")) == n_acks + 1
    clock.t += 6.0                            # past the 5 s window: executed again
    gcs.send(ep, gcs.frame(M.MAVLink_command_long_message(
        VID, 1, M.MAV_CMD_USER_1, 2, 2999.0, 0, 0, 0, 0, 0, 0)))
    assert ep.counters.duplicates == d0 + 1


# --------------------------------------------------------------------------------------
# 5. spoofed peers
# --------------------------------------------------------------------------------------
def test_unknown_id_frames_make_no_peer_and_are_counted(rig):
    s, clock, gcs, stations = rig
    ep = s.endpoint
    e0 = ep.counters.errors_comm
    spoofers = [Station(200) for _ in range(64)]
    stations.extend(spoofers)
    for st in spoofers:
        st.send(ep, UNKNOWN_ID_FRAME)
    assert ep.peers() == [gcs.addr]
    assert ep.counters.rejected["unknown_id"] == 64
    assert ep.counters.errors_comm - e0 == 64
    # SYS_STATUS reports it
    snap = s.snapshot()
    assert _sys_status(snap)[0].errors_comm == ep.counters.errors_comm


def test_the_peer_table_keeps_its_ground_station(rig):
    s, clock, gcs, stations = rig
    ep = s.endpoint
    others = [Station(100 + k) for k in range(64)]
    stations.extend(others)
    for st in others:        # 64 valid non-GCS heartbeats: the GCS stays
        clock.t += 0.001
        st.send(ep, st.frame(M.MAVLink_heartbeat_message(M.MAV_TYPE_SUBMARINE, 0, 0, 0, 3, 3)))
    peers = ep.peers()
    assert gcs.addr in peers and len(peers) == VehicleEndpoint.MAX_PEERS
    for st in others:        # 64 more claiming to be ground stations: the first one stays
        clock.t += 0.001
        st.send(ep, st.frame(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 4, 3)))
    assert gcs.addr in ep.peers() and len(ep.peers()) == VehicleEndpoint.MAX_PEERS
    assert ep.counters.peers_refused > 0


def test_64_spoofing_ports_do_not_reduce_a_ground_stations_telemetry():
    """The issue's reproduction against a real vehicle at 1x: a 1 Hz-heartbeating ground
    station counts its telemetry for 2 s alone and 2 s while 64 source ports send the
    12-byte unknown-id frame, each every ~10 ms."""
    spoofers = []
    try:
        with SitlProcess(VID, speedup=1.0) as proc, \
                vehicle_session(proc.addr, VID, heartbeat_hz=1) as g:
            g.wait("HEARTBEAT", timeout=20)

            def count(seconds: float, spoof: bool) -> int:
                n = 0
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    if spoof:
                        for sp in spoofers:
                            try:
                                sp.sendto(UNKNOWN_ID_FRAME, proc.addr)
                            except OSError:
                                pass
                    n += len(g.drain(0.01))
                return n

            count(0.5, False)
            alone = count(2.0, False)
            spoofers = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(64)]
            spoofed = count(2.0, True)
            status = g.wait("SYS_STATUS", timeout=10)      # the stream's next one
            print(f"telemetry in 2 s: {alone} alone, {spoofed} with 64 spoofing ports; "
                  f"errors_comm {status.errors_comm}")
            assert spoofed >= 0.8 * alone, (alone, spoofed)     # was 277 -> 1 in 5 s
            assert status.errors_comm >= 64
    finally:
        for sp in spoofers:
            sp.close()


# --------------------------------------------------------------------------------------
# 7. every refused input is counted
# --------------------------------------------------------------------------------------
def test_a_mission_item_with_a_nan_coordinate_is_refused_and_counted(rig):
    s, clock, gcs, stations = rig
    ep = s.endpoint
    assert ep.counters.errors_count() == (0, 0, 0, 0)
    _wait_until_uploads_are_taken(s)
    for x, y, res in ((math.nan, 0.0, M.MAV_MISSION_INVALID_PARAM5_X),
                      (0.0, math.inf, M.MAV_MISSION_INVALID_PARAM6_Y),
                      (3e30, 0.0, M.MAV_MISSION_INVALID_PARAM5_X)):    # finite, too big
        gcs.send(ep, gcs.frame(M.MAVLink_mission_count_message(VID, 1, 1, 0)))
        gcs.send(ep, gcs.frame(M.MAVLink_mission_item_message(
            VID, 1, 0, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
            x, y, 0.0, 0)))
        gcs.drain()
        assert gcs.of_type("MISSION_ACK")[-1].type == res
    assert ep.counters.errors_count()[3] == 2          # the two non-finite ones
    assert _sys_status(s.snapshot())[0].errors_count4 == 2
    assert ep.mission.items == []                      # nothing installed


def test_limited_input_is_counted_in_sys_status(rig):
    s, clock, gcs, stations = rig
    ep = s.endpoint
    atk = Station(200)
    stations.append(atk)
    data, n = _costly(atk, lambda: M.MAVLink_param_request_read_message(VID, 1, b"", 0))
    e0 = ep.counters.errors_comm
    atk.send(ep, data)
    assert ep.counters.rejected["rate_limited"] == 1
    assert ep.counters.errors_comm - e0 == 1
    assert _sys_status(s.snapshot())[0].errors_comm == ep.counters.errors_comm


# --------------------------------------------------------------------------------------
# 1. SIGTERM storms
# --------------------------------------------------------------------------------------
#: Storms per CI run (bench/soak.py --storms 50 runs the issue's 50).
STORMS = int(os.environ.get("AUV_FAULT_STORMS", "6"))
STORM_S = 0.3
EXIT_BOUND_S = 5.0


def _storm(vid: int) -> tuple[int | None, float, int]:
    """Start a vehicle, wait for its heartbeat, SIGTERM it in a tight loop for 0.3 s;
    (exit status or None if it hung, seconds from the first signal to the exit, signals)."""
    with SitlProcess(vid, speedup=1.0, grace_s=EXIT_BOUND_S) as p:
        with vehicle_session(p.addr, vid, heartbeat_hz=2) as g:
            g.wait("HEARTBEAT", timeout=30)
        t0 = time.monotonic()
        end = t0 + STORM_S
        k = 0
        while time.monotonic() < end:
            try:
                os.kill(p.proc.pid, signal.SIGTERM)
                k += 1
            except ProcessLookupError:
                break
        try:
            rc = p.proc.wait(max(0.0, t0 + EXIT_BOUND_S - time.monotonic()))
        except subprocess.TimeoutExpired:
            return None, math.inf, k
        return rc, time.monotonic() - t0, k


def test_sigterm_storms_never_hang_the_vehicle():
    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(_storm, range(60, 60 + STORMS)))
    print("storms (exit status, s to exit, signals):",
          [(rc, round(dt, 2), k) for rc, dt, k in results])
    assert [rc for rc, _, _ in results] == [0] * STORMS        # no hang, clean exit
    assert all(dt < EXIT_BOUND_S for _, dt, _ in results)
    assert all(k > 100 for _, _, k in results)                  # it was a storm


# --------------------------------------------------------------------------------------
# found by bench/soak.py: an answer that could not be packed
# --------------------------------------------------------------------------------------
def test_get_message_interval_of_any_id_and_interval_is_answered(rig):
    """GET_MESSAGE_INTERVAL of message id 70000 (MESSAGE_INTERVAL's id field is uint16),
    and of a stream set to an interval beyond int32 microseconds: DENIED, and a saturated
    answer; neither raises (the 1,000,000-datagram soak counted 4 handler errors)."""
    s, clock, gcs, stations = rig
    ep = s.endpoint

    def cmd(command, *p):
        gcs.send(ep, gcs.frame(M.MAVLink_command_long_message(
            VID, 1, command, 0, *(tuple(p) + (0.0,) * (7 - len(p))))))
        gcs.drain()
        return gcs.of_type("COMMAND_ACK")[-1].result

    assert cmd(M.MAV_CMD_GET_MESSAGE_INTERVAL, 70000.0) == M.MAV_RESULT_DENIED
    assert cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, float(M.MAVLINK_MSG_ID_SYS_STATUS),
               5e12) == M.MAV_RESULT_ACCEPTED
    assert cmd(M.MAV_CMD_GET_MESSAGE_INTERVAL,
               float(M.MAVLINK_MSG_ID_SYS_STATUS)) == M.MAV_RESULT_ACCEPTED
    assert gcs.of_type("MESSAGE_INTERVAL")[-1].interval_us == 2**31 - 1
    assert ep.counters.rejected["handler_error"] == 0
