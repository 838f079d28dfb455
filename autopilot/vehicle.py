"""The onboard vehicle: one object that is the vehicle's software, advanced by one step.

A :class:`Vehicle` holds everything the vehicle's flight computer knows and remembers:

- its **task** (:class:`autopilot.loop.Task`): the law of each path mode, the path, the
  speed and schedule, the model the controllers use, the HOLD gains and, for a fleet
  member, its coordination (:class:`autopilot.coordinated.CoordinationConfig`);
- its **mode** and the memory of the law that runs in it (:class:`autopilot.loop.LoopState`),
  including, in COORDINATED, the coordination law's memory and the neighbour table
  (:class:`autopilot.coordinated.CoordState`);
- its **actuation**: the thruster table that allocation solves for (or none: ideal
  actuators; or a kinematic vehicle whose laws' ``u_cmd, r_cmd`` are the command);
- the last period's outputs.

One control period is :meth:`step`: the measured state, the time and the coordination
records the link delivered go in; the generalized force, the thruster commands, the law's
output and the record to send come out (:class:`StepOutput`), and the vehicle's memory has
moved on. Nothing else writes that memory: the mode changes through :meth:`set_mode` (and
:meth:`abort`), the task through :meth:`set_task`. The in-process runner
(:mod:`fleet.sim`), the SITL process (:mod:`vehicle_sim.sitl`) and the coordinated SITL
all drive this same object. The vehicle never reads a clock, opens a socket or prints.

Guards (:mod:`autopilot.guard`): in a path mode, the law's output and new memory are
checked before they are kept or allocated; a law that raises, a non-finite command or
memory, or a command out of the vehicle's envelope puts the vehicle in its safe mode
(``guard.safe_mode``, HOLD or SURFACE) through :func:`autopilot.loop.set_mode`, the
period's command is the safe mode's, and the :class:`autopilot.guard.GuardTrip` is in the
period's output (``StepOutput.trip``) and in :attr:`Vehicle.trips`. The tripped law's
memory is dropped (it never reaches the plant nor the next period); a non-finite force
in the other modes (HOLD on the measurement of a failed plant) is replaced by zero thrust,
and the safe mode's force is kept within the vehicle's force limits (the envelope's
``tau_max``).
Leaving COORDINATED
this way keeps the last coordination state readable (:attr:`Vehicle.coord`, frozen) for
the fleet's logs, until a mode is selected.

Modes are those of :mod:`autopilot.loop`; COORDINATED runs :mod:`autopilot.coordinated`
(the coordination law feeding the vehicle's own PF/PT law on its formation path) and takes
its time from the fleet's clock, ``t_fleet`` (the other modes run on the vehicle's own
mission time ``t``). A simulator that wants a record sent at ``t`` to reach the laws run at
``t`` (zero delay, the thesis's ideal link) calls :meth:`broadcast` on every vehicle first
and then :meth:`control`; :meth:`step` is the two in a row, as a vehicle runs them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Iterable

from . import coordinated as _coord
from .allocation import Allocation, ThrusterTable, allocate
from .coordinated import CoordState, Outgoing
from .coordination import CoordOutput
from .current import CurrentEstimate, CurrentObserverGains, observe
from .disturbance import DisturbanceEstimate, DisturbanceObserverGains, applied
from .disturbance import observe as observe_disturbance
from .frozen import fast_init
from .guard import Guard, GuardTrip, TripKind
from .loop import PATH_MODES, LoopState, Mode, Task, loop_step, set_mode
from .thrust_lag import ThrustLag, compensate
from .types import ControlOutput, Reference, VehicleState

__all__ = ["Vehicle", "StepOutput"]

_ZERO = (0.0, 0.0, 0.0)


@fast_init
@dataclass(frozen=True, slots=True)
class StepOutput:
    """One control period's result.

    Attributes
    ----------
    mode : Mode
        The mode that ran.
    tau : tuple of 3 float
        Generalized force the law asked for (N, N, N m).
    control : ControlOutput or None
        The law's output (errors, commands, virtual target), None in IDLE, HOLD, ABORT.
    allocation : Allocation or None
        Thruster commands (vehicles with a thruster table, dynamic plant).
    reference : Reference or None
        The law's reference this period.
    coord : CoordOutput or None
        The coordination law's output (COORDINATED).
    record : Outgoing or None
        The coordination record to send this period (:meth:`Vehicle.step` only).
    trip : GuardTrip or None
        The guard's trip this period (``mode`` is then the safe mode that ran).
    """

    mode: Mode
    tau: tuple[float, float, float]
    control: ControlOutput | None = None
    allocation: Allocation | None = None
    reference: Reference | None = None
    coord: CoordOutput | None = None
    record: Outgoing | None = None
    trip: GuardTrip | None = None


class Vehicle:
    """One vehicle's onboard software (see the module docstring).

    Parameters
    ----------
    vehicle_id : int
        The vehicle's id (MAVLink system id, coordination sender id), 1..250.
    task : Task
    table : ThrusterTable, optional
        The thruster table allocation solves for (None: the force is the command).
    kinematic : bool
        A kinematic vehicle: the command is the law's ``u_cmd, r_cmd``.
    mode : Mode
        The mode at t = 0, started at t = 0 (default IDLE).
    thrust_lag : ThrustLag, optional
        The vehicle's model of its thrusters' lag: the allocated thrusts are then
        commanded with the lead that reaches them within a period
        (:mod:`autopilot.thrust_lag`). None: commanded as allocated.
    current_observer : CurrentObserverGains, optional
        Estimate the ocean current from navigation and water-relative velocity
        (:mod:`autopilot.current`) and hand it to the laws in the measurement. None: no
        estimate (the laws see a current as a disturbance).
    disturbance_observer : DisturbanceObserverGains, optional
        Estimate the surge force and yaw moment the design model misses and subtract
        them from the laws' demand (:mod:`autopilot.disturbance`; AUVs); the sway force it
        estimates too is handed to the laws in the measurement (``sway_force_n``). None:
        no.
    guard : Guard, optional
        The command guard (default: safe mode HOLD, finiteness checks, no envelope).
    """

    __slots__ = ("id", "_task", "_state", "_coord", "table", "kinematic", "_out",
                 "thrust_lag", "_thrust_est", "current_observer", "_current",
                 "disturbance_observer", "_dist", "guard", "_trips", "_safe")

    def __init__(self, vehicle_id: int, task: Task, *, table: ThrusterTable | None = None,
                 kinematic: bool = False, mode: Mode = Mode.IDLE,
                 thrust_lag: ThrustLag | None = None,
                 current_observer: CurrentObserverGains | None = None,
                 disturbance_observer: DisturbanceObserverGains | None = None,
                 guard: Guard | None = None) -> None:
        if isinstance(vehicle_id, bool) or not isinstance(vehicle_id, int) \
                or not 1 <= vehicle_id <= 250:
            raise ValueError(f"vehicle_id: expected an integer in 1..250, got {vehicle_id!r}")
        self.id = vehicle_id
        self._task = task
        self._state = LoopState(mode=mode, t_mode_start=0.0)
        self._coord: CoordState | None = None
        self.table = table
        self.kinematic = bool(kinematic)
        self._out = StepOutput(mode, _ZERO)
        self.thrust_lag = thrust_lag        # thruster-lag compensation (thrust_lag.py)
        self._thrust_est: tuple[float, ...] | None = None
        self.current_observer = current_observer    # current estimate (current.py)
        self._current: CurrentEstimate | None = None
        self.disturbance_observer = disturbance_observer   # disturbance.py
        self._dist: DisturbanceEstimate | None = None
        self.guard = guard if guard is not None else Guard()
        self._trips: list[GuardTrip] = []
        self._safe = False   # in the safe mode a trip entered (until a mode is selected)

    # ----------------------------------------------------------------- reading --------
    @property
    def task(self) -> Task:
        return self._task

    @property
    def state(self) -> LoopState:
        """The loop's memory (mode, when it started, the law's memory)."""
        return self._state

    @property
    def mode(self) -> Mode:
        return self._state.mode

    @property
    def coord(self) -> CoordState | None:
        """The coordination memory while in COORDINATED (None before its first period)."""
        return self._coord

    @property
    def output(self) -> StepOutput:
        """The last period's :class:`StepOutput`."""
        return self._out

    @property
    def last(self) -> ControlOutput | None:
        """The last period's law output (None in IDLE, HOLD, ABORT)."""
        return self._out.control

    @property
    def tau(self) -> tuple[float, float, float]:
        return self._out.tau

    @property
    def allocation(self) -> Allocation | None:
        return self._out.allocation

    @property
    def trips(self) -> tuple[GuardTrip, ...]:
        """Every trip of the guard so far, in order."""
        return tuple(self._trips)

    @property
    def active_path(self) -> Any:
        """The path the current law runs on: the formation path in COORDINATED, else the
        task's path."""
        if self._state.mode is Mode.COORDINATED and self._coord is not None:
            return self._coord.path
        return self._task.path

    # ------------------------------------------------------------ commanding ----------
    def set_task(self, task: Task) -> None:
        """A new task (gains, path, speed, schedule); the mode and its memory are kept."""
        self._task = task

    def set_mode(self, mode: Mode, meas: VehicleState, t: float) -> None:
        """Enter ``mode`` at mission time ``t`` (its law starts afresh); ValueError with the
        reason when the task cannot run it."""
        self._state = set_mode(self._task, self._state, mode, meas, t)
        self._coord = None
        self._safe = False

    def abort(self) -> None:
        """ABORT at once (thrust off), whatever the task: the fault reaction."""
        self._state = LoopState(mode=Mode.ABORT)
        self._coord = None
        self._safe = False

    # ------------------------------------------------------------------ the step ------
    def _coord_state(self, meas: VehicleState, t_fleet: float, dt: float) -> CoordState:
        st = self._coord
        if st is None:
            task = self._task
            st = _coord.start(task.coordination, self.id, task.controllers[Mode.COORDINATED],
                              meas, t_fleet, dt)
            self._coord = st
            self._state = replace(self._state, started=True)
        return st

    def broadcast(self, meas: VehicleState, t_fleet: float, dt: float) -> Outgoing | None:
        """The coordination record due at fleet time ``t_fleet`` (COORDINATED; else None).

        The first half of :meth:`step`: it reads the state at the start of the period.
        """
        if self._state.mode is not Mode.COORDINATED:
            return None
        st = self._coord_state(meas, t_fleet, dt)
        return _coord.compose(self._task.coordination, st, self.id, t_fleet)

    def control(self, meas: VehicleState, t: float, dt: float,
                heard: Iterable[tuple[Any, float]] = (), t_fleet: float | None = None
                ) -> StepOutput:
        """The second half of :meth:`step`: hear, run the mode's law, allocate.

        ``heard`` holds the delivered records with their receive times, ``(record, t_s)``;
        they are used in COORDINATED only.
        """
        if self.current_observer is not None:     # the current estimate, to the laws
            ce = self._current = observe(self.current_observer, self._current, meas.x,
                                         meas.y, meas.psi, meas.u, meas.v, dt)
            meas = replace(meas, current_n_m_s=ce.c_n, current_e_m_s=ce.c_e)
        dob = self.disturbance_observer
        de = None
        if dob is not None and not self.kinematic:   # what the model misses (disturbance.py)
            de = self._dist = observe_disturbance(dob, self._task.model, self._dist,
                                                  meas.u, meas.v, meas.r, dt)
            meas = replace(meas, sway_force_n=de.d_v)   # to the laws (not cancelled)
        state = self._state
        mode = state.mode
        task = self._task
        bad: tuple[TripKind, str] | None = None
        try:
            if mode is Mode.COORDINATED:
                tf = t if t_fleet is None else t_fleet
                st = self._coord_state(meas, tf, dt)
                _coord.admit(st, heard)
                out, cout = _coord.control(task.coordination, st, self.id,
                                           task.controllers[Mode.COORDINATED], meas, tf, dt)
                # the law's memory stays in the coordination state (``coord.memory``)
                tau = (out.tau_u, out.tau_v, out.tau_r)
                ref = cout.ref
                new_state, memory = self._state, (st.memory, st.cmem, st.tau_t, st.aux)
            else:
                lo, new_state = loop_step(task, meas, t, state, dt)
                out, tau, ref, cout = lo.control, lo.tau, lo.reference, None
                memory = new_state.memory
            if mode in PATH_MODES:
                bad = self.guard.check(out, tau, memory)
        except Exception as exc:  # the guard's LAW_ERROR: any failure of the law
            bad = TripKind.LAW_ERROR, f"law raised {type(exc).__name__}: {exc}"
        trip = None
        if bad is None:
            self._state = new_state
            if not (math.isfinite(tau[0]) and math.isfinite(tau[1]) and math.isfinite(tau[2])):
                tau = _ZERO  # HOLD on a non-finite measurement (a failed plant): thrust off
            elif self._safe:
                tau = self._within_limits(tau)
        else:
            trip, tau = self._trip(bad, mode, meas, t, dt)
            mode, out, ref, cout = trip.safe_mode, None, None, None
        if de is not None and out is not None:       # cancel what the model misses
            tau = (tau[0] - de.d_u, tau[1], tau[2] - de.d_r)
        allocation = None
        if self.table is not None and not self.kinematic:
            allocation = allocate(self.table, tau[0], tau[1], tau[2], meas.u)
            if self.thrust_lag is not None:     # lead against the thrusters' lag
                allocation, self._thrust_est = compensate(
                    self.table, self.thrust_lag, self._thrust_est, allocation, dt)
        if dob is not None and not self.kinematic:
            ach = allocation.tau_achieved if allocation is not None else tau
            self._dist = applied(self._dist, ach[0], ach[2], ach[1])
        res = StepOutput(mode, tau, out, allocation, ref, cout, trip=trip)
        self._out = res
        return res

    def _trip(self, bad: tuple[TripKind, str], mode: Mode, meas: VehicleState, t: float,
              dt: float) -> tuple[GuardTrip, tuple[float, float, float]]:
        """Enter the safe mode after a trip; the trip and the safe mode's force now."""
        safe = self.guard.safe_mode
        # the tripped law's memory is dropped; the coordination state stays readable
        self._state = set_mode(self._task, self._state, safe, meas, t)
        trip = GuardTrip(t, mode, safe, bad[0], bad[1])
        self._trips.append(trip)
        try:
            lo, self._state = loop_step(self._task, meas, t, self._state, dt)
            tau = lo.tau
        except Exception:  # pragma: no cover - HOLD on a broken model: thrust off
            tau = _ZERO
        if not all(math.isfinite(v) for v in tau):
            tau = _ZERO
        self._safe = True
        return trip, self._within_limits(tau)

    def _within_limits(self, tau: tuple[float, float, float]) -> tuple[float, float, float]:
        """The safe mode's force clipped to the vehicle's force limits (the envelope's
        ``tau_max``, margin 1): HOLD's damping compensation on a spinning vehicle would
        otherwise ask what no thruster gives (with ideal actuators, a force the plant's
        integration may not survive)."""
        env = self.guard.envelope
        if env is None:
            return tau
        return tuple(max(-lim, min(lim, v)) if lim > 0.0 else v
                     for v, lim in zip(tau, env.tau_max))

    def step(self, meas: VehicleState, t: float, dt: float,
             heard: Iterable[tuple[Any, float]] = (), t_fleet: float | None = None
             ) -> StepOutput:
        """One control period: the record due now, the records heard, the command.

        Parameters
        ----------
        meas : VehicleState
            The measured state.
        t : float
            The vehicle's mission time, s (the modes other than COORDINATED).
        dt : float
            The control period, s.
        heard : iterable of (record, t_received_s)
            Coordination records delivered since the last period.
        t_fleet : float, optional
            The fleet's mission time, s (COORDINATED; default ``t``).

        Returns
        -------
        StepOutput
            With ``record``, the coordination record to send now (or None).
        """
        tf = t if t_fleet is None else t_fleet
        rec = self.broadcast(meas, tf, dt)
        out = self.control(meas, t, dt, heard, tf)
        if rec is not None:
            out = replace(out, record=rec)
            self._out = out
        return out



def finite_command(out: StepOutput, kinematic: bool) -> bool:
    """Whether a period's command is finite (the fault guard's test)."""
    if not all(map(math.isfinite, out.tau)):
        return False
    c = out.control
    if kinematic and c is not None and not (math.isfinite(c.u_cmd) and math.isfinite(c.r_cmd)):
        return False
    return True
