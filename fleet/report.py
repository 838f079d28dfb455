"""Outputs of a run: ``telemetry.csv``, ``summary.json``, ``plots/*.png``, written atomically.

Telemetry arrives as a dict of equal-length columns (numpy arrays or sequences), one row
per vehicle per log tick. The columns of :data:`TELEMETRY_COLUMNS` are required (the
contract of ``docs/mission.md``, SI units, radians); any other column (``dist_target``,
``u_cmd``, ``r_cmd``, ``lyapunov``, ``saturated``, ``thrust_<i>``, ...) is written after
them in the order given. ``mode`` holds the name of the :class:`autopilot.loop.Mode`
member (Enum members are accepted and written by name).

:func:`write_outputs` builds everything in a temporary sibling directory of ``out_dir``
and renames it into place, so that a failure leaves ``out_dir`` as it was: absent, or
holding the previous run's outputs. It refuses a non-empty ``out_dir`` that does not hold a
previous run's outputs (:class:`OutputDirError`), so ``--out .`` cannot replace a project.

:func:`compute_summary` derives the figures that judge a run (see ``docs/mission.md``,
"summary.json"); :func:`format_summary_table` renders them for a terminal.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from enum import Enum
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from autopilot.allocation import default_table, unicycle_table
from autopilot.models import UnicycleParams

__all__ = [
    "TELEMETRY_COLUMNS",
    "SUMMARY_SCHEMA",
    "OUTPUT_FILES",
    "OutputDirError",
    "check_out_dir",
    "validate_telemetry",
    "compute_summary",
    "merge_extra",
    "guard_event",
    "write_outputs",
    "write_telemetry_csv",
    "write_plots",
    "format_summary_table",
]

#: The telemetry contract: these columns, in this order, lead every telemetry.csv.
TELEMETRY_COLUMNS = ("t", "id", "x", "y", "psi", "u", "v", "r", "beta", "xe", "ye", "psie",
                     "path_param", "path_param_ref", "tau_u", "tau_v", "tau_r", "mode")
#: Version tag written into summary.json.
SUMMARY_SCHEMA = "fleet-summary/1"
#: What a run writes into its output directory (``plots/`` is a directory).
OUTPUT_FILES = ("telemetry.csv", "summary.json", "mission.toml", "plots")
PLOT_NAMES = ("trajectories.png", "errors.png", "speeds.png", "forces.png", "targets.png",
              "thrusters.png")


class OutputDirError(ValueError):
    """The output directory cannot take this run's outputs (the message says why)."""


# --------------------------------------------------------------------------------------
# Telemetry
# --------------------------------------------------------------------------------------
def _mode_name(m: Any) -> str:
    return m.name if isinstance(m, Enum) else str(m)


def validate_telemetry(telemetry: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Check the contract and return the columns as numpy arrays.

    Raises
    ------
    ValueError
        Naming the missing columns, or the columns whose length differs from ``t``'s.
    """
    missing = [c for c in TELEMETRY_COLUMNS if c not in telemetry]
    if missing:
        raise ValueError(f"telemetry: missing contract columns {missing}")
    cols: dict[str, np.ndarray] = {}
    n = len(telemetry["t"])
    bad = []
    for name, col in telemetry.items():
        if name == "mode":
            arr = np.array([_mode_name(m) for m in col], dtype=object)
        else:
            arr = np.asarray(col)
            if arr.dtype == object or arr.dtype.kind in "US":
                try:
                    arr = arr.astype(float)
                except (TypeError, ValueError):
                    arr = np.array([str(v) for v in arr], dtype=object)
        if arr.ndim != 1 or arr.shape[0] != n:
            bad.append(f"{name} ({arr.shape})")
        cols[name] = arr
    if bad:
        raise ValueError(f"telemetry: columns of another length than t ({n}): {bad}")
    cols["id"] = cols["id"].astype(int)
    return cols


def _fmt_column(arr: np.ndarray) -> list[str]:
    if arr.dtype == object:
        return [str(v) for v in arr]
    if arr.dtype.kind in "iub":
        return [str(int(v)) for v in arr]
    return ["nan" if not math.isfinite(v) else format(v, ".9g") for v in arr.tolist()]


def write_telemetry_csv(path: str | os.PathLike, cols: Mapping[str, np.ndarray]) -> None:
    """Write the columns as CSV: contract columns first, then the others as given."""
    names = list(TELEMETRY_COLUMNS) + [c for c in cols if c not in TELEMETRY_COLUMNS]
    text_cols = [_fmt_column(np.asarray(cols[c])) for c in names]
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(names) + "\n")
        for row in zip(*text_cols):
            fh.write(",".join(row) + "\n")


# --------------------------------------------------------------------------------------
# Summary
# --------------------------------------------------------------------------------------
def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _f(x: Any) -> float | None:
    """A JSON-safe float (None for nan/inf)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _rms(a: np.ndarray) -> float | None:
    a = a[np.isfinite(a)]
    return _f(np.sqrt(np.mean(a * a))) if a.size else None


def _peak(a: np.ndarray) -> float | None:
    a = np.abs(a[np.isfinite(a)])
    return _f(a.max()) if a.size else None


def _sample_dt(t: np.ndarray) -> np.ndarray:
    """Duration each sample stands for (forward differences; the last repeats the median)."""
    if t.size < 2:
        return np.zeros_like(t, dtype=float)
    d = np.diff(t)
    return np.append(d, np.median(d))


def _time_to_converge(t: np.ndarray, ok: np.ndarray) -> float | None:
    """First time after which ``ok`` holds to the end of the run (None if it never does)."""
    if ok.size == 0 or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return _f(t[0] if bad.size == 0 else t[bad[-1] + 1])


def _jsonable(v: Any) -> Any:
    if isinstance(v, Enum):
        return v.value if isinstance(v.value, (str, int, float)) else v.name
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.tolist()]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return _f(v)
    if v is None or isinstance(v, str):
        return v
    return str(v)


def _target_distance(c: Mapping[str, np.ndarray], mission, spec) -> np.ndarray:
    """Distance to the scheduled (TT) target ``p(tau_d(t))`` when the runner did not log
    ``dist_target``: ``tau_d`` from the vehicle's schedule (or ``path_param_ref``)."""
    t = c["t"].astype(float)
    if spec is not None:
        sch = spec.reference.schedule
        tau_d = sch.tau0 + sch.tau_dot * t
    else:
        tau_d = c["path_param_ref"].astype(float)
    tgt = mission.path.position(tau_d)
    return np.hypot(c["x"].astype(float) - tgt[0], c["y"].astype(float) - tgt[1])


def _course_error_to_target_motion(c: Mapping[str, np.ndarray], xe: np.ndarray,
                                   ye: np.ndarray, psie: np.ndarray) -> np.ndarray:
    """The course error relative to the direction the vehicle's target moves in.

    ``psie`` is measured against the path's tangent at the target. On a fixed path that
    is where a converged vehicle heads; on a path that moves in time (a formation whose
    scale or pattern changes, ``[formation] scale``/``[[formation.change]]``) the target
    also moves across the tangent, and a vehicle sitting on its target (position error
    1e-5 m) heads along the target's velocity, ``psie`` off the tangent by
    ``atan(path speed / along-path speed)`` (0.10-0.16 rad on
    ``ch6_circle_10_unicycles`` as the circle shrinks). The target's position is
    ``(x, y) - R(psi_F) (xe, ye)`` with ``psi_F = psi + beta - psie``; its course is the
    direction of its finite-difference velocity. NaN where the target moves slower than
    1 mm/s (no direction)."""
    t = c["t"].astype(float)
    out = np.full(t.size, np.nan)
    if t.size < 3:
        return out
    x, y = c["x"].astype(float), c["y"].astype(float)
    beta = np.nan_to_num(c["beta"].astype(float)) if "beta" in c else np.zeros(t.size)
    course = c["psi"].astype(float) + beta
    psi_f = course - psie
    cf, sf = np.cos(psi_f), np.sin(psi_f)
    tx = x - (cf * xe - sf * ye)
    ty = y - (sf * xe + cf * ye)
    with np.errstate(all="ignore"):
        vx, vy = np.gradient(tx, t), np.gradient(ty, t)
    moving = np.hypot(vx, vy) > 1e-3
    out[moving] = _wrap(course[moving] - np.arctan2(vy[moving], vx[moving]))
    return out


def _vehicle_summary(cols: Mapping[str, np.ndarray], sel: np.ndarray, mission,
                     spec) -> dict[str, Any]:
    t = cols["t"][sel].astype(float)
    c = {k: v[sel] for k, v in cols.items()}
    g = lambda name: c[name].astype(float)  # noqa: E731
    xe, ye, psie = g("xe"), g("ye"), _wrap(g("psie"))
    pos = np.hypot(xe, ye)
    rep = mission.report
    psie_motion = _course_error_to_target_motion(c, xe, ye, psie)
    heading_ok = ((np.abs(psie) <= rep.converge_heading_rad)
                  | (np.abs(psie_motion) <= rep.converge_heading_rad))
    ok = (pos <= rep.converge_position_m) & heading_ok
    t_conv = _time_to_converge(t, ok)
    dist = g("dist_target") if "dist_target" in c else _target_distance(c, mission, spec)
    beta = g("beta")
    i_beta = int(np.nanargmax(np.abs(beta))) if beta.size else 0
    dt = _sample_dt(t)
    out: dict[str, Any] = {
        "name": spec.name if spec else f"v{int(c['id'][0])}",
        "controller": spec.controller.value if spec else None,
        "model": spec.model.name if spec else None,
        "final_mode": str(c["mode"][-1]) if t.size else None,
        "samples": int(t.size),
        "t_end_s": _f(t[-1]) if t.size else None,
        "final_xe_m": _f(xe[-1]) if t.size else None,
        "final_ye_m": _f(ye[-1]) if t.size else None,
        "final_psie_rad": _f(psie[-1]) if t.size else None,
        "final_position_error_m": _f(pos[-1]) if t.size else None,
        "rms_xe_m": _rms(xe),
        "rms_ye_m": _rms(ye),
        "rms_psie_rad": _rms(psie),
        "max_abs_ye_m": _peak(ye),
        "converged": t_conv is not None,
        "time_to_converge_s": t_conv,
        "steady_rms_ye_m": _rms(ye[t >= t_conv]) if t_conv is not None else None,
        "peak_beta_rad": _peak(beta),
        "t_peak_beta_s": _f(t[i_beta]) if t.size else None,
        "peak_r_rad_s": _peak(g("r")),
        "final_dist_target_m": _f(dist[-1]) if t.size else None,
        "rms_dist_target_m": _rms(dist),
        "max_dist_target_m": _peak(dist),
        "final_path_param": _f(g("path_param")[-1]) if t.size else None,
        "final_path_param_ref": _f(g("path_param_ref")[-1]) if t.size else None,
        "mean_u_m_s": _f(np.nanmean(g("u"))) if t.size else None,
        "final_u_m_s": _f(g("u")[-1]) if t.size else None,
        "peak_tau_u_n": _peak(g("tau_u")),
        "peak_tau_v_n": _peak(g("tau_v")),
        "peak_tau_r_nm": _peak(g("tau_r")),
        "saturation_time_s": (_f(np.sum(dt[c["saturated"].astype(float) != 0]))
                              if "saturated" in c else None),
    }
    thrusts = sorted(k for k in c if k.startswith("thrust_"))
    if thrusts:
        out["peak_thrust_n"] = {k[len("thrust_"):]: _peak(g(k)) for k in thrusts}
    if "lyapunov" in c:
        lyap = g("lyapunov")
        fin = lyap[np.isfinite(lyap)]
        out["final_lyapunov"] = _f(fin[-1]) if fin.size else None
        out["max_lyapunov_increase"] = _f(max(0.0, float(np.max(np.diff(fin))))) \
            if fin.size > 1 else None
    return out


def compute_summary(telemetry: Mapping[str, Any], mission) -> dict[str, Any]:
    """The figures that judge a run, per vehicle (keyed by id, as a string) and for the fleet.

    Parameters
    ----------
    telemetry : mapping of str to array
        The run's columns (see :data:`TELEMETRY_COLUMNS`).
    mission : vehicle_sim.mission.Mission
        For names, tolerances (``[report]``) and the path (distance to the scheduled target
        when the telemetry has no ``dist_target`` column).

    Returns
    -------
    dict
        JSON-ready: ``schema``, ``mission``, ``tolerances``, ``vehicles``, ``fleet``,
        ``events`` (the vehicles' guard trips, filled by :func:`merge_extra` from the
        runner's ``guard_events``; docs/fleet-run.md).
    """
    cols = validate_telemetry(telemetry)
    specs = {v.id: v for v in mission.vehicles}
    ids = sorted(set(int(i) for i in cols["id"])) or [v.id for v in mission.vehicles]
    vehicles = {}
    for vid in ids:
        sel = cols["id"] == vid
        if not np.any(sel):
            continue
        vehicles[str(vid)] = _vehicle_summary(cols, sel, mission, specs.get(vid))
        modes = cols["mode"][sel]
        vehicles[str(vid)]["final_mode"] = _mode_name(modes[-1]) if len(modes) else None
    vals = list(vehicles.values())

    def worst(key):
        xs = [v[key] for v in vals if v.get(key) is not None]
        return max(xs) if xs else None

    conv = [v["time_to_converge_s"] for v in vals]
    fleet = {
        "vehicles": len(vals),
        "all_converged": bool(vals) and all(v["converged"] for v in vals),
        "time_to_converge_s": max(conv) if vals and all(x is not None for x in conv) else None,
        "max_final_position_error_m": worst("final_position_error_m"),
        "max_rms_ye_m": worst("rms_ye_m"),
        "max_final_dist_target_m": worst("final_dist_target_m"),
        "peak_beta_rad": worst("peak_beta_rad"),
        "peak_r_rad_s": worst("peak_r_rad_s"),
        "max_saturation_time_s": worst("saturation_time_s"),
    }
    return {
        "schema": SUMMARY_SCHEMA,
        "mission": {
            "name": mission.name,
            "file": mission.file,
            "description": mission.info.description,
            "seed": mission.seed,
            "duration_s": mission.duration_s,
            "plant": mission.sim.plant.value,
            "path": mission.path_spec.type.value,
            "physics_dt_s": mission.sim.physics_dt_s,
            "control_rate_hz": mission.sim.control_rate_hz,
            "log_rate_hz": mission.sim.log_rate_hz,
        },
        "tolerances": {
            "converge_position_m": mission.report.converge_position_m,
            "converge_heading_rad": mission.report.converge_heading_rad,
        },
        "vehicles": vehicles,
        "fleet": fleet,
        "events": [],
    }


def guard_event(vehicle_id: int, trip: Any) -> dict[str, Any]:
    """A vehicle's guard trip (:class:`autopilot.guard.GuardTrip`) as a summary.json
    event: ``vehicle, t, type = "guard_trip", kind, mode, safe_mode, reason, text``."""
    return {"vehicle": vehicle_id, **trip.as_dict(), "text": trip.text}


def merge_extra(summary: dict[str, Any], extra: Mapping[str, Any] | None) -> dict[str, Any]:
    """Fold the runner's extra figures into a summary (in place; returned).

    ``extra["vehicles"][id]`` (id as int or str) merges into that vehicle's entry,
    ``extra["fleet"]`` into the fleet entry, ``extra["guard_events"]`` (the vehicles'
    guard trips, dicts with ``t`` and ``vehicle``) into the top-level ``events`` list in
    time order, and every other key goes under ``"run"``.
    """
    if not extra:
        return summary
    extra = dict(extra)
    events = summary.setdefault("events", [])
    events.extend(_jsonable(e) for e in extra.pop("guard_events", ()) or ())
    events.sort(key=lambda e: (e.get("t") if e.get("t") is not None else math.inf,
                               e.get("vehicle") or 0))
    for vid, figures in dict(extra.pop("vehicles", {}) or {}).items():
        summary["vehicles"].setdefault(str(vid), {}).update(_jsonable(figures))
    summary["fleet"].update(_jsonable(extra.pop("fleet", {}) or {}))
    if extra:
        summary.setdefault("run", {}).update(_jsonable(extra))
    return summary


# --------------------------------------------------------------------------------------
# Plots
# --------------------------------------------------------------------------------------
def _figure(rows: int, height: float = 2.2):
    # Lazy on purpose: matplotlib costs 0.9-1.1 s to import on this machine (measured
    # after `import fleet.cli`, which itself takes 1.0 s), and only the commands that
    # write plots need it; `fleet validate`, `fleet status` and the rest start without it.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 1.0 + height * rows), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, axes


def _per_vehicle(cols, mission):
    names = {v.id: v.name for v in mission.vehicles}
    for vid in sorted(set(int(i) for i in cols["id"])):
        sel = cols["id"] == vid
        yield vid, f"{vid}: {names.get(vid, f'v{vid}')}", {k: v[sel] for k, v in cols.items()}


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path)


def _robust_limits(ax, ys: list[np.ndarray], ts: list[np.ndarray]) -> None:
    """Axis limits from the 0.5-99.5 percentiles of the panel's data (plus 15 % of their
    span each side) when the full range is more than 2.5 times that, so a start-up spike (``r_cmd`` of 100 rad/s at t = 0 beside an ``r`` within 3 rad/s)
    does not flatten the panel; what falls outside is marked by a triangle at the edge
    and named (value and time) in the panel's corner."""
    y = np.concatenate([v[np.isfinite(v)] for v in ys]) if ys else np.array([])
    if y.size < 10:
        return
    lo, hi = np.percentile(y, [0.5, 99.5])
    full_lo, full_hi = float(y.min()), float(y.max())
    span = max(hi - lo, 1e-9)
    lo, hi = lo - 0.15 * span, hi + 0.15 * span
    if full_hi - full_lo <= 2.5 * (hi - lo):
        return          # no spike: the data's own range reads well
    ax.set_ylim(lo, hi)
    notes = []
    for v, t in zip(ys, ts):
        fin = np.isfinite(v)
        for side, mask in (("max", fin & (v > hi)), ("min", fin & (v < lo))):
            if not mask.any():
                continue
            i = int(np.nanargmax(np.where(mask, np.abs(v), -np.inf)))
            ax.plot(t[mask], np.full(int(mask.sum()), hi if side == "max" else lo),
                    "^" if side == "max" else "v", ms=4, color="red", clip_on=False)
            notes.append((abs(float(v[i])), f"{side} {float(v[i]):.4g} at t = {float(t[i]):g} s"))
    if notes:
        notes.sort(reverse=True)
        ax.text(0.99, 0.97, "clipped: " + "; ".join(n for _, n in notes[:2]),
                transform=ax.transAxes, ha="right", va="top", fontsize=7, color="red")


def _event_times(mission, cols: Mapping[str, np.ndarray]) -> list[tuple[float, str]]:
    """Instants to mark on the time plots: formation changes (start and end of each
    blend) and the instants any vehicle's mode changes."""
    out: list[tuple[float, str]] = []
    cs = getattr(mission, "coordination", None)
    if cs is not None:
        for ch in cs.formation.changes:
            out.append((float(ch.t_start_s), "formation"))
            if ch.duration_s > 0:
                out.append((float(ch.t_start_s + ch.duration_s), "formation"))
    if "mode" in cols and len(cols["mode"]):
        seen = set()
        for vid in sorted(set(int(i) for i in cols["id"])):
            sel = cols["id"] == vid
            m, t = cols["mode"][sel], cols["t"][sel].astype(float)
            for k in np.flatnonzero(m[1:] != m[:-1]) + 1:
                key = round(float(t[k]), 6)
                if key not in seen:
                    seen.add(key)
                    out.append((float(t[k]), "mode"))
    return out


def _mark_events(ax, events: list[tuple[float, str]]) -> None:
    lo, hi = ax.get_xlim() if ax.has_data() else (-math.inf, math.inf)
    for t, kind in events:
        if not lo <= t <= hi:
            continue            # a change after the end of the run
        ax.axvline(t, color="tab:purple" if kind == "formation" else "tab:gray",
                   ls=":" if kind == "formation" else "-.", lw=0.8, alpha=0.7)


def _path_cross_track(mission, c: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """Signed distance (m) from the vehicle to the nearest point of the mission's path
    (``lateral > 0`` to the right of the direction of travel, as ``ye``): the same
    frame for every vehicle and law, where a TT or PT law's ``ye`` is measured at its
    own target. None for a coordinated mission (each vehicle has its own path; its law's
    ``ye`` is already on it)."""
    if getattr(mission, "coordination", None) is not None:
        return None
    x, y = c["x"].astype(float), c["y"].astype(float)
    if x.size == 0:
        return None
    path = mission.path
    taus = np.concatenate([c["path_param"].astype(float), c["path_param_ref"].astype(float)])
    taus = taus[np.isfinite(taus)]
    lo, hi = (float(taus.min()), float(taus.max())) if taus.size else (0.0, 1.0)
    span = max(hi - lo, 1.0)
    lo, hi = max(path.tau_min, lo - 0.5 * span), min(path.tau_max, hi + 0.5 * span)
    grid = np.linspace(lo, hi, 3000)
    px, py = path.position(grid)
    px, py = np.asarray(px, float), np.asarray(py, float)
    out = np.full(x.size, np.nan)
    for b in range(0, x.size, 500):
        xs, ys = x[b:b + 500], y[b:b + 500]
        d2 = (xs[:, None] - px[None, :]) ** 2 + (ys[:, None] - py[None, :]) ** 2
        j = np.argmin(d2, axis=1)
        j2 = np.clip(j + 1, 1, grid.size - 1)
        j1 = j2 - 1
        tx, ty = px[j2] - px[j1], py[j2] - py[j1]
        norm = np.hypot(tx, ty)
        norm[norm == 0] = 1.0
        out[b:b + 500] = (-(ty / norm) * (xs - px[j]) + (tx / norm) * (ys - py[j]))
    out[~(np.isfinite(x) & np.isfinite(y))] = np.nan
    return out


def _thruster_limits(mission) -> dict[str, tuple[float, float]]:
    """``name -> (lo, hi)`` thrust limits (N) of the mission's thruster table."""
    th = mission.world.thrusters
    if not th.enabled or not mission.vehicles:
        return {}
    model = mission.vehicles[0].model
    try:
        table = (unicycle_table(model) if isinstance(model, UnicycleParams)
                 else default_table(model, with_tunnel=th.tunnel,
                                    tunnel_u_half_m_s=th.tunnel_u_half_m_s))
    except (TypeError, ValueError):
        return {}
    return {t.name: t.bounds_n for t in table.thrusters}


def write_plots(plot_dir: str | os.PathLike, mission, cols: Mapping[str, np.ndarray]) -> list[str]:
    """Draw the run's figures (matplotlib, Agg canvas, no display needed).

    Returns the file names written: ``trajectories.png`` (the path and each vehicle's
    track; x horizontal, y vertical as in the thesis's figures), ``errors.png`` (xe, ye,
    psie, distance to the scheduled target), ``speeds.png`` (u with u_cmd, v, r with
    r_cmd, beta), ``forces.png`` (tau_u, tau_v, tau_r), ``targets.png`` (path_param and
    path_param_ref), ``thrusters.png`` when there are ``thrust_<i>`` columns, and
    ``coordination.png`` for a coordinated run (``coord_error`` column): the disagreement,
    each vehicle's ``tau_i - mean tau`` and its formation error against time.

    Every time panel has robust limits (:func:`_robust_limits`: a start-up spike is
    marked and named, not scaling the panel), dotted lines at formation changes (start
    and end of each blend) and dash-dot lines where a vehicle's mode changes; a dashed
    command is drawn, and named in the label, only where the run logged it;
    ``errors.png`` adds every vehicle's cross-track error to the mission's path in one
    frame (:func:`_path_cross_track`, missions without a formation); ``thrusters.png``
    draws each thruster's limits.
    """
    plot_dir = Path(plot_dir)
    plot_dir.mkdir(parents=True, exist_ok=True)
    groups = list(_per_vehicle(cols, mission))
    written = []
    title = f"{mission.name} ({mission.sim.plant.value} plant)"

    # trajectories
    fig, (ax,) = _figure(1, height=5.0)
    taus = np.concatenate([cols["path_param"].astype(float), cols["path_param_ref"].astype(float)])
    taus = taus[np.isfinite(taus)]
    path = mission.path
    lo, hi = (float(taus.min()), float(taus.max())) if taus.size else (0.0, 1.0)
    span = max(hi - lo, 1e-6)
    lo, hi = max(path.tau_min, lo - 0.1 * span), min(path.tau_max, hi + 0.1 * span)
    p = path.position(np.linspace(lo, hi, 800))
    ax.plot(p[0], p[1], color="0.5", lw=2.0, ls="--", label="path")
    coordination = getattr(mission, "coordination", None)
    if coordination is not None:          # each vehicle's formation path, at the end
        t_end = float(np.nanmax(cols["t"].astype(float))) if len(cols["t"]) else 0.0
        for k, (vid, _, _) in enumerate(groups):
            try:
                q = coordination.formation.path(vid, t_end).position(np.linspace(lo, hi, 800))
            except (KeyError, ValueError):
                continue
            ax.plot(q[0], q[1], color="0.7", lw=0.8, ls=":",
                    label="vehicles' paths" if k == 0 else None)
    for _, label, c in groups:
        line, = ax.plot(c["x"].astype(float), c["y"].astype(float), lw=1.3, label=label)
        ax.plot(c["x"][:1].astype(float), c["y"][:1].astype(float), "o", color=line.get_color())
        ax.plot(c["x"][-1:].astype(float), c["y"][-1:].astype(float), ">", color=line.get_color())
    ax.set_xlabel("x (north) [m]")
    ax.set_ylabel("y (east) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title)
    _save(fig, plot_dir / "trajectories.png")
    written.append("trajectories.png")

    events = _event_times(mission, cols)

    def series(fname, panels, ylabel_title):
        fig, axes = _figure(len(panels))
        for ax, (key, ylabel, dashed) in zip(axes, panels):
            ys, ts = [], []
            drawn = False
            for _, label, c in groups:
                if key not in c:
                    continue
                y = c[key].astype(float)
                if key == "psie":
                    y = _wrap(y)
                t = c["t"].astype(float)
                line, = ax.plot(t, y, lw=1.2, label=label)
                ys.append(y)
                ts.append(t)
                if dashed and dashed in c and np.isfinite(c[dashed].astype(float)).any():
                    yd = c[dashed].astype(float)
                    ax.plot(t, yd, lw=0.9, ls="--", color=line.get_color())
                    ys.append(yd)
                    ts.append(t)
                    drawn = True
            if dashed and not drawn:        # the legend promises only what is drawn
                ylabel = ylabel.split(" (--")[0]
            _robust_limits(ax, ys, ts)
            _mark_events(ax, events)
            ax.set_ylabel(ylabel)
            ax.grid(True, alpha=0.3)
        axes[0].legend(fontsize=8, loc="best")
        axes[0].set_title(f"{title}: {ylabel_title}")
        axes[-1].set_xlabel("t [s]")
        _save(fig, plot_dir / fname)
        written.append(fname)

    dist_key = "dist_target" if "dist_target" in cols else None
    err_panels = [("xe", "xe [m]", None), ("ye", "ye [m]", None), ("psie", "psie [rad]", None)]
    if dist_key is None:
        specs = {v.id: v for v in mission.vehicles}
        for vid, _, c in groups:
            c["_dist_target"] = _target_distance(c, mission, specs.get(vid))
        dist_key = "_dist_target"
    err_panels.append((dist_key, "to TT target [m]", None))
    have_common = False
    for vid, _, c in groups:
        yp = _path_cross_track(mission, c)
        if yp is not None:
            c["_ye_path"] = yp
            have_common = True
    if have_common:
        err_panels.insert(2, ("_ye_path", "cross-track to path [m]", None))
    series("errors.png", err_panels, "path errors")
    series("speeds.png", [("u", "u [m/s] (-- u_cmd)", "u_cmd"), ("v", "v [m/s]", None),
                          ("r", "r [rad/s] (-- r_cmd)", "r_cmd"), ("beta", "beta [rad]", None)],
           "speeds")
    series("forces.png", [("tau_u", "tau_u [N]", None), ("tau_v", "tau_v [N]", None),
                          ("tau_r", "tau_r [N m]", None)], "generalized forces")
    series("targets.png", [("path_param", "tau (-- tau_d)", "path_param_ref")],
           "virtual target and schedule")

    if "coord_error" in cols:
        _coordination_plot(plot_dir, cols, groups, title, events)
        written.append("coordination.png")

    thrusts = sorted(k for k in cols if k.startswith("thrust_"))
    if thrusts:
        fig, axes = _figure(len(thrusts))
        limits = _thruster_limits(mission)
        for ax, key in zip(axes, thrusts):
            ys, ts = [], []
            for _, label, c in groups:
                ax.plot(c["t"].astype(float), c[key].astype(float), lw=1.2, label=label)
                ys.append(c[key].astype(float))
                ts.append(c["t"].astype(float))
            lim = limits.get(key[len("thrust_"):])
            if lim is not None:
                for v in lim:
                    ax.axhline(v, color="red", ls="--", lw=0.9)
                ax.text(0.01, 0.03, f"-- limits {lim[0]:.4g} / {lim[1]:.4g} N",
                        transform=ax.transAxes, va="bottom", fontsize=7, color="red")
                ax.set_ylim(min(lim[0], np.nanmin(np.concatenate(ys)) if ys else lim[0]) * 1.1,
                            max(lim[1], np.nanmax(np.concatenate(ys)) if ys else lim[1]) * 1.1)
            _mark_events(ax, events)
            ax.set_ylabel(f"{key[len('thrust_'):]} [N]")
            ax.grid(True, alpha=0.3)
        axes[0].legend(fontsize=8, loc="best")
        axes[0].set_title(f"{title}: thrusters")
        axes[-1].set_xlabel("t [s]")
        _save(fig, plot_dir / "thrusters.png")
        written.append("thrusters.png")
    return written


def _coordination_plot(plot_dir: Path, cols, groups, title: str,
                       events: list[tuple[float, str]] = ()) -> None:
    """``coordination.png``: the fleet's disagreement max |tau_i - tau_j| against time (log
    scale), each vehicle's ``tau_i - mean tau`` and its formation error (distance to its
    slot)."""
    fig, axes = _figure(3)
    t_all = cols["t"].astype(float)
    ts = np.unique(t_all)
    ce = cols["coord_error"].astype(float)
    dis = np.array([np.ptp(ce[t_all == tt]) if np.any(t_all == tt) else np.nan for tt in ts])
    axes[0].semilogy(ts, np.maximum(dis, 1e-12), color="k", lw=1.3)
    axes[0].set_ylabel("max |tau_i - tau_j|")
    for _, label, c in groups:
        tt = c["t"].astype(float)
        axes[1].plot(tt, c["coord_error"].astype(float), lw=1.1, label=label)
        if "formation_error" in c:
            axes[2].semilogy(tt, np.maximum(c["formation_error"].astype(float), 1e-9), lw=1.1,
                             label=label)
    axes[1].set_ylabel("tau_i - mean tau")
    axes[2].set_ylabel("formation error [m]")
    for ax in axes:
        ax.grid(True, alpha=0.3, which="both")
        _mark_events(ax, list(events))
    axes[1].legend(fontsize=8, loc="best")
    axes[0].set_title(f"{title}: coordination")
    axes[-1].set_xlabel("t [s]")
    _save(fig, plot_dir / "coordination.png")


# --------------------------------------------------------------------------------------
# The output directory
# --------------------------------------------------------------------------------------
def _is_previous_output(d: Path) -> bool:
    return (d / "summary.json").is_file() or (d / "telemetry.csv").is_file()


def check_out_dir(out_dir: str | os.PathLike) -> Path:
    """Make sure ``out_dir`` can receive a run's outputs (before running anything).

    Accepted: a path that does not exist, an empty directory, or a directory holding a
    previous run's outputs (it will be replaced as a whole).

    Raises
    ------
    OutputDirError
        When it is a file, or a non-empty directory that is not a previous run's output.
    """
    d = Path(out_dir)
    if d.exists() and not d.is_dir():
        raise OutputDirError(f"--out {d}: exists and is not a directory")
    if d.is_dir() and any(d.iterdir()) and not _is_previous_output(d):
        raise OutputDirError(
            f"--out {d}: directory is not empty and holds no previous run's outputs "
            "(no summary.json or telemetry.csv); choose a new or empty directory")
    return d


def write_outputs(out_dir: str | os.PathLike, mission, telemetry: Mapping[str, Any],
                  summary: Mapping[str, Any], *, plots: bool = True) -> Path:
    """Write ``telemetry.csv``, ``summary.json``, ``mission.toml`` and ``plots/*.png``.

    Everything goes into a temporary sibling directory first, which is renamed into
    place when complete; a previous run's directory is replaced as a whole. On any
    failure the temporary directory is removed and ``out_dir`` is left as it was.

    Parameters
    ----------
    out_dir : path
        Destination directory (see :func:`check_out_dir`).
    mission : vehicle_sim.mission.Mission
    telemetry : mapping of str to array
        Columns (:data:`TELEMETRY_COLUMNS` required).
    summary : mapping
        What :func:`compute_summary` returned (plus :func:`merge_extra`).
    plots : bool
        Draw the figures (True) or skip them.

    Returns
    -------
    pathlib.Path
        ``out_dir``.
    """
    d = check_out_dir(out_dir)
    cols = validate_telemetry(telemetry)
    parent = d.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{d.name}.tmp-", dir=parent))
    try:
        write_telemetry_csv(tmp / "telemetry.csv", cols)
        text = json.dumps(_jsonable(summary), indent=2, allow_nan=False)
        (tmp / "summary.json").write_text(text + "\n", encoding="utf-8")
        src = Path(mission.file)
        if src.is_file():
            shutil.copyfile(src, tmp / "mission.toml")
        if plots:
            write_plots(tmp / "plots", mission, cols)
        os.chmod(tmp, 0o755)
        _swap_into_place(tmp, d.absolute())
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return d


def _swap_into_place(tmp: Path, d: Path) -> None:
    if not d.exists():
        os.rename(tmp, d)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{d.name}.old-", dir=d.parent))
    old.rmdir()
    os.rename(d, old)
    try:
        os.rename(tmp, d)
    except BaseException:
        os.rename(old, d)
        raise
    shutil.rmtree(old, ignore_errors=True)


# --------------------------------------------------------------------------------------
# Terminal table
# --------------------------------------------------------------------------------------
def _cell(v: Any, fmt: str) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return format(v, fmt)


def format_summary_table(summary: Mapping[str, Any]) -> str:
    """A plain-text table of the main per-vehicle figures and the fleet line."""
    cols = [("id", "id", "s"), ("name", "name", "s"), ("controller", "law", "s"),
            ("final_position_error_m", "final |e| m", ".3f"), ("rms_ye_m", "rms ye m", ".3f"),
            ("time_to_converge_s", "t conv s", ".1f"), ("peak_beta_rad", "peak beta", ".3f"),
            ("peak_r_rad_s", "peak r", ".3f"), ("final_dist_target_m", "to TT m", ".3f"),
            ("saturation_time_s", "sat s", ".1f")]
    rows = [[h for _, h, _ in cols]]
    for vid, v in summary.get("vehicles", {}).items():
        row = []
        for key, _, fmt in cols:
            row.append(str(vid) if key == "id" else _cell(v.get(key), fmt))
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(cols))]
    lines = ["  ".join(c.rjust(w) if i >= 3 else c.ljust(w) for i, (c, w) in
                       enumerate(zip(r, widths))).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    f = summary.get("fleet", {})
    m = summary.get("mission", {})
    lines.append("")
    co = f.get("coordination")
    if co:
        lines.append("")
        lines.append(
            f"coordination: {co.get('law')}, final disagreement "
            f"{_cell(co.get('final_disagreement'), '.3g')}, formation error "
            f"{_cell(co.get('final_formation_error_m'), '.3f')} m (max "
            f"{_cell(co.get('max_formation_error_after_transient_m'), '.3f')} m "
            + (f"for t >= {co.get('transient_s'):g} s, after the transient"
               if co.get("transient_s") else "over the whole run, start included: no "
               "[formation] transient_s")
            + f"), {co.get('bytes_per_message')} B/record, "
            f"{_cell(co.get('mean_bytes_per_s_per_vehicle'), '.2f')} B/s per vehicle")
    lines.append(
        f"fleet: {f.get('vehicles', 0)} vehicle(s), converged: "
        f"{_cell(f.get('all_converged'), '')}"
        + (f" by t = {f['time_to_converge_s']:.1f} s" if f.get("time_to_converge_s") is not None
           else "")
        + f"; worst final |e| {_cell(f.get('max_final_position_error_m'), '.3f')} m"
        + f"; mission '{m.get('name', '?')}', {m.get('duration_s', 0):g} s, seed {m.get('seed', 0)}")
    for ev in summary.get("events", ()):
        lines.append(f"vehicle {ev.get('vehicle')}: {ev.get('text', ev.get('reason'))}")
    return "\n".join(lines)
