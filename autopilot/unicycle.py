"""Motion control of the unicycle robot (thesis ch. 4): trajectory tracking, path
following and path tracking, each with its kinematic law and a backstepping stage.

Three controllers follow the contract of :mod:`autopilot.types`:

- :class:`UnicycleTT`: trajectory tracking (4.1), (4.2), (4.4) in the frame of the reference
  vehicle, the point of the path at the scheduled parameter ``tau_d``; the backstepping
  stage is derived here (the thesis gives none for 4.4), following the pattern of 4.13.
- :class:`UnicyclePF`: path following (4.5), (4.6), ... (4.13) in the Frenet frame of a free virtual
  target (``s_dot = u cos psi_e + k_x xe``, 4.10), approach angle (4.8), dynamics (4.13).
- :class:`UnicyclePT`: path tracking (4.15), (4.17), ... (4.40) in the body frame, the PT target at a
  free ``tau`` pulled toward the TT target at ``tau_d`` by the static law (4.28) or the
  filtered law (4.38); ``k_v = 0`` is trajectory tracking eq. 4.44.

The robot (3.13), (3.15) is ``xdot = u cos psi``, ``ydot = u sin psi``, ``psidot = r``,
``m udot = F``, ``I rdot = N``; ``F`` is returned as ``tau_u`` and ``N`` as ``tau_r``
(``tau_v = 0``). ``u_cmd``/``r_cmd`` are the kinematic laws' virtual controls
``alpha_u``/``alpha_r``: a "kinematic plant" (the thesis's Fig. 4.6 case) sets
``u := u_cmd``, ``r := r_cmd``.

Time derivatives of the virtual controls (the backstepping stage needs
``alphadot_u``, ``alphadot_r``) are exact, not numerical: every kinematic law is
evaluated once on dual numbers ``a + a' eps`` (forward-mode automatic differentiation
in scalar Python; in :class:`UnicyclePF` and :class:`UnicyclePT`, which run every period
of the chapter-6 fleets, the duals are written out as (value, rate) pairs) whose
derivative parts are seeded with the true rates of the errors
(4.2, 4.6, 4.18, evaluated with the measured ``u``, ``r``), of the path quantities
(``ubar' taudot``, ``wbar' taudot``, ``gc s_dot``), of the reference (``tau_d_ddot``,
``u_d_dot``) and of the virtual target (``tau_ddot``). No previous command is kept, so
there is no lag and nothing to initialize.

Speed and yaw-rate limits. The thesis's simulations (sec. 4.4) assume
``0 < u < 1.2 m/s`` and ``|r| < 1.5 pi rad/s``. Every gains class carries
``u_min_m_s``, ``u_max_m_s``, ``r_max_rad_s`` with those defaults; they clip the
kinematic commands ``u_cmd``, ``r_cmd`` (and the clipped command's derivative is 0
while it is clipped). ``-inf``/``inf`` disable them. The Lyapunov results of the
thesis hold only while no limit is active; the tests of those results disable them.

Two variants (:class:`Variant`, the gains' ``variant`` field; derivations in
docs/coordination-laws.md, "Where the project departs from the thesis, and why"):

- ``Variant.BOUNDED`` (default): the limits hold in the closed loop, on the vehicle's
  actual ``u`` and ``r``, not only on the commands, and the backstepping gains respect
  the control period. (i) The forces of (4.4), (4.13), (4.40) are clipped so that
  ``k (u_min - u) <= m udot <= k (u_max - u)``, and the same for ``r`` within ``+-r_max``
  (:func:`_hold`, a control barrier: by the comparison lemma ``u`` stays in its band, and
  with ``k dt/m <= 1`` so does the sampled loop). Where the clip is inactive the law is
  the thesis's and its Lyapunov function decreases as proved; where it is active the
  velocity error decays as ``exp(-k t/m)`` (a cascade; the 15 N of 4.40's cross term ``xe``
  at Fig. 4.7's start no longer drive the 1 kg robot to 8.56 m/s). (ii) The PT law's
  reference rate is capped, ``taud_dot_r = min(taud_dot, u_max/ubar(tau))``, so the
  kinematic law never asks for a speed along the path beyond ``u_max`` (the PT target
  waits when the TT target is faster than the robot can go). (iii) ``k3``, ``k4`` act as
  ``min(k3, m/dt)``, ``min(k4, I/dt)``: the sampled velocity-error loop
  ``z(k+1) = (1 - k dt/m) z(k)`` would alternate in sign above 1 (the ch. 6 robot,
  I = 0.1 kg m^2, k4 = 1, diverges at 5 Hz: :func:`sampled_stability`).
- ``Variant.THESIS``: the laws as printed, (4.4), (4.13), (4.40) with the clipped
  commands only. :func:`sampled_stability` says when its sampled loop cannot converge.

Frames: the thesis's right-handed formulas are used unchanged in local NED (x north,
y east, heading from x toward y); ``atan2(y', x')`` gives the path heading.

The body-frame path-tracking law and ``delta_dot``. In (4.28) ``delta = delta(ye)``
(4.22), and in the body frame ``ye_dot = -omega xe + ubar taudot sin th_e`` (4.18)
contains the yaw rate ``omega`` that the law is computing. Writing
``D = d delta / d ye``, the law ``omega = B - delta_dot`` is therefore implicit; solved,
``omega = (B - D ubar taudot sin th_e) / (1 - D xe)``, where ``B`` collects the other
terms of (4.28). This makes ``delta_dot`` the true derivative along the closed loop,
as the proof of eq. 4.27 needs. The factor ``c = 1 - D xe`` lies in ``[1 - theta_a
k_delta |xe|, 1 + theta_a k_delta |xe|]``: it can vanish only when the PT target is
more than ``1/(theta_a k_delta)`` (6.4 m with Table 4.2) behind the vehicle and nearly
on its track, where the heading error ``th_e - delta`` cannot be steered at all; there
``c`` is floored at ``c_min`` (a gains field). Carried into the backstepping stage,
``c`` multiplies the cross term: ``N = I alphadot_w + c (th_e - delta)/gamma - k4 z_w``
(4.40 has ``c = 1`` because it keeps ``delta_dot`` as a signal). See
:class:`UnicyclePT`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from autopilot.frenet import frenet_error_rates, tracking_error_rates
from autopilot.guidance import approach_angle
from autopilot.models import AUVParams, UnicycleParams
from autopilot.types import ControlOutput, Reference, VehicleState

__all__ = [
    "TauLaw",
    "SurgeLaw",
    "Variant",
    "sampled_stability",
    "UnicycleTTGains",
    "UnicycleTTMemory",
    "UnicycleTT",
    "UnicyclePFGains",
    "UnicyclePFMemory",
    "UnicyclePF",
    "UnicyclePTGains",
    "UnicyclePTMemory",
    "UnicyclePT",
]

_PI = math.pi
_U_MAX_CH4 = 1.2            # m/s, sec. 4.4: 0 < u(t) < 1.2 m/s
_R_MAX_CH4 = 1.5 * math.pi  # rad/s, sec. 4.4: |r(t)| < 1.5 pi rad/s


class TauLaw(Enum):
    """How the PT target's parameter is updated (sec. 4.3.2)."""

    STATIC = "static"      #: taudot = taud_dot - k_v tanh(Phi_e)                      (4.28)
    FILTERED = "filtered"  #: taudot = taud_dot + w, w_dot = -lambda_f (w + mu Phi_e)   (4.38)


class SurgeLaw(Enum):
    """The feedback on the along-track error in the PT surge law."""

    LINEAR = "linear"  #: u = k_x xe + ubar taud_dot cos th_e        (4.28, 4.31)
    TANH = "tanh"      #: u = k_x tanh(xe) + ubar taud_dot cos th_e  (4.32), bounded


class Variant(Enum):
    """Which form of the backstepping stage and references runs (module doc)."""

    BOUNDED = "bounded"  #: limits held in the closed loop, rate-aware gains (default)
    THESIS = "thesis"    #: (4.4), (4.13), (4.40) as printed; limits clip the commands only


# --------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------
def _number(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{name}: expected a number, got {type(value).__name__} {value!r}")
    if math.isnan(value):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    return float(value)


def _positive(name: str, value) -> None:
    v = _number(name, value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")


def _nonnegative(name: str, value) -> None:
    v = _number(name, value)
    if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name}: expected a finite value >= 0, got {value!r}")


def _approach(obj) -> None:
    v = _number("theta_a", obj.theta_a)
    if not (0.0 < v <= 0.5 * _PI):
        raise ValueError(f"theta_a: expected 0 < theta_a <= pi/2 rad (4.8, 4.22), got {v!r}")
    _positive("k_delta", obj.k_delta)


def _limits(obj) -> None:
    lo = _number("u_min_m_s", obj.u_min_m_s)
    hi = _number("u_max_m_s", obj.u_max_m_s)
    if lo == math.inf:
        raise ValueError(f"u_min_m_s: expected a value < u_max_m_s or -inf, got {lo!r}")
    if hi == -math.inf or not hi > lo:
        raise ValueError(f"u_max_m_s: expected a value > u_min_m_s = {lo!r}, got {hi!r}")
    rm = _number("r_max_rad_s", obj.r_max_rad_s)
    if not rm > 0.0:
        raise ValueError(f"r_max_rad_s: expected a value > 0 (inf disables), got {rm!r}")


def _variant(obj) -> None:
    if not isinstance(obj.variant, Variant):
        raise ValueError(f"variant: expected a Variant, got {obj.variant!r}")


def _rate_gain(k: float, inertia: float, dt: float) -> float:
    """``min(k, inertia/dt)``: the largest gain whose sampled error loop
    ``z_{k+1} = (1 - k dt/inertia) z_k`` decays without alternating sign (``dt = 0``: ``k``)."""
    return min(k, inertia / dt) if dt > 0.0 else k


def _hold(force: float, v: float, lo: float, hi: float, inertia: float, k: float) -> float:
    """Clip ``force`` so that the velocity ``v`` it drives (``inertia vdot = force``) stays in
    ``[lo, hi]``: ``force <= k (hi - v)``, ``force >= k (lo - v)`` (module doc, BOUNDED (i)).

    ``k`` is the rate-aware gain (N s/m or N m s), so ``k/inertia`` is the barrier's rate,
    at most ``1/dt``."""
    if hi < math.inf:
        force = min(force, k * (hi - v))
    if lo > -math.inf:
        force = max(force, k * (lo - v))
    return force


def _sampled_radius(K: float, c: float, k: float, inertia: float, dt: float) -> float:
    """Spectral radius of one backstepping channel sampled with a zero-order hold.

    Linearized on a straight path with the target ahead (module doc of :func:`sampled_stability`):
    error ``x`` (``xe`` or the heading error), velocity ``v`` (``u - ubar taud_dot`` or ``r``),
    ``xdot = -v``, the force ``F = (c + k K) x - (inertia K + k) v`` held over ``dt``,
    ``inertia vdot = F``: exactly ``x+ = x - v dt - F dt^2/(2 inertia)``, ``v+ = v + F dt/inertia``.
    """
    a, b = c + k * K, inertia * K + k
    h = dt / inertia
    m11, m12 = 1.0 - 0.5 * a * dt * h, -dt + 0.5 * b * dt * h
    m21, m22 = a * h, 1.0 - b * h
    tr, det = m11 + m22, m11 * m22 - m12 * m21
    disc = tr * tr - 4.0 * det
    if disc >= 0.0:
        sq = math.sqrt(disc)
        return max(abs(0.5 * (tr + sq)), abs(0.5 * (tr - sq)))
    return math.sqrt(det)


def sampled_stability(model, gains, dt: float) -> str | None:
    """Why the backstepping stage of a unicycle law cannot converge when its forces are
    held over the control period ``dt`` (s), or None when it can.

    Each channel (surge, yaw) is linearized where the Lyapunov argument ends (errors
    small, straight path): for (4.40) the surge channel has ``K = k_x``, ``c = 1``,
    ``k = k3``, inertia ``m``; the yaw channel ``K = k_theta``, ``c = 1/gamma``, ``k = k4``,
    inertia ``I`` (TT 4.4: ``k1``, ``k2`` and ``c = 1``; PF 4.13: the surge channel is
    ``z(k+1) = (1 - k3 dt/m) z(k)``), and its exact zero-order-hold map
    (:func:`_sampled_radius`) must have a spectral radius below 1. ``Variant.BOUNDED``
    checks its rate-aware gains ``min(k, inertia/dt)``, ``Variant.THESIS`` the gains as
    given. The thesis's ch. 6 robot (I = 0.1 kg m^2, k_theta = gamma = k4 = 1) has yaw
    radius 1.24 at 5 Hz as printed, 0.32 with the rate-aware k4 = 0.5.
    """
    if not dt > 0.0:
        return None
    bounded = getattr(gains, "variant", Variant.BOUNDED) is Variant.BOUNDED
    m, inertia = model.m_u, model.m_r
    if isinstance(gains, UnicycleTTGains):
        channels = (("surge", "k3", gains.k1, 1.0, gains.k3, m, "m"),
                    ("yaw", "k4", gains.k2, 1.0, gains.k4, inertia, "I"))
    elif isinstance(gains, UnicyclePFGains):
        channels = (("surge", "k3", 0.0, 0.0, gains.k3, m, "m"),
                    ("yaw", "k4", gains.k_theta, 1.0, gains.k4, inertia, "I"))
    else:
        channels = (("surge", "k3", gains.k_x, 1.0, gains.k3, m, "m"),
                    ("yaw", "k4", gains.k_theta, 1.0 / gains.gamma, gains.k4, inertia, "I"))
    for what, name, K, c, k, mass, sym in channels:
        k_used = _rate_gain(k, mass, dt) if bounded else k
        if c == 0.0:
            rho = abs(1.0 - k_used * dt / mass)
        else:
            rho = _sampled_radius(K, c, k_used, mass, dt)
        if rho >= 1.0:
            lo = dt
            while lo > 1e-4:        # the longest period that converges (halving, then bisection)
                lo *= 0.5
                kk = _rate_gain(k, mass, lo) if bounded else k
                if (abs(1.0 - kk * lo / mass) if c == 0.0
                        else _sampled_radius(K, c, kk, mass, lo)) < 1.0:
                    break
            hi = dt
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                kk = _rate_gain(k, mass, mid) if bounded else k
                r_mid = (abs(1.0 - kk * mid / mass) if c == 0.0
                         else _sampled_radius(K, c, kk, mass, mid))
                lo, hi = (mid, hi) if r_mid < 1.0 else (lo, mid)
            return (f"the {what} backstepping loop ({'rate-aware ' if bounded else ''}"
                    f"{name} = {k_used:g}, {sym} = {mass:g}) held over {dt:g} s "
                    f"({1.0 / dt:g} Hz) has spectral radius {rho:.3g} >= 1 and diverges; "
                    f"expected a control rate above {1.0 / lo:.3g} Hz"
                    + ("" if bounded else f", {name} < {2.0 * mass / dt:.3g} at least, or "
                       'variant = "bounded"'))
    return None


def _check_dt(dt: float) -> None:
    if not (dt >= 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt: expected a finite step >= 0 s, got {dt!r}")


def _wrap(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + _PI) % (2.0 * _PI) - _PI


# --------------------------------------------------------------------------------------
# Dual numbers: value and time derivative, for exact alphadot (see the module doc)
# --------------------------------------------------------------------------------------
class _D:
    """``v + d eps`` with ``eps^2 = 0``: ``d`` carries the time derivative of ``v``."""

    __slots__ = ("v", "d")

    def __init__(self, v: float, d: float = 0.0):
        self.v = v
        self.d = d

    def __add__(self, o):
        if isinstance(o, _D):
            return _D(self.v + o.v, self.d + o.d)
        return _D(self.v + o, self.d)

    __radd__ = __add__

    def __sub__(self, o):
        if isinstance(o, _D):
            return _D(self.v - o.v, self.d - o.d)
        return _D(self.v - o, self.d)

    def __rsub__(self, o):
        return _D(o - self.v, -self.d)

    def __neg__(self):
        return _D(-self.v, -self.d)

    def __mul__(self, o):
        if isinstance(o, _D):
            return _D(self.v * o.v, self.d * o.v + self.v * o.d)
        return _D(self.v * o, self.d * o)

    __rmul__ = __mul__

    def __truediv__(self, o):
        if isinstance(o, _D):
            q = self.v / o.v
            return _D(q, (self.d - q * o.d) / o.v)
        return _D(self.v / o, self.d / o)


def _sin(a: _D) -> _D:
    return _D(math.sin(a.v), math.cos(a.v) * a.d)


def _cos(a: _D) -> _D:
    return _D(math.cos(a.v), -math.sin(a.v) * a.d)


def _sinc(a: _D) -> _D:
    """``sin(a)/a`` (1 at 0), smooth, with its derivative."""
    x = a.v
    if abs(x) < 1e-4:
        x2 = x * x
        return _D(1.0 - x2 / 6.0, (-x / 3.0 + x * x2 / 30.0) * a.d)
    s, c = math.sin(x), math.cos(x)
    return _D(s / x, (x * c - s) / (x * x) * a.d)


def _clip(a: _D, lo: float, hi: float) -> _D:
    if a.v > hi:
        return _D(hi, 0.0)
    if a.v < lo:
        return _D(lo, 0.0)
    return a


def _approach_curvature(ye: float, direction: float, theta_a: float, k_delta: float) -> float:
    """``d^2 delta/d ye^2`` of the approach angle (4.8, 4.22); ``delta`` and its slope
    ``D = d delta/d ye`` are :func:`autopilot.guidance.approach_angle`'s (``ye_dot = 1``)."""
    # (4.8), (4.22)
    sgn = -1.0 if direction < 0.0 else 1.0
    th = math.tanh(k_delta * ye)
    return 2.0 * sgn * theta_a * k_delta * k_delta * th * (1.0 - th * th)


def _clip_rate(v: float, d: float, lo: float, hi: float) -> tuple[float, float]:
    """A command ``v`` with its rate ``d``, clipped to ``[lo, hi]`` (rate 0 while clipped)."""
    if v > hi:
        return hi, 0.0
    if v < lo:
        return lo, 0.0
    return v, d


def _point(path, tau: float):
    p = path.point(tau)
    return (float(p.x), float(p.y), float(p.psi), float(p.ubar), float(p.wbar), float(p.cc),
            float(p.gc), float(p.ubar_p), float(p.wbar_p))


# --------------------------------------------------------------------------------------
# Trajectory tracking (4.1), (4.2), (4.4)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class UnicycleTTGains:
    """Gains of the trajectory-tracking law (4.4) and its backstepping stage.

    The thesis gives no values for (4.4) (Fig. 1.12 states none); the defaults mirror
    Table 4.1's ``k_x`` and ``k_theta``, and ``k3 = k4 = 1`` as in Table 4.2.

    Attributes
    ----------
    k1 : float
        Gain on the error along the reference heading, 1/s (> 0).
    k2 : float
        Heading-error gain, 1/s (> 0).
    k3, k4 : float
        Backstepping gains on ``z_u = u - alpha_u`` (N s/m) and ``z_w = r - alpha_w``
        (N m s) (> 0).
    u_min_m_s, u_max_m_s, r_max_rad_s : float
        Limits on the kinematic commands (sec. 4.4: 0, 1.2 m/s, 1.5 pi rad/s);
        ``-inf``/``inf`` disable them.
    variant : Variant
        ``BOUNDED`` (default) or ``THESIS`` (module doc).
    """

    k1: float = 1.5
    k2: float = 1.0
    k3: float = 1.0
    k4: float = 1.0
    u_min_m_s: float = 0.0
    u_max_m_s: float = _U_MAX_CH4
    r_max_rad_s: float = _R_MAX_CH4
    variant: Variant = Variant.BOUNDED

    def __post_init__(self) -> None:
        for name in ("k1", "k2", "k3", "k4"):
            _positive(name, getattr(self, name))
        _limits(self)
        _variant(self)


@dataclass(frozen=True)
class UnicycleTTMemory:
    """Trajectory tracking keeps no state: its target is the scheduled ``tau_d``."""


@dataclass(frozen=True)
class UnicycleTT:
    """Trajectory tracking of the unicycle, reference-frame errors (4.1), (4.2), (4.4).

    The reference vehicle is the path point at the scheduled parameter ``tau_d``
    (``Reference.tau_d``) with ``u_r = ubar(tau_d) taud_dot``,
    ``omega_r = wbar(tau_d) taud_dot`` (4.19). Errors (4.1):
    ``[xe, ye] = R(theta_r)^T [x - x_r, y - y_r]``, ``th_e = theta - theta_r``; their
    rates (4.2): ``xe_dot = omega_r ye - u_r + u cos th_e``,
    ``ye_dot = -omega_r xe + u sin th_e``, ``the_dot = omega - omega_r``.

    Kinematic law (4.4), with ``P = xe cos th_e + ye sin th_e``::

        alpha_u = u_r cos th_e - k1 P
        alpha_w = omega_r + u_r (xe sin th_e - ye cos th_e) sin(th_e)/th_e - k2 th_e

    so that ``V = (xe^2 + ye^2 + th_e^2)/2`` has ``Vdot = -k1 P^2 - k2 th_e^2``.

    Backstepping stage (derived here as in 4.12, 4.13; the thesis gives none for 4.4).
    With ``z_u = u - alpha_u``, ``z_w = r - alpha_w`` the kinematic ``Vdot`` gains
    ``z_u P + z_w th_e``; ``V_dyn = V + (m z_u^2 + I z_w^2)/2`` and::

        F = m alphadot_u - P - k3 z_u,   N = I alphadot_w - th_e - k4 z_w

    give ``V_dyn dot = -k1 P^2 - k2 th_e^2 - k3 z_u^2 - k4 z_w^2``.

    ``ControlOutput``: ``xe, ye, psie = th_e`` in the reference frame;
    ``path_param = path_param_ref = tau_d``; ``lyapunov = V``;
    ``extras`` holds ``V_dyn``, ``alpha_u_dot``, ``alpha_r_dot``, ``z_u``, ``z_r``,
    ``u_r``, ``omega_r``.
    """

    model: UnicycleParams | AUVParams
    gains: UnicycleTTGains = UnicycleTTGains()

    def init_memory(self, state: VehicleState, path, ref: Reference,
                    tau0: float | None = None) -> UnicycleTTMemory:
        """No memory: the target is ``ref.tau_d``."""
        return UnicycleTTMemory()

    def step(self, state: VehicleState, path, ref: Reference, memory: UnicycleTTMemory,
             dt: float) -> tuple[ControlOutput, UnicycleTTMemory]:
        """One control period (``dt`` in s; nothing is integrated)."""
        _check_dt(dt)
        g = self.gains
        xr, yr, thr, ub, wb, _cc, _gc, ub_p, wb_p = _point(path, ref.tau_d)
        tdd, tddd = ref.tau_d_dot, ref.tau_d_ddot
        u, r = state.u, state.r
        cr, sr = math.cos(thr), math.sin(thr)
        dx, dy = state.x - xr, state.y - yr
        # (4.1)
        xe = cr * dx + sr * dy
        ye = -sr * dx + cr * dy
        the = _wrap(state.psi - thr)
        # (4.19)
        ur_v, wr_v = ub * tdd, wb * tdd
        UR = _D(ur_v, ub_p * tdd * tdd + ub * tddd)
        WR = _D(wr_v, wb_p * tdd * tdd + wb * tddd)
        # (4.2): the reference's frame seen from the vehicle's point
        xe_d, ye_d, th_d = tracking_error_rates(wr_v, xe, ye, ur_v, u, 1.0, math.cos(the),
                                                math.sin(the), r)
        XE = _D(xe, xe_d)
        YE = _D(ye, ye_d)
        TH = _D(the, th_d)
        cth, sth = _cos(TH), _sin(TH)
        P = XE * cth + YE * sth
        # (4.4)
        AU = UR * cth - g.k1 * P
        AW = WR + UR * (XE * sth - YE * cth) * _sinc(TH) - g.k2 * TH
        AU = _clip(AU, g.u_min_m_s, g.u_max_m_s)
        AW = _clip(AW, -g.r_max_rad_s, g.r_max_rad_s)
        m, inertia = self.model.m_u, self.model.m_r
        zu, zw = u - AU.v, r - AW.v
        V = 0.5 * (xe * xe + ye * ye + the * the)
        bounded = g.variant is Variant.BOUNDED
        k3 = _rate_gain(g.k3, m, dt) if bounded else g.k3
        k4 = _rate_gain(g.k4, inertia, dt) if bounded else g.k4
        F = m * AU.d - P.v - k3 * zu
        N = inertia * AW.d - the - k4 * zw
        if bounded:
            F = _hold(F, u, g.u_min_m_s, g.u_max_m_s, m, k3)
            N = _hold(N, r, -g.r_max_rad_s, g.r_max_rad_s, inertia, k4)
        out = ControlOutput(
            tau_u=F, tau_v=0.0, tau_r=N, xe=xe, ye=ye, psie=the,
            path_param=ref.tau_d, path_param_ref=ref.tau_d, lyapunov=V,
            u_cmd=AU.v, r_cmd=AW.v,
            extras={"V_dyn": V + 0.5 * (m * zu * zu + inertia * zw * zw),
                    "alpha_u_dot": AU.d, "alpha_r_dot": AW.d, "z_u": zu, "z_r": zw,
                    "u_r": ur_v, "omega_r": wr_v},
        )
        return out, memory


# --------------------------------------------------------------------------------------
# Path following (4.5), (4.6), ... (4.13)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class UnicyclePFGains:
    """Gains of the path-following law (4.11) and its dynamics (4.13); Table 4.1.

    Attributes
    ----------
    k_x : float
        Virtual-target gain in ``s_dot = u cos psi_e + k_x xe`` (4.10), 1/s (> 0).
    k_theta : float
        Heading gain toward the approach angle (4.9), 1/s (> 0).
    theta_a : float
        Largest approach angle (4.8), rad, in (0, pi/2] (Table 4.1 uses pi/2).
    k_delta : float
        Approach-angle steepness (4.8), 1/m (> 0).
    k3, k4 : float
        Backstepping gains (4.13) (> 0; Table 4.2 gives 1 for the dynamic cases).
    u_min_m_s, u_max_m_s, r_max_rad_s : float
        Limits on the kinematic commands (sec. 4.4); ``-inf``/``inf`` disable them.
    variant : Variant
        ``BOUNDED`` (default) or ``THESIS`` (module doc).
    """

    k_x: float = 1.5
    k_theta: float = 1.0
    theta_a: float = 0.5 * math.pi
    k_delta: float = 0.1
    k3: float = 1.0
    k4: float = 1.0
    u_min_m_s: float = 0.0
    u_max_m_s: float = _U_MAX_CH4
    r_max_rad_s: float = _R_MAX_CH4
    variant: Variant = Variant.BOUNDED

    def __post_init__(self) -> None:
        for name in ("k_x", "k_theta", "k3", "k4"):
            _positive(name, getattr(self, name))
        _approach(self)
        _limits(self)
        _variant(self)


@dataclass(frozen=True)
class UnicyclePFMemory:
    """The virtual target's path parameter ``tau`` (its arc length rate is ``s_dot``)."""

    tau: float


@dataclass(frozen=True)
class UnicyclePF:
    """Path following of the unicycle with a free virtual target (4.5), (4.6), ... (4.13).

    Frenet-frame errors at the virtual target ``P(tau)`` (4.5):
    ``[xe, ye] = R(psi_F)^T [x - x_F, y - y_F]``, ``psi_e = psi - psi_F``, with rates
    (4.6) ``xe_dot = c_c s_dot ye - s_dot + u cos psi_e``,
    ``ye_dot = -c_c s_dot xe + u sin psi_e``, ``psie_dot = r - c_c s_dot``.

    Kinematic law (4.8), (4.9), (4.10), (4.11)::

        delta   = -sign(u) theta_a tanh(k_delta ye)            (4.8)
        s_dot   = u cos psi_e + k_x xe                          (4.10; measured u)
        alpha_u = u_d                                           (Reference.u_d)
        alpha_r = c_c s_dot + delta_dot - k_theta (psi_e - delta)   (4.9)

    The target moves at ``taudot = s_dot / ubar`` and is integrated over ``dt``
    (explicit Euler). ``s_dot`` uses the measured surge ``u`` (4.10): that is what
    cancels the ``xe`` terms of ``d/dt (xe^2 + ye^2)/2`` also in the dynamic stage.

    Dynamics (4.13): ``F = m udot_d - k3 (u - u_d)``,
    ``N = I alphadot_r - (psi_e - delta) - k4 (r - alpha_r)``; ``alphadot_r`` is exact
    (it uses ``udot = F/m``).

    Lyapunov function: ``lyapunov = V_kin = V1 + V2`` of (4.12),
    ``V1 = (psi_e - delta)^2/2``, ``V2 = (xe^2 + ye^2)/2``. As in the thesis's proof this
    is a cascade, not a strict Lyapunov function: in closed loop
    ``V1dot = -2 k_theta V1`` exactly, while
    ``V2dot = -k_x xe^2 + u ye sin(delta) + u ye (sin psi_e - sin delta)``; only the
    last term can be positive and it vanishes on ``psi_e = delta`` (the invariant set
    of the proof). ``extras``: ``V1``, ``V2``, ``V_dyn`` (4.12 with ``z``), ``delta``,
    ``s_dot``, ``tau_dot``, ``alpha_r_dot``, ``z_u``, ``z_r``.

    ``path_param = path_param_ref`` = the virtual target's ``tau`` after the step.
    """

    model: UnicycleParams | AUVParams
    gains: UnicyclePFGains = UnicyclePFGains()

    def init_memory(self, state: VehicleState, path, ref: Reference,
                    tau0: float | None = None) -> UnicyclePFMemory:
        """Start the virtual target at ``tau0`` if given, else at the point of the path
        nearest to the vehicle (searched near ``ref.tau_d``), so that ``xe(0) = 0``."""
        if tau0 is not None:
            return UnicyclePFMemory(tau=float(tau0))
        return UnicyclePFMemory(tau=float(path.project(state.x, state.y, ref.tau_d)))

    def step(self, state: VehicleState, path, ref: Reference, memory: UnicyclePFMemory,
             dt: float) -> tuple[ControlOutput, UnicyclePFMemory]:
        """One control period; the virtual target is advanced over ``dt`` (s)."""
        _check_dt(dt)
        g = self.gains
        xf, yf, psf, ub, _wb, cc, gc, _ub_p, _wb_p = _point(path, memory.tau)
        u, r = state.u, state.r
        m, inertia = self.model.m_u, self.model.m_r
        cf, sf = math.cos(psf), math.sin(psf)
        dx, dy = state.x - xf, state.y - yf
        # (4.5)
        xe = cf * dx + sf * dy
        ye = -sf * dx + cf * dy
        pse = _wrap(state.psi - psf)
        cpe, spe = math.cos(pse), math.sin(pse)
        # (4.10), measured u
        sd, _xe_d, ye_d, pse_d = frenet_error_rates(g.k_x, cc, xe, ye, u, cpe, spe, r)
        # The duals of the module doc written out as (value, rate) pairs, term for term
        # (tests/test_hot_paths.py checks the bits against the dual-number form).
        # Surge: alpha_u = u_d (4.11), F (4.13); a clipped command's rate is 0.
        au_v, au_d = _clip_rate(ref.u_d, ref.u_d_dot, g.u_min_m_s, g.u_max_m_s)
        zu = u - au_v
        bounded = g.variant is Variant.BOUNDED
        k3 = _rate_gain(g.k3, m, dt) if bounded else g.k3
        k4 = _rate_gain(g.k4, inertia, dt) if bounded else g.k4
        F = m * au_d - k3 * zu
        if bounded:
            F = _hold(F, u, g.u_min_m_s, g.u_max_m_s, m, k3)
        # Yaw: alpha_r (4.9) with its rate; udot = F/m closes alphadot_r. U = (u, udot)
        udot = F / m
        # (4.6): xe_dot as printed there; frenet_error_rates' AUV arrangement (5.2) rounds
        # differently, and this one is what the figures were made with
        xe_d = cc * sd * ye - sd + u * cpe
        cc_d = gc * sd                                          # CC = (cc, gc s_dot)
        # SD = U cos(PSI) + k_x XE
        sd_v = u * cpe + xe * g.k_x
        sd_d = (udot * cpe + u * (-spe * pse_d)) + xe_d * g.k_x
        # YED = -(CC SD XE) + U sin(PSI)
        cs_v, cs_d = cc * sd_v, cc_d * sd_v + cc * sd_d
        yed_v = -(cs_v * xe) + u * spe
        yed_d = -(cs_d * xe + cs_v * xe_d) + (udot * spe + u * (cpe * pse_d))
        # DEL = delta (4.8) and DS = d delta/d ye, each with its rate
        del_v, ds_v = approach_angle(ye, 1.0, u, g.theta_a, g.k_delta)
        del_d = ds_v * ye_d
        ds_d = _approach_curvature(ye, u, g.theta_a, g.k_delta) * ye_d
        # AR = CC SD + DS YED - k_theta (PSI - DEL)
        ar_v = (cs_v + ds_v * yed_v) - (pse - del_v) * g.k_theta
        ar_d = (cs_d + (ds_d * yed_v + ds_v * yed_d)) - (pse_d - del_d) * g.k_theta
        ar_v, ar_d = _clip_rate(ar_v, ar_d, -g.r_max_rad_s, g.r_max_rad_s)
        zr = r - ar_v
        eh = pse - del_v
        N = inertia * ar_d - eh - k4 * zr
        if bounded:
            N = _hold(N, r, -g.r_max_rad_s, g.r_max_rad_s, inertia, k4)
        # (4.12), V1 + V2
        v1 = 0.5 * eh * eh
        v2 = 0.5 * (xe * xe + ye * ye)
        tau_dot = sd / ub
        tau_new = memory.tau + tau_dot * dt
        out = ControlOutput(
            tau_u=F, tau_v=0.0, tau_r=N, xe=xe, ye=ye, psie=pse,
            path_param=tau_new, path_param_ref=tau_new, lyapunov=v1 + v2,
            u_cmd=au_v, r_cmd=ar_v,
            extras={"V1": v1, "V2": v2,
                    "V_dyn": v1 + v2 + 0.5 * (m * zu * zu + inertia * zr * zr),
                    "delta": del_v, "s_dot": sd, "tau_dot": tau_dot, "alpha_r_dot": ar_d,
                    "z_u": zu, "z_r": zr},
        )
        return out, UnicyclePFMemory(tau=tau_new)


# --------------------------------------------------------------------------------------
# Path tracking (4.15), (4.17), ... (4.40)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class UnicyclePTGains:
    """Gains of the path-tracking law (4.28/4.38) and its dynamics (4.40); Table 4.2.

    Attributes
    ----------
    k_x : float
        Along-track gain of the surge law, 1/s (> 0).
    k_theta : float
        Heading gain, 1/s (> 0).
    gamma : float
        Weight of the heading term in (4.23) (> 0).
    k_tau : float
        Weight of ``(tau - tau_d)^2`` in (4.23) (> 0).
    k_v : float
        Static law gain (4.28), per s (>= 0); 0 is trajectory tracking eq. 4.44.
    k3, k4 : float
        Backstepping gains (4.40) (> 0).
    theta_a, k_delta : float
        Approach angle (4.22): rad in (0, pi/2], 1/m (> 0).
    tau_law : TauLaw
        ``STATIC`` (4.28) or ``FILTERED`` (4.38).
    lambda_f : float
        Cut-off of the filtered law (4.38), rad/s (> 0). The thesis gives no value;
        default 2.
    mu : float
        Gain of the filtered law (4.38), per s (> 0); the static limit for large
        ``lambda_f`` is ``taudot = taud_dot - mu Phi_e``. No thesis value; default 0.6
        (= Table 4.2's k_v, the slope of the static law at Phi_e = 0).
    surge_law : SurgeLaw
        ``LINEAR`` (4.28) or ``TANH`` (4.32).
    c_min : float
        Floor of ``c = 1 - xe d delta/d ye`` (module doc), in (0, 1].
    u_min_m_s, u_max_m_s, r_max_rad_s : float
        Limits on the kinematic commands (sec. 4.4); ``-inf``/``inf`` disable them.
    variant : Variant
        ``BOUNDED`` (default) or ``THESIS`` (module doc).
    """

    k_x: float = 1.5
    k_theta: float = 1.0
    gamma: float = 1.0
    k_tau: float = 0.5
    k_v: float = 0.6
    k3: float = 1.0
    k4: float = 1.0
    theta_a: float = 0.5 * math.pi
    k_delta: float = 0.1
    tau_law: TauLaw = TauLaw.STATIC
    lambda_f: float = 2.0
    mu: float = 0.6
    surge_law: SurgeLaw = SurgeLaw.LINEAR
    c_min: float = 0.05
    u_min_m_s: float = 0.0
    u_max_m_s: float = _U_MAX_CH4
    r_max_rad_s: float = _R_MAX_CH4
    variant: Variant = Variant.BOUNDED

    def __post_init__(self) -> None:
        for name in ("k_x", "k_theta", "gamma", "k_tau", "k3", "k4", "lambda_f", "mu"):
            _positive(name, getattr(self, name))
        _nonnegative("k_v", self.k_v)
        _approach(self)
        if not isinstance(self.tau_law, TauLaw):
            raise ValueError(f"tau_law: expected a TauLaw, got {self.tau_law!r}")
        if not isinstance(self.surge_law, SurgeLaw):
            raise ValueError(f"surge_law: expected a SurgeLaw, got {self.surge_law!r}")
        c = _number("c_min", self.c_min)
        if not 0.0 < c <= 1.0:
            raise ValueError(f"c_min: expected 0 < c_min <= 1, got {c!r}")
        _limits(self)
        _variant(self)


@dataclass(frozen=True)
class UnicyclePTMemory:
    """The PT target's parameter ``tau`` and the filter state ``w_tau`` (4.38)."""

    tau: float
    w_tau: float = 0.0


@dataclass(frozen=True)
class UnicyclePT:
    """Path tracking of the unicycle: a PT target at ``tau`` chasing the TT target at
    ``tau_d`` (4.15), (4.17), ... (4.40).

    Body-frame errors toward the PT target (4.15):
    ``[xe, ye] = R(theta)^T [x_r(tau) - x, y_r(tau) - y]``, ``th_e = theta_r(tau) - theta``,
    with rates (4.18) ``xe_dot = omega ye - u + ubar taudot cos th_e``,
    ``ye_dot = -omega xe + ubar taudot sin th_e``, ``the_dot = wbar taudot - omega``.

    Kinematic law (4.22, 4.28), ``ubar, wbar`` at ``tau``::

        delta   = -sign(taud_dot) theta_a tanh(k_delta ye)
        Phi_e   = xe ubar cos th_e + ye ubar sin th_e + (th_e - delta) wbar/gamma
                  + k_tau (tau - tau_d)
        alpha_u = k_x xe + ubar taud_dot cos th_e        (SurgeLaw.TANH: k_x tanh(xe), 4.32)
        alpha_w = wbar taud_dot - delta_dot + gamma ye ubar taud_dot S(th_e, delta)
                  + k_theta (th_e - delta),   S(a, b) = (sin a - sin b)/(a - b)
        taudot  = taud_dot - k_v tanh(Phi_e)                       (TauLaw.STATIC, 4.28)
        taudot  = taud_dot + w_tau, w_tau_dot = -lambda_f (w_tau + mu Phi_e)  (FILTERED, 4.38)

    with ``delta_dot`` the closed-loop derivative (module doc):
    ``alpha_w = (B - D ubar taudot sin th_e)/c``, ``c = max(1 - D xe, c_min)``. Then
    eq. 4.27 ``Vdot = -k_x xe^2 - k_v Phi_e tanh(Phi_e) + ye ubar taud_dot sin(delta)
    - (k_theta/gamma)(th_e - delta)^2 <= 0`` for
    ``V = (xe^2 + ye^2 + (th_e - delta)^2/gamma + k_tau (tau - tau_d)^2)/2`` (4.23), and
    for the filtered law eq. 4.37 ``V_F = V + w_tau^2/(2 lambda_f mu)`` (4.34) has
    ``V_F dot = -k_x xe^2 + ye ubar taud_dot sin(delta) - (k_theta/gamma)(th_e - delta)^2
    - w_tau^2/mu <= 0``. ``k_v = 0`` (static law) is trajectory tracking eq. 4.44.

    Dynamics (4.40) with ``z_u = u - alpha_u``, ``z_w = r - alpha_w``::

        F = m alphadot_u + xe - k3 z_u
        N = I alphadot_w + c (th_e - delta)/gamma - k4 z_w

    (``c`` as above; the thesis's ``c = 1`` keeps ``delta_dot`` as a signal), so
    ``V_dyn = V + (m z_u^2 + I z_w^2)/2`` decreases as eq. 4.27 minus
    ``k3 z_u^2 + k4 z_w^2``. ``Variant.BOUNDED`` (default; module doc) uses
    ``taud_dot_r = min(taud_dot, u_max/ubar)`` in place of ``taud_dot`` in the kinematic
    law (``extras['tau_d_dot_r']``), rate-aware ``k3``, ``k4``, and clips ``F``, ``N`` so
    that ``u`` and ``r`` stay within their limits; ``Variant.THESIS`` is the above as printed.

    The target's ``tau`` is integrated over ``dt`` (explicit Euler); the filter state is
    advanced exactly for ``Phi_e`` held over ``dt``.

    ``ControlOutput``: body-frame ``xe, ye``, ``psie = th_e``; ``path_param = tau`` after
    the step, ``path_param_ref = ref.tau_d``; ``lyapunov`` = V (4.23) for the static
    law, V_F (4.34) for the filtered law. ``extras``: ``V`` (4.23), ``V_dyn``,
    ``phi_e``, ``delta``, ``tau_dot``, ``w_tau_dot``, ``c``, ``alpha_u_dot``,
    ``alpha_r_dot``, ``z_u = u - u_cmd``, ``z_r = r - r_cmd``.
    """

    model: UnicycleParams | AUVParams
    gains: UnicyclePTGains = UnicyclePTGains()

    def init_memory(self, state: VehicleState, path, ref: Reference,
                    tau0: float | None = None) -> UnicyclePTMemory:
        """The PT target starts at ``tau0`` if given, else on the TT target:
        ``tau(0) = tau_d(0)``; ``w_tau = 0``."""
        return UnicyclePTMemory(tau=float(ref.tau_d if tau0 is None else tau0), w_tau=0.0)

    def step(self, state: VehicleState, path, ref: Reference, memory: UnicyclePTMemory,
             dt: float) -> tuple[ControlOutput, UnicyclePTMemory]:
        """One control period; ``tau`` (and ``w_tau``) are advanced over ``dt`` (s)."""
        _check_dt(dt)
        g = self.gains
        xr, yr, thr, ub, wb, _cc, _gc, ub_p, wb_p = _point(path, memory.tau)
        u, r = state.u, state.r
        m, inertia = self.model.m_u, self.model.m_r
        tdd = ref.tau_d_dot
        bounded = g.variant is Variant.BOUNDED
        # BOUNDED (ii): the reference rate the kinematic law uses, capped so that the
        # speed it asks along the path, ubar taud_dot_r, is at most u_max
        tdd_r = tdd
        capped = bounded and ub > 0.0 and tdd > g.u_max_m_s / ub
        if capped:
            tdd_r = g.u_max_m_s / ub
        c, s = math.cos(state.psi), math.sin(state.psi)
        dx, dy = xr - state.x, yr - state.y
        # (4.15)
        xe = c * dx + s * dy
        ye = -s * dx + c * dy
        the = _wrap(thr - state.psi)
        cth, sth = math.cos(the), math.sin(the)
        tau_err = memory.tau - ref.tau_d
        # (4.22): delta and its slope D = d delta/d ye
        delta, ds_v = approach_angle(ye, 1.0, tdd_r, g.theta_a, g.k_delta)
        phi = xe * ub * cth + ye * ub * sth + (the - delta) * wb / g.gamma + g.k_tau * tau_err
        w = memory.w_tau
        if g.tau_law is TauLaw.STATIC:
            # (4.28)
            tau_dot = tdd_r - g.k_v * math.tanh(phi)
            w_dot = 0.0
        else:
            tau_dot = tdd_r + w
            # (4.38)
            w_dot = -g.lambda_f * (w + g.mu * phi)
        # The dual numbers of the module doc, written out as (value, rate) pairs: this law
        # runs every period of every ch. 6 robot (bench_fleet.py), and the dual objects'
        # calls cost more than the law. Each pair below is the dual expression in its
        # comment, term for term in the same order (tests/test_hot_paths.py checks the
        # bits against the dual-number form). Seeds: the true rates (4.18), measured u, r.
        xe_d, ye_d, th_d = tracking_error_rates(r, xe, ye, u, ub, tau_dot, cth, sth, wb)
        ub_d = ub_p * tau_dot                                   # UB = (ub, ubar' taudot)
        wb_d = wb_p * tau_dot                                   # WB = (wb, wbar' taudot)
        if capped:
            # d/dt (u_max/ubar(tau)) = -(u_max/ubar) ubar' taudot / ubar
            td_v, td_d = tdd_r, -tdd_r * ub_p * tau_dot / ub    # TDD
        else:
            td_v, td_d = tdd, ref.tau_d_ddot
        # DEL = (delta, D ye_dot), DS = (D, d^2 delta/d ye^2 ye_dot)
        del_v, del_d = delta, ds_v * ye_d
        ds_d = _approach_curvature(ye, tdd_r, g.theta_a, g.k_delta) * ye_d
        cth_d, sth_d = -sth * th_d, cth * th_d                  # CTH, STH = cos, sin(TH)
        eh, eh_d = the - del_v, th_d - del_d                    # EH = TH - DEL
        if g.tau_law is TauLaw.STATIC:
            # PHI = XE UB CTH + YE UB STH + EH WB / gamma + k_tau (tau_err, taudot - taud_dot)
            a_v, a_d = xe * ub, xe_d * ub + xe * ub_d
            a_v, a_d = a_v * cth, a_d * cth + a_v * cth_d
            b_v, b_d = ye * ub, ye_d * ub + ye * ub_d
            b_v, b_d = b_v * sth, b_d * sth + b_v * sth_d
            e_v, e_d = eh * wb, eh_d * wb + eh * wb_d
            p_d = (a_d + b_d) + e_d / g.gamma + (tau_dot - tdd) * g.k_tau
            p_v = (a_v + b_v) + e_v / g.gamma + tau_err * g.k_tau
            # TD = TDD - k_v tanh(PHI)
            t_h = math.tanh(p_v)
            tdo_d = td_d - ((1.0 - t_h * t_h) * p_d) * g.k_v
        else:
            tdo_d = td_d + w_dot                                # TD = (taudot, TDD' + w')
        # CF = 1 - DS XE, floored at c_min
        cf_v = 1.0 - ds_v * xe
        cf_d = -(ds_d * xe + ds_v * xe_d)
        if cf_v < g.c_min:
            cf_v, cf_d = g.c_min, 0.0
        # B = WB TDD + gamma YE UB TDD S(TH, DEL) + k_theta EH, S = cos(h) sinc(q)
        h_v, h_d = (the + del_v) * 0.5, (th_d + del_d) * 0.5
        q_v, q_d = eh * 0.5, eh_d * 0.5
        c_v, c_d = math.cos(h_v), -math.sin(h_v) * h_d
        if abs(q_v) < 1e-4:
            q2 = q_v * q_v
            s_v, s_d = 1.0 - q2 / 6.0, (-q_v / 3.0 + q_v * q2 / 30.0) * q_d
        else:
            sq, cq = math.sin(q_v), math.cos(q_v)
            s_v, s_d = sq / q_v, (q_v * cq - sq) / (q_v * q_v) * q_d
        sl_v, sl_d = c_v * s_v, c_d * s_v + c_v * s_d
        g_v, g_d = ye * g.gamma, ye_d * g.gamma
        g_v, g_d = g_v * ub, g_d * ub + g_v * ub_d
        g_v, g_d = g_v * td_v, g_d * td_v + g_v * td_d
        b_v = wb * td_v + g_v * sl_v + eh * g.k_theta
        b_d = (wb_d * td_v + wb * td_d) + (g_d * sl_v + g_v * sl_d) + eh_d * g.k_theta
        # AW = (B - DS UB TD STH) / CF
        n_v, n_d = ds_v * ub, ds_d * ub + ds_v * ub_d
        n_v, n_d = n_v * tau_dot, n_d * tau_dot + n_v * tdo_d
        n_v, n_d = n_v * sth, n_d * sth + n_v * sth_d
        aw_v = (b_v - n_v) / cf_v
        aw_d = ((b_d - n_d) - aw_v * cf_d) / cf_v
        if g.surge_law is SurgeLaw.LINEAR:
            # (4.31) AU = k_x XE + UB TDD CTH
            ax_v, ax_d = xe * g.k_x, xe_d * g.k_x
        else:
            # (4.32) AU = k_x tanh(XE) + UB TDD CTH
            t_x = math.tanh(xe)
            ax_v, ax_d = t_x * g.k_x, ((1.0 - t_x * t_x) * xe_d) * g.k_x
        m_v, m_d = ub * td_v, ub_d * td_v + ub * td_d
        au_v = ax_v + m_v * cth
        au_d = ax_d + (m_d * cth + m_v * cth_d)
        # the clipped command's rate is 0 while it is clipped
        au_v, au_d = _clip_rate(au_v, au_d, g.u_min_m_s, g.u_max_m_s)
        aw_v, aw_d = _clip_rate(aw_v, aw_d, -g.r_max_rad_s, g.r_max_rad_s)
        zu, zw = u - au_v, r - aw_v
        # (4.23)
        V = 0.5 * (xe * xe + ye * ye + eh * eh / g.gamma + g.k_tau * tau_err * tau_err)
        k3, k4 = g.k3, g.k4
        if bounded:
            # rate-aware gains (module doc, BOUNDED (iii))
            k3, k4 = _rate_gain(k3, m, dt), _rate_gain(k4, inertia, dt)
        # (4.40), with c = 1 - D xe in N (module doc)
        F = m * au_d + xe - k3 * zu
        N = inertia * aw_d + cf_v * eh / g.gamma - k4 * zw
        if bounded:
            # forces held inside the limits (BOUNDED (i))
            F = _hold(F, u, g.u_min_m_s, g.u_max_m_s, m, k3)
            N = _hold(N, r, -g.r_max_rad_s, g.r_max_rad_s, inertia, k4)
        if g.tau_law is TauLaw.STATIC:
            lyap = V
            w_new = 0.0
        else:
            # (4.34)
            lyap = V + w * w / (2.0 * g.lambda_f * g.mu)
            w_new = (w + g.mu * phi) * math.exp(-g.lambda_f * dt) - g.mu * phi
        tau_new = memory.tau + tau_dot * dt
        out = ControlOutput(
            tau_u=F, tau_v=0.0, tau_r=N, xe=xe, ye=ye, psie=the,
            path_param=tau_new, path_param_ref=ref.tau_d, lyapunov=lyap,
            u_cmd=au_v, r_cmd=aw_v,
            extras={"V": V, "V_dyn": lyap + 0.5 * (m * zu * zu + inertia * zw * zw),
                    "phi_e": phi, "delta": delta, "tau_dot": tau_dot, "w_tau_dot": w_dot,
                    "tau_d_dot_r": tdd_r,
                    "c": cf_v, "alpha_u_dot": au_d, "alpha_r_dot": aw_d, "z_u": zu, "z_r": zw},
        )
        return out, UnicyclePTMemory(tau=tau_new, w_tau=w_new)
