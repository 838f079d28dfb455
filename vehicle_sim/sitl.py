"""The SITL vehicle: the onboard vehicle on its truth world behind its MAVLink endpoint.

One :class:`Sitl` is one simulated vehicle. It is given a :class:`vehicle_sim.rig.Rig` (the
onboard :class:`autopilot.vehicle.Vehicle` on its truth world, the same assembly as the
in-process runner), the controllers it may run in each mode, for a fleet member its
:class:`FleetLink` (zenoh, the fleet clock, the channel model at the receiver), and
:class:`SitlSettings`; it owns a
:class:`comms.mavlink.VehicleEndpoint` and implements the endpoint's vehicle interface
(commands, arming, modes, missions, heartbeats of ground stations, parameters, telemetry
snapshots) and the control period (:meth:`Sitl.step`). Its pieces live beside it:

- :mod:`vehicle_sim.mission_plan`: mission items -> the path followed (:func:`build_plan`);
- :mod:`vehicle_sim.gain_params`: the controllers' gains as MAVLink parameters;
- :mod:`autopilot.failsafe`: the failsafe monitor (the vehicle's guards), whose events the
  SITL applies (mode selection, STATUSTEXT);
- :mod:`vehicle_sim.pacing`: the paced loop's schedule (:meth:`Sitl.run_loop`);
- :mod:`vehicle_sim.telemetry`: the telemetry snapshot;
- :mod:`vehicle_sim.process`: the SITL as a child process (tests, benchmarks).

This module imports ``autopilot``, ``comms`` and those siblings only; turning a mission
file into a vehicle is the entry point's job (:mod:`vehicle_sim.__main__`).

Clock
-----
Simulation time advances in control periods ``dt`` (the mission's control rate); in each
the onboard loop runs once (zero-order hold) and the world integrates ``dt`` in fixed RK4
physics steps (:meth:`vehicle_sim.world.SimVehicle.step`). Simulation time is
``k * dt`` after ``k`` periods, so it never drifts. Pacing: period ``k`` ends at wall time
``wall0 + k dt / K`` for speed-up ``K``; until then the endpoint serves incoming
messages (so a command is answered as soon as it arrives, not at the next period). When
the loop falls more than ``max_lag_s`` (wall) behind, it re-anchors instead of
sprinting (counted in ``overruns``). ``K = 0`` runs unpaced, as fast as it can. Every
time in a message is simulation time; telemetry rates are per second of simulation time.
The wall clock is used only for pacing and link-level timeouts (peers, mission protocol,
command de-duplication).

Arming and modes
----------------
The custom mode numbers are :class:`autopilot.loop.Mode` values. Mode selection and
arming are separate (as on ArduPilot): a mode can be selected while disarmed, and the
thrusters run only when armed. Selecting a path mode (TT, PF, PT, COORDINATED) needs a
path and a controller for that mode (:meth:`autopilot.loop.Task.can_enter`); arming
re-checks it, so arming without a valid path for the selected mode is denied with a
STATUSTEXT giving the reason. ABORT (thrust off, surface) is left only by selecting
another mode. Entering a path mode, armed, starts its law afresh (its virtual target is
placed by the law's ``init_memory``).

Missions
--------
An upload becomes a :class:`vehicle_sim.mission_plan.PathPlan`
(:func:`vehicle_sim.mission_plan.build_plan`: waypoints, a loiter, speed changes).
Reaching a waypoint (the law's target passes it) sends MISSION_ITEM_REACHED; reaching the
end of the path completes the mission and the vehicle holds (HOLD).

Failsafes
---------
GCS_LOST, GEOFENCE, THRUST_SATURATION and FAULT (:mod:`autopilot.failsafe`), on
simulation time, so they scale with the speed-up. Each is latched in a bit mask
(NAMED_VALUE_INT ``FAILSAFE``, HEARTBEAT ``system_status`` CRITICAL, SYS_STATUS health
bits) and reported by STATUSTEXT when it fires and clears.

Guards: when the vehicle's command guard trips (:mod:`autopilot.guard`: a law that
raises, a non-finite command or law memory, a command out of the envelope), the vehicle
has entered its safe mode (the mission's ``[failsafe] safe_mode``: HOLD or SURFACE) by
itself; the SITL takes that mode as the selected one (HEARTBEAT ``custom_mode``), latches
FAULT and sends the reason as a CRITICAL STATUSTEXT ``Failsafe FAULT: Guard: <reason> in
<mode> at t=<t> s; safe mode <mode>``. Selecting a mode clears it.
"""
from __future__ import annotations

import importlib
import math
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping, Protocol, Sequence

from autopilot.failsafe import Failsafe, FailsafeEvent, FailsafeMonitor
from autopilot.loop import PATH_MODES, LoopState, Mode, Schedule, SpeedProfile, Task
from autopilot.paths import OffsetPath, Path
from autopilot.types import VehicleState
from autopilot.vehicle import StepOutput, finite_command
from comms.mavlink import CommandReply, CommandRequest, VehicleEndpoint
from comms.mavlink_codec import LocalGeo, VehicleSnapshot, mavlink
from comms.mavlink_mission import MissionItem
from comms.mavlink_params import ParamSpec, ParamTable, ParamType
from comms.mavlink_signing import SigningState

from . import telemetry
from .gain_params import GainParam, gain_specs, set_gain
from .mission_plan import MAX_SPEED_M_S, PathPlan, PlanKind, build_plan, check_item
from .pacing import Pacer
from .rig import Rig
from .signals import StopFlag, install_stop_handlers

__all__ = ["SitlSettings", "FleetLink", "VehicleSetup", "Sitl"]

_F = mavlink
#: Imported beside the loop at the first upload (:meth:`Sitl.mission_prepare`).
_WARM_MODULE = "scipy.interpolate"


# --------------------------------------------------------------------------------------
# Settings and setup
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SitlSettings:
    """How the process runs.

    Attributes
    ----------
    sysid : int
        MAVLink system id = vehicle id (1..250).
    listen : str
        ``udpin:HOST:PORT`` (default port 14560 + id).
    gcs : tuple of str
        ``udpout:HOST:PORT`` addresses pushed to from the start.
    speedup : float
        K (> 0); 0 = unpaced.
    home_deg : (float, float)
        Home latitude and longitude, degrees.
    duration_s : float or None
        Stop after this much simulation time (None: run until a signal).
    signing_key : bytes or None
        32-byte MAVLink 2 signing key (None: no signing).
    mission_timeout_s, mission_retries : float, int
        Mission upload request timeout (wall) and retries.
    max_lag_s : float
        Wall-clock lag after which pacing re-anchors.
    pace_quantum_s : float
        Wall-clock period of the paced loop's wake-ups; the simulation runs ahead of the
        wall clock by at most this much (see :meth:`Sitl.run_loop`).
    """

    sysid: int
    listen: str
    gcs: tuple[str, ...] = ()
    speedup: float = 1.0
    home_deg: tuple[float, float] = (0.0, 0.0)
    duration_s: float | None = None
    signing_key: bytes | None = None
    mission_timeout_s: float = 1.5
    mission_retries: int = 5
    max_lag_s: float = 0.25
    pace_quantum_s: float = 0.1

    def __post_init__(self) -> None:
        if not (isinstance(self.speedup, (int, float)) and math.isfinite(self.speedup)
                and self.speedup >= 0):
            raise ValueError(f"speedup: expected a finite number >= 0 (0 = unpaced), got "
                             f"{self.speedup!r}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s)
                                                and self.duration_s > 0):
            raise ValueError(f"duration_s: expected a duration > 0 s, got {self.duration_s!r}")


class FleetLink(Protocol):
    """What a coordinated vehicle's SITL needs of its fleet (:class:`vehicle_sim.fleet_link.FleetLink`).

    ``fleet_time(t, loop_state)`` is the fleet's mission time of the period at the
    vehicle's own time ``t``; ``receive(t_fleet, xy, coordinating)`` returns the records
    delivered by then as ``(record, t_received)`` (empty and discarded unless
    ``coordinating``); ``publish(record, xy)`` sends the vehicle's record (``xy`` its true
    position, for the receivers' range model).
    """

    def fleet_time(self, t: float, state: LoopState) -> float: ...

    def receive(self, t_fleet: float, xy: Sequence[float],
                coordinating: bool) -> list[tuple[Any, float]]: ...

    def publish(self, record: Any, xy: Sequence[float]) -> None: ...


@dataclass
class VehicleSetup:
    """Everything the SITL needs about the vehicle.

    Attributes
    ----------
    rig : vehicle_sim.rig.Rig
        The onboard vehicle on its truth world.
    control_dt_s : float
        Control period, s.
    controllers : mapping Mode -> controller
        The law of each path mode the vehicle can run (gains become parameters).
    auto_mode : Mode
        The mode MISSION_START enters when no path mode is selected.
    cruise_speed_m_s : float
        Initial desired speed.
    file_plan : PathPlan
        The path from the mission file (PlanKind.NONE when there is none).
    name : str
    fixed_gains : mapping Mode -> set of str
        Gains of a mode's law that are part of its definition and are not exposed as
        parameters (the AUV trajectory-tracking law is path tracking with ``k_v = 0``).
    """

    rig: Rig
    control_dt_s: float
    controllers: Mapping[Mode, Any]
    auto_mode: Mode
    cruise_speed_m_s: float
    file_plan: PathPlan = field(default_factory=PathPlan)
    name: str = ""
    fixed_gains: Mapping[Mode, frozenset] = field(default_factory=dict)
    link: FleetLink | None = None


# --------------------------------------------------------------------------------------
# The vehicle
# --------------------------------------------------------------------------------------
class Sitl:
    """One simulated vehicle behind a MAVLink endpoint (see the module docstring).

    Parameters
    ----------
    setup : VehicleSetup
    settings : SitlSettings
    clock : callable
        Wall clock for pacing, s (``time.monotonic``).
    unix_time : callable
        UNIX time at start (SYSTEM_TIME), s.
    """

    def __init__(self, setup: VehicleSetup, settings: SitlSettings, *,
                 clock: Callable[[], float] = time.monotonic,
                 unix_time: Callable[[], float] = time.time) -> None:
        self.setup = setup
        self.settings = settings
        self.rig = setup.rig
        self.vehicle = setup.rig.vehicle
        self.link = setup.link
        self.dt = float(setup.control_dt_s)
        self.unix0_us = int(unix_time() * 1e6)
        self.k = 0
        self.t = 0.0
        self.armed = False
        self.mode: Mode = self.vehicle.mode
        self.controllers: dict[Mode, Any] = dict(setup.controllers)
        self.model = self.vehicle.task.model
        self.hold = self.vehicle.task.hold
        self.coordination = self.vehicle.task.coordination
        self.plan: PathPlan = setup.file_plan
        self._plan0: PathPlan = self.plan
        self._task_tau0: float | None = self.plan.target_tau0
        self.speed = float(setup.cruise_speed_m_s)
        self.schedule = Schedule(self.plan.schedule_tau0, self.speed * self.plan.tau_per_speed)
        self.cur_wp = 0
        self.mission_started = False
        self.mission_complete = False
        # On the launch rig until the first path mode starts: disarmed or IDLE, the plant
        # stays at the mission's start state (a fleet's t = 0 is its start, however long
        # the configuration took; docs/fleet-run.md, "The t = 0 row"). Not a fleet member
        # restarted mid-mission (``--mission-time`` > 0): the vehicle it stands for kept
        # moving while its process restarted, and so does its plant.
        self.launch_hold = not (self.link is not None
                                and getattr(self.link, "t0", 0.0) > 0.0)
        self._launch_state = tuple(float(v) for v in self.rig.world.state[:6])
        self.failsafe = FailsafeMonitor()
        self.pacer = Pacer(settings.speedup, self.dt, settings.pace_quantum_s,
                           settings.max_lag_s, clock)
        self._stop = StopFlag()
        self._last_meas: VehicleState | None = None
        self.geo = LocalGeo(*settings.home_deg)
        self.params = ParamTable(self._param_specs(), apply=self._apply_param)
        signing = SigningState(settings.signing_key) if settings.signing_key else None
        self.endpoint = VehicleEndpoint(
            settings.sysid, self, self.params, listen=settings.listen, gcs=settings.gcs,
            signing=signing, geo=self.geo, mission_timeout_s=settings.mission_timeout_s,
            mission_retries=settings.mission_retries, clock=clock)
        self._refresh_task()
        # set once the waypoint-spline module is loaded (mission_prepare)
        self._warm = threading.Event()
        self._warm_thread: threading.Thread | None = None
        if _WARM_MODULE in sys.modules:      # loaded, by this thread (e.g. a file path)
            self._warm.set()
        # a fresh vehicle starts disarmed in its path mode only when it has that mode's
        # path (from the mission file); otherwise in IDLE (MANUAL to the ground stations),
        # never in a path mode with no path (which peers show as AUTO)
        if self.mode in PATH_MODES and not self.vehicle.task.can_enter(self.mode)[0]:
            self.mode = Mode.IDLE
        self.vehicle.set_mode(Mode.IDLE, self._measure(), 0.0)

    # ------------------------------------------------------------------ parameters -----
    def _param_specs(self) -> list[ParamSpec]:
        R, I = ParamType.REAL32, ParamType.INT32
        h = self.hold
        specs = [
            ParamSpec("CRUISE_SPEED", R, min(max(self.speed, 0.05), MAX_SPEED_M_S), 0.05,
                      MAX_SPEED_M_S, "m/s",
                      "desired speed u_d of path following and the TT/PT schedule's speed "
                      "(DO_CHANGE_SPEED and mission speed items set it too)"),
            ParamSpec("FS_GCS_ENABLE", I, 1, 0, 1, "bool",
                      "GCS heartbeat-loss failsafe on/off", ("off", "on")),
            ParamSpec("FS_GCS_TIMEOUT", R, 5.0, 0.1, 3600.0, "s",
                      "time without a GCS HEARTBEAT before the failsafe fires (sim time)"),
            ParamSpec("FS_GCS_ACTION", I, 0, 0, 2, "enum",
                      "what the GCS failsafe does when armed", ("warn", "hold", "abort")),
            ParamSpec("FENCE_ENABLE", I, 1, 0, 1, "bool", "circular geofence on/off",
                      ("off", "on")),
            ParamSpec("FENCE_RADIUS", R, 1000.0, 1.0, 1.0e6, "m",
                      "geofence radius about home; leaving it aborts"),
            ParamSpec("FS_SAT_ENABLE", I, 1, 0, 1, "bool",
                      "thruster saturation report on/off", ("off", "on")),
            ParamSpec("FS_SAT_TIME", R, 3.0, 0.02, 3600.0, "s",
                      "continuous thruster saturation before it is reported (sim time)"),
            ParamSpec("FORM_LAT_OFS", R, 0.0, -1000.0, 1000.0, "m",
                      "formation offset across the path (Frenet frame, + to starboard), "
                      "eqs. 6.1/6.16"),
            ParamSpec("FORM_ALONG_OFS", R, 0.0, -1000.0, 1000.0, "m",
                      "formation offset along the path (Frenet frame), eqs. 6.1/6.16"),
            ParamSpec("HOLD_K_U", R, h.k_u, 0.0, 100.0, "1/s", "HOLD surge brake gain"),
            ParamSpec("HOLD_K_PSI", R, h.k_psi, 0.0, 100.0, "1/s^2", "HOLD heading gain"),
            ParamSpec("HOLD_K_R", R, h.k_r, 0.0, 100.0, "1/s", "HOLD yaw-rate damping gain"),
            ParamSpec("ARMING_CHECK", I, 1, 1, 1, "",
                      "arming checks, ArduPilot's name: 1 = all on, always (the arming rules "
                      "cannot be turned off; MAVProxy reads it to say whether they are)",
                      range_doc="1"),
        ]
        gains, by_name = gain_specs(self.controllers, self.setup.fixed_gains,
                                    {sp.name for sp in specs})
        self._gain_params: dict[str, GainParam] = by_name
        return specs + gains

    def _apply_param(self, name: str, value: float) -> str | None:
        gp = self._gain_params.get(name)
        if gp is not None:
            new, why = set_gain(self.controllers[gp.mode], gp, value)
            if new is None:
                return why
            self.controllers[gp.mode] = new
            self._refresh_task()
            return None
        if name == "CRUISE_SPEED":
            self._set_speed(value)
        elif name in ("HOLD_K_U", "HOLD_K_PSI", "HOLD_K_R"):
            field_name = {"HOLD_K_U": "k_u", "HOLD_K_PSI": "k_psi", "HOLD_K_R": "k_r"}[name]
            try:
                self.hold = replace(self.hold, **{field_name: value})
            except ValueError as exc:
                return str(exc)
            self._refresh_task(hold_only=True)
        elif name in ("FORM_LAT_OFS", "FORM_ALONG_OFS"):
            self.params.set_internal(name, value)
            self._refresh_task()
        return None

    # ------------------------------------------------------------------- task ----------
    def _active_path(self) -> Path | None:
        path = self.plan.path
        if path is None:
            return None
        lat = self.params.get("FORM_LAT_OFS")
        along = self.params.get("FORM_ALONG_OFS")
        if lat or along:
            return OffsetPath(path, lateral_m=lat, along_m=along)
        return path

    def _refresh_task(self, hold_only: bool = False) -> None:
        self.vehicle.set_task(Task(
            controllers=dict(self.controllers), path=self._active_path(), model=self.model,
            speed=SpeedProfile.constant(self.speed), schedule=self.schedule, hold=self.hold,
            tau0=self._task_tau0, coordination=self.coordination))

    def _set_speed(self, speed: float) -> None:
        """Change the desired speed; the TT schedule stays continuous."""
        ls = self.vehicle.state
        old = self.schedule
        new_rate = speed * self.plan.tau_per_speed
        t_task = self.t - ls.t_mode_start if ls.mode in PATH_MODES else 0.0
        tau_now = old.tau0 + old.tau_dot * t_task
        self.schedule = Schedule(tau_now - new_rate * t_task, new_rate)
        self.speed = float(speed)
        if "CRUISE_SPEED" in self.params:
            self.params.set_internal("CRUISE_SPEED", self.speed)
        self._refresh_task()

    def _measure(self) -> VehicleState:
        try:
            m = self.rig.world.measure()
            self._last_meas = m
            return m
        except (ValueError, OverflowError):
            return self._last_meas or VehicleState(0.0, 0.0, 0.0, 0.0)

    def _enter(self, mode: Mode, tau_start: float | None = None) -> None:
        """Start ``mode`` on the loop (armed); raises ValueError with the reason.

        A path mode starts its law afresh: the schedule at the plan's ``schedule_tau0``
        and the virtual target at ``tau_start`` (default: the plan's ``target_tau0``,
        which may leave the choice to the law), through :attr:`autopilot.loop.Task.tau0`.
        """
        meas = self._measure()
        if mode in PATH_MODES:
            tau_s = self.plan.schedule_tau0 if tau_start is None else tau_start
            self.schedule = Schedule(tau_s, self.speed * self.plan.tau_per_speed)
            self._task_tau0 = self.plan.target_tau0 if tau_start is None else float(tau_start)
            self._refresh_task()
        self.vehicle.set_mode(mode, meas, self.t)
        if mode in PATH_MODES:
            self.mission_started = True
            self.mission_complete = False
            self.launch_hold = False
            restart = getattr(self.endpoint, "restart_streams", None)
            if restart is not None:         # samples on the mission's log grid from here
                restart()

    def _select(self, mode: Mode, why: str = "", tau_start: float | None = None) -> str | None:
        """Select a mode (and start it when armed); the reason when refused."""
        if mode in PATH_MODES:
            ok, reason = self.vehicle.task.can_enter(mode)
            if not ok:
                return reason
        if self.armed:
            try:
                self._enter(mode, tau_start)
            except ValueError as exc:
                return str(exc)
        self.mode = mode
        suffix = f" ({why})" if why else ""
        self.endpoint.statustext(_F.MAV_SEVERITY_INFO, f"Mode {mode.name}{suffix}")
        return None

    # ------------------------------------------------------------- commands -------------
    def on_command(self, req: CommandRequest) -> CommandReply:
        cmd, p = req.command, req.params
        if cmd == _F.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                return CommandReply(_F.MAV_RESULT_DENIED,
                                    f"ARM_DISARM: param1 {p[0]!r}: expected 1 (arm) or 0",
                                    non_finite=not math.isfinite(p[0]))
            return self._arm(p[0] == 1.0, force=p[1] == 21196.0)
        if cmd == _F.MAV_CMD_DO_SET_MODE:
            if not (math.isfinite(p[0]) and math.isfinite(p[1])):
                return CommandReply(_F.MAV_RESULT_DENIED, "SET_MODE: non-finite mode",
                                    non_finite=True)
            if not int(p[0]) & _F.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return CommandReply(_F.MAV_RESULT_DENIED,
                                    "SET_MODE: only custom modes (base_mode bit 1) are supported")
            if math.isfinite(p[2]) and p[2] != 0.0:
                # custom_sub_mode: this vehicle's modes have none (ArduSub's numbering);
                # refusing it beats accepting a PX4-style request and changing nothing
                return CommandReply(_F.MAV_RESULT_DENIED,
                                    f"SET_MODE: custom_sub_mode {p[2]:g} not supported "
                                    f"(ArduSub mode numbers, no sub modes)")
            try:
                mode = Mode(int(p[1]))
            except ValueError:
                return CommandReply(_F.MAV_RESULT_DENIED,
                                    f"SET_MODE: unknown custom mode {p[1]:g} (one of "
                                    + " ".join(str(m.value) for m in Mode) + ")")
            if mode is self.mode and (not self.armed or self.vehicle.mode is mode):
                return CommandReply(_F.MAV_RESULT_ACCEPTED)
            why = self._select(mode, "GCS")
            if why:
                return CommandReply(_F.MAV_RESULT_DENIED, f"Mode {mode.name} refused: {why}")
            self.failsafe.clear_fault()
            return CommandReply(_F.MAV_RESULT_ACCEPTED)
        if cmd == _F.MAV_CMD_MISSION_START:
            return self._mission_start(p[0])
        if cmd == _F.MAV_CMD_DO_CHANGE_SPEED:
            v = p[1]
            if v in (-1.0, -2.0):
                return CommandReply(_F.MAV_RESULT_ACCEPTED)
            if not (math.isfinite(v) and 0.0 < v <= MAX_SPEED_M_S):
                return CommandReply(_F.MAV_RESULT_DENIED,
                                    f"CHANGE_SPEED: {v!r} m/s: expected (0, {MAX_SPEED_M_S:g}]",
                                    non_finite=not math.isfinite(v))
            self._set_speed(v)
            self.endpoint.statustext(_F.MAV_SEVERITY_INFO, f"Speed {v:g} m/s")
            return CommandReply(_F.MAV_RESULT_ACCEPTED)
        return CommandReply(_F.MAV_RESULT_UNSUPPORTED)

    def _arm(self, arm: bool, force: bool = False) -> CommandReply:
        if not arm:
            if self.armed:
                self.armed = False
                self.vehicle.set_mode(Mode.IDLE, self._measure(), self.t)
                self.endpoint.statustext(_F.MAV_SEVERITY_INFO, "Disarmed")
            return CommandReply(_F.MAV_RESULT_ACCEPTED)
        if self.armed:
            return CommandReply(_F.MAV_RESULT_ACCEPTED)
        why = self.arming_check(force)
        if why:
            return CommandReply(_F.MAV_RESULT_DENIED, f"Arming denied: {why}")
        try:
            self._enter(self.mode)
        except ValueError as exc:
            return CommandReply(_F.MAV_RESULT_DENIED, f"Arming denied: {exc}")
        self.armed = True
        self.endpoint.statustext(_F.MAV_SEVERITY_INFO, f"Armed in {self.mode.name}")
        return CommandReply(_F.MAV_RESULT_ACCEPTED)

    def arming_check(self, force: bool = False) -> str | None:
        """Why arming in the selected mode would be denied now (None: it would be
        accepted); the SYS_STATUS PREARM_CHECK health bit reports it (``force = False``)."""
        if self.mode is Mode.ABORT:
            return "mode ABORT; select another mode first"
        if self.mode in PATH_MODES:
            ok, why = self.vehicle.task.can_enter(self.mode)
            if not ok:
                return why
        if Failsafe.GEOFENCE in self.failsafe.flags and not force:
            return "outside the geofence (force with 21196)"
        return None

    def _mission_start(self, first: float) -> CommandReply:
        if not self.armed:
            return CommandReply(_F.MAV_RESULT_DENIED, "MISSION_START: not armed")
        if self.plan.path is None:
            return CommandReply(_F.MAV_RESULT_DENIED, "MISSION_START: no path loaded")
        mode = self.mode if self.mode in PATH_MODES else self.setup.auto_mode
        tau_start = None
        self.plan = self._plan0          # from the beginning, as installed...
        if math.isfinite(first) and first > 0:
            tau_start, why = self._tau_of_item(int(first))
            if why:
                return CommandReply(_F.MAV_RESULT_DENIED, f"MISSION_START: {why}")
        self.cur_wp = 0
        ok, why = self.vehicle.task.can_enter(mode)
        if not ok:
            return CommandReply(_F.MAV_RESULT_DENIED, f"MISSION_START: {why}")
        self.mode = mode
        try:
            self._enter(mode, tau_start)
        except ValueError as exc:
            return CommandReply(_F.MAV_RESULT_DENIED, f"MISSION_START: {exc}")
        if tau_start is not None:
            self._skip_to(tau_start)
        self.endpoint.statustext(_F.MAV_SEVERITY_INFO, f"Mission started in {mode.name}")
        return CommandReply(_F.MAV_RESULT_ACCEPTED)

    def _tau_of_item(self, seq: int) -> tuple[float | None, str]:
        plan = self.plan
        if plan.kind is PlanKind.WAYPOINTS:
            for j, s in enumerate(plan.wp_seqs):
                if s >= seq:
                    return plan.knots[max(j - 1, 0)], ""
            return None, f"item {seq} is after the last waypoint"
        if plan.kind is PlanKind.LOITER:
            return 0.0, ""
        return None, "no mission items (the path came from the mission file)"

    def _skip_to(self, tau: float) -> None:
        """Mark the waypoints before ``tau`` as passed (no MISSION_ITEM_REACHED)."""
        self.cur_wp = 0
        for j, k in enumerate(self.plan.knots):
            if k <= tau + 1e-9:
                self.cur_wp = j + 1

    # -------------------------------------------------------------- mission -------------
    def mission_install(self, items: list[MissionItem]) -> tuple[int, str]:
        fence = self.params.get("FENCE_RADIUS") if self.params.get("FENCE_ENABLE") else None
        meas = self._measure()
        plan, result, reason, non_finite = build_plan(items, self.geo, vehicle_xy=(meas.x, meas.y),
                                                      fence_radius_m=fence)
        if non_finite:
            self.endpoint.count_non_finite()
        if result != _F.MAV_MISSION_ACCEPTED:
            return result, reason
        running = self.armed and self.vehicle.mode in PATH_MODES
        self.plan = plan if plan is not None else PathPlan()
        self._plan0 = self.plan
        self._task_tau0 = self.plan.target_tau0
        self.cur_wp = 0
        self.mission_started = False
        self.mission_complete = False
        if self.plan.initial_speed is not None:
            self._set_speed(self.plan.initial_speed)
        self.schedule = Schedule(self.plan.schedule_tau0, self.speed * self.plan.tau_per_speed)
        self._refresh_task()
        if plan is None:
            self.endpoint.statustext(_F.MAV_SEVERITY_INFO, "Mission cleared")
            if running:
                self._select(Mode.HOLD, "mission cleared")
            elif self.mode in PATH_MODES:
                pass
            return _F.MAV_MISSION_ACCEPTED, ""
        what = (f"{len(plan.knots)} waypoints, {plan.length_m:.0f} m"
                if plan.kind is PlanKind.WAYPOINTS else
                f"loiter R {1.0 / plan.tau_per_speed:g} m")
        self.endpoint.statustext(_F.MAV_SEVERITY_INFO, f"Mission accepted: {what}")
        if running:
            mode = self.vehicle.mode
            try:
                self._enter(mode)
            except ValueError as exc:
                self._select(Mode.HOLD, f"new mission: {exc}")
        return _F.MAV_MISSION_ACCEPTED, ""

    def mission_prepare(self) -> bool:
        """Whether an upload can be taken now. A waypoint path needs scipy.interpolate,
        which :class:`autopilot.paths.WaypointPath` imports lazily (0.5 s, seconds on a
        busy machine): imported in the loop, at the install, it stalled the loop (no
        HEARTBEAT, no MISSION_ACK: MAVSDK gave the upload up). The first upload starts
        the import beside the loop; item 0 is requested once it is done
        (:class:`comms.mavlink_mission.MissionServer`)."""
        if self._warm.is_set():
            return True
        if self._warm_thread is None:
            self._warm_thread = threading.Thread(target=self._warm_import, name="warm-import",
                                                 daemon=True)
            self._warm_thread.start()
        return False

    def _warm_import(self) -> None:
        try:
            importlib.import_module(_WARM_MODULE)
        finally:
            self._warm.set()

    def mission_check_item(self, item: MissionItem) -> tuple[int, str] | None:
        """An item refused as it arrives (:func:`vehicle_sim.mission_plan.check_item`)."""
        return check_item(item, self.geo)

    def mission_set_current(self, seq: int) -> str | None:
        tau, why = self._tau_of_item(seq)
        if why:
            return why
        if self.armed and self.vehicle.mode in PATH_MODES:
            try:
                self._enter(self.vehicle.mode, tau)
            except ValueError as exc:
                return str(exc)
        else:
            self.plan = replace(self.plan, schedule_tau0=tau, target_tau0=tau)
            self.schedule = Schedule(tau, self.schedule.tau_dot)
            self._task_tau0 = tau
            self._refresh_task()
        self._skip_to(tau)
        self.endpoint.statustext(_F.MAV_SEVERITY_INFO, f"Current mission item {seq}")
        return None

    def _track_mission(self) -> None:
        c = self.vehicle.last
        if c is None or not self.armed or self.vehicle.mode not in PATH_MODES:
            return
        tau = c.path_param
        if not math.isfinite(tau):
            return
        plan = self.plan
        while self.cur_wp < len(plan.knots) and tau >= plan.knots[self.cur_wp] - 1e-6:
            j = self.cur_wp
            self.cur_wp += 1
            self.endpoint.broadcast(_F.MAVLink_mission_item_reached_message(plan.wp_seqs[j]))
            for idx, v in plan.speeds:
                if idx == j:
                    self._set_speed(v)
                    self.endpoint.statustext(_F.MAV_SEVERITY_INFO,
                                             f"Speed {v:g} m/s from waypoint {plan.wp_seqs[j]}")
        if tau >= plan.tau_end and not self.mission_complete:
            self.mission_complete = True
            if plan.kind is PlanKind.LOITER:
                self.endpoint.broadcast(_F.MAVLink_mission_item_reached_message(plan.item_seq))
            self.endpoint.statustext(_F.MAV_SEVERITY_INFO, "Mission complete: holding")
            self._select(Mode.HOLD, "mission complete")
            self.mission_complete = True

    # -------------------------------------------------------------- heartbeats ----------
    def on_heartbeat(self, sysid: int, compid: int, mav_type: int) -> None:
        if mav_type != _F.MAV_TYPE_GCS:
            return
        ev = self.failsafe.gcs_heard(self.t)
        if ev is not None:
            self._failsafe_event(ev)

    # -------------------------------------------------------------- failsafes -----------
    @property
    def flags(self) -> Failsafe:
        """The latched failsafes (:attr:`autopilot.failsafe.FailsafeMonitor.flags`)."""
        return self.failsafe.flags

    def _failsafe_event(self, ev: FailsafeEvent) -> None:
        """Apply a failsafe event: select the mode it asks for, then report it."""
        if ev.mode is not None:
            self._select(ev.mode, ev.why)
        self.endpoint.statustext(int(ev.severity), ev.text)

    def _guard_trip(self, out: StepOutput) -> None:
        """The vehicle's guard tripped this period: its safe mode is the selected mode."""
        self.mode = out.mode
        self._failsafe_event(self.failsafe.guard_trip(out.trip.text))

    def _fault(self, what: str) -> None:
        ev = self.failsafe.fault(self.t, what)
        self.mode = Mode.ABORT
        self.vehicle.abort()
        if ev is not None:
            self._failsafe_event(ev)

    # -------------------------------------------------------------- the loop ------------
    def step(self) -> None:
        """One control period at ``self.t``: control, telemetry, physics; t += dt."""
        rig, t, dt = self.rig, self.t, self.dt
        fs, params = self.failsafe, self.params
        meas = self._measure()
        ev = fs.check_fence(t, meas, self.armed, self.mode, params)
        if ev is not None:
            self._failsafe_event(ev)
        ev = fs.check_gcs(t, self.armed, self.mode, params)
        if ev is not None:
            self._failsafe_event(ev)
        try:
            out = self._control(t, dt)
            if out.trip is not None:
                self._guard_trip(out)
            if not finite_command(out, self.vehicle.kinematic):
                raise ValueError(f"non-finite command tau = {tuple(out.tau)}")
            if out.record is not None and self.link is not None:
                self.link.publish(out.record, rig.world.state[:2])
        except Exception as exc:
            self._fault(f"control law failed ({exc})")
            try:
                self._control(t, dt)
            except Exception:
                pass
        self._track_mission()
        vehicle = self.vehicle
        ev = fs.check_saturation(t, self.armed, vehicle.allocation, vehicle.table, params)
        if ev is not None:
            self._failsafe_event(ev)
        self.endpoint.send_due(t)
        try:
            if self.launch_hold and (not self.armed or self.mode is Mode.IDLE):
                rig.world.reset(self._launch_state, t0_s=t + dt)
            else:
                self.launch_hold = False
                rig.advance(dt)
            if not all(map(math.isfinite, rig.world.state)):
                raise ValueError("non-finite plant state")
        except Exception as exc:
            self._fault(f"plant step failed ({exc})")
            m = self._last_meas or VehicleState(0.0, 0.0, 0.0, 0.0)
            rig.world.reset(VehicleState(m.x, m.y, m.psi, 0.0, 0.0, 0.0), t0_s=t + dt)
        self.k += 1
        self.t = self.k * dt

    def _control(self, t: float, dt: float) -> StepOutput:
        """The vehicle's period at ``t``; with a fleet link, on the fleet's clock with the
        records it brought (COORDINATED)."""
        link = self.link
        if link is None:
            return self.rig.step(t, dt)
        vehicle = self.vehicle
        t_fleet = link.fleet_time(t, vehicle.state)
        heard = link.receive(t_fleet, self.rig.world.state[:2],
                             vehicle.mode is Mode.COORDINATED)
        return self.rig.step(t, dt, heard, t_fleet)

    def request_stop(self) -> None:
        """Ask the loop to end after the current period (safe from a signal handler)."""
        self._stop.set()

    def install_signal_handlers(self) -> None:
        """SIGINT and SIGTERM end the loop after the current period: the handler only
        sets a flag, and the wake-up fd ends the endpoint's wait at once
        (:mod:`vehicle_sim.signals`). Main thread only."""
        self.endpoint.set_wake_fd(install_stop_handlers(self._stop))

    def run_loop(self) -> int:
        """Run until stopped (signal, :meth:`request_stop`, ``duration_s``); returns 0.

        Pacing (``K > 0``): the loop wakes every ``Q = max(pace_quantum_s, dt / K)`` of
        wall time and runs the control periods due before the next wake, so the
        simulation runs ahead of the wall clock by at most ``Q`` (100 ms by default). In
        between it sleeps in :meth:`comms.mavlink.VehicleEndpoint.service`, which answers
        every message as soon as it arrives. Batching periods keeps the processor's caches
        warm, which is most of the cost of a period at real time. Between the periods of a
        batch, up to 4 waiting datagrams are handled, so that a command arriving during a
        batch is not held until its end. When the loop is more than
        ``max_lag_s`` late it re-anchors the schedule (``overruns``). Every paced period
        is counted (``paced_steps``), and so is every period that started more than one
        control period (``dt / K`` of wall time) after its scheduled wall instant
        (``late_steps``); both go out as NAMED_VALUE_INT ``STEPS`` and ``LATE_STEPS``.
        The schedule is :class:`vehicle_sim.pacing.Pacer`'s.
        """
        pacer = self.pacer
        paced = self.settings.speedup > 0
        dur = self.settings.duration_s
        ep = self.endpoint
        pacer.start()
        done = False
        with ep:
            while not done and not self._stop.is_set():
                horizon = pacer.horizon(self.t)
                while True:
                    if paced:
                        pacer.count(self.t)
                    self.step()
                    if dur is not None and self.t >= dur - 1e-9:
                        done = True
                        break
                    if self.t >= horizon - 1e-9 or self._stop.is_set():
                        break
                    ep.poll_input(4)
                if done:
                    break
                pacer.wait(ep.service)
            ep.statustext(_F.MAV_SEVERITY_NOTICE,
                          f"Vehicle {self.settings.sysid} shutting down at t={self.t:.3f} s")
        return 0

    # -------------------------------------------------------------- telemetry -----------
    def snapshot(self, need_nav: bool = True) -> VehicleSnapshot:
        """The vehicle now (``need_nav = False`` skips the path geometry of
        NAV_CONTROLLER_OUTPUT); :func:`vehicle_sim.telemetry.snapshot`."""
        return telemetry.snapshot(self, self._measure(), need_nav)

    @property
    def paced_steps(self) -> int:
        """Control periods run by the paced loop (:class:`vehicle_sim.pacing.Pacer`)."""
        return self.pacer.paced_steps

    @property
    def late_steps(self) -> int:
        """Paced periods that started more than one period after their instant."""
        return self.pacer.late_steps

    @property
    def overruns(self) -> int:
        """Times the paced loop re-anchored its schedule."""
        return self.pacer.overruns

    @property
    def load_permille(self) -> int:
        return self.pacer.load_permille
