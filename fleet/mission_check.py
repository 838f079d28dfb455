"""What ``fleet validate`` says of a coordinated mission, and the keys that have no effect.

:func:`ineffective_keys` names the keys a mission file sets that change nothing in the run
(so a user is never left wondering why a value did not take): under ``[formation]`` every
vehicle runs the mode COORDINATED, whose speed and schedule come from the coordination
(``[formation.gains] speed_m_s`` is ``u_d``, ``omega0`` the reference rate), so the
``reference`` keys ``speed_m_s``, ``speed_profile`` and ``tau_dot`` of ``[defaults]`` and
of each ``[[vehicle]]`` are not read by any law (a ``speed_m_s`` equal to the formation's
``u_d`` is not reported: nothing is lost). :func:`coordination_lines` describes the
formation, the graph and the channel.
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

__all__ = ["ineffective_keys", "coordination_lines"]

#: ``reference`` keys that no law reads in the mode COORDINATED.
_COORDINATED_UNUSED = ("speed_m_s", "speed_profile", "tau_dot")


def ineffective_keys(mission) -> list[str]:
    """One warning per key of ``mission``'s file that has no effect (empty: none)."""
    if getattr(mission, "coordination", None) is None:
        return []
    try:
        raw = tomllib.loads(Path(mission.file).read_text())
    except (OSError, tomllib.TOMLDecodeError, TypeError):
        return []
    try:
        u_d = getattr(mission.coordination.gains_obj(), "speed_m_s", None)
    except (TypeError, ValueError):
        u_d = None
    out = []
    where = [("[defaults.reference]", (raw.get("defaults") or {}).get("reference") or {})]
    for i, veh in enumerate(raw.get("vehicle") or []):
        if isinstance(veh, dict):
            where.append((f"[[vehicle]] {i + 1} (id {veh.get('id', '?')}) reference",
                          veh.get("reference") or {}))
    for name, tab in where:
        if not isinstance(tab, dict):
            continue
        for key in _COORDINATED_UNUSED:
            if key == "speed_m_s" and key in tab and tab[key] == u_d:
                continue        # the same as the formation's u_d: nothing is lost
            if key in tab:
                out.append(f"{name} {key} = {tab[key]!r} has no effect: with [formation] "
                           f"every vehicle runs COORDINATED, whose speed and schedule come "
                           f"from [formation.gains] (speed_m_s = u_d"
                           + (f" = {u_d:g} m/s" if isinstance(u_d, (int, float)) else "")
                           + ", omega0); set it there")
    return out


def coordination_lines(mission) -> list[str]:
    """``fleet validate``'s lines for a coordinated mission (empty without one)."""
    cs = getattr(mission, "coordination", None)
    if cs is None:
        return []
    f, g, ch = cs.formation, cs.graph, cs.channel
    gains = ", ".join(f"{k} {v:g}" if isinstance(v, (int, float)) else f"{k} {v}"
                      for k, v in sorted(cs.gains.items()))
    lines = [f"  coordination: {cs.law.value}"
             + (f", leader {cs.leader}" if cs.leader is not None else "")
             + f", gains: {gains or 'defaults'}; transient_s {cs.transient_s:g} s"]
    offs = "; ".join(f"{vid}: ({o.along_m + 0.0:g}, {o.lateral_m + 0.0:g})"
                     + (" + waves" if (o.along_waves or o.lateral_waves) else "")
                     for vid, o in sorted(f.offsets.items()))
    lines.append(f"  formation: offsets (along m, lateral m, lateral > 0 to the right of "
                 f"the direction of travel) {offs}")
    for c in f.changes:
        offs = "; ".join(f"{vid}: ({o.along_m + 0.0:g}, {o.lateral_m + 0.0:g})"
                         for vid, o in sorted(c.offsets.items()))
        lines.append(f"  formation change at t = {c.t_start_s:g} s over {c.duration_s:g} s"
                     + (f" ({c.name})" if c.name else "") + f": {offs}")
    edges = " ".join(f"{i}-{j}" for i, j in g.edges)
    lines.append(f"  graph: {len(g.edges)} edge(s) {edges}; algebraic connectivity "
                 f"{g.algebraic_connectivity():.4g}")
    period = ch.message_period_s
    per = (f"every {period:g} s" if period is not None
           else f"every control period ({mission.sim.control_dt_s:g} s)")
    p = period if period is not None else mission.sim.control_dt_s
    link = ch.link.default if hasattr(ch.link, "default") else ch.link
    loss = getattr(link, "loss", None)
    rng = getattr(link, "range_m", math.inf)
    lines.append(f"  channel: one 16-byte record {per} ({16 / p:g} B/s per vehicle), "
                 f"loss {loss if loss is not None else 'none'}, delay "
                 f"{getattr(link, 'delay_s', 0.0):g} s, range "
                 f"{'unlimited' if math.isinf(rng) else f'{rng:g} m'}, silence_s "
                 f"{ch.silence_s:g} s")
    return lines
