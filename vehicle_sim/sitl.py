"""The SITL vehicle: plant + onboard autopilot + MAVLink endpoint, paced by a simulation clock.

One :class:`Sitl` is one simulated vehicle. It is given a :class:`vehicle_sim.rig.Rig` (the
onboard :class:`autopilot.vehicle.Vehicle` on its truth world, the same assembly as the
in-process runner), the controllers it may run in each mode, for a fleet member its
:class:`FleetLink` (zenoh, the fleet clock, the channel model at the receiver), and
:class:`SitlSettings`; it owns a
:class:`comms.mavlink.VehicleEndpoint` and implements the endpoint's vehicle interface
(commands, mission semantics, heartbeats of ground stations, telemetry snapshots).
This module imports ``autopilot`` and ``comms`` only; turning a mission file into a
vehicle is the entry point's job (:mod:`vehicle_sim.__main__`).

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
An upload of NAV_WAYPOINT items becomes a :class:`autopilot.paths.WaypointPath` (C2
cubic spline through the waypoints, parameterized by chord length in m); one
NAV_LOITER_TURNS item becomes an :class:`autopilot.paths.Circle` about its position
(radius ``|param3|``, clockwise seen from above for ``param3 > 0``, ``param1`` turns, 0 =
forever), starting at the vehicle's bearing from the centre; DO_CHANGE_SPEED (``param2``,
m/s) sets the speed from the start, or from the waypoint it follows. Reaching a waypoint
(the law's target passes it) sends MISSION_ITEM_REACHED; reaching the end of the path
completes the mission and the vehicle holds (HOLD). :func:`build_plan` does the
conversion and its checks; ``docs/mavlink.md`` lists them.

Failsafes (simulation time, so they scale with the speed-up), see :class:`Failsafe`:

* GCS_LOST: no HEARTBEAT from a ground station (``type = MAV_TYPE_GCS``) for more than
  ``FS_GCS_TIMEOUT`` s, once one has been heard, with ``FS_GCS_ENABLE = 1``. Checked
  every control period, so it fires within one period of the timeout. Action
  ``FS_GCS_ACTION``: 0 warn (default: AUVs lose their link routinely), 1 HOLD, 2 ABORT
  (actions apply when armed). Cleared by the next GCS heartbeat (the action is not
  undone).
* GEOFENCE: farther than ``FENCE_RADIUS`` m from home with ``FENCE_ENABLE = 1``: ABORT
  (when armed). Cleared when back inside; it fires again on the next crossing.
* THRUST_SATURATION: some thruster at its limit for ``FS_SAT_TIME`` s without a break
  (``FS_SAT_ENABLE = 1``): reported. Cleared after 1 s without saturation.
* FAULT: the control law or the plant failed (an exception or a non-finite command):
  ABORT. Cleared when a mode is selected.

Each is latched in a bit mask (NAMED_VALUE_INT ``FAILSAFE``, HEARTBEAT ``system_status``
CRITICAL, SYS_STATUS health bits) and reported by STATUSTEXT when it fires and clears.
"""
from __future__ import annotations

import dataclasses
import math
import re
import signal
import threading
import time
from dataclasses import dataclass, field, replace
from enum import Enum, IntFlag
from typing import Any, Callable, Mapping, Protocol, Sequence

from autopilot.loop import PATH_MODES, LoopState, Mode, Schedule, SpeedProfile, Task
from autopilot.paths import Circle, OffsetPath, Path, WaypointPath
from autopilot.types import ControlOutput, VehicleState
from autopilot.vehicle import StepOutput, finite_command
from comms.mavlink import CommandReply, CommandRequest, VehicleEndpoint
from comms.mavlink_codec import LocalGeo, NavOutput, VehicleSnapshot, mavlink, thrust_to_pwm
from comms.mavlink_mission import GLOBAL_FRAMES, MissionItem
from comms.mavlink_params import ParamSpec, ParamTable, ParamType
from comms.mavlink_signing import SigningState

from .rig import Rig

__all__ = [
    "FailsafeAction",
    "Failsafe",
    "PlanKind",
    "PathPlan",
    "build_plan",
    "MODE_FLAGS",
    "SitlSettings",
    "FleetLink",
    "VehicleSetup",
    "Sitl",
    "gain_param_name",
    "MAX_SPEED_M_S",
    "free_udp_port",
    "SitlProcess",
]

#: Largest speed a mission, a command or CRUISE_SPEED may ask for, m/s.
MAX_SPEED_M_S = 5.0
#: Smallest loiter radius, m.
MIN_LOITER_RADIUS_M = 0.5
#: Unsaturated time after which THRUST_SATURATION clears, s (simulation time).
SATURATION_CLEAR_S = 1.0

_F = mavlink
MODE_FLAGS: dict[Mode, int] = {
    Mode.IDLE: 0,
    Mode.HOLD: _F.MAV_MODE_FLAG_STABILIZE_ENABLED | _F.MAV_MODE_FLAG_GUIDED_ENABLED,
    Mode.TRAJECTORY_TRACKING: (_F.MAV_MODE_FLAG_STABILIZE_ENABLED
                               | _F.MAV_MODE_FLAG_GUIDED_ENABLED | _F.MAV_MODE_FLAG_AUTO_ENABLED),
    Mode.PATH_FOLLOWING: (_F.MAV_MODE_FLAG_STABILIZE_ENABLED | _F.MAV_MODE_FLAG_GUIDED_ENABLED
                          | _F.MAV_MODE_FLAG_AUTO_ENABLED),
    Mode.PATH_TRACKING: (_F.MAV_MODE_FLAG_STABILIZE_ENABLED | _F.MAV_MODE_FLAG_GUIDED_ENABLED
                         | _F.MAV_MODE_FLAG_AUTO_ENABLED),
    Mode.COORDINATED: (_F.MAV_MODE_FLAG_STABILIZE_ENABLED | _F.MAV_MODE_FLAG_GUIDED_ENABLED
                       | _F.MAV_MODE_FLAG_AUTO_ENABLED),
    Mode.ABORT: 0,
}

_SENSORS = (_F.MAV_SYS_STATUS_SENSOR_3D_GYRO | _F.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | _F.MAV_SYS_STATUS_SENSOR_3D_MAG | _F.MAV_SYS_STATUS_SENSOR_GPS
            | _F.MAV_SYS_STATUS_AHRS)
_CONTROLS = (_F.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
             | _F.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
             | _F.MAV_SYS_STATUS_SENSOR_YAW_POSITION
             | _F.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
_MOTORS = _F.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
_FENCE = _F.MAV_SYS_STATUS_GEOFENCE

_GAIN_PREFIX = {Mode.TRAJECTORY_TRACKING: "TT", Mode.PATH_FOLLOWING: "PF",
                Mode.PATH_TRACKING: "PT", Mode.COORDINATED: "CO"}


class FailsafeAction(Enum):
    """``FS_GCS_ACTION`` values."""

    WARN = 0
    HOLD = 1
    ABORT = 2


class Failsafe(IntFlag):
    """Latched failsafe conditions (NAMED_VALUE_INT ``FAILSAFE``)."""

    GCS_LOST = 1
    GEOFENCE = 2
    THRUST_SATURATION = 4
    FAULT = 8


# --------------------------------------------------------------------------------------
# Mission items -> path
# --------------------------------------------------------------------------------------
class PlanKind(Enum):
    NONE = "none"
    FILE = "file"
    WAYPOINTS = "waypoints"
    LOITER = "loiter"


@dataclass(frozen=True)
class PathPlan:
    """What the vehicle follows.

    Attributes
    ----------
    kind : PlanKind
    path : Path or None
        The baseline path (formation offsets are applied on top).
    knots : tuple of float
        Path parameter of each waypoint (WAYPOINTS).
    wp_seqs : tuple of int
        Mission item sequence number of each waypoint.
    tau_end : float
        Path parameter where the mission is complete (``inf``: never).
    speeds : tuple of (int, float)
        ``(waypoint index, speed m/s)``: DO_CHANGE_SPEED taking effect when that
        waypoint is reached (index -1: from the start).
    tau_per_speed : float
        Schedule rate per m/s of speed (path parameter per metre): 1 for chord-length
        waypoint paths, ``1/R`` for a circle; for a file path, the file's
        ``tau_dot / speed``.
    schedule_tau0 : float
        Where the TT schedule starts.
    target_tau0 : float or None
        Where the law's virtual target starts (``autopilot.loop.Task.tau0``; None: the
        law places it, e.g. at the point of the path nearest to the vehicle).
    item_seq : int
        The current item for MISSION_CURRENT when there are no waypoints (a loiter).
    total_items : int
        Number of mission items (0 for a file path).
    length_m : float
        Approximate path length (reporting).
    """

    kind: PlanKind = PlanKind.NONE
    path: Path | None = None
    knots: tuple[float, ...] = ()
    wp_seqs: tuple[int, ...] = ()
    tau_end: float = math.inf
    speeds: tuple[tuple[int, float], ...] = ()
    tau_per_speed: float = 1.0
    schedule_tau0: float = 0.0
    target_tau0: float | None = None
    item_seq: int = 0
    total_items: int = 0
    length_m: float = math.inf

    @property
    def initial_speed(self) -> float | None:
        for idx, v in self.speeds:
            if idx < 0:
                return v
        return None


def _item_xy(it: MissionItem, geo: LocalGeo) -> tuple[tuple[float, float] | None, int, str]:
    """Local NED (m) of a positional item, or (None, MAV_MISSION_RESULT, reason)."""
    if it.frame in GLOBAL_FRAMES:
        lat, lon = it.x * 1e-7, it.y * 1e-7
        if not abs(lat) <= 90.0:
            return None, _F.MAV_MISSION_INVALID_PARAM5_X, \
                f"item {it.seq}: latitude {lat:g} deg out of [-90, 90]"
        if not abs(lon) <= 180.0:
            return None, _F.MAV_MISSION_INVALID_PARAM6_Y, \
                f"item {it.seq}: longitude {lon:g} deg out of [-180, 180]"
        return geo.to_local(lat, lon), _F.MAV_MISSION_ACCEPTED, ""
    if it.frame == _F.MAV_FRAME_LOCAL_NED:
        return (it.x * 1e-4, it.y * 1e-4), _F.MAV_MISSION_ACCEPTED, ""
    return None, _F.MAV_MISSION_UNSUPPORTED_FRAME, \
        (f"item {it.seq}: frame {it.frame} not supported (global frames or "
         f"MAV_FRAME_LOCAL_NED)")


def build_plan(items: Sequence[MissionItem], geo: LocalGeo, *,
               vehicle_xy: tuple[float, float] = (0.0, 0.0),
               fence_radius_m: float | None = None
               ) -> tuple[PathPlan | None, int, str, bool]:
    """Turn uploaded items into a :class:`PathPlan`.

    Returns
    -------
    plan : PathPlan or None
        None for an empty upload (clear) or when refused.
    result : int
        MAV_MISSION_RESULT.
    reason : str
        Why it was refused ("" when accepted).
    non_finite : bool
        Whether the refusal is a non-finite field (counted as bad input).
    """
    if not items:
        return None, _F.MAV_MISSION_ACCEPTED, "", False
    points: list[tuple[float, float]] = []
    seqs: list[int] = []
    speeds: list[tuple[int, float]] = []
    loiter = None
    for it in items:
        cmd = it.command
        if cmd == _F.MAV_CMD_NAV_WAYPOINT:
            xy, res, why = _item_xy(it, geo)
            if xy is None:
                return None, res, why, False
            points.append(xy)
            seqs.append(it.seq)
        elif cmd == _F.MAV_CMD_NAV_LOITER_TURNS:
            xy, res, why = _item_xy(it, geo)
            if xy is None:
                return None, res, why, False
            if not (math.isfinite(it.param1) and it.param1 >= 0.0):
                return None, _F.MAV_MISSION_INVALID_PARAM1, \
                    f"item {it.seq}: loiter turns {it.param1!r}: expected a finite number >= 0", \
                    not math.isfinite(it.param1)
            if not (math.isfinite(it.param3) and abs(it.param3) >= MIN_LOITER_RADIUS_M):
                return None, _F.MAV_MISSION_INVALID_PARAM3, \
                    (f"item {it.seq}: loiter radius {it.param3!r} m: expected a finite "
                     f"|radius| >= {MIN_LOITER_RADIUS_M:g} m"), not math.isfinite(it.param3)
            if loiter is not None:
                return None, _F.MAV_MISSION_UNSUPPORTED, \
                    f"item {it.seq}: only one NAV_LOITER_TURNS per mission", False
            loiter = (xy, it.param1, it.param3, it.seq)
        elif cmd == _F.MAV_CMD_DO_CHANGE_SPEED:
            v = it.param2
            if v in (-1.0, -2.0):
                continue
            if not (math.isfinite(v) and 0.0 < v <= MAX_SPEED_M_S):
                return None, _F.MAV_MISSION_INVALID_PARAM2, \
                    (f"item {it.seq}: speed {v!r} m/s: expected a value in "
                     f"(0, {MAX_SPEED_M_S:g}]"), not math.isfinite(v)
            speeds.append((len(points) - 1, float(v)))
        else:
            name = _F.enums["MAV_CMD"][cmd].name if cmd in _F.enums["MAV_CMD"] else str(cmd)
            return None, _F.MAV_MISSION_UNSUPPORTED, \
                (f"item {it.seq}: {name} not supported (NAV_WAYPOINT, NAV_LOITER_TURNS, "
                 "DO_CHANGE_SPEED)"), False
    fence = fence_radius_m if fence_radius_m is not None else math.inf
    if loiter is not None:
        if points:
            return None, _F.MAV_MISSION_UNSUPPORTED, \
                "a mission is either waypoints or one NAV_LOITER_TURNS, not both", False
        (cx, cy), turns, radius, seq = loiter
        R = abs(radius)
        if math.hypot(cx, cy) + R > fence:
            return None, _F.MAV_MISSION_DENIED, \
                (f"item {seq}: the loiter circle reaches {math.hypot(cx, cy) + R:.1f} m from "
                 f"home, beyond FENCE_RADIUS {fence:g} m"), False
        phase = math.atan2(vehicle_xy[1] - cy, vehicle_xy[0] - cx)
        path = Circle(center_m=(cx, cy), radius_m=R, phase_rad=phase,
                      direction=1 if radius > 0 else -1)
        tau_end = 2.0 * math.pi * turns if turns > 0 else math.inf
        return PathPlan(PlanKind.LOITER, path, (), (), tau_end,
                        tuple((-1, v) for _, v in speeds), 1.0 / R, 0.0, None, seq,
                        len(items), R * tau_end), _F.MAV_MISSION_ACCEPTED, "", False
    if len(points) < 2:
        return None, _F.MAV_MISSION_INVALID, \
            f"a waypoint path needs at least 2 NAV_WAYPOINT items, got {len(points)}", False
    for (x, y), seq in zip(points, seqs):
        if math.hypot(x, y) > fence:
            return None, _F.MAV_MISSION_DENIED, \
                (f"item {seq}: waypoint {math.hypot(x, y):.1f} m from home, beyond "
                 f"FENCE_RADIUS {fence:g} m"), False
    try:
        path = WaypointPath(points)
    except ValueError as exc:
        return None, _F.MAV_MISSION_INVALID, str(exc), False
    knots = tuple(float(k) for k in path.knots)
    return PathPlan(PlanKind.WAYPOINTS, path, knots, tuple(seqs), knots[-1], tuple(speeds),
                    1.0, 0.0, None, seqs[0], len(items), knots[-1]), \
        _F.MAV_MISSION_ACCEPTED, "", False


# --------------------------------------------------------------------------------------
# Gains as parameters
# --------------------------------------------------------------------------------------
_ABBREV = (("TRANSITION", "TRN"), ("WIDTH", "W"), ("FLOOR", "FLR"), ("COURSE", "CRS"),
           ("LOOKAHEAD", "LA"), ("_M_S", ""), ("_RAD_S", ""), ("_M", ""))


def gain_param_name(mode: Mode, field_name: str) -> str:
    """``<TT|PF|PT|CO>_<FIELD>`` in upper case, shortened to 16 characters."""
    name = f"{_GAIN_PREFIX[mode]}_{field_name.upper()}"
    for long, short in _ABBREV:
        if len(name) <= 16:
            break
        name = name.replace(long, short)
    return name[:16]


def _attribute_docs(cls: type) -> dict[str, str]:
    """``field -> description`` from a numpydoc ``Attributes`` (or ``Parameters``) section."""
    doc = cls.__doc__ or ""
    m = re.search(r"\n\s*(?:Attributes|Parameters)\n\s*-+\n(.*?)(\n\s*\n\s*[A-Z][a-z]+\n\s*-+|\Z)",
                  doc, re.S)
    if not m:
        return {}
    out: dict[str, str] = {}
    names: list[str] = []
    lines: list[str] = []
    for line in m.group(1).splitlines():
        head = re.match(r"^\s{0,4}([A-Za-z_][\w, ]*?)\s*:\s*\S", line)
        if head and not line.startswith(" " * 8):
            for n in names:
                out[n] = " ".join(lines)
            names = [s.strip() for s in head.group(1).split(",")]
            lines = []
        elif line.strip():
            lines.append(line.strip())
    for n in names:
        out[n] = " ".join(lines)
    return out


def _unit_of(field_name: str) -> str:
    for suffix, unit in (("_m_s", "m/s"), ("_rad_s", "rad/s"), ("_rad", "rad"), ("_m", "m"),
                         ("_s", "s")):
        if field_name.endswith(suffix):
            return unit
    return ""


@dataclass(frozen=True)
class _GainParam:
    mode: Mode
    field: str
    enum: type | None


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
        self._clock = clock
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
        self.flags = Failsafe(0)
        self.gcs_seen = False
        self.gcs_last_t = 0.0
        self.sat_since: float | None = None
        self.unsat_since: float | None = None
        self.overruns = 0
        self.load_permille = 0
        self.paced_steps = 0      # control periods run by the paced loop (K > 0)
        self.late_steps = 0       # ... that started more than one period after schedule
        self._stop = threading.Event()
        self._last_meas: VehicleState | None = None
        self.geo = LocalGeo(*settings.home_deg)
        self.params = ParamTable(self._param_specs(), apply=self._apply_param)
        signing = SigningState(settings.signing_key) if settings.signing_key else None
        self.endpoint = VehicleEndpoint(
            settings.sysid, self, self.params, listen=settings.listen, gcs=settings.gcs,
            signing=signing, geo=self.geo, mission_timeout_s=settings.mission_timeout_s,
            mission_retries=settings.mission_retries, clock=clock)
        self._refresh_task()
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
        ]
        self._gain_params: dict[str, _GainParam] = {}
        for mode in sorted(self.controllers, key=lambda m: m.value):
            ctrl = self.controllers[mode]
            gains = getattr(ctrl, "gains", None)
            if mode not in _GAIN_PREFIX or gains is None or not dataclasses.is_dataclass(gains):
                continue
            docs = _attribute_docs(type(gains))
            fixed = self.setup.fixed_gains.get(mode, frozenset())
            for f in dataclasses.fields(gains):
                if f.name in fixed:
                    continue
                value = getattr(gains, f.name)
                name = gain_param_name(mode, f.name)
                if name in self._gain_params or any(s.name == name for s in specs):
                    continue
                desc = docs.get(f.name, "")
                law = f"{type(ctrl).__name__} gain {f.name}"
                if isinstance(value, Enum):
                    members = list(type(value))
                    specs.append(ParamSpec(name, I, members.index(value), 0, len(members) - 1,
                                           "enum", f"{law}: {desc}".rstrip(": "),
                                           tuple(m.name.lower() for m in members)))
                    self._gain_params[name] = _GainParam(mode, f.name, type(value))
                elif isinstance(value, float) and not isinstance(value, bool) \
                        and math.isfinite(value):
                    specs.append(ParamSpec(name, R, value, -1.0e6, 1.0e6, _unit_of(f.name),
                                           f"{law}: {desc}".rstrip(": "),
                                           range_doc="law-checked"))
                    self._gain_params[name] = _GainParam(mode, f.name, None)
        return specs

    def _apply_param(self, name: str, value: float) -> str | None:
        gp = self._gain_params.get(name)
        if gp is not None:
            ctrl = self.controllers[gp.mode]
            v: Any = list(gp.enum)[int(value)] if gp.enum is not None else float(value)
            try:
                new = replace(ctrl, gains=replace(ctrl.gains, **{gp.field: v}))
            except (ValueError, TypeError) as exc:
                return f"refused by {type(ctrl).__name__}: {exc}"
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
            try:
                mode = Mode(int(p[1]))
            except ValueError:
                return CommandReply(_F.MAV_RESULT_DENIED,
                                    f"SET_MODE: unknown custom mode {p[1]:g} "
                                    f"(0..{max(m.value for m in Mode)})")
            if mode is self.mode and (not self.armed or self.vehicle.mode is mode):
                return CommandReply(_F.MAV_RESULT_ACCEPTED)
            why = self._select(mode, "GCS")
            if why:
                return CommandReply(_F.MAV_RESULT_DENIED, f"Mode {mode.name} refused: {why}")
            self.flags &= ~Failsafe.FAULT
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
        if self.mode is Mode.ABORT:
            return CommandReply(_F.MAV_RESULT_DENIED,
                                "Arming denied: mode ABORT; select another mode first")
        if self.mode in PATH_MODES:
            ok, why = self.vehicle.task.can_enter(self.mode)
            if not ok:
                return CommandReply(_F.MAV_RESULT_DENIED, f"Arming denied: {why}")
        if Failsafe.GEOFENCE in self.flags and not force:
            return CommandReply(_F.MAV_RESULT_DENIED,
                                "Arming denied: outside the geofence (force with 21196)")
        try:
            self._enter(self.mode)
        except ValueError as exc:
            return CommandReply(_F.MAV_RESULT_DENIED, f"Arming denied: {exc}")
        self.armed = True
        self.endpoint.statustext(_F.MAV_SEVERITY_INFO, f"Armed in {self.mode.name}")
        return CommandReply(_F.MAV_RESULT_ACCEPTED)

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
        self.gcs_seen = True
        self.gcs_last_t = self.t
        if Failsafe.GCS_LOST in self.flags:
            self.flags &= ~Failsafe.GCS_LOST
            self.endpoint.statustext(_F.MAV_SEVERITY_NOTICE,
                                     f"GCS heartbeat regained at t={self.t:.3f} s: "
                                     "failsafe cleared")

    # -------------------------------------------------------------- failsafes -----------
    def _check_gcs(self) -> None:
        if not self.gcs_seen or Failsafe.GCS_LOST in self.flags \
                or not self.params.get("FS_GCS_ENABLE"):
            return
        timeout = self.params.get("FS_GCS_TIMEOUT")
        if self.t - self.gcs_last_t <= timeout:
            return
        self.flags |= Failsafe.GCS_LOST
        action = FailsafeAction(int(self.params.get("FS_GCS_ACTION")))
        applied = action.name.lower()
        if action is FailsafeAction.HOLD and self.armed and self.mode not in (Mode.HOLD,
                                                                               Mode.ABORT):
            self._select(Mode.HOLD, "GCS failsafe")
        elif action is FailsafeAction.ABORT and self.armed and self.mode is not Mode.ABORT:
            self._select(Mode.ABORT, "GCS failsafe")
        elif action is not FailsafeAction.WARN:
            applied = f"{applied} (not applied: {'disarmed' if not self.armed else 'already'})"
        self.endpoint.statustext(
            _F.MAV_SEVERITY_CRITICAL,
            f"Failsafe GCS_LOST: last GCS heartbeat t={self.gcs_last_t:.3f} s, timeout "
            f"{timeout:g} s, fired t={self.t:.3f} s; action {applied}")

    def _check_fence(self, meas: VehicleState) -> None:
        if not self.params.get("FENCE_ENABLE"):
            if Failsafe.GEOFENCE in self.flags:
                self.flags &= ~Failsafe.GEOFENCE
            return
        radius = self.params.get("FENCE_RADIUS")
        d = math.hypot(meas.x, meas.y)
        if Failsafe.GEOFENCE in self.flags:
            if d <= radius:
                self.flags &= ~Failsafe.GEOFENCE
                self.endpoint.statustext(_F.MAV_SEVERITY_NOTICE,
                                         f"Back inside the geofence ({d:.1f} m <= {radius:g} m)")
            return
        if d > radius:
            self.flags |= Failsafe.GEOFENCE
            act = "ABORT" if self.armed else "none (disarmed)"
            if self.armed and self.mode is not Mode.ABORT:
                self._select(Mode.ABORT, "geofence")
            self.endpoint.statustext(_F.MAV_SEVERITY_CRITICAL,
                                     f"Failsafe GEOFENCE: {d:.1f} m from home > FENCE_RADIUS "
                                     f"{radius:g} m at t={self.t:.3f} s; action {act}")

    def _check_saturation(self) -> None:
        a = self.vehicle.allocation
        if a is None or not self.params.get("FS_SAT_ENABLE"):
            self.sat_since = None
            return
        saturated = self.armed and any(a.at_limit)
        if saturated:
            self.unsat_since = None
            if self.sat_since is None:
                self.sat_since = self.t
            limit = self.params.get("FS_SAT_TIME")
            if Failsafe.THRUST_SATURATION not in self.flags and self.t - self.sat_since >= limit - 1e-9:
                self.flags |= Failsafe.THRUST_SATURATION
                dofs = ", ".join(sorted(d.name for d in a.saturated)) or "none cut"
                names = getattr(self.vehicle.table, "names", ())
                which = ", ".join(n for n, lim in zip(names, a.at_limit) if lim)
                self.endpoint.statustext(
                    _F.MAV_SEVERITY_WARNING,
                    f"Failsafe THRUST_SATURATION: {which} at limit for {self.t - self.sat_since:.2f} s "
                    f"(since t={self.sat_since:.3f} s; DOFs cut: {dofs})")
        else:
            self.sat_since = None
            if Failsafe.THRUST_SATURATION in self.flags:
                if self.unsat_since is None:
                    self.unsat_since = self.t
                elif self.t - self.unsat_since >= SATURATION_CLEAR_S:
                    self.flags &= ~Failsafe.THRUST_SATURATION
                    self.unsat_since = None
                    self.endpoint.statustext(_F.MAV_SEVERITY_NOTICE,
                                             "Thruster saturation cleared")

    def _fault(self, what: str) -> None:
        first = Failsafe.FAULT not in self.flags
        self.flags |= Failsafe.FAULT
        self.mode = Mode.ABORT
        self.vehicle.abort()
        if first:
            self.endpoint.statustext(_F.MAV_SEVERITY_CRITICAL,
                                     f"Failsafe FAULT at t={self.t:.3f} s: {what}; ABORT")

    # -------------------------------------------------------------- the loop ------------
    def step(self) -> None:
        """One control period at ``self.t``: control, telemetry, physics; t += dt."""
        rig, t, dt = self.rig, self.t, self.dt
        meas = self._measure()
        self._check_fence(meas)
        self._check_gcs()
        try:
            out = self._control(t, dt)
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
        self._check_saturation()
        self.endpoint.send_due(t)
        try:
            rig.advance(dt)
            x = rig.world.state
            if not all(math.isfinite(v) for v in x):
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
        def _handler(signum, frame):
            self.request_stop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, _handler)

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
        """
        K = self.settings.speedup
        clock = self._clock
        dur = self.settings.duration_s
        max_lag = self.settings.max_lag_s
        ep = self.endpoint
        wall0 = clock()
        wake = wall0
        win_start, win_idle = wall0, 0.0
        done = False
        with ep:
            while not done and not self._stop.is_set():
                if K > 0:
                    quantum = max(self.settings.pace_quantum_s, self.dt / K)
                    horizon = (wake + quantum - wall0) * K
                else:
                    quantum, horizon = 0.0, self.t + 10 * self.dt
                n = 0
                while True:
                    if K > 0:
                        # late: started more than one control period after its instant
                        self.paced_steps += 1
                        if clock() - (wall0 + self.t / K) > self.dt / K:
                            self.late_steps += 1
                    self.step()
                    n += 1
                    if dur is not None and self.t >= dur - 1e-9:
                        done = True
                        break
                    if self.t >= horizon - 1e-9 or self._stop.is_set():
                        break
                    ep.poll_input(4)
                if done:
                    break
                if K > 0:
                    wake += quantum
                    now = clock()
                    if now - wake > max_lag:
                        self.overruns += 1
                        wall0 += now - wake
                        wake = now
                    win_idle += ep.service(wake)
                else:
                    ep.service(clock())
                now = clock()
                if now - win_start >= 1.0:
                    busy = max(0.0, (now - win_start) - win_idle)
                    self.load_permille = int(min(1000.0, 1000.0 * busy / (now - win_start)))
                    win_start, win_idle = now, 0.0
            ep.statustext(_F.MAV_SEVERITY_NOTICE,
                          f"Vehicle {self.settings.sysid} shutting down at t={self.t:.3f} s")
        return 0

    # -------------------------------------------------------------- telemetry -----------
    def snapshot(self, need_nav: bool = True) -> VehicleSnapshot:
        """The vehicle now (``need_nav = False`` skips the path geometry of
        NAV_CONTROLLER_OUTPUT)."""
        vehicle = self.vehicle
        m = self._measure()
        try:
            vn, ve = self.rig.world.ground_velocity_ned()
        except Exception:
            vn = ve = 0.0
        ls_mode = vehicle.mode
        c = vehicle.last if (self.armed and ls_mode in PATH_MODES) else None
        nav = None
        path_param = side_slip = coord = math.nan
        side_slip = m.beta
        path = vehicle.active_path
        if c is not None and path is not None:
            path_param = c.path_param
            coord = c.path_param_ref - c.path_param
        if need_nav and c is not None and path is not None:
            try:
                pt = path.point(c.path_param)
                xf, yf, psf = float(pt.x), float(pt.y), float(pt.psi)
            except Exception:
                xf, yf, psf = m.x, m.y, m.psi
            plan = self.plan
            if self.cur_wp < len(plan.knots):
                wp_dist = max(0.0, plan.knots[self.cur_wp] - c.path_param)
            elif math.isfinite(plan.tau_end):
                wp_dist = max(0.0, (plan.tau_end - c.path_param) / plan.tau_per_speed)
            else:
                wp_dist = 0.0
            nav = NavOutput(c.ye, psf, math.atan2(yf - m.y, xf - m.x), wp_dist,
                            c.u_cmd - m.u)
        pwm: tuple[int, ...] = ()
        table = vehicle.table
        if table is not None:
            a = vehicle.allocation
            cmds = a.command_n if (a is not None and self.armed) else (0.0,) * table.n
            pwm = tuple(thrust_to_pwm(cv, -th.max_reverse_n, th.max_forward_n)
                        for cv, th in zip(cmds, table.thrusters))
        plan = self.plan
        if plan.kind is PlanKind.WAYPOINTS:
            seq = plan.wp_seqs[min(self.cur_wp, len(plan.wp_seqs) - 1)]
        else:
            seq = plan.item_seq
        in_mission = self.armed and ls_mode in PATH_MODES
        if plan.path is None:
            mstate = _F.MISSION_STATE_NO_MISSION
        elif self.mission_complete:
            mstate = _F.MISSION_STATE_COMPLETE
        elif in_mission:
            mstate = _F.MISSION_STATE_ACTIVE
        elif self.mission_started:
            mstate = _F.MISSION_STATE_PAUSED
        else:
            mstate = _F.MISSION_STATE_NOT_STARTED
        if self.mode is Mode.ABORT:
            state = _F.MAV_STATE_EMERGENCY
        elif self.flags:
            state = _F.MAV_STATE_CRITICAL
        elif self.armed:
            state = _F.MAV_STATE_ACTIVE
        else:
            state = _F.MAV_STATE_STANDBY
        present = _SENSORS | _CONTROLS | _FENCE | (_MOTORS if table is not None else 0)
        enabled = _SENSORS | (_CONTROLS | (_MOTORS if table is not None else 0)
                              if self.armed else 0)
        if self.params.get("FENCE_ENABLE"):
            enabled |= _FENCE
        health = present
        if Failsafe.THRUST_SATURATION in self.flags:
            health &= ~_MOTORS
        if Failsafe.GEOFENCE in self.flags:
            health &= ~_FENCE
        if Failsafe.FAULT in self.flags:
            health &= ~_CONTROLS
        cnt = self.endpoint.counters
        return VehicleSnapshot(
            time_s=self.t, unix_time_us=self.unix0_us + int(self.t * 1e6),
            custom_mode=self.mode.value, mode_flags=MODE_FLAGS[self.mode], armed=self.armed,
            system_state=state, x_m=m.x, y_m=m.y, psi_rad=m.psi, u_m_s=m.u, v_m_s=m.v,
            r_rad_s=m.r, vn_m_s=vn, ve_m_s=ve, nav=nav, path_param=path_param,
            side_slip_rad=side_slip, coord_error=coord, servo_pwm=pwm, mission_seq=seq,
            mission_total=plan.total_items, mission_state=mstate,
            mission_mode=1 if in_mission else (2 if plan.path is not None else 0),
            sensors_present=present, sensors_enabled=enabled, sensors_health=health,
            load_permille=self.load_permille, errors_comm=cnt.errors_comm,
            errors_count=cnt.errors_count(), failsafe_flags=int(self.flags),
            paced_steps=self.paced_steps, late_steps=self.late_steps)


# --------------------------------------------------------------------------------------
# Launching a SITL process (tests, benchmarks, launchers)
# --------------------------------------------------------------------------------------
def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port that was free a moment ago (bind to port 0, read it, release it)."""
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind((host, 0))
        return s.getsockname()[1]
    finally:
        s.close()


class SitlProcess:
    """``python -m vehicle_sim`` as a child process (a context manager).

    The process is started on ``__enter__`` (listening on ``udpin:127.0.0.1:port``, a free
    port unless given) and is always gone after ``__exit__``: SIGTERM, then SIGKILL after
    ``grace_s``. Its stderr goes to a temporary file (:attr:`stderr_text`).

    Parameters
    ----------
    vehicle_id : int
    extra_args : sequence of str
        More ``auv-sitl`` arguments (``--mission``, ``--gcs``, ...).
    speedup : float
    port : int, optional
    """

    def __init__(self, vehicle_id: int, *extra_args: str, speedup: float = 1.0,
                 port: int | None = None, grace_s: float = 5.0, cwd: str | None = None) -> None:
        self.vehicle_id = vehicle_id
        self.port = port or free_udp_port()
        self.args = ["--id", str(vehicle_id), "--mavlink", f"udpin:127.0.0.1:{self.port}",
                     "--speedup", repr(float(speedup)), *extra_args]
        self.grace_s = grace_s
        self.cwd = cwd
        self.proc = None
        self._err = None
        self.started_at = None

    @property
    def addr(self) -> tuple[str, int]:
        return ("127.0.0.1", self.port)

    def start(self) -> "SitlProcess":
        import os
        import subprocess
        import sys
        import tempfile

        self._err = tempfile.TemporaryFile()
        env = dict(os.environ)
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.started_at = time.monotonic()
        self.proc = subprocess.Popen([sys.executable, "-m", "vehicle_sim", *self.args],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=self._err, cwd=self.cwd or root, env=env)
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, sig: int = signal.SIGTERM, timeout: float | None = None) -> int:
        """Signal the process and wait for it; SIGKILL after the grace period. Returns its
        exit status (negative: killed by that signal)."""
        import subprocess

        p = self.proc
        if p is None:
            return 0
        if p.poll() is None:
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                pass
            try:
                p.wait(self.grace_s if timeout is None else timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        return p.returncode

    @property
    def stderr_text(self) -> str:
        if self._err is None:
            return ""
        self._err.seek(0)
        return self._err.read().decode("utf-8", "replace")

    def __enter__(self) -> "SitlProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        try:
            self.stop()
        finally:
            if self.proc is not None and self.proc.poll() is None:  # pragma: no cover
                self.proc.kill()
                self.proc.wait()
