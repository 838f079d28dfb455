"""A simulated vehicle: the onboard :class:`autopilot.vehicle.Vehicle` on its truth world.

:class:`Rig` is what every simulation drives, in one process (``fleet sim``) or as the SITL
process (``auv-sitl``): the vehicle's software, the world that moves it
(:class:`vehicle_sim.world.SimVehicle`: plant, thrusters, current) and the wiring between
them, as on a vehicle:

1. the world's measurement goes to the vehicle (water-relative velocities: the thesis's
   setting; a current then shows up as a path error the laws must reject);
2. the vehicle's command goes to the world: its thruster commands with
   ``[world.thrusters] enabled`` (:func:`autopilot.allocation.allocate`, then the thruster
   bank's lag and limits in the plant), else the generalized force as demanded (the
   thesis's ideal actuators), or, for a kinematic plant (``[sim] plant = "kinematic"``),
   the law's kinematic commands ``u_cmd, r_cmd``.

:func:`build_rig` assembles one vehicle of a mission file (:mod:`vehicle_sim.mission`),
including its share of the fleet's coordination (:func:`onboard_coordination`).
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Iterable

from autopilot.allocation import default_table, unicycle_table
from autopilot.coordinated import CoordinationConfig, Outgoing
from autopilot.guard import Envelope, Guard
from autopilot.loop import Mode
from autopilot.models import UnicycleParams
from autopilot.thrust_lag import ThrustLag
from autopilot.types import ControlOutput, VehicleState
from autopilot.vehicle import StepOutput, Vehicle

from .mission import FailsafeSettings, Mission, PlantKind, VehicleSpec, build_task
from .thrusters import ThrusterBank
from .world import ForceCommand, PlantMode, SimVehicle

__all__ = ["Rig", "build_rig", "build_guard", "onboard_coordination", "plant_command"]

_STOP = ControlOutput(0, 0, 0)


def plant_command(out: StepOutput, kinematic: bool) -> Any:
    """What the world takes for one period's output: kinematic commands, thruster
    commands (the allocation) or the generalized force."""
    if kinematic:
        return out.control if out.control is not None else _STOP
    if out.allocation is not None:
        return out.allocation
    return ForceCommand(*out.tau)


class Rig:
    """One vehicle's software on its truth world.

    Attributes
    ----------
    vehicle : autopilot.vehicle.Vehicle
    world : vehicle_sim.world.SimVehicle
    meas : VehicleState
        The measurement the last period ran on.
    command : the world's command for the current period (:func:`plant_command`)

    faults : list of (float, Mode, str)
        The world's failures :meth:`advance_or_recover` recovered from: (time s, the
        vehicle's mode then, reason).
    """

    __slots__ = ("vehicle", "world", "meas", "command", "faults")

    def __init__(self, vehicle: Vehicle, world: SimVehicle) -> None:
        self.vehicle = vehicle
        self.world = world
        self.meas: VehicleState = world.measure()
        self.command: Any = plant_command(vehicle.output, vehicle.kinematic)
        self.faults: list[tuple[float, Mode, str]] = []

    def latch(self, meas: VehicleState, out: StepOutput) -> StepOutput:
        """Hold a period's output as the world's command (zero-order hold)."""
        self.meas = meas
        self.command = plant_command(out, self.vehicle.kinematic)
        return out

    def step(self, t: float, dt: float, heard: Iterable[tuple[Any, float]] = (),
             t_fleet: float | None = None) -> StepOutput:
        """One control period of the vehicle on the world's measurement (the world is not
        advanced: :meth:`advance`)."""
        meas = self.world.measure()
        return self.latch(meas, self.vehicle.step(meas, t, dt, heard, t_fleet))

    def broadcast(self, t_fleet: float, dt: float) -> Outgoing | None:
        """The vehicle's record due now (the first half of a period; see
        :meth:`autopilot.vehicle.Vehicle.broadcast`)."""
        return self.vehicle.broadcast(self.world.measure(), t_fleet, dt)

    def control(self, t: float, dt: float, heard: Iterable[tuple[Any, float]] = (),
                t_fleet: float | None = None) -> StepOutput:
        """The second half of a period (:meth:`autopilot.vehicle.Vehicle.control`)."""
        meas = self.world.measure()
        return self.latch(meas, self.vehicle.control(meas, t, dt, heard, t_fleet))

    def advance(self, dt: float) -> None:
        """Integrate the world over one control period holding the command."""
        self.world.step(self.command, dt)

    def advance_or_recover(self, dt: float) -> str | None:
        """:meth:`advance`; when the world fails (its integration raises or its state is
        not finite, e.g. a stiff plant under a huge but finite force), the vehicle aborts
        (thrust off, as the SITL's FAULT does) and the world is put back at rest at the last
        measured pose. Returns the reason (None: no failure); kept in :attr:`faults`."""
        t0 = self.world.t_s
        try:
            self.world.step(self.command, dt)
            if all(math.isfinite(v) for v in self.world.state):
                return None
            why = "non-finite plant state"
        except Exception as exc:  # noqa: BLE001 - any failure of the world is a fault
            why = f"plant step failed ({type(exc).__name__}: {exc})"
        self.faults.append((t0 + dt, self.vehicle.mode, why))
        m = self.meas
        self.vehicle.abort()
        self.world.reset(VehicleState(m.x, m.y, m.psi, 0.0, 0.0, 0.0), t0_s=t0 + dt)
        return why


def onboard_coordination(mission: Mission, spec: VehicleSpec, controller: Any
                         ) -> CoordinationConfig:
    """Vehicle ``spec``'s share of the mission's coordination: its law object, its
    neighbours, the formation, its send phase and the channel's schedule."""
    cs = mission.coordination
    vid = spec.id
    g = cs.gains_obj()
    dt = mission.sim.control_dt_s
    ch = cs.channel
    period = ch.message_period_s if ch.message_period_s is not None else dt
    k_per = max(1, int(round(period / dt)))
    n = len(mission.vehicles)
    index = [v.id for v in mission.vehicles].index(vid)
    phase = int(round(index * k_per / n)) % k_per if ch.stagger else 0
    pf = cs.law.is_pf
    return CoordinationConfig(
        kind=cs.law, law=cs.build_law(vid, controller),
        neighbours=tuple(cs.graph.neighbours(vid)), formation=cs.formation, tau0=cs.tau0,
        target_tau0=spec.tau0, speed0_m_s=float(g.speed_m_s) if pf else 1.0,
        omega0=1.0 if pf else float(g.omega0), period_steps=k_per, phase=phase,
        outages=tuple(ch.outages), silence_s=ch.silence_s, predict=ch.predict)


def build_guard(fs: FailsafeSettings, model: Any, table: Any, thrusters_enabled: bool,
                kinematic: bool = False) -> Guard:
    """The vehicle's command guard from ``[failsafe]``: its safe mode and, when the envelope
    is on, the envelope of the controller's ``model`` with the thruster ``table`` (None: the
    model's default table) and the margin of the actuation
    (:meth:`vehicle_sim.mission.FailsafeSettings.margin`)."""
    margin = fs.margin(thrusters_enabled)
    env = None if math.isinf(margin) else Envelope.for_model(model, table, margin,
                                                             check_rates=kinematic)
    return Guard(fs.safe_mode, env)


def build_rig(mission: Mission, spec: VehicleSpec, *, mode: Mode | None = None,
              coordinated: bool | None = None) -> Rig:
    """The rig of one mission vehicle: its law in its mode (and, as a fleet member, in
    COORDINATED with the mission's coordination), its thruster table, its world.

    ``coordinated``: a fleet member (default: when the mission has ``[formation]``).
    ``mode`` is the mode at t = 0 (default: COORDINATED for a fleet member, else the
    vehicle's own law's mode).
    """
    task = build_task(mission, spec)
    if coordinated is None:
        coordinated = mission.coordination is not None
    if coordinated:
        ctrl = task.controllers[spec.mode]
        task = replace(task, controllers={**task.controllers, Mode.COORDINATED: ctrl},
                       coordination=onboard_coordination(mission, spec, ctrl))
    if mode is None:
        mode = Mode.COORDINATED if coordinated else spec.mode
    th = mission.world.thrusters
    table = bank = lag = None
    if th.enabled and mission.sim.plant is PlantKind.DYNAMIC:
        if isinstance(spec.model, UnicycleParams):
            table = unicycle_table(spec.model)
        else:
            table = default_table(spec.model, with_tunnel=th.tunnel,
                                  tunnel_u_half_m_s=th.tunnel_u_half_m_s)
        bank = ThrusterBank(table, th.time_constant_s)
        onboard_tc = th.onboard_time_constant_s
        if onboard_tc is None:
            onboard_tc = th.time_constant_s     # the data sheet's value: the truth's
        if onboard_tc > 0.0:
            lag = ThrustLag.uniform(table, onboard_tc)
    kinematic = mission.sim.plant is PlantKind.KINEMATIC
    world = SimVehicle(spec.plant_model, spec.start, thrusters=bank,
                       current_m_s=mission.world.current_m_s,
                       mode=PlantMode.KINEMATIC if kinematic else PlantMode.DYNAMIC,
                       physics_dt_s=mission.sim.physics_dt_s)
    guard = build_guard(mission.failsafe, spec.model, table, th.enabled, kinematic)
    vehicle = Vehicle(spec.id, task, table=table, kinematic=kinematic, mode=mode,
                      thrust_lag=lag, current_observer=spec.current_observer,
                      disturbance_observer=spec.disturbance_observer, guard=guard)
    return Rig(vehicle, world)
