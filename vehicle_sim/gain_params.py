"""The controllers' gains as MAVLink parameters.

Each gain of a path mode's law (a field of its ``gains`` dataclass) is a parameter named
``<TT|PF|PT|CO>_<FIELD>`` (:func:`gain_param_name`), described by the gains class's
numpydoc ``Attributes`` section and with the unit its field name ends in; an Enum gain is
an INT32 enum parameter (its members in order), a finite float gain a REAL32 parameter
whose range the law checks. Setting one replaces the mode's controller with a copy
holding the new gain (:func:`set_gain`), refused when the law refuses the value.
``docs/mavlink.md`` lists them.
"""
from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, replace
from enum import Enum
from typing import Any, Collection, Mapping

from autopilot.loop import Mode
from comms.mavlink_params import ParamSpec, ParamType

__all__ = ["GAIN_PREFIX", "GainParam", "gain_param_name", "gain_specs", "set_gain"]

#: Parameter-name prefix of each path mode's gains.
GAIN_PREFIX = {Mode.TRAJECTORY_TRACKING: "TT", Mode.PATH_FOLLOWING: "PF",
               Mode.PATH_TRACKING: "PT", Mode.COORDINATED: "CO"}

_ABBREV = (("TRANSITION", "TRN"), ("WIDTH", "W"), ("FLOOR", "FLR"), ("COURSE", "CRS"),
           ("LOOKAHEAD", "LA"), ("_M_S", ""), ("_RAD_S", ""), ("_M", ""))


def gain_param_name(mode: Mode, field_name: str) -> str:
    """``<TT|PF|PT|CO>_<FIELD>`` in upper case, shortened to 16 characters."""
    name = f"{GAIN_PREFIX[mode]}_{field_name.upper()}"
    for long, short in _ABBREV:
        if len(name) <= 16:
            break
        name = name.replace(long, short)
    return name[:16]


def _attribute_docs(cls: type) -> dict[str, str]:
    """``field -> description`` from a numpydoc ``Attributes`` (or ``Parameters``) section."""
    doc = cls.__doc__ or ""
    m = re.search(r"\n\s*(?:Attributes|Parameters)\n\s*-+\n(.*?)(\n\s*\n\s*[A-Z][a-z]+\n\s*-+|\Z)",
                  doc, re.S)
    if not m:
        return {}
    out: dict[str, str] = {}
    names: list[str] = []
    lines: list[str] = []
    for line in m.group(1).splitlines():
        head = re.match(r"^\s{0,4}([A-Za-z_][\w, ]*?)\s*:\s*\S", line)
        if head and not line.startswith(" " * 8):
            for n in names:
                out[n] = " ".join(lines)
            names = [s.strip() for s in head.group(1).split(",")]
            lines = []
        elif line.strip():
            lines.append(line.strip())
    for n in names:
        out[n] = " ".join(lines)
    return out


def _unit_of(field_name: str) -> str:
    for suffix, unit in (("_m_s", "m/s"), ("_rad_s", "rad/s"), ("_rad", "rad"), ("_m", "m"),
                         ("_s", "s")):
        if field_name.endswith(suffix):
            return unit
    return ""



@dataclass(frozen=True)
class GainParam:
    """Which gain a parameter sets: ``field`` of the gains of ``mode``'s law (``enum``: the
    gain's Enum type, None for a float)."""

    mode: Mode
    field: str
    enum: type | None


def gain_specs(controllers: Mapping[Mode, Any], fixed_gains: Mapping[Mode, Collection[str]],
               taken: Collection[str] = ()) -> tuple[list[ParamSpec], dict[str, GainParam]]:
    """The gain parameters of ``controllers`` (by mode number, then field order) and what
    each sets.

    Gains in ``fixed_gains[mode]`` (part of the law's definition) are left out, and so is
    a name already in ``taken`` or already given to an earlier gain.
    """
    R, I = ParamType.REAL32, ParamType.INT32
    specs: list[ParamSpec] = []
    params: dict[str, GainParam] = {}
    for mode in sorted(controllers, key=lambda m: m.value):
        ctrl = controllers[mode]
        gains = getattr(ctrl, "gains", None)
        if mode not in GAIN_PREFIX or gains is None or not dataclasses.is_dataclass(gains):
            continue
        docs = _attribute_docs(type(gains))
        fixed = fixed_gains.get(mode, frozenset())
        for f in dataclasses.fields(gains):
            if f.name in fixed:
                continue
            value = getattr(gains, f.name)
            name = gain_param_name(mode, f.name)
            if name in params or name in taken:
                continue
            desc = docs.get(f.name, "")
            law = f"{type(ctrl).__name__} gain {f.name}"
            if isinstance(value, Enum):
                members = list(type(value))
                specs.append(ParamSpec(name, I, members.index(value), 0, len(members) - 1,
                                       "enum", f"{law}: {desc}".rstrip(": "),
                                       tuple(m.name.lower() for m in members)))
                params[name] = GainParam(mode, f.name, type(value))
            elif isinstance(value, float) and not isinstance(value, bool) \
                    and math.isfinite(value):
                specs.append(ParamSpec(name, R, value, -1.0e6, 1.0e6, _unit_of(f.name),
                                       f"{law}: {desc}".rstrip(": "),
                                       range_doc="law-checked"))
                params[name] = GainParam(mode, f.name, None)
    return specs, params


def set_gain(ctrl: Any, gp: GainParam, value: float) -> tuple[Any, str | None]:
    """``ctrl`` with gain ``gp`` set to ``value`` (an Enum gain by its index), or
    ``(None, reason)`` when the law refuses it."""
    v: Any = list(gp.enum)[int(value)] if gp.enum is not None else float(value)
    try:
        return replace(ctrl, gains=replace(ctrl.gains, **{gp.field: v})), None
    except (ValueError, TypeError) as exc:
        return None, f"refused by {type(ctrl).__name__}: {exc}"
