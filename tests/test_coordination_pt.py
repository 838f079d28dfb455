"""Coordinated path tracking (thesis sec. 6.2, 6.3.2): the unicycle cases of the thesis
with its initial conditions on the ideal channel, the centralized variants, and the AUV
case that sec. 6.2 says casts into the same strategy.

Measured on this machine (recorded for the report):
- 3 unicycles (6.50-6.51, chain graph, 6.48): the Fig. 6.15 disagreement
  sqrt(sum (tau_i - tau_j)^2) falls from 2.83 to below 0.01 by t = 9 s and stays at
  0.001-0.004 (20 Hz zero-order hold on the sinusoidal paths);
- 10 unicycles (6.52-6.53, sparse graph): tracking errors below 0.1 m from t = 180 s; with
  the shrinking circle (6.54) every vehicle ends at 2.989-3.011 m from the baseline point
  (0.299-0.301 of the radius) at t = 1000 s, tracking error below 2 mm;
- individual formation feedback (6.39) as printed keeps the initial disagreement of 2
  (1.99 after 60 s); with the vehicle's own gradient added it falls below 0.01 by 38 s.
"""
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from autopilot.coordination import (CoordMemory, DecentralizedPT, DecentralizedPTGains,
                                    Neighbour, OwnState, tau_weight)
from autopilot.guidance import approach_angle
from autopilot.models import UNICYCLE_CH6
from autopilot.paths import StraightLine
from autopilot.types import VehicleState
from autopilot.unicycle import TauLaw, UnicyclePT, UnicyclePTGains
from autopilot.formation import FormationPath, Offset, Wave
from autopilot.graph import Graph, Topology
from vehicle_sim.mission import parse_mission
from fleet.sim import run_mission

EX = Path(__file__).resolve().parent.parent / "examples"


def run_example(name: str, ideal: bool = True, edit=None):
    data = tomllib.loads((EX / name).read_text())
    if ideal:
        data.pop("channel", None)
    if edit is not None:
        edit(data)
    mission = parse_mission(data, name)
    return mission, run_mission(mission)


def series(res):
    return {k: np.asarray(v) for k, v in
            res.summary_extra["fleet"]["coordination"]["series"].items()}


def tracking_error(res):
    tel = res.telemetry
    return tel["t"], tel["id"], np.sqrt(tel["xe"] ** 2 + tel["ye"] ** 2 + tel["psie"] ** 2)


def test_three_unicycles_triangle_decentralized_6_48():
    mission, res = run_example("ch6_triangle_3_unicycles.toml")
    assert mission.coordination.graph.edges == ((1, 2), (2, 3))       # chain
    s = series(res)
    assert s["disagreement_norm"][0] == pytest.approx(math.sqrt(8.0))  # tau(0) = 0, 2, 0
    after = s["t"] >= 20.0
    assert np.max(s["disagreement_norm"][after]) < 0.01                # Fig. 6.15
    t, ids, e = tracking_error(res)
    assert np.max(e[t >= 20.0]) < 0.05                                 # Fig. 6.16(b)
    # Fig. 6.16(a): vehicle 1 on the straight path at tau0_dot = 1 m/s, vehicles 2, 3 on
    # the sinusoids with time-varying speeds (|p'| = sqrt(1 + 2.25 sin^2) up to 1.8 m/s)
    tel = res.telemetry
    late = tel["t"] >= 20.0
    u1 = tel["u"][late & (tel["id"] == 1)]
    u2 = tel["u"][late & (tel["id"] == 2)]
    assert np.ptp(u1) < 0.02 and np.mean(u1) == pytest.approx(1.0, abs=0.01)
    assert np.min(u2) == pytest.approx(1.0, abs=0.05) and np.max(u2) == pytest.approx(1.8, abs=0.05)


def triangle_with(law, **gains):
    def edit(d):
        d["formation"]["law"] = law
        d["formation"]["gains"] = {"omega0": 1.0, **gains}
        d["defaults"]["gains"]["tau_law"] = "static"
        if law != "decentralized-pt":
            d["graph"] = {"topology": "all"}
    return edit


def test_frp_and_individual_formation_feedback_6_33_6_39():
    _, frp = run_example("ch6_triangle_3_unicycles.toml", edit=triangle_with("frp-pt", k_f=0.5))
    s = series(frp)
    assert s["disagreement"][-1] < 0.01
    assert np.max(s["formation_error_max"][s["t"] >= 30.0]) < 0.05
    _, ind = run_example("ch6_triangle_3_unicycles.toml", edit=triangle_with("individual-pt"))
    s = series(ind)
    assert s["disagreement"][-1] < 0.01
    assert np.max(s["formation_error_max"][s["t"] >= 30.0]) < 0.05
    # (6.39) as printed: the same correction for every vehicle, tau_i - tau_j never changes
    _, lit = run_example("ch6_triangle_3_unicycles.toml",
                         edit=triangle_with("individual-pt", own_feedback=False))
    s = series(lit)
    assert np.max(np.abs(s["disagreement"] - 2.0)) < 0.02
    # the first-order (static) decentralized law converges as well
    _, st = run_example("ch6_triangle_3_unicycles.toml", edit=triangle_with("decentralized-pt"))
    assert series(st)["disagreement"][-1] < 0.01


def test_first_order_decentralized_pt_lyapunov_function_does_not_increase():
    """V = sum_i (xe^2 + ye^2 + (th_e - delta)^2/gamma)/2 + (k_c/2) T^T L T, closed loop
    with u = u_cmd, r = r_cmd (no limits), small steps."""
    g = UnicyclePTGains(u_min_m_s=-math.inf, u_max_m_s=math.inf, r_max_rad_s=math.inf)
    ctrl = UnicyclePT(UNICYCLE_CH6, g)
    law = DecentralizedPT(tau_weight(ctrl), DecentralizedPTGains(omega0=1.0, k_c=1.0))
    graph = Graph.from_topology(Topology.LINE, [1, 2, 3])
    L = graph.laplacian()
    paths = {1: StraightLine(),
             2: FormationPath(StraightLine(), Offset(3.0, 8.0, (), (Wave(3.0, 0.5),))),
             3: FormationPath(StraightLine(), Offset(3.0, -8.0, (), (Wave(3.0, 0.5, -math.pi / 2),)))}
    states = {1: [-5.0, 0.0, 0.0], 2: [-5.0, 5.0, 0.0], 3: [-5.0, -5.0, 0.0]}
    taus = {1: 0.0, 2: 2.0, 3: 0.0}
    mems = {}
    dt = 0.002
    V_prev = None
    worst = 0.0
    for k in range(4000):
        T = np.array([taus[i] for i in (1, 2, 3)])
        V = 0.5 * T @ L @ T
        cmds = {}
        for i in (1, 2, 3):
            nb = {j: Neighbour(taus[j]) for j in graph.neighbours(i)}
            cout, _ = law.step(k * dt, dt, OwnState(taus[i]), nb, paths[i], CoordMemory())
            x, y, psi = states[i]
            st = VehicleState(x, y, psi, 0.0)
            if i not in mems:
                mems[i] = ctrl.init_memory(st, paths[i], cout.ref, taus[i])
            mem = type(mems[i])(tau=taus[i])
            out, new = ctrl.step(st, paths[i], cout.ref, mem, dt)
            delta, _ = approach_angle(out.ye, 0.0, 1.0, g.theta_a, g.k_delta)
            V += 0.5 * (out.xe ** 2 + out.ye ** 2 + (out.psie - delta) ** 2 / g.gamma)
            cmds[i] = (out.u_cmd, out.r_cmd, new.tau)
        if V_prev is not None:
            worst = max(worst, V - V_prev)
        V_prev = V
        for i in (1, 2, 3):
            u, r, tau_new = cmds[i]
            x, y, psi = states[i]
            states[i] = [x + dt * u * math.cos(psi), y + dt * u * math.sin(psi), psi + dt * r]
            taus[i] = tau_new
    assert V_prev < 0.05                  # converged (from about 60 at the start)
    assert worst < 2e-4, worst            # non-increasing up to the O(dt^2) Euler error


@pytest.mark.slow
def test_ten_unicycles_circle_then_shrinking_6_52_6_54():
    mission, res = run_example("ch6_circle_10_unicycles.toml")
    assert len(mission.coordination.graph.edges) == 9
    t, ids, e = tracking_error(res)
    tel = res.telemetry
    pos = np.hypot(tel["xe"], tel["ye"])
    assert np.max(pos[t >= 200.0]) < 0.1                        # metres, through the shrink
    steady = (t >= 200.0) & (t < 600.0)
    assert np.max(e[steady]) < 0.1                              # Fig. 6.17(b)'s composite
    # the shrink starts at 600 s and stops at 1000 s at a finite rate (6.54 is linear):
    # each time the paths turn by up to 0.12-0.17 rad at once (measured); in between the
    # heading errors have decayed again
    assert np.max(e[(t >= 650.0) & (t < 1000.0)]) < 0.01
    base = mission.path
    for t_at, frac in ((600.0, 1.0), (800.0, 0.65), (1000.0, 0.3)):
        sel = np.isclose(tel["t"], t_at)
        tau = float(np.mean(tel["path_param"][sel]))
        bx, by = (float(v) for v in base.position(tau))
        radii = np.hypot(tel["x"][sel] - bx, tel["y"][sel] - by)
        assert np.all(np.abs(radii / 10.0 - frac) < 0.003), (t_at, radii)
    assert series(res)["disagreement"][-1] < 0.01


def test_auv_path_tracking_coordination_decentralized_and_frp():
    _, dec = run_example("ch6_auv_pt_decentralized.toml")
    s = series(dec)
    assert s["disagreement"][-1] < 0.01 and s["formation_error_max"][-1] < 0.01
    assert np.max(s["formation_error_max"][s["t"] >= 30.0]) < 0.1
    assert np.all(np.isfinite(dec.telemetry["tau_u"]))

    def frp(d):
        d["formation"]["law"] = "frp-pt"
        d["formation"]["gains"] = {"omega0": 1.0, "k_f": 0.2}
        d["graph"] = {"topology": "all"}
    _, c = run_example("ch6_auv_pt_decentralized.toml", edit=frp)
    s = series(c)
    assert s["disagreement"][-1] < 0.01
    assert np.max(s["formation_error_max"][s["t"] >= 60.0]) < 0.1


def test_rotating_formation_6_21_6_22_is_tracked():
    """A triangle about the straight baseline rotated by (6.22) from 0 to pi/2 between
    t = 20 s and 40 s: the vehicles follow the moving slots and end rotated."""
    def edit(d):
        for v in d["vehicle"]:
            v.pop("formation_offset", None)
            v["tau0"] = 0.0
        d["formation"].update({"pattern": "triangle", "spacing_m": 7.0, "l0_m": 5.0,
                               "rotation_rad": [[0.0, 0.0], [20.0, 0.0],
                                                [40.0, math.pi / 2]]})
        d["defaults"]["gains"]["u_max_m_s"] = 2.5
    m, res = run_example("ch6_triangle_3_unicycles.toml", edit=edit)
    s = series(res)
    assert np.max(s["formation_error_max"][(s["t"] >= 15.0) & (s["t"] < 20.0)]) < 0.05
    assert np.max(s["formation_error_max"][s["t"] >= 50.0]) < 0.05
    tel = res.telemetry
    end = tel["t"] == tel["t"].max()
    x1, y1 = tel["x"][end & (tel["id"] == 1)][0], tel["y"][end & (tel["id"] == 1)][0]
    x2, y2 = tel["x"][end & (tel["id"] == 2)][0], tel["y"][end & (tel["id"] == 2)][0]
    # l2 = [-5, 7] rotated by R(pi/2) of (6.22) = [[0, 1], [-1, 0]]: [7, 5] (baseline along x)
    assert (x2 - x1, y2 - y1) == pytest.approx((7.0, 5.0), abs=0.05)
