"""The truth plant: 3-DOF kinematics (3.17) plus the model's dynamics, and its integrator.

The plant state is the array ``[x, y, psi, u, v, r]`` (local NED m, rad; body m/s, rad/s).
:func:`derivatives` returns its time derivative for a generalized force ``tau`` and an
optional constant ocean current; :func:`rk4_step` integrates any such derivative with a
fixed step. The dynamics come from the very functions the controller uses
(``model.nu_dot``), so a mismatch study is just a plant built with other parameters.

Ocean current: a constant, irrotational current ``(Vc_x, Vc_y)`` in NED. The body
velocities in the state are relative to the water (the hydrodynamics see them), and the
current is added to the kinematics, which is exact for a constant current (Fossen 2011,
sec. 10.3).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

__all__ = ["derivatives", "rk4_step", "STATE_FIELDS"]

STATE_FIELDS = ("x", "y", "psi", "u", "v", "r")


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
    c, s = np.cos(psi), np.sin(psi)
    udot, vdot, rdot = model.nu_dot(u, v, r, tau[0], tau[1], tau[2])
    out = np.empty_like(state, dtype=float)
    # (3.17), plus the current
    out[0] = u * c - v * s + current_m_s[0]
    out[1] = u * s + v * c + current_m_s[1]
    out[2] = r
    out[3] = udot
    out[4] = vdot
    out[5] = rdot
    return out


def rk4_step(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, dt: float) -> np.ndarray:
    """One classical Runge-Kutta step of ``xdot = f(x)`` over ``dt`` (inputs held constant)."""
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def wrap_angle(a):
    """Wrap an angle (or array) to (-pi, pi]."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi
