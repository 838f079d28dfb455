"""``fleet run`` killed with SIGKILL: what it leaves behind (issue 11, acceptance: 0 orphans
and 0 bound ports in 20 SIGKILLs, one with a SIGSTOPped vehicle).

::

    python bench/bench_orphans.py                    # 20 trials, 4 coordinated vehicles
    python bench/bench_orphans.py --trials 40 --vehicles 2 --lone

Each trial starts ``fleet run`` (``--base-port auto``, its temporary files in a private
``TMPDIR``) and SIGKILLs it at one of three phases in turn: start-up (its vehicle
processes exist), ready (they answer) and supervising (the mission started); every
fourth trial first SIGSTOPs one vehicle. Counted after up to 10 s: vehicle processes
still running (recognised by their environment, ``AUV_FLEET_PARENT_PID``, so one started
a moment before the kill counts too), their MAVLink UDP ports still bound, the time
until all were gone, and the ``fleet run`` temporary directories (each run reclaims its
killed predecessor's: one is left at the end, removed by the next run).

The CI test (``tests/test_fault_fleet.py``) runs four such trials.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from _fault_support import PHASES, run_dirs, sigkill_trial  # noqa: E402
from _support import LINE_FORMATION, kinematic_mission  # noqa: E402

FORMATION = LINE_FORMATION


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--vehicles", type=int, default=4)
    ap.add_argument("--lone", action="store_true", help="independent vehicles (no zenoh)")
    ap.add_argument("--speedup", type=float, default=5.0)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-orphans-") as d:
        d = Path(d)
        tmp = d / "tmp"
        tmp.mkdir()
        vehicles = [(i + 1, 0.0, 4.0 * i) for i in range(args.vehicles)]
        mission = d / "m.toml"
        mission.write_text(kinematic_mission("bench-orphans", 60.0, vehicles,
                                             extra="" if args.lone else FORMATION))
        rows = []
        for k in range(args.trials):
            phase = PHASES[k % len(PHASES)]
            stop = k % 4 == 1
            t = sigkill_trial(mission, d / f"out{k}", tmp, phase, stop_vehicle=stop,
                              n_vehicles=args.vehicles, speedup=args.speedup)
            rows.append(t)
            print(f"trial {k + 1:2d}: {phase:<11} {'SIGSTOP one' if stop else '':<11} "
                  f"vehicles {len(t.vehicle_pids)}, orphans {len(t.orphans)}, bound ports "
                  f"{len(t.bound_ports)}, all gone after "
                  + (f"{t.gone_after_s * 1e3:.0f} ms" if t.gone_after_s is not None
                     else "NEVER")
                  + f", run dirs {len(run_dirs(tmp))}", flush=True)
        gone = [t.gone_after_s for t in rows if t.gone_after_s is not None]
        print(f"\n{len(rows)} SIGKILLs ({sum(t.stopped_vehicle is not None for t in rows)} "
              f"with a SIGSTOPped vehicle), {args.vehicles} "
              f"{'independent' if args.lone else 'coordinated'} vehicles each: "
              f"{sum(len(t.orphans) for t in rows)} orphans, "
              f"{sum(len(t.bound_ports) for t in rows)} bound ports; all gone within "
              + (f"{max(gone) * 1e3:.0f} ms (median {statistics.median(gone) * 1e3:.0f} ms)"
                 if gone else "-")
              + f"; run directories left: {len(run_dirs(tmp))} (the last run's)")
        bad = sum(len(t.orphans) + len(t.bound_ports) for t in rows)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
