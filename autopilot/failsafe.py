"""The vehicle's guards: the failsafe monitor, as pure onboard logic.

A :class:`FailsafeMonitor` watches the vehicle once per control period and latches what it
finds in a bit mask (:class:`Failsafe`); each check returns what happened, as a
:class:`FailsafeEvent` (a message for the operator with its severity and, when the
failsafe acts, the mode it asks for), or None. The monitor reads no clock (times are the
vehicle's simulation or mission time, so the failsafes scale with a speed-up), sends
nothing and selects no mode: its host (:class:`vehicle_sim.sitl.Sitl`) selects the mode
an event asks for, then reports the event (STATUSTEXT).

* GCS_LOST (:meth:`FailsafeMonitor.check_gcs`): no heartbeat from a ground station for
  more than ``FS_GCS_TIMEOUT`` s, once one has been heard (:meth:`~FailsafeMonitor.gcs_heard`),
  with ``FS_GCS_ENABLE = 1``. Checked every control period, so it fires within one period
  of the timeout. Action ``FS_GCS_ACTION`` (:class:`FailsafeAction`): warn, HOLD or ABORT,
  applied when armed. Cleared by the next ground-station heartbeat (the action is not
  undone).
* GEOFENCE (:meth:`~FailsafeMonitor.check_fence`): farther than ``FENCE_RADIUS`` m from
  home with ``FENCE_ENABLE = 1``: ABORT (when armed). Cleared when back inside; it fires
  again on the next crossing.
* THRUST_SATURATION (:meth:`~FailsafeMonitor.check_saturation`): some thruster at its limit
  for ``FS_SAT_TIME`` s without a break (``FS_SAT_ENABLE = 1``): reported. Cleared after
  :data:`SATURATION_CLEAR_S` without saturation.
* FAULT (:meth:`~FailsafeMonitor.fault`): the plant (or anything outside the vehicle's
  guarded law) failed; the host aborts. A law that trips the vehicle's own command guard
  (:mod:`autopilot.guard`) latches FAULT too (:meth:`~FailsafeMonitor.guard_trip`), but
  the vehicle has already entered its safe mode (HOLD or SURFACE) and stays there. Cleared
  when a mode is selected (:meth:`~FailsafeMonitor.clear_fault`).

The settings are read through ``params.get(name)`` (any mapping-like object, such as the
vehicle's parameter table or a dict), only when a check needs them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, IntEnum, IntFlag
from typing import Protocol

from .allocation import Allocation, ThrusterTable
from .loop import Mode
from .types import VehicleState

__all__ = ["Failsafe", "FailsafeAction", "FailsafeEvent", "FailsafeMonitor", "Severity",
           "SATURATION_CLEAR_S"]

#: Unsaturated time after which THRUST_SATURATION clears, s.
SATURATION_CLEAR_S = 1.0


class Severity(IntEnum):
    """How serious an event is (the values of MAVLink's ``MAV_SEVERITY``)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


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


@dataclass(frozen=True, slots=True)
class FailsafeEvent:
    """A failsafe fired or cleared.

    Attributes
    ----------
    severity : Severity
    text : str
        The report for the operator.
    mode : Mode or None
        The mode the failsafe asks for (selected before the report), None: no change.
    why : str
        Why that mode is selected (the mode change's own report).
    """

    severity: Severity
    text: str
    mode: Mode | None = None
    why: str = ""


class Params(Protocol):
    """Where the failsafe settings are read (``FS_GCS_ENABLE``, ``FENCE_RADIUS``, ...)."""

    def get(self, name: str) -> float: ...


class FailsafeMonitor:
    """The failsafes of one vehicle (see the module docstring).

    Attributes
    ----------
    flags : Failsafe
        The latched conditions.
    gcs_seen : bool
        Whether a ground station has been heard.
    gcs_last_t : float
        When the last ground-station heartbeat came, s.
    sat_since, unsat_since : float or None
        Since when the thrusters have been saturated / unsaturated (while latched), s.
    """

    __slots__ = ("flags", "gcs_seen", "gcs_last_t", "sat_since", "unsat_since")

    def __init__(self) -> None:
        self.flags = Failsafe(0)
        self.gcs_seen = False
        self.gcs_last_t = 0.0
        self.sat_since: float | None = None
        self.unsat_since: float | None = None

    # ------------------------------------------------------------------ GCS_LOST -------
    def gcs_heard(self, t: float) -> FailsafeEvent | None:
        """A ground-station heartbeat at ``t``; clears GCS_LOST."""
        self.gcs_seen = True
        self.gcs_last_t = t
        if Failsafe.GCS_LOST in self.flags:
            self.flags &= ~Failsafe.GCS_LOST
            return FailsafeEvent(Severity.NOTICE,
                                 f"GCS heartbeat regained at t={t:.3f} s: failsafe cleared")
        return None

    def check_gcs(self, t: float, armed: bool, mode: Mode,
                  params: Params) -> FailsafeEvent | None:
        """GCS_LOST at ``t`` for a vehicle ``armed`` or not in the selected ``mode``."""
        if not self.gcs_seen or (self.flags and Failsafe.GCS_LOST in self.flags) \
                or not params.get("FS_GCS_ENABLE"):
            return None
        timeout = params.get("FS_GCS_TIMEOUT")
        if t - self.gcs_last_t <= timeout:
            return None
        self.flags |= Failsafe.GCS_LOST
        action = FailsafeAction(int(params.get("FS_GCS_ACTION")))
        applied = action.name.lower()
        to: Mode | None = None
        if action is FailsafeAction.HOLD and armed and mode not in (Mode.HOLD, Mode.ABORT):
            to = Mode.HOLD
        elif action is FailsafeAction.ABORT and armed and mode is not Mode.ABORT:
            to = Mode.ABORT
        elif action is not FailsafeAction.WARN:
            applied = f"{applied} (not applied: {'disarmed' if not armed else 'already'})"
        return FailsafeEvent(
            Severity.CRITICAL,
            f"Failsafe GCS_LOST: last GCS heartbeat t={self.gcs_last_t:.3f} s, timeout "
            f"{timeout:g} s, fired t={t:.3f} s; action {applied}", to, "GCS failsafe")

    # ------------------------------------------------------------------ GEOFENCE -------
    def check_fence(self, t: float, meas: VehicleState, armed: bool, mode: Mode,
                    params: Params) -> FailsafeEvent | None:
        """GEOFENCE at ``t`` for the vehicle at ``meas`` (m from home)."""
        if not params.get("FENCE_ENABLE"):
            if Failsafe.GEOFENCE in self.flags:
                self.flags &= ~Failsafe.GEOFENCE
            return None
        radius = params.get("FENCE_RADIUS")
        d = math.hypot(meas.x, meas.y)
        if self.flags and Failsafe.GEOFENCE in self.flags:
            if d <= radius:
                self.flags &= ~Failsafe.GEOFENCE
                return FailsafeEvent(Severity.NOTICE,
                                     f"Back inside the geofence ({d:.1f} m <= {radius:g} m)")
            return None
        if d > radius:
            self.flags |= Failsafe.GEOFENCE
            act = "ABORT" if armed else "none (disarmed)"
            to = Mode.ABORT if (armed and mode is not Mode.ABORT) else None
            return FailsafeEvent(Severity.CRITICAL,
                                 f"Failsafe GEOFENCE: {d:.1f} m from home > FENCE_RADIUS "
                                 f"{radius:g} m at t={t:.3f} s; action {act}", to, "geofence")
        return None

    # --------------------------------------------------------- THRUST_SATURATION -------
    def check_saturation(self, t: float, armed: bool, allocation: Allocation | None,
                         table: ThrusterTable | None, params: Params) -> FailsafeEvent | None:
        """THRUST_SATURATION at ``t`` from the period's ``allocation`` (its thrusters named
        by ``table``)."""
        a = allocation
        if a is None or not params.get("FS_SAT_ENABLE"):
            self.sat_since = None
            return None
        if armed and any(a.at_limit):
            self.unsat_since = None
            if self.sat_since is None:
                self.sat_since = t
            limit = params.get("FS_SAT_TIME")
            if Failsafe.THRUST_SATURATION not in self.flags and t - self.sat_since >= limit - 1e-9:
                self.flags |= Failsafe.THRUST_SATURATION
                dofs = ", ".join(sorted(d.name for d in a.saturated)) or "none cut"
                names = getattr(table, "names", ())
                which = ", ".join(n for n, lim in zip(names, a.at_limit) if lim)
                return FailsafeEvent(
                    Severity.WARNING,
                    f"Failsafe THRUST_SATURATION: {which} at limit for {t - self.sat_since:.2f} s "
                    f"(since t={self.sat_since:.3f} s; DOFs cut: {dofs})")
            return None
        self.sat_since = None
        if Failsafe.THRUST_SATURATION in self.flags:
            if self.unsat_since is None:
                self.unsat_since = t
            elif t - self.unsat_since >= SATURATION_CLEAR_S:
                self.flags &= ~Failsafe.THRUST_SATURATION
                self.unsat_since = None
                return FailsafeEvent(Severity.NOTICE, "Thruster saturation cleared")
        return None

    # --------------------------------------------------------------------- FAULT -------
    def fault(self, t: float, what: str) -> FailsafeEvent | None:
        """The law or the plant failed at ``t`` (``what``); reported the first time only
        (the host aborts every time)."""
        first = Failsafe.FAULT not in self.flags
        self.flags |= Failsafe.FAULT
        if first:
            return FailsafeEvent(Severity.CRITICAL, f"Failsafe FAULT at t={t:.3f} s: {what}; ABORT")
        return None

    def guard_trip(self, text: str) -> FailsafeEvent:
        """The vehicle's guard tripped (``text``: :attr:`autopilot.guard.GuardTrip.text`);
        the vehicle is in its safe mode already, so the event selects no mode."""
        self.flags |= Failsafe.FAULT
        return FailsafeEvent(Severity.CRITICAL, f"Failsafe FAULT: {text}")

    def clear_fault(self) -> None:
        """A mode was selected: FAULT is cleared."""
        self.flags &= ~Failsafe.FAULT
