"""Benchmarks of one SITL vehicle process (``python -m vehicle_sim``) over MAVLink on loopback.

Three figures, each printed with the command that reproduces it:

1. the highest speed-up one vehicle holds with full telemetry: the vehicle runs unpaced
   (``--speedup 0``) with a ground station receiving every stream at its default rate;
   simulation seconds per wall second is the ceiling; then the vehicle is run paced at
   speed-ups up to that ceiling and the highest one it holds within 5 % is reported;
2. the CPU use of one vehicle at real time (``--speedup 1``, full telemetry to one ground
   station, a path being followed), from ``/proc/<pid>/stat`` (user + system time over
   wall time);
3. the COMMAND_LONG -> COMMAND_ACK round trip at real time: ``--n`` commands
   (MAV_CMD_DO_CHANGE_SPEED with ``param2 = -1``, "no change", which goes through the
   vehicle's command handler) one after the other, 20 ms apart; p50, p99 and max.

The vehicle is the default one (chapter-6 unicycle, thrusters, 50 Hz control) following
an uploaded waypoint path in PATH_FOLLOWING. Run: ``python bench/bench_sitl.py``
(``--quick`` for shorter runs).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from comms.gcs import VehicleSession, mavlink, vehicle_session, waypoint_items  # noqa: E402
from vehicle_sim.process import SitlProcess  # noqa: E402

M = mavlink
VID = 61
# A long path so that the vehicle is still following it at the end of every run.
PATH = [(0.0, 10.0), (400.0, 10.0), (800.0, 200.0), (400.0, 600.0), (-200.0, 600.0),
        (-600.0, 200.0), (-400.0, -200.0)]


def _start_following(g: VehicleSession) -> None:
    g.wait("HEARTBEAT", timeout=10)
    assert g.upload_mission(waypoint_items(PATH)) == M.MAV_MISSION_ACCEPTED
    assert g.set_mode(3).result == M.MAV_RESULT_ACCEPTED
    assert g.arm(True).result == M.MAV_RESULT_ACCEPTED
    assert g.command_long(M.MAV_CMD_MISSION_START).result == M.MAV_RESULT_ACCEPTED


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks


def _sim_per_wall(g: VehicleSession, seconds: float) -> tuple[float, int]:
    """Simulation seconds per wall second over ``seconds``, and messages received."""
    a = g.wait("SYSTEM_TIME", timeout=10)
    w0, n0 = time.monotonic(), g.received
    g.drain(seconds)
    b = g.wait("SYSTEM_TIME", timeout=10)
    w1 = time.monotonic()
    return (b.time_boot_ms - a.time_boot_ms) / 1000.0 / (w1 - w0), g.received - n0


def bench_speedup(seconds: float) -> None:
    cmd = f"python -m vehicle_sim --id {VID} --speedup 0 (unpaced), full telemetry to one GCS"
    with SitlProcess(VID, speedup=0.0) as proc, \
            vehicle_session(proc.addr, VID, heartbeat_hz=2) as g:
        _start_following(g)
        ratio, n = _sim_per_wall(g, seconds)
    print(f"unpaced: {ratio:.1f} sim s per wall s, {n / seconds:.0f} telemetry msg/s received"
          f"   [{cmd}, {seconds:g} s]")
    held = None
    for k in sorted({50, 100, 150, 200, 300, int(ratio * 0.9) // 10 * 10}):
        if k <= 0 or k > ratio * 1.05:
            continue
        with SitlProcess(VID, speedup=float(k)) as proc, \
                vehicle_session(proc.addr, VID, heartbeat_hz=2) as g:
            _start_following(g)
            r, n = _sim_per_wall(g, seconds)
        ok = abs(r / k - 1.0) < 0.05
        print(f"  --speedup {k}: {r:.1f} sim s per wall s ({r / k * 100:.1f} % of target, "
              f"{n / seconds:.0f} msg/s) {'held' if ok else 'NOT held'}")
        if ok:
            held = k
    print(f"highest speed-up held with full telemetry: {held}   "
          f"[python -m vehicle_sim --id {VID} --speedup K, K in 50..300]")


def bench_cpu(seconds: float) -> None:
    with SitlProcess(VID, speedup=1.0) as proc, \
            vehicle_session(proc.addr, VID, heartbeat_hz=1) as g:
        _start_following(g)
        g.drain(1.0)
        c0, w0 = _cpu_seconds(proc.proc.pid), time.monotonic()
        g.drain(seconds)
        c1, w1 = _cpu_seconds(proc.proc.pid), time.monotonic()
        load = g.latest.get("SYS_STATUS")
    pct = 100.0 * (c1 - c0) / (w1 - w0)
    print(f"CPU at real time: {pct:.2f} % of one core over {w1 - w0:.1f} s "
          f"(SYS_STATUS load {load.load / 10 if load else float('nan'):.1f} %)   "
          f"[python -m vehicle_sim --id {VID} --speedup 1, PF on a path, full telemetry]")


def bench_rtt(n: int) -> None:
    rtts = []
    with SitlProcess(VID, speedup=1.0) as proc, \
            vehicle_session(proc.addr, VID, heartbeat_hz=1) as g:
        _start_following(g)
        for i in range(n):
            t0 = time.perf_counter()
            ack = g.command_long(M.MAV_CMD_DO_CHANGE_SPEED, 1.0, -1.0, timeout=2.0)
            rtts.append(time.perf_counter() - t0)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            end = time.monotonic() + 0.02
            g.drain(max(0.0, end - time.monotonic()))
    rtts.sort()
    p = lambda q: rtts[min(len(rtts) - 1, int(q * len(rtts)))] * 1e3  # noqa: E731
    print(f"COMMAND_LONG -> COMMAND_ACK at real time: p50 {p(0.5):.2f} ms, p99 {p(0.99):.2f} ms, "
          f"max {rtts[-1] * 1e3:.2f} ms over {n} commands   "
          f"[python -m vehicle_sim --id {VID} --speedup 1; DO_CHANGE_SPEED(-1) every 20 ms]")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument("--n", type=int, default=1000, help="commands for the round trip")
    ap.add_argument("--only", choices=("speedup", "cpu", "rtt"), help="one benchmark")
    a = ap.parse_args(argv)
    secs = 3.0 if a.quick else 10.0
    if a.only in (None, "speedup"):
        bench_speedup(secs)
    if a.only in (None, "cpu"):
        bench_cpu(10.0 if a.quick else 30.0)
    if a.only in (None, "rtt"):
        bench_rtt(200 if a.quick else a.n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
