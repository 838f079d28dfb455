"""The contract every onboard controller follows.

A controller is a small frozen object holding its gains and the model it uses; its
``step`` is a pure function of (state, path, reference, memory, dt) that returns
(output, new memory). Memory (the virtual target's parameter ``s``/``tau``, filter
states, the previous command for numerical derivatives) is explicit and frozen; nothing
is hidden on the controller or on the plant.

Frames and units: local NED, metres, radians, seconds. ``psi`` is the body heading
(yaw) from x (north) toward y (east); ``u, v, r`` are surge (m/s), sway (m/s) and yaw
rate (rad/s) in the body frame. Generalized forces ``tau_u, tau_v`` are in N,
``tau_r`` in N m (for the unicycle, ``tau_u = F`` and ``tau_r = N`` of 3.15).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

from .frozen import fast_init

__all__ = ["VehicleState", "Reference", "ControlOutput", "Controller"]


@fast_init
@dataclass(frozen=True, slots=True)
class VehicleState:
    """What the autopilot measures (or estimates): pose and body velocities.

    ``current_n_m_s, current_e_m_s``: the on-board estimate of the ocean current (NED,
    m/s; :mod:`autopilot.current`), 0 when the vehicle has no current observer.
    ``sway_force_n``: the on-board estimate of the sway force the design model misses (N;
    :mod:`autopilot.disturbance`), 0 without the disturbance observer.
    """

    x: float
    y: float
    psi: float
    u: float
    v: float = 0.0
    r: float = 0.0
    current_n_m_s: float = 0.0
    current_e_m_s: float = 0.0
    sway_force_n: float = 0.0

    @property
    def beta(self) -> float:
        """Side-slip angle atan2(v, u) in rad (0 without sway, so also at rest)."""
        return math.atan2(self.v, self.u) if self.v else 0.0

    @property
    def vt(self) -> float:
        """Total speed sqrt(u^2 + v^2) in m/s."""
        return math.hypot(self.u, self.v)


@fast_init
@dataclass(frozen=True, slots=True)
class Reference:
    """The time-varying part of the task, handed to the controller every step.

    Attributes
    ----------
    t : float
        Time of this step in s (mission time; the controller never reads a clock).
    u_d, u_d_dot, u_d_ddot : float
        Desired surge (or total) speed for path following, m/s, m/s^2, m/s^3.
    tau_d, tau_d_dot, tau_d_ddot : float
        The scheduled path parameter of the trajectory-tracking target (TT and PT) and
        its first two time derivatives (per s). In coordinated missions the fleet layer
        sets these (tau_0 of chapter 6).
    """

    t: float = 0.0
    u_d: float = 0.0
    u_d_dot: float = 0.0
    u_d_ddot: float = 0.0
    tau_d: float = 0.0
    tau_d_dot: float = 0.0
    tau_d_ddot: float = 0.0


@fast_init
@dataclass(frozen=True, slots=True)
class ControlOutput:
    """One step's command and the figures that describe it.

    Attributes
    ----------
    tau_u, tau_v, tau_r : float
        Generalized forces demanded (N, N, N m); ``tau_v = 0`` when underactuated.
    xe, ye, psie : float
        Path errors in the law's own frame (m, m, rad).
    path_param : float
        The virtual target's path parameter (tau of the path) after this step.
    path_param_ref : float
        The scheduled parameter tau_d (TT and PT); for PF, equal to ``path_param``.
    lyapunov : float
        The law's Lyapunov function at this step (``nan`` where none is defined).
    u_cmd, r_cmd : float
        The kinematic stage's virtual controls (surge or total speed in m/s, yaw rate
        in rad/s) that the dynamic stage tracks.
    beta_dot : float
        Side-slip rate used by the law (rad/s, 0 for the unicycle).
    extras : dict
        Law-specific diagnostics (never needed to run the loop).
    """

    tau_u: float
    tau_v: float
    tau_r: float
    xe: float = 0.0
    ye: float = 0.0
    psie: float = 0.0
    path_param: float = 0.0
    path_param_ref: float = 0.0
    lyapunov: float = float("nan")
    u_cmd: float = 0.0
    r_cmd: float = 0.0
    beta_dot: float = 0.0
    extras: dict = field(default_factory=dict, compare=False)


class Controller(Protocol):
    """What the onboard loop calls. Implementations are frozen dataclasses."""

    def init_memory(self, state: VehicleState, path: Any, ref: Reference,
                    tau0: float | None = None) -> Any:
        """Memory at the start of a task; ``tau0`` (if given) is the virtual target's
        initial path parameter, otherwise the law chooses (nearest point, or tau_d)."""
        ...

    def step(self, state: VehicleState, path: Any, ref: Reference, memory: Any,
             dt: float) -> tuple[ControlOutput, Any]:
        """One control period of length ``dt`` (s): the command and the new memory."""
        ...
