"""The mission file (TOML) and its validated, typed model.

A mission file describes one run: how long, with which seed, the simulation rates, the
baseline path, the world (ocean current, thrusters), vehicle defaults (model, controller,
actuation, gains, reference) and one ``[[vehicle]]`` table per vehicle, each of which can
override any default. Every key is documented in ``docs/mission.md``; this module is the
one place that reads the format.

:func:`load_mission` parses a file with :mod:`tomllib` and returns a frozen
:class:`Mission`, or raises :class:`MissionError`, whose message names the file, the key
as a dotted path (``vehicle[2].start.x``; ``vehicle[i]`` counts the ``[[vehicle]]`` tables
from 0 in file order, and the message adds the vehicle id when it is known), the value
found and what was expected. Unknown keys are errors (with a "did you mean" suggestion):
a misspelled key never silently takes its default.

What is checked here, before anything runs:

- types (a float key accepts an integer; an integer key refuses a float; booleans are never
  numbers), ranges, required keys, and that every number is finite;
- the path can be built and is regular (a zero-length line, a zero radius, repeated
  waypoints are refused with the key that makes them degenerate);
- vehicle ids are integers in 1..250 (the MAVLink system id) and unique;
- the controller fits the model (AUV laws need an AUV model, unicycle laws a unicycle), and
  an AUV law gets a stern-dominant model (``m_u/m_v < 1``, needed by 5.21, 5.22, 5.24, 5.25, 5.27);
- gains: known field names, values converted to the gains dataclass's field types
  (strings to its Enums), then the dataclass's own validation. The control-law modules are
  imported lazily; while one is not installed, its gains are kept unchecked and the
  mission records a warning (``Mission.warnings``).

Coordination: ``[formation]`` (the coordination law, the pattern of offsets from the
baseline, scheduled changes, scaling and rotation), ``[graph]`` (the communication graph)
and ``[channel]`` (the acoustic channel and the messaging schedule) make a coordinated
mission (:attr:`Mission.coordination`, a :class:`fleet.coordinated.CoordinationSpec`);
``[graph]`` and ``[channel]`` without ``[formation]`` are refused (they would have no
effect), and the law must fit every vehicle's controller (PF laws on PF controllers, PT
laws on PT controllers).
"""
from __future__ import annotations

import dataclasses
import difflib
import enum
import importlib
import math
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any, Mapping

from autopilot import paths as _paths
from autopilot.loop import Mode, Schedule, SpeedProfile, Task
from autopilot.models import PRESETS, AUVParams, UnicycleParams, VehicleKind
from autopilot.transition import Actuation
from autopilot import formation as F
from autopilot.coordination import (LAW_GAINS, CoordinationKind, DecentralizedPF, DecentralizedPT,
                                    FRPFormationPT, IndividualFormationPT, LeaderFollowerPF,
                                    PredictMode, tau_weight)
from autopilot.formation import Formation
from autopilot.graph import Graph, GraphError, Topology
from autopilot.types import VehicleState
from comms.channel import Bernoulli, GilbertElliott, LinkConfig, OverBudget

__all__ = [
    "MissionError",
    "PlantKind",
    "PathType",
    "ControllerKind",
    "LawInfo",
    "LAWS",
    "MissionInfo",
    "SimSettings",
    "PathSpec",
    "ReferenceSpec",
    "ThrusterSettings",
    "WorldSettings",
    "ReportSettings",
    "VehicleSpec",
    "Mission",
    "load_mission",
    "parse_mission",
    "build_task",
    "MAX_VEHICLE_ID",
    "RESERVED_TABLES",
]

#: Vehicle ids are MAVLink system ids: 1..250 (251-255 are ground stations by convention).
MAX_VEHICLE_ID = 250
#: Top-level tables of a coordinated mission (``[formation]`` makes it coordinated).
RESERVED_TABLES = ("formation", "graph", "channel")
COORDINATION_TABLES = RESERVED_TABLES

_REQUIRED = object()
_NOVALUE = object()


# --------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------
class MissionError(ValueError):
    """An invalid mission file.

    Attributes
    ----------
    file : str
        The mission file's path as given.
    key : str or None
        Dotted path of the offending key (``vehicle[2].start.x``), ``None`` for errors
        about the file as a whole (unreadable, not TOML).
    value : object
        The value found (absent for a missing key).
    expected : str
        What was expected there.
    """

    def __init__(self, file: str, key: str | None, problem: str, *, value: Any = _NOVALUE,
                 expected: str = "", hint: str = "") -> None:
        self.file = str(file)
        self.key = key
        self.value = None if value is _NOVALUE else value
        self.expected = expected
        self.problem = problem
        self.hint = hint
        where = f"{self.file}: {key}" if key else self.file
        msg = f"{where}: {problem}"
        if value is not _NOVALUE:
            msg = f"{where} = {_show(value)}: {problem}"
        if expected:
            msg += f"; expected {expected}"
        if hint:
            msg += f" ({hint})"
        super().__init__(msg)


def _show(value: Any) -> str:
    """A value as TOML would spell it (short)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace('"', '\\"') + '"'
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_show(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    return repr(value)


def _typename(value: Any) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string", dict: "table",
            list: "array"}.get(type(value), type(value).__name__)


# --------------------------------------------------------------------------------------
# Enums and the law registry
# --------------------------------------------------------------------------------------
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


class ControllerKind(enum.Enum):
    """The control laws a vehicle can run (``controller = ...``)."""

    UNICYCLE_TT = "unicycle-tt"
    UNICYCLE_PF = "unicycle-pf"
    UNICYCLE_PT = "unicycle-pt"
    AUV_PF = "auv-pf"
    AUV_PT = "auv-pt"
    AUV_TT = "auv-tt"


@dataclass(frozen=True)
class LawInfo:
    """Where a control law lives and what it needs.

    Attributes
    ----------
    module, cls, gains_cls : str
        Import path of the law's module and the names of its controller and gains classes.
    vehicle : VehicleKind
        The kind of model the law is designed on.
    mode : Mode
        The autopilot mode this law runs in.
    thesis : str
        Equation numbers (for messages and docs).
    gains_defaults : mapping
        Gains that differ from the gains class's own defaults for this entry (``auv-tt`` is
        the AUV path-tracking law with ``k_v = 0``, its limit case 5.53).
    gains_fixed : mapping
        Gains this entry does not let a mission change (``auv-tt``: ``k_v = 0``).
    """

    module: str
    cls: str
    gains_cls: str
    vehicle: VehicleKind
    mode: Mode
    thesis: str
    gains_defaults: Mapping[str, Any] = field(default_factory=dict)
    gains_fixed: Mapping[str, Any] = field(default_factory=dict)


LAWS: dict[ControllerKind, LawInfo] = {
    ControllerKind.UNICYCLE_TT: LawInfo("autopilot.unicycle", "UnicycleTT", "UnicycleTTGains",
                                        VehicleKind.UNICYCLE, Mode.TRAJECTORY_TRACKING,
                                        "(4.1-4.4)"),
    ControllerKind.UNICYCLE_PF: LawInfo("autopilot.unicycle", "UnicyclePF", "UnicyclePFGains",
                                        VehicleKind.UNICYCLE, Mode.PATH_FOLLOWING,
                                        "(4.5-4.13)"),
    ControllerKind.UNICYCLE_PT: LawInfo("autopilot.unicycle", "UnicyclePT", "UnicyclePTGains",
                                        VehicleKind.UNICYCLE, Mode.PATH_TRACKING,
                                        "(4.15-4.44)"),
    ControllerKind.AUV_PF: LawInfo("autopilot.auv_pf", "AUVPathFollowing", "AUVPFGains",
                                   VehicleKind.AUV, Mode.PATH_FOLLOWING, "(5.1-5.41)"),
    ControllerKind.AUV_PT: LawInfo("autopilot.auv_pt", "AUVPathTracking", "AUVPTGains",
                                   VehicleKind.AUV, Mode.PATH_TRACKING, "(5.42-5.64)"),
    ControllerKind.AUV_TT: LawInfo("autopilot.auv_pt", "AUVPathTracking", "AUVPTGains",
                                   VehicleKind.AUV, Mode.TRAJECTORY_TRACKING, "(5.53, k_v = 0)",
                                   gains_defaults={"k_v": 0.0}, gains_fixed={"k_v": 0.0}),
}


def _law_classes(kind: ControllerKind) -> tuple[type, type] | None:
    """``(controller class, gains class)`` of a law, or ``None`` while its module is missing."""
    info = LAWS[kind]
    try:
        mod = importlib.import_module(info.module)
    except ModuleNotFoundError as exc:
        if exc.name and info.module.startswith(exc.name):
            return None
        raise
    try:
        return getattr(mod, info.cls), getattr(mod, info.gains_cls)
    except AttributeError:
        return None


# --------------------------------------------------------------------------------------
# The typed model
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MissionInfo:
    """``[mission]``: name, duration_s (s), seed, description."""

    name: str
    duration_s: float
    seed: int = 0
    description: str = ""


@dataclass(frozen=True)
class SimSettings:
    """``[sim]``: fixed physics step (s), control and log rates (Hz), plant kind.

    The control period ``1/control_rate_hz`` and the log period ``1/log_rate_hz`` are whole
    multiples of ``physics_dt_s`` (checked).
    """

    physics_dt_s: float = 0.01
    control_rate_hz: float = 50.0
    log_rate_hz: float = 10.0
    plant: PlantKind = PlantKind.DYNAMIC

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
    """

    enabled: bool = False
    time_constant_s: float = 0.0
    tunnel: bool = True
    tunnel_u_half_m_s: float = 0.5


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

    @property
    def law(self) -> LawInfo:
        return LAWS[self.controller]

    def build_controller(self) -> Any:
        """A fresh controller object ``Cls(model=..., gains=GainsCls(**gains))``.

        Raises
        ------
        RuntimeError
            When the law's module is not installed.
        """
        classes = _law_classes(self.controller)
        if classes is None:
            raise RuntimeError(
                f"controller {self.controller.value!r}: {self.law.module}.{self.law.cls} "
                "is not available in this installation")
        cls, gains_cls = classes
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
        What could not be checked (a control-law module not installed yet).
    coordination : fleet.coordinated.CoordinationSpec or None
        The coordination of a mission with ``[formation]`` (None: every vehicle runs on
        its own, the single-vehicle behaviour).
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
    coordination: Any = None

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
                    and duration_s > 0):
                raise MissionError(self.file, "mission.duration_s", "invalid override",
                                   value=duration_s, expected="a number > 0 (s)")
            info = dataclasses.replace(info, duration_s=float(duration_s))
        return dataclasses.replace(self, info=info)


def build_task(mission: Mission, vehicle: VehicleSpec) -> Task:
    """The :class:`autopilot.loop.Task` for one vehicle: its law in its mode, the path,
    its speed profile and schedule."""
    ctrl = vehicle.build_controller()
    return Task(controllers={vehicle.mode: ctrl}, path=mission.path, model=vehicle.model,
                speed=vehicle.reference.speed, schedule=vehicle.reference.schedule,
                tau0=vehicle.tau0)


# --------------------------------------------------------------------------------------
# Reading helpers
# --------------------------------------------------------------------------------------
def _init_fields(cls: type) -> dict[str, dataclasses.Field]:
    if not dataclasses.is_dataclass(cls):
        return {}
    return {f.name: f for f in dataclasses.fields(cls) if f.init}


class _Table:
    """A TOML table being read: typed getters that name the key, and an unknown-key check.

    Every key asked for (present or not) is "known"; :meth:`finish` refuses the others,
    suggesting the closest known key.
    """

    def __init__(self, file: str, data: Mapping[str, Any], prefix: str, note: str = "") -> None:
        self.file = file
        self.data = data
        self.prefix = prefix
        self.note = note  # appended to messages, e.g. "vehicle id 3"
        self.known: list[str] = []

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str | None, problem: str, **kw) -> MissionError:
        hint = kw.pop("hint", "")
        if self.note:
            hint = f"{hint}; {self.note}" if hint else self.note
        return MissionError(self.file, self.key(name) if name else (self.prefix or None),
                            problem, hint=hint, **kw)

    def has(self, name: str) -> bool:
        if name not in self.known:
            self.known.append(name)
        return name in self.data

    def raw(self, name: str, default: Any = _REQUIRED, expected: str = "") -> Any:
        if self.has(name):
            return self.data[name]
        if default is _REQUIRED:
            close = difflib.get_close_matches(name, [k for k in self.data if k not in self.known],
                                              n=1, cutoff=0.6)
            raise self.error(name, "missing required key", expected=expected,
                             hint=f"found '{close[0]}': misspelled?" if close else "")
        return default

    def number(self, name: str, default: Any = _REQUIRED, *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False, hi_open: bool = False,
               unit: str = "") -> float:
        want = _range_text("a number", lo, hi, lo_open, hi_open, unit)
        value = self.raw(name, default, want)
        if not self.has_value(name):
            return value
        return _check_number(self, name, value, lo, hi, lo_open, hi_open, want)

    def has_value(self, name: str) -> bool:
        return name in self.data

    def integer(self, name: str, default: Any = _REQUIRED, *, lo: int | None = None,
                hi: int | None = None) -> int:
        want = _range_text("an integer", lo, hi, False, False, "")
        value = self.raw(name, default, want)
        if not self.has_value(name):
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"wrong type ({_typename(value)})", value=value, expected=want)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(name, "out of range", value=value, expected=want)
        return value

    def string(self, name: str, default: Any = _REQUIRED, *, choices: list[str] | None = None,
               expected: str = "a string") -> str:
        if choices:
            expected = "one of " + ", ".join(f'"{c}"' for c in choices)
        value = self.raw(name, default, expected)
        if not self.has_value(name):
            return value
        if not isinstance(value, str):
            raise self.error(name, f"wrong type ({_typename(value)})", value=value,
                             expected=expected)
        if choices is not None:
            norm = value.strip().lower()
            if norm not in choices:
                close = difflib.get_close_matches(norm, choices, n=1)
                raise self.error(name, "unknown value", value=value, expected=expected,
                                 hint=f'did you mean "{close[0]}"?' if close else "")
            return norm
        return value

    def boolean(self, name: str, default: Any = _REQUIRED) -> bool:
        value = self.raw(name, default, "true or false")
        if not self.has_value(name):
            return value
        if not isinstance(value, bool):
            raise self.error(name, f"wrong type ({_typename(value)})", value=value,
                             expected="true or false")
        return value

    def numbers(self, name: str, default: Any = _REQUIRED, *, length: int | None = None,
                min_length: int = 0, unit: str = "", what: str = "") -> tuple[float, ...]:
        want = what or (f"an array of {length} numbers" if length else
                        f"an array of at least {min_length} numbers")
        if unit:
            want += f" ({unit})"
        value = self.raw(name, default, want)
        if not self.has_value(name):
            return value
        if not isinstance(value, list):
            raise self.error(name, f"wrong type ({_typename(value)})", value=value,
                             expected=want)
        if (length is not None and len(value) != length) or len(value) < min_length:
            raise self.error(name, f"wrong length ({len(value)})", value=value, expected=want)
        out = []
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise self.error(f"{name}[{i}]", f"wrong type ({_typename(v)})", value=v,
                                 expected="a number")
            if not math.isfinite(v):
                raise self.error(f"{name}[{i}]", "not finite", value=v,
                                 expected="a finite number")
            out.append(float(v))
        return tuple(out)

    def pairs(self, name: str, default: Any = _REQUIRED, *, min_length: int = 1,
              what: str = "an array of [a, b] pairs") -> tuple[tuple[float, float], ...]:
        value = self.raw(name, default, what)
        if not self.has_value(name):
            return value
        if not isinstance(value, list) or len(value) < min_length:
            raise self.error(name, f"wrong type ({_typename(value)})" if not isinstance(value, list)
                             else f"too short ({len(value)})", value=value,
                             expected=f"{what}, at least {min_length}")
        out = []
        for i, p in enumerate(value):
            if (not isinstance(p, list) or len(p) != 2
                    or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in p)):
                raise self.error(f"{name}[{i}]", "not a pair of numbers", value=p,
                                 expected="[number, number]")
            if not all(math.isfinite(c) for c in p):
                raise self.error(f"{name}[{i}]", "not finite", value=p,
                                 expected="finite numbers")
            out.append((float(p[0]), float(p[1])))
        return tuple(out)

    def table(self, name: str, required: bool = False) -> "_Table":
        value = self.raw(name, _REQUIRED if required else None, "a table")
        if value is None and not self.has_value(name):
            value = {}
        if not isinstance(value, dict):
            raise self.error(name, f"wrong type ({_typename(value)})", value=value,
                             expected="a table")
        return _Table(self.file, value, self.key(name), self.note)

    def finish(self, known_elsewhere: tuple[str, ...] = (), context: str = "") -> None:
        """Refuse keys that nobody asked for."""
        known = self.known + [k for k in known_elsewhere if k not in self.known]
        for k in self.data:
            if k in known:
                continue
            close = difflib.get_close_matches(k, known, n=1, cutoff=0.6)
            hint = f"did you mean '{close[0]}'?" if close else ""
            expected = ("one of " + ", ".join(known)) if known else "no keys here"
            raise self.error(k, f"unknown key{context}", expected=expected, hint=hint)


def _range_text(kind: str, lo, hi, lo_open, hi_open, unit) -> str:
    parts = [kind]
    if lo is not None and hi is not None:
        parts.append(f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}")
    elif lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    elif hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    text = " ".join(parts)
    return f"{text} ({unit})" if unit else text


def _check_number(tab: _Table, name: str, value: Any, lo, hi, lo_open, hi_open,
                  want: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise tab.error(name, f"wrong type ({_typename(value)})", value=value, expected=want)
    if not math.isfinite(value):
        raise tab.error(name, "not finite", value=value, expected=want)
    v = float(value)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise tab.error(name, "out of range", value=value, expected=want)
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise tab.error(name, "out of range", value=value, expected=want)
    return v


# --------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------
def _read_mission(root: _Table) -> MissionInfo:
    t = root.table("mission", required=True)
    name = t.string("name")
    if not name.strip():
        raise t.error("name", "empty", value=name, expected="a non-empty string")
    info = MissionInfo(
        name=name,
        duration_s=t.number("duration_s", lo=0.0, lo_open=True, unit="s"),
        seed=t.integer("seed", 0, lo=0),
        description=t.string("description", ""),
    )
    t.finish()
    return info


def _whole_multiple(a: float, b: float) -> bool:
    n = round(a / b)
    return n >= 1 and abs(a - n * b) <= 1e-9 * max(a, b)


def _read_sim(root: _Table) -> SimSettings:
    t = root.table("sim")
    dt = t.number("physics_dt_s", 0.01, lo=0.0, hi=1.0, lo_open=True, unit="s")
    ctl = t.number("control_rate_hz", 50.0, lo=0.0, hi=1000.0, lo_open=True, unit="Hz")
    log = t.number("log_rate_hz", 10.0, lo=0.0, hi=1000.0, lo_open=True, unit="Hz")
    plant = PlantKind(t.string("plant", "dynamic", choices=[p.value for p in PlantKind]))
    if not _whole_multiple(1.0 / ctl, dt):
        raise t.error("control_rate_hz", f"the control period {1.0 / ctl:g} s is not a whole "
                      f"number of physics steps of {dt:g} s", value=ctl,
                      expected="1/control_rate_hz = n * physics_dt_s, n >= 1")
    if not _whole_multiple(1.0 / log, dt):
        raise t.error("log_rate_hz", f"the log period {1.0 / log:g} s is not a whole "
                      f"number of physics steps of {dt:g} s", value=log,
                      expected="1/log_rate_hz = n * physics_dt_s, n >= 1")
    t.finish()
    return SimSettings(physics_dt_s=dt, control_rate_hz=ctl, log_rate_hz=log, plant=plant)


def _read_path(root: _Table) -> tuple[PathSpec, _paths.Path]:
    t = root.table("path", required=True)
    ptype = PathType(t.string("type", choices=[p.value for p in PathType]))
    p: dict[str, Any] = {}
    context = f" for path type '{ptype.value}'"
    if ptype is PathType.LINE:
        p["start_m"] = t.numbers("start_m", (0.0, 0.0), length=2, unit="m")
        has_end, has_heading = t.has("end_m"), t.has("heading_rad")
        if has_end and has_heading:
            raise t.error("end_m", "give either end_m or heading_rad, not both",
                          value=t.data["end_m"])
        if has_end:
            end = t.numbers("end_m", length=2, unit="m")
            length = math.hypot(end[0] - p["start_m"][0], end[1] - p["start_m"][1])
            if length < 1e-6:
                raise t.error("end_m", "zero-length line: end_m equals start_m", value=list(end),
                              expected="a point other than start_m")
            p["heading_rad"] = math.atan2(end[1] - p["start_m"][1], end[0] - p["start_m"][0])
            p["end_m"] = end
        else:
            p["heading_rad"] = t.number("heading_rad", 0.0, unit="rad")
        p["ubar_m"] = t.number("ubar_m", 1.0, lo=0.0, lo_open=True, unit="m per unit tau")
    elif ptype is PathType.CIRCLE:
        p["center_m"] = t.numbers("center_m", (0.0, 0.0), length=2, unit="m")
        p["radius_m"] = t.number("radius_m", lo=0.0, lo_open=True, unit="m")
        p["phase_rad"] = t.number("phase_rad", 0.0, unit="rad")
        p["direction"] = t.integer("direction", 1)
        if p["direction"] not in (1, -1):
            raise t.error("direction", "out of range", value=p["direction"], expected="1 or -1")
    elif ptype is PathType.SINUSOID:
        p["amplitude_m"] = t.number("amplitude_m", 6.0, unit="m")
        p["omega_rad_per_m"] = t.number("omega_rad_per_m", 0.04 * math.pi, unit="rad/m")
        p["offset_m"] = t.number("offset_m", -6.0, unit="m")
        p["x0_m"] = t.number("x0_m", 0.0, unit="m")
    elif ptype is PathType.POLYNOMIAL:
        p["a"] = t.numbers("a", min_length=1, what="an array of coefficients a_1..a_n")
        p["b"] = t.numbers("b", min_length=1, what="an array of coefficients b_1..b_n")
        p["tau_range"] = t.numbers("tau_range", (0.0, 200.0), length=2)
    elif ptype in (PathType.S_PATH, PathType.PIPELINE):
        table = _paths.S_PATH_TABLE_5_2 if ptype is PathType.S_PATH else _paths.PIPELINE_TABLE_6_2
        p["a"], p["b"] = tuple(table[0]), tuple(table[1])
        p["tau_range"] = t.numbers("tau_range", (0.0, 200.0), length=2)
    elif ptype is PathType.WAYPOINTS:
        pts = t.pairs("points_m", min_length=2, what="an array of [x, y] points in m")
        for i in range(1, len(pts)):
            if math.hypot(pts[i][0] - pts[i - 1][0], pts[i][1] - pts[i - 1][1]) < 1e-6:
                raise t.error(f"points_m[{i}]", f"repeats points_m[{i - 1}]", value=list(pts[i]),
                              expected="consecutive waypoints that differ")
        p["points_m"] = pts
        p["closed"] = t.boolean("closed", False)
    if "tau_range" in p and not p["tau_range"][1] > p["tau_range"][0]:
        raise t.error("tau_range", "empty range", value=list(p["tau_range"]),
                      expected="[lo, hi] with hi > lo")
    t.finish(context=context)
    spec = PathSpec(ptype, p)
    try:
        built = spec.build()
    except (ValueError, TypeError) as exc:
        key = _key_in_message(str(exc), list(p))
        if "waypoints" in str(exc):
            key = "points_m"
        if key is None:  # the shape as a whole (e.g. a polynomial whose tangent vanishes)
            raise t.error(None, f"degenerate path of type '{ptype.value}': {exc}")
        raise t.error(key, f"degenerate path: {exc}", value=_plain(p[key]))
    return spec, built


def _plain(v):
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _key_in_message(msg: str, keys: list[str]) -> str | None:
    """The (longest) key that a ValueError's message names, if any."""
    hits = [k for k in keys if re.search(rf"(?<![\w.]){re.escape(k)}(?![\w])", msg)]
    return max(hits, key=len) if hits else None


def _read_world(root: _Table) -> WorldSettings:
    t = root.table("world")
    current = t.numbers("current_m_s", (0.0, 0.0), length=2, unit="m/s, [north, east]")
    th = t.table("thrusters")
    thrusters = ThrusterSettings(
        enabled=th.boolean("enabled", False),
        time_constant_s=th.number("time_constant_s", 0.0, lo=0.0, unit="s"),
        tunnel=th.boolean("tunnel", True),
        tunnel_u_half_m_s=th.number("tunnel_u_half_m_s", 0.5, lo=0.0, lo_open=True, unit="m/s"),
    )
    th.finish()
    t.finish()
    return WorldSettings(current_m_s=current, thrusters=thrusters)


def _read_report(root: _Table) -> ReportSettings:
    t = root.table("report")
    rep = ReportSettings(
        converge_position_m=t.number("converge_position_m", 0.25, lo=0.0, lo_open=True, unit="m"),
        converge_heading_rad=t.number("converge_heading_rad", 0.1, lo=0.0, lo_open=True,
                                      unit="rad"),
    )
    t.finish()
    return rep


# --- vehicles ------------------------------------------------------------------------
#: Keys a [[vehicle]] table may set on top of the [defaults] keys.
_VEHICLE_ONLY = ("id", "name", "start", "tau0")
#: Keys of [defaults] (each may be overridden per vehicle).
_DEFAULT_KEYS = ("model", "controller", "actuation", "gains", "options", "reference",
                 "model_overrides", "mismatch")
#: Controller-class fields that are not "options".
_NOT_OPTIONS = ("model", "gains", "actuation")
_MODEL_FIELDS_EXCLUDED = ("name", "notes")


class _Layered:
    """Looks a key up in the vehicle's table first, then in [defaults]."""

    def __init__(self, veh: _Table, dflt: _Table) -> None:
        self.veh, self.dflt = veh, dflt

    def source(self, name: str) -> _Table | None:
        if self.veh.has(name):
            return self.veh
        if self.dflt.has(name):
            return self.dflt
        return None


def _model_fields(model) -> list[str]:
    return [f.name for f in dataclasses.fields(model) if f.name not in _MODEL_FIELDS_EXCLUDED]


def _read_model_overrides(tab: _Table, model):
    fields = _model_fields(model)
    changes = {}
    for k in tab.data:
        if k not in fields:
            continue
        changes[k] = tab.number(k, unit="SI")
    tab.finish(known_elsewhere=tuple(fields), context=f" for model {model.name!r}")
    if not changes:
        return model
    try:
        return dataclasses.replace(model, **changes)
    except (ValueError, TypeError) as exc:
        key = _key_in_message(str(exc), list(changes)) or next(iter(changes))
        raise tab.error(key, str(exc), value=changes[key]) from None


def _read_mismatch(tab: _Table, model) -> dict[str, float]:
    """Scale factors (> 0) by model field name."""
    fields = _model_fields(model)
    factors = {}
    for k in tab.data:
        if k in fields:
            factors[k] = tab.number(k, lo=0.0, lo_open=True, unit="scale factor")
    tab.finish(known_elsewhere=tuple(fields), context=f" for model {model.name!r}")
    return factors


def _apply_mismatch(model, factors: Mapping[str, float]):
    """The truth model: ``model`` with each named field multiplied by its factor."""
    if not factors:
        return model
    changes = {k: getattr(model, k) * f for k, f in factors.items()}
    return dataclasses.replace(model, name=f"{model.name} (mismatched)", **changes)


def _enum_from(value: Any, enum_cls: type[enum.Enum]):
    if isinstance(value, enum_cls):
        return value
    if isinstance(value, str):
        norm = value.strip().lower().replace("_", "-")
        for member in enum_cls:
            names = {member.name.lower().replace("_", "-")}
            if isinstance(member.value, str):
                names.add(member.value.lower().replace("_", "-"))
            if norm in names:
                return member
    raise ValueError


def _enum_choices(enum_cls) -> str:
    return ", ".join(f'"{m.value}"' if isinstance(m.value, str) else f'"{m.name.lower()}"'
                     for m in enum_cls)


def _gain_types(gains_cls: type) -> dict[str, Any]:
    try:
        return typing.get_type_hints(gains_cls)
    except Exception:  # noqa: BLE001 - unresolvable annotations: fall back to defaults
        return {}


def _convert_gain(tab: _Table, key: str, value: Any, hint: Any, default: Any) -> Any:
    """Convert a TOML value to a gains field's type (Enum from string, float from int)."""
    target = hint
    origin = typing.get_origin(hint)
    if origin is typing.Union or origin is types.UnionType:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        target = args[0] if len(args) == 1 else None
    if target is None and default is not dataclasses.MISSING:
        target = type(default)
    if isinstance(target, type) and issubclass(target, enum.Enum):
        try:
            return _enum_from(value, target)
        except ValueError:
            raise tab.error(key, "unknown value", value=value,
                            expected="one of " + _enum_choices(target)) from None
    if target is bool:
        if not isinstance(value, bool):
            raise tab.error(key, f"wrong type ({_typename(value)})", value=value,
                            expected="true or false")
        return value
    if target is float:
        # +-inf is allowed (a gains class may use it to disable a limit); nan never is
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise tab.error(key, f"wrong type ({_typename(value)})", value=value,
                            expected="a number")
        if math.isnan(value):
            raise tab.error(key, "not a number", value=value, expected="a number")
        return float(value)
    if target is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise tab.error(key, f"wrong type ({_typename(value)})", value=value,
                            expected="an integer")
        return value
    if isinstance(value, list):
        return tuple(tuple(v) if isinstance(v, list) else v for v in value)
    if isinstance(value, (int, float)) and not isinstance(value, bool) and not math.isfinite(value):
        raise tab.error(key, "not finite", value=value, expected="a finite number")
    return value


def _read_gains(layers: list[tuple[_Table, bool]], kind: ControllerKind, warnings: list[str],
                where: str, inject: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Merge gains tables (later layers win) and check them against the law's gains class.

    ``layers`` holds ``(table, applies)``; a defaults table that does not apply (the
    vehicle runs another controller than [defaults]) is skipped entirely.
    ``inject`` holds options given outside the gains table (``actuation``) that the
    gains class carries as fields; they may not be given inside it as well.
    """
    info = LAWS[kind]
    classes = _law_classes(kind)
    merged: dict[str, Any] = dict(info.gains_defaults)
    origin: dict[str, _Table] = {}
    for tab, applies in layers:
        if not applies:
            continue
        for k, v in tab.data.items():
            if k == "actuation":
                tab.has(k)
                raise tab.error(k, "actuation is not a gain", value=v,
                                expected=f"actuation = {_show(v)} beside controller = ...")
            if k in info.gains_fixed and v != info.gains_fixed[k]:
                tab.has(k)
                raise tab.error(k, f"controller '{kind.value}' fixes this gain", value=v,
                                expected=f"{info.gains_fixed[k]!r} (or no key)")
            merged[k] = v
            origin[k] = tab
    if inject:
        merged.update(inject)
    if classes is None:
        warnings.append(f"{where}: gains of controller '{kind.value}' not checked: "
                        f"{info.module}.{info.gains_cls} is not installed")
        for k, v in merged.items():
            if isinstance(v, list):
                merged[k] = tuple(v)
        return merged
    _, gains_cls = classes
    fields = _init_fields(gains_cls)
    hints = _gain_types(gains_cls)
    out: dict[str, Any] = {}
    for k, v in merged.items():
        tab = origin.get(k)
        if k not in fields:
            if tab is None:  # pragma: no cover - registry bug
                raise RuntimeError(f"LAWS[{kind}] default gain {k!r} not in {gains_cls.__name__}")
            tab.has(k)
            close = difflib.get_close_matches(k, list(fields), n=1, cutoff=0.6)
            raise tab.error(k, f"unknown gain for controller '{kind.value}'",
                            expected="one of " + ", ".join(f for f in fields
                                                            if f != "actuation"),
                            hint=f"did you mean '{close[0]}'?" if close else "")
        f = fields[k]
        default = f.default if f.default is not dataclasses.MISSING else dataclasses.MISSING
        if tab is None:
            out[k] = v
        else:
            out[k] = _convert_gain(tab, k, v, hints.get(k, f.type if isinstance(f.type, type)
                                                           else None), default)
    try:
        gains_cls(**out)
    except (ValueError, TypeError) as exc:
        key = _key_in_message(str(exc), list(out))
        tab = origin.get(key) if key else None
        if tab is None:
            tab = next((t for t, a in reversed(layers) if a and t.data), layers[-1][0])
        if key:
            raise tab.error(key, str(exc), value=_plain(merged[key])) from None
        raise tab.error(None, f"gains refused by {gains_cls.__name__}: {exc}") from None
    return out


def _read_options(layers: list[tuple[_Table, bool]], kind: ControllerKind, warnings: list[str],
                  where: str) -> dict[str, Any]:
    """Controller options (fields of the controller class beyond model, gains and
    actuation), merged like the gains."""
    merged: dict[str, tuple[Any, _Table]] = {}
    for tab, applies in layers:
        if applies:
            for k, v in tab.data.items():
                merged[k] = (v, tab)
    if not merged:
        return {}
    classes = _law_classes(kind)
    if classes is None:
        warnings.append(f"{where}: options of controller '{kind.value}' not checked: "
                        f"{LAWS[kind].module}.{LAWS[kind].cls} is not installed")
        return {k: v for k, (v, _) in merged.items()}
    cls = classes[0]
    fields = {k: f for k, f in _init_fields(cls).items() if k not in _NOT_OPTIONS}
    hints = _gain_types(cls)
    out = {}
    for k, (v, tab) in merged.items():
        tab.has(k)
        if k not in fields:
            close = difflib.get_close_matches(k, list(fields), n=1, cutoff=0.6)
            raise tab.error(k, f"unknown option for controller '{kind.value}'",
                            expected=("one of " + ", ".join(fields)) if fields
                            else "no options (this controller has none)",
                            hint=f"did you mean '{close[0]}'?" if close else "")
        f = fields[k]
        out[k] = _convert_gain(tab, k, v, hints.get(k), f.default)
    return out


def _actuation_injection(kind: ControllerKind, actuation: Actuation, src: _Table,
                         warnings: list[str], where: str) -> dict[str, Any]:
    """Where the law takes its actuation option: a gains field (returned for injection),
    a controller field (passed by :meth:`VehicleSpec.build_controller`), or nowhere (then
    only UNDER is possible)."""
    if LAWS[kind].vehicle is not VehicleKind.AUV:
        return {}
    classes = _law_classes(kind)
    if classes is None:
        return {"actuation": actuation}
    cls, gains_cls = classes
    if "actuation" in _init_fields(gains_cls):
        return {"actuation": actuation}
    if "actuation" in _init_fields(cls):
        return {}
    if actuation is not Actuation.UNDER:
        raise src.error("actuation", f"controller '{kind.value}' has no actuation option",
                        value=actuation.value, expected='"under" (or no key)')
    return {}


def _read_reference(vref: _Table, dref: _Table) -> tuple[ReferenceSpec, float]:
    """Reference keys merge one by one (vehicle over defaults); speed_m_s and
    speed_profile are one choice: a vehicle giving either replaces the defaults' choice."""
    for tab in (vref, dref):
        if tab.has("speed_m_s") and tab.has("speed_profile"):
            raise tab.error("speed_profile", "give either speed_m_s or speed_profile, not both",
                            value=tab.data["speed_profile"])
    speed_tab = vref if (vref.has("speed_m_s") or vref.has("speed_profile")) else dref
    if speed_tab.has("speed_profile"):
        pts = speed_tab.pairs("speed_profile", what="an array of [t_s, speed_m_s] points")
        for i in range(1, len(pts)):
            if not pts[i][0] > pts[i - 1][0]:
                raise speed_tab.error(f"speed_profile[{i}]", "times do not increase",
                                      value=list(pts[i]),
                                      expected=f"t > {pts[i - 1][0]:g} s (strictly increasing)")
        if pts[0][0] < 0:
            raise speed_tab.error("speed_profile[0]", "negative time", value=list(pts[0]),
                                  expected="t >= 0 s")
        speed = SpeedProfile(pts)
    else:
        speed = SpeedProfile.constant(speed_tab.number("speed_m_s", 1.0, unit="m/s"))
    vals = {}
    for name, default, unit in (("tau_dot", 1.0, "path parameter per s"),
                                ("tau0", 0.0, "path parameter")):
        tab = vref if vref.has(name) else dref
        dref.has(name)
        vals[name] = tab.number(name, default, unit=unit)
    for tab in (vref, dref):
        tab.has("speed_m_s"), tab.has("speed_profile")
        tab.finish()
    return ReferenceSpec(speed=speed, schedule=Schedule(tau0=vals["tau0"],
                                                         tau_dot=vals["tau_dot"])), vals["tau0"]


def _read_vehicle(file: str, index: int, data: Any, dflt: _Table,
                  warnings: list[str]) -> VehicleSpec:
    prefix = f"vehicle[{index}]"
    if not isinstance(data, dict):  # pragma: no cover - TOML arrays of tables are tables
        raise MissionError(file, prefix, "not a table", value=data, expected="a [[vehicle]] table")
    veh = _Table(file, data, prefix)
    vid = veh.integer("id", lo=1, hi=MAX_VEHICLE_ID)
    veh.note = f"vehicle id {vid}"
    name = veh.string("name", f"v{vid}")
    lay = _Layered(veh, dflt)

    # model and controller
    src = lay.source("model")
    if src is None:
        raise veh.error("model", "missing required key (set it here or in [defaults])",
                        expected="one of " + ", ".join(f'"{m}"' for m in sorted(PRESETS)))
    model_name = src.string("model", choices=sorted(PRESETS))
    model_from_defaults = src is not veh
    src = lay.source("controller")
    kind_choices = [c.value for c in ControllerKind]
    if src is None:
        raise veh.error("controller", "missing required key (set it here or in [defaults])",
                        expected="one of " + ", ".join(f'"{c}"' for c in kind_choices))
    ctrl_name = src.string("controller", choices=kind_choices)
    kind = ControllerKind(ctrl_name)
    ctrl_from_defaults = src is not veh
    ctrl_src = src
    info = LAWS[kind]

    base = PRESETS[model_name]
    if base.kind is not info.vehicle:
        raise ctrl_src.error("controller", f"controller '{kind.value}' is designed for "
                             f"{info.vehicle.value} models, but the model is '{model_name}' "
                             f"({base.kind.value})", value=ctrl_name,
                             expected=f"a {base.kind.value} controller: " + ", ".join(
                                 c.value for c, i in LAWS.items() if i.vehicle is base.kind))

    # model overrides and mismatch: [defaults] applies when the vehicle keeps its model
    model, model_key = base, (veh if not model_from_defaults else dflt).key("model")
    for tab, applies in ((dflt.table("model_overrides"), model_from_defaults),
                         (veh.table("model_overrides"), True)):
        if applies and tab.data:
            model = _read_model_overrides(tab, model)
            model_key = tab.prefix
    factors: dict[str, float] = {}
    for tab, applies in ((dflt.table("mismatch"), model_from_defaults),
                         (veh.table("mismatch"), True)):
        if applies and tab.data:
            factors.update(_read_mismatch(tab, model))  # the vehicle's factor wins
    plant = _apply_mismatch(model, factors)

    if info.vehicle is VehicleKind.AUV and not model.m_u < model.m_v:
        raise MissionError(
            file, model_key,
            f"controller '{kind.value}' needs a stern-dominant model (m_u/m_v < 1, "
            f"eqs. 5.21-5.27), but vehicle id {vid}'s model '{model_name}' has "
            f"m_u = {model.m_u:g} kg >= m_v = {model.m_v:g} kg "
            f"(m_u/m_v = {model.m_u / model.m_v:.4f})",
            expected="m - X_udot < m - Y_vdot")

    # actuation (AUV laws only)
    src = lay.source("actuation")
    act_choices = [a.value for a in Actuation]
    actuation = Actuation(src.string("actuation", choices=act_choices)) if src else Actuation.UNDER
    if info.vehicle is VehicleKind.UNICYCLE and actuation is not Actuation.UNDER:
        # refused where it was meant for this vehicle: its own table, or [defaults] when
        # [defaults] itself names a unicycle law; an AUV fleet's default is just not inherited
        dflt_kind = dflt.data.get("controller")
        dflt_for_unicycles = isinstance(dflt_kind, str) and dflt_kind.strip().lower() in {
            c.value for c, i in LAWS.items() if i.vehicle is VehicleKind.UNICYCLE}
        if src is veh or dflt_for_unicycles:
            raise src.error("actuation", f"controller '{kind.value}' has no sway force",
                            value=actuation.value, expected='"under" (or no key)')
        actuation = Actuation.UNDER

    # gains: [defaults.gains] applies when the vehicle keeps the default controller
    warn_where = f"{prefix} (id {vid})"
    inject = _actuation_injection(kind, actuation, src or dflt, warnings, warn_where)
    gains = _read_gains([(dflt.table("gains"), ctrl_from_defaults), (veh.table("gains"), True)],
                        kind, warnings, warn_where, inject)

    options = _read_options([(dflt.table("options"), ctrl_from_defaults),
                             (veh.table("options"), True)], kind, warnings, warn_where)

    # reference and start
    reference, _ = _read_reference(veh.table("reference"), dflt.table("reference"))
    st = veh.table("start", required=True)
    start = VehicleState(
        x=st.number("x", unit="m"), y=st.number("y", unit="m"),
        psi=st.number("psi", 0.0, unit="rad"), u=st.number("u", 0.0, unit="m/s"),
        v=st.number("v", 0.0, unit="m/s"), r=st.number("r", 0.0, unit="rad/s"),
    )
    st.finish()
    if model.kind is VehicleKind.UNICYCLE and start.v != 0.0:
        raise st.error("v", "a unicycle has no sway velocity", value=start.v, expected="0")
    tau0 = veh.number("tau0", None, unit="path parameter")

    veh.has("formation_offset")     # read by _read_coordination
    veh.finish(known_elsewhere=_DEFAULT_KEYS)
    return VehicleSpec(id=vid, index=index, name=name, start=start, tau0=tau0,
                       model_name=model_name, model=model, plant_model=plant, controller=kind,
                       mode=info.mode, actuation=actuation, gains=gains, reference=reference,
                       options=options, mismatch=dict(sorted(factors.items())))


def _check_defaults(dflt: _Table, warnings: list[str]) -> None:
    """Check [defaults] on its own, so that a typo there is found even when every vehicle
    overrides the key it belongs to."""
    model = None
    if dflt.has("model"):
        model = PRESETS[dflt.string("model", choices=sorted(PRESETS))]
        _read_model_overrides(dflt.table("model_overrides"), model)
        _read_mismatch(dflt.table("mismatch"), model)
    if dflt.has("controller"):
        kind = ControllerKind(dflt.string("controller",
                                          choices=[c.value for c in ControllerKind]))
        if model is not None and model.kind is not LAWS[kind].vehicle:
            raise dflt.error("controller", f"controller '{kind.value}' is designed for "
                             f"{LAWS[kind].vehicle.value} models, but the default model is "
                             f"'{dflt.data['model']}' ({model.kind.value})",
                             value=kind.value, expected=f"a {model.kind.value} controller")
        _read_gains([(dflt.table("gains"), True)], kind, warnings, "defaults")
        _read_options([(dflt.table("options"), True)], kind, warnings, "defaults")
    else:
        for name in ("gains", "options"):
            if dflt.table(name).data:
                raise dflt.error(name, f"{name} need a controller to belong to",
                                 expected="controller = ... in [defaults]")
    if dflt.has("actuation"):
        dflt.string("actuation", choices=[a.value for a in Actuation])
    ref = dflt.table("reference")
    _read_reference(_Table(dflt.file, {}, "vehicle[?].reference"), ref)


# --------------------------------------------------------------------------------------
# Coordination: [formation], [graph], [channel]
# --------------------------------------------------------------------------------------
#: Controllers each family of coordination law can drive.
_PF_CONTROLLERS = (ControllerKind.UNICYCLE_PF, ControllerKind.AUV_PF)
_PT_CONTROLLERS = (ControllerKind.UNICYCLE_PT, ControllerKind.AUV_PT)
_PATTERNS = ("baseline", "in-line", "triangle", "circle")


def _read_pattern(tab: _Table, ids: list[int], default: str | None = None) -> tuple[str, dict]:
    """A named pattern and its offsets per id (autopilot.formation)."""

    pattern = tab.string("pattern", default, choices=list(_PATTERNS))
    if pattern is None:
        return "", {}
    if pattern == "baseline":
        for k in ("spacing_m", "l0_m", "radius_m"):
            tab.has(k)
        return pattern, {v: F.Offset() for v in ids}
    if pattern in ("in-line", "triangle"):
        d = tab.number("spacing_m", unit="m, lateral spacing")
        tab.has("radius_m")
        if pattern == "in-line":
            tab.has("l0_m")
            return pattern, F.in_line(ids, d)
        l0 = tab.number("l0_m", unit="m, along-track distance of each rank behind the front")
        return pattern, F.triangle(ids, d, l0)
    r = tab.number("radius_m", lo=0.0, lo_open=True, unit="m")
    tab.has("spacing_m"), tab.has("l0_m")
    return pattern, F.circle(ids, r)


def _read_offset(tab: _Table):

    waves = {}
    for name in ("along_waves", "lateral_waves"):
        raw = tab.raw(name, [], "an array of [amplitude_m, omega, phase_rad] triples")
        if not isinstance(raw, list):
            raise tab.error(name, f"wrong type ({_typename(raw)})", value=raw,
                            expected="an array of [amplitude_m, omega, phase_rad] triples")
        out = []
        for i, w in enumerate(raw):
            if (not isinstance(w, list) or len(w) not in (2, 3)
                    or any(isinstance(c, bool) or not isinstance(c, (int, float))
                           or not math.isfinite(c) for c in w)):
                raise tab.error(f"{name}[{i}]", "not a wave", value=w,
                                expected="[amplitude_m, omega (rad per unit tau), phase_rad]")
            out.append(F.Wave(float(w[0]), float(w[1]), float(w[2]) if len(w) > 2 else 0.0))
        waves[name] = tuple(out)
    off = F.Offset(tab.number("along_m", 0.0, unit="m"), tab.number("lateral_m", 0.0, unit="m"),
                   waves["along_waves"], waves["lateral_waves"])
    tab.finish()
    return off


def _read_schedule(tab: _Table, name: str, width: int, unit: str):
    """``[[t_s, v...], ...]`` with strictly increasing times."""
    raw = tab.raw(name, None)
    if raw is None:
        return None
    what = f"an array of [t_s, {unit}] points" if width == 2 else \
        f"an array of [t_s, value] or [t_s, along, lateral] points ({unit})"
    if not isinstance(raw, list) or not raw:
        raise tab.error(name, "wrong type" if not isinstance(raw, list) else "empty",
                        value=raw, expected=what)
    pts = []
    for i, p in enumerate(raw):
        ok_len = (len(p) == 2) if width == 2 else (len(p) in (2, 3)) if isinstance(p, list) else False
        if (not isinstance(p, list) or not ok_len
                or any(isinstance(c, bool) or not isinstance(c, (int, float))
                       or not math.isfinite(c) for c in p)):
            raise tab.error(f"{name}[{i}]", "not a point", value=p, expected=what)
        if i and not p[0] > pts[-1][0]:
            raise tab.error(f"{name}[{i}]", "times do not increase", value=p,
                            expected=f"t > {pts[-1][0]:g} s (strictly increasing)")
        pts.append(tuple(float(c) for c in p))
    return pts


def _read_coordination(root: _Table, raw_vehicles: list, vehicles: list[VehicleSpec],
                       path: _paths.Path, sim: SimSettings, info: MissionInfo):
    file = root.file
    ids = [v.id for v in vehicles]
    ft = root.table("formation")
    law = CoordinationKind(ft.string("law", choices=[c.value for c in CoordinationKind]))

    # --- the law fits the controllers ---------------------------------------------------
    family = _PF_CONTROLLERS if law.is_pf else _PT_CONTROLLERS
    for v in vehicles:
        if v.controller not in family:
            raise ft.error("law", f"coordination law '{law.value}' drives "
                           f"{'path-following' if law.is_pf else 'path-tracking'} laws, but "
                           f"vehicle id {v.id} runs '{v.controller.value}'", value=law.value,
                           expected="vehicles with controller " + " or ".join(
                               f'"{c.value}"' for c in family))
        tl = v.gains.get("tau_law")
        if (law in (CoordinationKind.FRP_PT, CoordinationKind.INDIVIDUAL_PT)
                and tl is not None and getattr(tl, "value", tl) != "static"):
            raise ft.error("law", f"coordination law '{law.value}' (6.34/6.39) drives the "
                           f"static target update, but vehicle id {v.id} has tau_law = "
                           f"{getattr(tl, 'value', tl)!r}", value=law.value,
                           expected='tau_law = "static" (or no key)')

    # --- gains -------------------------------------------------------------------------
    gcls = LAW_GAINS[law]
    gt = ft.table("gains")
    fields = _init_fields(gcls)
    gains: dict[str, Any] = {}
    for k, v in gt.data.items():
        gt.has(k)
        if k not in fields:
            close = difflib.get_close_matches(k, list(fields), n=1, cutoff=0.6)
            raise gt.error(k, f"unknown gain for coordination law '{law.value}'",
                           expected="one of " + ", ".join(fields),
                           hint=f"did you mean '{close[0]}'?" if close else "")
        gains[k] = _convert_gain(gt, k, v, _gain_types(gcls).get(k), fields[k].default)
    try:
        gcls(**gains)
    except (ValueError, TypeError) as exc:
        key = _key_in_message(str(exc), list(gains))
        if key:
            raise gt.error(key, str(exc), value=_plain(gains[key])) from None
        raise gt.error(None, f"gains refused by {gcls.__name__}: {exc}") from None

    # --- leader -----------------------------------------------------------------------
    leader = None
    if law is CoordinationKind.LEADER_FOLLOWER_PF:
        leader = ft.integer("leader", ids[0], lo=1, hi=MAX_VEHICLE_ID)
        if leader not in ids:
            raise ft.error("leader", "no such vehicle", value=leader,
                           expected="one of the vehicle ids " + ", ".join(map(str, ids)))
    else:
        if ft.has("leader"):
            raise ft.error("leader", f"only leader-follower coordination has a leader",
                           value=ft.data["leader"], expected="no leader key for "
                           f"'{law.value}'")
    tau0 = ft.number("tau0", 0.0, unit="path parameter of the formation reference point")
    transient = ft.number("transient_s", 0.0, lo=0.0, unit="s")

    # --- offsets ----------------------------------------------------------------------
    _, offsets = _read_pattern(ft, ids, default="baseline")
    for i, raw in enumerate(raw_vehicles):
        if "formation_offset" in raw:
            vt = _Table(file, raw, f"vehicle[{i}]", note=f"vehicle id {vehicles[i].id}")
            offsets[vehicles[i].id] = _read_offset(vt.table("formation_offset"))
    changes = []
    raw_changes = ft.raw("change", [], "an array of [[formation.change]] tables")
    if not isinstance(raw_changes, list):
        raise ft.error("change", f"wrong type ({_typename(raw_changes)})", value=raw_changes,
                       expected="[[formation.change]] tables")
    for i, rc in enumerate(raw_changes):
        ct = _Table(file, rc if isinstance(rc, dict) else {}, f"formation.change[{i}]")
        if not isinstance(rc, dict):
            raise ft.error(f"change[{i}]", "not a table", value=rc,
                           expected="a [[formation.change]] table")
        t0 = ct.number("t_s", lo=0.0, unit="s")
        dur = ct.number("duration_s", 0.0, lo=0.0, unit="s")
        name, offs = _read_pattern(ct, ids, default=None)
        if not offs:
            raise ct.error("pattern", "missing required key",
                           expected="one of " + ", ".join(f'"{p}"' for p in _PATTERNS))
        ct.finish()
        if changes and t0 < changes[-1].t_end_s:
            raise ct.error("t_s", f"starts before formation.change[{i - 1}] ends at "
                           f"{changes[-1].t_end_s:g} s", value=t0,
                           expected=f"t_s >= {changes[-1].t_end_s:g} s")
        changes.append(F.PatternChange(t0, dur, offs, name))
    scale = _read_schedule(ft, "scale", 3, "scale factors > 0")
    rot = _read_schedule(ft, "rotation_rad", 2, "rad")
    sa = sl = F.Piecewise.constant(1.0)
    if scale is not None:
        for i, p in enumerate(scale):
            if any(c <= 0.0 for c in p[1:]):
                raise ft.error(f"scale[{i}]", "not a positive factor", value=list(p),
                               expected="scale factors > 0")
        sa = F.Piecewise(tuple((p[0], p[1]) for p in scale))
        sl = F.Piecewise(tuple((p[0], p[-1]) for p in scale))
    rotation = F.Piecewise(tuple(rot)) if rot is not None else F.Piecewise.constant(0.0)
    ft.finish(known_elsewhere=("change",))
    formation = F.Formation(path, offsets, tuple(changes), sa, sl, rotation)
    lo, hi = path.tau_min, path.tau_max
    if not (math.isfinite(lo) and math.isfinite(hi)):
        lo, hi = (lo if math.isfinite(lo) else tau0 - 50.0), (hi if math.isfinite(hi) else tau0 + 500.0)
    times = [0.0] + [p[0] for p in (scale or [])] + [p[0] for p in (rot or [])]
    try:
        formation.check_regular(lo, hi, times)
    except ValueError as exc:
        raise ft.error(None, f"a vehicle's formation path is not regular: {exc}; reduce the "
                       "offsets below the baseline's radius of curvature") from None

    # --- graph --------------------------------------------------------------------------
    gtab = root.table("graph")
    given = [k for k in ("topology", "edges", "laplacian") if gtab.has(k)]
    if len(given) > 1:
        raise gtab.error(given[1], f"give one of topology, edges or laplacian, not {given}",
                         value=gtab.data[given[1]])
    gtab.has("hub")
    try:
        if not given:
            if law is CoordinationKind.LEADER_FOLLOWER_PF:
                graph = Graph.from_topology(Topology.STAR, ids, hub=leader)
            elif law.needs_complete_graph:
                graph = Graph.from_topology(Topology.ALL, ids)
            else:
                raise root.error("graph", "missing required table for decentralized "
                                 f"coordination '{law.value}'",
                                 expected='[graph] with topology = "line"|"ring"|"star"|"all", '
                                          "edges = [[i, j], ...] or laplacian = [[...], ...]")
        elif given[0] == "topology":
            topo = Topology(gtab.string("topology", choices=[t.value for t in Topology]))
            hub = gtab.integer("hub", None, lo=1, hi=MAX_VEHICLE_ID) if gtab.has("hub") else None
            if hub is not None and topo is not Topology.STAR:
                raise gtab.error("hub", "only a star has a hub", value=hub,
                                 expected='topology = "star", or no hub')
            if hub is not None and hub not in ids:
                raise gtab.error("hub", "no such vehicle", value=hub,
                                 expected="one of the vehicle ids " + ", ".join(map(str, ids)))
            graph = Graph.from_topology(topo, ids, hub=hub)
        elif given[0] == "edges":
            raw = gtab.raw("edges")
            if not isinstance(raw, list):
                raise gtab.error("edges", f"wrong type ({_typename(raw)})", value=raw,
                                 expected="an array of [i, j] vehicle id pairs")
            graph = Graph(ids, [tuple(e) if isinstance(e, list) else e for e in raw])
        else:
            raw = gtab.raw("laplacian")
            graph = Graph.from_laplacian(ids, raw)
    except MissionError:
        raise
    except GraphError as exc:
        raise gtab.error(given[0] if given else None, str(exc).replace("graph: ", "")) from None
    except (TypeError, ValueError) as exc:
        raise gtab.error(given[0] if given else None, f"not a graph: {exc}") from None
    gtab.finish()
    if law.needs_complete_graph and not graph.is_complete():
        raise gtab.error(given[0] if given else None,
                         f"coordination law '{law.value}' needs every vehicle to hear every "
                         "other (global formation feedback, Assumption 6.2.2)",
                         value=[list(e) for e in graph.edges], expected='topology = "all"')
    if leader is not None:
        missing = [v for v in ids if v != leader and v not in graph.neighbours(leader)]
        if missing:
            raise gtab.error(given[0] if given else None,
                             f"followers {missing} have no link to the leader {leader}",
                             value=[list(e) for e in graph.edges],
                             expected=f"an edge [{leader}, i] for every follower i")

    # --- channel ------------------------------------------------------------------------
    ct = root.table("channel")
    dt = sim.control_dt_s
    period = ct.number("message_period_s", None, lo=0.0, lo_open=True, unit="s") \
        if ct.has("message_period_s") else None
    if period is not None:
        n = round(period / dt)
        if n < 1 or abs(period - n * dt) > 1e-9 * max(period, dt):
            raise ct.error("message_period_s", f"not a whole number of control periods of "
                           f"{dt:g} s", value=period, expected="n * (1/control_rate_hz), n >= 1")
    model = ct.string("loss_model", "bernoulli", choices=["bernoulli", "gilbert-elliott"])
    loss_p = ct.number("loss", 0.0, lo=0.0, hi=1.0, unit="probability")
    if model == "bernoulli":
        ct.has("mean_burst")
        loss = Bernoulli(loss_p) if loss_p > 0.0 else None
    else:
        burst = ct.number("mean_burst", lo=1.0, unit="messages")
        try:
            loss = GilbertElliott.from_mean(loss_p, burst)
        except ValueError as exc:
            raise ct.error("mean_burst", str(exc), value=burst) from None
    try:
        link = LinkConfig(
            loss=loss,
            delay_s=ct.number("delay_s", 0.0, lo=0.0, unit="s"),
            jitter_s=ct.number("jitter_s", 0.0, lo=0.0, unit="s"),
            range_m=ct.number("range_m", math.inf, lo=0.0, lo_open=True, unit="m"),
            rate_bps=ct.number("rate_bps", math.inf, lo=0.0, lo_open=True, unit="bit/s"),
            over_budget=OverBudget(ct.string("over_budget", "drop", choices=["drop", "queue"])),
            max_queue=ct.integer("max_queue", 4, lo=1),
        )
    except ValueError as exc:
        raise ct.error(None, str(exc)) from None
    predict = PredictMode(ct.string("predict", "reference", choices=[p.value for p in PredictMode]))
    if predict is PredictMode.SENDER and law in (CoordinationKind.FRP_PT,
                                                 CoordinationKind.INDIVIDUAL_PT):
        raise ct.error("predict", f"coordination law '{law.value}' sends a formation error, "
                       "not a rate, in the record's aux", value=predict.value,
                       expected='"reference" or "hold"')
    outages = ct.pairs("outage_s", (), min_length=1,
                       what="an array of [t_start_s, t_end_s] windows")
    for i, (a, b) in enumerate(outages):
        if not (0.0 <= a < b):
            raise ct.error(f"outage_s[{i}]", "not a time window", value=[a, b],
                           expected="[t_start_s, t_end_s] with 0 <= t_start_s < t_end_s")
    channel = ChannelSpec(link=link, message_period_s=period,
                          stagger=ct.boolean("stagger", True),
                          silence_s=ct.number("silence_s", 10.0, lo=0.0, lo_open=True, unit="s"),
                          predict=predict, outages=tuple(outages))
    ct.finish()
    return CoordinationSpec(law=law, gains=gains, graph=graph, formation=formation,
                            channel=channel, leader=leader, tau0=tau0, transient_s=transient)


# --------------------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------------------
def parse_mission(data: Mapping[str, Any], file: str = "<string>") -> Mission:
    """Validate an already-parsed TOML document (a dict) into a :class:`Mission`."""
    root = _Table(file, data, "")
    if not root.has("formation"):
        for name in ("graph", "channel"):
            if root.has(name):
                raise MissionError(file, name, "a communication table without [formation] "
                                   "would have no effect",
                                   expected="a [formation] table (coordination law and "
                                            "pattern), or no such table")
    info = _read_mission(root)
    sim = _read_sim(root)
    path_spec, path = _read_path(root)
    world = _read_world(root)
    report = _read_report(root)
    dflt = root.table("defaults")
    for k in _DEFAULT_KEYS:
        dflt.has(k)
    warnings: list[str] = []
    _check_defaults(dflt, warnings)
    raw_vehicles = root.raw("vehicle", expected="one or more [[vehicle]] tables")
    if not isinstance(raw_vehicles, list) or not raw_vehicles:
        raise root.error("vehicle", "wrong type" if not isinstance(raw_vehicles, list)
                         else "empty", value=raw_vehicles,
                         expected="one or more [[vehicle]] tables")
    vehicles: list[VehicleSpec] = []
    seen: dict[int, int] = {}
    for i, raw in enumerate(raw_vehicles):
        if not isinstance(raw, dict):
            raise root.error(f"vehicle[{i}]", "not a table", value=raw,
                             expected="a [[vehicle]] table")
        vid = raw.get("id")
        if isinstance(vid, int) and not isinstance(vid, bool) and vid in seen:
            raise MissionError(file, f"vehicle[{i}].id", f"duplicate vehicle id (also "
                               f"vehicle[{seen[vid]}].id)", value=vid,
                               expected="ids unique across [[vehicle]] tables")
        v = _read_vehicle(file, i, raw, dflt, warnings)
        seen[v.id] = i
        vehicles.append(v)
    dflt.finish()
    coordination = None
    if root.has("formation"):
        coordination = _read_coordination(root, raw_vehicles, vehicles, path, sim, info)
    else:
        for i, raw in enumerate(raw_vehicles):
            if "formation_offset" in raw:
                raise MissionError(file, f"vehicle[{i}].formation_offset",
                                   "a formation offset without [formation]",
                                   value=raw["formation_offset"],
                                   expected="a [formation] table, or no formation_offset")
    root.finish(known_elsewhere=RESERVED_TABLES)
    # warn once per law, not per vehicle
    uniq = list(dict.fromkeys(w.split(": ", 1)[1] for w in warnings))
    return Mission(file=file, info=info, sim=sim, path_spec=path_spec, path=path, world=world,
                   report=report, vehicles=tuple(vehicles), warnings=tuple(uniq),
                   coordination=coordination)


def load_mission(path: str | FsPath) -> Mission:
    """Read and validate a mission file.

    Parameters
    ----------
    path : str or pathlib.Path
        The TOML file.

    Raises
    ------
    MissionError
        If the file cannot be read, is not TOML, or does not describe a valid mission;
        the message names the file, the key, the value and what was expected.
    """
    file = str(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise MissionError(file, None, "no such file") from None
    except IsADirectoryError:
        raise MissionError(file, None, "is a directory, not a mission file") from None
    except OSError as exc:
        raise MissionError(file, None, f"cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(file, None, f"not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise MissionError(file, None, f"not UTF-8 text: {exc}") from None
    return parse_mission(data, file)
