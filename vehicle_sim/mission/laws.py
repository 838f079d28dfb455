"""The control laws a mission can name: :class:`ControllerKind` and the registry
:data:`LAWS` (each law's controller and gains classes, the model kind and the autopilot
mode it runs in).

The law modules are plain imports: they are pure Python and cheap (about 55 ms of the
reader's 450 ms import, measured with ``python -X importtime``), and every run builds its
vehicles' controllers from them anyway.
"""
from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass, field
from typing import Any, Mapping

from autopilot.auv_pf import AUVPathFollowing, AUVPFGains
from autopilot.auv_pt import AUVPathTracking, AUVPTGains
from autopilot.loop import Mode
from autopilot.models import VehicleKind
from autopilot.unicycle import (UnicyclePF, UnicyclePFGains, UnicyclePT, UnicyclePTGains,
                                UnicycleTT, UnicycleTTGains)


class ControllerKind(enum.Enum):
    """The control laws a vehicle can run (``controller = ...``)."""

    UNICYCLE_TT = "unicycle-tt"
    UNICYCLE_PF = "unicycle-pf"
    UNICYCLE_PT = "unicycle-pt"
    AUV_PF = "auv-pf"
    AUV_PT = "auv-pt"
    AUV_TT = "auv-tt"


@dataclass(frozen=True)
class LawInfo:
    """Where a control law lives and what it needs.

    Attributes
    ----------
    law_cls, gains_type : type
        The law's controller class and its gains class.
    vehicle : VehicleKind
        The kind of model the law is designed on.
    mode : Mode
        The autopilot mode this law runs in.
    thesis : str
        Equation numbers (for messages and docs).
    gains_defaults : mapping
        Gains that differ from the gains class's own defaults for this entry (``auv-tt`` is
        the AUV path-tracking law with ``k_v = 0``, its limit case 5.53).
    gains_fixed : mapping
        Gains this entry does not let a mission change (``auv-tt``: ``k_v = 0``).
    """

    law_cls: type
    gains_type: type
    vehicle: VehicleKind
    mode: Mode
    thesis: str
    gains_defaults: Mapping[str, Any] = field(default_factory=dict)
    gains_fixed: Mapping[str, Any] = field(default_factory=dict)

    @property
    def module(self) -> str:
        """Import path of the law's module (``"autopilot.auv_pf"``)."""
        return self.law_cls.__module__

    @property
    def cls(self) -> str:
        """Name of the controller class (``"AUVPathFollowing"``)."""
        return self.law_cls.__name__

    @property
    def gains_cls(self) -> str:
        """Name of the gains class (``"AUVPFGains"``)."""
        return self.gains_type.__name__


LAWS: dict[ControllerKind, LawInfo] = {
    ControllerKind.UNICYCLE_TT: LawInfo(UnicycleTT, UnicycleTTGains, VehicleKind.UNICYCLE,
                                        Mode.TRAJECTORY_TRACKING, "(4.1-4.4)"),
    ControllerKind.UNICYCLE_PF: LawInfo(UnicyclePF, UnicyclePFGains, VehicleKind.UNICYCLE,
                                        Mode.PATH_FOLLOWING, "(4.5-4.13)"),
    ControllerKind.UNICYCLE_PT: LawInfo(UnicyclePT, UnicyclePTGains, VehicleKind.UNICYCLE,
                                        Mode.PATH_TRACKING, "(4.15-4.44)"),
    ControllerKind.AUV_PF: LawInfo(AUVPathFollowing, AUVPFGains, VehicleKind.AUV,
                                   Mode.PATH_FOLLOWING, "(5.1-5.41)"),
    ControllerKind.AUV_PT: LawInfo(AUVPathTracking, AUVPTGains, VehicleKind.AUV,
                                   Mode.PATH_TRACKING, "(5.42-5.64)"),
    ControllerKind.AUV_TT: LawInfo(AUVPathTracking, AUVPTGains, VehicleKind.AUV,
                                   Mode.TRAJECTORY_TRACKING, "(5.53, k_v = 0)",
                                   gains_defaults={"k_v": 0.0}, gains_fixed={"k_v": 0.0}),
}


def _law_classes(kind: ControllerKind) -> tuple[type, type]:
    """``(controller class, gains class)`` of a law."""
    info = LAWS[kind]
    return info.law_cls, info.gains_type


def _init_fields(cls: type) -> dict[str, dataclasses.Field]:
    """The constructor fields of a dataclass by name (none for another class)."""
    if not dataclasses.is_dataclass(cls):
        return {}
    return {f.name: f for f in dataclasses.fields(cls) if f.init}
