"""The mission plan: uploaded MAVLink mission items turned into the path the vehicle follows.

An upload of NAV_WAYPOINT items becomes a :class:`autopilot.paths.WaypointPath` (C2
cubic spline through the waypoints, parameterized by chord length in m); one
NAV_LOITER_TURNS item becomes an :class:`autopilot.paths.Circle` about its position
(radius ``|param3|``, clockwise seen from above for ``param3 > 0``, ``param1`` turns, 0 =
forever), starting at the vehicle's bearing from the centre; DO_CHANGE_SPEED (``param2``,
m/s) sets the speed from the start, or from the waypoint it follows. :func:`build_plan`
does the conversion and its checks (``docs/mavlink.md`` lists them) and returns a
:class:`PathPlan`; following it (waypoints reached, mission complete) is the SITL's
(:class:`vehicle_sim.sitl.Sitl`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Sequence

from autopilot.paths import Circle, Path, WaypointPath
from comms.mavlink_codec import LocalGeo, mavlink
from comms.mavlink_mission import GLOBAL_FRAMES, MissionItem

__all__ = ["PlanKind", "PathPlan", "build_plan", "check_item", "MAX_SPEED_M_S",
           "MIN_LOITER_RADIUS_M"]

#: Largest speed a mission, a command or CRUISE_SPEED may ask for, m/s.
MAX_SPEED_M_S = 5.0
#: Smallest loiter radius, m.
MIN_LOITER_RADIUS_M = 0.5

_F = mavlink


class PlanKind(Enum):
    NONE = "none"
    FILE = "file"
    WAYPOINTS = "waypoints"
    LOITER = "loiter"


@dataclass(frozen=True)
class PathPlan:
    """What the vehicle follows.

    Attributes
    ----------
    kind : PlanKind
    path : Path or None
        The baseline path (formation offsets are applied on top).
    knots : tuple of float
        Path parameter of each waypoint (WAYPOINTS).
    wp_seqs : tuple of int
        Mission item sequence number of each waypoint.
    tau_end : float
        Path parameter where the mission is complete (``inf``: never).
    speeds : tuple of (int, float)
        ``(waypoint index, speed m/s)``: DO_CHANGE_SPEED taking effect when that
        waypoint is reached (index -1: from the start).
    tau_per_speed : float
        Schedule rate per m/s of speed (path parameter per metre): 1 for chord-length
        waypoint paths, ``1/R`` for a circle; for a file path, the file's
        ``tau_dot / speed``.
    schedule_tau0 : float
        Where the TT schedule starts.
    target_tau0 : float or None
        Where the law's virtual target starts (``autopilot.loop.Task.tau0``; None: the
        law places it, e.g. at the point of the path nearest to the vehicle).
    item_seq : int
        The current item for MISSION_CURRENT when there are no waypoints (a loiter).
    total_items : int
        Number of mission items (0 for a file path).
    length_m : float
        Approximate path length (reporting).
    """

    kind: PlanKind = PlanKind.NONE
    path: Path | None = None
    knots: tuple[float, ...] = ()
    wp_seqs: tuple[int, ...] = ()
    tau_end: float = math.inf
    speeds: tuple[tuple[int, float], ...] = ()
    tau_per_speed: float = 1.0
    schedule_tau0: float = 0.0
    target_tau0: float | None = None
    item_seq: int = 0
    total_items: int = 0
    length_m: float = math.inf

    @property
    def initial_speed(self) -> float | None:
        for idx, v in self.speeds:
            if idx < 0:
                return v
        return None


def _item_xy(it: MissionItem, geo: LocalGeo) -> tuple[tuple[float, float] | None, int, str]:
    """Local NED (m) of a positional item, or (None, MAV_MISSION_RESULT, reason)."""
    if it.frame in GLOBAL_FRAMES:
        lat, lon = it.x * 1e-7, it.y * 1e-7
        if not abs(lat) <= 90.0:
            return None, _F.MAV_MISSION_INVALID_PARAM5_X, \
                f"item {it.seq}: latitude {lat:g} deg out of [-90, 90]"
        if not abs(lon) <= 180.0:
            return None, _F.MAV_MISSION_INVALID_PARAM6_Y, \
                f"item {it.seq}: longitude {lon:g} deg out of [-180, 180]"
        return geo.to_local(lat, lon), _F.MAV_MISSION_ACCEPTED, ""
    if it.frame == _F.MAV_FRAME_LOCAL_NED:
        return (it.x * 1e-4, it.y * 1e-4), _F.MAV_MISSION_ACCEPTED, ""
    return None, _F.MAV_MISSION_UNSUPPORTED_FRAME, \
        (f"item {it.seq}: frame {it.frame} not supported (global frames or "
         f"MAV_FRAME_LOCAL_NED)")


def check_item(it: MissionItem, geo: LocalGeo) -> tuple[int, str] | None:
    """The refusal of one item on its own, as it arrives (a positional item in a frame
    the vehicle does not support), or None; :func:`build_plan` checks the rest."""
    if it.command in (_F.MAV_CMD_NAV_WAYPOINT, _F.MAV_CMD_NAV_LOITER_TURNS):
        xy, res, why = _item_xy(it, geo)
        if xy is None and res == _F.MAV_MISSION_UNSUPPORTED_FRAME:
            return res, why
    return None


def build_plan(items: Sequence[MissionItem], geo: LocalGeo, *,
               vehicle_xy: tuple[float, float] = (0.0, 0.0),
               fence_radius_m: float | None = None
               ) -> tuple[PathPlan | None, int, str, bool]:
    """Turn uploaded items into a :class:`PathPlan`.

    Returns
    -------
    plan : PathPlan or None
        None for an empty upload (clear) or when refused.
    result : int
        MAV_MISSION_RESULT.
    reason : str
        Why it was refused ("" when accepted).
    non_finite : bool
        Whether the refusal is a non-finite field (counted as bad input).
    """
    if not items:
        return None, _F.MAV_MISSION_ACCEPTED, "", False
    points: list[tuple[float, float]] = []
    seqs: list[int] = []
    speeds: list[tuple[int, float]] = []
    loiter = None
    for it in items:
        cmd = it.command
        if cmd == _F.MAV_CMD_NAV_WAYPOINT:
            xy, res, why = _item_xy(it, geo)
            if xy is None:
                return None, res, why, False
            points.append(xy)
            seqs.append(it.seq)
        elif cmd == _F.MAV_CMD_NAV_LOITER_TURNS:
            xy, res, why = _item_xy(it, geo)
            if xy is None:
                return None, res, why, False
            if not (math.isfinite(it.param1) and it.param1 >= 0.0):
                return None, _F.MAV_MISSION_INVALID_PARAM1, \
                    f"item {it.seq}: loiter turns {it.param1!r}: expected a finite number >= 0", \
                    not math.isfinite(it.param1)
            if not (math.isfinite(it.param3) and abs(it.param3) >= MIN_LOITER_RADIUS_M):
                return None, _F.MAV_MISSION_INVALID_PARAM3, \
                    (f"item {it.seq}: loiter radius {it.param3!r} m: expected a finite "
                     f"|radius| >= {MIN_LOITER_RADIUS_M:g} m"), not math.isfinite(it.param3)
            if loiter is not None:
                return None, _F.MAV_MISSION_UNSUPPORTED, \
                    f"item {it.seq}: only one NAV_LOITER_TURNS per mission", False
            loiter = (xy, it.param1, it.param3, it.seq)
        elif cmd == _F.MAV_CMD_DO_CHANGE_SPEED:
            v = it.param2
            if v in (-1.0, -2.0):
                continue
            if not (math.isfinite(v) and 0.0 < v <= MAX_SPEED_M_S):
                return None, _F.MAV_MISSION_INVALID_PARAM2, \
                    (f"item {it.seq}: speed {v!r} m/s: expected a value in "
                     f"(0, {MAX_SPEED_M_S:g}]"), not math.isfinite(v)
            speeds.append((len(points) - 1, float(v)))
        else:
            name = _F.enums["MAV_CMD"][cmd].name if cmd in _F.enums["MAV_CMD"] else str(cmd)
            return None, _F.MAV_MISSION_UNSUPPORTED, \
                (f"item {it.seq}: {name} not supported (NAV_WAYPOINT, NAV_LOITER_TURNS, "
                 "DO_CHANGE_SPEED)"), False
    fence = fence_radius_m if fence_radius_m is not None else math.inf
    if loiter is not None:
        if points:
            return None, _F.MAV_MISSION_UNSUPPORTED, \
                "a mission is either waypoints or one NAV_LOITER_TURNS, not both", False
        (cx, cy), turns, radius, seq = loiter
        R = abs(radius)
        if math.hypot(cx, cy) + R > fence:
            return None, _F.MAV_MISSION_DENIED, \
                (f"item {seq}: the loiter circle reaches {math.hypot(cx, cy) + R:.1f} m from "
                 f"home, beyond FENCE_RADIUS {fence:g} m"), False
        phase = math.atan2(vehicle_xy[1] - cy, vehicle_xy[0] - cx)
        path = Circle(center_m=(cx, cy), radius_m=R, phase_rad=phase,
                      direction=1 if radius > 0 else -1)
        tau_end = 2.0 * math.pi * turns if turns > 0 else math.inf
        return PathPlan(PlanKind.LOITER, path, (), (), tau_end,
                        tuple((-1, v) for _, v in speeds), 1.0 / R, 0.0, None, seq,
                        len(items), R * tau_end), _F.MAV_MISSION_ACCEPTED, "", False
    if len(points) < 2:
        return None, _F.MAV_MISSION_INVALID, \
            f"a waypoint path needs at least 2 NAV_WAYPOINT items, got {len(points)}", False
    for (x, y), seq in zip(points, seqs):
        if math.hypot(x, y) > fence:
            return None, _F.MAV_MISSION_DENIED, \
                (f"item {seq}: waypoint {math.hypot(x, y):.1f} m from home, beyond "
                 f"FENCE_RADIUS {fence:g} m"), False
    try:
        path = WaypointPath(points)
    except ValueError as exc:
        return None, _F.MAV_MISSION_INVALID, str(exc), False
    knots = tuple(float(k) for k in path.knots)
    return PathPlan(PlanKind.WAYPOINTS, path, knots, tuple(seqs), knots[-1], tuple(speeds),
                    1.0, 0.0, None, seqs[0], len(items), knots[-1]), \
        _F.MAV_MISSION_ACCEPTED, "", False
