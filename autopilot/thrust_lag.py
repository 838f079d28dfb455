"""Thruster-lag compensation: the allocated thrusts reached in one period, within limits.

Why it is needed (measured, docs/robust-laws-current.md): the AUV path-following laws of
chapter 5 with the thesis's gains (Table 5.3) leave the closed loop a lightly damped yaw
pair. Linearized on a straight line at 1 m/s, INFANTE at 50 Hz with ideal actuators has
its slowest oscillatory modes at ``-0.091 +- 1.415j`` 1/s (damping ratio 0.064). A
first-order thruster lag of ``t_c`` costs ``atan(1.4 t_c)`` of phase at that frequency:
16 degrees at 0.2 s, more than the loop has. The pair moves to ``+0.118 +- 1.363j``
(unstable; already ``+0.023`` at 0.1 s, stable at 0.05 s), the yaw oscillation grows
until the stern pair saturates, and the vehicles of the chapter-6 pipeline end up
spinning at 10 rad/s with a 10 m formation error. Nothing is wrong with the allocation
(it saturates only as a consequence) or with the coordination; the laws are designed
for a force that acts at once, and the thrusters do not deliver it at once.

The fix belongs between the allocation and the thrusters, where the lag is: the vehicle
keeps a model of its thrusters (the same first-order lag, ``T_dot = (c - T)/t_c``, with
its own belief of ``t_c``, from the thruster's data sheet) and commands each thruster so
that, without saturation, the thrust it delivers at the end of the period is the
allocated one (a dead-beat inverse of the lag under the zero-order hold)::

    a     = exp(-dt / t_c)
    T_end = a T_hat + (1 - a) c         (the lag over one held period)
    c     = T_hat + (T_alloc - T_hat) / (1 - a)

The lead beyond the plain command, ``c - T_alloc = a (T_alloc - T_hat) / (1 - a)``, is
scaled by the largest ``s`` in [0, 1] that keeps every thruster within its limits (one
``s`` for all: the thrust vector moves along the straight line towards the allocated one,
the direction the allocation chose with its priorities), so the command is never less
than the uncompensated one. The model's state ``T_hat`` is advanced with the command
actually sent; when the onboard ``t_c`` equals the true one it equals the delivered
thrust exactly (the plant's bank integrates the same linear equation). What is left is
a delay of at most one control period, as with an ideal actuator under the zero-order
hold. A wrong belief leaves a residual lag of the order of the difference (0.05 s still
converges, above).

Pure: the state (the estimated thrusts) is the caller's memory
(:class:`autopilot.vehicle.Vehicle` keeps it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

from .allocation import Allocation, ThrusterTable, room_along

__all__ = ["ThrustLag", "compensate"]


@dataclass(frozen=True, slots=True)
class ThrustLag:
    """The vehicle's model of its thrusters' first-order lag.

    Parameters
    ----------
    time_constant_s : tuple of float
        One time constant per thruster, in table order (s, >= 0; 0: no lag, no lead).
    """

    time_constant_s: tuple[float, ...]

    def __post_init__(self) -> None:
        tcs = tuple(self.time_constant_s)
        for t in tcs:
            if isinstance(t, bool) or not isinstance(t, (int, float)) \
                    or not math.isfinite(t) or t < 0.0:
                raise ValueError(f"time_constant_s: expected finite values >= 0 s, got {t!r}")
        object.__setattr__(self, "time_constant_s", tuple(float(t) for t in tcs))

    @classmethod
    def uniform(cls, table: ThrusterTable, time_constant_s: float) -> "ThrustLag":
        """The same time constant for every thruster of ``table``."""
        return cls((float(time_constant_s),) * table.n)


def compensate(table: ThrusterTable, lag: ThrustLag, thrust_est_n: Sequence[float] | None,
               alloc: Allocation, dt: float) -> tuple[Allocation, tuple[float, ...]]:
    """The thrust commands for one held period, and the thrusts expected at its end.

    Parameters
    ----------
    table : ThrusterTable
        The table ``alloc`` was solved on (its limits bound the commands).
    lag : ThrustLag
        The onboard belief of the thrusters' lag.
    thrust_est_n : sequence of float or None
        The thrusts estimated at the start of the period (N; None: at rest, all 0).
    alloc : Allocation
        The allocation of this period's demand.
    dt : float
        The control period, s (> 0).

    Returns
    -------
    (Allocation, tuple of float)
        ``alloc`` with ``thrust_n`` and ``command_n`` replaced by the compensated
        commands (``tau_demand``, ``tau_achieved``, ``saturated`` and ``scale`` are the
        allocation's: what the law gets), and the thrusts estimated at the end of the
        period.
    """
    n = table.n
    tcs = lag.time_constant_s
    if len(tcs) != n:
        raise ValueError(f"lag: {len(tcs)} time constants for a table of {n} thrusters")
    T_hat = [0.0] * n if thrust_est_n is None else [float(t) for t in thrust_est_n]
    T_al = alloc.thrust_n
    a = [math.exp(-dt / tc) if tc > 0.0 else 0.0 for tc in tcs]
    # the lead beyond the allocated thrust: a (T_alloc - T_hat) / (1 - a)
    lead = [ai * (ta - th) / (1.0 - ai) for ai, ta, th in zip(a, T_al, T_hat)]
    s = room_along(table, T_al, lead)
    cmd = tuple(ta + s * ld for ta, ld in zip(T_al, lead))
    est = tuple(ai * th + (1.0 - ai) * c for ai, th, c in zip(a, T_hat, cmd))
    return replace(alloc, thrust_n=cmd, command_n=table.commands(cmd)), est
