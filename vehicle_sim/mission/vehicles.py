"""``[defaults]`` and ``[[vehicle]]``: each vehicle's model, controller, actuation, gains,
options, reference and start, with [defaults] filling what the vehicle does not set."""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from autopilot.current import CurrentObserverGains
from autopilot.disturbance import DisturbanceObserverGains
from autopilot.loop import Schedule, SpeedProfile
from autopilot.models import PRESETS, VehicleKind
from autopilot.transition import Actuation
from autopilot.types import VehicleState

from .errors import MissionError
from .gains import _actuation_injection, _read_gains, _read_options
from .laws import LAWS, ControllerKind
from .schema import MAX_VEHICLE_ID, ReferenceSpec, VehicleSpec
from .table import _key_in_message, _Table

#: Keys of [defaults] (each may be overridden per vehicle).
_DEFAULT_KEYS = ("model", "controller", "actuation", "gains", "options", "reference",
                 "model_overrides", "mismatch", "plant_model", "current_observer",
                 "disturbance_observer")
_OBSERVERS = {
    "current_observer": (CurrentObserverGains, {"bandwidth_rad_s": "rad/s", "damping": "",
                                                "max_current_m_s": "m/s"}),
    "disturbance_observer": (DisturbanceObserverGains, {"bandwidth_rad_s": "rad/s",
                                                        "max_force_n": "N",
                                                        "max_moment_n_m": "N m"}),
}
_MODEL_FIELDS_EXCLUDED = ("name", "notes")


class _Layered:
    """Looks a key up in the vehicle's table first, then in [defaults]."""

    def __init__(self, veh: _Table, dflt: _Table) -> None:
        self.veh, self.dflt = veh, dflt

    def source(self, name: str) -> _Table | None:
        if self.veh.has(name):
            return self.veh
        if self.dflt.has(name):
            return self.dflt
        return None


def _model_fields(model) -> list[str]:
    return [f.name for f in dataclasses.fields(model) if f.name not in _MODEL_FIELDS_EXCLUDED]


def _read_model_overrides(tab: _Table, model):
    fields = _model_fields(model)
    changes = {}
    for k in tab.data:
        if k not in fields:
            continue
        changes[k] = tab.number(k, unit="SI")
    tab.finish(known_elsewhere=tuple(fields), context=f" for model {model.name!r}")
    if not changes:
        return model
    try:
        return dataclasses.replace(model, **changes)
    except (ValueError, TypeError) as exc:
        key = _key_in_message(str(exc), list(changes)) or next(iter(changes))
        raise tab.error(key, str(exc), value=changes[key]) from None


def _read_mismatch(tab: _Table, model) -> dict[str, float]:
    """Scale factors (> 0) by model field name."""
    fields = _model_fields(model)
    factors = {}
    for k in tab.data:
        if k in fields:
            factors[k] = tab.number(k, lo=0.0, lo_open=True, unit="scale factor")
    tab.finish(known_elsewhere=tuple(fields), context=f" for model {model.name!r}")
    return factors


def _apply_mismatch(model, factors: Mapping[str, float]):
    """The truth model: ``model`` with each named field multiplied by its factor."""
    if not factors:
        return model
    changes = {k: getattr(model, k) * f for k, f in factors.items()}
    return dataclasses.replace(model, name=f"{model.name} (mismatched)", **changes)


def _read_reference(vref: _Table, dref: _Table) -> tuple[ReferenceSpec, float]:
    """Reference keys merge one by one (vehicle over defaults); speed_m_s and
    speed_profile are one choice: a vehicle giving either replaces the defaults' choice."""
    for tab in (vref, dref):
        if tab.has("speed_m_s") and tab.has("speed_profile"):
            raise tab.error("speed_profile", "give either speed_m_s or speed_profile, not both",
                            value=tab.data["speed_profile"])
    speed_tab = vref if (vref.has("speed_m_s") or vref.has("speed_profile")) else dref
    if speed_tab.has("speed_profile"):
        pts = speed_tab.pairs("speed_profile", what="an array of [t_s, speed_m_s] points")
        for i in range(1, len(pts)):
            if not pts[i][0] > pts[i - 1][0]:
                raise speed_tab.error(f"speed_profile[{i}]", "times do not increase",
                                      value=list(pts[i]),
                                      expected=f"t > {pts[i - 1][0]:g} s (strictly increasing)")
        if pts[0][0] < 0:
            raise speed_tab.error("speed_profile[0]", "negative time", value=list(pts[0]),
                                  expected="t >= 0 s")
        for i, (_, v) in enumerate(pts):
            if v < 0:
                raise speed_tab.error(f"speed_profile[{i}]", "negative speed",
                                      value=list(pts[i]), expected="speed >= 0 m/s")
        speed = SpeedProfile(pts)
    else:
        speed = SpeedProfile.constant(speed_tab.number("speed_m_s", 1.0, lo=0.0, unit="m/s"))
    vals = {}
    for name, default, unit in (("tau_dot", 1.0, "path parameter per s"),
                                ("tau0", 0.0, "path parameter")):
        tab = vref if vref.has(name) else dref
        dref.has(name)
        vals[name] = tab.number(name, default, unit=unit)
    for tab in (vref, dref):
        tab.has("speed_m_s"), tab.has("speed_profile")
        tab.finish()
    return ReferenceSpec(speed=speed, schedule=Schedule(tau0=vals["tau0"],
                                                         tau_dot=vals["tau_dot"])), vals["tau0"]


def _read_kind(veh: _Table, dflt: _Table) -> tuple[str, bool, ControllerKind, bool]:
    """The vehicle's model preset and controller, each from its table or [defaults]:
    ``(model name, model from defaults, controller, controller from defaults)``."""
    lay = _Layered(veh, dflt)
    src = lay.source("model")
    if src is None:
        raise veh.error("model", "missing required key (set it here or in [defaults])",
                        expected="one of " + ", ".join(f'"{m}"' for m in sorted(PRESETS)))
    model_name = src.string("model", choices=sorted(PRESETS))
    model_from_defaults = src is not veh
    src = lay.source("controller")
    kind_choices = [c.value for c in ControllerKind]
    if src is None:
        raise veh.error("controller", "missing required key (set it here or in [defaults])",
                        expected="one of " + ", ".join(f'"{c}"' for c in kind_choices))
    ctrl_name = src.string("controller", choices=kind_choices)
    kind = ControllerKind(ctrl_name)
    info = LAWS[kind]
    base = PRESETS[model_name]
    if base.kind is not info.vehicle:
        raise src.error("controller", f"controller '{kind.value}' is designed for "
                        f"{info.vehicle.value} models, but the model is '{model_name}' "
                        f"({base.kind.value})", value=ctrl_name,
                        expected=f"a {base.kind.value} controller: " + ", ".join(
                            c.value for c, i in LAWS.items() if i.vehicle is base.kind))
    return model_name, model_from_defaults, kind, src is not veh


def _read_model(veh: _Table, dflt: _Table, vid: int, model_name: str, from_defaults: bool,
                kind: ControllerKind) -> tuple[Any, Any, dict[str, float], str | None]:
    """The controller's model (preset plus overrides), the truth plant's (scaled by the
    mismatch factors) and the factors; [defaults] applies when the vehicle keeps its model."""
    model, model_key = PRESETS[model_name], (veh if not from_defaults else dflt).key("model")
    for tab, applies in ((dflt.table("model_overrides"), from_defaults),
                         (veh.table("model_overrides"), True)):
        if applies and tab.data:
            model = _read_model_overrides(tab, model)
            model_key = tab.prefix
    factors: dict[str, float] = {}
    for tab, applies in ((dflt.table("mismatch"), from_defaults),
                         (veh.table("mismatch"), True)):
        if applies and tab.data:
            factors.update(_read_mismatch(tab, model))  # the vehicle's factor wins
    plant_base, plant_name = _read_plant_model(veh, dflt, model, model_name)
    plant = _apply_mismatch(plant_base, factors)
    if LAWS[kind].vehicle is VehicleKind.AUV and not model.m_u < model.m_v:
        raise MissionError(
            veh.file, model_key,
            f"controller '{kind.value}' needs a stern-dominant model (m_u/m_v < 1, "
            f"eqs. 5.21-5.27), but vehicle id {vid}'s model '{model_name}' has "
            f"m_u = {model.m_u:g} kg >= m_v = {model.m_v:g} kg "
            f"(m_u/m_v = {model.m_u / model.m_v:.4f})",
            expected="m - X_udot < m - Y_vdot")
    return model, plant, factors, plant_name


def _read_plant_model(veh: _Table, dflt: _Table, model, model_name: str):
    """The truth plant's own preset (``plant_model``, vehicle over [defaults]): a model
    the laws were not designed on, e.g. ``"infante-full"`` (Table 6.1 with the couplings
    the design model drops). Absent: the controller's model."""
    src = _Layered(veh, dflt).source("plant_model")
    if src is None:
        return model, None
    name = src.string("plant_model", choices=sorted(PRESETS))
    plant = PRESETS[name]
    if plant.kind is not model.kind:
        raise src.error("plant_model", f"the plant model '{name}' is a {plant.kind.value}, "
                        f"but the controller's model '{model_name}' is a "
                        f"{model.kind.value}", value=name,
                        expected="a " + model.kind.value + " preset: " + ", ".join(
                            k for k, p in sorted(PRESETS.items()) if p.kind is model.kind))
    return plant, name


def _read_observer(veh: _Table, dflt: _Table, key: str, model=None):
    """``current_observer`` / ``disturbance_observer``: true / false, or a table of the
    gains class's fields (vehicle over [defaults]); AUV models only."""
    cls, units = _OBSERVERS[key]
    src = _Layered(veh, dflt).source(key)
    if src is None:
        return None
    value = src.data[key]
    if isinstance(value, bool):
        src.boolean(key)
        gains = cls() if value else None
    elif isinstance(value, dict):
        tab = src.table(key)
        vals = {k: tab.number(k, lo=0.0, lo_open=True, unit=u) for k, u in units.items()
                if tab.has(k)}
        tab.finish()
        gains = cls(**vals)
    else:
        raise src.error(key, "wrong type", value=value,
                        expected="true, false or a table with " + ", ".join(units))
    if gains is not None and model is not None and model.kind is not VehicleKind.AUV:
        raise src.error(key, f"an observer for AUV models, but the model is "
                        f"'{model.name}' ({model.kind.value})", value=value,
                        expected="false (or no key)")
    return gains


def _read_actuation(veh: _Table, dflt: _Table,
                    kind: ControllerKind) -> tuple[Actuation, _Table | None]:
    """The actuation (AUV laws only) and the table it came from."""
    src = _Layered(veh, dflt).source("actuation")
    act_choices = [a.value for a in Actuation]
    actuation = Actuation(src.string("actuation", choices=act_choices)) if src else Actuation.UNDER
    if LAWS[kind].vehicle is VehicleKind.UNICYCLE and actuation is not Actuation.UNDER:
        # refused where it was meant for this vehicle: its own table, or [defaults] when
        # [defaults] itself names a unicycle law; an AUV fleet's default is just not inherited
        dflt_kind = dflt.data.get("controller")
        dflt_for_unicycles = isinstance(dflt_kind, str) and dflt_kind.strip().lower() in {
            c.value for c, i in LAWS.items() if i.vehicle is VehicleKind.UNICYCLE}
        if src is veh or dflt_for_unicycles:
            raise src.error("actuation", f"controller '{kind.value}' has no sway force",
                            value=actuation.value, expected='"under" (or no key)')
        actuation = Actuation.UNDER
    return actuation, src


def _read_start(veh: _Table, model) -> VehicleState:
    st = veh.table("start", required=True)
    start = VehicleState(
        x=st.number("x", unit="m"), y=st.number("y", unit="m"),
        psi=st.number("psi", 0.0, unit="rad"), u=st.number("u", 0.0, unit="m/s"),
        v=st.number("v", 0.0, unit="m/s"), r=st.number("r", 0.0, unit="rad/s"),
    )
    st.finish()
    if model.kind is VehicleKind.UNICYCLE and start.v != 0.0:
        raise st.error("v", "a unicycle has no sway velocity", value=start.v, expected="0")
    return start


def _read_vehicle(file: str, index: int, data: Any, dflt: _Table) -> VehicleSpec:
    prefix = f"vehicle[{index}]"
    if not isinstance(data, dict):  # pragma: no cover - TOML arrays of tables are tables
        raise MissionError(file, prefix, "not a table", value=data, expected="a [[vehicle]] table")
    veh = _Table(file, data, prefix)
    vid = veh.integer("id", lo=1, hi=MAX_VEHICLE_ID)
    veh.note = f"vehicle id {vid}"
    name = veh.string("name", f"v{vid}")
    model_name, model_from_defaults, kind, ctrl_from_defaults = _read_kind(veh, dflt)
    model, plant, factors, plant_name = _read_model(veh, dflt, vid, model_name,
                                                    model_from_defaults, kind)
    actuation, act_src = _read_actuation(veh, dflt, kind)
    # gains and options: [defaults] applies when the vehicle keeps the default controller
    inject = _actuation_injection(kind, actuation, act_src or dflt)
    gains = _read_gains([(dflt.table("gains"), ctrl_from_defaults), (veh.table("gains"), True)],
                        kind, inject)
    options = _read_options([(dflt.table("options"), ctrl_from_defaults),
                             (veh.table("options"), True)], kind)
    reference, _ = _read_reference(veh.table("reference"), dflt.table("reference"))
    start = _read_start(veh, model)
    tau0 = veh.number("tau0", None, unit="path parameter")
    veh.has("formation_offset")     # read with the coordination (formation.py)
    veh.finish(known_elsewhere=_DEFAULT_KEYS)
    return VehicleSpec(id=vid, index=index, name=name, start=start, tau0=tau0,
                       model_name=model_name, model=model, plant_model=plant, controller=kind,
                       mode=LAWS[kind].mode, actuation=actuation, gains=gains,
                       reference=reference, options=options,
                       mismatch=dict(sorted(factors.items())),
                       current_observer=_read_observer(veh, dflt, "current_observer", model),
                       disturbance_observer=_read_observer(veh, dflt, "disturbance_observer",
                                                           model),
                       plant_model_name=plant_name)


def _check_defaults(dflt: _Table) -> None:
    """Check [defaults] on its own, so that a typo there is found even when every vehicle
    overrides the key it belongs to."""
    model = None
    if dflt.has("model"):
        model = PRESETS[dflt.string("model", choices=sorted(PRESETS))]
        _read_model_overrides(dflt.table("model_overrides"), model)
        _read_mismatch(dflt.table("mismatch"), model)
    if dflt.has("controller"):
        kind = ControllerKind(dflt.string("controller",
                                          choices=[c.value for c in ControllerKind]))
        if model is not None and model.kind is not LAWS[kind].vehicle:
            raise dflt.error("controller", f"controller '{kind.value}' is designed for "
                             f"{LAWS[kind].vehicle.value} models, but the default model is "
                             f"'{dflt.data['model']}' ({model.kind.value})",
                             value=kind.value, expected=f"a {model.kind.value} controller")
        _read_gains([(dflt.table("gains"), True)], kind)
        _read_options([(dflt.table("options"), True)], kind)
    else:
        for name in ("gains", "options"):
            if dflt.table(name).data:
                raise dflt.error(name, f"{name} need a controller to belong to",
                                 expected="controller = ... in [defaults]")
    if dflt.has("actuation"):
        dflt.string("actuation", choices=[a.value for a in Actuation])
    ref = dflt.table("reference")
    _read_reference(_Table(dflt.file, {}, "vehicle[?].reference"), ref)
    if dflt.has("plant_model") and model is not None:
        _read_plant_model(_Table(dflt.file, {}, "vehicle[?]"), dflt, model, dflt.data["model"])
    for key in _OBSERVERS:
        _read_observer(_Table(dflt.file, {}, "vehicle[?]"), dflt, key)

