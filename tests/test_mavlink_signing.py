"""MAVLink 2 signing: the verifier (unit level) and a signing vehicle (message level)."""
from __future__ import annotations

import hashlib
import time

import pytest

from comms.gcs import mavlink, vehicle_session
from comms.mavlink_signing import (NEW_STREAM_WINDOW, SignatureCheck, SigningState, load_key,
                                   signing_timestamp)
from vehicle_sim.process import SitlProcess

M = mavlink
KEY = hashlib.sha256(b"test key").digest()
VID = 51


class _Clock:
    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def _signed(ts: int, *, key: bytes = KEY, link_id: int = 1, sysid: int = 255,
            payload: float = 1.0) -> bytes:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=190)
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = ts
    return M.MAVLink_command_long_message(VID, 1, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, payload,
                                          0, 0, 0, 0, 0).pack(mav)


@pytest.fixture
def state():
    clock = _Clock(time.time())
    return SigningState(KEY, clock=clock), signing_timestamp(clock.t)


def test_valid_unsigned_and_bad_signature(state):
    s, now = state
    assert s.check(_signed(now)) is SignatureCheck.OK
    mav = M.MAVLink(None, 255, 190)
    unsigned = M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)
    assert s.check(unsigned) is SignatureCheck.UNSIGNED
    assert s.check(_signed(now + 1, key=b"\x01" * 32)) is SignatureCheck.BAD_SIGNATURE
    f = bytearray(_signed(now + 2))
    f[12] ^= 0x40                                   # payload changed after signing
    assert s.check(bytes(f)) is SignatureCheck.BAD_SIGNATURE
    assert s.counts[SignatureCheck.OK] == 1 and s.counts[SignatureCheck.BAD_SIGNATURE] == 2


def test_replay_within_a_stream_is_refused_after_the_first_packet(state):
    """The case pymavlink missed before ArduPilot/pymavlink#961 was fixed: the stream's
    timestamp must follow every accepted packet, not just the first."""
    s, now = state
    f1, f2, f3 = _signed(now), _signed(now + 5), _signed(now + 9)
    assert s.check(f1) is SignatureCheck.OK
    assert s.check(f2) is SignatureCheck.OK
    assert s.check(f2) is SignatureCheck.REPLAY      # replay of the latest packet
    assert s.check(f1) is SignatureCheck.REPLAY      # replay of an older one
    assert s.check(f3) is SignatureCheck.OK
    assert s.check(f3) is SignatureCheck.REPLAY
    # another link id (or system) is another stream with its own timestamps
    assert s.check(_signed(now + 1, link_id=2)) is SignatureCheck.OK
    assert s.check(_signed(now + 1, sysid=254)) is SignatureCheck.OK


def test_a_forged_future_timestamp_does_not_poison_the_stream(state):
    s, now = state
    assert s.check(_signed(now)) is SignatureCheck.OK
    forged = _signed(now + 10 ** 9, key=b"\x02" * 32)        # far future, wrong key
    assert s.check(forged) is SignatureCheck.BAD_SIGNATURE
    assert s.check(_signed(now + 1)) is SignatureCheck.OK    # the genuine stream goes on


def test_a_new_stream_more_than_a_minute_old_is_stale(state):
    s, now = state
    assert s.check(_signed(now - NEW_STREAM_WINDOW - 100)) is SignatureCheck.STALE
    assert s.check(_signed(now - NEW_STREAM_WINDOW + 100)) is SignatureCheck.OK


def test_key_files(tmp_path):
    raw = bytes(range(32))
    (tmp_path / "raw").write_bytes(raw)
    (tmp_path / "hex").write_text(raw.hex() + "\n")
    (tmp_path / "pass").write_text("  correct horse battery  \n")
    (tmp_path / "empty").write_text("")
    assert load_key(tmp_path / "raw") == raw
    assert load_key(tmp_path / "hex") == raw
    assert load_key(tmp_path / "pass") == hashlib.sha256(b"correct horse battery").digest()
    with pytest.raises(ValueError, match="empty"):
        load_key(tmp_path / "empty")
    with pytest.raises(ValueError, match="cannot read"):
        load_key(tmp_path / "missing")


# --- a signing vehicle ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    keyfile = tmp_path_factory.mktemp("key") / "key.hex"
    keyfile.write_text(KEY.hex())
    with SitlProcess(VID, "--signing-key", str(keyfile), speedup=10.0) as proc:
        yield proc


def _status(g):
    g.command_long(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_SYS_STATUS))
    return g.wait("SYS_STATUS", timeout=3)


def test_signed_station_is_served_and_telemetry_is_signed(vehicle):
    with vehicle_session(vehicle.addr, VID, signing_key=KEY, heartbeat_hz=5) as g:
        hb = g.wait("HEARTBEAT", timeout=5)
        assert hb.get_msgbuf()[2] & 0x01                     # MAVLINK_IFLAG_SIGNED
        assert g.set_mode(16).result == M.MAV_RESULT_ACCEPTED


def test_unsigned_and_badly_signed_commands_are_refused_and_counted(vehicle):
    with vehicle_session(vehicle.addr, VID, signing_key=KEY, heartbeat_hz=5) as g, \
            vehicle_session(vehicle.addr, VID, signing_key=None, heartbeat_hz=0) as u:
        g.wait("HEARTBEAT", timeout=5)
        g.set_mode(16)
        s0 = _status(g)
        u.send(M.MAVLink_command_long_message(VID, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                              0, 0, 0, 0, 0, 0))
        u.send(M.MAVLink_param_set_message(VID, 1, b"FENCE_RADIUS", 50.0, 9))
        u.send(M.MAVLink_mission_clear_all_message(VID, 1, 0))
        bad = bytearray(g.pack(M.MAVLink_command_long_message(
            VID, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)))
        bad[-1] ^= 0xFF                                      # signature byte
        g.send_raw(bytes(bad))
        s1 = _status(g)
        assert s1.errors_count1 - s0.errors_count1 == 4      # the signature counter
        assert s1.errors_comm - s0.errors_comm == 4
        assert not g.wait("HEARTBEAT", timeout=3).base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert g.param_get("FENCE_RADIUS").param_value == 1000.0
        assert u.drain(0.0) == []                            # nothing sent to the unsigned one


def test_a_replayed_signed_command_is_refused(vehicle):
    with vehicle_session(vehicle.addr, VID, signing_key=KEY, heartbeat_hz=5) as g, \
            vehicle_session(vehicle.addr, VID, heartbeat_hz=0) as attacker:
        g.wait("HEARTBEAT", timeout=5)
        g.set_mode(16)
        arm_frame = g.pack(M.MAVLink_command_long_message(
            VID, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        g.send_raw(arm_frame)
        ack = g.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM,
                     timeout=3)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert g.arm(False).result == M.MAV_RESULT_ACCEPTED
        g.wait("HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=3)
        s0 = _status(g)
        attacker.send_raw(arm_frame)                         # from another address
        g.send_raw(arm_frame)                                # and from the same one
        s1 = _status(g)
        assert s1.errors_count1 - s0.errors_count1 == 2
        assert not g.wait("HEARTBEAT", timeout=3).base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
