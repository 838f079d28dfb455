"""The robust AUV path tracking is the default (issue 10, docs/robust-laws.md section 5.1);
the literal law stays available as ``variant = "thesis"``."""
from __future__ import annotations

import importlib.util
import sys

from autopilot.auv_pt import AUVPTGains
from autopilot.law_variant import LawVariant, motion_limits
from autopilot.models import INFANTE
from vehicle_sim.mission import parse_mission
from vehicle_sim.mission.laws import ControllerKind

_spec = importlib.util.spec_from_file_location(
    "sweep_guards", __file__.rsplit("/tests/", 1)[0] + "/bench/sweep_guards.py")
sweep_guards = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("sweep_guards", sweep_guards)
_spec.loader.exec_module(sweep_guards)


def test_the_default_pt_variant_is_robust_and_the_thesis_law_is_selectable():
    assert AUVPTGains().variant is LawVariant.ROBUST
    for law in ("auv-pt", "auv-tt"):
        d = sweep_guards.mission_dict("infante", law, "under", 50, 10.0, [(0.0, 5.0, 0.0, 1.0)])
        m = parse_mission(d, file="<pt>")
        assert m.vehicles[0].build_controller().gains.variant is LawVariant.ROBUST
        d = sweep_guards.mission_dict("infante", law, "under", 50, 10.0,
                                      [(0.0, 5.0, 0.0, 1.0)], "thesis")
        ctl = parse_mission(d, file="<pt>").vehicles[0].build_controller()
        assert ctl.gains.variant is LawVariant.THESIS
    assert ControllerKind("auv-pt") and ControllerKind("auv-tt")


def test_fully_actuated_infante_pt_asks_no_more_sway_force_than_its_tunnel_gives():
    """A sweep start that tripped the guard (|tau_v| = 2459 N > 10 x 245.7 N, HOLD) before
    the robust PT bounded its sway force: INFANTE auv-pt fully actuated at 10 Hz, facing
    away from the line. Now it converges (final error 0.001 m)."""
    assert motion_limits(INFANTE).sway_force_max_n == 245.745
    [r] = sweep_guards.run_combo("infante", "auv-pt", "full", 10, 90.0,
                                 [(5.27, -4.46, -2.3, 0.81)])
    assert r.outcome == "converged", (r.reason, r.final_error_m)
    assert r.final_error_m < 0.05
