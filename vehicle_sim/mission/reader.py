"""The entry points: :func:`load_mission` reads a TOML file, :func:`parse_mission`
validates an already-parsed document, section by section, into a :class:`Mission`."""
from __future__ import annotations

import tomllib
from pathlib import Path as FsPath
from typing import Any, Mapping

from .coordination import _read_coordination, check_backstepping
from .errors import MissionError
from .feasibility import check_feasibility
from .path import _read_path
from .schema import RESERVED_TABLES, Mission, VehicleSpec
from .settings import _read_failsafe, _read_mission, _read_report, _read_sim, _read_world
from .table import _Table
from .vehicles import _DEFAULT_KEYS, _check_defaults, _read_vehicle


def _read_vehicles(root: _Table, dflt: _Table) -> tuple[list, list[VehicleSpec]]:
    """The ``[[vehicle]]`` tables as given and as read, ids unique."""
    file = root.file
    raw_vehicles = root.raw("vehicle", expected="one or more [[vehicle]] tables")
    if not isinstance(raw_vehicles, list) or not raw_vehicles:
        raise root.error("vehicle", "wrong type" if not isinstance(raw_vehicles, list)
                         else "empty", value=raw_vehicles,
                         expected="one or more [[vehicle]] tables")
    vehicles: list[VehicleSpec] = []
    seen: dict[int, int] = {}
    for i, raw in enumerate(raw_vehicles):
        if not isinstance(raw, dict):
            raise root.error(f"vehicle[{i}]", "not a table", value=raw,
                             expected="a [[vehicle]] table")
        vid = raw.get("id")
        if isinstance(vid, int) and not isinstance(vid, bool) and vid in seen:
            raise MissionError(file, f"vehicle[{i}].id", f"duplicate vehicle id (also "
                               f"vehicle[{seen[vid]}].id)", value=vid,
                               expected="ids unique across [[vehicle]] tables")
        v = _read_vehicle(file, i, raw, dflt)
        seen[v.id] = i
        vehicles.append(v)
    return raw_vehicles, vehicles


def _refuse_tables_without_formation(root: _Table) -> None:
    """``[graph]`` and ``[channel]`` without ``[formation]`` would have no effect."""
    for name in ("graph", "channel"):
        if root.has(name):
            raise MissionError(root.file, name, "a communication table without [formation] "
                               "would have no effect",
                               expected="a [formation] table (coordination law and "
                                        "pattern), or no such table")


def _refuse_offsets_without_formation(file: str, raw_vehicles: list) -> None:
    """A vehicle's ``formation_offset`` without ``[formation]`` would have no effect."""
    for i, raw in enumerate(raw_vehicles):
        if "formation_offset" in raw:
            raise MissionError(file, f"vehicle[{i}].formation_offset",
                               "a formation offset without [formation]",
                               value=raw["formation_offset"],
                               expected="a [formation] table, or no formation_offset")


def parse_mission(data: Mapping[str, Any], file: str = "<string>") -> Mission:
    """Validate an already-parsed TOML document (a dict) into a :class:`Mission`."""
    root = _Table(file, data, "")
    coordinated = root.has("formation")
    if not coordinated:
        _refuse_tables_without_formation(root)
    info = _read_mission(root)
    sim = _read_sim(root)
    path_spec, path = _read_path(root)
    world = _read_world(root)
    report = _read_report(root)
    failsafe = _read_failsafe(root)
    dflt = root.table("defaults")
    for k in _DEFAULT_KEYS:
        dflt.has(k)
    _check_defaults(dflt)
    raw_vehicles, vehicles = _read_vehicles(root, dflt)
    dflt.finish()
    coordination = None
    if coordinated:
        coordination = _read_coordination(root, raw_vehicles, vehicles, path, sim)
    else:
        _refuse_offsets_without_formation(file, raw_vehicles)
        check_backstepping(root, vehicles, sim)
    root.finish(known_elsewhere=RESERVED_TABLES)
    mission = Mission(file=file, info=info, sim=sim, path_spec=path_spec, path=path,
                      world=world, report=report, vehicles=tuple(vehicles),
                      coordination=coordination, failsafe=failsafe)
    check_feasibility(mission)
    return mission


def load_mission(path: str | FsPath) -> Mission:
    """Read and validate a mission file.

    Parameters
    ----------
    path : str or pathlib.Path
        The TOML file.

    Raises
    ------
    MissionError
        If the file cannot be read, is not TOML, or does not describe a valid mission;
        the message names the file, the key, the value and what was expected.
    """
    file = str(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise MissionError(file, None, "no such file") from None
    except IsADirectoryError:
        raise MissionError(file, None, "is a directory, not a mission file") from None
    except OSError as exc:
        raise MissionError(file, None, f"cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(file, None, f"not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise MissionError(file, None, f"not UTF-8 text: {exc}") from None
    return parse_mission(data, file)
