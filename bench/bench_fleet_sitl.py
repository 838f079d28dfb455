"""Fleets of SITL processes on this machine: how many hold real time, eight at speed-up
10, and how many MAVLink messages per second the supervisor takes in.

::

    python bench/bench_fleet_sitl.py                       # all three
    python bench/bench_fleet_sitl.py --only realtime --sizes 8,16,24,32,40,48 --duration 20
    python bench/bench_fleet_sitl.py --only fast --fast-n 8 --fast-speedups 10,15,20 --fast-wall 12
    python bench/bench_fleet_sitl.py --only intake --intake-seconds 3

1. **Real time.** ``fleet run`` (``fleet.supervisor.Supervisor``) of N coordinated INFANTE
   AUVs (one ``auv-sitl --zenoh-connect ...`` process each: SITL + zenoh peer + the
   decentralized PF coordination law; 50 Hz control, 100 Hz physics, lanes 10 m apart on
   a straight baseline, one record per vehicle per second, telemetry at 10 Hz) at
   speed-up 1 for ``--duration`` s of mission time. A control step is *late* when it
   started more than one control period (20 ms) after its scheduled wall instant; each
   vehicle counts its own (NAMED_VALUE_INT ``STEPS`` and ``LATE_STEPS``, 1 Hz), and the
   figure is the share over all vehicles from mission start (within the 1 s of those
   messages) to the end. The start-up before the mission (32 processes importing at
   once) is not in it. A second, looser measure includes the supervisor's own reception
   delay: every LOCAL_POSITION_NED (sent by the step itself, one step in five) is timed
   on arrival at the supervisor, ``lateness = wall - (w0 + t_sim / K)``, ``w0`` the
   earliest ``wall - t_sim / K`` of that vehicle (its pacing anchor). Also reported: the
   99th percentile of that arrival lateness, the vehicles the supervisor marked lost.
   The largest N with fewer than 1 % late control steps and no vehicle marked lost by
   the supervisor is the figure.
2. **Speed-up.** ``examples/fleet_survey8.toml`` (eight coordinated INFANTE AUVs) at
   each of ``--fast-speedups`` for ``--fast-wall`` s of wall time: the achieved mission
   seconds per wall second (the least-squares slope of each vehicle's simulated time
   over the arrival time of its in-mission samples; the slowest vehicle is the figure),
   the fleet's (the mission's duration over the wall time from the supervisor's
   MISSION_START burst to the instant the last vehicle reached the mission's end), the
   late shares as above, and the final formation error.
3. **Intake.** The supervisor's ground-station socket (``comms.gcs.GroundStation``) fed
   by a separate blaster process sending LOCAL_POSITION_NED frames from 32 system ids as
   fast as it can for ``--intake-seconds``, one frame per datagram and then eight (as a
   SITL sends one period's telemetry): frames parsed and dispatched per second (and the
   share the kernel dropped); plus the parse-and-dispatch rate without a socket.
4. **Memory.** The supervisor's telemetry store (``fleet.supervisor.TelemetryLog``) fed
   ``--memory-ticks`` 10 Hz ticks of one vehicle's frames: bytes per vehicle tick
   (tracemalloc), and what 32 vehicles for an hour would hold.
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if not os.environ.get("PYTHONPATH"):     # PYTHONPATH=<tree>: measure that tree's code
    sys.path.insert(0, str(ROOT))


def _mission(n: int, duration: float) -> str:
    lanes = [10.0 * (k - (n - 1) / 2.0) for k in range(n)]
    head = textwrap.dedent(f"""
        [mission]
        name = "bench-fleet-{n}"
        duration_s = {duration}
        seed = 0
        [sim]
        physics_dt_s = 0.01
        control_rate_hz = 50
        log_rate_hz = 10
        plant = "dynamic"
        [path]
        type = "line"
        [defaults]
        model = "infante"
        controller = "auv-pf"
        actuation = "under"
        [defaults.reference]
        speed_m_s = 1.0
        [formation]
        law = "decentralized-pf"
        [graph]
        topology = "line"
        [channel]
        message_period_s = 1.0
    """)
    veh = "".join(f"""
[[vehicle]]
id = {k + 1}
formation_offset = {{ lateral_m = {lat} }}
start = {{ x = {-2.0 * (k % 3)}, y = {lat}, psi = 0.0, u = 0.5 }}
""" for k, lat in enumerate(lanes))
    return head + veh


def _lateness(sup, K: float, dt: float) -> tuple[np.ndarray, int]:
    lat = []
    for vid in sup.ids:
        s = sup.log.series(vid)
        for piece in sup.log._split(s.sync):
            if len(piece) < 2:
                continue
            t = np.array([p[0] for p in piece])
            w = np.array([p[1] for p in piece])
            start = s.start[0][0] if s.start else t[0]
            keep = t >= start
            t, w = t[keep], w[keep]
            if t.size < 2:
                continue
            off = w - t / K
            lat.append(off - off.min())
    lat = np.concatenate(lat) if lat else np.array([])
    return lat, int(np.sum(lat > dt / K))


def run_fleet(mission_text: str, speedup: float, tag: str):
    from vehicle_sim.mission import load_mission
    from fleet.supervisor import RunOptions, Supervisor

    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as d:
        p = Path(d) / f"{tag}.toml"
        p.write_text(mission_text)
        mission = load_mission(p)
        n = len(mission.vehicles)
        sup = Supervisor(mission, RunOptions(speedup=speedup, base_port=None, live=False,
                                             tlogs=False, lost_periods=1.8,
                                             heartbeat_timeout_s=20.0 + 3.0 * n),
                         stream=open(os.devnull, "w"))
        import resource

        t0 = time.monotonic()
        load0 = os.getloadavg()[0]
        ru_c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        ru_s0 = resource.getrusage(resource.RUSAGE_SELF)
        import threading

        samples: dict[int, list] = {}
        stop = threading.Event()

        steps0: dict[int, tuple[float, float]] = {}

        def own_count(vid):   # the vehicle's own (STEPS, LATE_STEPS), NAMED_VALUE_INT
            named = sup.gcs.vehicle(vid).named
            if "STEPS" in named and "LATE_STEPS" in named:
                return named["STEPS"], named["LATE_STEPS"]
            return None

        def monitor():      # CPU of the vehicle processes while the mission runs
            tick = os.sysconf("SC_CLK_TCK")
            while not stop.wait(0.5):
                if sup.w0_wall is None or sup.launcher is None:
                    continue
                for vid in sup.ids:
                    if vid not in steps0:
                        c = own_count(vid)
                        if c is not None:
                            steps0[vid] = c
                now = time.monotonic()
                for v in list(sup.launcher.vehicles.values()):
                    try:
                        f = open(f"/proc/{v.pid}/stat").read().rsplit(")", 1)[1].split()
                    except (OSError, TypeError):
                        continue
                    c = (int(f[11]) + int(f[12])) / tick
                    samples.setdefault(v.pid, []).append((now, c))

        th = threading.Thread(target=monitor, daemon=True)
        th.start()
        try:
            res = sup.run()
            err = None
        except Exception as exc:  # noqa: BLE001 - a size that cannot run is a result
            res, err = None, f"{type(exc).__name__}: {exc}"
        stop.set()
        th.join(2)
        rates = [(v[-1][1] - v[1][1]) / (v[-1][0] - v[1][0]) for v in samples.values()
                 if len(v) > 3 and v[-1][0] > v[1][0]]
        cpu_run = float(np.mean(rates)) if rates else math.nan
        wall = time.monotonic() - t0
        load1 = os.getloadavg()[0]
        ru_c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        ru_s1 = resource.getrusage(resource.RUSAGE_SELF)
        cpu_children = (ru_c1.ru_utime + ru_c1.ru_stime) - (ru_c0.ru_utime + ru_c0.ru_stime)
        cpu_self = (ru_s1.ru_utime + ru_s1.ru_stime) - (ru_s0.ru_utime + ru_s0.ru_stime)
        lat, late = _lateness(sup, speedup, mission.sim.control_dt_s)
        own_steps = own_late = 0
        for vid in sup.ids:
            c1 = own_count(vid)
            if c1 is not None and vid in steps0:
                own_steps += c1[0] - steps0[vid][0]
                own_late += c1[1] - steps0[vid][1]
        lost = sorted({e["vehicle"] for e in sup.events if e["kind"] == "lost"})
        if os.environ.get("BENCH_LOST_EVENTS"):     # when and why each was marked lost
            for e in sup.events:
                if e["kind"] in ("lost", "regained"):
                    print(f"  {e['kind']} vehicle {e['vehicle']} t_mission {e['t_mission_s']}: "
                          f"{e.get('text', '')}", file=sys.stderr)
        # mission seconds per wall second: each vehicle's sim time over the wall time of
        # arrival of its samples within the mission (start to duration), the slowest
        # vehicle's; and the fleet's, from the start burst to the last vehicle's last
        # in-mission sample
        rates, ends = [], []
        for vid in sup.ids:
            s = sup.log.series(vid)
            if not s.start or not s.sync:
                continue
            t_start = s.start[0][0]
            inside = [(t, w) for t, w in s.sync
                      if t_start <= t <= t_start + mission.duration_s + 1e-6]
            if len(inside) >= 3 and inside[-1][1] > inside[0][1]:
                # least-squares slope: the arrival jitter of single samples averages out
                tt, ww = np.array(inside).T
                rates.append(float(np.polyfit(ww - ww[0], tt - tt[0], 1)[0]))
                ends.append(inside[-1][1] - (t_start + mission.duration_s - inside[-1][0])
                            / speedup)
        rate = min(rates) if rates else math.nan
        rate_fleet = (mission.duration_s / (max(ends) - sup.w0_wall)
                      if ends and sup.w0_wall is not None and max(ends) > sup.w0_wall
                      else math.nan)
        out = {"wall_s": wall, "late": late, "samples": int(lat.size),
               "late_share": late / lat.size if lat.size else math.nan,
               "p99_ms": float(np.percentile(lat, 99)) * 1e3 if lat.size else math.nan,
               "lost": lost, "error": err, "load": (load0, load1),
               "frames": sup.gcs.rx_frames if sup.gcs is not None else 0,
               "t_run": None, "fe": None, "cpu_children_s": cpu_children, "rate": rate,
               "rate_fleet": rate_fleet,
               "dt_wall_ms": 1e3 * mission.sim.control_dt_s / speedup,
               "cpu_supervisor_s": cpu_self, "n": len(sup.ids), "cpu_run": cpu_run,
               "own_steps": own_steps, "own_late": own_late,
               "own_share": own_late / own_steps if own_steps else math.nan}
        if res is not None:
            from fleet.report import compute_summary, merge_extra

            summary = merge_extra(compute_summary(res.telemetry, mission), res.summary_extra)
            c = summary["fleet"].get("coordination", {})
            out["fe"] = c.get("final_formation_error_m")
            out["t_run"] = mission.duration_s
        sup.cleanup()
        return out


def bench_realtime(sizes: list[int], duration: float, pause: float) -> None:
    print(f"## Real time: N coordinated INFANTE AUVs at speed-up 1, {duration:g} s each")
    print(f"`python bench/bench_fleet_sitl.py --only realtime --sizes "
          f"{','.join(map(str, sizes))} --duration {duration:g}`\n")
    print("| vehicles | late control steps (vehicles' own count) | late samples on arrival "
          "at the supervisor | p99 arrival lateness | lost | CPU per vehicle while running "
          "(with start-up) | supervisor CPU | wall s | load 1 min (before, after) |")
    print("|---|---|---|---|---|---|---|---|---|")
    best = None
    for i, n in enumerate(sizes):
        if i:
            time.sleep(pause)
        r = run_fleet(_mission(n, duration), 1.0, f"rt{n}")
        share = r["own_share"]
        lost = ",".join(map(str, r["lost"])) or "-"
        note = f" ({r['error']})" if r["error"] else ""
        print(f"| {n} | {100 * share:.2f} % of {r['own_steps']:.0f} | "
              f"{100 * r['late_share']:.2f} % of {r['samples']} | {r['p99_ms']:.1f} ms | {lost} | "
              f"{100 * r['cpu_run']:.1f} % ({100 * r['cpu_children_s'] / n / r['wall_s']:.1f} %) | "
              f"{100 * r['cpu_supervisor_s'] / r['wall_s']:.1f} % | "
              f"{r['wall_s']:.1f} | {r['load'][0]:.2f}, {r['load'][1]:.2f} |{note}", flush=True)
        if r["error"] is None and share < 0.01 and not r["lost"]:
            best = n
        elif best is not None:
            break
    print(f"\nlargest fleet at real time with < 1 % late control steps (the vehicles' own "
          f"count) and no vehicle marked lost: {best}\n")


def bench_fast(n: int, speedups: list[float], wall: float, pause: float) -> None:
    print(f"## Speed-up: examples/fleet_survey8.toml at speed-ups "
          f"{', '.join(f'{k:g}' for k in speedups)}, {wall:g} s of wall time each "
          "(mission duration = speed-up x that)")
    print(f"`python bench/bench_fleet_sitl.py --only fast --fast-n {n} --fast-speedups "
          f"{','.join(f'{k:g}' for k in speedups)} --fast-wall {wall:g}`\n")
    print("| vehicles | speed-up asked | achieved (mission s per wall s; slowest vehicle) | "
          "fleet (mission s over wall s from the start burst) | start-up + run wall s | "
          "late control steps (vehicles' own count) | p99 arrival lateness | samples > 1 "
          "control period late on arrival | CPU per vehicle while running "
          "(with start-up) | supervisor CPU | MAVLink frames/s in | final formation error | "
          "load 1 min (before, after) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for i, speedup in enumerate(speedups):
        if i:
            time.sleep(pause)
        duration = wall * speedup
        text = (ROOT / "examples" / "fleet_survey8.toml").read_text()
        text = text.replace("duration_s = 1500.0", f"duration_s = {duration}")
        if n != 8:
            text = _mission(n, duration)
        r = run_fleet(text, speedup, "fast")
        fe = f"{r['fe']:.3f} m" if r["fe"] is not None else "-"
        print(f"| {n} | {speedup:g} | {r['rate']:.2f} | {r['rate_fleet']:.2f} | "
              f"{r['wall_s']:.1f} | "
              f"{100 * r['own_share']:.2f} % of {r['own_steps']:.0f} | {r['p99_ms']:.1f} ms "
              f"({r['p99_ms'] / r['dt_wall_ms']:.1f} periods of {r['dt_wall_ms']:.1f} ms) | "
              f"{100 * r['late_share']:.1f} % of {r['samples']} | "
              f"{100 * r['cpu_run']:.1f} % ({100 * r['cpu_children_s'] / n / r['wall_s']:.1f} %) | "
              f"{100 * r['cpu_supervisor_s'] / r['wall_s']:.1f} % | "
              f"{r['frames'] / r['wall_s']:.0f} | {fe} | {r['load'][0]:.2f}, {r['load'][1]:.2f} |"
              + (f" {r['error']}" if r["error"] else ""), flush=True)
    print("\n(arrival lateness is timed on arrival at the supervisor, so it includes the "
          "supervisor's own reception jitter of a few ms: at speed-up 10 a control period is "
          "2 ms of wall time, below what it measures; the vehicles' own count and the "
          "achieved rate are the figures)\n")


_BLASTER = r"""
import socket, sys, time
sys.path.insert(0, {root!r})
from pymavlink.dialects.v20 import common as m
port, seconds, per = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
frames = []
for sid in range(1, 33):
    mav = m.MAVLink(None, srcSystem=sid, srcComponent=1)
    group = []
    for k in range(8):
        group.append(m.MAVLink_local_position_ned_message(k * 100, 1.0, 2.0, 0, 1, 0, 0).pack(mav))
        mav.seq = (mav.seq + 1) & 255
    # `per` frames of one vehicle per datagram, as a SITL sends one period's telemetry
    frames.extend(b"".join(group[i:i + per]) for i in range(0, 8, per))
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
addr = ("127.0.0.1", port)
n = 0
end = time.monotonic() + seconds
while time.monotonic() < end:
    for f in frames:
        s.sendto(f, addr)
    n += 8 * 32
print(n)
"""


def bench_intake(seconds: float) -> None:
    from pymavlink.dialects.v20 import common as m

    from comms.gcs import GroundStation

    print("## Supervisor MAVLink intake")
    print(f"`python bench/bench_fleet_sitl.py --only intake --intake-seconds {seconds:g}`\n")
    # parse and dispatch without a socket
    bufs = []
    for sid in range(1, 33):
        mav = m.MAVLink(None, srcSystem=sid, srcComponent=1)
        for k in range(64):
            bufs.append(m.MAVLink_local_position_ned_message(k, 1, 2, 0, 1, 0, 0).pack(mav))
            mav.seq = (mav.seq + 1) & 255
    with GroundStation(range(1, 33)) as g:
        t = time.perf_counter()
        for _ in range(3):
            for b in bufs:
                g.handle_datagram(b)
        direct = 3 * len(bufs) / (time.perf_counter() - t)
    print("| path | messages/s | note |")
    print("|---|---|---|")
    print(f"| parse + dispatch (`GroundStation.handle_datagram`, no socket) | {direct:,.0f} | "
          "32 system ids, LOCAL_POSITION_NED, one frame per datagram |")
    # through the socket, from another process
    for per in (1, 8):
        with GroundStation(range(1, 33), heartbeat_hz=1.0) as g:
            port = g.address[1]
            code = _BLASTER.format(root=str(ROOT))
            n0 = g.rx_frames
            p = subprocess.run([sys.executable, "-c", code, str(port), str(seconds), str(per)],
                               capture_output=True, text=True, timeout=seconds + 60)
            # let the receive thread finish what is queued
            deadline = time.monotonic() + 2.0
            last = -1
            while g.rx_frames != last and time.monotonic() < deadline:
                last = g.rx_frames
                time.sleep(0.05)
            got = g.rx_frames - n0
        sent = int(p.stdout.strip() or 0)
        print(f"| UDP socket, receive thread, from a blaster process, {per} frame(s) per "
              f"datagram | {got / seconds:,.0f} | {sent:,} sent in {seconds:g} s, {got:,} "
              f"handled ({100 * (1 - got / max(sent, 1)):.0f} % dropped by the kernel when the "
              "sender outruns the receiver) |")
    print()


def bench_memory(ticks: int) -> None:
    """Supervisor memory per vehicle log tick: TelemetryLog fed one 10 Hz tick's frames
    (LOCAL_POSITION_NED, ATTITUDE, NAV_CONTROLLER_OUTPUT, three NAMED_VALUE_FLOAT,
    SERVO_OUTPUT_RAW; a HEARTBEAT every tenth tick), measured with tracemalloc."""
    import tracemalloc

    from pymavlink.dialects.v20 import common as m

    from fleet.supervisor import TelemetryLog

    print("## Supervisor memory for telemetry")
    print(f"`python bench/bench_fleet_sitl.py --only memory --memory-ticks {ticks}`\n")
    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)

    def frame(msg):
        return mav.decode(bytearray(msg.pack(mav)))

    hb = frame(m.MAVLink_heartbeat_message(12, 0, 129, 5, 4, 3))
    log = TelemetryLog(1.0)
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    for k in range(ticks):
        tb = 100 * k
        msgs = [frame(m.MAVLink_local_position_ned_message(tb, 1.0 + k, 2.0, 0, 0.5, 0.1, 0)),
                frame(m.MAVLink_attitude_message(tb, 0, 0, 0.3, 0, 0, 0.01)),
                frame(m.MAVLink_nav_controller_output_message(0, 0, 0, 0, 0, 0, 0, 0.2)),
                frame(m.MAVLink_servo_output_raw_message(tb * 1000, 0, *([1500] * 8),
                                                         *([0] * 8))),
                *(frame(m.MAVLink_named_value_float_message(tb, n, 0.5))
                  for n in (b"PATH_TAU", b"BETA", b"COORD_ERR"))]
        if k % 10 == 0:
            msgs.insert(0, hb)
        for msg in msgs:
            log(1, msg, 0.1 * k)
    used = tracemalloc.get_traced_memory()[0] - base
    tracemalloc.stop()
    per = used / ticks
    hour = per * 10 * 3600 * 32 / 1e9
    print("| what | bytes per vehicle log tick | 32 vehicles, 1 h at 10 Hz |")
    print("|---|---|---|")
    print(f"| `fleet.supervisor.TelemetryLog`, {ticks} ticks of one vehicle | {per:.0f} | "
          f"{hour:.2f} GB |\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("realtime", "fast", "intake", "memory"))
    ap.add_argument("--memory-ticks", type=int, default=20000)
    ap.add_argument("--sizes", default="8,16,24,32,40,48")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--fast-n", type=int, default=8)
    ap.add_argument("--fast-speedups", default="10,15,20")
    ap.add_argument("--fast-wall", type=float, default=12.0)
    ap.add_argument("--pause", type=float, default=10.0,
                    help="seconds of rest between two fleets (their teardown settles)")
    ap.add_argument("--intake-seconds", type=float, default=3.0)
    a = ap.parse_args(argv)
    print(f"(load average at start: {os.getloadavg()[0]:.2f}; {os.cpu_count()} cores)\n")
    if a.only in (None, "intake"):
        bench_intake(a.intake_seconds)
    if a.only in (None, "memory"):
        bench_memory(a.memory_ticks)
    if a.only in (None, "fast"):
        bench_fast(a.fast_n, [float(x) for x in a.fast_speedups.split(",")], a.fast_wall,
                   a.pause)
    if a.only in (None, "realtime"):
        bench_realtime([int(x) for x in a.sizes.split(",")], a.duration, a.pause)
    return 0


if __name__ == "__main__":
    sys.exit(main())
