"""Reading one TOML table: :class:`_Table`'s typed getters name the key in every error,
and :meth:`_Table.finish` refuses the keys nobody asked for, with a "did you mean"."""
from __future__ import annotations

import difflib
import math
import re
from typing import Any, Mapping

from .errors import MissionError, _typename

_REQUIRED = object()


class _Table:
    """A TOML table being read: typed getters that name the key, and an unknown-key check.

    Every key asked for (present or not) is "known"; :meth:`finish` refuses the others,
    suggesting the closest known key.
    """

    def __init__(self, file: str, data: Mapping[str, Any], prefix: str, note: str = "") -> None:
        self.file = file
        self.data = data
        self.prefix = prefix
        self.note = note  # appended to messages, e.g. "vehicle id 3"
        self.known: list[str] = []

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str | None, problem: str, **kw) -> MissionError:
        hint = kw.pop("hint", "")
        if self.note:
            hint = f"{hint}; {self.note}" if hint else self.note
        return MissionError(self.file, self.key(name) if name else (self.prefix or None),
                            problem, hint=hint, **kw)

    def has(self, name: str) -> bool:
        if name not in self.known:
            self.known.append(name)
        return name in self.data

    def raw(self, name: str, default: Any = _REQUIRED, expected: str = "") -> Any:
        if self.has(name):
            return self.data[name]
        if default is _REQUIRED:
            close = difflib.get_close_matches(name, [k for k in self.data if k not in self.known],
                                              n=1, cutoff=0.6)
            raise self.error(name, "missing required key", expected=expected,
                             hint=f"found '{close[0]}': misspelled?" if close else "")
        return default

    def number(self, name: str, default: Any = _REQUIRED, *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False, hi_open: bool = False,
               unit: str = "") -> float:
        want = _range_text("a number", lo, hi, lo_open, hi_open, unit)
        value = self.raw(name, default, want)
        if not self.has_value(name):
            return value
        return _check_number(self, name, value, lo, hi, lo_open, hi_open, want)

    def has_value(self, name: str) -> bool:
        return name in self.data

    def integer(self, name: str, default: Any = _REQUIRED, *, lo: int | None = None,
                hi: int | None = None) -> int:
        want = _range_text("an integer", lo, hi, False, False, "")
        value = self.raw(name, default, want)
        if not self.has_value(name):
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"wrong type ({_typename(value)})", value=value, expected=want)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(name, "out of range", value=value, expected=want)
        return value

    def string(self, name: str, default: Any = _REQUIRED, *, choices: list[str] | None = None,
               expected: str = "a string") -> str:
        if choices:
            expected = "one of " + ", ".join(f'"{c}"' for c in choices)
        value = self.raw(name, default, expected)
        if not self.has_value(name):
            return value
        if not isinstance(value, str):
            raise self.error(name, f"wrong type ({_typename(value)})", value=value,
                             expected=expected)
        if choices is not None:
            norm = value.strip().lower()
            if norm not in choices:
                close = difflib.get_close_matches(norm, choices, n=1)
                raise self.error(name, "unknown value", value=value, expected=expected,
                                 hint=f'did you mean "{close[0]}"?' if close else "")
            return norm
        return value

    def boolean(self, name: str, default: Any = _REQUIRED) -> bool:
        value = self.raw(name, default, "true or false")
        if not self.has_value(name):
            return value
        if not isinstance(value, bool):
            raise self.error(name, f"wrong type ({_typename(value)})", value=value,
                             expected="true or false")
        return value

    def numbers(self, name: str, default: Any = _REQUIRED, *, length: int | None = None,
                min_length: int = 0, unit: str = "", what: str = "") -> tuple[float, ...]:
        want = what or (f"an array of {length} numbers" if length else
                        f"an array of at least {min_length} numbers")
        if unit:
            want += f" ({unit})"
        value = self.raw(name, default, want)
        if not self.has_value(name):
            return value
        if not isinstance(value, list):
            raise self.error(name, f"wrong type ({_typename(value)})", value=value,
                             expected=want)
        if (length is not None and len(value) != length) or len(value) < min_length:
            raise self.error(name, f"wrong length ({len(value)})", value=value, expected=want)
        out = []
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise self.error(f"{name}[{i}]", f"wrong type ({_typename(v)})", value=v,
                                 expected="a number")
            if not math.isfinite(v):
                raise self.error(f"{name}[{i}]", "not finite", value=v,
                                 expected="a finite number")
            out.append(float(v))
        return tuple(out)

    def pairs(self, name: str, default: Any = _REQUIRED, *, min_length: int = 1,
              what: str = "an array of [a, b] pairs") -> tuple[tuple[float, float], ...]:
        value = self.raw(name, default, what)
        if not self.has_value(name):
            return value
        if not isinstance(value, list) or len(value) < min_length:
            raise self.error(name, f"wrong type ({_typename(value)})" if not isinstance(value, list)
                             else f"too short ({len(value)})", value=value,
                             expected=f"{what}, at least {min_length}")
        out = []
        for i, p in enumerate(value):
            if (not isinstance(p, list) or len(p) != 2
                    or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in p)):
                raise self.error(f"{name}[{i}]", "not a pair of numbers", value=p,
                                 expected="[number, number]")
            if not all(math.isfinite(c) for c in p):
                raise self.error(f"{name}[{i}]", "not finite", value=p,
                                 expected="finite numbers")
            out.append((float(p[0]), float(p[1])))
        return tuple(out)

    def table(self, name: str, required: bool = False) -> "_Table":
        value = self.raw(name, _REQUIRED if required else None, "a table")
        if value is None and not self.has_value(name):
            value = {}
        if not isinstance(value, dict):
            raise self.error(name, f"wrong type ({_typename(value)})", value=value,
                             expected="a table")
        return _Table(self.file, value, self.key(name), self.note)

    def finish(self, known_elsewhere: tuple[str, ...] = (), context: str = "") -> None:
        """Refuse keys that nobody asked for."""
        known = self.known + [k for k in known_elsewhere if k not in self.known]
        for k in self.data:
            if k in known:
                continue
            close = difflib.get_close_matches(k, known, n=1, cutoff=0.6)
            hint = f"did you mean '{close[0]}'?" if close else ""
            expected = ("one of " + ", ".join(known)) if known else "no keys here"
            raise self.error(k, f"unknown key{context}", expected=expected, hint=hint)


def _range_text(kind: str, lo, hi, lo_open, hi_open, unit) -> str:
    parts = [kind]
    if lo is not None and hi is not None:
        parts.append(f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}")
    elif lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    elif hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    text = " ".join(parts)
    return f"{text} ({unit})" if unit else text


def _check_number(tab: _Table, name: str, value: Any, lo, hi, lo_open, hi_open,
                  want: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise tab.error(name, f"wrong type ({_typename(value)})", value=value, expected=want)
    if not math.isfinite(value):
        raise tab.error(name, "not finite", value=value, expected=want)
    v = float(value)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise tab.error(name, "out of range", value=value, expected=want)
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise tab.error(name, "out of range", value=value, expected=want)
    return v


def _plain(v):
    """A value as the file gave it (tuples back to lists), for messages."""
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _key_in_message(msg: str, keys: list[str]) -> str | None:
    """The (longest) key that a ValueError's message names, if any."""
    hits = [k for k in keys if re.search(rf"(?<![\w.]){re.escape(k)}(?![\w])", msg)]
    return max(hits, key=len) if hits else None
