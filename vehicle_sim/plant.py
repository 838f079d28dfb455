"""The truth plant: 3-DOF kinematics (3.17) plus the model's dynamics, and its integrator.

The plant state is the array ``[x, y, psi, u, v, r]`` (local NED m, rad; body m/s, rad/s).
:func:`derivatives` returns its time derivative for a generalized force ``tau`` and an
optional constant ocean current; :func:`rk4_step` integrates any such derivative with a
fixed step. The dynamics come from the very functions the controller uses
(``model.nu_dot``), so a mismatch study is just a plant built with other parameters.

This module is the one home of the kinematics (:func:`eta_dot`) and of the integrator
(:func:`rk4_step`): :mod:`vehicle_sim.world` (the scalar, per-vehicle truth world) calls
both. :func:`rk4_forced` is ``rk4_step`` on the world's derivative for its commonest case
(6 states, a generalized force, a scalar model), written out in local variables for the
SITL's hot path; it gives the same bits (tests/test_hot_paths.py).

Ocean current: a constant, irrotational current ``(Vc_x, Vc_y)`` in NED. The body
velocities in the state are relative to the water (the hydrodynamics see them), and the
current is added to the kinematics, which is exact for a constant current (Fossen 2011,
sec. 10.3).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

__all__ = ["derivatives", "eta_dot", "rk4_step", "rk4_forced", "STATE_FIELDS"]

STATE_FIELDS = ("x", "y", "psi", "u", "v", "r")


def eta_dot(psi, u, v, cx=0.0, cy=0.0, cos=math.cos, sin=math.sin):
    """The kinematics (3.17) with a constant current: ``(x_dot, y_dot) = R(psi) (u, v) +
    (Vc_x, Vc_y)`` (and ``psi_dot = r``).

    Parameters
    ----------
    psi : float or array
        Heading, rad.
    u, v : float or array
        Body velocities through the water, m/s.
    cx, cy : float
        Constant ocean current in NED, m/s.
    cos, sin
        ``math.cos, math.sin`` (scalars, default) or ``np.cos, np.sin`` (arrays).

    Returns
    -------
    (x_dot, y_dot)
        Velocity over ground in NED, m/s.
    """
    c, s = cos(psi), sin(psi)
    return u * c - v * s + cx, u * s + v * c + cy         # (3.17)


def derivatives(model, state: np.ndarray, tau: tuple[float, float, float],
                current_m_s: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Time derivative of the plant state.

    Parameters
    ----------
    model : UnicycleParams or AUVParams
        Anything with ``nu_dot(u, v, r, tau_u, tau_v, tau_r)``.
    state : array, shape (6,) or (6, n)
        ``[x, y, psi, u, v, r]``; a second axis integrates n vehicles at once.
    tau : (tau_u, tau_v, tau_r)
        Generalized forces acting (N, N, N m), scalars or arrays of length n.
    current_m_s : (float, float)
        Constant ocean current in NED, m/s.
    """
    x, y, psi, u, v, r = state
    udot, vdot, rdot = model.nu_dot(u, v, r, tau[0], tau[1], tau[2])
    out = np.empty_like(state, dtype=float)
    # (3.17), plus the current
    out[0], out[1] = eta_dot(psi, u, v, current_m_s[0], current_m_s[1], np.cos, np.sin)
    out[2] = r
    out[3] = udot
    out[4] = vdot
    out[5] = rdot
    return out


def rk4_step(f: Callable, x, h: float):
    """One classical Runge-Kutta step of ``xdot = f(x)`` over ``h`` (inputs held constant).

    ``x`` is a list of floats (the truth world's hot path: plain floats, no arrays) or
    an array (a new array is returned; with shape (6, n) each row is one state component
    of n vehicles). ``f`` gets a list either way and returns a sequence of the same length.
    """
    k1 = f(x)
    hh = 0.5 * h
    k2 = f([a + hh * b for a, b in zip(x, k1)])
    k3 = f([a + hh * b for a, b in zip(x, k2)])
    k4 = f([a + h * b for a, b in zip(x, k3)])
    h6 = h / 6.0
    out = [a + h6 * (b + 2.0 * (c + d) + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
    return out if type(x) is list else np.array(out)


def rk4_forced(nu_dot: Callable, x, h: float, nsub: int, tau: tuple[float, float, float],
               cx: float = 0.0, cy: float = 0.0) -> list[float]:
    """``nsub`` steps of :func:`rk4_step` over ``h`` of the 6-state plant ``[x, y, psi, u,
    v, r]`` (Python floats) under a constant generalized force ``tau``, with ``nu_dot`` a
    scalar closure (:meth:`autopilot.models.AUVParams.scalar_nu_dot`) and a constant
    current ``(cx, cy)``: bitwise what ``rk4_step`` gives with the truth world's
    derivative (:func:`eta_dot` (3.17) and ``nu_dot``), the same operations in the same
    order, in local variables instead of lists (the truth world's hot path; the tests
    compare the two). The stage positions are not formed: no derivative reads them.
    """
    cos, sin = math.cos, math.sin
    tu, tv, tr = tau
    hh = 0.5 * h
    h6 = h / 6.0
    X, Y, P, U, V, R = x
    for _ in range(nsub):
        c, s = cos(P), sin(P)                               # k1, (3.17)
        x1, y1 = U * c - V * s + cx, U * s + V * c + cy
        u1, v1, r1 = nu_dot(U, V, R, tu, tv, tr)
        p2, u2, v2, r2 = P + hh * R, U + hh * u1, V + hh * v1, R + hh * r1
        c, s = cos(p2), sin(p2)                             # k2
        x2, y2 = u2 * c - v2 * s + cx, u2 * s + v2 * c + cy
        ud2, vd2, rd2 = nu_dot(u2, v2, r2, tu, tv, tr)
        p3, u3, v3, r3 = P + hh * r2, U + hh * ud2, V + hh * vd2, R + hh * rd2
        c, s = cos(p3), sin(p3)                             # k3
        x3, y3 = u3 * c - v3 * s + cx, u3 * s + v3 * c + cy
        ud3, vd3, rd3 = nu_dot(u3, v3, r3, tu, tv, tr)
        p4, u4, v4, r4 = P + h * r3, U + h * ud3, V + h * vd3, R + h * rd3
        c, s = cos(p4), sin(p4)                             # k4
        x4, y4 = u4 * c - v4 * s + cx, u4 * s + v4 * c + cy
        ud4, vd4, rd4 = nu_dot(u4, v4, r4, tu, tv, tr)
        X = X + h6 * (x1 + 2.0 * (x2 + x3) + x4)
        Y = Y + h6 * (y1 + 2.0 * (y2 + y3) + y4)
        P = P + h6 * (R + 2.0 * (r2 + r3) + r4)
        U = U + h6 * (u1 + 2.0 * (ud2 + ud3) + ud4)
        V = V + h6 * (v1 + 2.0 * (vd2 + vd3) + vd4)
        R = R + h6 * (r1 + 2.0 * (rd2 + rd3) + rd4)
    return [X, Y, P, U, V, R]


def wrap_angle(a):
    """Wrap an angle (or array) to (-pi, pi]."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi
