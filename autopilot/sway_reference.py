"""The robust path tracking's yaw channel with an exact course feed-forward: a sway
reference model that realizes a course-rate command through the sway's own dynamics.

docs/robust-laws.md, section 5.1. The yaw channel of :mod:`autopilot.yaw_chain` maps the
course-rate command ``w`` to the sway of the *steady* turn ``v_ss(w)`` and filters it.
On a path whose curvature changes that is not what the course does: linearized about
straight motion (``u`` constant, ``d = d(d_v v)/dv``), with the sway tracked exactly,

    omega(s) = (1 + T_z s) H(s) w(s),        T_z = (m_v - m_u) / d

(``H`` the command filters): the course *leads* the command by ``T_z`` minus the filters'
lag (INFANTE: 4.5 s - 0.7 s; SIRENE: 0.05 s - 0.7 s), which on the sinusoid of case 2
leaves 0.27 m (INFANTE) and 0.35 m (SIRENE) of path error. Here the sway is commanded by
the exact inverse of the course kinematics instead.

Course rate of the underactuated model (5.10), (5.18)::

    omega = r + beta_dot,   beta_dot = (u v_dot - v u_dot) / (u^2 + v^2)
    m_v v_dot = -m_u u r - D(v),   D(v) = d_v(v) v

Eliminating r: ``omega = w`` holds along a motion ``(v_ref, r_ref)`` iff

    kappa v_ref_dot = -F,   kappa = m_v/(m_u u) - u/q,   q = u^2 + v_ref^2
    F = w + D(v_ref)/(m_u u) + v_ref u_dot / q
    r_ref = -(m_v v_ref_dot + D(v_ref)) / (m_u u)

``kappa >= (m_v/m_u - 1)/u > 0`` for a stern-dominant model, so this is the model's zero
dynamics, stable (its pole is ``-D'(v)/(m_v - m_u cos^2 beta)``: -0.22 1/s for INFANTE,
-21 1/s for SIRENE; the latter is stiff, hence the sub-steps of
:func:`advance_sway_ref`). ``v_ref`` is integrated on board (memory), driven by ``w``; nothing about
it is measured. The sway is kept on it by the yaw rate (as in :mod:`autopilot.yaw_chain`)::

    a_v = v_ref_dot - k_v (v - v_ref),    r_d = -(D(v) + m_v a_v) / (m_u u)

and ``r_d`` is not filtered: its exact time derivative ``r_d_dot`` (below) is the yaw
channel's feed-forward, so no filter lag is left in the course. With ``v = v_ref`` and
``r = r_d``, ``omega = w`` exactly; away from them ``omega - w`` is a Lipschitz function
of the two tracking errors, which decay exponentially (the cascade argument of the doc).

Limits: ``|v_ref_dot| <= A`` (sway acceleration), ``|r_d| <= W`` and
``|r_d_dot| <= R`` (yaw acceleration); while one is active the course lags its command
(a bounded defect, as the saturation of ``w`` itself).
"""
from __future__ import annotations

import math

__all__ = ["sway_ref_rates", "yaw_reference", "advance_sway_ref"]


def _damp(mdl, v: float) -> tuple[float, float]:
    """``D(v) = d_v(v) v`` and ``D'(v)`` of (5.10)."""
    av = v if v >= 0.0 else -v
    return (-mdl.Y_v - mdl.Y_vv * av) * v, -mdl.Y_v - 2.0 * mdl.Y_vv * av


def sway_ref_rates(mdl, u: float, a_u: float, v_ref: float, w: float, w_dot: float,
                   accel_max: float, a_u_dot: float = 0.0, d_s: float = 0.0
                   ) -> tuple[float, float, float]:
    """``(v_ref_dot, v_ref_ddot, g_v)`` of the reference model at ``v_ref``.

    ``u`` is the (floored) surge speed, ``a_u`` its commanded rate (m/s^2) and
    ``a_u_dot`` the rate of that (m/s^3; SIRENE's course turns with it: the term
    ``v_ref a_u / q`` is divided by kappa, 0.02 1/(m/s) at 0.15 rad of side-slip),
    ``w, w_dot`` the course-rate command and its rate; ``g_v`` is
    ``d v_ref_dot / d v_ref`` (its stiff part), which sets the sub-step. While
    ``|v_ref_dot|`` is clipped at ``accel_max`` its rate is 0. ``d_s``: the estimated sway
    force the model misses (N, :mod:`autopilot.disturbance`; held constant): ``D(v)``
    becomes ``D(v) - d_s`` in the sway equation.
    """
    m_u, m_v = mdl.m_u, mdl.m_v
    mu = m_u * u
    D, Dp = _damp(mdl, v_ref)
    q = u * u + v_ref * v_ref
    kap = m_v / mu - u / q
    F = w + (D - d_s) / mu + v_ref * a_u / q
    vd = -F / kap
    g_v = -(Dp / mu) / kap
    if vd > accel_max:
        return accel_max, 0.0, g_v
    if vd < -accel_max:
        return -accel_max, 0.0, g_v
    q_dot = 2.0 * (u * a_u + v_ref * vd)
    F_dot = (w_dot + Dp * vd / mu - (D - d_s) * a_u / (mu * u)
             + (vd * a_u + v_ref * a_u_dot) / q - v_ref * a_u * q_dot / (q * q))
    kap_dot = -m_v * a_u / (mu * u) - a_u / q + u * q_dot / (q * q)
    return vd, -(F_dot + kap_dot * vd) / kap, g_v


def yaw_reference(mdl, u: float, a_u: float, v: float, r: float, tau_v: float,
                  v_ref: float, vd: float, vdd: float, k_v: float, d_s: float = 0.0
                  ) -> tuple[float, float]:
    """``(r_d, r_d_dot)``: the yaw rate that keeps the sway on ``v_ref`` and its rate.

    ``v, r`` measured; ``tau_v`` the sway force of the period (0 underactuated);
    ``vd, vdd`` from :func:`sway_ref_rates`; ``d_s`` as there.
    """
    m_u, m_v = mdl.m_u, mdl.m_v
    mu = m_u * u
    D, Dp = _damp(mdl, v)
    v_dot = (tau_v + d_s - m_u * u * r - D) / m_v      # the sway equation (5.10)
    a_v = vd - k_v * (v - v_ref)
    a_v_dot = vdd - k_v * (v_dot - vd)
    r_d = -(D - d_s + m_v * a_v) / mu
    return r_d, -(Dp * v_dot + m_v * a_v_dot) / mu - r_d * a_u / u


def advance_sway_ref(mdl, u: float, a_u: float, v_ref: float, w: float, w_dot: float,
                     g_v: float, dt: float, accel_max: float, a_u_dot: float = 0.0,
                     vd0: float | None = None, d_s: float = 0.0) -> float:
    """``v_ref`` at the end of the period: the reference model integrated (midpoint rule)
    with ``u`` and ``w`` moving at their rates ``a_u``, ``w_dot``, on sub-steps of at most
    ``0.5 / |g_v|`` s: SIRENE's zero dynamics are stiff (about -21 1/s near beta = 0), and
    the feed-forward ``v_ref_ddot`` holds only along the continuous solution. ``vd0``:
    ``v_ref_dot`` at the start, if already computed."""
    if vd0 is None:
        vd0 = sway_ref_rates(mdl, u, a_u, v_ref, w, w_dot, accel_max, d_s=d_s)[0]
    gv = -g_v if g_v < 0.0 else g_v
    q = gv * dt
    n = 1 if q <= 0.5 else int(math.ceil(q / 0.5))
    h = dt / n
    t = 0.0
    for i in range(n):
        k1 = vd0 if i == 0 else sway_ref_rates(mdl, u + a_u * t, a_u + a_u_dot * t, v_ref,
                                               w + w_dot * t, w_dot, accel_max, d_s=d_s)[0]
        th = t + 0.5 * h
        k2 = sway_ref_rates(mdl, u + a_u * th, a_u + a_u_dot * th, v_ref + 0.5 * h * k1,
                            w + w_dot * th, w_dot, accel_max, d_s=d_s)[0]
        v_ref += h * k2
        t += h
    return v_ref
