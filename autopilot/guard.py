"""The command guard: what the onboard vehicle checks before a law's output reaches the plant.

Every control period, after the mode's law has run and before allocation,
:class:`autopilot.vehicle.Vehicle` hands the law's output and new memory to
:meth:`Guard.check`. The period *trips* the guard when

1. the law raised (:attr:`TripKind.LAW_ERROR`): a division by zero, a path queried at a
   non-finite parameter, ...;
2. the command is not finite (:attr:`TripKind.NON_FINITE_COMMAND`): ``tau_u, tau_v,
   tau_r`` and the kinematic commands ``u_cmd, r_cmd``;
3. the law's memory is not finite (:attr:`TripKind.NON_FINITE_MEMORY`): every number in
   the memory the law returned (the virtual target's ``s``/``tau``, filter states, the
   coordination law's state), so a NaN that the law keeps but has not yet put in its
   command is caught the period it appears;
4. the command is out of the envelope (:attr:`TripKind.OUT_OF_ENVELOPE`,
   :class:`Envelope`).

On a trip the vehicle enters its safe mode (``Guard.safe_mode``: HOLD, stop and keep
heading, or SURFACE, thrust off) through its own mode machinery, the period's command is
the safe mode's, and the :class:`GuardTrip` (time, mode left, mode entered, kind, reason)
is in that period's :class:`autopilot.vehicle.StepOutput` (``trip``) and kept by the
vehicle (``Vehicle.trips``). The vehicle stays in the safe mode until a mode is selected.

The envelope
------------
Built from the vehicle model's limits (:meth:`Envelope.for_model`):

- **force**: ``tau_max`` = the largest ``|tau_u|, |tau_v|, |tau_r|`` the vehicle's
  thrusters make, each degree of freedom alone, at rest (every thruster at its larger
  limit, with its sign of the mixing column): ``tau_max_i = sum_j |B_ij| max(|lo_j|, |hi_j|)``
  of the thruster table (the one allocation solves for, else the model's
  :func:`autopilot.allocation.default_table` / :func:`~autopilot.allocation.unicycle_table`);
- **speed** ``speed_max_m_s`` and **yaw rate** ``yaw_rate_max_rad_s``: the AUV's design
  envelope (:data:`autopilot.allocation.THESIS_ENVELOPES`, the steady manoeuvres its
  thrusters are sized for: SIRENE 2 m/s and 0.55 rad/s, INFANTE 4 m/s and 0.2 rad/s, any
  other AUV :data:`~autopilot.allocation.GENERIC_ENVELOPE`); the unicycle's limits of the
  thesis's sec. 4.4 (1.2 m/s, 1.5 pi rad/s).

A command is out of the envelope when ``|tau_i| > margin * tau_max_i`` for some i, or
``|u_cmd| > margin * speed_max_m_s``, or ``|r_cmd| > margin * yaw_rate_max_rad_s``. A
law may ask more than the thrusters give in a transient (allocation saturates it); asking
``margin`` times more means it has left the regime it was designed for, which is what
the guard is there to catch. ``margin = inf`` turns the envelope off (the finiteness
checks stay).
"""
from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np

from .allocation import GENERIC_ENVELOPE, THESIS_ENVELOPES, ThrusterTable, default_table, \
    unicycle_table
from .loop import Mode
from .models import UnicycleParams
from .types import ControlOutput

__all__ = ["Envelope", "Guard", "GuardTrip", "TripKind", "SAFE_MODES", "DEFAULT_MARGIN",
           "UNICYCLE_SPEED_MAX_M_S", "UNICYCLE_YAW_RATE_MAX_RAD_S", "finite_tree"]

#: The modes a guard may put the vehicle in.
SAFE_MODES = (Mode.HOLD, Mode.SURFACE)
#: Default envelope margin over the vehicle's limits (see the module docstring).
DEFAULT_MARGIN = 10.0
#: The unicycle's speed and yaw-rate limits of the thesis's sec. 4.4, m/s and rad/s.
UNICYCLE_SPEED_MAX_M_S = 1.2
UNICYCLE_YAW_RATE_MAX_RAD_S = 1.5 * math.pi

_DOF = ("tau_u", "tau_v", "tau_r")
_DOF_UNIT = ("N", "N", "N m")


class TripKind(Enum):
    """Why the guard tripped."""

    LAW_ERROR = "law_error"
    NON_FINITE_COMMAND = "non_finite_command"
    NON_FINITE_MEMORY = "non_finite_memory"
    OUT_OF_ENVELOPE = "out_of_envelope"


@dataclass(frozen=True, slots=True)
class GuardTrip:
    """One trip of the guard.

    Attributes
    ----------
    t : float
        Mission time of the period that tripped, s.
    mode : Mode
        The mode whose law tripped.
    safe_mode : Mode
        The mode entered.
    kind : TripKind
    reason : str
        What was found, with the numbers (the operator's report).
    """

    t: float
    mode: Mode
    safe_mode: Mode
    kind: TripKind
    reason: str

    @property
    def text(self) -> str:
        """The one-line report (STATUSTEXT, logs): ``Guard: <reason> in <mode> at t=...;
        safe mode <mode>``."""
        return (f"Guard: {self.reason} in {self.mode.name} at t={self.t:.3f} s; "
                f"safe mode {self.safe_mode.name}")

    @classmethod
    def parse(cls, text: str) -> "GuardTrip | None":
        """The trip a report (:attr:`text`, possibly behind a prefix such as the SITL's
        ``"Failsafe FAULT: "``) describes; None if ``text`` is no guard report."""
        m = _TEXT.search(text)
        if m is None:
            return None
        try:
            mode, safe = Mode[m["mode"]], Mode[m["safe"]]
        except KeyError:
            return None
        reason = m["reason"]
        kind = next((k for p, k in _KIND_PREFIX if reason.startswith(p)), TripKind.LAW_ERROR)
        return cls(float(m["t"]), mode, safe, kind, reason)

    def as_dict(self) -> dict[str, Any]:
        """The trip as a JSON-ready event (summary.json ``events``)."""
        return {"t": self.t, "type": "guard_trip", "kind": self.kind.value,
                "mode": self.mode.name, "safe_mode": self.safe_mode.name,
                "reason": self.reason}


_TEXT = re.compile(r"Guard: (?P<reason>.*) in (?P<mode>[A-Z_]+) at t=(?P<t>[-+0-9.eE]+) s; "
                   r"safe mode (?P<safe>[A-Z_]+)$")
_KIND_PREFIX = (("law raised", TripKind.LAW_ERROR),
                ("non-finite command", TripKind.NON_FINITE_COMMAND),
                ("non-finite law memory", TripKind.NON_FINITE_MEMORY),
                ("command out of envelope", TripKind.OUT_OF_ENVELOPE))


@dataclass(frozen=True, slots=True)
class Envelope:
    """The command envelope (see the module docstring).

    Attributes
    ----------
    tau_max : (float, float, float)
        Largest generalized force of each DOF alone: N, N, N m (0: the DOF has no
        actuator and is not checked).
    speed_max_m_s, yaw_rate_max_rad_s : float
        The design speed and yaw rate.
    margin : float
        How far beyond the limits a command may go, >= 1 (inf: no envelope).
    check_rates : bool
        Check ``u_cmd`` and ``r_cmd`` too. They are the command of a kinematic vehicle;
        on a dynamic one they are the laws' virtual controls, whose start-up transients
        (e.g. a LOS turn-rate spike at t = 0 before the heading error is small) do not
        reach the actuators: there only the forces are checked (``build_guard`` passes
        False for the dynamic plant).
    """

    tau_max: tuple[float, float, float]
    speed_max_m_s: float
    yaw_rate_max_rad_s: float
    margin: float = DEFAULT_MARGIN
    check_rates: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.margin, (int, float)) and self.margin >= 1.0):
            raise ValueError(f"margin: expected a number >= 1 (inf: no envelope), got "
                             f"{self.margin!r}")
        for name in ("speed_max_m_s", "yaw_rate_max_rad_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: expected a finite value > 0, got {v!r}")
        if len(self.tau_max) != 3 or not all(math.isfinite(v) and v >= 0.0
                                             for v in self.tau_max):
            raise ValueError(f"tau_max: expected 3 finite values >= 0, got {self.tau_max!r}")

    @classmethod
    def for_model(cls, model: Any, table: ThrusterTable | None = None,
                  margin: float = DEFAULT_MARGIN, check_rates: bool = True) -> "Envelope":
        """The envelope of ``model`` (AUVParams or UnicycleParams) with ``table`` (None:
        the model's default table)."""
        if isinstance(model, UnicycleParams):
            tb = table if table is not None else unicycle_table(model)
            u_max, r_max = UNICYCLE_SPEED_MAX_M_S, UNICYCLE_YAW_RATE_MAX_RAD_S
        else:
            tb = table if table is not None else default_table(model)
            env = THESIS_ENVELOPES.get(model.name.upper(), GENERIC_ENVELOPE)
            u_max, r_max = env.speed_m_s, env.yaw_rate_rad_s
        B = np.abs(tb.matrix(0.0))
        cap = np.array([max(abs(lo), abs(hi)) for lo, hi in tb.bounds_n])
        tau_max = tuple(float(v) for v in B @ cap)
        return cls(tau_max, float(u_max), float(r_max), float(margin), bool(check_rates))

    def violation(self, out: ControlOutput | None, tau: tuple[float, float, float]
                  ) -> str | None:
        """What of the command is out of the envelope (None: inside)."""
        k = self.margin
        if k == math.inf:
            return None
        lu, lv, lr = self.tau_max
        if abs(tau[0]) > k * lu > 0.0 or abs(tau[1]) > k * lv > 0.0 or abs(tau[2]) > k * lr > 0.0:
            for name, unit, v, lim in zip(_DOF, _DOF_UNIT, tau, self.tau_max):
                if lim > 0.0 and abs(v) > k * lim:
                    return (f"command out of envelope: |{name}| = {abs(v):.4g} {unit} > "
                            f"{k:g} x {lim:.4g} {unit}")
        if out is not None and self.check_rates:
            if abs(out.u_cmd) > k * self.speed_max_m_s:
                return (f"command out of envelope: |u_cmd| = {abs(out.u_cmd):.4g} m/s > "
                        f"{k:g} x {self.speed_max_m_s:.4g} m/s")
            if abs(out.r_cmd) > k * self.yaw_rate_max_rad_s:
                return (f"command out of envelope: |r_cmd| = {abs(out.r_cmd):.4g} rad/s > "
                        f"{k:g} x {self.yaw_rate_max_rad_s:.4g} rad/s")
        return None


_isfinite = math.isfinite
#: How :func:`finite_tree` reads each type it has seen: (kind, field names), a memo.
_KINDS: dict[type, tuple[str, tuple[str, ...]]] = {}


def _kind(tp: type) -> tuple[str, tuple[str, ...]]:
    k = _KINDS.get(tp)
    if k is None:
        if issubclass(tp, (bool, str, bytes, Enum)) or tp is type(None):
            k = ("leaf", ())
        elif issubclass(tp, (float, int, np.floating, np.integer)):
            k = ("num", ())
        elif issubclass(tp, np.ndarray):
            k = ("array", ())
        elif issubclass(tp, (tuple, list)):
            k = ("seq", ())
        elif issubclass(tp, dict):
            k = ("map", ())
        elif dataclasses.is_dataclass(tp):
            k = ("obj", tuple(f.name for f in dataclasses.fields(tp)))
        else:
            k = ("obj", tuple(n for c in tp.__mro__ for n in getattr(c, "__slots__", ())
                              if not n.startswith("__")))
        _KINDS[tp] = k
    return k


def finite_tree(obj: Any, where: str = "memory", depth: int = 0) -> str | None:
    """The first non-finite number in ``obj`` (floats, numpy arrays, dataclasses, tuples,
    lists, dicts and ``__slots__`` objects, 6 levels deep), as ``"where.field = value"``;
    None when every number is finite."""
    tp = type(obj)
    if tp is float:
        return None if _isfinite(obj) else f"{where} = {obj!r}"
    kind, names = _kind(tp)
    if kind == "obj":
        if depth >= 6:
            return None
        for n in names:
            v = getattr(obj, n, None)
            if type(v) is float:
                if _isfinite(v):
                    continue
                return f"{where}.{n} = {v!r}"
            bad = finite_tree(v, f"{where}.{n}", depth + 1)
            if bad:
                return bad
        return None
    if kind == "num":
        return None if _isfinite(obj) else f"{where} = {float(obj)!r}"
    if kind == "array":
        if obj.dtype.kind in "fc" and not np.all(np.isfinite(obj)):
            return f"{where} = {obj!r}"
        return None
    if kind == "leaf" or depth >= 6:
        return None
    items = enumerate(obj) if kind == "seq" else obj.items()
    for key, v in items:
        bad = finite_tree(v, f"{where}[{key!r}]", depth + 1)
        if bad:
            return bad
    return None


def _all_finite(obj: Any, depth: int = 0) -> bool:
    """``finite_tree(obj) is None``, the same walk without naming the places (the guard's
    test of every period; the name is built only for a value that fails it)."""
    tp = type(obj)
    if tp is float:
        return _isfinite(obj)
    kind, names = _kind(tp)
    if kind == "obj":
        if depth >= 6:
            return True
        for n in names:
            v = getattr(obj, n, None)
            if type(v) is float:
                if not _isfinite(v):
                    return False
            elif not _all_finite(v, depth + 1):
                return False
        return True
    if kind == "num":
        return _isfinite(obj)
    if kind == "array":
        return not (obj.dtype.kind in "fc" and not np.all(np.isfinite(obj)))
    if kind == "leaf" or depth >= 6:
        return True
    for v in (obj if kind == "seq" else obj.values()):
        if type(v) is float:
            if not _isfinite(v):
                return False
        elif not _all_finite(v, depth + 1):
            return False
    return True


@dataclass(frozen=True, slots=True)
class Guard:
    """The vehicle's command guard.

    Attributes
    ----------
    safe_mode : Mode
        HOLD (default) or SURFACE.
    envelope : Envelope or None
        None: the finiteness checks only.
    """

    safe_mode: Mode = Mode.HOLD
    envelope: Envelope | None = None

    def __post_init__(self) -> None:
        if self.safe_mode not in SAFE_MODES:
            raise ValueError(f"safe_mode: expected one of "
                             f"{', '.join(m.name for m in SAFE_MODES)}, got {self.safe_mode!r}")

    def check(self, out: ControlOutput | None, tau: tuple[float, float, float],
              memory: Any) -> tuple[TripKind, str] | None:
        """Whether a period's law output (``out``, its force ``tau`` and the law's new
        ``memory``) trips the guard: ``(kind, reason)``, or None."""
        fin = _isfinite
        if not (fin(tau[0]) and fin(tau[1]) and fin(tau[2])):
            for name, v in zip(_DOF, tau):
                if not fin(v):
                    return TripKind.NON_FINITE_COMMAND, f"non-finite command {name} = {v!r}"
        if out is not None and not (fin(out.u_cmd) and fin(out.r_cmd)):
            for name in ("u_cmd", "r_cmd"):
                v = getattr(out, name)
                if not fin(v):
                    return TripKind.NON_FINITE_COMMAND, f"non-finite command {name} = {v!r}"
        bad = None if _all_finite(memory) else finite_tree(memory)
        if bad:
            return TripKind.NON_FINITE_MEMORY, f"non-finite law memory {bad}"
        if self.envelope is not None:
            why = self.envelope.violation(out, tau)
            if why:
                return TripKind.OUT_OF_ENVELOPE, why
        return None
