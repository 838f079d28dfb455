"""The fleet's status table: one row per vehicle from what the ground station last heard.

:func:`status_rows` builds the rows (JSON-ready, what ``fleet status --json`` prints) and
:func:`format_status` the table that ``fleet status``, ``fleet watch`` and the live view
of ``fleet run`` draw.
"""
from __future__ import annotations

import math
import time
from typing import Sequence

from autopilot.loop import Mode

__all__ = ["status_rows", "format_status", "mode_name"]


def mode_name(custom_mode: int | None) -> str:
    if custom_mode is None:
        return "?"
    try:
        return Mode(int(custom_mode)).name
    except ValueError:
        return str(custom_mode)


def status_rows(gcs, ids: Sequence[int], log=None, fleet_mean: bool = False) -> list[dict]:
    """One row per vehicle from what the ground station last heard (JSON-ready).

    Each key has one meaning, the same as the telemetry column of that name
    (docs/fleet-run.md, "Columns"):

    - ``coord_error``: ``tau_i - mean tau`` over the listed vehicles in COORDINATED (all
      of them with ``fleet_mean``), from their last PATH_TAU; None for a vehicle that is
      not coordinated;
    - ``neighbour_error``: the vehicle's own NBR_ERR, its coordination value minus the
      mean of its neighbours' as it last heard them (what its coordination law sees);
    - ``ref_error``: COORD_ERR, ``path_param_ref - path_param`` (0 for PF laws).
    """
    rows = []
    now = time.monotonic()
    coordinated = [v for v in ids
                   if fleet_mean or gcs.vehicle(v).custom_mode == Mode.COORDINATED.value]
    taus = [gcs.vehicle(v).named.get("PATH_TAU") for v in coordinated]
    taus = [x for x in taus if x is not None and math.isfinite(x)]
    mean = sum(taus) / len(taus) if len(taus) > 1 else None
    for vid in ids:
        v = gcs.vehicle(vid)
        pos = v.get("LOCAL_POSITION_NED")
        nav = v.get("NAV_CONTROLLER_OUTPUT")
        tau = v.named.get("PATH_TAU")
        ref_err = v.named.get("COORD_ERR")
        nbr = v.named.get("NBR_ERR")
        cerr = ((tau - mean) if (vid in coordinated and tau is not None and mean is not None
                                 and math.isfinite(tau)) else None)
        q = v.link_quality()
        ago = v.last_heard_ago_s(now)
        steps, late = v.named.get("STEPS"), v.named.get("LATE_STEPS")
        late_share = late / steps if steps and late is not None else None
        t_mission = log.mission_time(vid) if log is not None else None
        rows.append({
            "id": vid,
            "link": v.state.value,
            "mode": mode_name(v.custom_mode),
            "armed": v.armed,
            "x_m": pos.x if pos is not None else None,
            "y_m": pos.y if pos is not None else None,
            "xtrack_m": nav.xtrack_error if nav is not None else None,
            "path_param": tau if tau is not None and math.isfinite(tau) else None,
            "coord_error": cerr if cerr is not None and math.isfinite(cerr) else None,
            "neighbour_error": nbr if nbr is not None and math.isfinite(nbr) else None,
            "ref_error": ref_err if ref_err is not None and math.isfinite(ref_err) else None,
            "link_quality": q,
            "last_heard_s": ago,
            "late_steps_share": late_share,
            "sim_time_s": v.sim_time_s,
            "t_mission_s": t_mission,
        })
    return rows


def _c(v, fmt: str, width: int) -> str:
    if v is None:
        return "-".rjust(width)
    if isinstance(v, bool):
        return ("yes" if v else "no").rjust(width)
    if isinstance(v, str):
        return v.rjust(width)
    return format(v, fmt).rjust(width)


def format_status(rows: list[dict]) -> str:
    """The table ``fleet status``, ``fleet watch`` and ``fleet run``'s live view print:
    ``coord err`` is ``coord_error`` (``tau_i - mean tau`` of the coordinated vehicles),
    ``nbr err`` the vehicle's own ``neighbour_error``; ``-`` when not defined. Rows of a
    multi-host fleet (``host`` and ``agent`` keys, ``fleet status``) get those columns
    last."""
    hosts = any("host" in r for r in rows)
    head = (f"{'id':>3} {'link':>7} {'mode':>19} {'armed':>5} {'x m':>9} {'y m':>9} "
            f"{'xtrack m':>9} {'tau':>9} {'coord err':>9} {'nbr err':>9} {'quality':>7} "
            f"{'heard':>7} "
            f"{'late':>6}" + (f" {'host':>15} agent" if hosts else ""))
    lines = [head]
    for r in rows:
        q = r["link_quality"]
        ago = r["last_heard_s"]
        ls = r.get("late_steps_share")
        lines.append(
            f"{r['id']:>3} {r['link']:>7} {r['mode']:>19} {_c(r['armed'], '', 5)} "
            f"{_c(r['x_m'], '.2f', 9)} {_c(r['y_m'], '.2f', 9)} {_c(r['xtrack_m'], '.3f', 9)} "
            f"{_c(r['path_param'], '.3f', 9)} {_c(r['coord_error'], '.3f', 9)} "
            f"{_c(r.get('neighbour_error'), '.3f', 9)} "
            f"{_c(None if q is None else 100 * q, '.0f', 6)}{'%' if q is not None else ' '} "
            f"{_c(None if ago is None else ago, '.1f', 6)}{'s' if ago is not None else ' '} "
            f"{_c(None if ls is None else 100 * ls, '.1f', 5)}{'%' if ls is not None else ' '}"
            + (f" {_c(r.get('host'), '', 15)} {r.get('agent') or '-'}" if hosts else ""))
    return "\n".join(lines)
