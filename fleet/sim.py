"""In-process simulation of a mission (``fleet sim``): no sockets, deterministic.

Each vehicle is a :class:`vehicle_sim.rig.Rig`: the onboard vehicle
(:class:`autopilot.vehicle.Vehicle`, at the mission's control rate, zero-order hold) on
its truth world (:class:`vehicle_sim.world.SimVehicle`, fixed-step RK4 at the physics
step), the same assembly as the SITL process. All vehicles share one mission clock. What
the controller sees is the world's measurement (water-relative velocities: the thesis's
setting; a current then shows up as a path error the laws must reject). The actuation
chain (allocation and thrusters, ideal force, or kinematic commands) is the rig's
(:mod:`vehicle_sim.rig`). A coordinated mission's records go through
:class:`fleet.coordinated.InProcessLink`: every vehicle's record due at ``t`` is sent
before any vehicle's laws run at ``t``.

Telemetry is logged at the log rate (a multiple of the control period; logging happens
at control ticks, the values being those of the period that starts there): the contract
columns of :data:`fleet.report.TELEMETRY_COLUMNS`, plus ``u_cmd``, ``r_cmd``,
``lyapunov``, ``dist_target`` (distance from the vehicle to the scheduled target
``p(tau_d(t))``), ``tau_u_applied``/``tau_v_applied``/``tau_r_applied`` (the force that acted over the
previous physics step, after thruster lag and fade), ``tau_*_alloc`` (what allocation
asked of the thrusters), ``saturated``
(1 when allocation cut a demand) and ``thrust_<name>`` columns with thrusters.

Guards: a vehicle whose law trips its command guard (:mod:`autopilot.guard`: a raising
law, a non-finite command or memory, a command out of the envelope) goes on in its safe
mode (``[failsafe] safe_mode``), which the ``mode`` column shows; the run goes to its end
and every trip is an event of ``summary.json`` (``guard_events`` of the runner's figures,
the report's ``events``) and a figure of the vehicle (``guard_trips``). A world that fails
(its integration raises or goes non-finite) aborts its vehicle and is put back at rest at
the last pose (:meth:`vehicle_sim.rig.Rig.advance_or_recover`, as the SITL's FAULT does),
also an event (``plant_fault``).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from vehicle_sim.mission import Mission, VehicleSpec
from vehicle_sim.rig import Rig, build_rig

from .coordinated import InProcessLink, coordination_summary
from .report import guard_event

__all__ = ["SimResult", "run_mission", "log_row", "rows_to_columns", "run_figures",
           "guard_figures"]

_BASE_COLUMNS = ("t", "id", "x", "y", "psi", "u", "v", "r", "beta", "xe", "ye", "psie",
                 "path_param", "path_param_ref", "tau_u", "tau_v", "tau_r", "mode",
                 "u_cmd", "r_cmd", "lyapunov", "dist_target",
                 "tau_u_applied", "tau_v_applied", "tau_r_applied", "saturated")


@dataclass
class SimResult:
    """What :func:`run_mission` returns.

    Attributes
    ----------
    telemetry : dict of str to numpy array
        Equal-length columns, one row per vehicle per log tick.
    summary_extra : dict
        Figures the runner knows and the report cannot recompute (steps, wall time).
    """

    telemetry: dict[str, np.ndarray]
    summary_extra: dict = field(default_factory=dict)


def log_row(rig: Rig, spec: VehicleSpec, path: Any, t: float) -> dict[str, float]:
    """One telemetry row of a rig at mission time ``t`` (the period that starts at ``t``)."""
    v = rig.vehicle
    out = v.output
    m, c = rig.meas, out.control
    sched = spec.reference.schedule
    tau_d = sched.tau0 + sched.tau_dot * t
    tx, ty = path.position(tau_d)
    tau = out.tau
    row = {
        "t": t, "id": spec.id, "x": m.x, "y": m.y, "psi": m.psi,
        "u": m.u, "v": m.v, "r": m.r, "beta": m.beta,
        "xe": c.xe if c else math.nan, "ye": c.ye if c else math.nan,
        "psie": c.psie if c else math.nan,
        "path_param": c.path_param if c else math.nan,
        "path_param_ref": c.path_param_ref if c else math.nan,
        "tau_u": tau[0], "tau_v": tau[1], "tau_r": tau[2],
        "mode": out.mode.name,
        "u_cmd": c.u_cmd if c else math.nan, "r_cmd": c.r_cmd if c else math.nan,
        "lyapunov": c.lyapunov if c else math.nan,
        "dist_target": math.hypot(m.x - float(tx), m.y - float(ty)),
    }
    a = out.allocation
    if a is not None:
        row["tau_u_applied"], row["tau_v_applied"], row["tau_r_applied"] = \
            rig.world.tau_applied
        row["tau_u_alloc"], row["tau_v_alloc"], row["tau_r_alloc"] = a.tau_achieved
        row["saturated"] = 1.0 if a.saturated else 0.0
        for name, f in zip(v.table.names, a.thrust_n):
            row[f"thrust_{name}"] = f
    else:
        row["tau_u_applied"], row["tau_v_applied"], row["tau_r_applied"] = tau
        row["saturated"] = 0.0
    return row


def run_mission(mission: Mission, progress: Callable[[float], Any] | Any | None = None
                ) -> SimResult:
    """Run every vehicle of ``mission`` for its duration, in one process.

    A coordinated mission (``mission.coordination``, from ``[formation]``) runs every
    vehicle in COORDINATED, its records through :class:`fleet.coordinated.InProcessLink`
    (formation paths, coordination laws and records through the acoustic channel model);
    the outputs are the same plus its coordination columns and figures.

    Parameters
    ----------
    mission : vehicle_sim.mission.Mission
    progress : callable or object with ``update(t_s)``, optional
        Called with the mission time after each log tick.
    """
    specs = list(mission.vehicles)
    rigs = [build_rig(mission, spec) for spec in specs]
    spec_c = mission.coordination
    link = None
    if spec_c is not None:
        link = InProcessLink(spec_c, mission.seed, rigs)
    dt = mission.sim.control_dt_s
    n_steps = int(round(mission.duration_s / dt))
    per_log = max(1, int(round(mission.sim.log_dt_s / dt)))
    update = getattr(progress, "update", progress)
    path = mission.path
    rows: list[dict[str, float]] = []
    series: dict[str, list[float]] = {"t": [], "disagreement": [], "disagreement_norm": [],
                                      "formation_error_max": [], "nominal_vehicles": []}
    pairs = list(zip(rigs, specs))
    none: tuple = ()
    wall0 = time.perf_counter()
    for k in range(n_steps + 1):
        t = k * dt
        if link is not None:
            if k < n_steps:
                link.send(t, dt)
            heard = link.deliver(t)
            for rig in rigs:
                rig.control(t, dt, heard.get(rig.vehicle.id, none))
        else:
            for rig in rigs:
                rig.control(t, dt)
        if k % per_log == 0 or k == n_steps:
            if link is None:
                for rig, spec in pairs:
                    rows.append(log_row(rig, spec, path, t))
            else:
                _log_coordinated(rows, series, pairs, spec_c.formation, path, t)
            if update is not None:
                update(t)
        if k == n_steps:
            break
        for rig in rigs:
            rig.advance_or_recover(dt)
    wall = time.perf_counter() - wall0
    telemetry = rows_to_columns(rows)
    extra = run_figures(n_steps, wall, mission.duration_s)
    if link is not None:
        extra.update(coordination_summary(spec_c, rigs, link, series, mission.duration_s,
                                          telemetry))
    guards = guard_figures(rigs)
    extra["guard_events"] = guards["guard_events"]
    per = extra.setdefault("vehicles", {})
    for vid, figures in guards["vehicles"].items():
        per.setdefault(vid, {}).update(figures)
    return SimResult(telemetry=telemetry, summary_extra=extra)


def _log_coordinated(rows: list, series: dict, pairs, formation, path, t: float) -> None:
    """The rows of a coordinated fleet at ``t`` and its disagreement series."""
    states = [rig.vehicle.coord for rig, _ in pairs]
    taus = np.array([st.tau_t for st in states])
    tau_bar = float(np.mean(taus))
    fe = []
    for (rig, spec), st in zip(pairs, states):
        sx, sy = formation.slot(spec.id, t, tau_bar)
        m = rig.meas
        err = math.hypot(m.x - sx, m.y - sy)
        fe.append(err)
        row = log_row(rig, spec, path, t)
        row["path_param_ref"] = st.ref_param
        row["dist_target"] = err
        row["formation_error"] = err
        row["coord_error"] = st.tau_t - tau_bar
        row["coord_term"] = st.cout.term
        row["coord_nominal"] = 1.0 if st.cout.nominal else 0.0
        row["neighbours"] = float(st.n_fresh)
        row["u_d"] = st.u_d
        rows.append(row)
    diffs = taus[:, None] - taus[None, :]
    series["t"].append(t)
    series["disagreement"].append(float(np.max(np.abs(diffs))))
    series["disagreement_norm"].append(float(np.sqrt(np.sum(np.triu(diffs, 1) ** 2))))
    series["formation_error_max"].append(max(fe))
    series["nominal_vehicles"].append(float(sum(1 for st in states if st.cout.nominal)))


def rows_to_columns(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Log rows (one dict per vehicle per tick) to equal-length columns: the base columns
    first, then any extra key in order of first appearance (missing cells are NaN)."""
    names = list(_BASE_COLUMNS)
    for r in rows:
        for key in r:
            if key not in names:
                names.append(key)
    telemetry: dict[str, np.ndarray] = {}
    for key in names:
        if key == "mode":
            telemetry[key] = np.array([r[key] for r in rows], dtype=object)
        else:
            telemetry[key] = np.array([r.get(key, math.nan) for r in rows], dtype=float)
    telemetry["id"] = telemetry["id"].astype(int)
    return telemetry


def guard_figures(rigs: list[Rig]) -> dict[str, Any]:
    """The vehicles' guard trips and plant faults: ``guard_events`` (time order) and, per
    vehicle, ``guard_trips`` and ``plant_faults`` (how many)."""
    events = [guard_event(r.vehicle.id, tr) for r in rigs for tr in r.vehicle.trips]
    for r in rigs:
        for t, mode, why in r.faults:
            events.append({"vehicle": r.vehicle.id, "t": t, "type": "plant_fault",
                           "kind": "plant_fault", "mode": mode.name, "safe_mode": "ABORT",
                           "reason": why,
                           "text": f"Plant fault: {why} in {mode.name} at t={t:.3f} s; ABORT"})
    events.sort(key=lambda e: (e["t"], e["vehicle"]))
    return {"guard_events": events,
            "vehicles": {r.vehicle.id: {"guard_trips": len(r.vehicle.trips),
                                        "plant_faults": len(r.faults)} for r in rigs}}


def run_figures(n_steps: int, wall_s: float, duration_s: float) -> dict[str, Any]:
    """The in-process runner's own figures for summary.json."""
    return {
        "runner": "in-process",
        "control_steps": n_steps,
        "wall_time_s": wall_s,
        "sim_seconds_per_wall_second": duration_s / wall_s if wall_s > 0 else None,
    }
