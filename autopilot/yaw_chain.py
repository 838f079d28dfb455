"""The robust AUVs' yaw channel: course-rate command -> sway -> yaw rate -> yaw moment.

Used by the ROBUST path following (:mod:`autopilot.auv_pf`; docs/robust-laws.md, "The yaw
channel"); the ROBUST path tracking, and the path following with ``sway_reference``, use
the exact course feed-forward of :mod:`autopilot.sway_reference` instead (section 5.1). The course rate of the underactuated model is
``omega = r + beta_dot = c r + b0(u, v, udot)`` with ``c = 1 - (m_u/m_v) cos^2 beta``
(5.18): the thesis inverts it for r, dividing by c (0.0046 for SIRENE). Here the course
is turned the way the vehicle turns it, through its sway:

1. ``v_d``: the sway of the steady turn at the commanded course rate ``w_cmd``
   (``m_u u w_cmd + d_v(v_d) v_d = 0``; in a steady turn r = omega), through a command
   filter (``v_c, v_c_dot``; never differentiated);
2. ``r_under = -(d_v v + m_v a_v) / (m_u u)``, the yaw rate that gives the sway
   acceleration ``a_v = v_c_dot - k_v (v - v_c)`` by the sway equation of (5.10); fully
   actuated, ``w_cmd - beta_dot_c`` (beta is commanded by the sway force); blended by f;
3. ``r_d = sat_W(...)`` through the yaw-rate command filter (``r_c, r_c_dot``) and
   ``tau_r = m_r (r_c_dot - k_r (r - r_c)) - m_uv u v + d_r r`` (5.10).

Nothing divides by c; every division is by ``m_u u`` with u floored.
"""
from __future__ import annotations

import math

from .allocation import _steady_sway as steady_sway  # the one home of the steady-turn sway
from .command_filter import filter_step

__all__ = ["yaw_moment", "advance"]


def yaw_moment(mdl, W: float, f: float, w_cmd: float, bdot_c: float, u: float, v: float,
               r: float, u_s: float, d_v: float, d_r: float, filt: tuple, k_v: float,
               k_r: float, d_s: float = 0.0, d_f: float | None = None
               ) -> tuple[float, float, float]:
    """``(tau_r, r_d, v_d)`` for one period; ``filt = (r_c, r_c_dot, v_c, v_c_dot)``.

    ``W`` bounds the yaw-rate command (rad/s), ``f`` is the transition factor (1 =
    underactuated), ``u_s`` the floored surge speed (m/s) it divides by. ``d_s`` is the
    estimated sway force the model misses (N, :mod:`autopilot.disturbance`): the sway
    equation becomes ``m_v v_dot = -m_u u r - d_v v + d_s``, in the yaw rate that makes
    the sway (``d_s``) and in the steady turn's sway ``m_u u w + d_v(v_d) v_d = d_f``
    (``d_f``: ``d_s`` low-passed by the caller, docs/robust-laws.md section 4.1;
    ``None``: ``d_s``).
    """
    r_c, r_c_dot, v_c, v_c_dot = filt
    m_u, m_v = mdl.m_u, mdl.m_v
    mu = m_u * u_s
    if d_f is None:
        d_f = d_s
    v_d = steady_sway(mdl, u_s, w_cmd - d_f / mu if d_f else w_cmd)
    a_v = v_c_dot - k_v * (v - v_c)
    r_under = -(d_v * v - d_s + m_v * a_v) / mu
    raw = f * r_under + (1.0 - f) * (w_cmd - bdot_c)
    r_d = W if raw > W else (-W if raw < -W else raw)
    tau_r = mdl.m_r * (r_c_dot - k_r * (r - r_c)) - (m_u - m_v) * u * v + d_r * r
    return tau_r, r_d, v_d


def advance(filt: tuple, r_d: float, v_d: float, dt: float, omega_n: float, zeta: float,
            W: float, yaw_accel_max: float, sway_accel_max: float) -> tuple:
    """The command filters' state at the end of the period."""
    r_c, r_c_dot, v_c, v_c_dot = filt
    r_c, r_c_dot = filter_step(r_c, r_c_dot, r_d, dt, omega_n, zeta, W, yaw_accel_max)
    v_c, v_c_dot = filter_step(v_c, v_c_dot, v_d, dt, omega_n, zeta, math.inf, sway_accel_max)
    return r_c, r_c_dot, v_c, v_c_dot
