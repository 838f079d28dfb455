"""The truth world of one vehicle: model, ocean current, thruster bank, fixed-step RK4.

:class:`SimVehicle` integrates the state ``[x, y, psi, u, v, r, T_1 .. T_n]``: the pose
in local NED (m, m, rad), the body velocities *through the water* (m/s, m/s, rad/s) and,
when a thruster bank is fitted, the thrust each thruster delivers (N). The equations are
those of :mod:`vehicle_sim.plant` (kinematics (3.17), :func:`vehicle_sim.plant.eta_dot`,
plus the model's ``nu_dot``, (5.10) and (5.28), or (3.15) for the unicycle), on plain
floats for speed; a test checks them against :func:`vehicle_sim.plant.derivatives`. The
model may differ from the controller's (:class:`ParamMismatch`).

Ocean current: constant and irrotational, ``(Vc_x, Vc_y)`` in NED m/s. The hydrodynamics
see the water-relative velocities kept in the state; the current adds to the kinematics
(exact for a constant current: Fossen 2011, sec. 10.3). An unpowered vehicle therefore
ends up drifting with the water.

Integration: classical RK4 (:func:`vehicle_sim.plant.rk4_step`) at a fixed physics step
(default 0.01 s). ``step(command,
dt_s)`` holds the command over ``dt_s`` (zero-order hold, as an autopilot running at its
own rate does) and takes ``ceil(dt_s / physics_dt_s)`` equal sub-steps (exactly
``dt_s / physics_dt_s`` when that is an integer, up to rounding).

Commands (what ``step`` accepts):

* :class:`ThrustCommand` or an :class:`autopilot.allocation.Allocation`: commanded
  thrusts (N, physical, along each thrust line) for the thruster bank (lag and
  saturation act). Needs a bank.
* :class:`ForceCommand`, or an :class:`autopilot.types.ControlOutput` in DYNAMIC mode:
  generalized forces applied directly (ideal actuators, no limits; the thesis's own
  simulations). The bank, if any, is left as it is.
* :class:`KinematicCommand`, or a ``ControlOutput`` in KINEMATIC mode (its ``u_cmd``
  and ``r_cmd``; v = 0): body velocities set directly (the thesis's kinematics-stage
  cases); only the pose is integrated.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import Enum
from typing import Mapping, Sequence

import numpy as np

from autopilot.allocation import Allocation, ThrusterTable
from autopilot.frozen import fast_init
from autopilot.models import AUVParams, UnicycleParams
from autopilot.types import ControlOutput, VehicleState

from .plant import eta_dot, rk4_forced, rk4_step
from .thrusters import DEFAULT_TIME_CONSTANT_S, ThrusterBank

__all__ = [
    "DEFAULT_PHYSICS_DT_S",
    "PlantMode",
    "VelocityFrame",
    "ThrustCommand",
    "ForceCommand",
    "KinematicCommand",
    "SimVehicle",
    "ParamMismatch",
    "mismatched",
]

#: Default fixed physics step, s.
DEFAULT_PHYSICS_DT_S = 0.01


class PlantMode(Enum):
    """How the world moves the vehicle."""

    #: Forces (generalized or from thrusters) through the model's dynamics.
    DYNAMIC = "dynamic"
    #: Body velocities set directly from the command (kinematics stage).
    KINEMATIC = "kinematic"


class VelocityFrame(Enum):
    """Which body velocities :meth:`SimVehicle.measure` reports."""

    #: Relative to the water (what the hydrodynamics see; the state).
    WATER = "water"
    #: Relative to the ground (a DVL in bottom lock): water velocity plus the current.
    GROUND = "ground"


def _check_finite(name: str, value) -> float:
    if type(value) is float and math.isfinite(value):      # the common case, at once
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    return value


@dataclass(frozen=True, slots=True)
class ThrustCommand:
    """Commanded physical thrusts (N, along each thrust line, table order)."""

    thrust_n: tuple[float, ...]


@fast_init
@dataclass(frozen=True, slots=True)
class ForceCommand:
    """Generalized forces applied directly: surge N, sway N, yaw N m (ideal actuators)."""

    tau_u: float
    tau_v: float = 0.0
    tau_r: float = 0.0


@dataclass(frozen=True, slots=True)
class KinematicCommand:
    """Body velocities for the KINEMATIC mode: surge m/s, yaw rate rad/s, sway m/s."""

    u_m_s: float
    r_rad_s: float
    v_m_s: float = 0.0


class SimVehicle:
    """The truth world for one vehicle.

    Parameters
    ----------
    model : AUVParams or UnicycleParams
        The *true* model (may differ from the controller's: :class:`ParamMismatch`).
    initial : VehicleState or sequence of 6 floats
        Initial ``x, y, psi, u, v, r`` (m, m, rad, m/s, m/s, rad/s; water-relative
        velocities).
    thrusters : ThrusterBank or ThrusterTable, optional
        The physical thrusters; a table gets a bank with the default lag
        (:data:`vehicle_sim.thrusters.DEFAULT_TIME_CONSTANT_S`). None: only
        ForceCommand / KinematicCommand are accepted.
    current_m_s : (float, float)
        Constant ocean current in NED, m/s.
    mode : PlantMode
        DYNAMIC (default) or KINEMATIC.
    physics_dt_s : float
        Fixed RK4 step, s (> 0).
    t0_s : float
        Initial simulation time, s.
    thrust0_n : sequence of float, optional
        Initial delivered thrusts (default 0).
    """

    __slots__ = ("model", "bank", "mode", "physics_dt_s", "_cx", "_cy", "_x", "_meas", "_t",
                 "_cmd", "_tau", "_nu_dot", "_gf", "_tc", "_scalar")

    def __init__(self, model: AUVParams | UnicycleParams,
                 initial: VehicleState | Sequence[float] = (0.0,) * 6, *,
                 thrusters: ThrusterBank | ThrusterTable | None = None,
                 current_m_s: tuple[float, float] = (0.0, 0.0),
                 mode: PlantMode = PlantMode.DYNAMIC,
                 physics_dt_s: float = DEFAULT_PHYSICS_DT_S,
                 t0_s: float = 0.0,
                 thrust0_n: Sequence[float] | None = None) -> None:
        if not isinstance(model, (AUVParams, UnicycleParams)):
            raise ValueError(f"model: expected AUVParams or UnicycleParams, got {model!r}")
        if not isinstance(mode, PlantMode):
            raise ValueError(f"mode: expected a PlantMode, got {mode!r}")
        h = _check_finite("physics_dt_s", physics_dt_s)
        if h <= 0.0:
            raise ValueError(f"physics_dt_s: expected > 0 s, got {physics_dt_s!r}")
        if isinstance(thrusters, ThrusterTable):
            thrusters = ThrusterBank(thrusters, DEFAULT_TIME_CONSTANT_S)
        if thrusters is not None and not isinstance(thrusters, ThrusterBank):
            raise ValueError(
                f"thrusters: expected a ThrusterBank, a ThrusterTable or None, got {thrusters!r}")
        if len(current_m_s) != 2:
            raise ValueError(f"current_m_s: expected (north, east) m/s, got {current_m_s!r}")
        self.model = model
        self.bank = thrusters
        self.mode = mode
        self.physics_dt_s = h
        self._cx = _check_finite("current_m_s[0]", current_m_s[0])
        self._cy = _check_finite("current_m_s[1]", current_m_s[1])
        fast = getattr(model, "scalar_nu_dot", None)
        self._nu_dot = fast() if fast is not None else model.nu_dot
        self._scalar = fast is not None     # floats in, floats out: rk4_forced applies
        if thrusters is not None:
            self._gf = thrusters.table.generalized_force
            self._tc = thrusters.time_constant_s
        else:
            self._gf = None
            self._tc = ()
        self.reset(initial, t0_s=t0_s, thrust0_n=thrust0_n)

    # --- state ------------------------------------------------------------------------
    def reset(self, initial: VehicleState | Sequence[float], *, t0_s: float = 0.0,
              thrust0_n: Sequence[float] | None = None) -> None:
        """Put the vehicle at ``initial`` (and the thrusters at ``thrust0_n``, default 0)."""
        if isinstance(initial, VehicleState):
            vals = [initial.x, initial.y, initial.psi, initial.u, initial.v, initial.r]
        else:
            vals = list(initial)
            if len(vals) != 6:
                raise ValueError(f"initial: expected 6 values [x, y, psi, u, v, r], got {len(vals)}")
        names = ("x", "y", "psi", "u", "v", "r")
        vals = [_check_finite(f"initial.{n}", v) for n, v in zip(names, vals)]
        if isinstance(self.model, UnicycleParams):
            vals[4] = 0.0
        m = self.bank.n if self.bank is not None else 0
        if thrust0_n is None:
            thr = [0.0] * m
        else:
            if self.bank is None:
                raise ValueError("thrust0_n: given, but the vehicle has no thrusters")
            thr = list(self.bank.clip(thrust0_n))
        self._x = vals + thr
        self._meas: VehicleState | None = None     # measure()'s cache, until the state moves
        self._cmd = tuple(thr)
        self._t = _check_finite("t0_s", t0_s)
        self._tau = self._gf(thr, vals[3]) if self._gf is not None else (0.0, 0.0, 0.0)

    @property
    def t_s(self) -> float:
        """Simulation time, s."""
        return self._t

    @property
    def state(self) -> tuple[float, float, float, float, float, float]:
        """``(x, y, psi, u, v, r)``: psi unwrapped, velocities water-relative."""
        return tuple(self._x[:6])

    @property
    def thrust_n(self) -> tuple[float, ...]:
        """Thrust each thruster delivers now, N (physical, along its line)."""
        return tuple(self._x[6:])

    @property
    def thrust_command_n(self) -> tuple[float, ...]:
        """The held, saturated thrust command, N."""
        return self._cmd

    @property
    def tau_applied(self) -> tuple[float, float, float]:
        """Generalized force acting at the end of the last step (N, N, N m)."""
        return self._tau

    @property
    def current_m_s(self) -> tuple[float, float]:
        return (self._cx, self._cy)

    def state_array(self) -> np.ndarray:
        """The integrated state ``[x, y, psi, u, v, r, T_1..T_n]`` as a new array."""
        return np.array(self._x, dtype=float)

    def ground_velocity_ned(self) -> tuple[float, float]:
        """``(xdot, ydot)``: velocity over ground in NED, m/s."""
        x, y, psi, u, v, r = self._x[:6]
        return eta_dot(psi, u, v, self._cx, self._cy)

    def measure(self, frame: VelocityFrame = VelocityFrame.WATER) -> VehicleState:
        """The true state as the autopilot's :class:`VehicleState` (no noise).

        ``psi`` is wrapped to (-pi, pi]. Body velocities are water-relative (WATER,
        default; equal to ground-relative without current) or ground-relative (GROUND:
        plus the current resolved in the body frame).
        """
        if frame is VelocityFrame.WATER and self._meas is not None:
            return self._meas       # the state has not moved since (step and reset clear it)
        x, y, psi, u, v, r = self._x[:6]
        if frame is VelocityFrame.GROUND and (self._cx or self._cy):
            c, s = math.cos(psi), math.sin(psi)
            u, v = u + self._cx * c + self._cy * s, v - self._cx * s + self._cy * c
        elif not isinstance(frame, VelocityFrame):
            raise ValueError(f"frame: expected a VelocityFrame, got {frame!r}")
        w = math.fmod(psi + math.pi, 2.0 * math.pi)
        if w <= 0.0:
            w += 2.0 * math.pi
        m = VehicleState(x=x, y=y, psi=w - math.pi, u=u, v=v, r=r)
        if frame is VelocityFrame.WATER:
            self._meas = m
        return m

    # --- dynamics ---------------------------------------------------------------------
    def derivative(self, x: Sequence[float], tau: tuple[float, float, float] | None = None
                   ) -> list[float]:
        """Time derivative of the integrated state in DYNAMIC mode.

        ``tau`` given: those generalized forces act and the thrusts are frozen;
        otherwise the thrusters act (``B(u) @ T``) and follow the held command.
        """
        psi, u, v, r = x[2], x[3], x[4], x[5]
        # (3.17), plus the current
        xd, yd = eta_dot(psi, u, v, self._cx, self._cy)
        if tau is None:
            T = x[6:]
            tu, tv, tr = self._gf(T, u)
            ud, vd, rd = self._nu_dot(u, v, r, tu, tv, tr)
            out = [xd, yd, r, float(ud), float(vd), float(rd)]
            for t, cm, tc in zip(T, self._cmd, self._tc):
                out.append((cm - t) / tc if tc > 0.0 else 0.0)
            return out
        ud, vd, rd = self._nu_dot(u, v, r, tau[0], tau[1], tau[2])
        out = [xd, yd, r, float(ud), float(vd), float(rd)]
        out.extend([0.0] * (len(x) - 6))
        return out

    def _kin(self, x: Sequence[float]) -> list[float]:
        psi, u, v, r = x[2], x[3], x[4], x[5]
        # (3.17), plus the current
        xd, yd = eta_dot(psi, u, v, self._cx, self._cy)
        out = [xd, yd, r, 0.0, 0.0, 0.0]
        out.extend([0.0] * (len(x) - 6))
        return out

    def step(self, command, dt_s: float | None = None) -> None:
        """Advance the world by ``dt_s`` (default: one physics step) holding ``command``.

        Parameters
        ----------
        command : ThrustCommand, Allocation, ForceCommand, KinematicCommand or ControlOutput
            See the module docstring for what each means in each mode.
        dt_s : float, optional
            Duration, s (> 0).

        Raises
        ------
        ValueError
            Bad duration, a command that does not fit the mode or the bank (named), or
            non-finite values.
        """
        h0 = self.physics_dt_s
        self._meas = None
        if dt_s is None:
            nsub, h = 1, h0
        else:
            if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s > 0.0):
                raise ValueError(f"dt_s: expected a finite duration > 0 s, got {dt_s!r}")
            q = dt_s / h0
            nsub = int(round(q))
            if nsub < 1 or abs(q - nsub) > 1e-9 * max(1.0, q):
                nsub = max(1, math.ceil(q))
            h = dt_s / nsub
        if self.mode is PlantMode.KINEMATIC:
            if isinstance(command, KinematicCommand):
                u, r, v = command.u_m_s, command.r_rad_s, command.v_m_s
            elif isinstance(command, ControlOutput):
                u, r, v = command.u_cmd, command.r_cmd, 0.0
            else:
                raise ValueError(
                    f"command: the KINEMATIC plant takes a KinematicCommand or a "
                    f"ControlOutput, got {type(command).__name__}")
            u = _check_finite("command.u_m_s", u)
            r = _check_finite("command.r_rad_s", r)
            v = _check_finite("command.v_m_s", v)
            if isinstance(self.model, UnicycleParams):
                v = 0.0
            x = self._x
            x[3], x[4], x[5] = u, v, r
            f = self._kin
            for _ in range(nsub):
                x = rk4_step(f, x, h)
            x[3], x[4], x[5] = u, v, r  # exact (RK4 leaves them, but no drift either way)
            self._x = x
            self._t += dt_s if dt_s is not None else h
            return
        tau = None
        if isinstance(command, (ThrustCommand, Allocation)):
            if self.bank is None:
                raise ValueError(
                    f"command: a {type(command).__name__} needs thrusters, but this vehicle "
                    f"has none (give thrusters=... or use a ForceCommand)")
            self._cmd = self.bank.clip(command.thrust_n)
        elif isinstance(command, ForceCommand):
            tau = (_check_finite("command.tau_u", command.tau_u),
                   _check_finite("command.tau_v", command.tau_v),
                   _check_finite("command.tau_r", command.tau_r))
        elif isinstance(command, ControlOutput):
            tau = (_check_finite("command.tau_u", command.tau_u),
                   _check_finite("command.tau_v", command.tau_v),
                   _check_finite("command.tau_r", command.tau_r))
        else:
            raise ValueError(
                f"command: expected ThrustCommand, Allocation, ForceCommand or ControlOutput "
                f"in DYNAMIC mode, got {type(command).__name__}")
        x = self._x
        if tau is None:
            # Ideal (lag-free) thrusters follow the saturated command at once.
            for i, tc in enumerate(self._tc):
                if tc == 0.0:
                    x[6 + i] = self._cmd[i]
            f = self.derivative
        elif self._scalar and len(x) == 6:     # rk4_step on derivative, in locals
            self._x = rk4_forced(self._nu_dot, x, h, nsub, tau, self._cx, self._cy)
            self._t += dt_s if dt_s is not None else h
            self._tau = tau
            return
        else:
            deriv = self.derivative

            def f(xx, _tau=tau):
                return deriv(xx, _tau)
        for _ in range(nsub):
            x = rk4_step(f, x, h)
        self._x = x
        self._t += dt_s if dt_s is not None else h
        if tau is None:
            self._tau = self._gf(x[6:], x[3])
        else:
            self._tau = tau


# --- parameter mismatch ---------------------------------------------------------------

_NOT_SCALABLE = ("name", "notes")


@dataclass(frozen=True)
class ParamMismatch:
    """Scale selected model parameters by factors (a truth model unlike the controller's).

    Parameters
    ----------
    factors : mapping of str to float
        Field name of the model (``mass_kg``, ``X_uu``, ``Y_vdot``, ...) to its factor
        (finite, > 0; a positive factor keeps the SNAME signs valid). Stored as a sorted
        tuple of pairs.

    Examples
    --------
    >>> truth = ParamMismatch({"X_uu": 1.2, "Y_vdot": 0.9}).apply(SIRENE)  # doctest: +SKIP
    """

    factors: tuple[tuple[str, float], ...]

    def __post_init__(self) -> None:
        items = self.factors.items() if isinstance(self.factors, Mapping) else self.factors
        pairs = []
        for item in items:
            try:
                name, factor = item
            except (TypeError, ValueError):
                raise ValueError(f"factors: expected (name, factor) pairs, got {item!r}") from None
            if not isinstance(name, str):
                raise ValueError(f"factors: expected field names (str), got {name!r}")
            if isinstance(factor, bool) or not isinstance(factor, (int, float)) \
                    or not math.isfinite(factor) or factor <= 0.0:
                raise ValueError(
                    f"factors[{name!r}]: expected a finite factor > 0, got {factor!r}")
            pairs.append((name, float(factor)))
        names = [p[0] for p in pairs]
        if len(set(names)) != len(names):
            raise ValueError(f"factors: repeated field names in {names}")
        object.__setattr__(self, "factors", tuple(sorted(pairs)))

    def apply(self, model: AUVParams | UnicycleParams) -> AUVParams | UnicycleParams:
        """A copy of ``model`` with each named field multiplied by its factor.

        The name is kept (so tables and envelopes keyed by it still apply); for an
        AUV the ``notes`` record the mismatch.

        Raises
        ------
        ValueError
            Naming a field the model does not have or that is not a number.
        """
        fields = {f.name for f in dataclasses.fields(model)}
        scalable = sorted(n for n in fields if n not in _NOT_SCALABLE)
        changes = {}
        for name, factor in self.factors:
            if name not in fields or name in _NOT_SCALABLE:
                raise ValueError(
                    f"factors[{name!r}]: {type(model).__name__} has no numeric field "
                    f"{name!r}; expected one of {scalable}")
            changes[name] = getattr(model, name) * factor
        if "notes" in fields:
            desc = ", ".join(f"{n} x{f:g}" for n, f in self.factors)
            changes["notes"] = (model.notes + " " if model.notes else "") + f"[mismatch: {desc}]"
        return dataclasses.replace(model, **changes)


def mismatched(model: AUVParams | UnicycleParams, **factors: float
               ) -> AUVParams | UnicycleParams:
    """Shorthand for ``ParamMismatch(factors).apply(model)``."""
    return ParamMismatch(factors).apply(model)
