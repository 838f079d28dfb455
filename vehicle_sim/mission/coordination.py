"""Coordination: ``[formation]`` (the law, its gains, the leader, the formation geometry),
``[graph]`` and ``[channel]`` make a :class:`CoordinationSpec`."""
from __future__ import annotations

from typing import Any

from autopilot import paths as _paths
from autopilot.coordination import LAW_GAINS, CoordinationKind

from .channel import _read_channel
from .formation import _read_formation
from .gains import _convert_gain, _gain_types, _unknown_field
from .graph import _read_graph
from .laws import ControllerKind, _init_fields
from .schema import MAX_VEHICLE_ID, CoordinationSpec, SimSettings, VehicleSpec
from .table import _key_in_message, _plain, _Table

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


def _read_coordination(root: _Table, raw_vehicles: list, vehicles: list[VehicleSpec],
                       path: _paths.Path, sim: SimSettings) -> CoordinationSpec:
    """The coordination of a mission with ``[formation]``; tables are read in the order
    law, gains, leader, formation, graph, channel (the first error found is reported)."""
    ids = [v.id for v in vehicles]
    ft = root.table("formation")
    law = _read_law(ft, vehicles)
    gains = _read_law_gains(ft, law)
    leader = _read_leader(ft, law, ids)
    tau0 = ft.number("tau0", 0.0, unit="path parameter of the formation reference point")
    transient = ft.number("transient_s", 0.0, lo=0.0, unit="s")
    formation = _read_formation(ft, raw_vehicles, vehicles, path, tau0)
    graph = _read_graph(root, law, ids, leader)
    channel = _read_channel(root, law, sim.control_dt_s)
    return CoordinationSpec(law=law, gains=gains, graph=graph, formation=formation,
                            channel=channel, leader=leader, tau0=tau0, transient_s=transient)
