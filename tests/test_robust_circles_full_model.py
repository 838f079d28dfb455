"""The robust path following on INFANTE's full model: the four circles of
examples/ch6_circles_full_model.toml with ``variant = "robust"`` (docs/robust-laws.md
section 4.1).

Before the fix (k_r = 1, no sway-force estimate) the mission ended with a normalized
disagreement of 99.3, a formation error of 30.8 m and the R = 20 m vehicle 6.6 m off its
circle. Two causes, each measured alone: the full model's yaw moment N_v u v + N_|v|v |v| v
closes a loop yaw -> sway -> yaw around the robust yaw channel that k_r = 1 does not
dominate at 4 m/s (the R = 20 m vehicle is lost, with or without the sway estimate); its
sway coupling Y_r u r makes the course miss its command by a constant ratio (steady path
offsets 0.97 / 0.61 / 0.05 / 0.52 m with k_r = 5 and no sway estimate, disagreement 5.2).
Measured after it (500 s, 50 Hz): disagreement 8.7e-4, speeds 0.9999 / 1.9999 / 2.9999 /
3.9998 m/s, path errors <= 3e-4 m over the last 50 s (the literal law: 0.017 and radii
within 0.008 m).
"""
import math
import tomllib

import numpy as np
import pytest

from autopilot.allocation import _steady_sway
from autopilot.disturbance import DisturbanceObserverGains, applied
from autopilot.disturbance import observe as observe_disturbance
from autopilot.models import INFANTE, INFANTE_FULL
from autopilot.yaw_chain import yaw_moment
from fleet.sim import run_mission
from vehicle_sim.mission import parse_mission

from _support import EXAMPLES


def _full_steady_sway(u, r):
    """Sway of the full model's steady turn: m_u u r - Y_r u r + d_v(v) v = 0."""
    mdl = INFANTE
    return _steady_sway(mdl, u, r * (mdl.m_u - INFANTE_FULL.Y_r) / mdl.m_u)


def test_observer_estimates_the_full_models_sway_coupling():
    """Steady R = 20 m turn of the full model at 4 m/s held by its own force: the design
    model misses Y_r u r in sway (the literal laws never needed it)."""
    u, r = 3.8, 0.2
    v = _full_steady_sway(u, r)
    g = DisturbanceObserverGains()
    mem = None
    for _ in range(1000):          # 20 s at 50 Hz; the state is constant
        mem = observe_disturbance(g, INFANTE, mem, u, v, r, 0.02)
        udot, vdot, rdot = INFANTE_FULL.nu_dot(u, v, r, 0.0, 0.0, 0.0)
        mem = applied(mem, -udot * INFANTE.m_u, -rdot * INFANTE.m_r, -vdot * INFANTE.m_v)
    assert abs(vdot) < 1e-9                                 # it is the full model's turn
    assert mem.d_v == pytest.approx(435.0 * u * r, rel=1e-3)
    assert mem.d_u == pytest.approx(-128.4 * v * v, rel=1e-3)   # unchanged by the sway DOF


def test_yaw_chain_with_the_sway_estimate_holds_the_full_models_turn_exactly():
    """With the estimate, the steady turn's sway is the full model's, and the yaw rate that
    holds it is the commanded course rate: omega = r = w."""
    u, w = 4.0, 0.2
    v_true = _full_steady_sway(u, w)
    d_s = INFANTE_FULL.Y_r * u * w
    d_v = -INFANTE.Y_v - INFANTE.Y_vv * abs(v_true)
    filt = (w, 0.0, v_true, 0.0)
    _, r_d, v_d = yaw_moment(INFANTE, 1.0, 1.0, w, 0.0, u, v_true, w, u, d_v, 0.0, filt,
                             0.5, 5.0, d_s, d_s)
    assert v_d == pytest.approx(v_true, rel=1e-9)
    assert r_d == pytest.approx(w, rel=1e-9)
    # without it the chain asks the design model's sway (0.16 m/s less) and, at the full
    # model's sway, a yaw rate of (1 - Y_r/m_u) w, which does not hold that sway
    _, r_0, v_0 = yaw_moment(INFANTE, 1.0, 1.0, w, 0.0, u, v_true, w, u, d_v, 0.0, filt,
                             0.5, 5.0)
    assert abs(v_0 - v_true) > 0.15
    assert r_0 / w == pytest.approx(1.0 - 435.0 / 2376.5, rel=1e-9)


@pytest.mark.slow
def test_robust_pf_converges_on_the_circles_of_the_full_model():
    data = tomllib.loads((EXAMPLES / "ch6_circles_full_model.toml").read_text())
    assert data["defaults"]["gains"]["variant"] == "thesis"   # the example's own figures
    data["defaults"]["gains"]["variant"] = "robust"
    res = run_mission(parse_mission(data, "ch6_circles_full_model.toml"))
    c = res.summary_extra["fleet"]["coordination"]
    dis = np.asarray(c["series"]["disagreement"])
    assert dis[-1] < 0.01                               # measured 8.7e-4 (before: 99.3)
    assert c["final_formation_error_m"] < 0.02          # measured 0.005 m (before: 30.8 m)
    tel = res.telemetry
    for vid in (1, 2, 3, 4):
        sel = tel["id"] == vid
        t = tel["t"][sel]
        vt = math.hypot(tel["u"][sel][-1], tel["v"][sel][-1])
        assert vt == pytest.approx(float(vid), rel=1e-3), (vid, vt)   # 0.9999 .. 3.9998
        late = t >= t[-1] - 50.0
        e = np.hypot(tel["xe"][sel][late], tel["ye"][sel][late])
        assert np.max(e) < 0.01, (vid, np.max(e))        # measured <= 3e-4 m
        assert math.hypot(tel["x"][sel][-1] + 5.0, tel["y"][sel][-1]) == \
            pytest.approx(5.0 * vid, abs=0.01)
        # the full model's own steady side-slips (-0.520 .. -0.318 rad), within the limits
        assert tel["beta"][sel][-1] == pytest.approx(
            math.atan2(_full_steady_sway(tel["u"][sel][-1], vt / (5.0 * vid)),
                       tel["u"][sel][-1]), abs=2e-3)
    assert res.summary_extra["guard_events"] == []
