"""The MAVLink parameter protocol on the vehicle side: a typed table and its messages.

A vehicle declares its parameters as :class:`ParamSpec` rows (name of at most 16
characters, wire type, default, closed range, unit, description) and gives the table a
callback that applies a value (returning an error text to refuse it). The protocol
(https://mavlink.io/en/services/parameter.html):

* PARAM_REQUEST_LIST: every parameter as PARAM_VALUE with ``param_index`` and
  ``param_count``, in table order;
* PARAM_REQUEST_READ by name (``param_index = -1``) or by index: that PARAM_VALUE;
  an unknown name or index gets no answer (as the protocol says);
* PARAM_SET: checked in this order: known name; a known ``param_type`` (any
  MAV_PARAM_TYPE, whatever the declared type: see below); a finite value; an integer
  value for integer types; inside ``[lo, hi]``; then the vehicle's own check (e.g. the
  control law's gain validation). The answer is always one PARAM_VALUE, sent to every
  peer, with the declared type: the new value when accepted, the *old* value when refused
  (plus a STATUSTEXT saying why, which the endpoint sends).

Values travel as the float ``param_value`` with C-cast encoding for integer types (the
integer value converted to float, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST), which is
exact for the integers used here. As on ArduPilot, the value of a PARAM_SET is that float
whatever type the setter names: MAVProxy and pymavlink name REAL32 for every parameter of
an ArduPilot vehicle, so ``param set FS_GCS_ACTION 1`` arrives as REAL32 1.0 and sets the
INT32 parameter to 1. A bytewise-encoded integer (PX4's encoding: the int32's bytes read
as a float, 1 -> 1.4e-45) is not an integer value and is refused, with a STATUSTEXT that
names the encoding.
"""
from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass
from enum import Enum
from typing import Callable, Iterable

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["ParamType", "ParamSpec", "SetOutcome", "ParamTable"]

_NAME_RE = re.compile(r"^[A-Z][A-Z0-9_]{0,15}$")
#: MAV_PARAM_TYPE values (UINT8 .. REAL64).
_MIN_TYPE, _MAX_TYPE = mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_REAL64


class ParamType(Enum):
    """Wire types used (values are MAV_PARAM_TYPE)."""

    REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
    INT32 = mavlink.MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class ParamSpec:
    """One parameter.

    Attributes
    ----------
    name : str
        At most 16 characters, upper case, digits and ``_``, starting with a letter.
    ptype : ParamType
    default : float
    lo, hi : float
        Closed range of accepted values (``-inf``/``inf`` allowed for REAL32).
    unit : str
        SI unit (``""`` for dimensionless, ``"enum"`` / ``"bool"`` for choices).
    description : str
    choices : tuple of str
        For enumerated integers: the meaning of 0, 1, ... (documentation).
    range_doc : str
        How the range reads in the documentation when ``[lo, hi]`` is not the whole story
        (e.g. a gain that its control law validates further).
    """

    name: str
    ptype: ParamType
    default: float
    lo: float
    hi: float
    unit: str = ""
    description: str = ""
    choices: tuple[str, ...] = ()
    range_doc: str = ""

    def __post_init__(self) -> None:
        if not _NAME_RE.match(self.name):
            raise ValueError(f"ParamSpec.name: expected at most 16 characters of A-Z, 0-9, _ "
                             f"starting with a letter, got {self.name!r}")
        if not isinstance(self.ptype, ParamType):
            raise ValueError(f"ParamSpec.ptype ({self.name}): expected a ParamType, got "
                             f"{self.ptype!r}")
        if not (self.lo <= self.default <= self.hi):
            raise ValueError(f"ParamSpec.default ({self.name}): {self.default!r} is outside "
                             f"[{self.lo!r}, {self.hi!r}]")

    def range_text(self) -> str:
        if self.choices:
            return ", ".join(f"{i} {c}" for i, c in enumerate(self.choices))
        lo = "-inf" if self.lo == -math.inf else f"{self.lo:g}"
        hi = "inf" if self.hi == math.inf else f"{self.hi:g}"
        return f"[{lo}, {hi}]"


@dataclass(frozen=True)
class SetOutcome:
    """Result of a set: whether it was accepted, the value now held, and why not."""

    accepted: bool
    value: float
    reason: str = ""


class ParamTable:
    """The vehicle's parameters and their current values.

    Parameters
    ----------
    specs : iterable of ParamSpec
        Table order is the ``param_index`` order.
    apply : callable ``(name, value) -> str or None``
        Called with a value that passed the table's checks; returns ``None`` to accept or
        a reason to refuse (the value then stays unchanged).
    values : mapping, optional
        Initial values (default: each spec's default); not passed through ``apply``.
    """

    def __init__(self, specs: Iterable[ParamSpec],
                 apply: Callable[[str, float], str | None] | None = None,
                 values: dict[str, float] | None = None) -> None:
        self.specs: tuple[ParamSpec, ...] = tuple(specs)
        self._index = {}
        for i, s in enumerate(self.specs):
            if s.name in self._index:
                raise ValueError(f"ParamTable: parameter name {s.name!r} appears twice")
            self._index[s.name] = i
        self._apply = apply
        self._values = [float(s.default) for s in self.specs]
        for name, v in (values or {}).items():
            self._values[self.index(name)] = float(v)

    def __len__(self) -> int:
        return len(self.specs)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"unknown parameter {name!r}") from None

    def spec(self, name: str) -> ParamSpec:
        return self.specs[self.index(name)]

    def get(self, name: str) -> float:
        return self._values[self.index(name)]

    def values(self) -> dict[str, float]:
        return {s.name: v for s, v in zip(self.specs, self._values)}

    def set_internal(self, name: str, value: float) -> None:
        """Record a value the vehicle itself changed (no checks, no ``apply``)."""
        self._values[self.index(name)] = float(value)

    def set(self, name: str, value: float, ptype: int | None = None) -> SetOutcome:
        """Check and apply a value (see the module docstring for the order of checks)."""
        i = self._index.get(name)
        if i is None:
            return SetOutcome(False, math.nan, f"unknown parameter {name!r}")
        spec, old = self.specs[i], self._values[i]
        if ptype is not None and not (_MIN_TYPE <= ptype <= _MAX_TYPE):
            return SetOutcome(False, old, f"{name}: unknown param_type {ptype}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            return SetOutcome(False, old, f"{name}: value {value!r} is not a finite number")
        value = float(value)
        if spec.ptype is ParamType.INT32 and value != int(value):
            hint = ""
            bits = struct.unpack("<i", struct.pack("<f", value))[0]
            if value != 0.0 and abs(value) < 1.2e-38 and spec.lo <= bits <= spec.hi:
                hint = f" (bytewise-encoded {bits}? this vehicle carries integers C-cast)"
            return SetOutcome(False, old, f"{name}: {value:g} is not an integer{hint}")
        if not (spec.lo <= value <= spec.hi):
            unit = f" {spec.unit}" if spec.unit and spec.unit not in ("enum", "bool") else ""
            return SetOutcome(False, old, f"{name}: {value:g} out of range "
                                          f"{spec.range_text()}{unit}")
        if self._apply is not None:
            reason = self._apply(name, value)
            if reason:
                return SetOutcome(False, old, f"{name}: {reason}")
        self._values[i] = value
        return SetOutcome(True, value)

    # --- messages -----------------------------------------------------------------------
    def value_message(self, index: int) -> mavlink.MAVLink_param_value_message:
        spec = self.specs[index]
        return mavlink.MAVLink_param_value_message(
            spec.name.encode("ascii"), float(self._values[index]), spec.ptype.value,
            len(self.specs), index)

    def list_messages(self) -> list:
        return [self.value_message(i) for i in range(len(self.specs))]

    def read_message(self, param_id: str, param_index: int):
        """PARAM_VALUE for a PARAM_REQUEST_READ, or None for an unknown name/index."""
        if param_index >= 0:
            return self.value_message(param_index) if param_index < len(self.specs) else None
        i = self._index.get(param_id)
        return None if i is None else self.value_message(i)

    def markdown(self) -> str:
        """The table as Markdown rows (name, type, unit, range, default, description)."""
        lines = ["| name | type | unit | range | default | meaning |",
                 "|---|---|---|---|---|---|"]
        for s, v in zip(self.specs, self._values):
            rng = s.range_doc or s.range_text()
            desc = s.description.replace("|", "\\|")
            lines.append(f"| `{s.name}` | {s.ptype.name} | {s.unit or '-'} | {rng} "
                         f"| {v:g} | {desc} |")
        return "\n".join(lines)
