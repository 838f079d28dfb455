"""Force-disturbance observer: what the design model leaves out, estimated and cancelled.

The AUV laws are designed on the simplified model (5.10) and have no integral action:
any force the model does not have becomes a steady error. On INFANTE's full model
(Table 6.1 with Y_r, N_v, N_|v|v and X_vv, :data:`autopilot.models.INFANTE_FULL`) the
surge coupling ``X_vv v^2`` is -224 N on the R = 20 m circle at 4 m/s, and the surge law
(5.11), ``m_u k4 (u - u_d)`` with ``k4 = 0.1`` 1/s, answers it with a speed deficit of
``224 / (2376.5 * 0.1)`` = 0.94 m/s; the yaw couplings ``N_v u v + N_|v|v |v| v`` give the
yaw loop a steady moment error in the same way (measured on the circles example: speeds
0.81, 1.55, 2.29, 3.13 m/s instead of 1, 2, 3, 4, cross-track errors up to 2.5 m).

The observer (generalized momentum form, no differentiation of measurements): for each
actuated degree of freedom k (surge, yaw) with design mass ``m_k`` and design-model
force ``f_k(nu)`` (Coriolis and damping of 5.10),

    m_k nu_k_dot = tau_k + f_k(nu) + d_k          (d_k: what the model misses)
    P_pred   = m_k nu_k[n-1] + dt (tau_k[n-1] + (f_k(nu[n-1]) + f_k(nu[n]))/2 + d_hat)
    d_hat   += K dt (m_k nu_k[n] - P_pred) / dt

so that ``d_hat_dot = K (d - d_hat)``: a first-order estimate of bandwidth K, whatever the
law does. The vehicle then commands ``tau_k - d_hat_k``; once ``d_hat = d`` the plant
behaves, in the actuated DOFs, as the design model with the law's force, and the law's
own Lyapunov argument applies (a cascade: the estimation error decays exponentially and
enters the closed loop as a bounded input). The sway DOF is not actuated (underactuated
laws); its coupling ``Y_r u r`` changes the steady side-slip (measured, full model:
-0.318 rad instead of -0.356 on R = 20 m), which the literal laws see through the measured
beta. The same observer estimates that sway force too (``d_v``, with the sway force the
law applied, 0 underactuated); it is not cancelled (nothing may push sideways at speed)
but handed to the laws in ``VehicleState.sway_force_n``: the robust path following turns
the course through the sway (:mod:`autopilot.yaw_chain`) and needs the sway equation
right, or its course rate misses its command by a constant ratio (docs/robust-laws.md
section 4.1).

``tau[n-1]`` is the force applied over the previous period: the allocation's achieved
force (with thrusters; saturation included), else the command. Default K = 0.5 rad/s:
below the yaw loop's own 1.4 rad/s oscillation (docs/robust-laws-current.md) and fast
compared with the coordination. The estimate is bounded by ``max_force_n`` and
``max_moment_n_m``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["DisturbanceObserverGains", "DisturbanceEstimate", "observe"]


@dataclass(frozen=True, slots=True)
class DisturbanceObserverGains:
    """Gains of the force-disturbance observer.

    Parameters
    ----------
    bandwidth_rad_s : float
        K, rad/s (> 0). Default 0.5.
    max_force_n, max_moment_n_m : float
        Bounds of the surge-force and yaw-moment estimates (N, N m; > 0).
    """

    bandwidth_rad_s: float = 0.5
    max_force_n: float = 5000.0
    max_moment_n_m: float = 10000.0

    def __post_init__(self) -> None:
        for name in ("bandwidth_rad_s", "max_force_n", "max_moment_n_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class DisturbanceEstimate:
    """The observer's memory: the last measurement, its model forces, the estimates.

    ``u, r`` (m/s, rad/s), ``f_u, f_r`` (design-model forces at them, N, N m), ``d_u, d_r``
    (estimated disturbance, N, N m), ``tau_u, tau_r`` (force applied since, N, N m); the
    same for sway: ``v``, ``f_v``, ``d_v`` (N, estimated, not cancelled), ``tau_v``.
    """

    u: float
    r: float
    f_u: float
    f_r: float
    d_u: float = 0.0
    d_r: float = 0.0
    tau_u: float = 0.0
    tau_r: float = 0.0
    v: float = 0.0
    f_v: float = 0.0
    d_v: float = 0.0
    tau_v: float = 0.0


def _clip(x: float, lim: float) -> float:
    return lim if x > lim else (-lim if x < -lim else x)


def observe(gains: DisturbanceObserverGains, model, memory: DisturbanceEstimate | None,
            u: float, v: float, r: float, dt: float) -> DisturbanceEstimate:
    """Update the estimate with the velocities measured now (m/s, m/s, rad/s).

    ``model`` is the design model (``AUVParams``: ``m_u, m_v, m_r, d_u, d_r``);
    ``dt`` the time since the previous measurement (s). The applied force of the coming
    period is recorded with :func:`applied`.
    """
    m_u, m_v, m_r = model.m_u, model.m_v, model.m_r
    f_u = m_v * v * r - float(model.d_u(u)) * u              # (5.10) without tau
    f_r = (m_u - m_v) * u * v - float(model.d_r(r)) * r
    f_v = -m_u * u * r - float(model.d_v(v)) * v
    if memory is None:
        return DisturbanceEstimate(u, r, f_u, f_r, v=v, f_v=f_v)
    m = memory
    k = gains.bandwidth_rad_s * dt
    res_u = m_u * (u - m.u) - dt * (m.tau_u + 0.5 * (m.f_u + f_u) + m.d_u)
    res_r = m_r * (r - m.r) - dt * (m.tau_r + 0.5 * (m.f_r + f_r) + m.d_r)
    res_v = m_v * (v - m.v) - dt * (m.tau_v + 0.5 * (m.f_v + f_v) + m.d_v)
    d_u = _clip(m.d_u + k * res_u / dt, gains.max_force_n)
    d_r = _clip(m.d_r + k * res_r / dt, gains.max_moment_n_m)
    d_v = _clip(m.d_v + k * res_v / dt, gains.max_force_n)
    return DisturbanceEstimate(u, r, f_u, f_r, d_u, d_r, m.tau_u, m.tau_r, v, f_v, d_v,
                               m.tau_v)


def applied(memory: DisturbanceEstimate, tau_u: float, tau_r: float,
            tau_v: float = 0.0) -> DisturbanceEstimate:
    """The estimate with the force that acts over the coming period recorded."""
    m = memory
    return DisturbanceEstimate(m.u, m.r, m.f_u, m.f_r, m.d_u, m.d_r, tau_u, tau_r, m.v,
                               m.f_v, m.d_v, tau_v)
