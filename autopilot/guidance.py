"""Guidance: the approach angle (4.8, 4.22) and the helmsman line-of-sight (5.3), (5.5).

Both return the angle and its time derivative (the backstepping laws differentiate the
kinematic commands), computed from the error rates the caller supplies. Scalar ``math``
code: these run every control period.
"""
from __future__ import annotations

import math

__all__ = ["approach_angle", "los_lookahead", "los_angle"]


def approach_angle(ye: float, ye_dot: float, direction: float, theta_a: float,
                   k_delta: float) -> tuple[float, float]:
    """Approach angle ``delta = -sign(direction) theta_a tanh(k_delta ye)`` (4.8, 4.22).

    Parameters
    ----------
    ye, ye_dot : float
        Cross-track error (m) and its rate (m/s) in the law's frame.
    direction : float
        The speed whose sign picks the side: u for path following (4.8), taud_dot for
        path tracking (4.22). ``sign(0)`` is taken as +1 so a vehicle at rest still
        approaches the path.
    theta_a : float
        Largest approach angle, rad, 0 < theta_a <= pi/2.
    k_delta : float
        Steepness in 1/m (> 0).

    Returns
    -------
    (delta, delta_dot) : (float, float)
        rad and rad/s.
    """
    sgn = -1.0 if direction < 0.0 else 1.0
    th = math.tanh(k_delta * ye)
    delta = -sgn * theta_a * th
    delta_dot = -sgn * theta_a * k_delta * (1.0 - th * th) * ye_dot
    return delta, delta_dot


def los_lookahead(cc: float, gc: float, s_dot: float, length_m: float,
                  k0: float) -> tuple[float, float]:
    """Helmsman look-ahead ``Delta = 2L - L sat(k0 |cc|)`` (5.5), with sat = tanh.

    Returns ``(Delta, Delta_dot)`` in m and m/s; ``Delta_dot`` uses
    ``d cc/dt = gc s_dot``. Delta stays within (L, 2L].
    """
    a = k0 * abs(cc)
    th = math.tanh(a)
    delta = 2.0 * length_m - length_m * th
    sgn = 1.0 if cc > 0.0 else (-1.0 if cc < 0.0 else 0.0)
    delta_dot = -length_m * (1.0 - th * th) * k0 * sgn * gc * s_dot
    return delta, delta_dot


def los_angle(ye: float, ye_dot: float, delta: float, delta_dot: float) -> tuple[float, float]:
    """LOS angle ``psi_los = atan(-ye / Delta)`` (5.3) and its time derivative.

    ``d/dt atan(-ye/Delta) = (-ye_dot Delta + ye Delta_dot) / (Delta^2 + ye^2)``.
    """
    psi_los = math.atan2(-ye, delta)
    psi_los_dot = (-ye_dot * delta + ye * delta_dot) / (delta * delta + ye * ye)
    return psi_los, psi_los_dot
