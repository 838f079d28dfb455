"""The smooth transition between fully and under-actuated operation (5.38), (5.40), (5.63), (5.64).

``f(vt) = (pi/2 + asin(clip(k_vt (vt - (vt1 + vt2)/2) / ((vt2 - vt1)/2), -1, 1))) / pi``

``f = 0`` at low speed (the lateral thruster works: fully actuated), ``f = 1`` at high
speed (underactuated). The sway force is blended ``tau_v = f tau_v1 + (1 - f) tau_v2``
with ``tau_v1 = 0``. With ``k_vt = 1`` the blend spans exactly [vt1, vt2]; a larger k_vt
makes it steeper (and reach its ends inside the interval).
"""
from __future__ import annotations

import math
from enum import Enum

__all__ = ["Actuation", "transition_factor"]


class Actuation(Enum):
    """How an AUV law uses the sway force."""

    UNDER = "under"            #: tau_v = 0 (5.10)
    FULL = "full"              #: tau_v from the fully actuated law (5.35, 5.62)
    TRANSITION = "transition"  #: blended by f(vt) (5.40, 5.64)


def transition_factor(vt: float, vt1: float, vt2: float, k_vt: float = 1.0) -> tuple[float, float]:
    """``(f, df/dvt)`` of (5.38)/(5.63); requires ``0 < vt1 < vt2`` and ``k_vt > 0``."""
    half = 0.5 * (vt2 - vt1)
    a = k_vt * (vt - 0.5 * (vt1 + vt2)) / half
    if a <= -1.0:
        return 0.0, 0.0
    if a >= 1.0:
        return 1.0, 0.0
    f = (0.5 * math.pi + math.asin(a)) / math.pi
    dfdvt = (k_vt / half) / (math.pi * math.sqrt(1.0 - a * a))
    return f, dfdvt
