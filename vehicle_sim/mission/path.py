"""``[path]``: the baseline path, checked key by key and then built, so that a
degenerate shape is refused with the key that makes it so."""
from __future__ import annotations

import math
from typing import Any, Callable

from autopilot import paths as _paths

from .schema import PathSpec, PathType
from .table import _key_in_message, _plain, _Table


def _read_line(t: _Table) -> dict[str, Any]:
    p: dict[str, Any] = {"start_m": t.numbers("start_m", (0.0, 0.0), length=2, unit="m")}
    has_end, has_heading = t.has("end_m"), t.has("heading_rad")
    if has_end and has_heading:
        raise t.error("end_m", "give either end_m or heading_rad, not both",
                      value=t.data["end_m"])
    if has_end:
        end = t.numbers("end_m", length=2, unit="m")
        length = math.hypot(end[0] - p["start_m"][0], end[1] - p["start_m"][1])
        if length < 1e-6:
            raise t.error("end_m", "zero-length line: end_m equals start_m", value=list(end),
                          expected="a point other than start_m")
        p["heading_rad"] = math.atan2(end[1] - p["start_m"][1], end[0] - p["start_m"][0])
        p["end_m"] = end
    else:
        p["heading_rad"] = t.number("heading_rad", 0.0, unit="rad")
    p["ubar_m"] = t.number("ubar_m", 1.0, lo=0.0, lo_open=True, unit="m per unit tau")
    return p


def _read_circle(t: _Table) -> dict[str, Any]:
    p = {"center_m": t.numbers("center_m", (0.0, 0.0), length=2, unit="m"),
         "radius_m": t.number("radius_m", lo=0.0, lo_open=True, unit="m"),
         "phase_rad": t.number("phase_rad", 0.0, unit="rad"),
         "direction": t.integer("direction", 1)}
    if p["direction"] not in (1, -1):
        raise t.error("direction", "out of range", value=p["direction"], expected="1 or -1")
    return p


def _read_sinusoid(t: _Table) -> dict[str, Any]:
    return {"amplitude_m": t.number("amplitude_m", 6.0, unit="m"),
            "omega_rad_per_m": t.number("omega_rad_per_m", 0.04 * math.pi, unit="rad/m"),
            "offset_m": t.number("offset_m", -6.0, unit="m"),
            "x0_m": t.number("x0_m", 0.0, unit="m")}


def _read_polynomial(t: _Table) -> dict[str, Any]:
    return {"a": t.numbers("a", min_length=1, what="an array of coefficients a_1..a_n"),
            "b": t.numbers("b", min_length=1, what="an array of coefficients b_1..b_n"),
            "tau_range": t.numbers("tau_range", (0.0, 200.0), length=2)}


def _tabled_polynomial(table) -> Callable[[_Table], dict[str, Any]]:
    """The reader of a polynomial path whose coefficients are a thesis table."""
    def read(t: _Table) -> dict[str, Any]:
        return {"a": tuple(table[0]), "b": tuple(table[1]),
                "tau_range": t.numbers("tau_range", (0.0, 200.0), length=2)}
    return read


def _read_waypoints(t: _Table) -> dict[str, Any]:
    pts = t.pairs("points_m", min_length=2, what="an array of [x, y] points in m")
    for i in range(1, len(pts)):
        if math.hypot(pts[i][0] - pts[i - 1][0], pts[i][1] - pts[i - 1][1]) < 1e-6:
            raise t.error(f"points_m[{i}]", f"repeats points_m[{i - 1}]", value=list(pts[i]),
                          expected="consecutive waypoints that differ")
    return {"points_m": pts, "closed": t.boolean("closed", False)}


#: The keys of each path type, read and checked (SI units, radians).
_SHAPES: dict[PathType, Callable[[_Table], dict[str, Any]]] = {
    PathType.LINE: _read_line,
    PathType.CIRCLE: _read_circle,
    PathType.SINUSOID: _read_sinusoid,
    PathType.POLYNOMIAL: _read_polynomial,
    PathType.S_PATH: _tabled_polynomial(_paths.S_PATH_TABLE_5_2),
    PathType.PIPELINE: _tabled_polynomial(_paths.PIPELINE_TABLE_6_2),
    PathType.WAYPOINTS: _read_waypoints,
}


def _read_path(root: _Table) -> tuple[PathSpec, _paths.Path]:
    t = root.table("path", required=True)
    ptype = PathType(t.string("type", choices=[p.value for p in PathType]))
    p = _SHAPES[ptype](t)
    if "tau_range" in p and not p["tau_range"][1] > p["tau_range"][0]:
        raise t.error("tau_range", "empty range", value=list(p["tau_range"]),
                      expected="[lo, hi] with hi > lo")
    t.finish(context=f" for path type '{ptype.value}'")
    spec = PathSpec(ptype, p)
    try:
        built = spec.build()
    except (ValueError, TypeError) as exc:
        key = _key_in_message(str(exc), list(p))
        if "waypoints" in str(exc):
            key = "points_m"
        if key is None:  # the shape as a whole (e.g. a polynomial whose tangent vanishes)
            raise t.error(None, f"degenerate path of type '{ptype.value}': {exc}")
        raise t.error(key, f"degenerate path: {exc}", value=_plain(p[key]))
    return spec, built
