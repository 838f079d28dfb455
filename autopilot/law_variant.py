"""Which form of an AUV law runs: the thesis's literal law or the robust one, and the
motion limits the robust form keeps (docs/robust-laws.md).

``LawVariant.THESIS`` is the law exactly as X. Xiang's thesis writes it (chapter 5): the
side-slip rate is cancelled exactly and the virtual controls are differentiated
analytically. ``LawVariant.ROBUST`` keeps the thesis's kinematic stage and virtual target,
but bounds the virtual controls, passes them through command filters
(:mod:`autopilot.command_filter`) instead of differentiating them, and turns the course
through the sway (:mod:`autopilot.yaw_chain`); see docs/robust-laws.md for the derivation
and its Lyapunov argument.

Limits (:class:`MotionLimits`, :func:`motion_limits`): the speed of the model's design
envelope (:data:`autopilot.allocation.THESIS_ENVELOPES`, the one its default thruster table
is sized for), and, against the surge speed, the largest yaw rate of a steady turn that

* the stern thrusters of the default table can hold (the turn's force from the model's
  own 5.10, :func:`autopilot.allocation.steady_turn_force`, each thrust within its limits),
* with a steady side-slip of at most :data:`BETA_MAX_RAD` (beyond it the hull is sliding
  sideways more than it is moving ahead).
"""
from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass
from enum import Enum

from .allocation import GENERIC_ENVELOPE, THESIS_ENVELOPES, default_table, steady_turn_force

__all__ = ["LawVariant", "MotionLimits", "motion_limits", "BETA_MAX_RAD"]

#: Largest steady side-slip a turn may take, rad (57 degrees).
BETA_MAX_RAD = 1.0
_GRID = 41


class LawVariant(Enum):
    """The literal thesis law or its robust form."""

    THESIS = "thesis"  #: the thesis's law, literally (chapter 5)
    ROBUST = "robust"  #: bounded, command-filtered, course turned through the sway


@dataclass(frozen=True)
class MotionLimits:
    """A model's speed limit and its yaw-rate limit against surge speed.

    Attributes
    ----------
    speed_max_m_s : float
        The design envelope's speed, m/s.
    u_grid : tuple of float
        Surge speeds (m/s, increasing from 0 to ``speed_max_m_s``).
    r_grid : tuple of float
        The largest steady yaw rate at each (rad/s).
    sway_force_max_n : float
        The largest sway force the default table makes at rest (N; every thruster at its
        larger limit with the sign of its sway column, as :class:`autopilot.guard.Envelope`).
    """

    speed_max_m_s: float
    u_grid: tuple[float, ...]
    r_grid: tuple[float, ...]
    sway_force_max_n: float = math.inf

    def yaw_rate_max(self, u_m_s: float) -> float:
        """Largest steady yaw rate at surge speed ``u`` (rad/s; linear in between,
        held beyond the grid)."""
        u = abs(u_m_s)
        ug, rg = self.u_grid, self.r_grid
        if u >= ug[-1]:
            return rg[-1]
        i = bisect.bisect_right(ug, u)
        u0, u1 = ug[i - 1], ug[i]
        return rg[i - 1] + (rg[i] - rg[i - 1]) * (u - u0) / (u1 - u0)


def _largest_turn(model, table, u: float) -> float:
    port = table.thrusters[0]
    ys = abs(port.y_m)
    lo_t, hi_t = -port.max_reverse_n, port.max_forward_n
    uu = u if u > 0.05 else 0.05

    def ok(r: float) -> bool:
        tu, _, tr, v = steady_turn_force(model, uu, r)
        if abs(math.atan2(v, uu)) > BETA_MAX_RAD:
            return False
        return all(lo_t <= t <= hi_t for t in (0.5 * tu + 0.5 * tr / ys,
                                               0.5 * tu - 0.5 * tr / ys))

    lo, hi = 0.0, 4.0
    if not ok(lo):
        return 0.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


@functools.lru_cache(maxsize=64)
def motion_limits(model) -> MotionLimits:
    """The :class:`MotionLimits` of an AUV model (cached per model)."""
    env = THESIS_ENVELOPES.get(str(getattr(model, "name", "")).upper(), GENERIC_ENVELOPE)
    table = default_table(model, env)
    us = tuple(env.speed_m_s * k / (_GRID - 1) for k in range(_GRID))
    rs = tuple(_largest_turn(model, table, u) for u in us)
    sway = sum(abs(b) * max(abs(lo), abs(hi))
               for b, (lo, hi) in zip(table.matrix(0.0)[1], table.bounds_n))
    return MotionLimits(env.speed_m_s, us, rs, float(sway) if sway > 0.0 else math.inf)
