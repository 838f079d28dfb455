"""CPU of one coordinated SITL control period, in one process, and a digest of what it sent.

::

    python bench/bench_vehicle_step.py [--n 8] [--steps 1500] [--sleep 0]
    python bench/bench_vehicle_step.py --n 1 --steps 300 --sleep 0.09 --positions

N coordinated INFANTE AUVs of ``bench/bench_fleet_sitl.py``'s real-time mission (the
mission of ``bench/bench_vehicle_cpu.py``), each a :class:`vehicle_sim.sitl.Sitl` with its
MAVLink endpoint (telemetry to a local UDP sink, the streams and rates ``fleet run``
sets), its :class:`vehicle_sim.fleet_link.FleetLink` and the channel model, in one process:
zenoh is replaced by handing each published record to the neighbours' links, and the
clocks by a counter advanced one control period per round (the vehicles step in
lockstep, then a GCS HEARTBEAT every second). Configured as the supervisor does
(telemetry intervals, IDLE, arm, MISSION_START into COORDINATED).

Printed: the CPU time (``time.thread_time``) of one vehicle's control period
(:meth:`Sitl.step` and the endpoint's poll between periods), the minimum and first
quartile over blocks of 100 rounds, and the SHA-256 of every telemetry datagram and of
every record published, in order. With a fake clock the run is deterministic: two trees
with the same digests sent the same bytes (MAVLink frames, their sequence numbers and
times, the coordination records), so a change that only makes the period cheaper keeps
both digests. The CPU figure is the hot-loop cost (caches warm); a vehicle at real time
sleeps between batches of periods and pays more per period (``--sleep 0.1`` sleeps
before every fifth round, as the paced loop does; ``bench_vehicle_cpu.py`` measures the
real thing). ``--positions`` runs ``--steps`` more rounds and prints the mean CPU of a
period by its place in its batch of five (the first one, right after the sleep, also
sends the telemetry): with ``--n 1 --sleep 0.09`` that is the shape of a paced vehicle at
real time, most of a batch's extra cost in its first period (BENCHMARKS.md, session 5).
"""
from __future__ import annotations

import argparse
import hashlib
import os
import socket
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parent.parent
if not os.environ.get("PYTHONPATH"):    # else that tree's code (compare trees with it)
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_fleet_sitl import _mission  # noqa: E402
from autopilot.loop import Mode  # noqa: E402
from comms.coordination import decode, encode  # noqa: E402
from comms.mavlink_codec import mavlink as F  # noqa: E402
from comms.zenoh_transport import Received, RecordKind  # noqa: E402
from vehicle_sim.__main__ import build_setup  # noqa: E402
from vehicle_sim.fleet_link import FleetLink  # noqa: E402
from vehicle_sim.mission import load_mission  # noqa: E402
from vehicle_sim.sitl import Sitl, SitlSettings  # noqa: E402

#: ``fleet run``'s streams at the mission's 10 Hz log rate, and those it turns off.
ON = (F.MAVLINK_MSG_ID_LOCAL_POSITION_NED, F.MAVLINK_MSG_ID_ATTITUDE,
      F.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, F.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
      F.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)
OFF = (F.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, F.MAVLINK_MSG_ID_VFR_HUD)


class _Clock:
    t = 1000.0

    def __call__(self) -> float:
        return self.t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=8, help="vehicles")
    ap.add_argument("--steps", type=int, default=1500, help="rounds measured (x 100)")
    ap.add_argument("--sleep", type=float, default=0.0,
                    help="wall s slept before every fifth round (0: none)")
    ap.add_argument("--positions", action="store_true",
                    help="also print the mean CPU of a period by its place after the sleep")
    a = ap.parse_args(argv)
    clock = _Clock()
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sink.setblocking(False)
    port = sink.getsockname()[1]
    tele, recs = hashlib.sha256(), hashlib.sha256()
    links: dict[int, FleetLink] = {}

    class Transport:
        def __init__(self, vid: int) -> None:
            self.vid = vid

        def publish(self, rec, truth_xy=None) -> None:
            data = encode(rec)
            recs.update(data + repr(truth_xy).encode())
            xy = None if truth_xy is None else (float(truth_xy[0]), float(truth_xy[1]))
            for link in links.values():
                if self.vid in link.neighbours:
                    link.on_record(Received(RecordKind.COORD, decode(data), "bench", data,
                                            clock(), xy))

    with tempfile.TemporaryDirectory(prefix="bench-step-") as d:
        p = Path(d) / "step.toml"
        p.write_text(_mission(a.n, 1e4))
        mission = load_mission(p)
    cs = mission.coordination
    sitls = []
    for spec in mission.vehicles:
        link = FleetLink(spec.id, cs.graph.neighbours(spec.id), cs.channel.link, mission.seed,
                         speedup=1.0, clock=clock, duration_s=mission.duration_s)
        link.transport = Transport(spec.id)
        links[spec.id] = link
        setup = build_setup(mission, spec, has_path=True, coordinated=True, link=link)
        s = Sitl(setup, SitlSettings(sysid=spec.id, listen="udpin:127.0.0.1:0",
                                     gcs=(f"udpout:127.0.0.1:{port}",), max_lag_s=10.0),
                 clock=clock, unix_time=lambda: 1.7e9)
        sitls.append(s)

    def command(s, cmd, *p):
        p = tuple(float(v) for v in p) + (0.0,) * (7 - len(p))
        r = s.on_command(SimpleNamespace(command=cmd, params=p))
        assert r.result == F.MAV_RESULT_ACCEPTED, r

    for s in sitls:
        for mid in ON:
            s.endpoint.set_interval(mid, 1e5)
        for mid in OFF:
            s.endpoint.set_interval(mid, -1)
        command(s, F.MAV_CMD_DO_SET_MODE, 1, Mode.IDLE.value)
        command(s, F.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    for s in sitls:
        command(s, F.MAV_CMD_MISSION_START, 0)
        s.endpoint.__enter__()

    def drain() -> None:
        while True:
            try:
                tele.update(sink.recv(65536))
            except BlockingIOError:
                return

    drain()
    dt = sitls[0].dt

    pos_cpu, pos_n = [0.0] * 5, [0] * 5
    tt = time.thread_time

    def run(rounds: int, positions: bool = False) -> None:
        for k in range(rounds):
            if a.sleep and k % 5 == 0:
                time.sleep(a.sleep)
            c0 = tt() if positions else 0.0
            for s in sitls:
                if k % 50 == 0:
                    s.on_heartbeat(255, 190, F.MAV_TYPE_GCS)
                s.step()
                s.endpoint.poll_input(4)
            if positions:
                pos_cpu[k % 5] += tt() - c0
                pos_n[k % 5] += a.n
            clock.t += dt
            if k % 20 == 0:
                drain()

    run(50)
    blocks = []
    for _ in range(max(1, a.steps // 100)):
        c0 = time.thread_time()
        run(100)
        blocks.append((time.thread_time() - c0) / (100 * a.n))
    if a.positions:
        run(max(5, a.steps - a.steps % 5), positions=True)
    drain()
    for s in sitls:
        s.endpoint.close()
    blocks.sort()
    print(f"{a.n} vehicles: {1e6 * blocks[0]:.1f} us per control period (min over blocks of "
          f"100; first quartile {1e6 * blocks[len(blocks) // 4]:.1f}); telemetry "
          f"{tele.hexdigest()[:16]}, records {recs.hexdigest()[:16]}")
    if a.positions:
        print("us per period by its place in the batch of five (1st = after the sleep, "
              "with the telemetry): " + ", ".join(
                  f"{1e6 * c / max(1, m):.0f}" for c, m in zip(pos_cpu, pos_n)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
