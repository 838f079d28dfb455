"""Ocean current on board: a kinematic current observer and its use in path following.

The truth current stays in the plant (:mod:`vehicle_sim.world`); the vehicle measures
only its position over ground (navigation: x, y in local NED), its heading and its
velocity *through the water* (u, v: a DVL in water track, or the log). The difference
between how the position moves and how the water-relative velocity says it should move
is the current. The derivation and the stability argument are in
``docs/robust-laws-current.md``; the approach is the "indirect" (observer-based)
alternative to integral LOS of Fossen and Lekkas, and the observer of Maghenem,
Belleter, Paliotta and Pettersen (see /work/shared/READING.md), here for a constant,
irrotational current.

Observer (:func:`observe`)
--------------------------
Kinematics with a constant current ``V_c = (c_n, c_e)`` (3.17)::

    p_dot = R(psi) (u, v) + V_c,        V_c_dot = 0

A second-order (alpha-beta) observer per NED axis, run at the control rate::

    p_pred = p_hat + dt (w_bar + V_c_hat)          w = R(psi) (u, v), w_bar: the trapezoid
    nu     = p_meas - p_pred                       (innovation, m)
    p_hat  = p_pred + alpha nu
    V_c_hat += (beta / dt) nu

with ``alpha = 2 zeta omega dt`` and ``beta = (omega dt)^2``: for small ``omega dt`` the
estimation error obeys ``e_ddot + 2 zeta omega e_dot + omega^2 e = 0`` (both the position
and the current error), independently of the vehicle's motion, so it converges
exponentially whatever the control law does (a cascade). Defaults ``omega = 0.2`` rad/s,
``zeta = 1``: the estimate settles in about 25 s, slower than the yaw loop and faster than
the coordination. The trapezoid keeps the integration error second order in dt (a steady
turn at 0.2 rad/s and 1 m/s biases the estimate by ~1e-5 m/s at 50 Hz).

Use in the AUV path-following law (:func:`in_path_frame`, :func:`add_current`,
:func:`crab_angle`)
----------------------------------------------------------------------------------------
With the current ``(V_t, V_n)`` in the virtual target's Serret-Frenet frame the error
kinematics (5.2) gain the current::

    xe_dot = -s_dot (1 - cc ye) + vt cos psi_e + V_t
    ye_dot = -cc s_dot xe + vt sin psi_e + V_n

The target law (5.16) becomes ``s_dot = k1 xe + vt cos psi_e + V_t`` (so that
``xe xe_dot = -k1 xe^2`` as before), and the helmsman steers the water-relative course
onto ``psi_los + delta`` with the crab angle

    delta = -asin(V_perp / vt),   V_perp = V_n cos psi_los - V_t sin psi_los

which makes the velocity *over ground* point along the LOS direction:
``vt sin(psi_los + delta) + V_n = U_g sin psi_los`` with ``U_g = vt cos delta + V_par > 0``,
``V_par = V_t cos psi_los + V_n sin psi_los``. The cross-track term of eq. 5.15 becomes
``-U_g ye^2 / sqrt(ye^2 + Delta^2)``: ye goes to zero under a constant current (the
thesis's argument with the speed over ground in place of vt). ``delta_dot`` is exact;
``delta_ddot`` and the current's share of ``s_ddot`` and ``ye_ddot`` are left out of the
law's ``r_d_dot`` (they vanish in steady state on a line and are of order
``|V_c| cc^2 s_dot^2`` on curves).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["CurrentObserverGains", "CurrentEstimate", "observe", "in_path_frame",
           "add_current", "crab_angle", "MAX_CRAB_SIN"]

#: Largest ``|V_perp / vt|`` the crab angle compensates (a cross current stronger than
#: 0.95 of the speed through the water cannot be held by heading alone).
MAX_CRAB_SIN = 0.95


@dataclass(frozen=True, slots=True)
class CurrentObserverGains:
    """Gains of the kinematic current observer.

    Parameters
    ----------
    bandwidth_rad_s : float
        Natural frequency omega of the estimation error, rad/s (> 0). Default 0.2.
    damping : float
        Damping ratio zeta of the estimation error (> 0). Default 1.
    max_current_m_s : float
        The estimate's magnitude is clipped here, m/s (> 0): a navigation jump does not
        become an absurd current. Default 2.
    """

    bandwidth_rad_s: float = 0.2
    damping: float = 1.0
    max_current_m_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("bandwidth_rad_s", "damping", "max_current_m_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class CurrentEstimate:
    """The observer's memory.

    Attributes
    ----------
    x_hat, y_hat : float
        Estimated position (NED m) at the last measurement.
    c_n, c_e : float
        Estimated current, north and east (m/s).
    w_n, w_e : float
        The last water-relative velocity rotated into NED (m/s), for the trapezoid.
    """

    x_hat: float
    y_hat: float
    c_n: float = 0.0
    c_e: float = 0.0
    w_n: float = 0.0
    w_e: float = 0.0


def observe(gains: CurrentObserverGains, memory: CurrentEstimate | None, x: float,
            y: float, psi: float, u: float, v: float, dt: float) -> CurrentEstimate:
    """One observer period: the new estimate from the measurement at its start.

    Parameters
    ----------
    gains : CurrentObserverGains
    memory : CurrentEstimate or None
        The previous estimate (None: the first measurement; the current starts at 0).
    x, y : float
        Measured position over ground, NED m.
    psi : float
        Heading, rad.
    u, v : float
        Body velocities through the water, m/s.
    dt : float
        Time since the previous measurement, s (> 0).
    """
    c, s = math.cos(psi), math.sin(psi)
    wn, we = u * c - v * s, u * s + v * c                  # R(psi) (u, v), (3.17)
    if memory is None:
        return CurrentEstimate(x, y, 0.0, 0.0, wn, we)
    wdt = gains.bandwidth_rad_s * dt
    alpha = 2.0 * gains.damping * wdt
    beta = wdt * wdt
    m = memory
    xp = m.x_hat + dt * (0.5 * (m.w_n + wn) + m.c_n)
    yp = m.y_hat + dt * (0.5 * (m.w_e + we) + m.c_e)
    nx, ny = x - xp, y - yp
    cn = m.c_n + beta / dt * nx
    ce = m.c_e + beta / dt * ny
    mag = math.hypot(cn, ce)
    if mag > gains.max_current_m_s:
        k = gains.max_current_m_s / mag
        cn, ce = cn * k, ce * k
    return CurrentEstimate(xp + alpha * nx, yp + alpha * ny, cn, ce, wn, we)


def in_path_frame(c_n: float, c_e: float, cos_f: float, sin_f: float) -> tuple[float, float]:
    """The current ``(V_t, V_n)`` along and across the path frame of heading psi_F."""
    return c_n * cos_f + c_e * sin_f, -c_n * sin_f + c_e * cos_f


def add_current(s_dot: float, xe_dot: float, ye_dot: float, psie_dot: float, k_cc: float,
                xe: float, ye: float, vc_t: float, vc_n: float
                ) -> tuple[float, float, float, float]:
    """The rates of :func:`autopilot.frenet.frenet_error_rates` with the current added.

    ``k_cc`` is the path curvature cc (1/m). The target runs ``V_t`` faster (5.16 with the
    along-path current), so ``xe_dot`` keeps ``-k1 xe`` and ``psie_dot`` loses ``cc V_t``.
    """
    xe_dot = xe_dot + vc_t * k_cc * ye                  # -(s_dot + V_t)(1 - cc ye) + .. + V_t
    ye_dot = ye_dot - k_cc * vc_t * xe + vc_n
    psie_dot = psie_dot - k_cc * vc_t
    return s_dot + vc_t, xe_dot, ye_dot, psie_dot


def crab_angle(vc_t: float, vc_n: float, psi_los: float, psi_los_dot: float,
               psi_f_dot: float, vt: float, vt_dot: float) -> tuple[float, float]:
    """Crab angle ``delta = -asin(V_perp / vt)`` and its time derivative.

    ``V_perp`` is the current across the LOS direction (whose angle in NED is
    ``psi_F + psi_los``); a constant current turns in that frame at
    ``-(psi_F_dot + psi_los_dot)``: ``V_perp_dot = -(psi_F_dot + psi_los_dot) V_par``.
    Saturated at ``|V_perp / vt| = MAX_CRAB_SIN`` (then ``delta_dot = 0``).
    """
    cl, sl = math.cos(psi_los), math.sin(psi_los)
    v_perp = vc_n * cl - vc_t * sl
    v_par = vc_t * cl + vc_n * sl
    w = v_perp / vt
    if w >= MAX_CRAB_SIN or w <= -MAX_CRAB_SIN:
        return -math.asin(math.copysign(MAX_CRAB_SIN, w)), 0.0
    w_dot = (-(psi_f_dot + psi_los_dot) * v_par - w * vt_dot) / vt
    return -math.asin(w), -w_dot / math.sqrt(1.0 - w * w)
