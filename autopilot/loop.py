"""The onboard control loop: modes, the task, and one control period.

The loop is what a vehicle's flight computer runs at its control rate (default 50 Hz):
take a measured state and the mission time, pick the law of the current mode, run it
(with its explicit memory), apply the speed and yaw-rate limits the laws carry, hand the
generalized force to the thruster allocation, and return the thruster commands. It keeps
no hidden state: :func:`loop_step` maps ``(task, measurement, t, LoopState)`` to
``(LoopOutput, LoopState)``.

Modes (:class:`Mode`):

- ``IDLE``: thrusters off (disarmed behaviour).
- ``HOLD``: stop and keep heading: surge braked to zero and the heading held with a PD law
  on yaw (an underactuated AUV cannot hold position without a current model; this is the
  "hold" of ArduSub's depth-hold without a position fix, in the plane).
- ``TRAJECTORY_TRACKING``, ``PATH_FOLLOWING``, ``PATH_TRACKING``: the thesis's laws; the
  task says which controller runs in each (for AUVs trajectory tracking is the path
  tracking law with ``k_v = 0``, its limit case 4.44 / 5.53).
- ``COORDINATED``: a fleet member's mode: the coordination law on board gives the
  reference of the vehicle's own PF/PT law (``task.coordination``,
  :mod:`autopilot.coordinated`). The onboard vehicle (:class:`autopilot.vehicle.Vehicle`)
  runs it, since it also needs the records heard from the neighbours; :func:`loop_step`
  runs the other modes.
- ``ABORT``: thrust off (the vehicle surfaces).
- ``SURFACE``: thrust off (the positively buoyant vehicle rises; in the plane it coasts
  to rest): the guard's other safe mode (:mod:`autopilot.guard`), entered like HOLD when a
  law's output trips the guard, never by the failsafes' ABORT.

Entering a path mode re-initializes that law's memory from the current state (its
virtual target starts where the controller's ``init_memory`` puts it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any, Callable, Mapping

from .types import ControlOutput, Reference, VehicleState

__all__ = [
    "Mode",
    "SpeedProfile",
    "Schedule",
    "Task",
    "HoldGains",
    "LoopState",
    "LoopOutput",
    "loop_step",
    "PATH_MODES",
]


class Mode(Enum):
    """Autopilot modes; the values are the MAVLink custom mode numbers (docs/mavlink.md).

    The vehicle reports MAV_AUTOPILOT_ARDUPILOTMEGA and MAV_TYPE_SUBMARINE, so ground
    stations name ``custom_mode`` with ArduSub's table: the modes that have an ArduSub
    counterpart use its number (IDLE = MANUAL 19, HOLD = POSHOLD 16, PATH_FOLLOWING =
    AUTO 3, PATH_TRACKING = GUIDED 4, ABORT = SURFACE 9); the three that have none use
    numbers ArduSub does not (30, 31, and 32 for the guard's safe mode SURFACE, whose
    ArduSub namesake 9 is ABORT's).
    """

    IDLE = 19
    HOLD = 16
    TRAJECTORY_TRACKING = 30
    PATH_FOLLOWING = 3
    PATH_TRACKING = 4
    COORDINATED = 31
    ABORT = 9
    SURFACE = 32


PATH_MODES = frozenset({Mode.TRAJECTORY_TRACKING, Mode.PATH_FOLLOWING, Mode.PATH_TRACKING,
                        Mode.COORDINATED})


@dataclass(frozen=True, slots=True)
class SpeedProfile:
    """A piecewise-linear speed against mission time: ``((t0_s, v0_m_s), (t1_s, v1_m_s), ...)``.

    Held constant before the first and after the last point. ``value(t)`` returns
    ``(v, vdot)``; the second derivative is zero between breakpoints (taken as 0).
    """

    points: tuple[tuple[float, float], ...] = ((0.0, 1.0),)

    def __post_init__(self) -> None:
        if not self.points:
            raise ValueError("speed profile: expected at least one (t, v) point")
        ts = [p[0] for p in self.points]
        for i, (t, v) in enumerate(self.points):
            if not (math.isfinite(t) and math.isfinite(v)):
                raise ValueError(f"speed profile point {i}: expected finite (t, v), got {(t, v)!r}")
        if any(b <= a for a, b in zip(ts, ts[1:])):
            raise ValueError(f"speed profile: times must increase strictly, got {ts!r}")

    @classmethod
    def constant(cls, speed_m_s: float) -> "SpeedProfile":
        return cls(((0.0, float(speed_m_s)),))

    def value(self, t: float) -> tuple[float, float]:
        pts = self.points
        if t <= pts[0][0]:
            return pts[0][1], 0.0
        for (t0, v0), (t1, v1) in zip(pts, pts[1:]):
            if t < t1:
                slope = (v1 - v0) / (t1 - t0)
                return v0 + slope * (t - t0), slope
        return pts[-1][1], 0.0


@dataclass(frozen=True, slots=True)
class Schedule:
    """The trajectory-tracking target's schedule ``tau_d(t) = tau0 + tau_dot (t - t0)``.

    Attributes
    ----------
    tau0 : float
        Path parameter of the scheduled target when the task starts.
    tau_dot : float
        Its rate, path parameter per second (with an arc-length path: m/s).
    """

    tau0: float = 0.0
    tau_dot: float = 1.0

    def reference(self, t_task: float, speed: tuple[float, float], t: float) -> Reference:
        return Reference(t=t, u_d=speed[0], u_d_dot=speed[1],
                         tau_d=self.tau0 + self.tau_dot * t_task, tau_d_dot=self.tau_dot)


@dataclass(frozen=True, slots=True)
class HoldGains:
    """Gains of the HOLD mode's brake-and-heading law.

    ``tau_u = m_u (-k_u u) + d_u u``; ``tau_r = m_r (-k_psi e_psi - k_r r) + d_r r``.
    """

    k_u: float = 0.2
    k_psi: float = 0.2
    k_r: float = 0.8

    def __post_init__(self) -> None:
        for name in ("k_u", "k_psi", "k_r"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"HoldGains.{name}: expected a finite value >= 0, got {v!r}")


@dataclass(frozen=True)
class Task:
    """What the vehicle has been told to do.

    Attributes
    ----------
    controllers : mapping Mode -> Controller
        The law that runs in each path mode (a mode missing here cannot be entered).
    path : autopilot.paths.Path or None
        The path for the path modes (``None``: only IDLE and HOLD are possible).
    speed : SpeedProfile
        Desired speed for path following (u_d, m/s) against task time.
    schedule : Schedule
        The trajectory-tracking target's schedule (TT and PT).
    model : vehicle params
        The controller's model (used by HOLD).
    hold : HoldGains
    tau0 : float or None
        Initial path parameter of the virtual target when a path mode starts (``None``:
        the law chooses; see each controller's ``init_memory``).
    coordination : autopilot.coordinated.CoordinationConfig or None
        The fleet's coordination, for COORDINATED (None: not a fleet member).
    """

    controllers: Mapping[Mode, Any]
    path: Any
    model: Any
    speed: SpeedProfile = field(default_factory=SpeedProfile)
    schedule: Schedule = field(default_factory=Schedule)
    hold: HoldGains = field(default_factory=HoldGains)
    tau0: float | None = None
    coordination: Any = None

    def can_enter(self, mode: Mode) -> tuple[bool, str]:
        """Whether ``mode`` can run with this task, and why not."""
        if mode in (Mode.IDLE, Mode.HOLD, Mode.ABORT, Mode.SURFACE):
            return True, ""
        if self.path is None:
            return False, f"{mode.name}: no path loaded"
        if mode is Mode.COORDINATED and self.coordination is None:
            return False, ("COORDINATED: no coordination configured (a lone vehicle: its "
                           "mission has no [formation], or it was started without zenoh)")
        if mode not in self.controllers:
            return False, f"{mode.name}: no controller configured for this mode"
        return True, ""


@dataclass(frozen=True)
class LoopState:
    """The loop's memory: current mode, when it started, the law's memory, the hold heading."""

    mode: Mode = Mode.IDLE
    t_mode_start: float = 0.0
    memory: Any = None
    psi_hold: float = 0.0
    started: bool = False


@dataclass(frozen=True)
class LoopOutput:
    """One control period's result."""

    mode: Mode
    tau: tuple[float, float, float]
    control: ControlOutput | None
    reference: Reference | None


def set_mode(task: Task, state: LoopState, mode: Mode, meas: VehicleState, t: float) -> LoopState:
    """Switch mode (raises ValueError with the reason when the task cannot run it)."""
    ok, why = task.can_enter(mode)
    if not ok:
        raise ValueError(why)
    return LoopState(mode=mode, t_mode_start=t, memory=None, psi_hold=meas.psi, started=False)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _hold(task: Task, meas: VehicleState, psi_hold: float) -> tuple[float, float, float]:
    m, g = task.model, task.hold
    e_psi = _wrap(meas.psi - psi_hold)
    if hasattr(m, "d_u"):
        tau_u = m.m_u * (-g.k_u * meas.u) + float(m.d_u(meas.u)) * meas.u
        tau_r = m.m_r * (-g.k_psi * e_psi - g.k_r * meas.r) + float(m.d_r(meas.r)) * meas.r
    else:
        tau_u = m.m_u * (-g.k_u * meas.u)
        tau_r = m.m_r * (-g.k_psi * e_psi - g.k_r * meas.r)
    return tau_u, 0.0, tau_r


def loop_step(task: Task, meas: VehicleState, t: float, state: LoopState,
              dt: float) -> tuple[LoopOutput, LoopState]:
    """One control period of length ``dt`` (s) at mission time ``t`` (s), in any mode but
    COORDINATED (which :meth:`autopilot.vehicle.Vehicle.control` runs)."""
    mode = state.mode
    if mode in (Mode.IDLE, Mode.ABORT, Mode.SURFACE):
        return LoopOutput(mode, (0.0, 0.0, 0.0), None, None), state
    if mode is Mode.HOLD:
        return LoopOutput(mode, _hold(task, meas, state.psi_hold), None, None), state
    if mode is Mode.COORDINATED:
        raise ValueError("COORDINATED: run by autopilot.vehicle.Vehicle (it needs the "
                         "neighbours' records), not by loop_step")
    ctrl = task.controllers[mode]
    t_task = t - state.t_mode_start
    ref = task.schedule.reference(t_task, task.speed.value(t_task), t)
    memory = state.memory
    if not state.started:
        memory = ctrl.init_memory(meas, task.path, ref, task.tau0)
    out, memory = ctrl.step(meas, task.path, ref, memory, dt)
    new_state = replace(state, memory=memory, started=True)
    return LoopOutput(mode, (out.tau_u, out.tau_v, out.tau_r), out, ref), new_state
