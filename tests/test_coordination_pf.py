"""Coordinated path following of INFANTE AUVs (thesis sec. 6.3.1): the thesis's cases with
its initial conditions, on the ideal channel (a record every control period, no loss),
asserting the figures. The missions are the examples (examples/ch6_*.toml) with the
channel made ideal; everything else (gains, ICs, graph) is the example's.

Measured on this machine (20 Hz autopilot, 0.05 s physics), recorded for the report:
- circles: normalized disagreement < 0.01 from t = 400 s, 1.7e-3 at 500 s; speeds along
  the path 1.000, 2.000, 3.000, 4.000 m/s (surge 0.833, 1.787, 2.764, 3.749 m/s: this
  reduced INFANTE model side-slips by -0.587 .. -0.356 rad on these circles);
- pipeline: formation error below 0.1 m from t = 111.5 s (decentralized) and 151 s
  (leader-follower); during the triangle -> in-line -> triangle changes it stays below
  0.06 m.
"""
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from vehicle_sim.mission import parse_mission
from fleet.sim import run_mission

EX = Path(__file__).resolve().parent.parent / "examples"


def run_example(name: str, ideal: bool = True, **overrides):
    data = tomllib.loads((EX / name).read_text())
    if ideal:
        data.pop("channel", None)           # every control period, no loss, no delay
    for key, value in overrides.items():
        sect, k = key.split(".")
        data.setdefault(sect, {})[k] = value
    mission = parse_mission(data, name)
    return mission, run_mission(mission)


def series(res):
    s = res.summary_extra["fleet"]["coordination"]["series"]
    return {k: np.asarray(v) for k, v in s.items()}


def per_vehicle(res, vid, col):
    tel = res.telemetry
    sel = tel["id"] == vid
    return tel["t"][sel], tel[col][sel]


@pytest.mark.slow
def test_four_infante_on_circles_decentralized_6_15():
    mission, res = run_example("ch6_circles_decentralized_pf.toml")
    s = series(res)
    # normalized along-path disagreement (tau is the angle: s_hat = s/R) below 0.01 by the end
    assert s["disagreement"][-1] < 0.01
    after = s["t"] >= 450.0
    assert np.max(s["disagreement"][after]) < 0.01
    # it was large in the transient (the vehicles turn onto their circles differently)
    assert np.max(s["disagreement"]) > 1.0
    tel = res.telemetry
    for vid, want in ((1, 1.0), (2, 2.0), (3, 3.0), (4, 4.0)):
        sel = tel["id"] == vid
        vt = math.hypot(tel["u"][sel][-1], tel["v"][sel][-1])
        assert abs(vt - want) / want < 0.02, (vid, vt)            # speeds within 2 %
        # every vehicle on its circle
        assert math.hypot(tel["xe"][sel][-1], tel["ye"][sel][-1]) < 0.01
        r = math.hypot(tel["x"][sel][-1] + 5.0, tel["y"][sel][-1])
        assert r == pytest.approx(5.0 * vid, abs=0.01)
    # the speeds' normalized disagreement (u_hat = vt/R) vanishes too
    vts = [math.hypot(tel["u"][tel["id"] == v][-1], tel["v"][tel["id"] == v][-1]) / (5.0 * v)
           for v in (1, 2, 3, 4)]
    assert max(vts) - min(vts) < 0.002


def formation_times(res, tol):
    c = res.summary_extra["fleet"]["coordination"]
    return c[f"time_formation_error_below_{tol}_m_s"]


@pytest.mark.slow
def test_pipeline_leader_follower_vs_decentralized_and_pattern_changes():
    _, lf = run_example("ch6_pipeline_leader_follower.toml")
    _, dec = run_example("ch6_pipeline_decentralized.toml")
    s_lf, s_dec = series(lf), series(dec)
    # both converge: formation error below 0.1 m after the transient
    assert np.max(s_lf["formation_error_max"][s_lf["t"] >= 170.0]) < 0.1
    assert np.max(s_dec["formation_error_max"][(s_dec["t"] >= 170.0)]) < 0.1
    # decentralized is faster than leader-follower (sec. 6.3.1.2)
    t_lf, t_dec = formation_times(lf, 0.1), formation_times(dec, 0.1)
    assert t_dec is not None and t_lf is not None and t_dec < t_lf - 20.0, (t_dec, t_lf)
    assert formation_times(dec, 0.5) < formation_times(lf, 0.5)
    # the leader holds u_d = 1 m/s; followers end at the speed of their paths
    t, u = per_vehicle(lf, 1, "u")
    assert u[-1] == pytest.approx(1.0, abs=0.01)
    # triangle -> in-line -> triangle completes: the wingmen's along-track position
    # relative to the front vehicle follows the pattern (0 m in-line, 5 m behind in the
    # triangle), measured in the baseline's frame at the front vehicle's target
    tel = dec.telemetry
    base = parse_mission(tomllib.loads((EX / "ch6_pipeline_decentralized.toml").read_text()),
                         "x").path

    def along_gap(t_at, wing):
        sel0 = (tel["id"] == 1) & np.isclose(tel["t"], t_at)
        selw = (tel["id"] == wing) & np.isclose(tel["t"], t_at)
        tau = float(tel["path_param"][sel0][0])
        p = base.point(tau)
        d = np.array([tel["x"][sel0][0] - tel["x"][selw][0], tel["y"][sel0][0] - tel["y"][selw][0]])
        return float(d @ np.array([math.cos(float(p.psi)), math.sin(float(p.psi))]))
    for t_at, want in ((240.0, 5.0), (390.0, 0.0), (545.0, 5.0)):
        for wing in (2, 3):
            assert along_gap(t_at, wing) == pytest.approx(want, abs=0.25), (t_at, wing)
    during = (s_dec["t"] >= 250.0)
    assert np.max(s_dec["formation_error_max"][during]) < 0.1
    assert s_dec["disagreement"][-1] < 0.01
