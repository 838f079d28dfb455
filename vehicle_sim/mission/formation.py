"""``[formation]``'s geometry: the pattern of offsets from the baseline, each vehicle's
own ``formation_offset``, the scheduled pattern changes, scaling and rotation
(:class:`autopilot.formation.Formation`)."""
from __future__ import annotations

import math

from autopilot import formation as F
from autopilot import paths as _paths

from .errors import _typename
from .schema import VehicleSpec
from .table import _Table

_PATTERNS = ("baseline", "in-line", "triangle", "circle")


def _read_pattern(tab: _Table, ids: list[int], default: str | None = None) -> tuple[str, dict]:
    """A named pattern and its offsets per id (autopilot.formation)."""
    pattern = tab.string("pattern", default, choices=list(_PATTERNS))
    if pattern is None:
        return "", {}
    if pattern == "baseline":
        for k in ("spacing_m", "l0_m", "radius_m"):
            tab.has(k)
        return pattern, {v: F.Offset() for v in ids}
    if pattern in ("in-line", "triangle"):
        d = tab.number("spacing_m", unit="m, lateral spacing")
        tab.has("radius_m")
        if pattern == "in-line":
            tab.has("l0_m")
            return pattern, F.in_line(ids, d)
        l0 = tab.number("l0_m", unit="m, along-track distance of each rank behind the front")
        return pattern, F.triangle(ids, d, l0)
    r = tab.number("radius_m", lo=0.0, lo_open=True, unit="m")
    tab.has("spacing_m"), tab.has("l0_m")
    return pattern, F.circle(ids, r)


def _read_offset(tab: _Table) -> F.Offset:
    """A vehicle's ``formation_offset``: along and lateral offsets (m) and their waves."""
    waves = {}
    for name in ("along_waves", "lateral_waves"):
        raw = tab.raw(name, [], "an array of [amplitude_m, omega, phase_rad] triples")
        if not isinstance(raw, list):
            raise tab.error(name, f"wrong type ({_typename(raw)})", value=raw,
                            expected="an array of [amplitude_m, omega, phase_rad] triples")
        out = []
        for i, w in enumerate(raw):
            if (not isinstance(w, list) or len(w) not in (2, 3)
                    or any(isinstance(c, bool) or not isinstance(c, (int, float))
                           or not math.isfinite(c) for c in w)):
                raise tab.error(f"{name}[{i}]", "not a wave", value=w,
                                expected="[amplitude_m, omega (rad per unit tau), phase_rad]")
            out.append(F.Wave(float(w[0]), float(w[1]), float(w[2]) if len(w) > 2 else 0.0))
        waves[name] = tuple(out)
    off = F.Offset(tab.number("along_m", 0.0, unit="m"), tab.number("lateral_m", 0.0, unit="m"),
                   waves["along_waves"], waves["lateral_waves"])
    tab.finish()
    return off


def _read_schedule(tab: _Table, name: str, width: int, unit: str):
    """``[[t_s, v...], ...]`` with strictly increasing times."""
    raw = tab.raw(name, None)
    if raw is None:
        return None
    what = f"an array of [t_s, {unit}] points" if width == 2 else \
        f"an array of [t_s, value] or [t_s, along, lateral] points ({unit})"
    if not isinstance(raw, list) or not raw:
        raise tab.error(name, "wrong type" if not isinstance(raw, list) else "empty",
                        value=raw, expected=what)
    pts = []
    for i, p in enumerate(raw):
        ok_len = isinstance(p, list) and (len(p) == 2 if width == 2 else len(p) in (2, 3))
        if (not isinstance(p, list) or not ok_len
                or any(isinstance(c, bool) or not isinstance(c, (int, float))
                       or not math.isfinite(c) for c in p)):
            raise tab.error(f"{name}[{i}]", "not a point", value=p, expected=what)
        if i and not p[0] > pts[-1][0]:
            raise tab.error(f"{name}[{i}]", "times do not increase", value=p,
                            expected=f"t > {pts[-1][0]:g} s (strictly increasing)")
        pts.append(tuple(float(c) for c in p))
    return pts


def _read_offsets(ft: _Table, raw_vehicles: list, vehicles: list[VehicleSpec]) -> dict:
    """The pattern's offset per vehicle id, replaced by a vehicle's ``formation_offset``."""
    _, offsets = _read_pattern(ft, [v.id for v in vehicles], default="baseline")
    for i, raw in enumerate(raw_vehicles):
        if "formation_offset" in raw:
            vt = _Table(ft.file, raw, f"vehicle[{i}]", note=f"vehicle id {vehicles[i].id}")
            offsets[vehicles[i].id] = _read_offset(vt.table("formation_offset"))
    return offsets


def _read_changes(ft: _Table, ids: list[int]) -> list[F.PatternChange]:
    """``[[formation.change]]``: pattern changes in time order, none overlapping."""
    changes: list[F.PatternChange] = []
    raw_changes = ft.raw("change", [], "an array of [[formation.change]] tables")
    if not isinstance(raw_changes, list):
        raise ft.error("change", f"wrong type ({_typename(raw_changes)})", value=raw_changes,
                       expected="[[formation.change]] tables")
    for i, rc in enumerate(raw_changes):
        ct = _Table(ft.file, rc if isinstance(rc, dict) else {}, f"formation.change[{i}]")
        if not isinstance(rc, dict):
            raise ft.error(f"change[{i}]", "not a table", value=rc,
                           expected="a [[formation.change]] table")
        t0 = ct.number("t_s", lo=0.0, unit="s")
        dur = ct.number("duration_s", 0.0, lo=0.0, unit="s")
        name, offs = _read_pattern(ct, ids, default=None)
        if not offs:
            raise ct.error("pattern", "missing required key",
                           expected="one of " + ", ".join(f'"{p}"' for p in _PATTERNS))
        ct.finish()
        if changes and t0 < changes[-1].t_end_s:
            raise ct.error("t_s", f"starts before formation.change[{i - 1}] ends at "
                           f"{changes[-1].t_end_s:g} s", value=t0,
                           expected=f"t_s >= {changes[-1].t_end_s:g} s")
        changes.append(F.PatternChange(t0, dur, offs, name))
    return changes


def _read_scaling(ft: _Table):
    """``scale`` and ``rotation_rad``: ``(scale_along, scale_lateral, rotation, times)``,
    the times being those at which a schedule has a point (0 included)."""
    scale = _read_schedule(ft, "scale", 3, "scale factors > 0")
    rot = _read_schedule(ft, "rotation_rad", 2, "rad")
    sa = sl = F.Piecewise.constant(1.0)
    if scale is not None:
        for i, p in enumerate(scale):
            if any(c <= 0.0 for c in p[1:]):
                raise ft.error(f"scale[{i}]", "not a positive factor", value=list(p),
                               expected="scale factors > 0")
        sa = F.Piecewise(tuple((p[0], p[1]) for p in scale))
        sl = F.Piecewise(tuple((p[0], p[-1]) for p in scale))
    rotation = F.Piecewise(tuple(rot)) if rot is not None else F.Piecewise.constant(0.0)
    times = [0.0] + [p[0] for p in (scale or [])] + [p[0] for p in (rot or [])]
    return sa, sl, rotation, times


def _read_formation(ft: _Table, raw_vehicles: list, vehicles: list[VehicleSpec],
                    path: _paths.Path, tau0: float) -> F.Formation:
    """The formation, checked regular over the baseline's range (or tau0 -50..+500 where
    the baseline is unbounded) at every scheduled time."""
    offsets = _read_offsets(ft, raw_vehicles, vehicles)
    changes = _read_changes(ft, [v.id for v in vehicles])
    sa, sl, rotation, times = _read_scaling(ft)
    ft.finish(known_elsewhere=("change",))
    formation = F.Formation(path, offsets, tuple(changes), sa, sl, rotation)
    lo, hi = path.tau_min, path.tau_max
    if not (math.isfinite(lo) and math.isfinite(hi)):
        lo, hi = (lo if math.isfinite(lo) else tau0 - 50.0), (hi if math.isfinite(hi) else tau0 + 500.0)
    try:
        formation.check_regular(lo, hi, times)
    except ValueError as exc:
        raise ft.error(None, f"a vehicle's formation path is not regular: {exc}; reduce the "
                       "offsets below the baseline's radius of curvature") from None
    return formation
