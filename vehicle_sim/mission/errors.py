"""The mission reader's error: :class:`MissionError` names the file, the key, the value
found and what was expected."""
from __future__ import annotations

from typing import Any

_NOVALUE = object()


class MissionError(ValueError):
    """An invalid mission file.

    Attributes
    ----------
    file : str
        The mission file's path as given.
    key : str or None
        Dotted path of the offending key (``vehicle[2].start.x``), ``None`` for errors
        about the file as a whole (unreadable, not TOML).
    value : object
        The value found (absent for a missing key).
    expected : str
        What was expected there.
    """

    def __init__(self, file: str, key: str | None, problem: str, *, value: Any = _NOVALUE,
                 expected: str = "", hint: str = "") -> None:
        self.file = str(file)
        self.key = key
        self.value = None if value is _NOVALUE else value
        self.expected = expected
        self.problem = problem
        self.hint = hint
        where = f"{self.file}: {key}" if key else self.file
        msg = f"{where}: {problem}"
        if value is not _NOVALUE:
            msg = f"{where} = {_show(value)}: {problem}"
        if expected:
            msg += f"; expected {expected}"
        if hint:
            msg += f" ({hint})"
        super().__init__(msg)


def _show(value: Any) -> str:
    """A value as TOML would spell it (short)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace('"', '\\"') + '"'
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_show(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    return repr(value)


def _typename(value: Any) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string", dict: "table",
            list: "array"}.get(type(value), type(value).__name__)

