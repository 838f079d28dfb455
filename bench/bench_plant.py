"""Median cost of one truth-plant step and of one allocate() call.

Usage::

    python bench/bench_plant.py [--repeat 15] [--number 2000]

Each figure is the median over ``--repeat`` batches of the mean over ``--number`` calls
(time.perf_counter), printed in microseconds with the command that produced it. The
machine is shared: run it alone and read the spread (min .. max of the batch means).
"""
from __future__ import annotations

import argparse
import os
import platform
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from autopilot.allocation import allocate, default_table  # noqa: E402
from autopilot.models import SIRENE, UNICYCLE_CH4  # noqa: E402
from vehicle_sim.world import (  # noqa: E402
    ForceCommand,
    KinematicCommand,
    PlantMode,
    SimVehicle,
    ThrustCommand,
)


from _timing import time_calls as _time  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=15, help="batches (median taken)")
    p.add_argument("--number", type=int, default=2000, help="calls per batch")
    args = p.parse_args(argv)
    table = default_table(SIRENE)
    cases = []

    a = allocate(table, 2351.0, 40.0, 150.0, 1.5)
    assert a.ok
    cases.append(("allocate, SIRENE 3 thrusters, unsaturated (u = 1.5 m/s)",
                  lambda: allocate(table, 2351.0, 40.0, 150.0, 1.5)))
    a = allocate(table, 2351.0, 0.0, 8000.0, 1.5)
    assert a.saturated
    cases.append(("allocate, SIRENE 3 thrusters, yaw+surge saturated",
                  lambda: allocate(table, 2351.0, 0.0, 8000.0, 1.5)))
    a = allocate(table, 2351.0, 1e5, 150.0, 0.3)
    assert a.saturated
    cases.append(("allocate, SIRENE 3 thrusters, sway saturated + refill",
                  lambda: allocate(table, 2351.0, 1e5, 150.0, 0.3)))
    under = default_table(SIRENE, with_tunnel=False)
    cases.append(("allocate, SIRENE stern pair only (underactuated)",
                  lambda: allocate(under, 2351.0, 0.0, 150.0, 1.5)))

    w = SimVehicle(SIRENE, (0.0, 0.0, 0.0, 1.5, 0.0, 0.0), thrusters=table)
    cmd = ThrustCommand(allocate(table, 2351.0, 0.0, 20.0, 1.5).thrust_n)
    cases.append(("plant step, RK4 h = 0.01 s, SIRENE + 3 lagged thrusters",
                  lambda: w.step(cmd)))
    wf = SimVehicle(SIRENE, (0.0, 0.0, 0.0, 1.5, 0.0, 0.0))
    fc = ForceCommand(2351.0, 0.0, 20.0)
    cases.append(("plant step, RK4 h = 0.01 s, SIRENE, ideal forces", lambda: wf.step(fc)))
    wk = SimVehicle(SIRENE, (0.0,) * 6, mode=PlantMode.KINEMATIC)
    kc = KinematicCommand(1.5, 0.05)
    cases.append(("plant step, RK4 h = 0.01 s, kinematic", lambda: wk.step(kc)))
    wu = SimVehicle(UNICYCLE_CH4, (0.0,) * 6, thrusters=default_table(UNICYCLE_CH4))
    uc = ThrustCommand((0.5, 0.4))
    cases.append(("plant step, RK4 h = 0.01 s, unicycle + 2 wheels", lambda: wu.step(uc)))

    print(f"command: python bench/bench_plant.py --repeat {args.repeat} --number {args.number}")
    print(f"python {platform.python_version()} on {platform.machine()}, "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'case':62s} {'median us':>10s} {'min..max':>16s}")
    for name, fn in cases:
        med, lo, hi = _time(fn, args.repeat, args.number)
        print(f"{name:62s} {med:10.2f} {lo:7.2f}..{hi:7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
