"""In-process simulation of a coordinated fleet: formation paths, the coordination laws on
board, and coordination records through the acoustic channel model.

What runs, per control period ``dt`` at mission time ``t`` (one process, no sockets,
deterministic for a seed):

1. **Send.** Every vehicle whose message is due (every ``[channel] message_period_s``,
   phases staggered evenly over the period unless ``stagger = false``) encodes a
   16-byte :class:`comms.coordination.CoordRecord` (its id, sequence number, the sim
   time ``t`` in ms, its target's parameter ``tau``, and the law's auxiliary value) and
   offers one copy per graph neighbour to the :class:`comms.channel.AcousticChannel`
   (one transmission heard by every neighbour; the channel decides per link, with the
   true distance from the world).
2. **Receive.** Messages whose delivery time has come are decoded (a malformed record
   is counted and dropped) and offered to the receiver's
   :class:`comms.coordination.NeighbourTable`, which drops duplicates, reordered and
   stale records.
3. **Coordinate.** Each vehicle builds its view of its neighbours: every neighbour heard
   within ``silence_s`` (older ones are left out, as a missing edge), its value
   predicted forward from its sample time at the law's common reference rate
   (``predict = "reference"``, the default), at the sender's own rate carried in
   ``aux`` (``"sender-rate"``, for the laws whose ``aux`` is the rate) or held
   (``"hold"``). The coordination law (``autopilot.coordination``) turns that and the
   vehicle's own state into the reference of the vehicle's own law.
4. **Control.** The vehicle's PF/PT law runs on its formation path frozen at ``t``
   (``autopilot.formation``), then the actuation chain of :mod:`fleet.sim` (kinematic
   command, thruster allocation or ideal force) and the world's RK4 steps.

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

import enum
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from autopilot.coordination import Neighbour, OwnState, PredictMode
from autopilot.loop import Mode
from autopilot.types import Reference
from comms.channel import AcousticChannel, ChannelConfig, DropCause
from comms.coordination import (AUX_MAX, RECORD_SIZE, Admission, CoordRecord, NeighbourTable,
                                RecordError, decode, encode, next_seq)

from vehicle_sim.mission import CoordinationSpec

from .sim import SimResult, VehicleRun, rows_to_columns, run_figures

__all__ = [
    "run_coordinated",
    "coordination_summary",
]


# --------------------------------------------------------------------------------------
# The runner
# --------------------------------------------------------------------------------------
class _Coordinated:
    """One vehicle's coordination state around its :class:`fleet.sim.VehicleRun`."""

    def __init__(self, run, spec: CoordinationSpec, mission) -> None:
        self.run = run
        self.vid = run.spec.id
        self.ctrl = run.task.controllers[run.spec.mode]
        self.law = spec.build_law(self.vid, self.ctrl)
        nb = spec.graph.neighbours(self.vid)
        self.neighbour_ids = nb
        self.table = NeighbourTable(self.vid, nb)
        self.formation = spec.formation
        self.cmem = self.law.init_memory(0.0, spec.tau0)
        self.memory = None
        self.tau_dot = 0.0
        self.last = None
        self.aux = 0.0
        self.seq = 0
        self.broadcasts = 0
        self.decode_errors = 0
        self.outage_skipped = 0
        self.nominal_time = 0.0
        self.cout = None
        self.n_fresh = 0
        self.u_d = math.nan
        self.ref_param = math.nan
        self.tau_t = math.nan
        g = spec.gains_obj()
        self.speed0 = float(g.speed_m_s) if spec.law.is_pf else 1.0
        self.omega0 = 1.0 if spec.law.is_pf else float(g.omega0)

    def init(self, t: float, spec: CoordinationSpec) -> None:
        meas = self.run.world.measure()
        path = self.formation.path(self.vid, t)
        ref0 = Reference(t=t, u_d=self.speed0, tau_d=spec.tau0, tau_d_dot=self.omega0)
        self.memory = self.ctrl.init_memory(meas, path, ref0, self.run.spec.tau0)

    @property
    def tau(self) -> float:
        return float(self.memory.tau)


def _aux_clip(a: float) -> float:
    if not math.isfinite(a):
        return 0.0
    return max(-AUX_MAX, min(AUX_MAX, a))


def coordinate_and_control(v: "_Coordinated", ctrl, meas, path, t: float, dt: float,
                           silence_s: float, predict: "PredictMode"):
    """One vehicle's coordination law and motion-control law for one control period.

    The one copy of this step, used by the in-process runner (:func:`run_coordinated`) and
    by the coordinated SITL process (``fleet.vehicle_proc``): neighbours' last records,
    predicted forward to ``t`` (or dropped when older than ``silence_s``), feed the
    coordination law, whose reference drives the vehicle's own law ``ctrl`` on ``path``.
    Updates ``v``'s memories and bookkeeping; returns ``(ControlOutput, CoordOutput)``.
    """
    law = v.law
    tau_before = float(v.memory.tau)
    nbs: dict[int, Neighbour] = {}
    entry = v.table.entry
    for j in v.neighbour_ids:
        e = entry(j)
        if e is None:
            continue
        age = t - e.t_s
        if age > silence_s:
            continue
        if predict is PredictMode.REFERENCE:
            val = e.value + law.reference_rate(e.value) * age
        elif predict is PredictMode.SENDER:
            val = e.value + e.aux * age
        else:
            val = e.value
        nbs[j] = Neighbour(val, e.aux, age)
    v.n_fresh = len(nbs)
    v.tau_t = tau_before
    last = v.last
    own = OwnState(tau_before, v.tau_dot, last, meas.beta,
                   last.beta_dot if last is not None else 0.0, v.aux)
    cout, v.cmem = law.step(t, dt, own, nbs, path, v.cmem)
    out, v.memory = ctrl.step(meas, path, cout.ref, v.memory, dt)
    v.tau_dot = (out.path_param - tau_before) / dt if dt > 0 else 0.0
    v.last = out
    v.cout = cout
    v.aux = law.aux(out, v.tau_dot, cout.injected)
    if cout.nominal:
        v.nominal_time += dt
    return out, cout


def run_coordinated(mission, progress: Callable[[float], Any] | Any | None = None):
    """Run a mission with a ``coordination`` spec (see the module doc).

    Returns
    -------
    fleet.sim.SimResult
        Telemetry (contract columns plus the coordination columns) and the summary's
        extra figures (``coordination_summary``).
    """
    spec: CoordinationSpec = mission.coordination
    dt = mission.sim.control_dt_s
    n_steps = int(round(mission.duration_s / dt))
    per_log = max(1, int(round(mission.sim.log_dt_s / dt)))
    update = getattr(progress, "update", progress)
    ch = spec.channel
    channel = AcousticChannel(ChannelConfig(ch.link), seed=int(mission.seed))
    vehicles = [_Coordinated(VehicleRun(mission, s), spec, mission) for s in mission.vehicles]
    by_id = {v.vid: v for v in vehicles}
    for v in vehicles:
        v.init(0.0, spec)
    period = ch.message_period_s if ch.message_period_s is not None else dt
    # send schedule in control ticks: every k_per ticks, phase offsets staggered
    k_per = max(1, int(round(period / dt)))
    n = len(vehicles)
    phase = {v.vid: (int(round(k * k_per / n)) % k_per if ch.stagger else 0)
             for k, v in enumerate(vehicles)}
    silence = ch.silence_s
    outages = ch.outages
    predict = ch.predict
    law_kind = spec.law
    formation = spec.formation
    pf = law_kind.is_pf
    mode_name = Mode.COORDINATED.name
    static_paths = ({v.vid: formation.path(v.vid, 0.0) for v in vehicles}
                    if getattr(formation, "_static", False) else None)
    rows: list[dict[str, float]] = []
    series: dict[str, list[float]] = {"t": [], "disagreement": [], "disagreement_norm": [],
                                      "formation_error_max": [], "nominal_vehicles": []}
    wall0 = time.perf_counter()
    for k in range(n_steps + 1):
        t = k * dt
        # 1. sends
        silent_now = any(a <= t < b for a, b in outages)
        for v in vehicles:
            if k < n_steps and (k - phase[v.vid]) % k_per == 0 and k >= phase[v.vid]:
                if silent_now:
                    v.outage_skipped += 1
                    continue
                rec = CoordRecord.at(v.vid, v.seq, t, v.law.value(v.tau, v.cmem),
                                     _aux_clip(v.aux))
                payload = encode(rec)
                v.seq = next_seq(v.seq)
                v.broadcasts += 1
                x0, y0 = v.run.world.state[:2]
                for j in v.neighbour_ids:
                    xj, yj = by_id[j].run.world.state[:2]
                    channel.offer(t, v.vid, j, payload, math.hypot(xj - x0, yj - y0))
        # 2. deliveries
        for d in channel.deliver(t + 1e-9):
            recv = by_id[d.receiver]
            try:
                rec = decode(d.payload)
            except RecordError:
                recv.decode_errors += 1
                continue
            recv.table.update(rec, t_recv=d.t_delivered)
        # 3-4. coordinate and control
        for v in vehicles:
            run = v.run
            law = v.law
            meas = run.world.measure()
            tau_before = float(v.memory.tau)
            path = (static_paths[v.vid] if static_paths is not None
                    else formation.path(v.vid, t, tau_before, law.reference_rate(tau_before)))
            frp_before = v.cmem.tau0
            out, cout = coordinate_and_control(v, v.ctrl, meas, path, t, dt, silence, predict)
            v.u_d = cout.ref.u_d if pf else math.nan
            v.ref_param = tau_before if pf else frp_before
            run.actuate(meas, mode_name, out, (out.tau_u, out.tau_v, out.tau_r))
        # 5. log
        if k % per_log == 0 or k == n_steps:
            taus = np.array([v.tau_t for v in vehicles])
            tau_bar = float(np.mean(taus))
            fe = []
            for v in vehicles:
                sx, sy = formation.slot(v.vid, t, tau_bar)
                m = v.run.meas
                err = math.hypot(m.x - sx, m.y - sy)
                fe.append(err)
                row = v.run.log_row(t)
                row["path_param_ref"] = v.ref_param
                row["dist_target"] = err
                row["formation_error"] = err
                row["coord_error"] = v.tau_t - tau_bar
                row["coord_term"] = v.cout.term
                row["coord_nominal"] = 1.0 if v.cout.nominal else 0.0
                row["neighbours"] = float(v.n_fresh)
                row["u_d"] = v.u_d
                rows.append(row)
            diffs = taus[:, None] - taus[None, :]
            series["t"].append(t)
            series["disagreement"].append(float(np.max(np.abs(diffs))))
            series["disagreement_norm"].append(float(np.sqrt(np.sum(np.triu(diffs, 1) ** 2))))
            series["formation_error_max"].append(max(fe))
            series["nominal_vehicles"].append(float(sum(1 for v in vehicles if v.cout.nominal)))
            if update is not None:
                update(t)
        if k == n_steps:
            break
        for v in vehicles:
            v.run.world.step(v.run.command, dt)
    wall = time.perf_counter() - wall0
    telemetry = rows_to_columns(rows)
    extra = run_figures(n_steps, wall, mission.duration_s)
    extra.update(coordination_summary(spec, vehicles, channel, series, mission.duration_s,
                                      telemetry))
    return SimResult(telemetry=telemetry, summary_extra=extra)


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


def coordination_summary(spec: CoordinationSpec, vehicles, channel: AcousticChannel,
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
    for v in vehicles:
        sent = channel.totals(sender=v.vid)
        recv = channel.totals(receiver=v.vid)
        counts = v.table.counts
        nbytes = v.broadcasts * RECORD_SIZE
        total_bytes += nbytes
        sel = ids == v.vid
        fev = telemetry["formation_error"][sel]
        tv = telemetry["t"][sel]
        av = tv >= spec.transient_s
        per_vehicle[v.vid] = {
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
            "decode_errors": v.decode_errors,
            "outage_skipped": v.outage_skipped,
            "nominal_time_s": v.nominal_time,
            "final_formation_error_m": float(fev[-1]) if fev.size else None,
            "max_formation_error_after_transient_m": float(np.max(fev[av])) if np.any(av) else None,
            "final_coord_error": float(telemetry["coord_error"][sel][-1]) if fev.size else None,
        }
    n = len(vehicles)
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
            "messages_sent": sum(v.broadcasts for v in vehicles),
            "link_offers": tot.sent,
            "link_delivered": tot.delivered,
            "link_dropped": {c.value: tot.dropped[c] for c in DropCause},
            "series": _downsample(series),
        }
    }
    return {"vehicles": per_vehicle, "fleet": fleet}
