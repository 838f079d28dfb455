"""Coordination: ``[formation]`` (the law, its gains, the leader, the formation geometry),
``[graph]`` and ``[channel]`` make a :class:`CoordinationSpec`."""
from __future__ import annotations

from typing import Any

import numpy as np

from autopilot import paths as _paths
from autopilot.coordination import LAW_GAINS, CoordinationKind, FRPGains
from autopilot.unicycle import TauLaw, sampled_stability

from .channel import _read_channel
from .formation import _read_formation
from .gains import _convert_gain, _gain_types, _unknown_field
from .graph import _read_graph
from .laws import ControllerKind, _init_fields
from .schema import MAX_VEHICLE_ID, CoordinationSpec, PlantKind, SimSettings, VehicleSpec
from .table import _key_in_message, _plain, _Table

#: The unicycle laws (their backstepping stage is checked at the control rate).
_UNICYCLE_CONTROLLERS = (ControllerKind.UNICYCLE_TT, ControllerKind.UNICYCLE_PF,
                         ControllerKind.UNICYCLE_PT)

#: Controllers each family of coordination law can drive.
_PF_CONTROLLERS = (ControllerKind.UNICYCLE_PF, ControllerKind.AUV_PF)
_PT_CONTROLLERS = (ControllerKind.UNICYCLE_PT, ControllerKind.AUV_PT)


def _read_law(ft: _Table, vehicles: list[VehicleSpec]) -> CoordinationKind:
    """``formation.law``, checked to fit every vehicle's controller (PF laws on PF
    controllers, PT laws on PT controllers; the formation PT laws on the static target)."""
    law = CoordinationKind(ft.string("law", choices=[c.value for c in CoordinationKind]))
    family = _PF_CONTROLLERS if law.is_pf else _PT_CONTROLLERS
    for v in vehicles:
        if v.controller not in family:
            raise ft.error("law", f"coordination law '{law.value}' drives "
                           f"{'path-following' if law.is_pf else 'path-tracking'} laws, but "
                           f"vehicle id {v.id} runs '{v.controller.value}'", value=law.value,
                           expected="vehicles with controller " + " or ".join(
                               f'"{c.value}"' for c in family))
        tl = v.gains.get("tau_law")
        if (law in (CoordinationKind.FRP_PT, CoordinationKind.INDIVIDUAL_PT)
                and tl is not None and getattr(tl, "value", tl) != "static"):
            raise ft.error("law", f"coordination law '{law.value}' (6.34/6.39) drives the "
                           f"static target update, but vehicle id {v.id} has tau_law = "
                           f"{getattr(tl, 'value', tl)!r}", value=law.value,
                           expected='tau_law = "static" (or no key)')
    return law


def _read_law_gains(ft: _Table, law: CoordinationKind) -> dict[str, Any]:
    """``[formation.gains]``: fields of the law's gains class, checked by it."""
    gcls = LAW_GAINS[law]
    gt = ft.table("gains")
    fields = _init_fields(gcls)
    gains: dict[str, Any] = {}
    for k, v in gt.data.items():
        gt.has(k)
        if k not in fields:
            raise _unknown_field(gt, k, fields, f"unknown gain for coordination law '{law.value}'",
                                 "one of " + ", ".join(fields))
        gains[k] = _convert_gain(gt, k, v, _gain_types(gcls).get(k), fields[k].default)
    try:
        gcls(**gains)
    except (ValueError, TypeError) as exc:
        key = _key_in_message(str(exc), list(gains))
        if key:
            raise gt.error(key, str(exc), value=_plain(gains[key])) from None
        raise gt.error(None, f"gains refused by {gcls.__name__}: {exc}") from None
    return gains


def _read_leader(ft: _Table, law: CoordinationKind, ids: list[int]) -> int | None:
    """``formation.leader`` (leader-follower only; default the first vehicle)."""
    if law is not CoordinationKind.LEADER_FOLLOWER_PF:
        if ft.has("leader"):
            raise ft.error("leader", "only leader-follower coordination has a leader",
                           value=ft.data["leader"], expected="no leader key for "
                           f"'{law.value}'")
        return None
    leader = ft.integer("leader", ids[0], lo=1, hi=MAX_VEHICLE_ID)
    if leader not in ids:
        raise ft.error("leader", "no such vehicle", value=leader,
                       expected="one of the vehicle ids " + ", ".join(map(str, ids)))
    return leader


def _check_frp(ft: _Table, law: CoordinationKind, gains: dict[str, Any]) -> None:
    """(6.33) with ``k_f >= 1`` and no rate floor deadlocks (FRPGains.deadlock_reason)."""
    if law is not CoordinationKind.FRP_PT:
        return
    reason = FRPGains(**gains).deadlock_reason()
    if reason:
        key = "rate_floor" if "rate_floor" in gains else "k_f"
        raise ft.table("gains").error(key, reason, value=gains.get(key, FRPGains().k_f),
                                      expected="k_f < 1 (the thesis: 0 < k_f < 1) or "
                                      "rate_floor > 0 (default 0.5)")


def _check_sampled(root: _Table, law: CoordinationKind, gains: dict[str, Any], graph,
                   vehicles: list[VehicleSpec], sim: SimSettings) -> None:
    """Refuse control rates at which the mission cannot converge (the reason and numbers).

    - Decentralized PT (6.47), (6.48) at the control period ``dt``: in the Laplacian's mode of
      largest eigenvalue ``lambda_max`` the filtered update (``tau+ = tau + dt w``, the
      filter exact) has ``det = e + dt (1 - e) mu k_c lambda_max`` with ``e = exp(-lambda_f dt)``,
      so it needs ``dt mu k_c lambda_max < 1``; the static update
      ``tau+ = tau - dt k_v k_c L tau`` needs ``dt k_v k_c lambda_max < 2``. The vehicles'
      own path terms only add to the stiffness, so both are necessary conditions.
    - The unicycle laws' backstepping stage on the dynamic plant
      (:func:`autopilot.unicycle.sampled_stability`).
    """
    dt = sim.control_dt_s
    st = root.table("sim")
    rate = sim.control_rate_hz
    if law is CoordinationKind.DECENTRALIZED_PT:
        k_c = float(gains.get("k_c", LAW_GAINS[law]().k_c))
        lam = float(np.max(np.linalg.eigvalsh(graph.laplacian())))
        for v in vehicles:
            g = v.build_controller().gains
            filtered = getattr(g, "tau_law", TauLaw.STATIC) is TauLaw.FILTERED
            k, name, bound = (g.mu, "mu", 1.0) if filtered else (g.k_v, "k_v", 2.0)
            x = dt * k * k_c * lam
            if x >= bound:
                raise st.error(
                    "control_rate_hz",
                    f"decentralized path tracking (6.48) cannot converge at this rate: "
                    f"vehicle id {v.id}'s {'filtered' if filtered else 'static'} target update "
                    f"has dt {name} k_c lambda_max = {dt:g} * {k:g} * {k_c:g} * {lam:.4g} = "
                    f"{x:.3g} >= {bound:g} (lambda_max: the graph Laplacian's largest "
                    f"eigenvalue), so the consensus mode of lambda_max diverges", value=rate,
                    expected=f"control_rate_hz > {k * k_c * lam / bound:.3g} Hz, or "
                    f"{name} k_c < {bound / (dt * lam):.3g}")
    check_backstepping(root, vehicles, sim)


def check_backstepping(root: _Table, vehicles: list[VehicleSpec], sim: SimSettings) -> None:
    """Refuse a unicycle law whose backstepping stage diverges when its forces are held
    over the control period on the dynamic plant (:func:`autopilot.unicycle.sampled_stability`,
    the reason with its numbers under ``sim.control_rate_hz``). Called for coordinated
    missions; a single-vehicle mission needs the same call after its vehicles are read."""
    if sim.plant is not PlantKind.DYNAMIC:
        return
    st = root.table("sim")
    rate, dt = sim.control_rate_hz, sim.control_dt_s
    for v in vehicles:
        if v.controller not in _UNICYCLE_CONTROLLERS:
            continue
        reason = sampled_stability(v.model, v.build_controller().gains, dt)
        if reason:
            raise st.error("control_rate_hz", f"vehicle id {v.id}: {reason}", value=rate)


def _read_coordination(root: _Table, raw_vehicles: list, vehicles: list[VehicleSpec],
                       path: _paths.Path, sim: SimSettings) -> CoordinationSpec:
    """The coordination of a mission with ``[formation]``; tables are read in the order
    law, gains, leader, formation, graph, channel (the first error found is reported)."""
    ids = [v.id for v in vehicles]
    ft = root.table("formation")
    law = _read_law(ft, vehicles)
    gains = _read_law_gains(ft, law)
    _check_frp(ft, law, gains)
    leader = _read_leader(ft, law, ids)
    tau0 = ft.number("tau0", 0.0, unit="path parameter of the formation reference point")
    transient = ft.number("transient_s", 0.0, lo=0.0, unit="s")
    formation = _read_formation(ft, raw_vehicles, vehicles, path, tau0)
    graph = _read_graph(root, law, ids, leader)
    channel = _read_channel(root, law, sim.control_dt_s)
    _check_sampled(root, law, gains, graph, vehicles, sim)
    return CoordinationSpec(law=law, gains=gains, graph=graph, formation=formation,
                            channel=channel, leader=leader, tau0=tau0, transient_s=transient)
