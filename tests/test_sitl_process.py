"""The SITL process: start-up, HEARTBEAT, pacing against the wall clock, several clients,
pushing to a ground station, clean shutdown, bad command lines.

Real ``python -m vehicle_sim`` processes on 127.0.0.1 (free ports), driven with pymavlink
through :class:`comms.gcs.VehicleSession`; every wait has a deadline, and every
process is stopped on every exit path (:class:`vehicle_sim.process.SitlProcess`).
"""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from comms.gcs import VehicleSession, mavlink, vehicle_session
from vehicle_sim.process import SitlProcess, free_udp_port

ROOT = __file__.rsplit("/tests/", 1)[0]


def _sim_rate(gcs: VehicleSession, wall_s: float) -> tuple[float, float]:
    """(sim seconds, wall seconds) between two SYSTEM_TIME messages ~``wall_s`` apart."""
    a = gcs.wait("SYSTEM_TIME", timeout=5)
    wa = time.monotonic()
    gcs.drain(wall_s)
    b = gcs.wait("SYSTEM_TIME", timeout=5)
    wb = time.monotonic()
    return (b.time_boot_ms - a.time_boot_ms) / 1000.0, wb - wa


def test_first_heartbeat_within_2_s_with_identity_and_clean_sigterm():
    with SitlProcess(7, speedup=1.0) as proc:
        with vehicle_session(proc.addr, 7, heartbeat_hz=10) as gcs:
            hb = gcs.wait("HEARTBEAT", timeout=5)
            elapsed = time.monotonic() - proc.started_at
            assert elapsed < 2.0, f"first HEARTBEAT {elapsed:.2f} s after start"
            assert hb.get_srcSystem() == 7 and hb.get_srcComponent() == 1
            assert hb.type == mavlink.MAV_TYPE_SUBMARINE
            assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA   # docs/mavlink.md
            assert hb.custom_mode == 19         # IDLE (MANUAL): a fresh vehicle is in no path mode
            assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            assert hb.system_status == mavlink.MAV_STATE_STANDBY
            assert hb.get_msgbuf()[0] == 0xFD   # MAVLink 2
            # real time: sim time advances at 1x the wall clock (within 5 %)
            sim, wall = _sim_rate(gcs, 2.0)
            assert abs(sim / wall - 1.0) < 0.05, (sim, wall)
            rc = proc.stop(signal.SIGTERM)
            assert rc == 0, proc.stderr_text
            assert "Vehicle 7 shutting down" in gcs.wait_statustext("shutting down", timeout=2)


def test_sim_time_at_speedup_20_within_5_percent_and_sigint():
    with SitlProcess(8, speedup=20.0) as proc:
        with vehicle_session(proc.addr, 8, heartbeat_hz=5) as gcs:
            gcs.wait("HEARTBEAT", timeout=5)
            sim, wall = _sim_rate(gcs, 3.0)
            ratio = sim / wall
            assert abs(ratio / 20.0 - 1.0) < 0.05, f"sim/wall = {ratio:.2f} at speed-up 20"
            # heartbeats are 1 Hz of simulation time
            h1 = gcs.wait("SYSTEM_TIME", timeout=2)
            hbs = 0
            end_ms = h1.time_boot_ms + 10_000
            while True:
                m = gcs.wait(("HEARTBEAT", "SYSTEM_TIME"), timeout=2)
                if m.get_type() == "HEARTBEAT":
                    hbs += 1
                elif m.time_boot_ms >= end_ms:
                    break
            assert 9 <= hbs <= 11, hbs
            assert proc.stop(signal.SIGINT) == 0, proc.stderr_text


def test_two_clients_both_get_telemetry_and_both_command():
    with SitlProcess(9, speedup=20.0) as proc, \
            vehicle_session(proc.addr, 9, sysid=255, heartbeat_hz=2) as a, \
            vehicle_session(proc.addr, 9, sysid=254, heartbeat_hz=2) as b:
        a.wait("HEARTBEAT", timeout=5)
        b.wait("HEARTBEAT", timeout=5)
        for g in (a, b):
            g.wait("ATTITUDE", timeout=2)
            g.wait("LOCAL_POSITION_NED", timeout=2)
        assert a.set_mode(16).result == mavlink.MAV_RESULT_ACCEPTED          # HOLD, from A
        b.wait("HEARTBEAT", lambda m: m.custom_mode == 16, timeout=3)        # B sees it
        ack = b.arm(True)                                                    # B arms
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert ack.target_system == 254
        a.wait("HEARTBEAT", lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
               timeout=3)
        pv = a.param_set("CRUISE_SPEED", 0.75)
        assert abs(pv.param_value - 0.75) < 1e-6
        b.wait("PARAM_VALUE", lambda m: m.param_id == "CRUISE_SPEED", timeout=3)  # broadcast


def test_gcs_udpout_is_pushed_to_without_speaking_first():
    gport = free_udp_port()
    with vehicle_session(("127.0.0.1", 9), 11, bind=("127.0.0.1", gport),
                       heartbeat_hz=0) as gcs:
        with SitlProcess(11, "--gcs", f"udpout:127.0.0.1:{gport}", speedup=5.0) as proc:
            hb = gcs.wait("HEARTBEAT", timeout=5)
            assert hb.get_srcSystem() == 11
            # replies to the pushed-to station come back to the vehicle's socket
            gcs.gcs.add_vehicle(11, proc.addr)
            ack = gcs.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE,
                                   float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED


def test_telemetry_of_one_period_shares_a_datagram_and_pymavlink_mavutil_reads_it():
    """A plain socket sees the frames of one period in one datagram (<= 1472 bytes);
    pymavlink's own UDP link (``mavutil``, what MAVProxy uses) reads every frame of them:
    over 2 s of sim time at speed-up 5, ATTITUDE and LOCAL_POSITION_NED at 10 Hz."""
    import socket
    from collections import Counter

    from pymavlink import mavutil

    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    raw.settimeout(5.0)
    mport = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{mport}", source_system=255)
    try:
        with SitlProcess(12, "--gcs", f"udpout:127.0.0.1:{raw.getsockname()[1]}",
                         "--gcs", f"udpout:127.0.0.1:{mport}", speedup=5.0):
            parser = mavlink.MAVLink(None)
            sizes, per = [], []
            while len(sizes) < 30:
                data = raw.recv(65535)
                msgs = parser.parse_buffer(data) or []
                sizes.append(len(data))
                per.append(len(msgs))
            assert max(sizes) <= 1472
            assert max(per) >= 5, per        # a 10 Hz period: ATTITUDE, LPN, GPI, NCO, ...
            counts, t0, t1 = Counter(), None, None
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                m = conn.recv_match(blocking=True, timeout=1.0)
                if m is None or m.get_srcSystem() != 12:
                    continue
                if m.get_type() == "SYSTEM_TIME":
                    if t0 is None:
                        t0 = m.time_boot_ms
                        continue
                    if m.time_boot_ms >= t0 + 2000:
                        t1 = m.time_boot_ms
                        break
                if t0 is not None:
                    counts[m.get_type()] += 1
            assert t1 is not None, counts
            assert 19 <= counts["ATTITUDE"] <= 21 and 19 <= counts["LOCAL_POSITION_NED"] <= 21, \
                counts
    finally:
        raw.close()
        conn.close()


def _attitude_bursts(tmp_path, quantum_line: str, *args: str, wall_s: float = 2.5) -> list[int]:
    """ATTITUDE frames (10 Hz by default) per burst of datagrams, over ``wall_s`` of a
    vehicle at real time, pushed to a plain socket; a burst is the datagrams less than
    30 ms apart. The mission is examples/auv_pf_case1.toml with ``quantum_line`` in its
    ``[sim]``."""
    import socket

    text = (Path(ROOT) / "examples" / "auv_pf_case1.toml").read_text()
    mission = tmp_path / "m.toml"
    mission.write_text(text.replace("[sim]\n", "[sim]\n" + quantum_line + "\n", 1))
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    raw.settimeout(5.0)
    bursts: list[int] = []
    try:
        with SitlProcess(1, "--mission", str(mission), "--gcs",
                         f"udpout:127.0.0.1:{raw.getsockname()[1]}", *args, speedup=1.0):
            parser = mavlink.MAVLink(None)
            raw.recv(65535)                     # the first datagram: the vehicle is up
            last, end = time.monotonic(), time.monotonic() + wall_s
            while time.monotonic() < end:
                data = raw.recv(65535)
                now = time.monotonic()
                n = sum(m.get_type() == "ATTITUDE" for m in parser.parse_buffer(data) or [])
                if not bursts or now - last > 0.03:
                    bursts.append(0)
                bursts[-1] += n
                last = now
    finally:
        raw.close()
    return [b for b in bursts[1:-1] if b]        # whole bursts with an ATTITUDE


def test_pace_quantum_from_the_mission_and_the_command_line(tmp_path):
    """``[sim] pace_quantum_s = 0.5``: the vehicle wakes twice a second, and the 10 Hz
    ATTITUDE leaves five at a time; ``--pace-quantum 0.1`` overrides the mission: one a
    wake, ten wakes a second (docs/mission.md)."""
    import statistics

    # medians: on a busy machine the scheduler can now and then cut a burst in two, or
    # a late wake-up run more than one quantum's periods at once
    slow = _attitude_bursts(tmp_path, "pace_quantum_s = 0.5")
    assert statistics.median(slow) == 5 and len(slow) <= 8, slow
    fast = _attitude_bursts(tmp_path, "pace_quantum_s = 0.5", "--pace-quantum", "0.1")
    assert statistics.median(fast) == 1 and len(fast) >= 15, fast
    r = _run_cli("--id", "1", "--mission", "examples/auv_pf_case1.toml",
                 "--pace-quantum", "2")
    assert r.returncode == 2 and "--pace-quantum" in r.stderr \
        and "expected a number in [0, 1] (s of wall time)" in r.stderr, r.stderr


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vehicle_sim", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=30)


@pytest.mark.parametrize("args, needle", [
    (["--id", "0"], "expected a vehicle id in 1..250"),
    (["--id", "3", "--mission", "/nonexistent/m.toml"], "/nonexistent/m.toml"),
    (["--id", "3", "--home", "91,0"], "--home"),
    (["--id", "3", "--mavlink", "udpout:127.0.0.1:5"], "udpin"),
    (["--id", "4", "--mission", "examples/auv_pf_case1.toml"], "no vehicle with id 4"),
    (["--id", "3", "--signing-key", "/nonexistent/key"], "signing key file"),
])
def test_bad_command_line_exits_2_naming_the_problem(args, needle):
    r = _run_cli(*args)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert needle in r.stderr


def test_port_in_use_exits_1():
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        r = _run_cli("--id", "3", "--mavlink", f"udpin:127.0.0.1:{s.getsockname()[1]}")
    finally:
        s.close()
    assert r.returncode == 1
    assert "cannot listen on" in r.stderr
