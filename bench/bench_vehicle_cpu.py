"""CPU of one coordinated SITL vehicle process at real time, per vehicle, in a fleet.

::

    python bench/bench_vehicle_cpu.py --n 16 --warmup 4 --window 15
    python bench/bench_vehicle_cpu.py --trees /work/base,. --repeats 3   # old/new, alternated

One ``fleet run`` supervisor (``fleet.supervisor.Supervisor``) and N coordinated INFANTE
AUVs (the mission of ``bench/bench_fleet_sitl.py --only realtime``: decentralized PF
coordination on a line graph, 50 Hz control, 100 Hz physics, 10 Hz telemetry, one record
per vehicle per second) at speed-up 1. ``--warmup`` wall seconds after the supervisor's
MISSION_START burst, each vehicle process's CPU time (``utime + stime`` of
``/proc/<pid>/stat``) is read, and again ``--window`` wall seconds later: its CPU share is
the difference over the wall time between the two reads (1.0 = one core). Printed: the
median over the vehicles (the figure), their min and max, the medians of the main
thread's share and of the other threads' (zenoh's runtimes), the vehicles' own late control
steps over the run (NAMED_VALUE_INT ``STEPS``/``LATE_STEPS``), and the 1-minute load.

``--pace-quantum S`` writes ``[sim] pace_quantum_s = S`` into the mission (the vehicles'
wake-up period; trees from c7ed2c4 on read it). In ``--trees``, an entry ``TREE@S`` runs
that tree with that quantum: ``--trees /work/base,.,.@0.5``.

``--trees A,B,...`` runs the same measurement once per tree and repeat, in the order
A, B, A, B, ... (each in a child process with ``PYTHONPATH=<tree>``, so the supervisor
and the vehicles are that tree's code), and prints every run and, per tree, the median of
its runs and its ratio to the first tree's. The machine's speed changes from one minute to
the next, so compare trees in one sitting, alternated, and read the ratio.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if not os.environ.get("PYTHONPATH"):
    sys.path.insert(0, str(ROOT))

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_fleet_sitl import _mission  # noqa: E402  (the realtime benchmark's mission)


def _load_mission(path):
    try:                                # the mission schema moved below the SITL (df8dcad)
        from vehicle_sim.mission import load_mission
    except ImportError:
        from fleet.mission import load_mission
    return load_mission(path)


def _cpu_s(pid: int, tick: float) -> float | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / tick


def _threads_cpu_s(pid: int, tick: float) -> tuple[float, float] | None:
    """(main thread, all other threads) CPU seconds of a process: the other threads of a
    vehicle are zenoh's (tx, rx, net, acc runtimes) and its callbacks."""
    main = other = 0.0
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return None
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        c = (int(fields[11]) + int(fields[12])) / tick
        if tid == str(pid):
            main += c
        else:
            other += c
    return main, other


def measure(n: int, warmup: float, window: float, quantum: float | None = None) -> dict:
    """One fleet of ``n`` vehicles; the CPU share of each vehicle over the window."""
    from fleet.supervisor import RunOptions, Supervisor

    duration = warmup + window + 3.0
    tick = float(os.sysconf("SC_CLK_TCK"))
    with tempfile.TemporaryDirectory(prefix="bench-cpu-") as d:
        p = Path(d) / "cpu.toml"
        text = _mission(n, duration)
        if quantum is not None:
            text = text.replace("[sim]\n", f"[sim]\npace_quantum_s = {quantum!r}\n", 1)
        p.write_text(text)
        mission = _load_mission(p)
        sup = Supervisor(mission, RunOptions(speedup=1.0, base_port=None, live=False,
                                             tlogs=False, lost_periods=1.8,
                                             heartbeat_timeout_s=20.0 + 3.0 * n),
                         stream=open(os.devnull, "w"))
        shares: list[float] = []
        split: tuple[list[float], list[float]] = ([], [])
        stop = threading.Event()
        load = [os.getloadavg()[0], math.nan]

        def own_count(vid):
            named = sup.gcs.vehicle(vid).named
            if "STEPS" in named and "LATE_STEPS" in named:
                return named["STEPS"], named["LATE_STEPS"]
            return None

        counts0: dict[int, tuple] = {}

        def monitor():
            while sup.w0_wall is None or sup.launcher is None:
                if stop.wait(0.05):
                    return
            if stop.wait(max(0.0, sup.w0_wall + warmup - time.monotonic())):
                return
            pids = [v.pid for v in sup.launcher.vehicles.values() if v.pid is not None]
            for vid in sup.ids:
                c = own_count(vid)
                if c is not None:
                    counts0[vid] = c
            w0 = time.monotonic()
            c0 = {pid: _cpu_s(pid, tick) for pid in pids}
            t0 = {pid: _threads_cpu_s(pid, tick) for pid in pids}
            if stop.wait(window):
                return
            w1 = time.monotonic()
            c1 = {pid: _cpu_s(pid, tick) for pid in pids}
            t1 = {pid: _threads_cpu_s(pid, tick) for pid in pids}
            for pid in pids:
                if t0[pid] is not None and t1[pid] is not None:
                    split[0].append((t1[pid][0] - t0[pid][0]) / (w1 - w0))
                    split[1].append((t1[pid][1] - t0[pid][1]) / (w1 - w0))
            load[1] = os.getloadavg()[0]
            for pid in pids:
                if c0[pid] is not None and c1[pid] is not None:
                    shares.append((c1[pid] - c0[pid]) / (w1 - w0))

        th = threading.Thread(target=monitor, daemon=True)
        th.start()
        err = None
        try:
            sup.run()
        except Exception as exc:  # noqa: BLE001 - report it
            err = f"{type(exc).__name__}: {exc}"
        stop.set()
        th.join(2)
        steps = late = 0
        for vid in sup.ids:
            c1 = own_count(vid)
            if c1 is not None and vid in counts0:
                steps += c1[0] - counts0[vid][0]
                late += c1[1] - counts0[vid][1]
        sup.cleanup()
    return {"n": n, "shares": shares,
            "median": statistics.median(shares) if shares else math.nan,
            "min": min(shares) if shares else math.nan,
            "max": max(shares) if shares else math.nan,
            "main": statistics.median(split[0]) if split[0] else math.nan,
            "others": statistics.median(split[1]) if split[1] else math.nan,
            "steps": steps, "late": late, "load": load, "error": err}


def _line(tag: str, r: dict) -> str:
    late = f"{100 * r['late'] / r['steps']:.2f} % of {r['steps']}" if r["steps"] else "-"
    return (f"| {tag} | {r['n']} | **{100 * r['median']:.2f} %** | {100 * r['min']:.2f} .. "
            f"{100 * r['max']:.2f} % | {100 * r['main']:.2f} % | {100 * r['others']:.2f} % | "
            f"{late} | {r['load'][0]:.2f}, {r['load'][1]:.2f} |"
            + (f" {r['error']}" if r["error"] else ""))


HEAD = ("| tree | vehicles | CPU per vehicle (median) | min .. max | main thread (median) | "
        "zenoh threads (median) | late control steps (from warm-up on) | load 1 min (before, "
        "end of window) |\n|---|---|---|---|---|---|---|---|")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=16, help="vehicles")
    ap.add_argument("--warmup", type=float, default=4.0,
                    help="wall s after MISSION_START before the window")
    ap.add_argument("--window", type=float, default=15.0, help="wall s measured")
    ap.add_argument("--trees", default=None,
                    help="comma-separated source trees to compare, alternated")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--pause", type=float, default=5.0, help="rest between two fleets, s")
    ap.add_argument("--json", action="store_true", help="one JSON line (for --trees)")
    ap.add_argument("--pace-quantum", type=float, default=None, metavar="S",
                    help="[sim] pace_quantum_s of the mission (default: none, the tree's own)")
    a = ap.parse_args(argv)
    if a.trees is None:
        r = measure(a.n, a.warmup, a.window, a.pace_quantum)
        if a.json:
            print(json.dumps(r))
        else:
            print(HEAD)
            print(_line(os.environ.get("PYTHONPATH") or str(ROOT), r))
        return 0 if r["error"] is None else 1
    entries = []            # (label, tree, quantum)
    for e in a.trees.split(","):
        path, _, q = e.partition("@")
        tree = str(Path(path).resolve())
        entries.append((tree + (f"@{q}" if q else ""), tree, float(q) if q else a.pace_quantum))
    trees = [label for label, _, _ in entries]
    print(f"(load average at start: {os.getloadavg()[0]:.2f}; {os.cpu_count()} cores; "
          f"{a.n} vehicles, {a.window:g} s window after {a.warmup:g} s)\n")
    print(HEAD, flush=True)
    runs: dict[str, list[float]] = {t: [] for t in trees}
    first = True
    for _ in range(a.repeats):
        for t, tree, q in entries:
            if not first:
                time.sleep(a.pause)
            first = False
            env = dict(os.environ, PYTHONPATH=tree)
            p = subprocess.run([sys.executable, __file__, "--n", str(a.n), "--warmup",
                                str(a.warmup), "--window", str(a.window), "--json"]
                               + ([] if q is None else ["--pace-quantum", repr(q)]),
                               env=env, cwd=tree, capture_output=True, text=True)
            try:
                r = json.loads(p.stdout.strip().splitlines()[-1])
            except (ValueError, IndexError):
                print(f"| {t} | run failed: {p.stderr.strip()[-300:]} |", flush=True)
                continue
            runs[t].append(r["median"])
            print(_line(t, r), flush=True)
    print()
    base = statistics.median(runs[trees[0]]) if runs[trees[0]] else math.nan
    for t in trees:
        if runs[t]:
            m = statistics.median(runs[t])
            print(f"{t}: median of {len(runs[t])} runs {100 * m:.2f} % of a core per "
                  f"vehicle, ratio to {trees[0]}: {m / base:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
