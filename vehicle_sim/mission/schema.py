"""The typed model of a mission: frozen dataclasses, one per table of the file
(:class:`Mission` holds them all), and :func:`build_task`, which turns one vehicle's
spec into the autopilot's :class:`~autopilot.loop.Task`."""
from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from autopilot import paths as _paths
from autopilot.coordination import (LAW_GAINS, CoordinationKind, DecentralizedPF, DecentralizedPT,
                                    FRPFormationPT, IndividualFormationPT, LeaderFollowerPF,
                                    PredictMode, tau_weight)
from autopilot.current import CurrentObserverGains
from autopilot.disturbance import DisturbanceObserverGains
from autopilot.formation import Formation
from autopilot.graph import Graph
from autopilot.loop import Mode, Schedule, SpeedProfile, Task
from autopilot.models import AUVParams, UnicycleParams
from autopilot.transition import Actuation
from autopilot.types import VehicleState
from comms.channel import LinkConfig

from .errors import MissionError
from .laws import LAWS, ControllerKind, LawInfo, _init_fields

#: Vehicle ids are MAVLink system ids: 1..250 (251-255 are ground stations by convention).
MAX_VEHICLE_ID = 250
#: Longest mission, s of simulation time (``[mission] duration_s``, ``--duration``): a day.
#: A longer one is a typo or a unit slip (1e12 s would run, and log, without end).
MAX_DURATION_S = 86400.0
#: The SITL's paced loop wakes every ``pace_quantum_s`` of wall time (``[sim]``, default):
#: each wake runs the control periods due before the next one, so the simulation runs
#: ahead of the wall clock by at most this. Fewer wake-ups cost less CPU at real time
#: (BENCHMARKS.md, "Session 8"), at the price of latency: a command takes effect up to a
#: quantum later, and the telemetry due within one quantum leaves together.
PACE_QUANTUM_S = 0.1
#: The longest quantum accepted, s: beyond the 1 Hz heartbeat, a vehicle's heartbeats would
#: come in bursts more than a second apart.
MAX_PACE_QUANTUM_S = 1.0
#: Top-level tables of a coordinated mission (``[formation]`` makes it coordinated).
RESERVED_TABLES = ("formation", "graph", "channel")
COORDINATION_TABLES = RESERVED_TABLES


class PlantKind(enum.Enum):
    """How the truth plant moves the vehicle."""

    DYNAMIC = "dynamic"      #: the 3-DOF dynamics (5.10/5.28 or 3.15) driven by tau
    KINEMATIC = "kinematic"  #: u := u_cmd, r := r_cmd (the thesis's kinematics-stage cases)


class PathType(enum.Enum):
    """Shapes of the baseline path (``[path] type``)."""

    LINE = "line"
    CIRCLE = "circle"
    SINUSOID = "sinusoid"
    POLYNOMIAL = "polynomial"
    S_PATH = "s-path"
    PIPELINE = "pipeline"
    WAYPOINTS = "waypoints"


@dataclass(frozen=True)
class MissionInfo:
    """``[mission]``: name, duration_s (s), seed, description."""

    name: str
    duration_s: float
    seed: int = 0
    description: str = ""


@dataclass(frozen=True)
class SimSettings:
    """``[sim]``: fixed physics step (s), control and log rates (Hz), plant kind, and the
    SITL's pacing quantum (wall s, :data:`PACE_QUANTUM_S`; the in-process ``fleet sim``
    has no wall clock and does not read it).

    The control period ``1/control_rate_hz`` and the log period ``1/log_rate_hz`` are whole
    multiples of ``physics_dt_s`` (checked).
    """

    physics_dt_s: float = 0.01
    control_rate_hz: float = 50.0
    log_rate_hz: float = 10.0
    plant: PlantKind = PlantKind.DYNAMIC
    pace_quantum_s: float = PACE_QUANTUM_S

    @property
    def control_dt_s(self) -> float:
        return 1.0 / self.control_rate_hz

    @property
    def log_dt_s(self) -> float:
        return 1.0 / self.log_rate_hz

    @property
    def physics_steps_per_control(self) -> int:
        return int(round(self.control_dt_s / self.physics_dt_s))

    @property
    def physics_steps_per_log(self) -> int:
        return int(round(self.log_dt_s / self.physics_dt_s))


@dataclass(frozen=True)
class PathSpec:
    """``[path]``: the shape and its keys as validated (SI units, radians)."""

    type: PathType
    params: Mapping[str, Any]

    def build(self) -> _paths.Path:
        """The :mod:`autopilot.paths` object (raises ValueError on a degenerate shape)."""
        p, t = dict(self.params), self.type
        if t is PathType.LINE:
            return _paths.StraightLine(start_m=p["start_m"], heading_rad=p["heading_rad"],
                                       ubar_m=p["ubar_m"])
        if t is PathType.CIRCLE:
            return _paths.Circle(center_m=p["center_m"], radius_m=p["radius_m"],
                                 phase_rad=p["phase_rad"], direction=p["direction"])
        if t is PathType.SINUSOID:
            return _paths.Sinusoid(amplitude_m=p["amplitude_m"],
                                   omega_rad_per_m=p["omega_rad_per_m"],
                                   offset_m=p["offset_m"], x0_m=p["x0_m"])
        if t in (PathType.POLYNOMIAL, PathType.S_PATH, PathType.PIPELINE):
            return _paths.PolynomialPath(p["a"], p["b"], tau_range=p["tau_range"])
        if t is PathType.WAYPOINTS:
            return _paths.WaypointPath(p["points_m"], closed=p["closed"])
        raise AssertionError(t)  # pragma: no cover


@dataclass(frozen=True)
class ReferenceSpec:
    """``reference``: the desired speed (PF) and the trajectory-tracking schedule (TT, PT).

    Attributes
    ----------
    speed : autopilot.loop.SpeedProfile
        u_d(t) in m/s, piecewise linear in task time (a constant is one point).
    schedule : autopilot.loop.Schedule
        ``tau_d(t) = tau0 + tau_dot t``.
    """

    speed: SpeedProfile
    schedule: Schedule


@dataclass(frozen=True)
class ThrusterSettings:
    """``[world.thrusters]``: whether forces go through thruster allocation, and its lag.

    Attributes
    ----------
    enabled : bool
        True: the demanded generalized force is allocated to the vehicle's thrusters
        (``autopilot.allocation``), saturated there, and the plant sees the thrusters'
        resultant. False: the plant sees the demanded force directly (the thesis's cases).
    time_constant_s : float
        First-order lag of each thruster (0: instantaneous).
    tunnel : bool
        Whether the AUV's table has the forward tunnel (sway) thruster
        (``autopilot.allocation.default_table(..., with_tunnel=...)``).
    tunnel_u_half_m_s : float
        Surge speed at which the tunnel thruster's side force has halved (m/s, > 0).
    onboard_time_constant_s : float or None
        The lag the autopilot believes its thrusters have and compensates
        (``autopilot.thrust_lag``; s, >= 0; 0: no compensation; None, the default: the
        same as ``time_constant_s``, the data sheet's value).
    """

    enabled: bool = False
    time_constant_s: float = 0.0
    tunnel: bool = True
    tunnel_u_half_m_s: float = 0.5
    onboard_time_constant_s: float | None = None


@dataclass(frozen=True)
class WorldSettings:
    """``[world]``: constant ocean current in NED (m/s) and the thrusters."""

    current_m_s: tuple[float, float] = (0.0, 0.0)
    thrusters: ThrusterSettings = field(default_factory=ThrusterSettings)


@dataclass(frozen=True)
class ReportSettings:
    """``[report]``: tolerances that define "converged" in summary.json.

    A vehicle has converged at the first log time after which, for the rest of the run,
    ``hypot(xe, ye) <= converge_position_m`` and ``|psie| <= converge_heading_rad``.
    """

    converge_position_m: float = 0.25
    converge_heading_rad: float = 0.1


@dataclass(frozen=True)
class FailsafeSettings:
    """``[failsafe]``: what the onboard command guard does (:mod:`autopilot.guard`).

    Attributes
    ----------
    safe_mode : Mode
        The mode a tripped guard enters: ``Mode.HOLD`` (stop, keep heading; the default)
        or ``Mode.SURFACE`` (thrust off).
    envelope : bool
        Whether commands are checked against the vehicle's envelope (the finiteness
        checks are always on).
    envelope_margin : float or None
        How far beyond the vehicle's limits a command may go (>= 1). None: the default
        of the actuation, :data:`MARGIN_THRUSTERS` with ``[world.thrusters] enabled``,
        :data:`MARGIN_IDEAL` with the thesis's ideal actuators (no force limit: its case 1
        at 200 Hz asks 657 times SIRENE's thrusters and still converges).
    """

    safe_mode: Mode = Mode.HOLD
    envelope: bool = True
    envelope_margin: float | None = None

    #: Default margin with thrusters / with ideal actuators.
    MARGIN_THRUSTERS = 10.0
    MARGIN_IDEAL = 1000.0

    def margin(self, thrusters_enabled: bool) -> float:
        """The envelope margin in force (inf when the envelope is off)."""
        if not self.envelope:
            return math.inf
        if self.envelope_margin is not None:
            return self.envelope_margin
        return self.MARGIN_THRUSTERS if thrusters_enabled else self.MARGIN_IDEAL


@dataclass(frozen=True)
class VehicleSpec:
    """One ``[[vehicle]]`` after defaults are applied.

    Attributes
    ----------
    id : int
        Vehicle id 1..250 (the MAVLink system id).
    index : int
        Position of its ``[[vehicle]]`` table in the file (0-based).
    name : str
        Label for reports and plots (default ``"v<id>"``).
    start : VehicleState
        Initial state (NED m, rad; body m/s, rad/s).
    tau0 : float or None
        Initial path parameter of the vehicle's virtual target (PF and PT), as the
        mission gives it; ``None``: where the law's ``init_memory`` puts it (the laws'
        own choice, e.g. the nearest path point or the schedule's start).
    model_name : str
        Preset the model came from.
    model : UnicycleParams or AUVParams
        The model the controller uses (preset plus ``model_overrides``).
    plant_model : UnicycleParams or AUVParams
        The truth plant's model (``model`` with its fields scaled by ``mismatch``).
    controller : ControllerKind
    mode : Mode
        The autopilot mode the controller runs in.
    actuation : Actuation
        How an AUV law uses the sway force (UNDER for unicycles).
    gains : mapping
        Gains as given in the file (after type conversion), merged over the law's entry
        defaults; the gains class's own defaults fill the rest.
    reference : ReferenceSpec
    options : mapping
        Controller-class options other than model, gains and actuation (e.g. the AUV
        path-tracking law's ``target_start``), converted to their Enum types.
    mismatch : mapping of str to float
        The scale factors that made ``plant_model`` from ``model`` (field name to factor;
        the same as ``vehicle_sim.world.ParamMismatch(mismatch).apply(model)``).
    current_observer : CurrentObserverGains or None
        The on-board current observer (``autopilot.current``), or None (key
        ``current_observer``).
    disturbance_observer : DisturbanceObserverGains or None
        The on-board force-disturbance observer (``autopilot.disturbance``), or None
        (key ``disturbance_observer``).
    plant_model_name : str or None
        The preset the truth plant is built on when it is not the controller's (key
        ``plant_model``, e.g. ``"infante-full"``); None: the controller's model.
    """

    id: int
    index: int
    name: str
    start: VehicleState
    tau0: float | None
    model_name: str
    model: UnicycleParams | AUVParams
    plant_model: UnicycleParams | AUVParams
    controller: ControllerKind
    mode: Mode
    actuation: Actuation
    gains: Mapping[str, Any]
    reference: ReferenceSpec
    options: Mapping[str, Any] = field(default_factory=dict)
    mismatch: Mapping[str, float] = field(default_factory=dict)
    current_observer: CurrentObserverGains | None = None
    disturbance_observer: DisturbanceObserverGains | None = None
    plant_model_name: str | None = None

    @property
    def law(self) -> LawInfo:
        return LAWS[self.controller]

    def build_controller(self) -> Any:
        """A fresh controller object ``Cls(model=..., gains=GainsCls(**gains))``."""
        cls, gains_cls = self.law.law_cls, self.law.gains_type
        kwargs: dict[str, Any] = {"model": self.model, "gains": gains_cls(**self.gains)}
        if "actuation" in _init_fields(cls) and "actuation" not in _init_fields(gains_cls):
            kwargs["actuation"] = self.actuation
        kwargs.update(self.options)
        return cls(**kwargs)


@dataclass(frozen=True)
class ChannelSpec:
    """``[channel]``: the link model and the messaging schedule.

    Attributes
    ----------
    link : comms.channel.LinkConfig
        Loss, delay, jitter, range, rate budget of every link.
    message_period_s : float or None
        Interval between a vehicle's records, s; None: every control period.
    stagger : bool
        Spread the vehicles' send phases evenly over the period.
    silence_s : float
        A neighbour not heard for longer is left out; with none left the vehicle runs
        nominally (s, > 0, inf: never).
    predict : PredictMode
    outages : tuple of (t_start_s, t_end_s)
        Windows in which no vehicle transmits (a modem switched off, a noisy period):
        records due then are not sent (counted per vehicle as ``outage_skipped``).
    """

    link: LinkConfig = field(default_factory=LinkConfig)
    message_period_s: float | None = None
    stagger: bool = True
    silence_s: float = 10.0
    predict: PredictMode = PredictMode.REFERENCE
    outages: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class CoordinationSpec:
    """A mission's coordination: the law, its gains, the graph, the formation, the channel.

    Attributes
    ----------
    law : CoordinationKind
    gains : mapping
        Keyword arguments of the law's gains class (:data:`LAW_GAINS`), validated.
    graph : Graph
    formation : Formation
    channel : ChannelSpec
    leader : int or None
        Leader id (leader-follower).
    tau0 : float
        Initial parameter of the formation reference point (PT laws).
    transient_s : float
        Formation-error figures of the summary are taken after this time, s.
    """

    law: CoordinationKind
    gains: Mapping[str, Any]
    graph: Graph
    formation: Formation
    channel: ChannelSpec = field(default_factory=ChannelSpec)
    leader: int | None = None
    tau0: float = 0.0
    transient_s: float = 0.0

    def gains_obj(self):
        return LAW_GAINS[self.law](**self.gains)

    def build_law(self, vid: int, controller):
        """The coordination law object for vehicle ``vid`` running ``controller``."""
        g = self.gains_obj()
        base = self.formation.baseline
        if self.law is CoordinationKind.LEADER_FOLLOWER_PF:
            return LeaderFollowerPF(leader=int(self.leader), vehicle=vid, baseline=base, gains=g)
        if self.law is CoordinationKind.DECENTRALIZED_PF:
            return DecentralizedPF(baseline=base, gains=g)
        if self.law is CoordinationKind.FRP_PT:
            return FRPFormationPT(gains=g)
        if self.law is CoordinationKind.INDIVIDUAL_PT:
            return IndividualFormationPT(k_tau_eff=tau_weight(controller), gains=g)
        return DecentralizedPT(k_tau_eff=tau_weight(controller), gains=g)


@dataclass(frozen=True)
class Mission:
    """A validated mission.

    Attributes
    ----------
    file : str
        Where it was read from (``"<string>"`` for :func:`parse_mission` without a name).
    info : MissionInfo
    sim : SimSettings
    path_spec : PathSpec
    path : autopilot.paths.Path
        The baseline path, built.
    world : WorldSettings
    report : ReportSettings
    vehicles : tuple of VehicleSpec
        In file order.
    warnings : tuple of str
        What could not be checked; empty since every control law is imported with the
        reader (kept for callers that print it).
    coordination : CoordinationSpec or None
        The coordination of a mission with ``[formation]`` (None: every vehicle runs on
        its own, the single-vehicle behaviour).
    failsafe : FailsafeSettings
        ``[failsafe]``: the guard's safe mode and envelope.
    """

    file: str
    info: MissionInfo
    sim: SimSettings
    path_spec: PathSpec
    path: _paths.Path
    world: WorldSettings
    report: ReportSettings
    vehicles: tuple[VehicleSpec, ...]
    warnings: tuple[str, ...] = ()
    coordination: CoordinationSpec | None = None
    failsafe: FailsafeSettings = field(default_factory=FailsafeSettings)

    @property
    def name(self) -> str:
        return self.info.name

    @property
    def duration_s(self) -> float:
        return self.info.duration_s

    @property
    def seed(self) -> int:
        return self.info.seed

    def vehicle(self, vid: int) -> VehicleSpec:
        """The vehicle with id ``vid`` (KeyError if none)."""
        for v in self.vehicles:
            if v.id == vid:
                return v
        raise KeyError(vid)

    def with_overrides(self, *, seed: int | None = None,
                       duration_s: float | None = None) -> "Mission":
        """A copy with the command line's ``--seed`` / ``--duration`` applied (validated)."""
        info = self.info
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
                raise MissionError(self.file, "mission.seed", "invalid override", value=seed,
                                   expected="an integer >= 0")
            info = dataclasses.replace(info, seed=seed)
        if duration_s is not None:
            if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s)
                    and 0 < duration_s <= MAX_DURATION_S):
                raise MissionError(self.file, "mission.duration_s", "invalid override",
                                   value=duration_s,
                                   expected=f"a number in (0, {MAX_DURATION_S:g}] (s)")
            info = dataclasses.replace(info, duration_s=float(duration_s))
        return dataclasses.replace(self, info=info)


def build_task(mission: Mission, vehicle: VehicleSpec) -> Task:
    """The :class:`autopilot.loop.Task` for one vehicle: its law in its mode, the path,
    its speed profile and schedule."""
    ctrl = vehicle.build_controller()
    return Task(controllers={vehicle.mode: ctrl}, path=mission.path, model=vehicle.model,
                speed=vehicle.reference.speed, schedule=vehicle.reference.schedule,
                tau0=vehicle.tau0)
