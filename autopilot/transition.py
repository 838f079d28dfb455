"""The smooth transition between fully and under-actuated operation (5.38), (5.40), (5.63), (5.64).

The blend factor ``f(vt)`` goes from 0 at low speed (the lateral thruster works: fully
actuated) to 1 at high speed (underactuated). The sway force is blended
``tau_v = f tau_v1 + (1 - f) tau_v2`` with ``tau_v1 = 0``. With the normalized speed

    a = clip(k_vt (vt - (vt1 + vt2)/2) / ((vt2 - vt1)/2), -1, 1)

two shapes (:class:`Blend`):

- ``SMOOTHSTEP`` (the default): ``f = (1 + (3 a - a^3)/2) / 2``, the C1 cubic
  smoothstep ``3 x^2 - 2 x^3`` of ``x = (a + 1)/2``. Its slope
  ``df/dvt = (3/4) (1 - a^2) k_vt / half`` is bounded (largest, ``1.5 / (vt2 - vt1)`` for
  k_vt = 1, in the middle of the band) and zero at both ends, so the commands that depend
  on f, and on ``f_dot = f'(vt) vt_dot``, have no kink and no spike at vt1 and vt2.
- ``ARCSINE``, the thesis's (5.38): ``f = (pi/2 + asin a) / pi``. Continuous, but its
  slope ``1/(pi sqrt(1 - a^2))`` is infinite at both ends of the band: the commands have
  a square-root cusp there (1 - f ~ sqrt(vt2 - vt)), measured as the largest tau_v step
  inside the band being 187 times the largest outside it (tests/test_transition.py).

With ``k_vt = 1`` the blend spans exactly [vt1, vt2]; a larger k_vt makes it steeper (and
reach its ends inside the interval).
"""
from __future__ import annotations

import math
from enum import Enum

__all__ = ["Actuation", "Blend", "transition_factor"]


class Actuation(Enum):
    """How an AUV law uses the sway force."""

    UNDER = "under"            #: tau_v = 0 (5.10)
    FULL = "full"              #: tau_v from the fully actuated law (5.35, 5.62)
    TRANSITION = "transition"  #: blended by f(vt) (5.40, 5.64)


class Blend(Enum):
    """Shape of the transition factor f(vt)."""

    SMOOTHSTEP = "smoothstep"  #: C1 cubic, bounded slope, zero slope at the ends (default)
    ARCSINE = "arcsine"        #: the thesis's (5.38), infinite slope at the ends


def transition_factor(vt: float, vt1: float, vt2: float, k_vt: float = 1.0,
                      blend: Blend = Blend.SMOOTHSTEP) -> tuple[float, float]:
    """``(f, df/dvt)`` of the blend; requires ``0 < vt1 < vt2`` and ``k_vt > 0``.

    ``blend`` picks the shape (default the C1 smoothstep; ``Blend.ARCSINE`` is (5.38),
    (5.63)).
    """
    half = 0.5 * (vt2 - vt1)
    a = k_vt * (vt - 0.5 * (vt1 + vt2)) / half
    if a <= -1.0:
        return 0.0, 0.0
    if a >= 1.0:
        return 1.0, 0.0
    if blend is Blend.ARCSINE:
        f = (0.5 * math.pi + math.asin(a)) / math.pi
        dfdvt = (k_vt / half) / (math.pi * math.sqrt(1.0 - a * a))
        return f, dfdvt
    f = 0.5 + 0.25 * a * (3.0 - a * a)
    dfdvt = 0.75 * (1.0 - a * a) * k_vt / half
    return f, dfdvt
