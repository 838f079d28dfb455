"""Gains and controller options: TOML values converted to the fields of a law's gains
(or controller) class, merged over the layers that apply, then checked by the class's own
validation, with the key that class's message names."""
from __future__ import annotations

import dataclasses
import difflib
import enum
import math
import types
import typing
from typing import Any, Mapping

from autopilot.models import VehicleKind
from autopilot.transition import Actuation

from .errors import _show, _typename
from .laws import LAWS, ControllerKind, _init_fields
from .table import _key_in_message, _plain, _Table

#: Controller-class fields that are not "options".
_NOT_OPTIONS = ("model", "gains", "actuation")


def _enum_from(value: Any, enum_cls: type[enum.Enum]):
    if isinstance(value, enum_cls):
        return value
    if isinstance(value, str):
        norm = value.strip().lower().replace("_", "-")
        for member in enum_cls:
            names = {member.name.lower().replace("_", "-")}
            if isinstance(member.value, str):
                names.add(member.value.lower().replace("_", "-"))
            if norm in names:
                return member
    raise ValueError


def _enum_choices(enum_cls) -> str:
    return ", ".join(f'"{m.value}"' if isinstance(m.value, str) else f'"{m.name.lower()}"'
                     for m in enum_cls)


def _gain_types(gains_cls: type) -> dict[str, Any]:
    try:
        return typing.get_type_hints(gains_cls)
    except Exception:  # noqa: BLE001 - unresolvable annotations: fall back to defaults
        return {}


def _convert_gain(tab: _Table, key: str, value: Any, hint: Any, default: Any) -> Any:
    """Convert a TOML value to a gains field's type (Enum from string, float from int)."""
    target = hint
    origin = typing.get_origin(hint)
    if origin is typing.Union or origin is types.UnionType:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        target = args[0] if len(args) == 1 else None
    if target is None and default is not dataclasses.MISSING:
        target = type(default)
    if isinstance(target, type) and issubclass(target, enum.Enum):
        try:
            return _enum_from(value, target)
        except ValueError:
            raise tab.error(key, "unknown value", value=value,
                            expected="one of " + _enum_choices(target)) from None
    if target is bool:
        if not isinstance(value, bool):
            raise tab.error(key, f"wrong type ({_typename(value)})", value=value,
                            expected="true or false")
        return value
    if target is float:
        # +-inf is allowed (a gains class may use it to disable a limit); nan never is
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise tab.error(key, f"wrong type ({_typename(value)})", value=value,
                            expected="a number")
        if math.isnan(value):
            raise tab.error(key, "not a number", value=value, expected="a number")
        return float(value)
    if target is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise tab.error(key, f"wrong type ({_typename(value)})", value=value,
                            expected="an integer")
        return value
    if isinstance(value, list):
        return tuple(tuple(v) if isinstance(v, list) else v for v in value)
    if isinstance(value, (int, float)) and not isinstance(value, bool) and not math.isfinite(value):
        raise tab.error(key, "not finite", value=value, expected="a finite number")
    return value


def _merge_gains(layers: list[tuple[_Table, bool]], kind: ControllerKind,
                 inject: Mapping[str, Any] | None) -> tuple[dict[str, Any], dict[str, _Table]]:
    """The gains of the layers that apply (later layers win) over the law's entry
    defaults, and the table each came from (none for a default or an injected value)."""
    info = LAWS[kind]
    merged: dict[str, Any] = dict(info.gains_defaults)
    origin: dict[str, _Table] = {}
    for tab, applies in layers:
        if not applies:
            continue
        for k, v in tab.data.items():
            if k == "actuation":
                tab.has(k)
                raise tab.error(k, "actuation is not a gain", value=v,
                                expected=f"actuation = {_show(v)} beside controller = ...")
            if k in info.gains_fixed and v != info.gains_fixed[k]:
                tab.has(k)
                raise tab.error(k, f"controller '{kind.value}' fixes this gain", value=v,
                                expected=f"{info.gains_fixed[k]!r} (or no key)")
            merged[k] = v
            origin[k] = tab
    if inject:
        merged.update(inject)
    return merged, origin


def _unknown_field(tab: _Table, key: str, fields, problem: str, expected: str):
    """The error for a key that is no field of the class, with a "did you mean"."""
    close = difflib.get_close_matches(key, list(fields), n=1, cutoff=0.6)
    return tab.error(key, problem, expected=expected,
                     hint=f"did you mean '{close[0]}'?" if close else "")


def _read_gains(layers: list[tuple[_Table, bool]], kind: ControllerKind,
                inject: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Merge gains tables (later layers win) and check them against the law's gains class.

    ``layers`` holds ``(table, applies)``; a defaults table that does not apply (the
    vehicle runs another controller than [defaults]) is skipped entirely.
    ``inject`` holds options given outside the gains table (``actuation``) that the
    gains class carries as fields; they may not be given inside it as well.
    """
    merged, origin = _merge_gains(layers, kind, inject)
    gains_cls = LAWS[kind].gains_type
    fields = _init_fields(gains_cls)
    hints = _gain_types(gains_cls)
    out: dict[str, Any] = {}
    for k, v in merged.items():
        tab = origin.get(k)
        if k not in fields:
            if tab is None:  # pragma: no cover - registry bug
                raise RuntimeError(f"LAWS[{kind}] default gain {k!r} not in {gains_cls.__name__}")
            tab.has(k)
            raise _unknown_field(tab, k, fields, f"unknown gain for controller '{kind.value}'",
                                 "one of " + ", ".join(f for f in fields if f != "actuation"))
        f = fields[k]
        if tab is None:
            out[k] = v
        else:
            out[k] = _convert_gain(tab, k, v, hints.get(k, f.type if isinstance(f.type, type)
                                                           else None), f.default)
    try:
        gains_cls(**out)
    except (ValueError, TypeError) as exc:
        key = _key_in_message(str(exc), list(out))
        tab = origin.get(key) if key else None
        if tab is None:
            tab = next((t for t, a in reversed(layers) if a and t.data), layers[-1][0])
        if key:
            raise tab.error(key, str(exc), value=_plain(merged[key])) from None
        raise tab.error(None, f"gains refused by {gains_cls.__name__}: {exc}") from None
    return out


def _read_options(layers: list[tuple[_Table, bool]], kind: ControllerKind) -> dict[str, Any]:
    """Controller options (fields of the controller class beyond model, gains and
    actuation), merged like the gains."""
    merged: dict[str, tuple[Any, _Table]] = {}
    for tab, applies in layers:
        if applies:
            for k, v in tab.data.items():
                merged[k] = (v, tab)
    if not merged:
        return {}
    cls = LAWS[kind].law_cls
    fields = {k: f for k, f in _init_fields(cls).items() if k not in _NOT_OPTIONS}
    hints = _gain_types(cls)
    out = {}
    for k, (v, tab) in merged.items():
        tab.has(k)
        if k not in fields:
            raise _unknown_field(tab, k, fields, f"unknown option for controller '{kind.value}'",
                                 ("one of " + ", ".join(fields)) if fields
                                 else "no options (this controller has none)")
        out[k] = _convert_gain(tab, k, v, hints.get(k), fields[k].default)
    return out


def _actuation_injection(kind: ControllerKind, actuation: Actuation,
                         src: _Table) -> dict[str, Any]:
    """Where the law takes its actuation option: a gains field (returned for injection),
    a controller field (passed by :meth:`VehicleSpec.build_controller`), or nowhere (then
    only UNDER is possible)."""
    info = LAWS[kind]
    if info.vehicle is not VehicleKind.AUV:
        return {}
    if "actuation" in _init_fields(info.gains_type):
        return {"actuation": actuation}
    if "actuation" in _init_fields(info.law_cls):
        return {}
    if actuation is not Actuation.UNDER:
        raise src.error("actuation", f"controller '{kind.value}' has no actuation option",
                        value=actuation.value, expected='"under" (or no key)')
    return {}
