"""Benchmark of the in-process coordinated fleet (``python bench/bench_fleet.py``).

1. 100 kinematic unicycles (the chapter-6 robots) in decentralized coordinated path
   tracking (6.48, filtered target update) on a ring graph, in-line abreast along a
   straight baseline, one 16-byte record per vehicle every 2 s through the acoustic
   channel model: simulated seconds per wall-clock second on one core (target >= 20).
2. Coordination traffic of every ``examples/ch6_*.toml``: bytes per message and mean
   bytes per second per vehicle (targets <= 16 B and <= 8 B/s), from a run of each
   example shortened to ``--example-duration`` seconds (the traffic rate does not depend
   on the length).

Prints the figures; writes nothing. ``--quick`` runs a shorter fleet benchmark.
"""
from __future__ import annotations

import argparse
import glob
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from vehicle_sim.mission import load_mission, parse_mission  # noqa: E402
from fleet.sim import run_mission  # noqa: E402


def fleet_mission(n: int, duration_s: float, control_hz: float, message_period_s: float,
                  spacing_m: float = 5.0) -> dict:
    """The benchmark mission as a TOML-like dict (parse_mission validates it)."""
    vehicles = []
    for k in range(n):
        lateral = spacing_m * ((k + 1) // 2) * (1 if k % 2 == 1 else -1) if k else 0.0
        vehicles.append({"id": k + 1, "tau0": 0.0,
                         "start": {"x": -3.0, "y": lateral + 1.0, "psi": 0.0,
                                   "u": 0.5}})
    dt = 1.0 / control_hz
    return {
        "mission": {"name": f"bench-{n}-unicycles-ring", "duration_s": duration_s, "seed": 1},
        "sim": {"physics_dt_s": dt, "control_rate_hz": control_hz,
                "log_rate_hz": 1.0,
                "plant": "kinematic"},
        "path": {"type": "line", "start_m": [0.0, 0.0], "heading_rad": 0.0},
        "defaults": {"model": "unicycle-ch6", "controller": "unicycle-pt",
                     "gains": {"tau_law": "filtered", "lambda_f": 2.0, "mu": 0.6}},
        "formation": {"law": "decentralized-pt", "pattern": "in-line", "spacing_m": spacing_m,
                      "gains": {"omega0": 0.5, "k_c": 1.0}},
        "graph": {"topology": "ring"},
        "channel": {"message_period_s": message_period_s, "delay_s": 1.0},
        "vehicle": vehicles,
    }


def bench_fleet(n: int, duration_s: float, control_hz: float) -> dict:
    m = parse_mission(fleet_mission(n, duration_s, control_hz, 2.0), "<bench>")
    t0 = time.process_time()
    w0 = time.perf_counter()
    res = run_mission(m)
    cpu = time.process_time() - t0
    wall = time.perf_counter() - w0
    c = res.summary_extra["fleet"]["coordination"]
    return {"vehicles": n, "duration_s": duration_s, "control_hz": control_hz,
            "wall_s": wall, "cpu_s": cpu, "sim_s_per_wall_s": duration_s / wall,
            "sim_s_per_cpu_s": duration_s / cpu,
            "bytes_per_message": c["bytes_per_message"],
            "bytes_per_s_per_vehicle": c["mean_bytes_per_s_per_vehicle"],
            "final_disagreement": c["final_disagreement"]}


def bench_examples(duration_s: float) -> list[dict]:
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "examples")
    out = []
    for f in sorted(glob.glob(os.path.join(here, "ch6_*.toml"))):
        m = load_mission(f)
        if m.coordination is None:
            continue
        m = m.with_overrides(duration_s=min(duration_s, m.duration_s))
        res = run_mission(m)
        c = res.summary_extra["fleet"]["coordination"]
        per = [v["bytes_per_s"] for v in res.summary_extra["vehicles"].values()]
        out.append({"example": os.path.basename(f), "bytes_per_message": c["bytes_per_message"],
                    "mean_bytes_per_s_per_vehicle": c["mean_bytes_per_s_per_vehicle"],
                    "max_bytes_per_s_vehicle": max(per),
                    "message_period_s": c["message_period_s"]})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=100)
    ap.add_argument("--duration", type=float, default=60.0, help="simulated s (default 60)")
    ap.add_argument("--control-hz", type=float, default=10.0)
    ap.add_argument("--example-duration", type=float, default=60.0)
    ap.add_argument("--quick", action="store_true", help="20 simulated s, no examples")
    ap.add_argument("--repeat", type=int, default=5, help="fleet runs (median reported)")
    args = ap.parse_args(argv)
    dur = 20.0 if args.quick else args.duration
    runs = [bench_fleet(args.vehicles, dur, args.control_hz) for _ in range(max(1, args.repeat))]
    rates = sorted(x["sim_s_per_wall_s"] for x in runs)
    r = sorted(runs, key=lambda x: x["sim_s_per_wall_s"])[len(runs) // 2]
    print(f"fleet: {r['vehicles']} unicycles, decentralized PT (6.48) on a ring, kinematic, "
          f"control {r['control_hz']:g} Hz, one record / 2 s / vehicle, 1 s delay")
    print(f"  {r['duration_s']:g} simulated s, median of {len(runs)} runs: {r['wall_s']:.2f} s "
          f"wall ({r['cpu_s']:.2f} s CPU): {r['sim_s_per_wall_s']:.1f} sim s per wall s "
          f"[{rates[0]:.1f} .. {rates[-1]:.1f}], {r['sim_s_per_cpu_s']:.1f} per CPU s "
          f"(target >= 20)")
    print(f"  traffic {r['bytes_per_message']} B/message, {r['bytes_per_s_per_vehicle']:.2f} B/s "
          f"per vehicle; final disagreement {r['final_disagreement']:.2e}")
    if not args.quick:
        print("examples (coordination traffic):")
        for e in bench_examples(args.example_duration):
            print(f"  {e['example']:<34} {e['bytes_per_message']} B/msg, "
                  f"mean {e['mean_bytes_per_s_per_vehicle']:.2f} B/s/vehicle, "
                  f"max {e['max_bytes_per_s_vehicle']:.2f} (period {e['message_period_s']} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
