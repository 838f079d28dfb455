"""In-process simulation of a mission (``fleet sim``): no sockets, deterministic.

Each vehicle is the onboard loop (:func:`autopilot.loop.loop_step`, at the mission's
control rate, zero-order hold) on top of its truth world (:class:`vehicle_sim.world.SimVehicle`,
fixed-step RK4 at the physics step). All vehicles share one mission clock. What the
controller sees is the world's measurement (water-relative velocities: the thesis's
setting; a current then shows up as a path error the laws must reject).

Actuation chain per control period, as on a vehicle:

1. the law's generalized force ``(tau_u, tau_v, tau_r)``;
2. with ``[world.thrusters] enabled``: :func:`autopilot.allocation.allocate` on the
   vehicle's table at the measured surge speed (reporting saturated DOFs), then the
   thruster bank (lag, limits) in the plant; otherwise the force is applied as demanded
   (the thesis's ideal actuators);
3. a kinematic plant (``[sim] plant = "kinematic"``) takes the law's kinematic commands
   ``u_cmd, r_cmd`` directly.

Telemetry is logged at the log rate (a multiple of the control period; logging happens
at control ticks, the values being those of the period that starts there): the contract
columns of :data:`fleet.report.TELEMETRY_COLUMNS`, plus ``u_cmd``, ``r_cmd``,
``lyapunov``, ``dist_target`` (distance from the vehicle to the scheduled target
``p(tau_d(t))``), ``tau_u_applied``/``tau_v_applied``/``tau_r_applied`` (the force that acted over the
previous physics step, after thruster lag and fade), ``tau_*_alloc`` (what allocation
asked of the thrusters), ``saturated``
(1 when allocation cut a demand) and ``thrust_<name>`` columns with thrusters.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from autopilot.allocation import default_table, unicycle_table, allocate
from autopilot.loop import LoopState, loop_step
from autopilot.models import UnicycleParams
from autopilot.types import ControlOutput
from vehicle_sim.thrusters import ThrusterBank
from vehicle_sim.world import ForceCommand, PlantMode, SimVehicle

from vehicle_sim.mission import Mission, PlantKind, VehicleSpec, build_task

__all__ = ["SimResult", "VehicleRun", "run_mission"]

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


class VehicleRun:
    """One vehicle in an in-process run: its task, loop state, world and thruster table."""

    def __init__(self, mission: Mission, spec: VehicleSpec) -> None:
        self.spec = spec
        self.task = build_task(mission, spec)
        self.path = mission.path
        self.schedule = spec.reference.schedule
        th = mission.world.thrusters
        self.table = None
        bank = None
        if th.enabled and mission.sim.plant is PlantKind.DYNAMIC:
            if isinstance(spec.model, UnicycleParams):
                self.table = unicycle_table(spec.model)
            else:
                self.table = default_table(spec.model, with_tunnel=th.tunnel,
                                           tunnel_u_half_m_s=th.tunnel_u_half_m_s)
            bank = ThrusterBank(self.table, th.time_constant_s)
        mode = PlantMode.KINEMATIC if mission.sim.plant is PlantKind.KINEMATIC else PlantMode.DYNAMIC
        self.world = SimVehicle(spec.plant_model, spec.start, thrusters=bank,
                                current_m_s=mission.world.current_m_s, mode=mode,
                                physics_dt_s=mission.sim.physics_dt_s)
        self.loop_state = LoopState(mode=spec.mode, t_mode_start=0.0)
        self.kinematic = mode is PlantMode.KINEMATIC
        self.last: ControlOutput | None = None
        self.allocation = None
        self.command: Any = None
        self.mode_name = spec.mode.name

    def control(self, t: float, dt: float) -> None:
        """Run the onboard loop once at mission time ``t`` and latch the command."""
        meas = self.world.measure()
        out, self.loop_state = loop_step(self.task, meas, t, self.loop_state, dt)
        self.actuate(meas, out.mode.name, out.control, out.tau)

    def actuate(self, meas, mode_name: str, control: ControlOutput | None,
                tau: tuple[float, float, float]) -> None:
        """Latch one period's command for the world (kinematic, allocated or ideal force)."""
        self.mode_name = mode_name
        self.last = control
        tau_u, tau_v, tau_r = tau
        if self.kinematic:
            self.command = control if control is not None else ControlOutput(0, 0, 0)
        elif self.table is not None:
            self.allocation = allocate(self.table, tau_u, tau_v, tau_r, meas.u)
            self.command = self.allocation
        else:
            self.command = ForceCommand(tau_u, tau_v, tau_r)
        self.meas = meas
        self.tau = tau

    def log_row(self, t: float) -> dict[str, float]:
        m, c = self.meas, self.last
        tau_d = self.schedule.tau0 + self.schedule.tau_dot * t
        tx, ty = self.path.position(tau_d)
        row = {
            "t": t, "id": self.spec.id, "x": m.x, "y": m.y, "psi": m.psi,
            "u": m.u, "v": m.v, "r": m.r, "beta": m.beta,
            "xe": c.xe if c else math.nan, "ye": c.ye if c else math.nan,
            "psie": c.psie if c else math.nan,
            "path_param": c.path_param if c else math.nan,
            "path_param_ref": c.path_param_ref if c else math.nan,
            "tau_u": self.tau[0], "tau_v": self.tau[1], "tau_r": self.tau[2],
            "mode": self.mode_name,
            "u_cmd": c.u_cmd if c else math.nan, "r_cmd": c.r_cmd if c else math.nan,
            "lyapunov": c.lyapunov if c else math.nan,
            "dist_target": math.hypot(m.x - float(tx), m.y - float(ty)),
        }
        if self.allocation is not None:
            a = self.allocation
            row["tau_u_applied"], row["tau_v_applied"], row["tau_r_applied"] = \
                self.world.tau_applied
            row["tau_u_alloc"], row["tau_v_alloc"], row["tau_r_alloc"] = a.tau_achieved
            row["saturated"] = 1.0 if a.saturated else 0.0
            for name, f in zip(self.table.names, a.thrust_n):
                row[f"thrust_{name}"] = f
        else:
            row["tau_u_applied"], row["tau_v_applied"], row["tau_r_applied"] = self.tau
            row["saturated"] = 0.0
        return row


def run_mission(mission: Mission, progress: Callable[[float], Any] | Any | None = None
                ) -> SimResult:
    """Run every vehicle of ``mission`` for its duration, in one process.

    A coordinated mission (``mission.coordination``, from ``[formation]``) runs through
    :func:`fleet.coordinated.run_coordinated` (formation paths, coordination laws and
    records through the acoustic channel model); the outputs are the same plus its
    coordination columns and figures.

    Parameters
    ----------
    mission : vehicle_sim.mission.Mission
    progress : callable or object with ``update(t_s)``, optional
        Called with the mission time after each log tick.
    """
    import time

    if getattr(mission, "coordination", None) is not None:
        from .coordinated import run_coordinated

        return run_coordinated(mission, progress)
    runs = [VehicleRun(mission, spec) for spec in mission.vehicles]
    dt = mission.sim.control_dt_s
    n_steps = int(round(mission.duration_s / dt))
    per_log = max(1, int(round(mission.sim.log_dt_s / dt)))
    update = getattr(progress, "update", progress)
    rows: list[dict[str, float]] = []
    wall0 = time.perf_counter()
    for k in range(n_steps + 1):
        t = k * dt
        for run in runs:
            run.control(t, dt)
        if k % per_log == 0 or k == n_steps:
            for run in runs:
                rows.append(run.log_row(t))
            if update is not None:
                update(t)
        if k == n_steps:
            break
        for run in runs:
            run.world.step(run.command, dt)
    wall = time.perf_counter() - wall0
    return SimResult(telemetry=rows_to_columns(rows),
                     summary_extra=run_figures(n_steps, wall, mission.duration_s))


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


def run_figures(n_steps: int, wall_s: float, duration_s: float) -> dict[str, Any]:
    """The in-process runner's own figures for summary.json."""
    return {
        "runner": "in-process",
        "control_steps": n_steps,
        "wall_time_s": wall_s,
        "sim_seconds_per_wall_second": duration_s / wall_s if wall_s > 0 else None,
    }
