"""Seeded fuzz of the vehicle's MAVLink endpoint, and property-based tests (hypothesis) of
the MAVLink codec, the 16-byte coordination record and the mission reader (issue 11).

The fuzz sends :data:`FUZZ_FRAMES` frames (valid frames of every message type the
vehicle handles with random field values, NaN and infinities included, plus corrupted,
truncated, glued, MAVLink 1 and unknown-id frames) from several source addresses
through a real :class:`vehicle_sim.sitl.Sitl` in this process, on a fake wall clock, one
control period every 25 datagrams; then a short part over real UDP against an
``auv-sitl`` process. It asserts that no handler raised, that every datagram was seen,
that no parameter left its declared range, that no stored mission item is malformed, and
that the vehicle still answers. The seed is printed with the failing case.
"""
from __future__ import annotations

import copy
import math
import os
import random
import socket
import struct
import tempfile

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from comms import coordination as coord
from comms.gcs import vehicle_session
from comms.mavlink_codec import STREAMS, LocalGeo, NavOutput, VehicleSnapshot, mavlink, pack_frame
from vehicle_sim.__main__ import build_setup, default_mission
from vehicle_sim.mission import MissionError, load_mission, parse_mission
from vehicle_sim.process import SitlProcess
from vehicle_sim.sitl import Sitl, SitlSettings

M = mavlink
VID = 9
SEED = 20261217
FUZZ_FRAMES = int(os.environ.get("AUV_FUZZ_FRAMES", "20000"))
UDP_DATAGRAMS = 2000

#: Message types the vehicle acts on, and a few it only parses.
FUZZ_TYPES = ["HEARTBEAT", "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "PARAM_REQUEST_LIST",
              "PARAM_REQUEST_READ", "PARAM_SET", "MISSION_COUNT", "MISSION_ITEM_INT",
              "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST",
              "MISSION_CLEAR_ALL", "MISSION_ACK", "MISSION_SET_CURRENT", "SYSTEM_TIME",
              "STATUSTEXT", "PING", "TIMESYNC"]
_CLASSES = {cls.msgname: cls for cls in M.mavlink_map.values()}
_COMMANDS = [M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_MISSION_START,
             M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_SET_MESSAGE_INTERVAL,
             M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE,
             M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_REQUEST_PROTOCOL_VERSION,
             M.MAV_CMD_DO_SET_MISSION_CURRENT, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 65535]
_SPECIAL = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 1e-45]


class FakeClock:
    def __init__(self) -> None:
        self.t = 500.0

    def __call__(self) -> float:
        return self.t


def _value(rng: random.Random, ftype: str, name: str, params: list[str]):
    if ftype in ("float", "double"):
        r = rng.random()
        if r < 0.15:
            return rng.choice(_SPECIAL)
        if r < 0.4:
            return float(rng.randint(-3, 30))
        return rng.uniform(-2000.0, 2000.0)
    if ftype == "char":
        if name == "param_id" and rng.random() < 0.7:
            return rng.choice(params).encode()
        return bytes(rng.randint(32, 126) for _ in range(rng.randint(0, 16)))
    bits = int("".join(ch for ch in ftype if ch.isdigit()) or 8)
    signed = not ftype.startswith("uint")
    if name == "target_system":
        return rng.choice([VID, VID, VID, 0, 3])
    if name == "target_component":
        return rng.choice([1, 1, 0, 190])
    if name == "command":
        return rng.choice(_COMMANDS)
    if name in ("seq", "count") and rng.random() < 0.8:
        return rng.randint(0, 6)
    if name == "type" and rng.random() < 0.5:
        return M.MAV_TYPE_GCS
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    return rng.randint(lo, hi) if rng.random() < 0.3 else rng.randint(max(lo, 0), min(hi, 20))


def _message(rng: random.Random, params: list[str]):
    cls = _CLASSES[rng.choice(FUZZ_TYPES)]
    args = []
    for name, ftype, n in zip(cls.fieldnames, cls.fieldtypes,
                              [dict(zip(cls.ordered_fieldnames, cls.array_lengths))[f]
                               for f in cls.fieldnames]):
        if n and ftype != "char":
            args.append([_value(rng, ftype, name, params) for _ in range(n)])
        else:
            args.append(_value(rng, ftype, name, params))
    return cls(*args)


class Fuzzer:
    """Seeded datagrams of valid and broken frames (see the module docstring)."""

    def __init__(self, seed: int, params: list[str]) -> None:
        self.rng = random.Random(seed)
        self.params = params
        self.mav = M.MAVLink(None, srcSystem=255, srcComponent=190)

    def frame(self) -> bytes:
        rng = self.rng
        msg = _message(rng, self.params)
        self.mav.srcSystem = rng.choice([255, 255, 254, VID, 1])
        try:
            buf = msg.pack(self.mav, force_mavlink1=rng.random() < 0.03)
        except (struct.error, OverflowError, ValueError):
            return bytes(rng.randbytes(rng.randint(1, 40)))
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return buf

    def datagram(self) -> tuple[bytes, int]:
        """A datagram and the number of frames it was built from."""
        rng = self.rng
        r = rng.random()
        if r < 0.55:
            return self.frame(), 1
        if r < 0.65:
            parts = [self.frame() for _ in range(rng.randint(2, 5))]
            return b"".join(parts), len(parts)
        f = bytearray(self.frame())
        if r < 0.75:                           # one byte flipped
            i = rng.randrange(len(f))
            f[i] ^= rng.randint(1, 255)
        elif r < 0.82:                         # truncated
            f = f[:rng.randint(1, max(1, len(f) - 1))]
        elif r < 0.88:                         # unknown message id
            f = bytearray(b"\xfd") + bytes([rng.randint(0, 40), 0, 0, rng.randint(0, 255), 255,
                                             190]) + bytes([rng.randint(0, 255), 0xFF, 0xFF])
            f += rng.randbytes(f[1] + 2)
        elif r < 0.94:                         # random bytes after a start byte
            f = bytearray(b"\xfd") + rng.randbytes(rng.randint(0, 280))
        else:                                  # random bytes
            f = bytearray(rng.randbytes(rng.randint(1, 300)))
        return bytes(f), 1


def _sitl(clock) -> Sitl:
    mission = parse_mission(default_mission(VID))
    setup = build_setup(mission, mission.vehicle(VID), has_path=False)
    return Sitl(setup, SitlSettings(sysid=VID, listen="udpin:127.0.0.1:0"), clock=clock)


@pytest.mark.slow
def test_seeded_fuzz_through_the_vehicle_endpoint():
    clock = FakeClock()
    s = _sitl(clock)
    ep = s.endpoint
    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(6)]
    try:
        for k in sinks:
            k.bind(("127.0.0.1", 0))
            k.setblocking(False)
        addrs = [k.getsockname() for k in sinks]
        fz = Fuzzer(SEED, [sp.name for sp in s.params.specs])
        frames = datagrams = 0
        while frames < FUZZ_FRAMES:
            data, n = fz.datagram()
            clock.t += 0.002                   # 500 datagrams/s over 6 senders
            ep.handle_datagram(data, addrs[datagrams % len(addrs)])
            frames += n
            datagrams += 1
            if datagrams % 25 == 0:
                s.step()
                for k in sinks:                # keep the sinks' buffers from filling
                    try:
                        while k.recv(65535):
                            pass
                    except BlockingIOError:
                        pass
        c = ep.counters
        print(f"fuzz seed {SEED}: {frames} frames in {datagrams} datagrams, "
              f"{c.rx_frames} valid, rejected {c.rejected}, t = {s.t:.1f} s")
        assert frames >= 20_000 or frames >= FUZZ_FRAMES
        assert c.rx_datagrams == datagrams
        assert c.rejected["handler_error"] == 0, f"seed {SEED}: a handler raised"
        assert c.rejected["bad_frame"] > 0 and c.rejected["unknown_id"] > 0
        assert c.rejected["mavlink1"] > 0 and c.rejected["non_finite"] > 0
        for sp in s.params.specs:              # no refused value slipped in
            v = s.params.get(sp.name)
            assert math.isfinite(v) and sp.lo <= v <= sp.hi, (sp.name, v)
        for it in ep.mission.items:            # what a download returns is well formed
            assert all(math.isfinite(p) for p in (it.param1, it.param2, it.param3,
                                                  it.param4, it.z))
        # still answering: a ground station's read, with every budget refilled
        clock.t += 10.0
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            gcs.bind(("127.0.0.1", 0))
            gcs.settimeout(2.0)
            mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
            ep.handle_datagram(M.MAVLink_param_request_read_message(
                VID, 1, b"FENCE_RADIUS", -1).pack(mav), gcs.getsockname())
            p = M.MAVLink(None)
            (m,) = p.parse_buffer(gcs.recv(65535))
            assert m.get_type() == "PARAM_VALUE" and m.param_id == "FENCE_RADIUS"
        finally:
            gcs.close()
        for _ in range(50):
            s.step()
    finally:
        ep.close()
        for k in sinks:
            k.close()


def test_short_fuzz_over_real_udp():
    """2000 fuzz datagrams at an ``auv-sitl`` process, paced at about 2000/s; it is alive,
    has counted them, kept its parameters and answers."""
    fz = Fuzzer(SEED + 1, ["FENCE_RADIUS", "CRUISE_SPEED", "FS_GCS_ACTION"])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        with SitlProcess(VID, speedup=2.0) as proc, \
                vehicle_session(proc.addr, VID, heartbeat_hz=5) as g:
            g.wait("HEARTBEAT", timeout=20)
            for k in range(UDP_DATAGRAMS):
                try:
                    sock.sendto(fz.datagram()[0], proc.addr)
                except OSError:
                    pass
                if k % 100 == 99:
                    g.drain(0.05)
                    assert proc.alive(), proc.stderr_text
            g.drain(0.5)
            st_ = g.wait("SYS_STATUS", timeout=10)      # the stream's next one
            print(f"udp fuzz: errors_comm {st_.errors_comm}, counts {st_.errors_count1} "
                  f"{st_.errors_count2} {st_.errors_count3} {st_.errors_count4}")
            assert st_.errors_comm >= 200 and st_.errors_count3 > 0
            r = g.param_get("FENCE_RADIUS").param_value
            assert 1.0 <= r <= 1e6
            assert proc.alive()
    finally:
        sock.close()


# --------------------------------------------------------------------------------------
# property-based: the MAVLink codec
# --------------------------------------------------------------------------------------
floats = st.floats(allow_nan=True, allow_infinity=True, width=32)
maybe = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e6, 1e6))


@st.composite
def snapshots(draw):
    nav = draw(st.none() | st.builds(NavOutput, maybe, maybe, maybe, maybe, maybe))
    return VehicleSnapshot(
        time_s=draw(st.floats(0, 4e6)), unix_time_us=draw(st.integers(0, 2**63 - 1)),
        custom_mode=draw(st.integers(0, 6)), mode_flags=draw(st.integers(0, 255)),
        armed=draw(st.booleans()), system_state=draw(st.integers(0, 8)),
        x_m=draw(maybe), y_m=draw(maybe), psi_rad=draw(maybe), u_m_s=draw(maybe),
        v_m_s=draw(maybe), r_rad_s=draw(maybe), vn_m_s=draw(maybe), ve_m_s=draw(maybe),
        nav=nav, path_param=draw(maybe), side_slip_rad=draw(maybe), coord_error=draw(maybe),
        servo_pwm=tuple(draw(st.lists(st.integers(0, 65535), max_size=16))),
        mission_seq=draw(st.integers(-5, 70000)), mission_total=draw(st.integers(-5, 70000)),
        mission_state=draw(st.integers(0, 5)), mission_mode=draw(st.integers(0, 2)),
        sensors_present=draw(st.integers(0, 2**32 - 1)),
        sensors_enabled=draw(st.integers(0, 2**32 - 1)),
        sensors_health=draw(st.integers(0, 2**32 - 1)),
        load_permille=draw(st.integers(-5, 5000)), errors_comm=draw(st.integers(-5, 10**9)),
        errors_count=tuple(draw(st.lists(st.integers(-5, 10**9), min_size=4, max_size=4))),
        failsafe_flags=draw(st.integers(0, 15)), paced_steps=draw(st.integers(0, 2**40)),
        late_steps=draw(st.integers(0, 2**40)))


@settings(max_examples=60, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(snapshots(), st.integers(0, 255), st.integers(1, 250))
def test_every_telemetry_encoder_gives_frames_pymavlink_reads_back(snap, seq, sysid):
    """Whatever the vehicle's state (NaN, infinities, out-of-range integers), each stream's
    messages pack (the fast packer: bitwise pymavlink's own) and parse back with a good
    CRC, field for field."""
    geo = LocalGeo(10.0, 20.0)
    parser = M.MAVLink(None)
    for spec in STREAMS:
        for msg in spec.encode(snap, geo):
            fast = pack_frame(msg, seq, sysid, 1)
            mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
            mav.seq = seq
            assert fast == msg.pack(mav), spec.name
            (back,) = parser.parse_buffer(fast)
            assert back.get_type() == msg.get_type() and back.get_srcSystem() == sysid
            for name in msg.fieldnames:
                a, b = getattr(msg, name), getattr(back, name)
                if isinstance(a, float) and math.isnan(a):
                    assert isinstance(b, float) and math.isnan(b)
                elif isinstance(a, float):
                    assert b == pytest.approx(struct.unpack("<f", struct.pack("<f", a))[0]
                                              if abs(a) < 3.4e38 else a, nan_ok=True), name


@settings(max_examples=200, deadline=None, database=None)
@given(st.binary(min_size=0, max_size=300))
def test_the_parser_reads_any_bytes_as_messages_or_bad_data(data):
    p = M.MAVLink(None)
    p.robust_parsing = True
    out = p.parse_buffer(data) or []
    for m in out:
        assert isinstance(m, (M.MAVLink_message, M.MAVLink_bad_data))


# --------------------------------------------------------------------------------------
# property-based: the 16-byte coordination record
# --------------------------------------------------------------------------------------
@settings(max_examples=200, deadline=None, database=None)
@given(st.integers(1, 250), st.integers(0, 65535), st.integers(0, 2**32 - 1),
       st.floats(-3.0e38, 3.0e38), st.floats(-65504, 65504))
def test_record_round_trip(sender, seq, t_ms, value, aux):
    rec = coord.CoordRecord(sender, seq, t_ms, value, aux)
    data = coord.encode(rec)
    assert len(data) == coord.RECORD_SIZE == 16
    back = coord.decode(data)
    assert back == coord.quantize(rec)
    assert coord.encode(back) == data


@settings(max_examples=200, deadline=None, database=None)
@given(st.binary(min_size=0, max_size=40))
def test_record_decode_of_any_bytes_is_a_record_or_a_record_error(data):
    try:
        rec = coord.decode(data)
    except coord.RecordError as exc:
        assert str(exc)
        return
    assert len(data) == 16 and 1 <= rec.sender <= 250
    assert math.isfinite(rec.value) and math.isfinite(rec.aux)
    assert coord.encode(rec) == data


@settings(max_examples=200, deadline=None, database=None)
@given(st.binary(min_size=16, max_size=16), st.integers(0, 15), st.integers(1, 255))
def test_a_flipped_byte_is_always_detected(data, i, flip):
    try:
        coord.decode(data)
    except coord.RecordError:
        return
    bad = bytearray(data)
    bad[i] ^= flip
    with pytest.raises(coord.RecordError):
        coord.decode(bytes(bad))


# --------------------------------------------------------------------------------------
# property-based: the mission reader
# --------------------------------------------------------------------------------------
_BASE = {
    "mission": {"name": "fuzz", "duration_s": 10.0, "seed": 1},
    "sim": {"physics_dt_s": 0.02, "control_rate_hz": 25.0, "log_rate_hz": 5.0,
            "plant": "kinematic"},
    "path": {"type": "line", "length_m": 100.0},
    "defaults": {"model": "unicycle-ch4", "controller": "unicycle-pf",
                 "reference": {"speed_m_s": 1.0}},
    "vehicle": [{"id": 1, "start": {"x": 0.0, "y": 0.0}},
                {"id": 2, "start": {"x": 0.0, "y": 5.0}}],
}
_KEYS = ["mission", "sim", "path", "defaults", "vehicle", "formation", "graph", "channel",
         "world", "report", "name", "duration_s", "type", "id", "start", "x", "y", "psi",
         "u", "speed_m_s", "controller", "model", "gains", "radius_m", "waypoints",
         "physics_dt_s", "control_rate_hz", "plant", "reference", "thrusters", "current",
         "offsets", "law", "edges", "loss", "delay_s", "seed", "zzz", ""]
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
                    st.sampled_from(["line", "circle", "waypoints", "lawnmower", "unicycle-pf",
                                     "unicycle-ch4", "auv-pf", "kinematic", "ring", "all"]))
values = st.recursive(scalars, lambda kids: st.one_of(
    st.lists(kids, max_size=4), st.dictionaries(st.sampled_from(_KEYS), kids, max_size=4)),
    max_leaves=12)


def _mutate(data: dict, path: list, value, delete: bool) -> dict:
    out = copy.deepcopy(data)
    node = out
    for k in path[:-1]:
        nxt = node.get(k) if isinstance(node, dict) else None
        if isinstance(nxt, list) and nxt:
            nxt = nxt[0]
        if not isinstance(nxt, dict):
            break
        node = nxt
    if isinstance(node, dict):
        if delete:
            node.pop(path[-1], None)
        else:
            node[path[-1]] = value
    return out


@settings(max_examples=100, deadline=None, database=None)
@given(st.lists(st.sampled_from(_KEYS), min_size=1, max_size=3), values, st.booleans())
def test_parse_mission_gives_a_mission_or_a_mission_error(path, value, delete):
    data = _mutate(_BASE, path, value, delete)
    try:
        parse_mission(data, file="<fuzz>")
    except MissionError as exc:
        assert str(exc)


@settings(max_examples=60, deadline=None, database=None)
@given(st.lists(st.one_of(
    st.sampled_from(["[mission]", "[sim]", "[path]", "[defaults]", "[[vehicle]]",
                     "[formation]", 'name = "x"', "duration_s = 5", "id = 1",
                     'type = "line"', "start = { x = 0.0, y = 0.0 }", "x = nan",
                     "speed_m_s = -1", 'controller = "unicycle-pf"', "= 3", "[[", "a.b.c = 1",
                     'model = "unicycle-ch4"', "physics_dt_s = 0", "control_rate_hz = 1e400"]),
    st.text(max_size=20)), max_size=14))
def test_load_mission_of_toml_ish_text_gives_a_mission_or_a_mission_error(lines):
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False,
                                     encoding="utf-8", errors="surrogatepass") as fh:
        try:
            fh.write("\n".join(lines))
        except UnicodeEncodeError:
            fh.write("[mission]")
        name = fh.name
    try:
        load_mission(name)
    except MissionError as exc:
        assert str(exc)
    finally:
        os.unlink(name)
