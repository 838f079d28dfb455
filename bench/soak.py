"""Soak and fault injection of the vehicle's side (issue 11); figures in RELIABILITY.md.

::

    python bench/soak.py [--inputs N] [--storms N] [--flood S] [--fleet S] [--seed K]

Parts (each skipped when its option is 0):

- ``--inputs N`` (default 1,000,000): N seeded fuzz datagrams (the generator of
  ``tests/test_fuzz_props.py``) through a real in-process vehicle (``Sitl``) on a fake
  wall clock at 500 datagrams/s from 6 senders, one control period every 25 datagrams.
  Reports datagrams, frames, the counters, handler errors (must be 0), parameters out of
  range (must be 0), and the processor time per datagram.
- ``--storms N`` (default 50): N SIGTERM storms (0.3 s of SIGTERM in a tight loop) at
  real ``auv-sitl`` processes, 4 at a time; hangs (no exit within 5 s), exit statuses,
  seconds from the first signal to the exit.
- ``--flood S`` (default 20): a real ``auv-sitl`` at 1x flooded for S s at 1000
  datagrams/s with the most costly datagram (585 PARAM_REQUEST_LIST frames, 8190 bytes)
  from one port, while a ground station (1 Hz heartbeat) reads a parameter every 100 ms:
  the late control steps (NAMED_VALUE_INT ``STEPS``/``LATE_STEPS``) during the flood,
  and the PARAM_REQUEST_READ latencies (median, 99th percentile, max, unanswered).
- ``--fleet S`` (default 0: not run; 3600 for the issue's hour): 4 vehicles at 5x for S s
  under rotating faults (unknown-id spoofing from 64 ports, the costly flood, fuzz
  bursts, SIGSTOP 5 s then SIGCONT), each followed by a check that every vehicle
  answers a PARAM_REQUEST_READ within 2 s; reports faults injected and checks failed.

Prints one JSON object per part.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import signal
import socket
import statistics
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))

from comms.gcs import vehicle_session  # noqa: E402
from comms.mavlink_codec import mavlink as M  # noqa: E402
from vehicle_sim.process import SitlProcess  # noqa: E402

from test_fault_vehicle import UNKNOWN_ID_FRAME, _storm  # noqa: E402
from test_fuzz_props import VID, FakeClock, Fuzzer, _sitl  # noqa: E402


def soak_inputs(n: int, seed: int) -> dict:
    clock = FakeClock()
    s = _sitl(clock)
    ep = s.endpoint
    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(6)]
    try:
        for k in sinks:
            k.bind(("127.0.0.1", 0))
            k.setblocking(False)
        addrs = [k.getsockname() for k in sinks]
        fz = Fuzzer(seed, [sp.name for sp in s.params.specs])
        frames = 0
        cpu0 = time.process_time()
        for i in range(n):
            data, nf = fz.datagram()
            clock.t += 0.002
            ep.handle_datagram(data, addrs[i % len(addrs)])
            frames += nf
            if i % 25 == 24:
                s.step()
                for k in sinks:
                    try:
                        while k.recv(65535):
                            pass
                    except BlockingIOError:
                        pass
        cpu = time.process_time() - cpu0
        bad_params = [sp.name for sp in s.params.specs
                      if not sp.lo <= s.params.get(sp.name) <= sp.hi]
        c = ep.counters
        return {"part": "inputs", "seed": seed, "datagrams": n, "frames": frames,
                "valid_frames": c.rx_frames, "rejected": dict(c.rejected),
                "handler_errors": c.rejected["handler_error"], "params_out_of_range": bad_params,
                "sim_time_s": round(s.t, 2), "cpu_s": round(cpu, 1),
                "us_per_datagram": round(1e6 * cpu / n, 1)}
    finally:
        ep.close()
        for k in sinks:
            k.close()


def soak_storms(n: int) -> dict:
    with ThreadPoolExecutor(4) as pool:
        res = list(pool.map(_storm, range(100, 100 + n)))
    exits = [dt for rc, dt, _ in res if rc is not None]
    codes: dict[str, int] = {}
    for rc, _, _ in res:
        codes[str(rc)] = codes.get(str(rc), 0) + 1
    return {"part": "storms", "storms": n, "hangs": sum(rc is None for rc, _, _ in res),
            "exit_status": codes, "signals_median": statistics.median(k for _, _, k in res),
            "exit_s_median": round(statistics.median(exits), 2) if exits else None,
            "exit_s_max": round(max(exits), 2) if exits else None}


def _costly() -> bytes:
    mav = M.MAVLink(None, srcSystem=200, srcComponent=190)
    parts, size = [], 0
    while True:
        f = M.MAVLink_param_request_list_message(VID, 1).pack(mav)
        if size + len(f) > 8190:
            return b"".join(parts)
        parts.append(f)
        size += len(f)


def _steps(g, timeout: float = 5.0) -> tuple[int, int]:
    got = {}
    while len(got) < 2:
        m = g.wait("NAMED_VALUE_INT", timeout=timeout,
                   cond=lambda m: m.name in ("STEPS", "LATE_STEPS"))
        got[m.name] = m.value
    return got["STEPS"], got["LATE_STEPS"]


def soak_flood(seconds: float) -> dict:
    data = _costly()
    stop = threading.Event()
    sent = [0]

    def flood(addr) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0 = time.monotonic()
        try:
            while not stop.is_set():
                due = t0 + sent[0] / 1000.0
                now = time.monotonic()
                if now < due:
                    time.sleep(min(due - now, 0.005))
                    continue
                try:
                    s.sendto(data, addr)
                except OSError:
                    pass
                sent[0] += 1
        finally:
            s.close()

    lat: list[float] = []
    unanswered = 0
    with SitlProcess(VID, speedup=1.0) as proc, \
            vehicle_session(proc.addr, VID, heartbeat_hz=1) as g:
        g.wait("HEARTBEAT", timeout=30)
        steps0, late0 = _steps(g)
        th = threading.Thread(target=flood, args=(proc.addr,), daemon=True)
        th.start()
        end = time.monotonic() + seconds
        try:
            while time.monotonic() < end:
                g.drain(0.0)
                t0 = time.monotonic()
                g.send_raw(M.MAVLink_param_request_read_message(
                    VID, 1, b"FENCE_RADIUS", -1).pack(g_mav))
                try:
                    g.wait("PARAM_VALUE", timeout=1.0,
                           cond=lambda m: m.param_id == "FENCE_RADIUS")
                    lat.append(time.monotonic() - t0)
                except TimeoutError:
                    unanswered += 1
                time.sleep(max(0.0, t0 + 0.1 - time.monotonic()))
            try:        # the vehicle before issue 11 was still stalled here
                steps1, late1 = _steps(g)
            except TimeoutError:
                steps1 = late1 = None
        finally:
            stop.set()
            th.join(2)
        stalled = steps1 is None
        if stalled:
            steps1, late1 = _steps(g, 60.0)
        st = g.wait("SYS_STATUS", timeout=60)
    lat.sort()
    steps, late = steps1 - steps0, late1 - late0
    return {"part": "flood", "seconds": seconds, "datagrams": sent[0],
            "rate_per_s": round(sent[0] / seconds), "steps": steps, "late_steps": late,
            "late_percent": round(100.0 * late / max(steps, 1), 3),
            "reads": len(lat) + unanswered, "unanswered": unanswered,
            "read_ms_median": round(1e3 * statistics.median(lat), 2) if lat else None,
            "read_ms_p99": round(1e3 * lat[int(0.99 * (len(lat) - 1))], 2) if lat else None,
            "read_ms_max": round(1e3 * lat[-1], 2) if lat else None,
            "errors_comm": st.errors_comm, "stalled_after_flood": stalled}


g_mav = M.MAVLink(None, srcSystem=255, srcComponent=190)


def soak_fleet(seconds: float, seed: int) -> dict:
    rng = random.Random(seed)
    n = 4
    procs = [SitlProcess(VID + k, speedup=5.0) for k in range(n)]
    faults: dict[str, int] = {}
    failed: list[str] = []
    spoof = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(64)]
    try:
        for p in procs:
            p.start()
        sessions = [vehicle_session(p.addr, p.vehicle_id, heartbeat_hz=1) for p in procs]
        gs = [s.__enter__() for s in sessions]
        try:
            for g in gs:
                g.wait("HEARTBEAT", timeout=60)
            costly = _costly()
            end = time.monotonic() + seconds
            k = 0
            while time.monotonic() < end:
                kind = ["spoof", "flood", "fuzz", "freeze"][k % 4]
                k += 1
                v = rng.randrange(n)
                p = procs[v]
                if kind == "spoof":
                    for _ in range(50):
                        for sp in spoof:
                            sp.sendto(UNKNOWN_ID_FRAME, p.addr)
                        time.sleep(0.01)
                elif kind in ("flood", "fuzz"):
                    fz = Fuzzer(rng.randrange(1 << 30), ["FENCE_RADIUS", "CRUISE_SPEED"])
                    for _ in range(2000):
                        spoof[0].sendto(costly if kind == "flood" else fz.datagram()[0],
                                        p.addr)
                        time.sleep(0.0005)
                else:
                    os.kill(p.proc.pid, signal.SIGSTOP)
                    time.sleep(5.0)
                    os.kill(p.proc.pid, signal.SIGCONT)
                faults[kind] = faults.get(kind, 0) + 1
                for j, g in enumerate(gs):
                    g.drain(0.0)
                    ok = False
                    for _ in range(4):
                        g.send_raw(M.MAVLink_param_request_read_message(
                            VID + j, 1, b"FENCE_RADIUS", -1).pack(g_mav))
                        try:
                            g.wait("PARAM_VALUE", timeout=0.5,
                                   cond=lambda m: m.param_id == "FENCE_RADIUS")
                            ok = True
                            break
                        except TimeoutError:
                            continue
                    if not ok or not procs[j].alive():
                        failed.append(f"vehicle {VID + j} after {kind} #{k}")
        finally:
            for s in sessions:
                s.__exit__(None, None, None)
    finally:
        for sp in spoof:
            sp.close()
        codes = [p.stop() for p in procs]
    return {"part": "fleet", "seconds": seconds, "vehicles": n, "faults": faults,
            "checks_failed": failed, "exit_status": codes}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="soak", description=__doc__.split("\n")[0])
    ap.add_argument("--inputs", type=int, default=1_000_000)
    ap.add_argument("--storms", type=int, default=50)
    ap.add_argument("--flood", type=float, default=20.0)
    ap.add_argument("--fleet", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=20261217)
    a = ap.parse_args(argv)
    ok = True
    if a.inputs:
        r = soak_inputs(a.inputs, a.seed)
        ok &= r["handler_errors"] == 0 and not r["params_out_of_range"]
        print(json.dumps(r), flush=True)
    if a.storms:
        r = soak_storms(a.storms)
        ok &= r["hangs"] == 0
        print(json.dumps(r), flush=True)
    if a.flood:
        r = soak_flood(a.flood)
        print(json.dumps(r), flush=True)
    if a.fleet:
        r = soak_fleet(a.fleet, a.seed)
        ok &= not r["checks_failed"]
        print(json.dumps(r), flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
