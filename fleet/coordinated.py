"""The in-process link of a coordinated fleet, and the coordination figures of its summary.

In ``fleet sim`` of a mission with ``[formation]`` every vehicle runs COORDINATED
(:mod:`autopilot.coordinated`, on the onboard :class:`autopilot.vehicle.Vehicle`), and
:class:`InProcessLink` carries their records, per control period ``dt`` at mission time
``t`` (one process, no sockets, deterministic for a seed):

1. **Send.** Every vehicle whose message is due (every ``[channel] message_period_s``,
   phases staggered evenly over the period unless ``stagger = false``) gives its record;
   it is encoded as the 16-byte :class:`comms.coordination.CoordRecord` (its id, sequence
   number, the sim time ``t`` in ms, its target's parameter ``tau``, and the law's
   auxiliary value) and one copy per graph neighbour is offered to the
   :class:`comms.channel.AcousticChannel` (one transmission heard by every neighbour; the
   channel decides per link, with the true distance from the world).
2. **Receive.** Messages whose delivery time has come are decoded (a malformed record
   is counted and dropped) and handed to the receiving vehicle's next period, which
   offers them to its :class:`autopilot.neighbours.NeighbourTable` and runs its
   coordination and motion-control laws (:mod:`fleet.sim`).

With the defaults (message every control period, no loss, no delay) a record sent at
``t`` is delivered before the laws run at ``t``: the thesis's ideal communication.

Outputs are those of :func:`fleet.sim.run_mission` (the telemetry contract) plus columns
``coord_error`` (``tau_i`` minus the fleet mean, path parameter units),
``formation_error`` (distance from the vehicle to its slot ``p_i(tau_mean, t)``, m),
``coord_term`` (the law's coordination term), ``coord_nominal`` (1 while the vehicle
hears nobody fresh), ``neighbours`` (fresh neighbours), ``u_d`` (PF) and
``path_param_ref`` = the law's reference parameter (the FRP copy ``tau_0`` for PT laws,
the target itself for PF); ``dist_target`` is the distance to the slot. The summary's
extra figures (:func:`coordination_summary`): disagreement against time, formation
error, messages and bytes per vehicle.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from comms.channel import AcousticChannel, ChannelConfig, DropCause
from comms.coordination import (RECORD_SIZE, Admission, CoordRecord, RecordError, clip_aux,
                                decode, encode)
from vehicle_sim.mission import CoordinationSpec

__all__ = ["InProcessLink", "coordination_summary"]


# --------------------------------------------------------------------------------------
# The link
# --------------------------------------------------------------------------------------
class InProcessLink:
    """The fleet's records through one acoustic channel model, in one process.

    Parameters
    ----------
    spec : CoordinationSpec
        The mission's coordination (the channel's link model).
    seed : int
        The channel's seed (the mission's).
    rigs : sequence of vehicle_sim.rig.Rig
        The fleet (senders, receivers, and their true positions for the range model).
    """

    def __init__(self, spec: CoordinationSpec, seed: int, rigs) -> None:
        self.channel = AcousticChannel(ChannelConfig(spec.channel.link), seed=int(seed))
        self.rigs = list(rigs)
        self._by_id = {r.vehicle.id: r for r in self.rigs}
        self.decode_errors: dict[int, int] = {vid: 0 for vid in self._by_id}

    def send(self, t: float, dt: float) -> None:
        """Every vehicle's record due at ``t``, offered once per neighbour with the true
        distance."""
        channel = self.channel
        by_id = self._by_id
        for rig in self.rigs:
            out = rig.broadcast(t, dt)
            if out is None:
                continue
            payload = encode(CoordRecord.at(out.sender, out.seq, out.t_s, out.value,
                                            clip_aux(out.aux)))
            x0, y0 = rig.world.state[:2]
            for j in rig.vehicle.task.coordination.neighbours:
                xj, yj = by_id[j].world.state[:2]
                channel.offer(t, out.sender, j, payload, math.hypot(xj - x0, yj - y0))

    def deliver(self, t: float) -> dict[int, list[tuple[CoordRecord, float]]]:
        """The records delivered by ``t``, decoded, per receiver: ``(record, t_received)``."""
        heard: dict[int, list[tuple[CoordRecord, float]]] = {}
        for d in self.channel.deliver(t + 1e-9):
            try:
                rec = decode(d.payload)
            except RecordError:
                self.decode_errors[d.receiver] += 1
                continue
            heard.setdefault(d.receiver, []).append((rec, d.t_delivered))
        return heard


# --------------------------------------------------------------------------------------
# Summary figures
# --------------------------------------------------------------------------------------
def _downsample(series: Mapping[str, list[float]], max_points: int = 400) -> dict[str, list]:
    n = len(series["t"])
    step = max(1, math.ceil(n / max_points))
    idx = list(range(0, n, step))
    if idx and idx[-1] != n - 1:
        idx.append(n - 1)
    return {k: [float(v[i]) for i in idx] for k, v in series.items()}


def _first_below(t: np.ndarray, x: np.ndarray, tol: float) -> float | None:
    """First time after which ``x <= tol`` holds to the end (None if never)."""
    ok = x <= tol
    if not ok.size or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[0] if bad.size == 0 else t[bad[-1] + 1])


def coordination_summary(spec: CoordinationSpec, rigs, link: InProcessLink,
                         series: Mapping[str, list[float]], duration_s: float,
                         telemetry: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """The summary's coordination figures: ``fleet.coordination`` and per-vehicle
    messages/bytes and formation error (merged by :func:`fleet.report.merge_extra`)."""
    t = np.asarray(series["t"])
    dis = np.asarray(series["disagreement"])
    fe = np.asarray(series["formation_error_max"])
    after = t >= spec.transient_s
    total_bytes = 0
    per_vehicle: dict[int, dict[str, Any]] = {}
    ids = telemetry["id"]
    channel = link.channel
    states = [(r.vehicle.id, r.vehicle.coord) for r in rigs]
    for vid, v in states:
        sent = channel.totals(sender=vid)
        recv = channel.totals(receiver=vid)
        counts = v.table.counts
        nbytes = v.broadcasts * RECORD_SIZE
        total_bytes += nbytes
        sel = ids == vid
        fev = telemetry["formation_error"][sel]
        tv = telemetry["t"][sel]
        av = tv >= spec.transient_s
        per_vehicle[vid] = {
            "messages_sent": v.broadcasts,
            "bytes_sent": nbytes,
            "bytes_per_message": RECORD_SIZE,
            "bytes_per_s": nbytes / duration_s if duration_s > 0 else None,
            "link_offers": sent.sent,
            "link_delivered": sent.delivered,
            "link_dropped": {c.value: sent.dropped[c] for c in DropCause},
            "messages_received": recv.delivered,
            "received_accepted": counts[Admission.ACCEPTED],
            "received_dropped": {a.value: counts[a] for a in Admission
                                 if a is not Admission.ACCEPTED},
            "decode_errors": link.decode_errors[vid],
            "outage_skipped": v.outage_skipped,
            "nominal_time_s": v.nominal_time,
            "final_formation_error_m": float(fev[-1]) if fev.size else None,
            "max_formation_error_after_transient_m": float(np.max(fev[av])) if np.any(av) else None,
            "final_coord_error": float(telemetry["coord_error"][sel][-1]) if fev.size else None,
        }
    n = len(states)
    tot = channel.totals()
    fleet = {
        "coordination": {
            "law": spec.law.value,
            "graph_edges": [list(e) for e in spec.graph.edges],
            "algebraic_connectivity": spec.graph.algebraic_connectivity(),
            "message_period_s": spec.channel.message_period_s,
            "final_disagreement": float(dis[-1]) if dis.size else None,
            "max_disagreement_after_transient": float(np.max(dis[after])) if np.any(after) else None,
            "final_formation_error_m": float(fe[-1]) if fe.size else None,
            "max_formation_error_after_transient_m": float(np.max(fe[after])) if np.any(after) else None,
            "rms_formation_error_after_transient_m":
                float(np.sqrt(np.mean(fe[after] ** 2))) if np.any(after) else None,
            "transient_s": spec.transient_s,
            "time_formation_error_below_0.1_m_s": _first_below(t, fe, 0.1),
            "time_formation_error_below_0.5_m_s": _first_below(t, fe, 0.5),
            "time_disagreement_below_0.01_s": _first_below(t, dis, 0.01),
            "bytes_per_message": RECORD_SIZE,
            "mean_bytes_per_s_per_vehicle": total_bytes / (n * duration_s) if n and duration_s else None,
            "messages_sent": sum(v.broadcasts for _, v in states),
            "link_offers": tot.sent,
            "link_delivered": tot.delivered,
            "link_dropped": {c.value: tot.dropped[c] for c in DropCause},
            "series": _downsample(series),
        }
    }
    return {"vehicles": per_vehicle, "fleet": fleet}
