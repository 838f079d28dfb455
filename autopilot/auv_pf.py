"""AUV path following with helmsman LOS guidance and model-based side-slip (thesis sec. 5.1).

The law of X. Xiang's thesis, eqs. (5.1), (5.2), ... (5.40), for the horizontal-plane AUV model
(5.10)/(5.28): a virtual target runs along the path (5.16), the course
``psi_W = psi + beta`` is steered onto a line-of-sight angle in the target's
Serret-Frenet frame (5.3), (5.5), and a backstepping stage turns the kinematic yaw-rate
command into a surge force and a yaw torque (5.11), (5.12), (5.13), (5.14), (5.16). The side-slip rate and
acceleration are computed from the model (5.18), (5.19), ... (5.27), never measured. A sway force is
added when the vehicle is fully actuated (5.28), (5.30), ... (5.36), and blended in and out with the
speed (5.38), (5.40).

Errors and kinematic stage (5.1), (5.2), (5.3), (5.5), (5.7)
--------------------------------------
``[xe, ye] = R(psi_F)^T [x - x_F, y - y_F]``, ``psi_e = psi + beta - psi_F`` (5.1), with
``(x_F, y_F, psi_F)`` the virtual target on the path. With ``e = psi_e - psi_los`` and the
look-ahead ``Delta = 2L - L tanh(k0 |cc|)`` (5.5)::

    s_dot   = k1 xe + vt cos psi_e                                     (5.16)
    omega_d = psilos_dot - ye vt S(psi_e, psi_los) - k2 e + cc s_dot   (course-rate command, 5.7)
    r_d     = omega_d - beta_dot                                       (5.9, 5.12)

where ``S(a, b) = (sin a - sin b)/(a - b)``, evaluated as ``cos((a+b)/2) sinc((a-b)/2)``
so that it is smooth at ``a = b``. The path is parameterized by tau (not arc length): the
target's parameter obeys ``tau_dot = s_dot / ubar``.

Dynamic stage (5.11), (5.12), (5.13), (5.14), (5.16)::

    tau_u = m_u (u_d_dot - k4 (u - u_d)) - m_v v r + d_u u
    rdot  = r_d_dot - k3 (r - r_d) - e                                 (5.14)
    tau_r = m_r rdot - m_uv u v + d_r r
    V2    = (xe^2 + ye^2 + e^2 + (r - r_d)^2) / 2                      (5.13)
    V2dot = -k1 xe^2 - k2 e^2 - vt ye^2 / sqrt(ye^2 + Delta^2) - k3 (r - r_d)^2   eq. 5.15

How the implicit side-slip equation is solved (5.21), (5.22), (5.24), (5.25), (5.27)
----------------------------------------------------------
Underactuated, the sway equation gives ``vdot = -(m_u u r + d_v v)/m_v``, hence (5.18)
``beta_dot = (u vdot - v udot)/vt^2 = beta_dot_0 - (m_u/m_v) cos^2(beta) r`` depends on
the yaw rate, and ``beta_ddot`` (5.19), (5.20) depends on ``rdot`` in the same way. Two
closed forms follow, both with the denominator ``c = 1 - (m_u/m_v) cos^2 beta``:

* ``r_d`` of (5.12) is evaluated at the *measured* r (this keeps eq. 5.15 exact). The yaw
  rate at which ``r = r_d`` holds is the fixed point ``alpha_r = (omega_d - beta_dot_0)/c``
  (5.24), (5.27). It is the yaw rate the dynamic stage drives r to (``r - r_d =
  c (r - alpha_r)``), so it is the kinematic command reported as ``r_cmd``: a kinematic
  plant that sets ``r := r_cmd`` has ``r = r_d`` exactly.
* (5.14) with ``r_d_dot = omega_d_dot - beta_ddot(rdot)`` is linear in rdot and gives
  ``rdot = [omega_d_dot - beta_ddot_0 - k3 (r - r_d) - e] / c`` (5.25).

``c >= 1 - m_u/m_v > 0`` for a stern-dominant vehicle (checked when the controller is
built: :meth:`AUVParams.check_stern_dominant`), so nothing divides by zero. But for
SIRENE ``1 - m_u/m_v = 20/4310 = 0.0046`` at ``beta = 0``: with ``m_u ~ m_v`` a yaw rate
barely turns the velocity (the course turns through the sway drag ``d_v v``, i.e. only
once there is side-slip), and the exact law buys course rate with ``1/c`` = 217 times
as much yaw acceleration. Measured on the thesis's case 1 (tests/test_auv_pf.py):

* law (5.12) (``YawRateLaw.LYAPUNOV``): in continuous time V2 decreases and the errors
  converge, but the yaw rate peaks at ~100 rad/s and the side-slip at 1.02 rad; no
  sampled loop (zero-order hold) down to 1 kHz survives the run;
* law (5.21) (``YawRateLaw.CASCADE``, the thesis's own side-slip computation): converges
  when sampled at 200 Hz (diverges at 100 and 50 Hz), with up to 4.2 MN m of yaw torque
  and 10 rad/s of yaw rate in the transient.

With INFANTE (m_u/m_v = 0.60) both laws run at 50 Hz with moderate commands.

The two yaw-rate laws: (5.12) keeps the cross term ``-ye vt S`` of the Lyapunov design,
so that V2 decreases exactly as eq. 5.15 says; the thesis's (5.21), (5.22), (5.24), (5.25), (5.27) drop it (a
cascade / LaSalle argument), which removes a course-rate demand that grows with
``|ye| vt`` and makes the transient far milder. The thesis's eq. 5.26 also writes
``k3 (r - alpha_r)`` where ``k3 (r - r_d) = k3 c (r - alpha_r)`` keeps eq. 5.15: the latter
is used for both laws.

``SideSlip.ZERO_BETA_DDOT`` sets ``beta_ddot = 0`` in ``r_d_dot`` (the simplification
the thesis warns against); ``beta_dot`` is still model-based.

Full actuation and the transition (5.28), (5.30), ... (5.40)
-----------------------------------------------
Fully actuated, beta is commanded to ``beta_d`` (5.33):
``tau_beta = -f_beta + betad_dot - k5 (beta - beta_d)``, so
``beta_dot = betad_dot - k5 (beta - beta_d)`` and ``beta_ddot = betad_ddot + k5^2 (beta -
beta_d)`` (5.36). ``tau_u`` is the same surge law as underactuated (the total-speed
variant eq. 5.41 is not used: it would change tau_u between the modes and break the blend),
and ``tau_v`` follows from (5.31)/(5.32) given tau_u and tau_beta, i.e. (5.35)::

    tau_v2 = m_v (vt tau_beta + sin(beta) tau_u / m_u) / cos(beta)
           = (m_v vt / cos beta) (beta_dot_c - beta_dot_under)

with ``beta_dot_c`` the commanded and ``beta_dot_under`` the underactuated side-slip rate.
The desired side-slip is a constant ``beta_d`` (gain, default 0: at low speed the vehicle
points where it goes; the thesis leaves beta_d free), so ``betad_dot = betad_ddot = 0``.

Transition: ``tau_v = f tau_v1 + (1 - f) tau_v2`` with ``tau_v1 = 0`` and
``f = transition_factor(vt, vt1, vt2, k_vt)`` (5.38), (5.40). The side-slip rate is then
exactly the blend ``beta_dot = f beta_dot_under + (1 - f) beta_dot_c``, and the
``beta_ddot`` used in ``r_d_dot`` is the same blend of the two accelerations (5.19) and
(5.36): ``beta_ddot = f d/dt(beta_dot_under) + (1 - f) d/dt(beta_dot_c)``. The implicit
``rdot`` then has the denominator ``1 - f (m_u/m_v) cos^2 beta``, which tends to 1 at low
speed. ``UNDER`` is ``f = 1``, ``FULL`` is ``f = 0``; every quantity is continuous in f,
so no command jumps.

What the blend leaves out, on purpose: the exact time derivative of beta_dot also has
``f_dot (beta_dot_under - beta_dot_c)`` with ``f_dot = (df/dvt) vt_dot``. The factor
(5.38) is an arcsine, whose slope is infinite at both ends of the band (at vt1 and vt2
for k_vt = 1), so that term, and tau_r with it, has an integrable but unbounded spike
each time the speed enters or leaves the band (measured on a straight-line speed ramp
at 50 Hz: a 13.5 kN m step of tau_r in one period at vt2 with the term, 0.7 kN m
without). Without it, eq. 5.15 holds exactly outside the band and, inside it, up to the
added term ``+(r - r_d) f_dot (beta_dot_under - beta_dot_c)``. The remaining cusp is of
square-root type (``1 - f ~ sqrt(vt2 - vt)``), so the per-period change of the commands
shrinks with the control period instead of staying a jump.

Geometry: the step takes the path's derivatives up to order 4 in one call
(:meth:`Path.derivatives`), because ``r_d_dot`` needs ``d^2 cc/dt^2`` (through the
helmsman's ``Delta_ddot``). Everything else is scalar ``math``.

Singularities kept away: ``vt`` is floored at ``gains.vt_min_m_s`` where it divides
(the propositions assume ``vt >= vt_min > 0``); ``cos beta`` is floored at 1e-3 in
(5.35) (``beta = pi/2`` means ``u = 0``, excluded by ``u_d > 0``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from .current import add_current, crab_angle, in_path_frame
from .frenet import curvature_rates, frame, frenet_error_rates
from .frozen import fast_init
from .guidance import los_angle, los_lookahead
from .law_variant import LawVariant, motion_limits
from .models import AUVParams
from .paths import Path
from .transition import Actuation, Blend, transition_factor
from .command_filter import filter_step
from .sway_reference import advance_sway_ref, sway_ref_rates, yaw_reference
from .yaw_chain import advance, yaw_moment
from .types import ControlOutput, Reference, VehicleState

__all__ = ["YawRateLaw", "SideSlip", "AUVPFGains", "AUVPFMemory", "AUVPathFollowing"]

_TWO_PI = 2.0 * math.pi
_ROBUST = LawVariant.ROBUST
_COS_BETA_MIN = 1e-3


def _sway_force_lp(mdl, d_s: float, d_f: float, v_c: float, dt: float) -> float:
    """The sway-force estimate ``d_s`` low-passed into ``d_f`` over ``dt`` at the sway's
    own pole at the commanded sway ``v_c``, ``D'(v_c)/m_v`` (floored at 0.01 1/s): the
    steady turn's sway answers ``d_f`` with the gain ``1/D'``, so this bandwidth keeps
    the loop estimate -> sway -> yaw rate -> estimate below 1 (docs/robust-laws.md
    section 4.1)."""
    if not (d_s or d_f):
        return 0.0
    av = v_c if v_c >= 0.0 else -v_c
    k_lp = (-mdl.Y_v - 2.0 * mdl.Y_vv * av) / mdl.m_v
    return d_f + (d_s - d_f) * (1.0 - math.exp(-(k_lp if k_lp > 0.01 else 0.01) * dt))


class YawRateLaw(Enum):
    """Which kinematic yaw-rate command the backstepping stage tracks."""

    #: r_d of (5.9)/(5.12), with the cross term ``-ye vt S(psi_e, psi_los)``: the
    #: Lyapunov derivative eq. 5.15 holds exactly.
    LYAPUNOV = "lyapunov"
    #: alpha_r of (5.21), which the thesis uses for its side-slip computation
    #: (5.22), (5.24), (5.25), (5.27): the cross term is dropped (cascade / LaSalle argument of sec.
    #: 5.1.3), so eq. 5.15 holds only up to the term ``ye vt S e``.
    CASCADE = "cascade"


class SideSlip(Enum):
    """How the side-slip acceleration in ``r_d_dot`` is obtained."""

    MODEL = "model"                    #: from the model, (5.19), (5.20), ... (5.27) (or (5.36) when fully actuated)
    ZERO_BETA_DDOT = "zero_beta_ddot"  #: beta_ddot = 0 (the simplification of sec. 5.1.3)


def _gain_positive(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{name}: expected a number, got {type(value).__name__} {value!r}")
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class AUVPFGains:
    """Gains of the AUV path-following law (Table 5.3 and sec. 5.1.4).

    Parameters
    ----------
    k0 : float
        Helmsman curvature gain of (5.5), in m (it multiplies the curvature |cc|, 1/m).
        Table 5.3: 0.1.
    k1 : float
        Along-track gain of the virtual target (5.16), 1/s. Table 5.3: 0.5.
    k2 : float
        Course-error gain (5.7), 1/s. Table 5.3: 0.1.
    k3 : float
        Yaw-rate error gain (5.14), 1/s. Table 5.3: 0.1.
    k4 : float
        Surge-speed error gain (5.11), 1/s. Table 5.3: 0.1.
    k5 : float
        Side-slip gain of the fully actuated law (5.33), 1/s. Not in the thesis; 0.5
        makes beta settle in a few seconds without large sway forces.
    vt1_m_s, vt2_m_s : float
        Transition speeds of (5.38), m/s, ``0 < vt1 < vt2``: fully actuated below
        vt1, underactuated above vt2 (k_vt = 1). Not in the thesis; 0.5 and 1.0 m/s
        (lateral tunnel thrusters lose most of their effect near 1 m/s).
    k_vt : float
        Steepness of the transition factor (5.38), > 0. 1 spans [vt1, vt2] exactly.
    beta_d : float
        Desired side-slip (rad, |beta_d| < pi/2) when the sway force acts; constant, so
        ``betad_dot = betad_ddot = 0``. 0: no side-slip at low speed.
    lookahead_m : float or None
        L of (5.5) in m; ``None`` uses the model's length (thesis: L = 4 m, SIRENE's).
    vt_min_m_s : float
        Floor on the total speed where it divides (beta_dot, vt_dot), m/s.
    yaw_rate_law : YawRateLaw
        The yaw-rate command: (5.12) (default, V2 of (5.13) decreases as eq. 5.15) or the
        thesis's simplified (5.21).
    side_slip : SideSlip
        Model-based beta_ddot (default) or beta_ddot = 0.
    actuation : Actuation
        UNDER (tau_v = 0), FULL (beta commanded) or TRANSITION (blended with f(vt)).
    blend : Blend
        Shape of the transition factor: the C1 smoothstep (default) or the thesis's
        arcsine (5.38) (:mod:`autopilot.transition`).
    variant : LawVariant
        ``ROBUST`` (default: bounded, command-filtered yaw-rate command, side-slip rate
        low-passed; docs/robust-laws.md) or ``THESIS`` (the literal law, (5.12), (5.16),
        (5.21), (5.25), (5.27)).
    yaw_rate_max_rad_s : float or None
        ROBUST: bound of the yaw-rate command, rad/s; ``None``: the largest steady turn
        at the current surge speed that the default thrusters hold with at most 1 rad of
        side-slip (:func:`autopilot.law_variant.motion_limits`).
    yaw_accel_max_rad_s2 : float
        ROBUST: rate limit of the command filter (yaw acceleration asked), rad/s^2.
    filter_omega_rad_s, filter_zeta : float
        ROBUST: natural frequency (rad/s) and damping of the yaw-rate command filter.
    sway_accel_max_m_s2 : float
        ROBUST: rate limit of the sway command filter, m/s^2.
    k_v : float
        ROBUST: sway error gain, 1/s: the yaw rate is the virtual control that makes the
        sway follow the sway of a steady turn at the commanded course rate.
    k_r : float or None
        ROBUST: yaw-rate error gain, 1/s; ``None`` uses k3. Default 5: the yaw moment an
        unmodelled ``N_v u v`` makes through the sway closes a loop around the yaw channel
        whose small-gain condition ``|dN/dv| m_u u / (m_r m_v k_r k_v) < 1`` k_r = 1 misses
        on INFANTE's full model at 4 m/s (docs/robust-laws.md section 4.1).
    sway_reference : bool
        ROBUST: turn the course through the sway reference model of
        :mod:`autopilot.sway_reference` (exact course feed-forward, docs/robust-laws.md
        section 5.1) instead of the steady-turn sway of :mod:`autopilot.yaw_chain`
        (default False).
    course_accel_max_rad_s2 : float
        ROBUST with ``sway_reference``: rate limit of the filtered course-rate feedback.
    """

    k0: float = 0.1
    k1: float = 0.5
    k2: float = 0.1
    k3: float = 0.1
    k4: float = 0.1
    k5: float = 0.5
    vt1_m_s: float = 0.5
    vt2_m_s: float = 1.0
    k_vt: float = 1.0
    beta_d: float = 0.0
    lookahead_m: float | None = None
    vt_min_m_s: float = 0.05
    yaw_rate_law: YawRateLaw = YawRateLaw.LYAPUNOV
    side_slip: SideSlip = SideSlip.MODEL
    actuation: Actuation = Actuation.UNDER
    blend: Blend = Blend.SMOOTHSTEP
    variant: LawVariant = LawVariant.ROBUST
    yaw_rate_max_rad_s: float | None = None
    yaw_accel_max_rad_s2: float = 0.3
    filter_omega_rad_s: float = 3.0
    filter_zeta: float = 1.0
    sway_accel_max_m_s2: float = 0.2
    k_v: float = 0.5
    k_r: float | None = 5.0
    sway_reference: bool = False
    course_accel_max_rad_s2: float = 0.3

    def __post_init__(self) -> None:
        for name in ("k0", "k1", "k2", "k3", "k4", "k5", "vt1_m_s", "vt2_m_s", "k_vt",
                     "vt_min_m_s", "yaw_accel_max_rad_s2", "filter_omega_rad_s",
                     "filter_zeta", "sway_accel_max_m_s2", "k_v", "course_accel_max_rad_s2"):
            _gain_positive(name, getattr(self, name))
        for name in ("yaw_rate_max_rad_s", "k_r"):
            if getattr(self, name) is not None:
                _gain_positive(name, getattr(self, name))
        if not isinstance(self.blend, Blend):
            raise TypeError(f"blend: expected a Blend member, got {self.blend!r}")
        if not isinstance(self.variant, LawVariant):
            raise TypeError(f"variant: expected a LawVariant member, got {self.variant!r}")
        if not self.vt2_m_s > self.vt1_m_s:
            raise ValueError(
                f"vt2_m_s: expected a value > vt1_m_s = {self.vt1_m_s!r} (5.37), "
                f"got {self.vt2_m_s!r}"
            )
        if isinstance(self.beta_d, bool) or not isinstance(self.beta_d, (int, float)):
            raise TypeError(f"beta_d: expected a number, got {type(self.beta_d).__name__} "
                            f"{self.beta_d!r}")
        if not (math.isfinite(self.beta_d) and abs(self.beta_d) < 0.5 * math.pi):
            raise ValueError(f"beta_d: expected a finite angle with |beta_d| < pi/2 rad, "
                             f"got {self.beta_d!r}")
        if self.lookahead_m is not None:
            _gain_positive("lookahead_m", self.lookahead_m)
        if not isinstance(self.yaw_rate_law, YawRateLaw):
            raise TypeError(f"yaw_rate_law: expected a YawRateLaw member, got "
                            f"{self.yaw_rate_law!r}")
        if not isinstance(self.side_slip, SideSlip):
            raise TypeError(f"side_slip: expected a SideSlip member, got {self.side_slip!r}")
        if not isinstance(self.actuation, Actuation):
            raise TypeError(f"actuation: expected an Actuation member, got {self.actuation!r}")


@fast_init
@dataclass(frozen=True, slots=True)
class AUVPFMemory:
    """Controller memory: the virtual target's path parameter.

    Attributes
    ----------
    tau : float
        Path parameter of the virtual target P (the thesis integrates its arc length s;
        here ``tau_dot = s_dot / ubar``).
    filt : tuple of 3 float or None
        ROBUST only: the command filters' state ``(r_c, r_c_dot, v_c, v_c_dot)``
        (:mod:`autopilot.yaw_chain`); ``None`` until the first period (then started from
        the measured yaw rate and sway).
    sway_lp : float
        ROBUST only: the sway-force estimate (``VehicleState.sway_force_n``, N) low-passed
        for the steady turn's sway (docs/robust-laws.md section 4.1); 0 without it.
    """

    tau: float
    filt: tuple[float, float, float, float] | None = None
    sway_lp: float = 0.0


@dataclass(frozen=True, slots=True)
class AUVPathFollowing:
    """Path following for an AUV with LOS guidance (Propositions 5.1.1-5.1.3).

    Parameters
    ----------
    model : AUVParams
        The controller's internal model (5.10)/(5.28); must be stern-dominant.
    gains : AUVPFGains
        Gains and options.

    Raises
    ------
    NotSternDominantError
        When ``model.m_u / model.m_v >= 1`` (the side-slip computation (5.25), (5.27) is
        ill-posed).
    TypeError
        When ``model`` is not an :class:`AUVParams` or ``gains`` not :class:`AUVPFGains`.
    """

    model: AUVParams
    gains: AUVPFGains = AUVPFGains()
    _limits: object = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self) -> None:
        if not isinstance(self.model, AUVParams):
            raise TypeError(f"model: expected AUVParams, got {type(self.model).__name__}")
        if not isinstance(self.gains, AUVPFGains):
            raise TypeError(f"gains: expected AUVPFGains, got {type(self.gains).__name__}")
        self.model.check_stern_dominant()
        if self.gains.variant is LawVariant.ROBUST:
            object.__setattr__(self, "_limits", motion_limits(self.model))

    # ------------------------------------------------------------------------------
    def init_memory(self, state: VehicleState, path: Path, ref: Reference,
                    tau0: float | None = None) -> AUVPFMemory:
        """Memory at the start of the task.

        Parameters
        ----------
        state, path, ref
            Initial measurement, the path, the reference (unused).
        tau0 : float, optional
            Initial parameter of the virtual target (the thesis's case 1: s(0) = 0, i.e.
            tau = 0). ``None`` projects the vehicle onto the path near
            ``clip(0, tau_min, tau_max)``.
        """
        lo, hi = path.tau_min, path.tau_max
        if tau0 is None:
            guess = min(max(0.0, lo), hi)
            tau0 = path.project(state.x, state.y, guess)
        return AUVPFMemory(tau=min(max(float(tau0), lo), hi))

    # ------------------------------------------------------------------------------
    def step(self, state: VehicleState, path: Path, ref: Reference, memory: AUVPFMemory,
             dt: float) -> tuple[ControlOutput, AUVPFMemory]:
        """One control period: forces (N, N, N m) and the kinematic commands.

        Parameters
        ----------
        state : VehicleState
            Measured pose (m, rad) and body velocities (m/s, rad/s).
        path : Path
            The path to follow.
        ref : Reference
            Desired surge speed ``u_d`` (m/s) and its derivatives ``u_d_dot``, ``u_d_ddot``.
        memory : AUVPFMemory
            The virtual target's parameter at the start of the period.
        dt : float
            Control period in s; the target's parameter is advanced over it.

        Returns
        -------
        (ControlOutput, AUVPFMemory)
            ``tau_u, tau_v, tau_r``; errors ``xe, ye, psie`` (= psi_e, course error);
            ``path_param`` = ``path_param_ref`` = the target's tau after the step;
            ``lyapunov`` = V2 (5.13); ``u_cmd`` = u_d; ``r_cmd`` = alpha_r (the yaw rate
            at which r = r_d, see the module doc); ``beta_dot`` (model-based);
            extras ``beta, beta_ddot, psi_los, f`` (transition factor, 1 = underactuated),
            ``r_d`` ((5.12) at the measured r) and ``c`` (the denominator of (5.25)).
        """
        g = self.gains
        if g.variant is _ROBUST:
            return self._step_robust(state, path, ref, memory, dt)
        mdl = self.model
        m_u = mdl.m_u
        m_v = mdl.m_v
        m_r = mdl.m_r
        m_uv = m_u - m_v
        mu_mv = m_u / m_v
        L = mdl.length_m if g.lookahead_m is None else g.lookahead_m
        k1, k2, k3, k4 = g.k1, g.k2, g.k3, g.k4

        x, y, psi, u, v, r = state.x, state.y, state.psi, state.u, state.v, state.r
        u_d, u_d_dot, u_d_ddot = ref.u_d, ref.u_d_dot, ref.u_d_ddot

        # --- Path geometry at the target (plain-math derivatives up to order 4) -----
        tau = memory.tau
        xF, yF, x1, y1, x2, y2, x3, y3, x4, y4 = path.scalar_derivatives(tau)
        psiF, ubar, cc, gc, cc_t, cc_tt, ubar_t = curvature_rates(x1, y1, x2, y2, x3, y3, x4, y4)
        cF, sF = x1 / ubar, y1 / ubar

        # --- Errors (5.1) ------------------------------------------------------------
        vt_true = math.hypot(u, v)
        beta = math.atan2(v, u) if vt_true > 0.0 else 0.0
        cb, sb = math.cos(beta), math.sin(beta)
        vt = vt_true if vt_true > g.vt_min_m_s else g.vt_min_m_s
        vt2 = vt * vt
        dx, dy = x - xF, y - yF
        xe = cF * dx + sF * dy
        ye = -sF * dx + cF * dy
        psie = (psi + beta - psiF + math.pi) % _TWO_PI - math.pi
        cpe, spe = math.cos(psie), math.sin(psie)

        # --- Surge law (5.11), (5.16) ---------------------------------------------------
        udot = u_d_dot - k4 * (u - u_d)
        uddot = u_d_ddot - k4 * (udot - u_d_dot)        # = u_d_ddot + k4^2 (u - u_d)
        d_u = float(mdl.d_u(u))
        d_v = float(mdl.d_v(v))
        d_r = float(mdl.d_r(r))
        tau_u = m_u * udot - m_v * v * r + d_u * u

        # --- Side-slip rate: underactuated (5.18), commanded (5.33), blend (5.40) --------
        vdot_u = -(m_u * u * r + d_v * v) / m_v          # sway accel. with tau_v = 0 (5.10)
        bdot_u = (u * vdot_u - v * udot) / vt2            # beta_dot_under (5.18)
        bdot_c = -g.k5 * (beta - g.beta_d)               # commanded (5.33), betad_dot = 0
        act = g.actuation
        if act is Actuation.UNDER:
            f = 1.0
        elif act is Actuation.FULL:
            f = 0.0
        else:
            f, _ = transition_factor(vt_true, g.vt1_m_s, g.vt2_m_s, g.k_vt, g.blend)
        if f < 1.0:
            cbs = cb if cb > _COS_BETA_MIN else _COS_BETA_MIN
            tau_v2 = (m_v * vt / cbs) * (bdot_c - bdot_u)  # (5.35) with (5.31)
            tau_v = (1.0 - f) * tau_v2                     # (5.40), tau_v1 = 0
        else:
            tau_v = 0.0
        vdot = vdot_u + tau_v / m_v
        beta_dot = f * bdot_u + (1.0 - f) * bdot_c
        # r enters beta_dot through bdot_u only: d beta_dot / d r = -f (m_u/m_v) u^2/vt^2.
        b_r = -f * mu_mv * u * u / vt2
        c_sd = 1.0 + b_r                                  # 1 - f (m_u/m_v) cos^2 beta > 0
        vt_dot = (u * udot + v * vdot) / vt

        # --- Kinematic stage (5.3), (5.5), (5.7), (5.16) ------------------------------------------
        # s_dot (5.16) and the error rates (5.2)
        s_dot, xe_dot, ye_dot, psie_dot = frenet_error_rates(k1, cc, xe, ye, vt_true, cpe, spe,
                                                             r + beta_dot)
        c_n, c_e = state.current_n_m_s, state.current_e_m_s    # on-board estimate
        if c_n or c_e:      # the current in the error kinematics (autopilot.current)
            vc_t, vc_n = in_path_frame(c_n, c_e, cF, sF)
            s_dot, xe_dot, ye_dot, psie_dot = add_current(s_dot, xe_dot, ye_dot, psie_dot,
                                                          cc, xe, ye, vc_t, vc_n)
        tau_dot = s_dot / ubar
        cc_dot = cc_t * tau_dot
        s_ddot = k1 * xe_dot + vt_dot * cpe - vt_true * spe * psie_dot
        tau_ddot = (s_ddot - ubar_t * tau_dot * tau_dot) / ubar
        cc_ddot = cc_tt * tau_dot * tau_dot + cc_t * tau_ddot
        ye_ddot = (-(cc_dot * s_dot + cc * s_ddot) * xe - cc * s_dot * xe_dot
                   + vt_dot * spe + vt_true * cpe * psie_dot)

        Delta, Delta_dot = los_lookahead(cc, gc, s_dot, L, g.k0)
        a_th = math.tanh(g.k0 * abs(cc))
        sech2 = 1.0 - a_th * a_th
        sgn_cc = 1.0 if cc > 0.0 else (-1.0 if cc < 0.0 else 0.0)
        a_dot = g.k0 * sgn_cc * cc_dot
        Delta_ddot = -L * (sech2 * g.k0 * sgn_cc * cc_ddot - 2.0 * sech2 * a_th * a_dot * a_dot)
        psilos, psilos_dot = los_angle(ye, ye_dot, Delta, Delta_dot)
        Nl = -ye_dot * Delta + ye * Delta_dot
        Dl = Delta * Delta + ye * ye
        Nl_dot = -ye_ddot * Delta + ye * Delta_ddot
        Dl_dot = 2.0 * (Delta * Delta_dot + ye * ye_dot)
        psilos_ddot = (Nl_dot * Dl - Nl * Dl_dot) / (Dl * Dl)
        if c_n or c_e:      # crab angle: the course over ground on the LOS (autopilot.current)
            d_c, d_c_dot = crab_angle(vc_t, vc_n, psilos, psilos_dot, cc * s_dot, vt, vt_dot)
            psilos, psilos_dot = psilos + d_c, psilos_dot + d_c_dot

        e = psie - psilos
        e_dot = psie_dot - psilos_dot
        # A of (5.24); minus ye vt S below (LYAPUNOV) it is the course-rate command (5.7)
        omega_d = psilos_dot - k2 * e + cc * s_dot
        omega_d_dot = psilos_ddot - k2 * e_dot + cc_dot * s_dot + cc * s_ddot
        if g.yaw_rate_law is YawRateLaw.LYAPUNOV:
            # S = (sin psie - sin psilos)/(psie - psilos) = cos(m) sinc(h), m, h the half
            # sum and half difference: smooth at psie = psilos.
            hm = 0.5 * (psie + psilos)
            hh = 0.5 * e
            if abs(hh) > 1e-4:
                sinc_h = math.sin(hh) / hh
                dsinc_h = (hh * math.cos(hh) - math.sin(hh)) / (hh * hh)
            else:
                h2 = hh * hh
                sinc_h = 1.0 - h2 / 6.0
                dsinc_h = -hh / 3.0 + hh * h2 / 30.0
            chm = math.cos(hm)
            S = chm * sinc_h
            S_dot = (-math.sin(hm) * sinc_h * 0.5 * (psie_dot + psilos_dot)
                     + chm * dsinc_h * 0.5 * e_dot)
            omega_d -= ye * vt_true * S
            omega_d_dot -= ye_dot * vt_true * S + ye * vt_dot * S + ye * vt_true * S_dot

        # (5.21) instead of (5.12) with YawRateLaw.CASCADE (omega_d without the cross term)
        # (5.9): the kinematic yaw-rate command is the course rate minus beta_dot
        r_d = omega_d - beta_dot                          # (5.12) at the measured r
        alpha_r = (omega_d - (beta_dot - b_r * r)) / c_sd  # fixed point r = r_d (5.27)
        z = r - r_d

        # --- Side-slip acceleration (5.19), (5.20), (5.36), blended --------------------------
        if g.side_slip is SideSlip.MODEL:
            # d/dt of bdot_u = (u vdot_u - v udot)/vt^2, without its rdot term (b_r rdot).
            d_v_dot = float(mdl.d_v_dot(v, vdot))
            # (5.20), without its rdot term
            vdot_u_dot0 = -(m_u * udot * r + d_v_dot * v + d_v * vdot) / m_v
            n_dot0 = udot * vdot_u + u * vdot_u_dot0 - vdot * udot - v * uddot
            # (5.19)
            bddot_u0 = (n_dot0 - bdot_u * 2.0 * (u * udot + v * vdot)) / vt2
            bddot_c = -g.k5 * beta_dot                     # (5.36): betad_dot = betad_ddot = 0
            bddot0 = f * bddot_u0 + (1.0 - f) * bddot_c   # blend; no f_dot term (module doc)
            # (5.14) with B of (5.22) = omega_d_dot - k3 (r - r_d) - e
            rdot = (omega_d_dot - bddot0 - k3 * z - e) / c_sd       # (5.25)
            beta_ddot = bddot0 + b_r * rdot
        else:
            beta_ddot = 0.0
            # (5.14), beta_ddot = 0
            rdot = omega_d_dot - k3 * z - e
        tau_r = m_r * rdot - m_uv * u * v + d_r * r

        V2 = 0.5 * (xe * xe + ye * ye + e * e + z * z)

        # --- Advance the virtual target (second order in dt) ---------------------------
        tau_new = tau + tau_dot * dt + 0.5 * tau_ddot * dt * dt
        if tau_new < path.tau_min:
            tau_new = path.tau_min
        elif tau_new > path.tau_max:
            tau_new = path.tau_max

        out = ControlOutput(
            tau_u, tau_v, tau_r, xe, ye, psie, tau_new, tau_new, V2, u_d, alpha_r, beta_dot,
            {"beta": beta, "beta_ddot": beta_ddot, "psi_los": psilos, "f": f, "r_d": r_d,
             "c": c_sd, "s_dot": s_dot, "tau_dot": tau_dot},
        )
        return out, AUVPFMemory(tau_new)

    # ------------------------------------------------------------------------------
    def _step_robust(self, state: VehicleState, path: Path, ref: Reference,
                     memory: AUVPFMemory, dt: float) -> tuple[ControlOutput, AUVPFMemory]:
        """The ROBUST variant of :meth:`step` (docs/robust-laws.md, section "Path following").

        Same errors, virtual target (5.16), helmsman LOS (5.3), (5.5) and course-rate
        command (5.7) as the thesis. Then, instead of cancelling the side-slip rate
        exactly (which divides by ``1 - (m_u/m_v) cos^2 beta``, 0.0046 for SIRENE):

        * ``r_d = sat_W(omega_d - beta_dot_f)``, with ``beta_dot_f`` the model's side-slip
          rate (at the measured state, blended with f) through a first-order low-pass of
          time constant ``beta_dot_filter_s``; W = ``yaw_rate_max_rad_s``;
        * ``(r_c, r_c_dot)`` = the command filter of r_d (rate limit
          ``yaw_accel_max_rad_s2``), so that r_d is never differentiated;
        * ``tau_r = m_r (r_c_dot - k_r (r - r_c)) - m_uv u v + d_r r``.

        Surge (5.11) and sway (5.35), (5.40) are the thesis's.
        """
        g = self.gains
        mdl = self.model
        m_u = mdl.m_u
        m_v = mdl.m_v
        m_r = mdl.m_r
        L = mdl.length_m if g.lookahead_m is None else g.lookahead_m
        k1, k2, k4 = g.k1, g.k2, g.k4
        k_r = g.k3 if g.k_r is None else g.k_r
        W = g.yaw_rate_max_rad_s
        if W is None:
            W = self._limits.yaw_rate_max(state.u)

        x, y, psi, u, v, r = state.x, state.y, state.psi, state.u, state.v, state.r
        u_d, u_d_dot = ref.u_d, ref.u_d_dot

        # --- path geometry at the target (orders 1-3 suffice: nothing is differentiated)
        tau = memory.tau
        xF, yF, x1, y1, x2, y2, x3, y3 = path.scalar_derivatives(tau)[:8]
        psiF, ubar, _wb, cc, gc, _ubp, _wbp = frame(x1, y1, x2, y2, x3, y3)
        cF, sF = x1 / ubar, y1 / ubar

        # --- errors (5.1) ------------------------------------------------------------
        vt_true = math.hypot(u, v)
        beta = math.atan2(v, u) if vt_true > 0.0 else 0.0
        cb = math.cos(beta)
        vt = vt_true if vt_true > g.vt_min_m_s else g.vt_min_m_s
        vt2 = vt * vt
        dx, dy = x - xF, y - yF
        xe = cF * dx + sF * dy
        ye = -sF * dx + cF * dy
        psie = (psi + beta - psiF + math.pi) % _TWO_PI - math.pi
        cpe, spe = math.cos(psie), math.sin(psie)

        # --- surge (5.11) ------------------------------------------------------------
        udot = u_d_dot - k4 * (u - u_d)
        d_u = -mdl.X_u - mdl.X_uu * abs(u)                # (5.10) damping, inline
        d_v = -mdl.Y_v - mdl.Y_vv * abs(v)
        d_r = -mdl.N_r - mdl.N_rr * abs(r)
        tau_u = m_u * udot - m_v * v * r + d_u * u

        # --- side-slip rate at the measured state; sway force (5.33), (5.35), (5.40) -----
        d_s = state.sway_force_n       # what the model misses in sway (autopilot.disturbance)
        vdot_u = -(m_u * u * r + d_v * v - d_s) / m_v
        bdot_u = (u * vdot_u - v * udot) / vt2             # (5.18) at the measured r
        bdot_c = -g.k5 * (beta - g.beta_d)                # (5.33)
        act = g.actuation
        if act is Actuation.UNDER:
            f = 1.0
        elif act is Actuation.FULL:
            f = 0.0
        else:
            f, _ = transition_factor(vt_true, g.vt1_m_s, g.vt2_m_s, g.k_vt, g.blend)
        if f < 1.0:
            cbs = cb if cb > _COS_BETA_MIN else _COS_BETA_MIN
            tau_v = (1.0 - f) * (m_v * vt / cbs) * (bdot_c - bdot_u)   # (5.35), (5.40)
        else:
            tau_v = 0.0
        beta_dot = f * bdot_u + (1.0 - f) * bdot_c

        # --- kinematic stage: target (5.16), LOS (5.3), (5.5), course rate (5.7) --------
        s_dot, xe_dot, ye_dot, psie_dot = frenet_error_rates(k1, cc, xe, ye, vt_true, cpe,
                                                             spe, r + beta_dot)
        c_n, c_e = state.current_n_m_s, state.current_e_m_s    # on-board estimate
        if c_n or c_e:      # the current in the error kinematics (autopilot.current)
            vc_t, vc_n = in_path_frame(c_n, c_e, cF, sF)
            s_dot, xe_dot, ye_dot, psie_dot = add_current(s_dot, xe_dot, ye_dot, psie_dot,
                                                          cc, xe, ye, vc_t, vc_n)
        tau_dot = s_dot / ubar
        Delta, Delta_dot = los_lookahead(cc, gc, s_dot, L, g.k0)
        psilos, psilos_dot = los_angle(ye, ye_dot, Delta, Delta_dot)
        if c_n or c_e:      # crab angle: the course over ground on the LOS (autopilot.current)
            vdot = vdot_u + tau_v / m_v
            vt_dot = (u * udot + v * vdot) / vt
            d_c, d_c_dot = crab_angle(vc_t, vc_n, psilos, psilos_dot, cc * s_dot, vt, vt_dot)
            psilos, psilos_dot = psilos + d_c, psilos_dot + d_c_dot
        e = psie - psilos
        # the cascade form (5.21) whatever yaw_rate_law says: the cross term -ye vt S of
        # (5.12) grows with |ye| vt without bound and keeps the command saturated
        omega_d = psilos_dot - k2 * e + cc * s_dot

        if g.sway_reference:
            return self._sway_reference_tail(
                state, path, memory, dt, W, k_r, f, bdot_c, bdot_u, beta_dot, tau_u, tau_v,
                udot, u_d, u_d_dot, ref.u_d_ddot, d_r, xe, ye, psie, e, psilos, psilos_dot,
                cc, gc, s_dot, tau_dot, xe_dot, vt_true, cpe, spe, psie_dot, d_s)
        # --- robust yaw channel: course -> sway -> yaw rate (autopilot.yaw_chain) -------
        filt = memory.filt if memory.filt is not None else (r, 0.0, v, 0.0)
        w_cmd = W if omega_d > W else (-W if omega_d < -W else omega_d)
        u_s = u if u > g.vt_min_m_s else g.vt_min_m_s
        d_f = memory.sway_lp if memory.filt is not None else d_s
        tau_r, r_d, v_d = yaw_moment(mdl, W, f, w_cmd, bdot_c, u, v, r, u_s, d_v, d_r, filt,
                                     g.k_v, k_r, d_s, d_f)
        z = r - filt[0]

        V2 = 0.5 * (xe * xe + ye * ye + e * e + z * z)

        # --- advance the memory over the period -------------------------------------
        if dt > 0.0:
            filt = advance(filt, r_d, v_d, dt, g.filter_omega_rad_s, g.filter_zeta, W,
                           g.yaw_accel_max_rad_s2, g.sway_accel_max_m_s2)
            d_f = _sway_force_lp(mdl, d_s, d_f, filt[2], dt)
        tau_new = tau + tau_dot * dt
        if tau_new < path.tau_min:
            tau_new = path.tau_min
        elif tau_new > path.tau_max:
            tau_new = path.tau_max

        out = ControlOutput(
            tau_u, tau_v, tau_r, xe, ye, psie, tau_new, tau_new, V2, u_d, filt[0], beta_dot,
            {"beta": beta, "beta_ddot": 0.0, "psi_los": psilos, "f": f, "r_d": r_d,
             "c": 1.0, "s_dot": s_dot, "tau_dot": tau_dot, "r_c_dot": filt[1],
             "v_d": v_d, "v_c": filt[2]},
        )
        return out, AUVPFMemory(tau_new, filt, d_f)

    def _sway_reference_tail(self, state, path, memory, dt, W, k_r, f, bdot_c, bdot_u,
                             beta_dot, tau_u, tau_v, udot, u_d, u_d_dot, u_d_ddot, d_r, xe,
                             ye, psie, e, psilos, psilos_dot, cc, gc, s_dot, tau_dot, xe_dot,
                             vt, cpe, spe, psie_dot, d_s=0.0):
        """The robust yaw channel with the sway reference model (``sway_reference``):
        ``w = sat_W(cc s_dot + filter(psilos_dot - k2 e))``, then
        :mod:`autopilot.sway_reference` (docs/robust-laws.md section 5.1)."""
        g = self.gains
        mdl = self.model
        u, v, r = state.u, state.v, state.r
        u_s = u if u > g.vt_min_m_s else g.vt_min_m_s
        w_ff = cc * s_dot
        w_fb = psilos_dot - g.k2 * e
        filt = memory.filt
        if filt is None:        # start on the measured course rate and sway
            w0 = r + beta_dot - w_ff
            filt = (W if w0 > W else (-W if w0 < -W else w0), 0.0, v, 0.0)
        w_raw = w_ff + filt[0]
        if w_raw > W:
            w_cmd, w_dot = W, 0.0
        elif w_raw < -W:
            w_cmd, w_dot = -W, 0.0
        else:
            # (5.16) differentiated at the state: s_ddot = k1 xe_dot + d/dt (vt cos psi_e)
            vt_dot = udot * (u / vt if vt > 0.05 else 1.0)
            s_ddot = g.k1 * xe_dot + vt_dot * cpe - vt * spe * psie_dot
            w_cmd, w_dot = w_raw, gc * s_dot * s_dot + cc * s_ddot + filt[1]
        A = g.sway_accel_max_m_s2
        a_u_dot = u_d_ddot - g.k4 * (udot - u_d_dot)
        d_f = memory.sway_lp if memory.filt is not None else d_s
        vrd, vrdd, g_v = sway_ref_rates(mdl, u_s, udot, filt[2], w_cmd, w_dot, A, a_u_dot,
                                        d_f)
        r_u, r_u_dot = yaw_reference(mdl, u_s, udot, v, r, tau_v, filt[2], vrd, vrdd, g.k_v,
                                     d_s)
        if f < 1.0:
            r_f = w_cmd - bdot_c
            r_d = f * r_u + (1.0 - f) * r_f
            r_d_dot = f * r_u_dot + (1.0 - f) * (w_dot + g.k5 * beta_dot)
        else:
            r_d, r_d_dot = r_u, r_u_dot
        if r_d > W:
            r_d, r_d_dot = W, 0.0
        elif r_d < -W:
            r_d, r_d_dot = -W, 0.0
        R = g.yaw_accel_max_rad_s2
        r_d_dot = R if r_d_dot > R else (-R if r_d_dot < -R else r_d_dot)
        z = r - r_d
        tau_r = mdl.m_r * (r_d_dot - k_r * z) - (mdl.m_u - mdl.m_v) * u * v + d_r * r
        V2 = 0.5 * (xe * xe + ye * ye + e * e + z * z)
        if dt > 0.0:
            w_c, w_c_dot = filter_step(filt[0], filt[1], w_fb, dt, g.filter_omega_rad_s,
                                       g.filter_zeta, W, g.course_accel_max_rad_s2)
            v_ref = advance_sway_ref(mdl, u_s, udot, filt[2], w_cmd, w_dot, g_v, dt, A,
                                     a_u_dot, vrd, d_f)
            filt = (w_c, w_c_dot, v_ref, 0.0)
            d_f = _sway_force_lp(mdl, d_s, d_f, filt[2], dt)
        tau = memory.tau
        tau_new = tau + tau_dot * dt
        if tau_new < path.tau_min:
            tau_new = path.tau_min
        elif tau_new > path.tau_max:
            tau_new = path.tau_max
        out = ControlOutput(
            tau_u, tau_v, tau_r, xe, ye, psie, tau_new, tau_new, V2, u_d, r_d, beta_dot,
            {"beta": math.atan2(v, u) if (u or v) else 0.0, "beta_ddot": 0.0,
             "psi_los": psilos, "f": f, "r_d": r_d, "c": 1.0, "s_dot": s_dot,
             "tau_dot": tau_dot, "r_c_dot": r_d_dot, "v_d": filt[2], "v_c": filt[2]},
        )
        return out, AUVPFMemory(tau_new, filt, d_f)
