"""Issue 10, items 4 and 5 and the pipeline acceptance: the full INFANTE model as a plant
option, ocean current rejected on board, thruster lag compensated.

Measured on this machine (recorded for the report, docs/robust-laws-current.md):
- one INFANTE on a line, 50 Hz, current (0.2, 0.1) m/s: without the observer |ye| = 0.96 m
  and |xe| = 0.40 m after 150 s; with it both < 1e-5 m; on a R = 20 m circle 1.89 m
  without, 0.0062 m with (the crab angle's second derivative is left out of r_d_dot); these
  are the thesis variant's; the robust default: line < 1e-4 m, circle 0.148 m (3.50 m
  without the observer), the yaw chain's lag on the crab angle's rate;
- the same on a line with thrusters lagging 0.2 s: not compensated, the yaw loop
  oscillates (|r| up to 4.6 rad/s, |ye| 13.9 m); compensated, |ye| < 1e-5 m;
- the lossy pipeline (examples/ch6_pipeline_current_thrusters.toml): formation error after
  t = 170 s at most 0.130 m, against 0.080 m without thrusters and current, with the literal
  law (11.6 m with uncompensated thrusters, 0.79 m with the current and no observer); with
  the robust law and the sway reference model (the example since issue 10's session 5):
  0.131 against 0.075 m;
- the circles on the full model (examples/ch6_circles_full_model.toml): speeds along the
  paths 0.999, 2.000, 3.001, 4.002 m/s, radii within 0.008 m, disagreement 0.017.
"""
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from autopilot.allocation import allocate, default_table
from autopilot.current import CurrentObserverGains, crab_angle, observe
from autopilot.disturbance import DisturbanceObserverGains, applied
from autopilot.disturbance import observe as observe_disturbance
from autopilot.models import INFANTE, INFANTE_FULL, preset
from autopilot.thrust_lag import ThrustLag, compensate
from fleet.sim import run_mission
from vehicle_sim.mission import MissionError, parse_mission
from vehicle_sim.thrusters import ThrusterBank
from vehicle_sim.world import ForceCommand, SimVehicle

EX = Path(__file__).resolve().parent.parent / "examples"


def single(path, start, *, current=(0.2, 0.1), observer=True, duration_s=200.0,
           lag_s=None, onboard_lag_s=None, plant_model=None, variant=None):
    d = {"mission": {"name": "single", "duration_s": duration_s},
         "sim": {"physics_dt_s": 0.02, "control_rate_hz": 50, "log_rate_hz": 2},
         "world": {"current_m_s": list(current)},
         "path": path,
         "defaults": {"model": "infante", "controller": "auv-pf",
                      "gains": {"k0": 0.1, "k1": 0.5, "k2": 0.1, "k3": 0.1, "k4": 0.1},
                      "reference": {"speed_m_s": 1.0}},
         "vehicle": [{"id": 1, "start": start}]}
    if observer:
        d["defaults"]["current_observer"] = True
    if variant:
        d["defaults"]["gains"]["variant"] = variant
    if plant_model:
        d["defaults"]["plant_model"] = plant_model
    if lag_s is not None:
        d["world"]["thrusters"] = {"enabled": True, "time_constant_s": lag_s}
        if onboard_lag_s is not None:
            d["world"]["thrusters"]["onboard_time_constant_s"] = onboard_lag_s
    return parse_mission(d, "single.toml")


LINE = {"type": "line"}
LINE_START = {"x": 0.0, "y": 5.0, "psi": 0.0, "u": 1.0}
CIRCLE = {"type": "circle", "center_m": [0.0, 20.0], "radius_m": 20.0}
CIRCLE_START = {"x": 0.0, "y": 0.0, "psi": 1.0, "u": 1.0}


def late_max(res, col, t0=150.0):
    tel = res.telemetry
    return float(np.max(np.abs(tel[col][tel["t"] >= t0])))


# --- item 4: the full model as a plant option ------------------------------------------

def test_full_model_adds_exactly_the_four_couplings():
    u, v, r, tu, tv, tr = 1.5, -0.4, 0.15, 300.0, 20.0, -100.0
    red = INFANTE.nu_dot(u, v, r, tu, tv, tr)
    full = INFANTE_FULL.nu_dot(u, v, r, tu, tv, tr)
    # the full model is the reduced one with X_vv v^2, Y_r u r, N_v u v + N_|v|v |v| v added
    want = INFANTE.nu_dot(u, v, r, tu - 128.4 * v * v, tv + 435.0 * u * r,
                          tr - 686.0 * u * v + 443.0 * abs(v) * v)
    assert full == pytest.approx(want, rel=1e-12)
    assert abs(full[0] - red[0]) > 1e-3 and abs(full[2] - red[2]) > 1e-3
    assert INFANTE_FULL.scalar_nu_dot()(u, v, r, tu, tv, tr) == pytest.approx(full, rel=1e-12)
    assert INFANTE_FULL.is_full and not INFANTE.is_full
    assert preset("infante-full") is INFANTE_FULL
    # the design quantities the laws use are the same
    assert (INFANTE_FULL.m_u, INFANTE_FULL.m_v, INFANTE_FULL.m_r) == \
        (INFANTE.m_u, INFANTE.m_v, INFANTE.m_r)


def test_plant_model_key_is_validated_and_keeps_the_design_model():
    m = single(LINE, LINE_START, plant_model="infante-full")
    spec = m.vehicles[0]
    assert spec.model == INFANTE and spec.plant_model == INFANTE_FULL
    assert spec.plant_model_name == "infante-full"
    assert single(LINE, LINE_START).vehicles[0].plant_model == INFANTE
    with pytest.raises(MissionError, match=r"plant_model.*'unicycle-ch4' is a unicycle.*"
                                           r"controller's model 'infante' is a auv"):
        single(LINE, LINE_START, plant_model="unicycle-ch4")
    with pytest.raises(MissionError, match=r"plant_model.*infante-ful"):
        single(LINE, LINE_START, plant_model="infante-ful")


def test_observer_keys_are_validated():
    d = tomllib.loads((EX / "ch6_pipeline_current_thrusters.toml").read_text())
    d["defaults"]["current_observer"] = {"bandwidth_rad_s": 0.3, "dampng": 1.0}
    with pytest.raises(MissionError, match="dampng"):
        parse_mission(d, "x.toml")
    d["defaults"]["current_observer"] = {"bandwidth_rad_s": -1.0}
    with pytest.raises(MissionError, match="bandwidth_rad_s"):
        parse_mission(d, "x.toml")
    d["defaults"]["current_observer"] = {"bandwidth_rad_s": 0.3}
    spec = parse_mission(d, "x.toml").vehicles[0]
    assert spec.current_observer == CurrentObserverGains(bandwidth_rad_s=0.3)
    assert spec.disturbance_observer is None


# --- item 5: the current, estimated on board -------------------------------------------

def test_current_observer_converges_from_kinematics_alone():
    """A vehicle turning at 0.2 rad/s in a (0.3, -0.2) m/s current, measured at 50 Hz:
    the estimate is within 1e-4 m/s after 60 s (the error decays at omega = 0.2 rad/s)."""
    g = CurrentObserverGains()
    w = SimVehicle(INFANTE, (0.0, 0.0, 0.0, 1.0, -0.1, 0.2), current_m_s=(0.3, -0.2))
    mem, dt = None, 0.02
    for k in range(int(60.0 / dt)):
        m = w.measure()
        mem = observe(g, mem, m.x, m.y, m.psi, m.u, m.v, dt)
        # hold the turn: the model's own steady force
        w.step(_steady_force(m), dt)
        if k == int(10.0 / dt):
            early = math.hypot(mem.c_n - 0.3, mem.c_e + 0.2)
    assert early > 0.05
    assert math.hypot(mem.c_n - 0.3, mem.c_e + 0.2) < 1e-4


def _steady_force(m):
    return ForceCommand(float(INFANTE.d_u(m.u)) * m.u - INFANTE.m_v * m.v * m.r, 0.0,
                        float(INFANTE.d_r(m.r)) * m.r - INFANTE.m_uv * m.u * m.v)


def test_crab_angle_points_the_ground_velocity_along_the_los():
    vt, vc_t, vc_n, psi_los = 1.2, 0.15, -0.3, 0.4
    d, _ = crab_angle(vc_t, vc_n, psi_los, 0.0, 0.0, vt, 0.0)
    gx, gy = vt * math.cos(psi_los + d) + vc_t, vt * math.sin(psi_los + d) + vc_n
    assert math.atan2(gy, gx) == pytest.approx(psi_los, abs=1e-12)
    # delta_dot against a finite difference of the rotating current
    h = 1e-6
    w_f, w_l, vtd = 0.05, 0.1, 0.2
    _, dd = crab_angle(vc_t, vc_n, psi_los, w_l, w_f, vt, vtd)
    th = w_f * h                    # the path frame turns; psi_los moves on its own
    ct, cn = vc_t * math.cos(th) + vc_n * math.sin(th), -vc_t * math.sin(th) + vc_n * math.cos(th)
    d1, _ = crab_angle(ct, cn, psi_los + w_l * h, 0.0, 0.0, vt + vtd * h, 0.0)
    assert (d1 - d) / h == pytest.approx(dd, rel=1e-4)


def test_path_error_vanishes_under_a_constant_current_single_vehicle():
    """The default (robust) law, |ye|, |xe| after 150 s: line < 1e-3 m (0.96 and 0.40 m
    without the observer); R = 20 m circle |ye| < 0.2 m (measured 0.148 m; 3.50 m without
    the observer): the robust yaw chain lags the course rate that the crab angle asks to
    change all around the circle (docs/robust-laws-current.md, "The robust law")."""
    off = run_mission(single(LINE, LINE_START, observer=False))
    on = run_mission(single(LINE, LINE_START))
    assert late_max(off, "ye") > 0.5 and late_max(off, "xe") > 0.3
    assert late_max(on, "ye") < 1e-3 and late_max(on, "xe") < 1e-3
    off = run_mission(single(CIRCLE, CIRCLE_START, observer=False))
    on = run_mission(single(CIRCLE, CIRCLE_START))
    assert late_max(off, "ye") > 3.0                       # measured 3.50
    assert late_max(on, "ye") < 0.2 and late_max(on, "xe") < 0.03   # 0.148, 0.016


def test_path_error_vanishes_under_a_constant_current_thesis_law_on_a_circle():
    """The thesis's literal law (variant = "thesis") with the same hook: R = 20 m circle
    |ye|, |xe| < 0.01 m after 150 s (measured 0.0062 m; 1.89 m without the observer)."""
    off = run_mission(single(CIRCLE, CIRCLE_START, observer=False, variant="thesis"))
    on = run_mission(single(CIRCLE, CIRCLE_START, variant="thesis"))
    assert late_max(off, "ye") > 1.0
    assert late_max(on, "ye") < 0.01 and late_max(on, "xe") < 0.01


# --- thruster lag ------------------------------------------------------------------------

def test_lag_compensation_reaches_the_allocation_within_one_period():
    table = default_table(INFANTE)
    bank = ThrusterBank(table, 0.2)
    lag = ThrustLag.uniform(table, 0.2)
    w = SimVehicle(INFANTE, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0), thrusters=bank, physics_dt_s=0.01)
    a = allocate(table, 400.0, 0.0, 900.0, 1.0)
    cmd, est = compensate(table, lag, None, a, 0.02)
    w.step(cmd, 0.02)
    assert w.thrust_n == pytest.approx(a.thrust_n, rel=1e-6)     # dead-beat, unsaturated
    assert est == pytest.approx(w.thrust_n, rel=1e-6)
    assert cmd.tau_achieved == a.tau_achieved                      # the law sees its force
    # a big step: the lead is scaled into the limits, never below the plain command
    big = allocate(table, 3000.0, 0.0, 12000.0, 1.0)
    cmd, _ = compensate(table, lag, est, big, 0.02)
    lo, hi = zip(*table.bounds_n)
    assert all(l - 1e-9 <= c <= h + 1e-9 for c, l, h in zip(cmd.thrust_n, lo, hi))
    assert any(abs(c - b) > 1.0 for c, b in zip(cmd.thrust_n, big.thrust_n))


def test_uncompensated_lag_destabilizes_the_yaw_loop_and_compensation_fixes_it():
    """The thesis's literal law (variant = "thesis"): its yaw loop with Table 5.3's gains
    has a damping ratio of 0.064, less than a 0.2 s lag leaves (docs/robust-laws-current.md
    section 1). The robust default does not need the lead: see the next test."""
    off = run_mission(single(LINE, LINE_START, current=(0.0, 0.0), observer=False,
                             lag_s=0.2, onboard_lag_s=0.0, variant="thesis"))
    on = run_mission(single(LINE, LINE_START, current=(0.0, 0.0), observer=False, lag_s=0.2,
                            variant="thesis"))
    # uncompensated, the yaw loop goes unstable: the yaw moment leaves the envelope
    # and the command guard (autopilot/guard.py) puts the vehicle in HOLD
    events = off.summary_extra["guard_events"]
    assert [e["type"] for e in events] == ["guard_trip"] and "|tau_r|" in events[0]["text"]
    assert off.telemetry["mode"][-1] == "HOLD"
    assert late_max(on, "ye") < 1e-3 and late_max(on, "r") < 1e-3
    assert on.summary_extra["guard_events"] == []


def test_the_robust_law_holds_a_0_2_s_lag_without_the_lead():
    """The default (robust) law, thrusters lagging 0.2 s, lead off (onboard 0 s) or on:
    no trip, |ye| < 1e-3 m and |r| < 1e-5 rad/s after 150 s (measured 1.1e-4 m both;
    peak |r| 0.28 rad/s without the lead, 0.25 with it)."""
    for onboard in (0.0, None):
        res = run_mission(single(LINE, LINE_START, current=(0.0, 0.0), observer=False,
                                 lag_s=0.2, onboard_lag_s=onboard))
        assert res.summary_extra["guard_events"] == []
        assert late_max(res, "ye") < 1e-3 and late_max(res, "r") < 1e-5
        assert float(np.max(np.abs(res.telemetry["r"]))) < 0.3


# --- the disturbance observer --------------------------------------------------------------

def test_disturbance_observer_estimates_the_full_model_couplings():
    """Steady R = 20 m turn at vt = 4 m/s of the full model, held by its own force: the
    design model misses X_vv v^2 in surge and N_v u v + N_|v|v |v| v in yaw."""
    u, v, r = 3.800, -1.250, 0.2
    g = DisturbanceObserverGains()
    mem = None
    for _ in range(1000):          # 20 s at 50 Hz; the state is constant
        mem = observe_disturbance(g, INFANTE, mem, u, v, r, 0.02)
        udot, _, rdot = INFANTE_FULL.nu_dot(u, v, r, 0.0, 0.0, 0.0)
        # the force that holds the turn of the full model
        mem = applied(mem, -udot * INFANTE.m_u, -rdot * INFANTE.m_r)
    assert mem.d_u == pytest.approx(-128.4 * v * v, rel=1e-3)
    assert mem.d_r == pytest.approx(-686.0 * u * v + 443.0 * abs(v) * v, rel=1e-3)


# --- the acceptance figures ------------------------------------------------------------------

def coordination_series(res):
    s = res.summary_extra["fleet"]["coordination"]["series"]
    return {k: np.asarray(v) for k, v in s.items()}


@pytest.mark.slow
def test_pipeline_with_thrusters_and_current_within_0_1_m_of_the_ideal_figure():
    data = tomllib.loads((EX / "ch6_pipeline_current_thrusters.toml").read_text())
    # the robust law with the sway reference model (docs/robust-laws.md section 5.3; the
    # literal law: 0.130 against 0.080 m; the robust one with the steady-turn yaw channel:
    # 0.132 against 0.084 m, but |ye| 2.9e-3 m after 240 s)
    assert data["defaults"]["gains"]["variant"] == "robust"
    assert data["defaults"]["gains"]["sway_reference"] is True
    res = run_mission(parse_mission(data, "ch6_pipeline_current_thrusters.toml"))
    data["world"] = {}                                  # no current, no thrusters
    ideal = run_mission(parse_mission(data, "ideal.toml"))
    fe, fe0 = (float(np.max(s["formation_error_max"][s["t"] >= 170.0]))
               for s in (coordination_series(res), coordination_series(ideal)))
    assert fe0 < 0.1                                    # measured 0.075
    assert fe < fe0 + 0.1                               # measured 0.131
    # the path errors vanish (they do not without the observer: 0.6 m)
    assert late_max(res, "ye", 240.0) < 1e-3 and late_max(res, "xe", 240.0) < 1e-3


@pytest.mark.slow
def test_circles_on_the_full_model_reach_speeds_and_synchronization():
    data = tomllib.loads((EX / "ch6_circles_full_model.toml").read_text())
    m = parse_mission(data, "ch6_circles_full_model.toml")
    assert all(v.plant_model == INFANTE_FULL and v.model == INFANTE for v in m.vehicles)
    res = run_mission(m)
    s = coordination_series(res)
    assert s["disagreement"][-1] < 0.03                 # measured 0.017 (rad, s/R)
    tel = res.telemetry
    for vid in (1, 2, 3, 4):
        sel = tel["id"] == vid
        vt = math.hypot(tel["u"][sel][-1], tel["v"][sel][-1])
        assert vt == pytest.approx(float(vid), rel=0.01), (vid, vt)
        assert math.hypot(tel["x"][sel][-1] + 5.0, tel["y"][sel][-1]) == \
            pytest.approx(5.0 * vid, abs=0.02)
