"""The truth plant's thruster bank: first-order lag, saturation, generalized force.

Each thruster i turns a commanded thrust ``c_i`` (N, physical, along its thrust line,
i.e. ``Allocation.thrust_n``) into the thrust it actually delivers, ``T_i``, through

    sat_i(c) = min(max(c, lo_i), hi_i)                (the table's limits)
    T_i_dot  = (sat_i(c_i) - T_i) / t_c,i             (first-order lag)

and the bank exerts ``tau = B(u) @ T`` on the hull (``ThrusterTable.generalized_force``,
the very function the onboard allocator's table uses, so the onboard table and the
truth bank agree unless they are built from different tables on purpose: a mismatch
study). ``B(u)`` is evaluated at the plant's own surge speed, so a tunnel thruster's
fade acts inside the integration step.

The lag stands for the motor and propeller spin-up. Real thruster dynamics are
nonlinear (Yoerger, Cooke and Slotine, IEEE J. Oceanic Eng. 15(3), 1990; Healey et al.,
IEEE J. Oceanic Eng. 20(4), 1995); a first-order lag is the usual simplification. The
default time constant :data:`DEFAULT_TIME_CONSTANT_S` = 0.2 s is an assumed value of the
right order for small AUV thrusters, not a fit: it is about an order of magnitude faster
than the vehicles' own surge response (SIRENE at 1.5 m/s, linearized:
``m_u / (-X_u - 2 X_|u|u u)`` = 4290 / 2775 = 1.5 s). It is not harmless for the yaw
loop, though: the AUV path-following laws with the thesis's gains leave a yaw pair with
a damping ratio of 0.064 at 1.4 rad/s (INFANTE, 50 Hz), which a 0.2 s lag (16 degrees of
phase there) destabilizes; the autopilot compensates the lag it knows of
(:mod:`autopilot.thrust_lag`, ``[world.thrusters] onboard_time_constant_s``;
docs/robust-laws-current.md). A time constant of 0 means an ideal thruster
(``T = sat(c)`` at once).

The bank holds no state: the delivered thrusts are part of the state vector that
``vehicle_sim.world.SimVehicle`` integrates.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from autopilot.allocation import ThrusterTable

__all__ = ["DEFAULT_TIME_CONSTANT_S", "ThrusterBank"]

#: Default first-order time constant of a thruster's thrust response, s.
DEFAULT_TIME_CONSTANT_S = 0.2


@dataclass(frozen=True)
class ThrusterBank:
    """The physical thrusters of one vehicle.

    Parameters
    ----------
    table : ThrusterTable
        Geometry, limits and fade of the real thrusters.
    time_constant_s : float or sequence of float
        First-order lag per thruster (s, >= 0; 0 = no lag); one number for all.

    Raises
    ------
    ValueError
        Naming ``table`` or ``time_constant_s`` (length, sign, finiteness).
    """

    table: ThrusterTable
    time_constant_s: float | tuple[float, ...] = DEFAULT_TIME_CONSTANT_S

    def __post_init__(self) -> None:
        if not isinstance(self.table, ThrusterTable):
            raise ValueError(f"table: expected a ThrusterTable, got {self.table!r}")
        n = self.table.n
        tc = self.time_constant_s
        if isinstance(tc, (int, float)) and not isinstance(tc, bool):
            tcs = (float(tc),) * n
        else:
            tcs = tuple(tc)
            if len(tcs) != n:
                raise ValueError(
                    f"time_constant_s: expected one value or {n} (one per thruster), "
                    f"got {len(tcs)}")
        for name, t in zip(self.table.names, tcs):
            if isinstance(t, bool) or not isinstance(t, (int, float)) \
                    or not math.isfinite(t) or t < 0.0:
                raise ValueError(
                    f"time_constant_s: expected finite values >= 0 s, got {t!r} for "
                    f"thruster {name!r}")
        object.__setattr__(self, "time_constant_s", tuple(float(t) for t in tcs))

    @property
    def n(self) -> int:
        return self.table.n

    @property
    def names(self) -> tuple[str, ...]:
        return self.table.names

    def clip(self, command_n: Sequence[float]) -> tuple[float, ...]:
        """Saturate commanded thrusts (N, physical along each line) at the limits."""
        lo, hi = self.table._lo, self.table._hi
        if len(command_n) != len(lo):
            raise ValueError(
                f"thrust_n: expected {len(lo)} values (thrusters {list(self.names)}), "
                f"got {len(command_n)}")
        out = []
        for c, a, b in zip(command_n, lo, hi):
            c = float(c)
            if not math.isfinite(c):
                raise ValueError(f"thrust_n: expected finite values, got {list(command_n)!r}")
            out.append(a if c < a else (b if c > b else c))
        return tuple(out)

    def rates(self, thrust_n: Sequence[float], clipped_command_n: Sequence[float]
              ) -> list[float]:
        """``T_dot = (sat(c) - T) / t_c`` (N/s); 0 for thrusters without lag."""
        return [(c - t) / tc if tc > 0.0 else 0.0
                for t, c, tc in zip(thrust_n, clipped_command_n, self.time_constant_s)]

    def generalized_force(self, thrust_n: Sequence[float], u_m_s: float
                          ) -> tuple[float, float, float]:
        """``(tau_u, tau_v, tau_r)`` (N, N, N m) of the delivered thrusts at surge speed u."""
        return self.table.generalized_force(thrust_n, u_m_s)
