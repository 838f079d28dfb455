"""Issue 10, Deliver item 5 for path tracking: the robust AUV PT takes the on-board current
estimate (autopilot/current.py) as the path following does (docs/robust-laws.md section
5.2): the along-path current in the speed law, the cross current in ``ye_dot`` and the crab
angle on the LOS. Under a constant (0.2, 0.1) m/s current, known only to the plant, the path
error goes to zero with the estimate and does not without it."""
from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest

from fleet.sim import run_mission
from vehicle_sim.mission import parse_mission

from _support import EXAMPLES

_BASE = tomllib.loads((EXAMPLES / "auv_pt_case2.toml").read_text())


def _late_path_error(model: str, observer: bool, path: dict) -> float:
    d = copy.deepcopy(_BASE)
    d["mission"]["duration_s"] = 120.0
    d["world"]["current_m_s"] = [0.2, 0.1]
    d["path"] = path
    d["defaults"].update(model=model, current_observer=observer)
    d["vehicle"] = [dict(d["vehicle"][1], start={"x": 0.0, "y": 5.0, "psi": 0.0, "u": 1.0})]
    tel = run_mission(parse_mission(d, file="<pt-current>")).telemetry
    late = tel["t"] > tel["t"][-1] - 10.0
    return float(np.max(np.abs(tel["ye"][late])))


LINE = {"type": "line", "start_m": [0.0, 0.0], "heading_rad": 0.0}


@pytest.mark.parametrize("model", ["infante", "sirene"])
def test_pt_path_error_vanishes_under_a_current_with_the_onboard_estimate(model):
    """Line, lambda 0.5, 50 Hz, thrusters on (0.2 s lag): measured |ye| over the last 10 s
    INFANTE 1.5e-4 m with the estimate, 1.52 m without; SIRENE 4.5e-5 / 1.40 m. On the
    sinusoid of case 2 (the crab angle turning all along) 0.062 m (INFANTE) and 0.087 m
    (SIRENE) against 0.49 and 0.50 m without."""
    with_est = _late_path_error(model, True, LINE)
    without = _late_path_error(model, False, LINE)
    assert with_est < 0.01, with_est
    assert without > 0.1, without
