"""Physical feasibility of each AUV vehicle's task, checked before the run.

Where physics makes a setting impossible, the mission is refused with the numbers
(docs/robust-laws.md, "What the validator refuses"). For every vehicle running an AUV
path law:

* the speed along the path it is asked for: PF the largest ``u_d`` of its speed profile,
  PT/TT ``ubar tau_dot`` of its schedule;
* the largest curvature |cc| of the stretch of path the run can cover (from its start
  parameter, the duration times the speed, 20 % margin), sampled;
* robust law: the speed against the model's design speed, and the yaw rate a steady
  turn there needs, ``r = speed |cc|``, against the law's yaw-rate limit at that speed
  (``yaw_rate_max_rad_s``, or :func:`autopilot.law_variant.motion_limits`: what the
  thrusters hold with at most 1 rad of side-slip); the thesis's literal law has no limit
  and is not checked against them;
* with ``[world.thrusters] enabled``: the generalized force of that steady turn
  (:func:`autopilot.allocation.steady_turn_force`, the model's own 5.10) against what
  the stern thrusters of the default table can give (each ``T = tau_u/2 +- tau_r/(2 y)``
  within its limits), whatever the variant.

A refused vehicle raises :class:`MissionError` naming ``vehicle[i].controller`` with the
needed and the available figures.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.allocation import default_table, steady_turn_force
from autopilot.law_variant import LawVariant, motion_limits
from autopilot.loop import Mode
from autopilot.models import AUVParams

from .errors import MissionError

__all__ = ["TurnDemand", "turn_demand", "check_feasibility"]

_SAMPLES = 4001


class TurnDemand:
    """The steadiest turn a vehicle's task asks for (see :func:`turn_demand`)."""

    __slots__ = ("speed_m_s", "curvature_1_m", "tau", "yaw_rate_rad_s")

    def __init__(self, speed_m_s: float, curvature_1_m: float, tau: float) -> None:
        self.speed_m_s = speed_m_s
        self.curvature_1_m = curvature_1_m
        self.tau = tau
        self.yaw_rate_rad_s = speed_m_s * curvature_1_m


def turn_demand(mission, spec) -> TurnDemand:
    """Speed, largest curvature (and where) and yaw rate of ``spec``'s task."""
    path = mission.path
    T = mission.duration_s
    sched = spec.reference.schedule
    if spec.mode is Mode.PATH_FOLLOWING:
        speed = max(abs(v) for _, v in spec.reference.speed.points)
        tau0 = spec.tau0 if spec.tau0 is not None else max(path.tau_min, 0.0)
    else:
        speed = None
        tau0 = spec.tau0 if spec.tau0 is not None else sched.tau0
    lo = max(path.tau_min, min(tau0, sched.tau0) if spec.mode is not Mode.PATH_FOLLOWING
             else tau0)
    if spec.mode is Mode.PATH_FOLLOWING:
        ub0 = float(path.point(float(min(max(tau0, path.tau_min), path.tau_max))).ubar)
        span = 1.2 * speed * T / ub0
    else:
        span = 1.2 * abs(sched.tau_dot) * T + abs(tau0 - sched.tau0)
    hi = min(path.tau_max, lo + span)
    if not hi > lo:
        hi = lo
    taus = np.linspace(lo, hi, _SAMPLES)
    pts = path.point(taus)
    cc = np.abs(np.asarray(pts.cc, dtype=float)) * np.ones_like(taus)
    if speed is None:
        sp = np.abs(np.asarray(pts.ubar, dtype=float) * sched.tau_dot) * np.ones_like(taus)
        rr = sp * cc
        k = int(np.argmax(rr))
        return TurnDemand(float(sp[k]), float(cc[k]), float(taus[k]))
    k = int(np.argmax(cc))
    return TurnDemand(float(speed), float(cc[k]), float(taus[k]))


def _where(spec) -> str:
    return f"vehicle[{spec.index}].controller"


def check_feasibility(mission) -> None:
    """Refuse (:class:`MissionError`) a vehicle whose task the vehicle cannot fly."""
    th = mission.world.thrusters
    for spec in mission.vehicles:
        model = spec.model
        if not isinstance(model, AUVParams):
            continue
        if spec.mode not in (Mode.PATH_FOLLOWING, Mode.PATH_TRACKING, Mode.TRAJECTORY_TRACKING):
            continue
        d = turn_demand(mission, spec)
        gains = spec.law.gains_type(**spec.gains)
        variant = getattr(gains, "variant", LawVariant.THESIS)
        lim = motion_limits(model)
        w_max = getattr(gains, "yaw_rate_max_rad_s", None)
        if w_max is None:
            w_max = lim.yaw_rate_max(d.speed_m_s)
        if variant is LawVariant.ROBUST and d.speed_m_s > lim.speed_max_m_s:
            raise MissionError(
                mission.file, _where(spec),
                f"speed out of the envelope: {model.name} is asked for {d.speed_m_s:.3g} m/s "
                f"along the path, but its design speed (what its thrusters are sized for) is "
                f"{lim.speed_max_m_s:.3g} m/s",
                value=spec.controller.value, expected=f"a speed <= {lim.speed_max_m_s:.3g} m/s")
        head = (f"{model.name} at {d.speed_m_s:.3g} m/s on the path's curvature "
                f"{d.curvature_1_m:.3g} 1/m (tau = {d.tau:.4g}) needs a steady yaw rate of "
                f"{d.yaw_rate_rad_s:.3g} rad/s")
        if variant is LawVariant.ROBUST and d.yaw_rate_rad_s > w_max:
            raise MissionError(
                mission.file, _where(spec),
                f"infeasible turn: {head}, but the law's yaw-rate limit at that speed is "
                f"{w_max:.3g} rad/s",
                value=spec.controller.value,
                expected=(f"a lower speed, a gentler path (curvature <= "
                          f"{w_max / max(d.speed_m_s, 1e-12):.3g} 1/m at this speed), or "
                          f"gains.yaw_rate_max_rad_s >= {d.yaw_rate_rad_s:.3g} (within the "
                          f"thrusters' limits)"))
        if not th.enabled:
            continue
        tau_u, _, tau_r, v = steady_turn_force(model, d.speed_m_s, d.yaw_rate_rad_s)
        table = default_table(model, with_tunnel=th.tunnel,
                              tunnel_u_half_m_s=th.tunnel_u_half_m_s)
        port, stbd = table.thrusters[0], table.thrusters[1]
        ys = abs(port.y_m)
        need = (0.5 * tau_u + 0.5 * tau_r / ys, 0.5 * tau_u - 0.5 * tau_r / ys)
        lo_t, hi_t = -port.max_reverse_n, port.max_forward_n
        if all(lo_t <= t <= hi_t for t in need):
            continue
        # the largest yaw moment the stern pair gives while making tau_u
        room = min(hi_t - 0.5 * tau_u, 0.5 * tau_u - lo_t)
        avail = 2.0 * ys * max(room, 0.0)
        raise MissionError(
            mission.file, _where(spec),
            f"infeasible turn: {head}, i.e. a surge force of {tau_u:.4g} N and a yaw "
            f"moment of {abs(tau_r):.4g} N m (side-slip {math.atan2(v, d.speed_m_s):.3g} rad); "
            f"the stern thrusters would have to push {need[0]:.4g} N ({port.name}) and "
            f"{need[1]:.4g} N ({stbd.name}) within {lo_t:.4g}..{hi_t:.4g} N each, and give at "
            f"most {avail:.4g} N m of yaw moment with that surge force",
            value=spec.controller.value,
            expected="a lower speed or a gentler path")
