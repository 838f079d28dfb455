"""The Serret-Frenet frame of a planar path and the error kinematics in it: one home.

With ``p(tau) = (x(tau), y(tau))`` and primes for d/dtau, the frame's differential
quantities come from the derivatives ``x1 = x', y1 = y', ..., y4 = y''''`` (the
``scalar_derivatives`` of :class:`autopilot.paths.Path`):

- :func:`frame`: heading ``psi_F``, ``ubar``, ``wbar``, curvature ``cc``, ``gc = dcc/ds``,
  ``ubar'``, ``wbar'`` (4.14, 4.17), for :meth:`Path.point` and the path-tracking laws;
- :func:`heading_rates`: ``psi_F'``, ``psi_F''``, ``psi_F'''``, for paths offset in the
  frame (6.1, 6.16; :class:`autopilot.paths.OffsetPath`, :mod:`autopilot.formation`);
- :func:`curvature_rates`: ``cc`` and its first two tau-derivatives in the ``q^(3/2)`` form
  that the AUV path-following backstepping differentiates (eq. 5.3 to eq. 5.9).

Error kinematics:

- :func:`frenet_error_rates`: errors in the frame at a virtual target moving along the
  path at ``s_dot`` (path following, 4.6, 4.10, 5.2, 5.16);
- :func:`tracking_error_rates`: errors of the path point in a frame attached to the
  vehicle (path tracking, 4.18; trajectory tracking, 4.2).

Every function is plain arithmetic on its arguments (scalars, numpy arrays, or the
dual numbers of :mod:`autopilot.unicycle`), in the operation order its callers have always
used: moving a formula here changed no result by a bit (one exception: OffsetPath
computed the heading's second and third derivatives with ``q**2``, ``q**3``, which round
differently from the ``q*q``, ``q*q*q`` of :func:`heading_rates` in the last bit). Where
the thesis prints the same equation in two arrangements (``xe_dot`` of (4.6) and of
(5.2)), rounding differs between them; :func:`frenet_error_rates` uses (5.2), and the
unicycle's path following keeps its (4.6) ``xe_dot`` beside the call.
"""
from __future__ import annotations

import math

__all__ = ["frame", "heading_rates", "curvature_rates", "frenet_error_rates",
           "tracking_error_rates"]


def frame(x1, y1, x2, y2, x3, y3, sqrt=math.sqrt, atan2=math.atan2):
    """The path's frame at one parameter value from ``p'``, ``p''``, ``p'''``.

    Scalars by default; pass ``sqrt=np.sqrt, atan2=np.arctan2`` for arrays.

    Returns
    -------
    (psi, ubar, wbar, cc, gc, ubar_p, wbar_p)
        ``psi = atan2(y', x')`` (rad), ``ubar = |p'|`` (m per unit tau),
        ``wbar = (x' y'' - x'' y') / ubar^2`` (rad per unit tau), ``cc = wbar / ubar``
        (1/m), ``gc = dcc/ds`` (1/m^2), ``ubar_p = d ubar/dtau``, ``wbar_p = d wbar/dtau``.
    """
    q = x1 * x1 + y1 * y1
    ubar = sqrt(q)                                    # (4.17)
    num = x1 * y2 - x2 * y1
    wbar = num / q                                    # (4.17)
    q_p = 2.0 * (x1 * x2 + y1 * y2)
    num_p = x1 * y3 - x3 * y1
    wbar_p = (num_p * q - num * q_p) / (q * q)
    ubar_p = 0.5 * q_p / ubar
    cc = wbar / ubar
    gc = (wbar_p * ubar - wbar * ubar_p) / q / ubar
    return atan2(y1, x1), ubar, wbar, cc, gc, ubar_p, wbar_p   # psi (4.14)


def heading_rates(x1, y1, x2, y2, x3, y3, x4, y4):
    """``(q, psi', psi'', psi''')``: ``q = |p'|^2`` and the tau-derivatives of the path
    heading ``psi = atan2(y', x')`` (``psi' = wbar``, ``psi'' = wbar'`` of :func:`frame`),
    scalars or arrays."""
    q = x1 * x1 + y1 * y1
    n = x1 * y2 - x2 * y1
    q1 = 2.0 * (x1 * x2 + y1 * y2)
    n1 = x1 * y3 - x3 * y1
    q2 = 2.0 * (x2 * x2 + y2 * y2 + x1 * x3 + y1 * y3)
    n2 = x1 * y4 - x4 * y1 + x2 * y3 - x3 * y2
    p1 = n / q
    p2 = (n1 * q - n * q1) / (q * q)
    p3 = (n2 * q - n * q2) / (q * q) - 2.0 * q1 * (n1 * q - n * q1) / (q * q * q)
    return q, p1, p2, p3


def curvature_rates(x1, y1, x2, y2, x3, y3, x4, y4):
    """Curvature and its tau-derivatives, scalars (the AUV path-following law).

    Returns
    -------
    (psi, ubar, cc, gc, cc_t, cc_tt, ubar_t)
        ``psi`` (rad), ``ubar`` (m per unit tau), ``cc = (x' y'' - x'' y') / ubar^3``
        (1/m), ``gc = cc_t / ubar`` (1/m^2), ``cc_t``, ``cc_tt`` (d/dtau, d2/dtau2 of cc)
        and ``ubar_t = d ubar/dtau``; the same ``cc`` and ``gc`` as :func:`frame` up to
        rounding (written over ``q^(3/2)``).
    """
    q = x1 * x1 + y1 * y1
    ubar = math.sqrt(q)
    num = x1 * y2 - x2 * y1
    num1 = x1 * y3 - x3 * y1
    num2 = x2 * y3 + x1 * y4 - x4 * y1 - x3 * y2
    q1 = 2.0 * (x1 * x2 + y1 * y2)
    q2 = 2.0 * (x2 * x2 + x1 * x3 + y2 * y2 + y1 * y3)
    q15 = q * ubar                       # q^(3/2)
    cc = num / q15
    cc_t = num1 / q15 - 1.5 * num * q1 / (q15 * q)
    cc_tt = (num2 / q15 - 3.0 * num1 * q1 / (q15 * q)
             + 3.75 * num * q1 * q1 / (q15 * q * q) - 1.5 * num * q2 / (q15 * q))
    ubar_t = 0.5 * q1 / ubar
    gc = cc_t / ubar                     # d cc / ds
    return math.atan2(y1, x1), ubar, cc, gc, cc_t, cc_tt, ubar_t


def frenet_error_rates(k, cc, xe, ye, speed, cos_e, sin_e, omega):
    """Error kinematics in the Serret-Frenet frame at a virtual target.

    Parameters
    ----------
    k : float
        Virtual-target gain (k_x of 4.10, k1 of 5.16), 1/s.
    cc : float
        Path curvature at the target, 1/m.
    xe, ye : float
        Along- and cross-track errors in the target's frame, m.
    speed : float
        The vehicle's speed along its course (u for the unicycle, vt for the AUV), m/s.
    cos_e, sin_e : float
        ``cos psi_e``, ``sin psi_e`` of the course error.
    omega : float
        The course rate (r, or r + beta_dot), rad/s.

    Returns
    -------
    (s_dot, xe_dot, ye_dot, psie_dot)
        The target's speed along the path (m/s) and the error rates (m/s, rad/s).
    """
    s_dot = k * xe + speed * cos_e                          # (4.10), (5.16)
    xe_dot = -s_dot * (1.0 - cc * ye) + speed * cos_e       # (5.2)
    ye_dot = -cc * s_dot * xe + speed * sin_e               # (4.6), (5.2)
    psie_dot = omega - cc * s_dot                           # (4.6), (5.2)
    return s_dot, xe_dot, ye_dot, psie_dot


def tracking_error_rates(omega, xe, ye, speed, ubar, taudot, cos_e, sin_e, wbar):
    """Error kinematics of a path point ``p(tau)`` seen from a moving frame (path tracking).

    ``xe_dot = omega ye - speed + ubar taudot cos th_e``, ``ye_dot = -omega xe + ubar
    taudot sin th_e``, ``the_dot = wbar taudot - omega`` (4.18): the frame turns at
    ``omega`` (rad/s) and moves at ``speed`` (m/s); the point moves along the path at
    ``ubar taudot`` (m/s) and turns at ``wbar taudot`` (rad/s). With the roles swapped
    (the reference's frame and the vehicle's point: ``omega = omega_r``, ``speed = u_r``,
    ``ubar = u``, ``wbar = r``, ``taudot = 1``) it is the trajectory-tracking (4.2).

    Returns
    -------
    (xe_dot, ye_dot, the_dot)
        m/s, m/s, rad/s.
    """
    xe_dot = omega * ye - speed + ubar * taudot * cos_e     # (4.18)
    ye_dot = -omega * xe + ubar * taudot * sin_e            # (4.18)
    the_dot = wbar * taudot - omega                         # (4.18)
    return xe_dot, ye_dot, the_dot
