"""Message encoding (comms.mavlink_codec): units on the wire, geography, PROTOCOL_VERSION."""
from __future__ import annotations

import math

import pytest

from comms.mavlink_codec import (STREAMS, LocalGeo, ProtocolVersionMessage, VehicleSnapshot,
                                 NavOutput, encode_heartbeat, mavlink, pwm_to_thrust,
                                 statustext_messages, thrust_to_pwm, time_boot_ms)

M = mavlink


def _snap(**kw):
    base = dict(time_s=12.345, unix_time_us=1_700_000_000_000_000, custom_mode=3,
                mode_flags=M.MAV_MODE_FLAG_AUTO_ENABLED, armed=True,
                system_state=M.MAV_STATE_ACTIVE, x_m=10.0, y_m=-5.0, psi_rad=-0.5 * math.pi,
                u_m_s=1.0, v_m_s=0.1, r_rad_s=0.05, vn_m_s=0.5, ve_m_s=-0.8,
                nav=NavOutput(-0.25, 0.1, math.pi, 42.4, 0.02), servo_pwm=(1500, 1900))
    base.update(kw)
    return VehicleSnapshot(**base)


def _roundtrip(msg):
    tx = M.MAVLink(None, 3, 1)
    rx = M.MAVLink(None, 255, 190)
    out = rx.parse_buffer(msg.pack(tx))
    assert len(out) == 1 and out[0].get_type() == msg.get_type()
    return out[0]


def test_protocol_version_matches_the_generator():
    from pymavlink.generator import mavparse
    import tempfile, os
    xml = """<?xml version="1.0"?><mavlink><version>3</version><messages>
    <message id="300" name="PROTOCOL_VERSION"><description>d</description>
    <field type="uint16_t" name="version">v</field>
    <field type="uint16_t" name="min_version">v</field>
    <field type="uint16_t" name="max_version">v</field>
    <field type="uint8_t[8]" name="spec_version_hash">h</field>
    <field type="uint8_t[8]" name="library_version_hash">h</field>
    </message></messages></mavlink>"""
    with tempfile.NamedTemporaryFile("w", suffix=".xml", delete=False) as fh:
        fh.write(xml)
    try:
        m = mavparse.MAVXML(fh.name, "2.0").message[0]
    finally:
        os.unlink(fh.name)
    assert m.crc_extra == ProtocolVersionMessage.crc_extra == 217
    assert m.wire_length == ProtocolVersionMessage.unpacker.size == 22
    back = _roundtrip(ProtocolVersionMessage(200, 100, 200, range(8), [9] * 8))
    assert (back.version, back.min_version, back.max_version) == (200, 100, 200)
    assert list(back.spec_version_hash) == list(range(8))


def test_units_on_the_wire():
    s = _snap()
    enc = {spec.name: spec.encode(s, LocalGeo(43.0, 5.0)) for spec in STREAMS}
    att = _roundtrip(enc["ATTITUDE"][0])
    assert att.time_boot_ms == 12345 and att.yaw == pytest.approx(-0.5 * math.pi, abs=1e-6)
    gpi = _roundtrip(enc["GLOBAL_POSITION_INT"][0])
    assert gpi.hdg == 27000 and gpi.vx == 50 and gpi.vy == -80
    lat, lon = gpi.lat * 1e-7, gpi.lon * 1e-7
    n, e = LocalGeo(43.0, 5.0).to_local(lat, lon)
    assert abs(n - 10.0) < 0.02 and abs(e + 5.0) < 0.02
    nav = _roundtrip(enc["NAV_CONTROLLER_OUTPUT"][0])
    assert nav.xtrack_error == pytest.approx(-0.25) and nav.target_bearing == -180   # [-180, 180)
    assert nav.nav_bearing == 6 and nav.wp_dist == 42
    servo = _roundtrip(enc["SERVO_OUTPUT_RAW"][0])
    assert (servo.servo1_raw, servo.servo2_raw, servo.servo3_raw) == (1500, 1900, 0)
    st = _roundtrip(enc["SYSTEM_TIME"][0])
    assert st.time_unix_usec == 1_700_000_000_000_000 and st.time_boot_ms == 12345
    names = [m.name for m in enc["NAMED_VALUE_FLOAT"]]
    assert names == ["PATH_TAU", "BETA", "COORD_ERR"]


def test_heartbeat_flags():
    hb = encode_heartbeat(_snap())[0]
    assert hb.type == M.MAV_TYPE_SUBMARINE and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode == (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED
                            | M.MAV_MODE_FLAG_AUTO_ENABLED)
    hb = encode_heartbeat(_snap(armed=False, mode_flags=0, custom_mode=6))[0]
    assert hb.base_mode == M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.custom_mode == 6


def test_non_finite_values_never_reach_the_wire_as_garbage():
    s = _snap(x_m=math.nan, psi_rad=math.inf, vn_m_s=math.nan,
              nav=NavOutput(math.nan, math.nan, math.nan, math.inf, math.nan))
    for spec in STREAMS:
        for m in spec.encode(s, LocalGeo()):
            _roundtrip(m)


def test_geo_round_trip_and_scale():
    g = LocalGeo(60.0, -170.0)
    for n, e in [(0.0, 0.0), (1000.0, -2000.0), (-5000.0, 300.0)]:
        lat, lon = g.to_global(n, e)
        n2, e2 = g.to_local(lat, lon)
        assert abs(n2 - n) < 1e-6 and abs(e2 - e) < 1e-6
    lat, _ = LocalGeo(0.0, 0.0).to_global(1.0, 0.0)      # 1 m north at the equator
    assert lat * 1e7 == pytest.approx(90.4, rel=0.01)   # about 1.1 cm per 1e-7 degree
    with pytest.raises(ValueError, match="lat0_deg"):
        LocalGeo(95.0, 0.0)


def test_pwm_and_time_and_statustext_chunks():
    assert thrust_to_pwm(0.0, -10.0, 20.0) == 1500
    assert thrust_to_pwm(20.0, -10.0, 20.0) == 1900
    assert thrust_to_pwm(-5.0, -10.0, 20.0) == 1300
    assert thrust_to_pwm(99.0, -10.0, 20.0) == 1900
    # the decode is the inverse, to the 1/400 resolution of each side
    assert pwm_to_thrust(1500, -10.0, 20.0) == 0.0
    assert pwm_to_thrust(1900, -10.0, 20.0) == 20.0
    assert pwm_to_thrust(1300, -10.0, 20.0) == -5.0
    assert pwm_to_thrust(1100, -10.0, 20.0) == -10.0
    assert pwm_to_thrust(thrust_to_pwm(7.0, -10.0, 20.0), -10.0, 20.0) == 7.0
    assert time_boot_ms(2 ** 32 / 1000.0 + 1.0) == 1000
    one = statustext_messages(4, "short", 7)
    assert len(one) == 1 and one[0].id == 0
    long = statustext_messages(4, "x" * 120, 7)
    assert [m.chunk_seq for m in long] == [0, 1, 2] and {m.id for m in long} == {7}
    exact = statustext_messages(4, "y" * 100, 8)
    assert len(exact) == 3 and _roundtrip(exact[-1]).text in ("", b"")


def test_x25_crc_is_pymavlinks_checksum():
    import random

    from comms.mavlink_codec import x25_crc

    rng = random.Random(9)
    assert x25_crc(b"123456789") == 0x6F91          # CRC-16/MCRF4XX check value
    for n in list(range(0, 40)) + [255, 280]:
        data = bytes(rng.randrange(256) for _ in range(n))
        start = rng.randrange(65536)
        ref = M.x25crc()
        ref.crc = start
        ref.accumulate(data)
        assert x25_crc(data, start) == ref.crc, (n, start, data.hex())


def test_pack_frame_is_bitwise_pymavlinks_pack():
    """Every telemetry stream, the endpoint's replies and STATUSTEXT: the same bytes as
    msg.pack(mav) for every sequence number and id, including all-zero payload tails."""
    import random

    from comms.mavlink_codec import (encode_autopilot_version, encode_home_position,
                                     encode_protocol_version, pack_frame)

    rng = random.Random(5)
    snaps = [_snap(), _snap(nav=None, servo_pwm=(), armed=False, time_s=0.0, x_m=0.0,
                            y_m=0.0, vn_m_s=0.0, ve_m_s=0.0, r_rad_s=0.0, psi_rad=0.0),
             _snap(x_m=math.nan, psi_rad=math.inf, servo_pwm=(1100,) * 20)]
    for _ in range(20):
        snaps.append(_snap(time_s=rng.uniform(0, 1e5), x_m=rng.uniform(-1e4, 1e4),
                           y_m=rng.uniform(-1e4, 1e4), psi_rad=rng.uniform(-7, 7),
                           u_m_s=rng.uniform(-2, 2), vn_m_s=rng.uniform(-2, 2),
                           servo_pwm=tuple(rng.randrange(1100, 1901) for _ in range(3)),
                           path_param=rng.uniform(0, 500), coord_error=rng.uniform(-1, 1),
                           paced_steps=rng.randrange(2**40), late_steps=rng.randrange(99)))
    geo = LocalGeo(38.7, -9.1)
    msgs = [m for s in snaps for spec in STREAMS for m in spec.encode(s, geo)]
    msgs += statustext_messages(4, "x" * 120, 7) + statustext_messages(6, "", 8)
    msgs += [encode_autopilot_version(3), encode_home_position(geo, 5.0),
             encode_protocol_version(), M.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190),
             M.MAVLink_param_value_message(b"PF_K1", 0.0, M.MAV_PARAM_TYPE_REAL32, 40, 3)]
    kinds = set()
    for k, msg in enumerate(msgs):
        seq, sysid, comp = k % 256, 1 + k % 250, 1 + k % 3
        mav = M.MAVLink(None, srcSystem=sysid, srcComponent=comp)
        mav.seq = seq
        assert pack_frame(msg, seq, sysid, comp) == msg.pack(mav), msg.get_type()
        kinds.add(msg.get_type())
    assert len(kinds) == 19      # 13 streams, STATUSTEXT, 5 replies


def test_time_boot_ms_is_the_nearest_millisecond():
    # k * 0.02 s accumulated in floats lands just below whole milliseconds at some k
    t = 0.0
    stamps = []
    for _ in range(2000):
        t += 0.02
        stamps.append(time_boot_ms(t))
    assert set(b - a for a, b in zip(stamps, stamps[1:])) == {20}
