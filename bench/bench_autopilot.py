"""Onboard autopilot cost and single-vehicle simulation speed (issue 2's performance targets).

Usage::

    python bench/bench_autopilot.py [--repeat 15] [--number 2000] [--sim-runs 3]

Figures (medians over ``--repeat`` batches of ``--number`` calls; the spread is min..max of
the batch means):

- one autopilot step of AUV path following (SIRENE, S-path, model-based side-slip
  derivatives) *plus* thruster allocation on the default table (target <= 50 us);
- the same for AUV path tracking and unicycle path tracking, and the loop's own overhead;
- one truth-plant step (RK4, three lagged thrusters);
- single-vehicle simulated seconds per wall second at 50 Hz control and 100 Hz physics
  (``fleet.sim.run_mission`` on an in-memory mission: INFANTE path following on the
  S-path, 300 s; target >= 200), median of ``--sim-runs`` runs.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from autopilot.allocation import allocate, default_table  # noqa: E402
from autopilot.auv_pf import AUVPathFollowing, AUVPFGains, YawRateLaw  # noqa: E402
from autopilot.auv_pt import AUVPathTracking, AUVPTGains  # noqa: E402
from autopilot.loop import LoopState, Mode, Task, loop_step  # noqa: E402
from autopilot.models import SIRENE, UNICYCLE_CH4  # noqa: E402
from autopilot.paths import S_PATH_TABLE_5_2, PolynomialPath, Sinusoid  # noqa: E402
from autopilot.types import Reference, VehicleState  # noqa: E402
from autopilot.unicycle import UnicyclePT  # noqa: E402
from vehicle_sim.thrusters import ThrusterBank  # noqa: E402
from vehicle_sim.world import SimVehicle  # noqa: E402


from _timing import time_calls as _time  # noqa: E402


def sim_mission(duration_s: float) -> dict:
    return {
        "mission": {"name": "bench-infante-pf", "duration_s": duration_s, "seed": 0},
        "sim": {"physics_dt_s": 0.01, "control_rate_hz": 50, "log_rate_hz": 10},
        "path": {"type": "s-path", "tau_range": [0.0, 600.0]},
        "defaults": {"model": "infante", "controller": "auv-pf", "actuation": "under",
                     "reference": {"speed_m_s": 1.5}},
        "vehicle": [{"id": 1, "tau0": 0.0,
                     "start": {"x": 10.0, "y": -10.0, "psi": 0.5, "u": 1.0}}],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=15)
    p.add_argument("--number", type=int, default=2000)
    p.add_argument("--sim-runs", type=int, default=3)
    p.add_argument("--sim-duration", type=float, default=300.0)
    args = p.parse_args(argv)

    s_path = PolynomialPath(*S_PATH_TABLE_5_2, tau_range=(0.0, 150.0))
    table = default_table(SIRENE)
    st = VehicleState(x=30.0, y=20.0, psi=1.2, u=1.4, v=0.2, r=0.05)
    ref = Reference(t=10.0, u_d=1.5)
    pf = AUVPathFollowing(model=SIRENE, gains=AUVPFGains(yaw_rate_law=YawRateLaw.CASCADE))
    pf_mem = pf.init_memory(st, s_path, ref, 40.0)

    def pf_step():
        out, _ = pf.step(st, s_path, ref, pf_mem, 0.02)
        allocate(table, out.tau_u, out.tau_v, out.tau_r, st.u)

    sin = Sinusoid()
    pt = AUVPathTracking(model=SIRENE, gains=AUVPTGains(lam=0.5))
    ref_pt = Reference(t=10.0, tau_d=12.0, tau_d_dot=1.0)
    st_pt = VehicleState(x=11.0, y=-2.0, psi=0.3, u=1.0, v=0.05, r=0.02)
    pt_mem = pt.init_memory(st_pt, sin, ref_pt)

    def pt_step():
        out, _ = pt.step(st_pt, sin, ref_pt, pt_mem, 0.02)
        allocate(table, out.tau_u, out.tau_v, out.tau_r, st_pt.u)

    upt = UnicyclePT(model=UNICYCLE_CH4)
    upt_mem = upt.init_memory(st_pt, sin, ref_pt)

    def upt_step():
        upt.step(st_pt, sin, ref_pt, upt_mem, 0.02)

    task = Task(controllers={Mode.PATH_FOLLOWING: pf}, path=s_path, model=SIRENE, tau0=40.0)
    ls0, _ = loop_step(task, st, 0.0, LoopState(mode=Mode.PATH_FOLLOWING), 0.02)[1], None

    def loop_pf():
        loop_step(task, st, 1.0, ls0, 0.02)

    world = SimVehicle(SIRENE, st, thrusters=ThrusterBank(table, 0.2))
    alloc = allocate(table, 500.0, 0.0, 100.0, 1.4)

    def plant_step():
        world.step(alloc)

    cmd = "python bench/bench_autopilot.py " + " ".join(argv if argv is not None else sys.argv[1:])
    print(f"# {cmd.strip()}")
    print(f"# {platform.python_implementation()} {platform.python_version()}, "
          f"{platform.machine()}, {os.cpu_count()} cpu, load {os.getloadavg()[0]:.2f}")
    rows = [
        ("AUV PF step (SIRENE, S-path, side-slip) + allocate", pf_step, 50.0),
        ("AUV PT step (SIRENE, sinusoid) + allocate", pt_step, 50.0),
        ("unicycle PT step (sinusoid)", upt_step, None),
        ("loop_step, AUV PF (law + loop)", loop_pf, None),
        ("plant step: RK4 + 3 lagged thrusters", plant_step, None),
    ]
    for name, fn, target in rows:
        med, lo, hi = _time(fn, args.repeat, args.number)
        tgt = f"  (target <= {target:.0f} us)" if target else ""
        print(f"{name:55s} median {med:7.1f} us  [{lo:.1f} .. {hi:.1f}]{tgt}")

    from vehicle_sim.mission import parse_mission
    from fleet.sim import run_mission

    mission = parse_mission(sim_mission(args.sim_duration), file="<bench>")
    speeds = []
    for _ in range(args.sim_runs):
        t0 = time.perf_counter()
        res = run_mission(mission)
        wall = time.perf_counter() - t0
        speeds.append(args.sim_duration / wall)
    tel = res.telemetry
    final_ye = abs(float(tel["ye"][-1]))
    print(f"{'single vehicle, 50 Hz control / 100 Hz physics':55s} median "
          f"{statistics.median(speeds):7.0f} sim s / wall s  [{min(speeds):.0f} .. "
          f"{max(speeds):.0f}]  (target >= 200; final |ye| {final_ye:.3g} m)")
    if not math.isfinite(final_ye):
        print("warning: the benchmark run diverged", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
