"""Second-order command filter with magnitude and rate limits (command-filtered backstepping).

J. A. Farrell, M. Polycarpou, M. Sharma, W. Dong, "Command filtered backstepping", IEEE
Trans. Automatic Control 54(6), 2009: instead of differentiating a virtual control
``alpha`` analytically (which, for the AUV laws, brings in the side-slip acceleration and
the ill-conditioned implicit equation 5.25), pass it through the filter::

    x1_dot = x2
    x2_dot = 2 zeta omega_n ( S_R( omega_n / (2 zeta) (S_M(alpha) - x1) ) - x2 )

with ``S_M`` the magnitude limit and ``S_R`` the rate limit (clips). ``x1`` is the
filtered command and ``x2`` its exact time derivative, so both are available without
differentiating anything, ``|x2| <= R`` always, ``|x1| <= M`` once it is (and from the
start when it starts there), and ``x1 -> alpha`` with the filter's bandwidth while no
limit is active. docs/robust-laws.md gives how the laws use it and the Lyapunov argument.

Discrete time: semi-implicit Euler on sub-steps of at most ``0.2 / omega_n`` s, so the
filter is stable and close to its continuous version at any control rate.
"""
from __future__ import annotations

import math

__all__ = ["filter_step", "filter_accel"]


def filter_step(x1: float, x2: float, alpha: float, dt: float, omega_n: float, zeta: float,
                magnitude: float, rate: float) -> tuple[float, float]:
    """Advance the command filter over ``dt`` s toward the command ``alpha``.

    Parameters
    ----------
    x1, x2 : float
        Filtered command and its rate at the start of the period.
    alpha : float
        The raw virtual control (held over the period).
    dt : float
        Period, s (0 returns the state unchanged).
    omega_n, zeta : float
        Natural frequency (rad/s, > 0) and damping ratio (> 0).
    magnitude, rate : float
        Limits of the command (its unit) and of its rate (unit per s), > 0 (inf: none).

    Returns
    -------
    (x1, x2) : float, float
        The state at the end of the period.
    """
    if dt <= 0.0:
        return x1, x2
    a = alpha if alpha < magnitude else magnitude
    if a < -magnitude:
        a = -magnitude
    q = omega_n * dt
    n = 1 if q <= 0.2 else int(math.ceil(q / 0.2))
    h = dt / n
    kp = 0.5 * omega_n / zeta
    kd = 2.0 * zeta * omega_n
    for _ in range(n):
        w = kp * (a - x1)
        if w > rate:
            w = rate
        elif w < -rate:
            w = -rate
        x2 += h * kd * (w - x2)
        x1 += h * x2
    return x1, x2


def filter_accel(x1: float, x2: float, alpha: float, omega_n: float, zeta: float,
                 magnitude: float, rate: float) -> float:
    """``x2_dot`` of the filter at its state ``(x1, x2)`` (the command's second rate)."""
    a = alpha if alpha < magnitude else magnitude
    if a < -magnitude:
        a = -magnitude
    w = 0.5 * omega_n / zeta * (a - x1)
    w = rate if w > rate else (-rate if w < -rate else w)
    return 2.0 * zeta * omega_n * (w - x2)
