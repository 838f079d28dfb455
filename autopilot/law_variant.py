"""Which form of an AUV law runs: the thesis's literal law or the robust one, and the
motion limits the robust form keeps (docs/robust-laws.md).

``LawVariant.THESIS`` is the law exactly as X. Xiang's thesis writes it (5.1-5.64): the
side-slip rate is cancelled exactly and the virtual controls are differentiated
analytically. ``LawVariant.ROBUST`` (the default) keeps the thesis's kinematic stage
and virtual target, but bounds the virtual controls, passes them through command filters
(:mod:`autopilot.command_filter`) instead of differentiating them, and feeds the side-slip
rate forward only through a low-pass filter; see docs/robust-laws.md for the derivation
and its Lyapunov argument.

:func:`design_limits` gives the speed and yaw-rate limits of a model: those its default
thruster table is sized for (:data:`autopilot.allocation.THESIS_ENVELOPES`), so a law that
keeps within them does not saturate the thrusters in steady motion.
"""
from __future__ import annotations

from enum import Enum

from .allocation import GENERIC_ENVELOPE, THESIS_ENVELOPES

__all__ = ["LawVariant", "design_limits"]


class LawVariant(Enum):
    """The literal thesis law or its robust form."""

    THESIS = "thesis"  #: the thesis's law, literally (5.1-5.64)
    ROBUST = "robust"  #: bounded, command-filtered, side-slip rate low-passed (the default)


def design_limits(model) -> tuple[float, float]:
    """``(speed_max_m_s, yaw_rate_max_rad_s)`` of a model's design envelope.

    The envelope the default thruster table is sized for
    (:func:`autopilot.allocation.default_table`): its speed, and its steady yaw rate
    times its thrust margin (1.5), the margin the table keeps for transients: SIRENE
    2.0 m/s and 0.825 rad/s, INFANTE 4.0 m/s and 0.3 rad/s, any other model 2.0 m/s and
    0.45 rad/s.
    """
    env = THESIS_ENVELOPES.get(str(getattr(model, "name", "")).upper(), GENERIC_ENVELOPE)
    return env.speed_m_s, env.yaw_rate_rad_s * env.margin
