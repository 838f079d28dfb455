"""Path tracking of an AUV with a weighting factor lambda (thesis sec. 5.2, eqs. 5.43, 5.45, ... 5.64).

Two targets move on one path ``p(tau)``: the trajectory-tracking (TT) target at the
scheduled parameter ``tau_d(t)`` (from :class:`~autopilot.types.Reference`) and the
path-tracking (PT) target at the free parameter ``tau(t)`` kept in the controller memory.

Kinematic stage (5.43), (5.45), ... (5.54)
---------------------------
Errors of the PT target in the body frame turned by the *course* ``psi_W = psi + beta``
(5.43)::

    [xe, ye] = R(psi_W)^T [x_r(tau) - x, y_r(tau) - y],   psi_e = psi_r(tau) - psi_W

with rates (5.46; the frame turns at the course rate ``omega_W = r + beta_dot``)::

    xe_dot   =  omega_W ye - vt + vbar taudot cos psi_e
    ye_dot   = -omega_W xe + vbar taudot sin psi_e
    psie_dot =  wbar taudot - omega_W

Lyapunov function (5.48) and the laws (5.50, 5.54)::

    V     = (1-lam) (xe^2 + ye^2 + psi_e^2/gamma)/2 + lam k_tau (tau - tau_d)^2/2
    Phi_e = (1-lam) (vbar xe cos psi_e + vbar ye sin psi_e + psi_e wbar/gamma) + lam k_tau (tau - tau_d)
    vt_c  = k_x xe + vbar taud_dot cos psi_e
    r_c   = wbar taud_dot - beta_dot + gamma ye vbar taud_dot sin(psi_e)/psi_e + k_psi psi_e
    taudot = taud_dot - k_v tanh(Phi_e)

so that ``Vdot = -(1-lam)(k_x xe^2 + k_psi psi_e^2/gamma) - k_v Phi_e tanh(Phi_e)`` eq. 5.53
when ``vt = vt_c`` and ``r = r_c``. With ``k_v = 0`` the PT target is the TT target
(trajectory tracking). The course-rate part of ``r_c`` is written ``A1`` below (the
thesis's intermediate variable): ``r_c = A1 - beta_dot``.

Dynamic stage (5.55), (5.56), (5.58), (5.61)
-------------------------
``z_vt = vt - vt_c``, ``z_w = r - r_c`` and ``V_dyn = V + (m_u z_vt^2 + m_r z_w^2)/2``
(5.55). The laws (5.56) are::

    vt_dot = vt_c_dot + ((1-lam) xe - k_vt z_vt)/m_u
    r_dot  = r_c_dot  + ((1-lam) psi_e/gamma - k_w z_w)/m_r

**Deviation (a typo in the thesis):** (5.56) prints ``psi_e/gamma`` without the factor
``(1-lam)``. Differentiating (5.55) gives the cross term ``-(1-lam) psi_e z_w/gamma``
(the same factor the thesis keeps on ``xe`` in the vt channel), so the factor is needed
for ``V_dyn_dot = -(1-lam)(k_x xe^2 + k_psi psi_e^2/gamma) - k_v Phi_e tanh Phi_e -
k_vt z_vt^2 - k_w z_w^2``. It is used here.

The forces come from the model in (vt, beta, r) coordinates (5.30), (5.31), (5.32), (5.58):
``tau_vt = vt_dot - f_vt``; underactuated ``tau_u = m_u tau_vt / cos beta`` (5.58) and
``tau_r = m_r r_dot - m_uv u v + d_r r`` (5.61).

Side-slip from the model (as in 5.18, 5.19, ... 5.27)
------------------------------------------
Nothing about beta is measured beyond ``beta = atan2(v, u)``. With the sway equation of
(5.10) (``tau_v = 0``), ``v = vt sin beta`` gives the exact identity::

    beta_dot = (vdot_0 - vt_dot sin beta) / u,    vdot_0 = (-m_u u r - d_v v)/m_v

(equivalently ``beta_dot = f_beta - tau_vt tan(beta)/vt``, 5.58), with the
*measured* yaw rate and the commanded total acceleration ``vt_dot``. Hence
``z_w = r - r_c = r + beta_dot - A1 = omega_W - A1``: the yaw stage regulates the
*course-rate* error.

Two implicit equations arise; both are handled in closed form:

1. ``vt_c_dot`` contains ``omega_W = r + beta_dot`` (through ``xe_dot`` and
   ``psie_dot``: ``vt_c_dot = e0 + a1 omega_W``, ``a1 = k_x ye + vbar taud_dot sin psi_e``)
   while ``beta_dot`` contains ``vt_dot`` (through ``tau_u``). Solving that loop exactly
   divides by ``1 + a1 tan(beta)/vt``, which vanishes for large ``ye`` with large
   side-slip. Instead ``vt_dot = e0 + a1 A1 + ((1-lam) xe - k_vt z_vt)/m_u`` (the
   feed-forward uses the commanded course rate ``A1 = omega_W - z_w``), and the cross
   term ``-m_u a1 z_vt z_w`` this leaves in ``V_dyn_dot`` is cancelled in the yaw channel
   by ``+m_u a1 z_vt / m_r`` in the commanded course acceleration. ``V_dyn_dot`` keeps the
   negative-definite form above exactly.
2. ``r_c_dot`` contains ``beta_ddot``, which contains ``r_dot`` through ``vddot_0``:
   ``beta_ddot = Q - (m_u/m_v) r_dot``, so ``r_dot = (omega_W_dot_c - Q)/(1 - m_u/m_v)``,
   well-posed only for a stern-dominant model (``m_u/m_v < 1``; checked at
   construction). Holding the total speed (not the surge, as in the PF case 5.25) makes
   the factor ``1 - m_u/m_v`` rather than ``1 - (m_u/m_v) cos^2 beta``. The jerk
   ``vt_ddot`` in ``Q`` is the analytic time derivative of the vt law along the commanded
   motion (``tau_d_dddot`` taken as 0).

Known limitation (SIRENE). For SIRENE ``1 - m_u/m_v = 0.0046``: the yaw acceleration is
215 times the course acceleration asked for, and with the course rate and total speed
imposed the side-slip is left with the fast zero dynamics
``(1 - m_u/m_v) beta_dot = -(m_u/m_v) omega_W - (d_v/m_v + vt_dot/vt) tan beta``,
unstable whenever ``vt_dot/vt < -d_v/m_v`` (about -0.1 1/s). The underactuated law is
exact and converges for SIRENE near the path with a fast control loop (0.01 s), but from
large errors (thesis case 2) it diverges; a well-conditioned model (INFANTE,
``m_u/m_v = 0.60``) or full actuation does not have this problem. See the tests.

Fully actuated and transition (5.62), (5.63), (5.64)
-----------------------------------------
Fully actuated, the side-slip is commanded to ``beta_d = 0`` (the body kept aligned with
the velocity; the thesis leaves ``beta_d`` open):
``tau_beta = -f_beta + beta_d_dot - k_beta (beta - beta_d)``, so ``beta_dot`` and
``beta_ddot = -k_beta beta_dot`` are known (5.36) and ``(tau_u, tau_v)`` come from
``(tau_vt, tau_beta)`` through (5.32). With :attr:`Actuation.TRANSITION` both force pairs
are blended by ``f(vt)`` of (5.63): ``tau_v = (1 - f) tau_v2`` (5.64) and
``tau_u = f tau_u1 + (1 - f) tau_u2``. Since (5.31) is linear, the actual side-slip rate
is then ``f beta_dot_under + (1-f) beta_dot_full``, and that blended rate (and its
derivative, including ``fdot = f'(vt) vt_dot``) is the one the law uses, so nothing
jumps across the speed range: ``UNDER`` is ``f = 1``, ``FULL`` is ``f = 0``.

Bounded commands (options beyond 5.54; off by default)
------------------------------------------------------
``vt_c = k_x xe + ...`` is negative when the PT target is behind the vehicle (case 2 at
t = 0: ``xe = -10 m``, ``vt_c = -10 m/s``), and the course-rate command ``A1`` is then
-8 rad/s, neither of which an AUV with ``u > 0`` (assumed by 5.58) can do.
:class:`SpeedLaw` ``TANH`` bounds the along-track term as (4.32) does for the unicycle
(``k_x tanh(xe)``, same sign of ``Vdot``); ``AUVPTGains.vt_floor`` (m/s, 0 = off) keeps
the speed command above a floor with the smooth maximum
``vt_floor + ((a - vt_floor) + sqrt((a - vt_floor)^2 + eps^2))/2``,
``eps = vt_floor_width``; ``AUVPTGains.course_rate_max`` (rad/s, inf = off) bounds the
course-rate command as ``W tanh(A1/W)``. Their derivatives enter the backstepping
exactly, so the dynamic stage is unchanged
(``d/dt (m_u z_vt^2 + m_r z_w^2)/2 = (1-lam)(xe z_vt + psi_e z_w/gamma) - k_vt z_vt^2 -
k_w z_w^2``), but while a bound is active ``Vdot <= 0`` of eq. 5.53 no longer holds (a
vehicle that cannot reverse must turn round first).

Frames and units: local NED (m, rad, s); ``u, v`` m/s, ``r`` rad/s; forces N, N m.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from .command_filter import filter_accel, filter_step
from .current import crab_angle, in_path_frame
from .frenet import frame, tracking_error_rates
from .guidance import los_angle
from .law_variant import LawVariant, motion_limits
from .models import AUVParams
from .paths import Path
from .transition import Actuation, Blend, transition_factor
from .sway_reference import advance_sway_ref, sway_ref_rates, yaw_reference
from .types import ControlOutput, Reference, VehicleState

__all__ = [
    "SpeedLaw",
    "TargetStart",
    "AUVPTGains",
    "AUVPTMemory",
    "AUVPathTracking",
    "lyapunov_kinematic",
]

_TWO_PI = 2.0 * math.pi
_ROBUST = LawVariant.ROBUST


class SpeedLaw(Enum):
    """Form of the along-track term of the total-speed command."""

    LINEAR = "linear"  #: ``k_x xe`` (5.54), the thesis's law
    TANH = "tanh"      #: ``k_x tanh(xe)`` (bounded, as 4.32)


class TargetStart(Enum):
    """Where :meth:`AUVPathTracking.init_memory` puts the PT target."""

    SCHEDULE = "schedule"  #: ``tau(0) = tau_d(0)``: both targets start together
    NEAREST = "nearest"    #: ``tau(0)`` = the path point nearest to the vehicle


def _check_pos(name: str, value, expected: str = "> 0", allow_zero: bool = False) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise TypeError(f"{name}: expected a number, got {type(value).__name__} {value!r}")
    ok = math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)
    if not ok:
        raise ValueError(f"{name}: expected a finite value {expected}, got {value!r}")


@dataclass(frozen=True)
class AUVPTGains:
    """Gains of the AUV path-tracking law (Table 5.4 and the dynamic stage).

    Parameters
    ----------
    k_x : float
        Along-track gain of the speed command, 1/s (Table 5.4: 1.0).
    k_psi : float
        Course-error gain, 1/s (Table 5.4: 1.0).
    gamma : float
        Scale between position and angle errors in V, m^2/rad^2 (Table 5.4: 1.0).
    k_tau : float
        Weight of ``(tau - tau_d)^2`` in V, m^2 per unit tau^2 (Table 5.4: 0.5).
    k_v : float
        PT-target speed gain, unit tau per s (Table 5.4: 0.3); 0 gives trajectory tracking.
    lam : float
        Weighting factor lambda in the open interval (0, 1) (5.48); the thesis runs
        0.1, 0.5 and 0.99. Default 0.5.
    k_vt : float
        Total-speed error gain of (5.56), N s/m. Not in the thesis; the default 4290
        (= SIRENE's m_u) makes ``z_vt`` decay at 1/s.
    k_w : float
        Course-rate error gain of (5.56), N m s. Not in the thesis; the default 2695
        (= SIRENE's m_r) makes ``z_w`` decay at 1/s.
    k_beta : float
        Side-slip gain k5 of the fully actuated law (5.34, 5.62), 1/s. Default 1.0
        (the thesis gives no value).
    vt1, vt2 : float
        Transition speeds of (5.37, 5.63), m/s, ``0 < vt1 < vt2``: fully actuated below
        vt1, underactuated above vt2. Defaults 0.3 and 0.8 (the thesis gives no values).
    k_transition : float
        Slack variable k'_vt of (5.63), > 0; 1 spans exactly [vt1, vt2].
    speed_law : SpeedLaw
        ``LINEAR`` (5.54, default) or ``TANH`` (bounded, 4.32).
    vt_floor : float
        Floor on the total-speed command, m/s (>= 0, 0 = off, the thesis's law).
    vt_floor_width : float
        Smoothing width eps of the floor, m/s (> 0).
    course_rate_max : float
        Bound W on the course-rate command, ``A1 -> W tanh(A1/W)``, rad/s (> 0;
        ``math.inf`` = off, the thesis's law). THESIS variant only (ROBUST bounds it at
        ``yaw_rate_max_rad_s``).
    blend : Blend
        Shape of the transition factor (default the C1 smoothstep; ``ARCSINE`` = 5.63).
    variant : LawVariant
        ``ROBUST`` (default: bounded, the course turned through a sway reference model,
        within the limits; docs/robust-laws.md sections 5, 5.1) or ``THESIS`` (the literal
        (5.43), (5.50), (5.54), (5.61)).
    speed_min_m_s, speed_max_m_s : float
        ROBUST: range of the total-speed command, m/s; ``speed_max_m_s = None`` is the
        model's design speed (:func:`autopilot.law_variant.motion_limits`).
    yaw_rate_max_rad_s : float or None
        ROBUST: bound of the course- and yaw-rate commands, rad/s (None: the largest
        steady turn at the current surge speed, :func:`autopilot.law_variant.motion_limits`).
    filter_omega_rad_s, filter_zeta : float
        ROBUST: natural frequency (rad/s) and damping of the command filters.
    surge_accel_max_m_s2, sway_accel_max_m_s2, yaw_accel_max_rad_s2 : float
        ROBUST: rate limits of the surge command filter, of the sway reference model and
        of the yaw-rate command.
    k_sway : float
        ROBUST: sway error gain, 1/s (the yaw rate keeps the sway on the sway reference
        model's). The course gain used is ``min(k_psi, k_sway / 2)``.
    k_r : float or None
        ROBUST: yaw-rate error gain, 1/s (None: ``k_w / m_r``). Default 5: the yaw rate
        follows its command within about ``lag * r_d_ddot / k_r`` while a thruster lags.
    course_lead_s : float
        Unused since the sway reference model feeds the path's turn forward exactly
        (docs/robust-laws.md section 5.1); kept so missions that set it still load, s (>= 0).
    course_accel_max_rad_s2 : float
        ROBUST: rate limit of the filtered course-rate feedback, rad/s^2.
    """

    k_x: float = 1.0
    k_psi: float = 1.0
    gamma: float = 1.0
    k_tau: float = 0.5
    k_v: float = 0.3
    lam: float = 0.5
    k_vt: float = 4290.0
    k_w: float = 2695.0
    k_beta: float = 1.0
    vt1: float = 0.3
    vt2: float = 0.8
    k_transition: float = 1.0
    speed_law: SpeedLaw = SpeedLaw.LINEAR
    vt_floor: float = 0.0
    vt_floor_width: float = 0.1
    course_rate_max: float = math.inf
    blend: Blend = Blend.SMOOTHSTEP
    variant: LawVariant = LawVariant.ROBUST
    speed_min_m_s: float = 0.3
    speed_max_m_s: float | None = None
    yaw_rate_max_rad_s: float | None = None
    filter_omega_rad_s: float = 3.0
    filter_zeta: float = 1.0
    surge_accel_max_m_s2: float = 0.2
    sway_accel_max_m_s2: float = 0.2
    yaw_accel_max_rad_s2: float = 0.3
    k_sway: float = 0.5
    course_lead_s: float = 0.0
    k_r: float | None = 5.0
    course_accel_max_rad_s2: float = 0.3

    def __post_init__(self) -> None:
        _check_pos("course_lead_s", self.course_lead_s, ">= 0", allow_zero=True)
        for name in ("speed_min_m_s", "filter_omega_rad_s", "filter_zeta",
                     "surge_accel_max_m_s2", "sway_accel_max_m_s2", "yaw_accel_max_rad_s2",
                     "k_sway", "course_accel_max_rad_s2"):
            _check_pos(name, getattr(self, name))
        for name in ("speed_max_m_s", "yaw_rate_max_rad_s", "k_r"):
            if getattr(self, name) is not None:
                _check_pos(name, getattr(self, name))
        if self.speed_max_m_s is not None and not self.speed_max_m_s > self.speed_min_m_s:
            raise ValueError(f"speed_max_m_s: expected a value > speed_min_m_s = "
                             f"{self.speed_min_m_s!r}, got {self.speed_max_m_s!r}")
        if not isinstance(self.blend, Blend):
            raise TypeError(f"blend: expected a Blend, got {self.blend!r}")
        if not isinstance(self.variant, LawVariant):
            raise TypeError(f"variant: expected a LawVariant, got {self.variant!r}")
        for name in ("k_x", "k_psi", "gamma", "k_tau", "k_vt", "k_w", "k_beta",
                     "k_transition", "vt_floor_width"):
            _check_pos(name, getattr(self, name))
        _check_pos("k_v", self.k_v, ">= 0", allow_zero=True)
        _check_pos("vt_floor", self.vt_floor, ">= 0", allow_zero=True)
        if not isinstance(self.lam, (int, float)) or isinstance(self.lam, bool):
            raise TypeError(f"lam (lambda): expected a number, got {self.lam!r}")
        if not (0.0 < self.lam < 1.0):
            raise ValueError(
                f"lam (lambda): expected a weighting factor in the open interval (0, 1) "
                f"(5.48), got {self.lam!r}"
            )
        _check_pos("vt1", self.vt1)
        _check_pos("vt2", self.vt2)
        if not self.vt1 < self.vt2:
            raise ValueError(f"vt2: expected a value > vt1 = {self.vt1!r} (5.37), got {self.vt2!r}")
        if not (isinstance(self.course_rate_max, (int, float)) and self.course_rate_max > 0.0):
            raise ValueError(
                f"course_rate_max: expected a value > 0 (math.inf = off), got {self.course_rate_max!r}")
        if not isinstance(self.speed_law, SpeedLaw):
            raise TypeError(f"speed_law: expected a SpeedLaw, got {self.speed_law!r}")


@dataclass(frozen=True, slots=True)
class AUVPTMemory:
    """Controller memory: the PT target's path parameter ``tau`` (unit of the path) and,
    ROBUST only, ``(w_c, w_c_dot, v_ref, 0, u_c, u_c_dot)``: the filtered course-rate
    feedback and its rate, the sway reference (autopilot.sway_reference), the surge
    command filter (``None`` until the first period)."""

    tau: float
    filt: tuple | None = None


def _wrap(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    a = math.fmod(a + math.pi, _TWO_PI)
    if a <= 0.0:
        a += _TWO_PI
    return a - math.pi


def _sinc(x: float) -> tuple[float, float]:
    """``sin(x)/x`` and its derivative, continuous at 0."""
    if abs(x) < 1e-4:
        x2 = x * x
        return 1.0 - x2 / 6.0, -x / 3.0 + x * x2 / 30.0
    s, c = math.sin(x), math.cos(x)
    return s / x, (x * c - s) / (x * x)


def _geometry(path: Path, tau: float):
    """Scalar path geometry at ``tau`` (4.17), (5.45), from ``path.scalar_derivatives``.

    Returns ``(x_r, y_r, psi_r, vbar, wbar, vbar', wbar', vbar'')`` (primes: d/dtau);
    :func:`autopilot.frenet.frame` (as :meth:`Path.point`), plus ``vbar''`` which the
    jerk of the speed law needs.
    """
    x, y, x1, y1, x2, y2, x3, y3 = path.scalar_derivatives(tau)[:8]
    # (5.45): vbar and wbar
    psi, ub, wb, _cc, _gc, ubp, wbp = frame(x1, y1, x2, y2, x3, y3)
    ubpp = (x2 * x2 + y2 * y2 + x1 * x3 + y1 * y3) / ub - ubp * ubp / ub
    return x, y, psi, ub, wb, ubp, wbp, ubpp


def lyapunov_kinematic(xe: float, ye: float, psie: float, tau: float, tau_d: float,
                       gains: AUVPTGains) -> float:
    """Kinematic Lyapunov function V of (5.48) (m^2)."""
    lam = gains.lam
    return (0.5 * (1.0 - lam) * (xe * xe + ye * ye + psie * psie / gains.gamma)
            + 0.5 * lam * gains.k_tau * (tau - tau_d) ** 2)


@dataclass(frozen=True)
class AUVPathTracking:
    """AUV path tracking with a weighting factor (5.43), (5.45), ... (5.64); see the module doc.

    Parameters
    ----------
    model : AUVParams
        The controller's internal model (must be stern-dominant, ``m_u/m_v < 1``).
    gains : AUVPTGains
        Gains (Table 5.4 defaults).
    actuation : Actuation
        ``UNDER`` (5.61, ``tau_v = 0``), ``FULL`` (5.62) or ``TRANSITION`` (5.63), (5.64).
    target_start : TargetStart
        Where the PT target starts (default: on the TT target).

    Raises
    ------
    NotSternDominantError
        From ``model.check_stern_dominant()`` when ``m_u/m_v >= 1``.
    """

    model: AUVParams
    gains: AUVPTGains = field(default_factory=AUVPTGains)
    actuation: Actuation = Actuation.UNDER
    target_start: TargetStart = TargetStart.SCHEDULE
    _c: tuple = field(init=False, repr=False, compare=False)
    _limits: object = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self) -> None:
        if not isinstance(self.model, AUVParams):
            raise TypeError(f"model: expected AUVParams, got {type(self.model).__name__}")
        if not isinstance(self.gains, AUVPTGains):
            raise TypeError(f"gains: expected AUVPTGains, got {type(self.gains).__name__}")
        if not isinstance(self.actuation, Actuation):
            raise TypeError(f"actuation: expected an Actuation, got {self.actuation!r}")
        if not isinstance(self.target_start, TargetStart):
            raise TypeError(f"target_start: expected a TargetStart, got {self.target_start!r}")
        self.model.check_stern_dominant()
        m = self.model
        object.__setattr__(self, "_c", (m.m_u, m.m_v, m.m_r, m.m_uv))
        if self.gains.variant is LawVariant.ROBUST:
            object.__setattr__(self, "_limits", motion_limits(m))

    # ------------------------------------------------------------------------------
    def init_memory(self, state: VehicleState, path: Path, ref: Reference,
                    tau0: float | None = None) -> AUVPTMemory:
        """PT target at ``tau0`` if given, else at ``tau_d(0)`` (``SCHEDULE``) or at the
        nearest path point (``NEAREST``)."""
        if tau0 is not None:
            return AUVPTMemory(tau=float(tau0))
        if self.target_start is TargetStart.NEAREST:
            return AUVPTMemory(tau=float(path.project(state.x, state.y, ref.tau_d)))
        return AUVPTMemory(tau=float(ref.tau_d))

    def transition(self, vt: float) -> tuple[float, float]:
        """``(f, df/dvt)``: 1 = underactuated, 0 = fully actuated (5.63)."""
        if self.actuation is Actuation.UNDER:
            return 1.0, 0.0
        if self.actuation is Actuation.FULL:
            return 0.0, 0.0
        g = self.gains
        return transition_factor(vt, g.vt1, g.vt2, g.k_transition, g.blend)

    # ------------------------------------------------------------------------------
    def step(self, state: VehicleState, path: Path, ref: Reference, memory: AUVPTMemory,
             dt: float) -> tuple[ControlOutput, AUVPTMemory]:
        """One control period: forces, the kinematic commands and the new PT target.

        Parameters
        ----------
        state : VehicleState
            Measured pose and body velocities (surge ``u > 0`` is assumed, 5.58).
        path : Path
            The path, parameterized by tau.
        ref : Reference
            ``tau_d, tau_d_dot, tau_d_ddot``: the TT target's schedule.
        memory : AUVPTMemory
            The PT target's ``tau`` at the start of the period.
        dt : float
            Control period, s; ``tau`` is advanced by ``taudot dt`` (Euler).

        Returns
        -------
        (ControlOutput, AUVPTMemory)
            ``u_cmd = vt_c`` (total speed), ``r_cmd = r_c``; ``lyapunov`` = V (5.48);
            extras: ``Phi_e`` (5.50), ``tau_dot`` (per s), ``z_vt`` (m/s), ``z_w``
            (rad/s), ``V_dyn`` (5.55), ``vt_dot`` (m/s^2), ``r_dot``, ``beta_ddot``
            (rad/s^2), ``f`` (5.63), ``tau_vt``, ``tau_beta``, ``A1`` (commanded course
            rate, rad/s), ``course_rate`` (omega_W), ``vt_ddot``, ``course_accel``.
        """
        g = self.gains
        if g.variant is _ROBUST:
            return self._step_robust(state, path, ref, memory, dt)
        mdl = self.model
        m_u, m_v, m_r, m_uv = self._c
        lam = g.lam
        one_lam = 1.0 - lam
        gam = g.gamma
        kx, kpsi, kv, ktau = g.k_x, g.k_psi, g.k_v, g.k_tau

        x, y, psi, u, v, r = state.x, state.y, state.psi, state.u, state.v, state.r
        tau = memory.tau
        taud, td, tdd = ref.tau_d, ref.tau_d_dot, ref.tau_d_ddot

        xr, yr, psir, vb, wb, vbp, wbp, vbpp = _geometry(path, tau)

        # --- side-slip, course, errors (5.43) -----------------------------------
        vt = math.hypot(u, v)
        beta = math.atan2(v, u) if vt > 0.0 else 0.0
        cb, sb = math.cos(beta), math.sin(beta)
        u_s = u if u > 1e-3 else 1e-3          # u > 0 assumed (5.58); guard the division
        psiW = psi + beta
        cW, sW = math.cos(psiW), math.sin(psiW)
        dx, dy = xr - x, yr - y
        xe = cW * dx + sW * dy
        ye = -sW * dx + cW * dy
        psie = _wrap(psir - psiW)
        c, s = math.cos(psie), math.sin(psie)
        S, Sp = _sinc(psie)

        # --- PT target law (5.50, 5.54) -----------------------------------------
        spat = vb * xe * c + vb * ye * s + psie * wb / gam
        Phi = one_lam * spat + lam * ktau * (tau - taud)
        th = math.tanh(Phi)
        taudot = td - kv * th

        # --- kinematic commands (5.54) ------------------------------------------
        if g.speed_law is SpeedLaw.TANH:
            tx = math.tanh(xe)
            sech2 = 1.0 - tx * tx
            raw = kx * tx + vb * td * c
            kxe = kx * sech2
        else:
            raw = kx * xe + vb * td * c
            kxe = kx
            tx = sech2 = 0.0
        if g.vt_floor > 0.0:
            eps = g.vt_floor_width
            dd = raw - g.vt_floor
            rt = math.sqrt(dd * dd + eps * eps)
            alpha_vt = g.vt_floor + 0.5 * (dd + rt)
            sat_p = 0.5 * (1.0 + dd / rt)
            sat_pp = 0.5 * eps * eps / (rt * rt * rt)
        else:
            alpha_vt, sat_p, sat_pp = raw, 1.0, 0.0
        A1 = wb * td + gam * ye * vb * td * S + kpsi * psie
        W = g.course_rate_max
        if W < math.inf:
            ta = math.tanh(A1 / W)
            A1 = W * ta
            sat_w = 1.0 - ta * ta
        else:
            sat_w = 1.0

        # --- model terms ----------------------------------------------------------
        d_u = -mdl.X_u - mdl.X_uu * abs(u)
        d_v = -mdl.Y_v - mdl.Y_vv * abs(v)
        d_r = -mdl.N_r - mdl.N_rr * abs(r)
        f, fp = self.transition(vt)
        vdot0 = (-m_u * u * r - d_v * v) / m_v            # sway acceleration with tau_v = 0
        b0u = vdot0 / u_s                                 # beta_dot(tau_v = 0) = b0u + b1u vt_dot
        b1u = -sb / u_s
        ratio = m_u / m_v
        kb = g.k_beta
        betadot_f = -kb * beta                            # beta_d = 0 (5.33)
        b0 = f * b0u + (1.0 - f) * betadot_f
        b1 = f * b1u

        # --- total-speed channel (5.56) ---------------------------------------------
        # vt_c_dot = e0 + a1 omega_W along the motion; omega_W = A1 + z_w. The part
        # a1 z_w is not fed forward (it would close an algebraic loop through
        # beta_dot(tau_u)); its cross term in V_dyn is cancelled in the yaw channel.
        z_vt = vt - alpha_vt
        K_vt = (one_lam * xe - g.k_vt * z_vt) / m_u
        P1 = vbp * taudot * td + vb * tdd
        a1r = kxe * ye + vb * td * s
        e0r = kxe * (-vt + vb * taudot * c) + P1 * c - vb * td * s * wb * taudot
        a1 = sat_p * a1r
        e0 = sat_p * e0r
        vt_dot = e0 + a1 * A1 + K_vt
        betadot = b0 + b1 * vt_dot
        wW = r + betadot
        # (5.46)
        xe_dot, ye_dot, psie_dot = tracking_error_rates(wW, xe, ye, vt, vb, taudot, c, s, wb)
        raw_dot = e0r + a1r * wW

        # --- course-rate channel (5.56) ---------------------------------------------
        r_c = A1 - betadot
        z_w = r - r_c                                     # = omega_W - A1
        K_r = (one_lam * psie / gam - g.k_w * z_w) / m_r
        A1_dot = sat_w * (wbp * taudot * td + wb * tdd
                          + gam * (ye_dot * vb * td * S + ye * P1 * S + ye * vb * td * Sp * psie_dot)
                          + kpsi * psie_dot)
        wW_dot = A1_dot + K_r + m_u * a1 * z_vt / m_r     # commanded course acceleration
        z_w_dot = wW_dot - A1_dot

        # --- jerk of the speed command (for beta_ddot) ---------------------------------
        Phi_dot = (one_lam * (vbp * taudot * (xe * c + ye * s)
                              + vb * (xe_dot * c + ye_dot * s + (-xe * s + ye * c) * psie_dot)
                              + (psie_dot * wb + psie * wbp * taudot) / gam)
                   + lam * ktau * (taudot - td))
        tau_ddot = tdd - kv * (1.0 - th * th) * Phi_dot
        psie_ddot = wbp * taudot * taudot + wb * tau_ddot - wW_dot
        xe_ddot = (wW_dot * ye + wW * ye_dot - vt_dot
                   + (vbp * taudot * taudot + vb * tau_ddot) * c - vb * taudot * s * psie_dot)
        if g.speed_law is SpeedLaw.TANH:
            kterm = kx * sech2 * xe_ddot - 2.0 * kx * sech2 * tx * xe_dot * xe_dot
            kxe_dot = -2.0 * kx * sech2 * tx * xe_dot
        else:
            kterm = kx * xe_ddot
            kxe_dot = 0.0
        P1_dot = vbpp * taudot * taudot * td + vbp * tau_ddot * td + 2.0 * vbp * taudot * tdd
        raw_ddot = (kterm + P1_dot * c - P1 * s * psie_dot
                    - (P1 * s * psie_dot + vb * td * c * psie_dot * psie_dot
                       + vb * td * s * psie_ddot))
        alpha_vt_ddot = sat_pp * raw_dot * raw_dot + sat_p * raw_ddot
        a1_dot = (sat_pp * raw_dot * a1r
                  + sat_p * (kxe_dot * ye + kxe * ye_dot + P1 * s + vb * td * c * psie_dot))
        z_vt_dot = K_vt - a1 * z_w
        vt_ddot = (alpha_vt_ddot - a1_dot * z_w - a1 * z_w_dot
                   + (one_lam * xe_dot - g.k_vt * z_vt_dot) / m_u)

        # --- beta_ddot = Q - f (m_u/m_v) r_dot; solve r_dot (as eqs. 5.25, 5.27) -------
        udot = vt_dot * cb - v * betadot
        vdot = vt_dot * sb + u * betadot
        gu = b0u + b1u * vt_dot
        dv_dot = -mdl.Y_vv * (1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)) * vdot
        gu_dot0 = (((-m_u * udot * r - dv_dot * v - d_v * vdot) / m_v
                    - vt_ddot * sb - vt_dot * cb * betadot) / u_s
                   - gu * udot / u_s)
        # (5.36), beta_d = 0
        betaddot_f = -kb * betadot
        Q = fp * vt_dot * (gu - betadot_f) + f * gu_dot0 + (1.0 - f) * betaddot_f
        r_dot = (wW_dot - Q) / (1.0 - f * ratio)
        betaddot = Q - f * ratio * r_dot

        # --- forces (5.58, 5.61, 5.62, 5.32, 5.64) -------------------------------------
        # (5.30), re-derived from (5.28) (the extracted text is garbled)
        f_vt = ((m_v / m_u - m_u / m_v) * vt * r * sb * cb
                - (d_u / m_u * cb * cb + d_v / m_v * sb * sb) * vt)
        f_beta = (-(m_v / m_u * sb * sb + m_u / m_v * cb * cb) * r
                  + (d_u / m_u - d_v / m_v) * sb * cb)
        # (5.31)
        tau_vt = vt_dot - f_vt
        tb_f = betadot_f - f_beta
        # (5.58)
        tau_u_under = m_u * tau_vt / cb
        # (5.32), (5.62)
        tau_u_full = m_u * cb * tau_vt - m_u * vt * sb * tb_f
        tau_v_full = m_v * sb * tau_vt + m_v * vt * cb * tb_f
        tau_u = f * tau_u_under + (1.0 - f) * tau_u_full
        # (5.64), tau_v1 = 0
        tau_v = (1.0 - f) * tau_v_full
        # (5.61)
        tau_r = m_r * r_dot - m_uv * u * v + d_r * r
        tau_beta = f * (-tau_vt * sb / u_s) + (1.0 - f) * tb_f

        V = lyapunov_kinematic(xe, ye, psie, tau, taud, g)
        V_dyn = V + 0.5 * (m_u * z_vt * z_vt + m_r * z_w * z_w)
        tau_new = tau + taudot * dt

        out = ControlOutput(
            tau_u=tau_u, tau_v=tau_v, tau_r=tau_r,
            xe=xe, ye=ye, psie=psie,
            path_param=tau_new, path_param_ref=taud,
            lyapunov=V, u_cmd=alpha_vt, r_cmd=r_c, beta_dot=betadot,
            extras={
                "Phi_e": Phi, "tau_dot": taudot, "z_vt": z_vt, "z_w": z_w, "V_dyn": V_dyn,
                "vt_dot": vt_dot, "r_dot": r_dot, "beta_ddot": betaddot, "f": f,
                "tau_vt": tau_vt, "tau_beta": tau_beta, "A1": A1,
                "course_rate": wW, "vt_ddot": vt_ddot, "course_accel": wW_dot,
            },
        )
        return out, AUVPTMemory(tau_new)

    # ------------------------------------------------------------------------------
    def _step_robust(self, state: VehicleState, path: Path, ref: Reference,
                     memory: AUVPTMemory, dt: float) -> tuple[ControlOutput, AUVPTMemory]:
        """The ROBUST variant of :meth:`step` (docs/robust-laws.md, "Path tracking").

        The PT target's law is the thesis's (5.50), (5.54), ``tau_dot = tau_d_dot -
        k_v tanh(Phi_e)``, with Phi_e written in the target's Serret-Frenet frame (the
        same number: ``vbar (xe cos psi_e + ye sin psi_e)`` of (5.50) is
        ``-vbar xe_F``). The vehicle follows the path at the PT target as the robust path
        following does (helmsman LOS, course -> sway -> yaw rate, command filters), and
        its speed makes the along-track error to the target decay:
        ``vt_c cos psi_e = s_dot - k_x tanh(xe_F)``, clipped to the speed range.
        """
        g = self.gains
        mdl = self.model
        m_u, m_v, m_r, m_uv = self._c
        lam = g.lam
        one_lam = 1.0 - lam
        lim = self._limits
        vmax = lim.speed_max_m_s if g.speed_max_m_s is None else g.speed_max_m_s
        W = lim.yaw_rate_max(state.u) if g.yaw_rate_max_rad_s is None else g.yaw_rate_max_rad_s
        vmin = g.speed_min_m_s
        L = mdl.length_m

        x, y, psi, u, v, r = state.x, state.y, state.psi, state.u, state.v, state.r
        tau = memory.tau
        taud, td = ref.tau_d, ref.tau_d_dot
        xF, yF, x1, y1, x2, y2, x3, y3 = path.scalar_derivatives(tau)[:8]
        psiF, ub, wb, cc, gc, _ubp, _wbp = frame(x1, y1, x2, y2, x3, y3)
        cF, sF = x1 / ub, y1 / ub

        # --- Frenet errors at the PT target, course error -----------------------------
        vt = math.hypot(u, v)
        beta = math.atan2(v, u) if vt > 0.0 else 0.0
        cb = math.cos(beta)
        dx, dy = x - xF, y - yF
        xe = cF * dx + sF * dy
        ye = -sF * dx + cF * dy
        psie = _wrap(psi + beta - psiF)
        cpe, spe = math.cos(psie), math.sin(psie)

        # --- PT target (5.50), (5.54) ---------------------------------------------------
        Phi = one_lam * (-ub * xe - psie * wb / g.gamma) + lam * g.k_tau * (tau - taud)
        taudot = td - g.k_v * math.tanh(Phi)
        s_dot = ub * taudot

        # --- on-board current estimate in the target's frame (autopilot.current) ---------
        c_n, c_e = state.current_n_m_s, state.current_e_m_s
        vc_t, vc_n = in_path_frame(c_n, c_e, cF, sF) if (c_n or c_e) else (0.0, 0.0)

        # --- speed: the along-track error to the target decays (bounded, 4.32) -----------
        # xe_dot = -s_dot (1 - cc ye) + vt cos psi_e + V_t: the water-relative speed makes
        # up what the along-path current does not
        raw = (s_dot - vc_t - g.k_x * math.tanh(xe)) / (cpe if cpe > 0.5 else 0.5)
        vt_c = vmin if raw < vmin else (vmax if raw > vmax else raw)

        # --- course: helmsman LOS in the target's frame (5.3) ---------------------------
        Delta = 2.0 * L
        ye_dot = -cc * s_dot * xe + vt * spe + vc_n
        psilos, psilos_dot = los_angle(ye, ye_dot, Delta, 0.0)
        if c_n or c_e:      # crab angle: the course over ground on the LOS (autopilot.current)
            d_c, d_c_dot = crab_angle(vc_t, vc_n, psilos, psilos_dot, cc * s_dot,
                                      vt if vt > 0.05 else 0.05, 0.0)
            psilos, psilos_dot = psilos + d_c, psilos_dot + d_c_dot
        e = psie - psilos
        # the course loop kept twice as slow as the sway loop that turns the course
        # (time-scale separation; docs/robust-laws.md): min(k_psi, k_sway / 2)
        k_course = g.k_psi if g.k_psi < 0.5 * g.k_sway else 0.5 * g.k_sway
        # feedback part of the course rate (filtered: its rate is the feed-forward of the
        # sway reference) and the path's own turn at the target, exact (section 5.1)
        w_fb = psilos_dot - k_course * e
        w_ff = wb * taudot                                  # cc s_dot

        # --- surge: total speed vt_c at the measured side-slip ------------------------------
        d_u = -mdl.X_u - mdl.X_uu * abs(u)
        d_v = -mdl.Y_v - mdl.Y_vv * abs(v)
        d_r = -mdl.N_r - mdl.N_rr * abs(r)
        f, fp = self.transition(vt)
        bdot_c = -g.k_beta * beta                          # (5.33), beta_d = 0
        vt_s = vt if vt > 0.05 else 0.05
        u_s = u if u > 0.05 else 0.05
        vdot_u = -(m_u * u * r + d_v * v) / m_v

        # --- filters' state: (w_c, w_c_dot, v_ref, 0, u_c, u_c_dot) --------------------------
        filt = memory.filt
        if filt is None:        # start on the measured course rate and sway: no step
            w0 = r + f * (u * vdot_u) / (vt_s * vt_s) + (1.0 - f) * bdot_c - w_ff
            filt = (W if w0 > W else (-W if w0 < -W else w0), 0.0, v, 0.0, u, 0.0)
        u_c, u_c_dot = filt[4], filt[5]
        udot = u_c_dot - (g.k_vt / m_u) * (u - u_c)
        tau_u = m_u * udot - m_v * v * r + d_u * u

        # --- sway (fully actuated / transition) ---------------------------------------------
        bdot_u = (u * vdot_u - v * udot) / (vt_s * vt_s)
        if f < 1.0:
            cbs = cb if cb > 1e-3 else 1e-3
            tau_v = (1.0 - f) * (m_v * vt_s / cbs) * (bdot_c - bdot_u)   # (5.35), (5.64)
            TV = lim.sway_force_max_n
            if tau_v > TV or tau_v < -TV:
                # the sway force the thrusters make (INFANTE's tunnel: 246 N): the side-slip
                # rate is then that of the blend with f' = 1 - a (1 - f), a = TV/|tau_v|
                a = TV / abs(tau_v)
                tau_v *= a
                f, fp = 1.0 - a * (1.0 - f), a * fp
        else:
            tau_v = 0.0
        bdot = f * bdot_u + (1.0 - f) * bdot_c

        # --- tau_ddot for the feed-forward's rate (5.54 differentiated at the state) ------
        omega = r + bdot
        xe_dot = -s_dot * (1.0 - cc * ye) + vt * cpe
        psie_dot = omega - cc * s_dot
        th = math.tanh(Phi)
        Phi_dot = (one_lam * (-_ubp * taudot * xe - ub * xe_dot
                              - (psie_dot * wb + psie * _wbp * taudot) / g.gamma)
                   + lam * g.k_tau * (taudot - td))
        tau_ddot = ref.tau_d_ddot - g.k_v * (1.0 - th * th) * Phi_dot

        # --- course-rate command and its rate -------------------------------------------------
        w_raw = w_ff + filt[0]
        if w_raw > W:
            w_cmd, w_dot = W, 0.0
        elif w_raw < -W:
            w_cmd, w_dot = -W, 0.0
        else:
            w_cmd = w_raw
            w_dot = _wbp * taudot * taudot + wb * tau_ddot + filt[1]

        # --- yaw channel: sway reference -> yaw rate (autopilot.sway_reference) -------------
        v_ref = filt[2]
        A = g.sway_accel_max_m_s2
        u_c_ddot = filter_accel(u_c, u_c_dot, vt_c * cb, g.filter_omega_rad_s, g.filter_zeta,
                                vmax, g.surge_accel_max_m_s2)
        a_u_dot = u_c_ddot - (g.k_vt / m_u) * (udot - u_c_dot)
        vrd, vrdd, g_v = sway_ref_rates(mdl, u_s, udot, v_ref, w_cmd, w_dot, A, a_u_dot)
        r_u, r_u_dot = yaw_reference(mdl, u_s, udot, v, r, tau_v, v_ref, vrd, vrdd, g.k_sway)
        if f < 1.0:
            r_f = w_cmd - bdot_c
            r_d = f * r_u + (1.0 - f) * r_f
            r_d_dot = (f * r_u_dot + (1.0 - f) * (w_dot + g.k_beta * bdot)
                       + fp * udot * (r_u - r_f))
        else:
            r_d, r_d_dot = r_u, r_u_dot
        if r_d > W:
            r_d, r_d_dot = W, 0.0
        elif r_d < -W:
            r_d, r_d_dot = -W, 0.0
        R = g.yaw_accel_max_rad_s2
        r_d_dot = R if r_d_dot > R else (-R if r_d_dot < -R else r_d_dot)
        k_r = g.k_w / m_r if g.k_r is None else g.k_r
        z_w = r - r_d
        tau_r = m_r * (r_d_dot - k_r * z_w) - m_uv * u * v + d_r * r

        # --- advance the memory -----------------------------------------------------
        if dt > 0.0:
            w_c, w_c_dot = filter_step(filt[0], filt[1], w_fb, dt, g.filter_omega_rad_s,
                                       g.filter_zeta, W, g.course_accel_max_rad_s2)
            v_ref = advance_sway_ref(mdl, u_s, udot, v_ref, w_cmd, w_dot, g_v, dt, A, a_u_dot,
                                     vrd)
            u_c, u_c_dot = filter_step(u_c, u_c_dot, vt_c * cb, dt, g.filter_omega_rad_s,
                                       g.filter_zeta, vmax, g.surge_accel_max_m_s2)
            filt = (w_c, w_c_dot, v_ref, 0.0, u_c, u_c_dot)
        V = (0.5 * one_lam * (xe * xe + ye * ye + e * e / g.gamma)
             + 0.5 * lam * g.k_tau * (tau - taud) ** 2)
        z_vt = vt - vt_c
        tau_new = tau + taudot * dt
        out = ControlOutput(
            tau_u=tau_u, tau_v=tau_v, tau_r=tau_r, xe=xe, ye=ye, psie=psie,
            path_param=tau_new, path_param_ref=taud, lyapunov=V, u_cmd=vt_c, r_cmd=r_d,
            beta_dot=bdot,
            extras={
                "Phi_e": Phi, "tau_dot": taudot, "z_vt": z_vt, "z_w": z_w,
                "V_dyn": V + 0.5 * (m_u * z_vt * z_vt + m_r * z_w * z_w), "f": f,
                "A1": w_cmd, "psi_los": psilos, "r_d": r_d, "v_d": v_ref, "r_d_dot": r_d_dot,
                "v_ref_dot": vrd, "v_ref_ddot": vrdd, "w_dot": w_dot,
            },
        )
        return out, AUVPTMemory(tau=tau_new, filt=filt)
