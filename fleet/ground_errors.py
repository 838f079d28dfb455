"""The ground side's re-derivation of the path errors from the telemetry.

The vehicles send their position, heading, sideslip and path parameter; the law's own
cross-track error comes on the wire (NAV_CONTROLLER_OUTPUT), the along-track and course
errors do not. :class:`GroundErrors` computes them from the geometry of each vehicle's
path at its target (for a coordinated fleet, its formation path at that instant), and
the formation error (distance to the slot at the fleet's mean parameter), with the
in-process runner's definitions, so that ``fleet run`` reports the same columns as
``fleet sim``.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["GroundErrors"]


class GroundErrors:
    """xe, ye, psie from a vehicle's path at its target; formation error for a fleet.

    Parameters
    ----------
    mission
        The mission (its ``path``, or its ``coordination`` formation).
    """

    def __init__(self, mission) -> None:
        self.mission = mission
        self.coord = getattr(mission, "coordination", None)

    def errors(self, vid, spec, t, x, y, psi, beta, tau, tau_mean):
        """Errors of vehicle ``vid`` (its ``spec``) at mission times ``t`` (s), from its
        position ``x, y`` (m), heading ``psi`` and sideslip ``beta`` (rad) and path
        parameter ``tau`` (NaN: no target, NaN errors); ``tau_mean`` (the fleet's mean
        parameter, or None) gives the formation error. Returns ``(xe, ye, psie, fe)``
        (``fe`` None without a formation): ``xe`` along the path tangent, ``ye`` across
        it, ``psie = psi + beta - psi_F`` wrapped to [-pi, pi) (``beta`` only for an
        AUV model), ``fe`` the distance to the slot ``p_i(tau_mean, t)``."""
        n = t.size
        xe = np.full(n, np.nan)
        ye = np.full(n, np.nan)
        psie = np.full(n, np.nan)
        fe = np.full(n, np.nan) if self.coord is not None else None
        auv = hasattr(spec.model, "d_u")
        for i in range(n):
            if not np.isfinite(tau[i]):
                continue
            path = (self.coord.formation.path(vid, float(t[i])) if self.coord is not None
                    else self.mission.path)
            try:
                p = path.point(float(tau[i]))
            except Exception:  # noqa: BLE001 - outside the path's range
                continue
            dx, dy = x[i] - float(p.x), y[i] - float(p.y)
            c, s = math.cos(float(p.psi)), math.sin(float(p.psi))
            xe[i] = c * dx + s * dy
            ye[i] = -s * dx + c * dy
            b = beta[i] if (auv and np.isfinite(beta[i])) else 0.0
            psie[i] = (psi[i] + b - float(p.psi) + math.pi) % (2 * math.pi) - math.pi
            if fe is not None and tau_mean is not None and np.isfinite(tau_mean[i]):
                sx, sy = self.coord.formation.slot(vid, float(t[i]), float(tau_mean[i]))
                fe[i] = math.hypot(x[i] - sx, y[i] - sy)
        return xe, ye, psie, fe
