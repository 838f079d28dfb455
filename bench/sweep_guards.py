"""The guard sweep (issue 10, acceptance): seeded starts x control rates x vehicles x laws.

Every run is one vehicle of a generated mission on the straight line ``x = tau, y = 0``
(``[path] type = "line"``), the dynamic plant, the thrusters on (default tables, lag
``THRUSTER_LAG_S``), the law's default gains, driven by the in-process loop
(:class:`vehicle_sim.rig.Rig`, no I/O). Each run is classified

- ``converged``: the law's own path error ``hypot(xe, ye)`` stays <= ``CONVERGED_M`` over
  the last ``CONVERGED_WINDOW_S`` of the run (and the vehicle never left its law);
- ``safe``: the guard tripped (:mod:`autopilot.guard`): the vehicle is in its safe mode and
  the trip has a reason;
- ``unconverged``: neither (bounded, still in its law, not within the tolerance);
- ``crash``: an exception escaped the vehicle or the world.

The plant input is instrumented: before every world step the command the world gets
(:attr:`vehicle_sim.rig.Rig.command`: thruster commands, or the force) is checked for
non-finite numbers (``nan_at_plant``).

The matrix (:data:`COMBOS`): SIRENE and INFANTE x {auv-pf, auv-pt, auv-tt} x {under,
full, transition}, and the chapter-4 unicycle x {unicycle-pf, unicycle-pt, unicycle-tt},
each at 10, 20, 50 and 100 Hz: 21 combinations x 4 rates = 84 cells. Starts (:func:`starts`, seeded): x in
[0, 20] m, |y| in [2, 15] m on either side, any heading, surge in [0.1, 1] m/s.

``--coordinated`` adds every coordinated example of :data:`FLEET_EXAMPLES` (each
coordination law the examples use) at the four rates, starts moved by a seeded offset,
the plant input checked the same way (per vehicle: in COORDINATED at the end, in the safe
mode with a reason, or a crash; no convergence claim at these horizons).

Run ``PYTHONPATH=. python bench/sweep_guards.py [--starts N] [--duration S]`` (default
6 starts per combination and rate, 504 runs, 120 s each; the coordinated examples
``--fleet-duration``, 40 s); ``tests/test_sweep_guards.py`` runs 200 runs in all (2 or 3
starts per combination and rate, :func:`plan`), 90 s each for the AUVs and 60 s for the
unicycle. Why so long: the robust AUV path following (the default) bounds the yaw rate and
acceleration, so from a start facing away from the line it first drifts out (to ~26 m)
and comes back slowly; the slowest of the test's runs is within 1 m only at ~80 s, and
one of this default run's (SIRENE auv-pf full, 20 Hz, start (6.79, -14.85, -2.97 rad,
0.23 m/s)) overshoots to 1.06 m at 90 s before converging (0.01 m at 150 s).

Measured with the laws as they were when the guard went in (default run, 40 s, 22.5 s
CPU): 504 runs, 74 converged (all 72 unicycle runs, 2 SIRENE auv-pf transition runs, at
10 and 100 Hz), 430 in HOLD with a reason (all out of the envelope), 0 unconverged, 0
crash, 0 non-finite commands at the plant. After issue 10's robust PF became the default
(and u_cmd/r_cmd left the envelope of a dynamic vehicle), 90 s: 215 converged, 288 in
HOLD with a reason (|tau_r| 166, |tau_u| 88, |tau_v| 34: the literal PT and TT laws),
1 unconverged (the run above), 0 crash, 0 non-finite commands at the plant; 158.7 s CPU.
The default run (120 s): 216 converged, 288 in HOLD with a reason, 0 unconverged, 0 crash,
0 non-finite commands at the plant; 196.9 s CPU.
"""
from __future__ import annotations

import argparse
import math
import random
import sys
import time
from collections import Counter
from dataclasses import dataclass

import tomllib
from pathlib import Path

from autopilot.loop import PATH_MODES, Mode
from fleet.coordinated import InProcessLink
from vehicle_sim.mission import parse_mission
from vehicle_sim.rig import build_rig

RATES_HZ = (10, 20, 50, 100)
AUV_LAWS = ("auv-pf", "auv-pt", "auv-tt")
ACTUATIONS = ("under", "full", "transition")
UNICYCLE_LAWS = ("unicycle-pf", "unicycle-pt", "unicycle-tt")
#: (model, law, actuation or None) for every vehicle and law.
COMBOS: tuple[tuple[str, str, str | None], ...] = tuple([(m, law, act) for m in ("sirene", "infante") for law in AUV_LAWS
                for act in ACTUATIONS] + [("unicycle-ch4", law, None) for law in UNICYCLE_LAWS])
THRUSTER_LAG_S = 0.1
DEBUG = False
SPEED_M_S = 1.0
CONVERGED_M = 1.0
CONVERGED_WINDOW_S = 2.0


@dataclass
class RunResult:
    model: str
    law: str
    actuation: str | None
    rate_hz: int
    start: tuple[float, float, float, float]
    outcome: str
    reason: str = ""
    nan_at_plant: int = 0
    final_error_m: float = math.nan
    mode: str = ""
    plant_faults: int = 0


def starts(n: int, seed: int) -> list[tuple[float, float, float, float]]:
    """``n`` seeded starts ``(x, y, psi, u)``."""
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        y = rng.uniform(2.0, 15.0) * rng.choice((-1.0, 1.0))
        out.append((rng.uniform(0.0, 20.0), y, rng.uniform(-math.pi, math.pi),
                    rng.uniform(0.1, 1.0)))
    return out


def mission_dict(model: str, law: str, actuation: str | None, rate_hz: int,
                 duration_s: float, xs: list[tuple[float, float, float, float]],
                 variant: str | None = None) -> dict:
    """A mission with one vehicle per start (``variant``: the AUV law's ``gains.variant``,
    None for the default)."""
    dflt: dict = {"model": model, "controller": law,
                  "reference": {"speed_m_s": SPEED_M_S, "tau_dot": SPEED_M_S, "tau0": 0.0}}
    if actuation is not None:
        dflt["actuation"] = actuation
    if variant is not None:
        dflt["gains"] = {"variant": variant}
    return {
        "mission": {"name": f"sweep-{model}-{law}-{actuation}-{rate_hz}", "duration_s": duration_s},
        "sim": {"physics_dt_s": 0.01 if rate_hz <= 100 else 0.005, "control_rate_hz": rate_hz,
                "log_rate_hz": 10, "plant": "dynamic"},
        "world": {"thrusters": {"enabled": True, "time_constant_s": THRUSTER_LAG_S}},
        "path": {"type": "line", "start_m": [0.0, 0.0], "heading_rad": 0.0, "ubar_m": 1.0},
        "defaults": dflt,
        "vehicle": [{"id": i + 1, "start": {"x": x, "y": y, "psi": psi, "u": u}}
                    for i, (x, y, psi, u) in enumerate(xs)],
    }


def _finite_command(cmd) -> bool:
    for name in ("thrust_n", "tau_u", "tau_v", "tau_r", "u_cmd", "r_cmd"):
        v = getattr(cmd, name, None)
        if v is None:
            continue
        vals = v if isinstance(v, (tuple, list)) else (v,)
        if not all(math.isfinite(float(x)) for x in vals):
            return False
    return True


def run_combo(model: str, law: str, actuation: str | None, rate_hz: int, duration_s: float,
              xs: list[tuple[float, float, float, float]],
              variant: str | None = None) -> list[RunResult]:
    """Every start of one combination."""
    mission = parse_mission(mission_dict(model, law, actuation, rate_hz, duration_s, xs,
                                         variant))
    dt = mission.sim.control_dt_s
    n = int(round(duration_s / dt))
    window = int(round(CONVERGED_WINDOW_S / dt))
    results = []
    for spec, x0 in zip(mission.vehicles, xs):
        res = RunResult(model, law, actuation, rate_hz, x0, "crash")
        try:
            rig = build_rig(mission, spec)
            worst_tail = 0.0
            for k in range(n):
                out = rig.control(k * dt, dt)
                if not _finite_command(rig.command):
                    res.nan_at_plant += 1
                if out.trip is not None:
                    break
                c = out.control
                if k >= n - window and c is not None:
                    e = math.hypot(c.xe, c.ye)
                    worst_tail = max(worst_tail, e if math.isfinite(e) else math.inf)
                    res.final_error_m = e
                rig.advance(dt)
            trips = rig.vehicle.trips
            res.mode = rig.vehicle.mode.name
            if trips:
                res.outcome, res.reason = "safe", trips[0].reason
                if rig.vehicle.mode in PATH_MODES or not trips[0].reason:
                    res.outcome = "crash"
            elif worst_tail <= CONVERGED_M:
                res.outcome = "converged"
            else:
                res.outcome = "unconverged"
        except Exception as exc:  # noqa: BLE001 - a crash is an outcome of the sweep
            res.reason = f"{type(exc).__name__}: {exc}"
        results.append(res)
    return results


def plan(total_runs: int) -> list[int]:
    """Starts per (combination, rate), in :data:`COMBOS` x :data:`RATES_HZ` order, for
    ``total_runs`` runs spread evenly (the first cells get one more when it does not divide)."""
    cells = len(COMBOS) * len(RATES_HZ)
    base, extra = divmod(total_runs, cells)
    return [base + (1 if i < extra else 0) for i in range(cells)]


def sweep(n_starts: int | None, duration_s: float, seed: int = 0,
          total_runs: int | None = None,
          model_duration_s: dict[str, float] | None = None) -> list[RunResult]:
    """The whole matrix: ``n_starts`` starts for each (combination, rate), or
    ``total_runs`` runs spread over them (:func:`plan`); starts seeded per cell.
    ``model_duration_s`` overrides the horizon per model (e.g. a shorter one for the
    unicycle, which converges faster)."""
    cells = len(COMBOS) * len(RATES_HZ)
    per = plan(total_runs) if total_runs is not None else [int(n_starts)] * cells
    out = []
    i = 0
    for ci, (model, law, act) in enumerate(COMBOS):
        for rate in RATES_HZ:
            n = per[i]
            i += 1
            if n:
                xs = starts(n, seed * 100003 + ci * 1009 + rate)
                horizon = (model_duration_s or {}).get(model, duration_s)
                out.extend(run_combo(model, law, act, rate, horizon, xs))
    return out


def counts(results: list[RunResult]) -> str:
    """A table of outcomes per (model, law, actuation) and rate."""
    lines = []
    by: dict = {}
    for r in results:
        by.setdefault((r.model, r.law, r.actuation or "-"), Counter())[(r.rate_hz, r.outcome)] += 1
    head = "model         law          act         " + "  ".join(
        f"{h:>3}Hz c/s/u/x" for h in RATES_HZ)
    lines.append(head)
    for (m, law, act), c in by.items():
        cells = "  ".join(f"{c[(h, 'converged')]:>4}/{c[(h, 'safe')]}/{c[(h, 'unconverged')]}"
                          f"/{c[(h, 'crash')]:<3}" for h in RATES_HZ)
        lines.append(f"{m:<13} {law:<12} {act:<11} {cells}")
    tot = Counter(r.outcome for r in results)
    nan = sum(r.nan_at_plant for r in results)
    lines.append(f"runs {len(results)}: converged {tot['converged']}, safe mode {tot['safe']}, "
                 f"unconverged {tot['unconverged']}, crash {tot['crash']}; "
                 f"non-finite commands at the plant: {nan}")
    return "\n".join(lines)


#: The coordinated examples of ``--coordinated`` (every coordination law of the examples).
FLEET_EXAMPLES = ("fleet_pipeline", "ch6_pipeline_decentralized", "ch6_pipeline_leader_follower",
                  "ch6_auv_pt_decentralized", "ch6_circles_decentralized_pf",
                  "ch6_triangle_3_unicycles", "ch6_circle_10_unicycles")


def run_fleet_cell(example: str, rate_hz: int, duration_s: float, seed: int
                   ) -> list[RunResult]:
    """One coordinated example at ``rate_hz`` with its vehicles' starts moved by a seeded
    offset of up to 3 m and 0.5 rad; one result per vehicle: ``safe`` (tripped, with its
    reason), ``running`` (still in COORDINATED at the end; no convergence claim),
    ``crash``."""
    root = Path(__file__).resolve().parent.parent / "examples"
    with open(root / f"{example}.toml", "rb") as fh:
        data = tomllib.load(fh)
    rng = random.Random(seed)
    data["mission"]["duration_s"] = duration_s
    sim = data.setdefault("sim", {})
    sim["control_rate_hz"] = float(rate_hz)
    dt_phys = sim.get("physics_dt_s", 0.01)
    if (1.0 / rate_hz) / dt_phys < 1.0 - 1e-9 or abs(round((1.0 / rate_hz) / dt_phys)
                                                      - (1.0 / rate_hz) / dt_phys) > 1e-9:
        sim["physics_dt_s"] = min(0.01, 1.0 / rate_hz)
    sim["log_rate_hz"] = float(rate_hz)
    for v in data["vehicle"]:
        st = v.setdefault("start", {})
        st["x"] = st.get("x", 0.0) + rng.uniform(-3.0, 3.0)
        st["y"] = st.get("y", 0.0) + rng.uniform(-3.0, 3.0)
        st["psi"] = st.get("psi", 0.0) + rng.uniform(-0.5, 0.5)
    out: list[RunResult] = []
    try:
        mission = parse_mission(data)
        rigs = [build_rig(mission, spec) for spec in mission.vehicles]
        link = InProcessLink(mission.coordination, mission.seed, rigs)
        dt = mission.sim.control_dt_s
        n = int(round(duration_s / dt))
        nan = {r.vehicle.id: 0 for r in rigs}
        for k in range(n):
            t = k * dt
            link.send(t, dt)
            heard = link.deliver(t)
            for rig in rigs:
                rig.control(t, dt, heard.get(rig.vehicle.id, ()))
                if not _finite_command(rig.command):
                    nan[rig.vehicle.id] += 1
            for rig in rigs:
                rig.advance_or_recover(dt)
        for rig in rigs:
            v = rig.vehicle
            res = RunResult(example, str(mission.coordination.law.value), None, rate_hz,
                            (rig.meas.x, rig.meas.y, rig.meas.psi, rig.meas.u), "running",
                            nan_at_plant=nan[v.id], mode=v.mode.name,
                            plant_faults=len(rig.faults))
            if v.trips:
                res.outcome, res.reason = "safe", v.trips[0].reason
            elif rig.faults:
                res.outcome, res.reason = "plant_fault", rig.faults[0][2]
            elif v.mode is not Mode.COORDINATED:
                res.outcome = "crash"
            out.append(res)
    except Exception as exc:  # noqa: BLE001 - a crash is an outcome of the sweep
        if DEBUG:
            raise
        out.append(RunResult(example, "?", None, rate_hz, (0, 0, 0, 0), "crash",
                             reason=f"{type(exc).__name__}: {exc}"))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--starts", type=int, default=6, help="starts per combination")
    ap.add_argument("--duration", type=float, default=120.0, help="sim seconds per run")
    ap.add_argument("--fleet-duration", type=float, default=40.0,
                    help="sim seconds per coordinated example run (--coordinated)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reasons", action="store_true", help="print every safe-mode reason")
    ap.add_argument("--coordinated", action="store_true",
                    help="also the coordinated examples at every rate (FLEET_EXAMPLES)")
    a = ap.parse_args(argv)
    t0 = time.process_time()
    res = sweep(a.starts, a.duration, a.seed)
    print(counts(res))
    if a.coordinated:
        fleet = []
        for i, ex in enumerate(FLEET_EXAMPLES):
            for rate in RATES_HZ:
                cell = run_fleet_cell(ex, rate, a.fleet_duration, a.seed * 7919 + i * 101 + rate)
                c = Counter(r.outcome for r in cell)
                nan = sum(r.nan_at_plant for r in cell)
                pf = sum(1 for r in cell if r.plant_faults)
                print(f"{ex:<30} {rate:>3} Hz: {len(cell)} vehicles, running {c['running']}, "
                      f"safe mode {c['safe']}, plant fault {c['plant_fault']} (any: {pf}), "
                      f"crash {c['crash']}, NaN at the plant {nan}")
                fleet.extend(cell)
        res = res + fleet
    if a.reasons:
        for r in res:
            if r.outcome != "converged":
                print(f"{r.model} {r.law} {r.actuation} {r.rate_hz} Hz start {r.start}: "
                      f"{r.outcome} {r.reason}")
    print(f"CPU {time.process_time() - t0:.1f} s")
    bad = [r for r in res if r.outcome == "crash" or r.nan_at_plant]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
