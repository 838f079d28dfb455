"""Bad input at the vehicle's port: random bytes, corrupted and truncated frames, MAVLink 1,
messages for another system, non-finite fields.

Two tests. The first sends a known number of each kind, slowly, and checks that each is
counted exactly once in SYS_STATUS (``errors_comm``; ``errors_count2`` foreign targets,
``errors_count3`` MAVLink 1, ``errors_count4`` non-finite fields) and that none of them
acts. The second floods the port at the full rate this test process can send, a mix of
all kinds, for :data:`FUZZ_SECONDS` of wall time (the issue's "one minute"; set
``AUV_SITL_FUZZ_S`` to shorten it for a quick local run), and checks that the vehicle
is still alive and answering and that its simulation clock kept pace with the wall
clock (within 5 % of the speed-up) during the flood. The random data are seeded
(:data:`SEED`) and the failing kind is printed.
"""
from __future__ import annotations

import math
import os
import random
import socket
import time

from comms.gcs import VehicleSession, mavlink, vehicle_session
from vehicle_sim.process import SitlProcess

M = mavlink
VID = 41
SEED = 20240611
#: Wall-clock seconds of flooding (60 s in CI; see the module docstring).
FUZZ_SECONDS = float(os.environ.get("AUV_SITL_FUZZ_S", "60"))
SPEEDUP = 5.0

_tx = M.MAVLink(None, srcSystem=250, srcComponent=190)


def _frame(msg, v1: bool = False) -> bytes:
    buf = msg.pack(_tx, force_mavlink1=v1)
    _tx.seq = (_tx.seq + 1) % 256
    return buf


def _arm_cmd(target: int = VID) -> bytes:
    return _frame(M.MAVLink_command_long_message(target, 1, M.MAV_CMD_COMPONENT_ARM_DISARM,
                                                 0, 1, 0, 0, 0, 0, 0, 0))


def _junk(rng: random.Random) -> bytes:
    """Random bytes with no MAVLink start byte (one bad chunk)."""
    return bytes(rng.choice([b for b in range(256) if b not in (0xFD, 0xFE)])
                 for _ in range(rng.randint(1, 200)))


def _corrupt(rng: random.Random) -> bytes:
    """A valid frame with one payload byte changed (bad CRC)."""
    f = bytearray(_arm_cmd())
    i = rng.randrange(10, len(f) - 2)
    f[i] ^= rng.randint(1, 255)
    return bytes(f)


def _status(g: VehicleSession):
    """A SYS_STATUS requested after everything sent so far (so it counts all of it)."""
    g.command_long(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_SYS_STATUS), timeout=5)
    return g.wait("SYS_STATUS", timeout=5)


def test_each_kind_of_bad_input_is_counted_once_and_ignored():
    rng = random.Random(SEED)
    with SitlProcess(VID, speedup=SPEEDUP) as proc, \
            vehicle_session(proc.addr, VID, heartbeat_hz=5) as g:
        g.wait("HEARTBEAT", timeout=5)
        assert g.set_mode(16).result == M.MAV_RESULT_ACCEPTED    # HOLD: arming would succeed
        s0 = _status(g)
        n = 10
        kinds = {
            "random bytes": [_junk(rng) for _ in range(n)],
            "corrupted frame": [_corrupt(rng) for _ in range(n)],
            "truncated frame": [_arm_cmd()[:-3] for _ in range(n)],
            "MAVLink 1 frame": [_frame(M.MAVLink_command_long_message(
                VID, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0), v1=True)
                for _ in range(n)],
            "other system id": [_arm_cmd(target=99) for _ in range(n)],
            "non-finite field": [_frame(M.MAVLink_command_long_message(
                VID, 1, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, math.nan, 0, 0, 0, 0, 0))
                for _ in range(n)],
        }
        for name, frames in kinds.items():
            for f in frames:
                g.send_raw(f)
        s1 = _status(g)
        assert s1.errors_comm - s0.errors_comm == 6 * n
        assert s1.errors_count2 - s0.errors_count2 == n           # other system
        assert s1.errors_count3 - s0.errors_count3 == n           # MAVLink 1
        assert s1.errors_count4 - s0.errors_count4 == n           # non-finite
        hb = g.wait("HEARTBEAT", timeout=5)
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED    # none of the arms acted
        assert g.param_get("CRUISE_SPEED").param_value == 1.0     # nor the NaN speeds
        assert proc.alive()


def test_a_flood_of_bad_input_leaves_it_alive_answering_and_on_time():
    rng = random.Random(SEED + 1)
    valid = [_arm_cmd(), _frame(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)),
             _frame(M.MAVLink_param_set_message(VID, 1, b"FENCE_RADIUS", math.inf, 9)),
             _frame(M.MAVLink_mission_item_int_message(VID, 1, 7, 1, 16, 0, 1, 0, 0, 0, 0,
                                                       1, 1, 0.0, 0))]
    makers = [
        ("random bytes", lambda: rng.randbytes(rng.randint(1, 300))),
        ("random after a start byte", lambda: b"\xfd" + rng.randbytes(rng.randint(0, 280))),
        ("corrupted frame", lambda: _corrupt(rng)),
        ("truncated frame", lambda: rng.choice(valid)[:rng.randint(1, 20)]),
        ("MAVLink 1", lambda: _frame(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), v1=True)),
        ("other system", lambda: _arm_cmd(target=rng.randint(100, 200))),
        ("non-finite", lambda: _frame(M.MAVLink_command_long_message(
            VID, 1, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, rng.choice([math.nan, math.inf]),
            0, 0, 0, 0, 0))),
        ("frames glued together", lambda: b"".join(rng.choice(valid) for _ in range(3))),
    ]
    fuzz = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        with SitlProcess(VID, speedup=SPEEDUP) as proc, \
                vehicle_session(proc.addr, VID, heartbeat_hz=5) as g:
            g.wait("HEARTBEAT", timeout=5)
            s0 = _status(g)
            start_sim = g.wait("SYSTEM_TIME", timeout=5)
            start_wall = time.monotonic()
            sent = {name: 0 for name, _ in makers}
            end = start_wall + FUZZ_SECONDS
            last = None
            while time.monotonic() < end:
                for _ in range(100):
                    name, make = makers[rng.randrange(len(makers))]
                    data = make()
                    try:
                        fuzz.sendto(data, proc.addr)
                    except OSError:
                        pass
                    sent[name] += 1
                for m in g.drain(0.0):          # keep our heartbeat going, watch the clock
                    if m.get_type() == "SYSTEM_TIME":
                        last = (m, time.monotonic())
                assert proc.alive(), f"vehicle died; sent {sent}\n{proc.stderr_text}"
            assert last is not None, "no SYSTEM_TIME during the flood"
            m, wall = last
            ratio = (m.time_boot_ms - start_sim.time_boot_ms) / 1000.0 / (wall - start_wall)
            print(f"flood: {sum(sent.values())} datagrams in {FUZZ_SECONDS:g} s ({sent}); "
                  f"sim/wall {ratio:.3f}")
            assert abs(ratio / SPEEDUP - 1.0) < 0.05, f"sim/wall {ratio:.3f} at {SPEEDUP:g}x"
            # right after the flood the vehicle's receive buffer may still be full (the
            # kernel drops what does not fit): retransmit as a ground station does
            ack = None
            for attempt in range(10):
                try:
                    ack = g.command_long(M.MAV_CMD_REQUEST_MESSAGE,
                                         float(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
                                         confirmation=attempt, timeout=0.5)
                    break
                except TimeoutError:
                    continue
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
            s1 = _status(g)
            assert s1.errors_comm > s0.errors_comm
            assert s1.errors_count2 > s0.errors_count2 and s1.errors_count3 > s0.errors_count3
            assert s1.errors_count4 > s0.errors_count4
            assert g.param_get("FENCE_RADIUS").param_value == 1000.0
            assert proc.alive()
    finally:
        fuzz.close()


def test_an_oversized_datagram_is_one_error_and_not_parsed():
    """A 60 kB datagram is dropped unparsed (parsing that much junk would cost ~10 ms)."""
    from comms.mavlink import VehicleEndpoint
    from comms.mavlink_params import ParamTable

    class _H:
        def snapshot(self):
            raise AssertionError("not needed")

        mission_install = mission_set_current = on_command = on_heartbeat = snapshot

    ep = VehicleEndpoint(3, _H(), ParamTable([]), listen="udpin:127.0.0.1:0")
    try:
        ep.handle_datagram(random.Random(SEED).randbytes(60_000), ("127.0.0.1", 9))
        assert ep.counters.rejected["bad_frame"] == 1 and ep.counters.errors_comm == 1
        ep.handle_datagram(_arm_cmd(target=3)[:-3], ("127.0.0.1", 9))   # truncated
        assert ep.counters.rejected["bad_frame"] == 2
    finally:
        ep.close()
