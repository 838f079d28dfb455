"""The mission file (TOML) and its validated, typed model.

A mission file describes one run: how long, with which seed, the simulation rates, the
baseline path, the world (ocean current, thrusters), vehicle defaults (model, controller,
actuation, gains, reference) and one ``[[vehicle]]`` table per vehicle, each of which can
override any default. Every key is documented in ``docs/mission.md``; this package is the
one place that reads the format.

:func:`load_mission` parses a file with :mod:`tomllib` and returns a frozen
:class:`Mission`, or raises :class:`MissionError`, whose message names the file, the key
as a dotted path (``vehicle[2].start.x``; ``vehicle[i]`` counts the ``[[vehicle]]`` tables
from 0 in file order, and the message adds the vehicle id when it is known), the value
found and what was expected. Unknown keys are errors (with a "did you mean" suggestion):
a misspelled key never silently takes its default.

What is checked here, before anything runs:

- types (a float key accepts an integer; an integer key refuses a float; booleans are never
  numbers), ranges, required keys, and that every number is finite;
- the path can be built and is regular (a zero-length line, a zero radius, repeated
  waypoints are refused with the key that makes them degenerate);
- vehicle ids are integers in 1..250 (the MAVLink system id) and unique;
- the controller fits the model (AUV laws need an AUV model, unicycle laws a unicycle), and
  an AUV law gets a stern-dominant model (``m_u/m_v < 1``, needed by 5.21, 5.22, 5.24, 5.25, 5.27);
- gains: known field names, values converted to the gains dataclass's field types
  (strings to its Enums), then the dataclass's own validation.

Coordination: ``[formation]`` (the coordination law, the pattern of offsets from the
baseline, scheduled changes, scaling and rotation), ``[graph]`` (the communication graph)
and ``[channel]`` (the acoustic channel and the messaging schedule) make a coordinated
mission (:attr:`Mission.coordination`, a :class:`CoordinationSpec`);
``[graph]`` and ``[channel]`` without ``[formation]`` are refused (they would have no
effect), and the law must fit every vehicle's controller (PF laws on PF controllers, PT
laws on PT controllers).

The package, by noun: ``errors`` (:class:`MissionError`), ``table`` (reading one TOML
table, "did you mean"), ``laws`` (:data:`LAWS`), ``schema`` (the typed model),
``settings`` ([mission], [sim], [world], [report], [failsafe]), ``path``, ``gains`` (gains and
controller options), ``vehicles`` ([defaults], [[vehicle]]), ``coordination`` with
``formation``, ``graph`` and ``channel``, and ``reader`` (:func:`parse_mission`,
:func:`load_mission`). Why the reader is hand-written rather than a validation library:
``docs/mission.md``.
"""
from __future__ import annotations

from .errors import MissionError
from .laws import LAWS, ControllerKind, LawInfo
from .laws import _law_classes  # noqa: F401 - the tests ask it whether a law is there
from .reader import load_mission, parse_mission
from .schema import (COORDINATION_TABLES, MAX_PACE_QUANTUM_S, MAX_VEHICLE_ID,
                     PACE_QUANTUM_S, RESERVED_TABLES, ChannelSpec,
                     CoordinationSpec, FailsafeSettings, Mission, MissionInfo, PathSpec,
                     PathType, PlantKind,
                     ReferenceSpec, ReportSettings, SimSettings, ThrusterSettings, VehicleSpec,
                     WorldSettings, build_task)

__all__ = [
    "MissionError",
    "PlantKind",
    "PathType",
    "ControllerKind",
    "LawInfo",
    "LAWS",
    "MissionInfo",
    "SimSettings",
    "PathSpec",
    "ReferenceSpec",
    "ThrusterSettings",
    "WorldSettings",
    "ReportSettings",
    "FailsafeSettings",
    "VehicleSpec",
    "ChannelSpec",
    "CoordinationSpec",
    "Mission",
    "load_mission",
    "parse_mission",
    "build_task",
    "MAX_VEHICLE_ID",
    "PACE_QUANTUM_S",
    "MAX_PACE_QUANTUM_S",
    "RESERVED_TABLES",
    "COORDINATION_TABLES",
]
