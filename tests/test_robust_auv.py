"""The robust AUV laws (docs/robust-laws.md) against the findings of issue 10.

Findings reproduced first (the literal thesis law, ``variant = "thesis"``): case 1 at
50 Hz diverges within 0.5 s; PT case 2 underactuated on SIRENE is NaN within 0.05 s.
Then the robust law (the default): case 1 at 50 Hz with the thrusters on (saturation and
a 0.2 s lag) converges, without saturating, within its yaw-rate limit; the mission
validator refuses turns the vehicle cannot make, with the numbers; the smooth transition
has no step inside the band larger than twice the largest outside it.
"""
from __future__ import annotations

import copy
import math
import tomllib

import numpy as np
import pytest

from autopilot.auv_pf import AUVPathFollowing, AUVPFGains, YawRateLaw
from autopilot.auv_pt import AUVPathTracking, AUVPTGains
from autopilot.law_variant import LawVariant, design_limits
from autopilot.models import INFANTE, SIRENE
from autopilot.paths import PolynomialPath, S_PATH_TABLE_5_2, Sinusoid
from autopilot.transition import Actuation, Blend
from autopilot.types import Reference, VehicleState
from fleet.sim import run_mission
from vehicle_sim.mission import MissionError, parse_mission
from vehicle_sim.plant import derivatives, rk4_step

from _support import EXAMPLES

CASE1_X0 = (60.0, -20.0, math.pi / 2, 0.1, 0.0, 0.0)
CASE2_X0 = (-10.0, 10.0, math.pi / 2, 1.0, 0.0, 0.0)


def _example(name: str) -> dict:
    return tomllib.loads((EXAMPLES / name).read_text())


def _case1_50hz_thrusters(model: str = "sirene", **gains) -> dict:
    d = _example("auv_pf_case1.toml")
    d["sim"].update(control_rate_hz=50, physics_dt_s=0.01)
    d["world"] = {"thrusters": {"enabled": True, "time_constant_s": 0.2}}
    d["defaults"]["model"] = model
    d["defaults"]["gains"].update(gains)
    return d


def _sampled(ctl, path, x0, ref_at, T, dt):
    """Zero-order-hold loop on the truth plant; stops at the first non-finite value."""
    x = np.array(x0, dtype=float)
    mem = ctl.init_memory(VehicleState(*x), path, ref_at(0.0), tau0=0.0)
    t_bad, peak = None, 0.0
    for k in range(int(round(T / dt))):
        t = k * dt
        out, mem = ctl.step(VehicleState(*map(float, x)), path, ref_at(t), mem, dt)
        tau = (out.tau_u, out.tau_v, out.tau_r)
        peak = max(peak, abs(out.tau_r))
        if not all(map(math.isfinite, tau)) or abs(out.tau_r) > 1e9:
            return t, peak
        for _ in range(2):
            x = rk4_step(lambda s: derivatives(ctl.model, s, tau), x, dt / 2)
        if not np.all(np.isfinite(x)):
            return t, peak
    return t_bad, peak


# --- the findings, with the literal law --------------------------------------------------
def test_thesis_case1_diverges_at_50_hz():
    """Issue 10: case 1 (5.21), SIRENE, 50 Hz: the yaw moment blows up within 0.5 s."""
    ctl = AUVPathFollowing(SIRENE, AUVPFGains(variant=LawVariant.THESIS,
                                              yaw_rate_law=YawRateLaw.CASCADE))
    path = PolynomialPath(*S_PATH_TABLE_5_2, tau_range=(0.0, 150.0))
    t_bad, peak = _sampled(ctl, path, CASE1_X0, lambda t: Reference(t=t, u_d=1.5), 0.5, 0.02)
    assert t_bad is not None and t_bad < 0.5          # measured: 0.12 s
    assert peak > 1e8                                 # measured: 5e133 N m at the end


def test_thesis_case2_underactuated_sirene_is_nan_within_50_ms():
    ctl = AUVPathTracking(SIRENE, AUVPTGains(lam=0.5, variant=LawVariant.THESIS), Actuation.UNDER)
    ref = Reference(t=0.0, tau_d=0.0, tau_d_dot=1.0)
    st = VehicleState(*CASE2_X0)
    out, _ = ctl.step(st, Sinusoid(), ref, ctl.init_memory(st, Sinusoid(), ref), 0.02)
    assert out.u_cmd == pytest.approx(-10.0)          # the total speed asked at t = 0
    t_bad, _ = _sampled(ctl, Sinusoid(), CASE2_X0,
                        lambda t: Reference(t=t, tau_d=t, tau_d_dot=1.0), 0.2, 0.02)
    assert t_bad is not None and t_bad <= 0.05        # measured: 0.04 s


# --- case 1 with the robust law -------------------------------------------------------------
@pytest.fixture(scope="module")
def case1_robust():
    return run_mission(parse_mission(_case1_50hz_thrusters(), file="<case1>")).telemetry


def test_case1_robust_converges_at_50_hz_with_thrusters(case1_robust):
    tel = case1_robust
    t = tel["t"]
    assert np.all(np.isfinite(tel["ye"]))
    late = t >= t[-1] - 10.0
    assert np.max(np.abs(tel["ye"][late])) < 0.05               # measured 0.016 m
    assert np.max(np.abs(tel["psie"][late])) < 0.01
    assert np.mean(tel["saturated"][t > 30.0]) <= 0.05         # measured 0.0


def test_case1_robust_limits_hold_in_the_motion(case1_robust):
    """Item 2: the vehicle's actual yaw rate and speed, not only the commands."""
    tel = case1_robust
    speed_max, w_max = design_limits(SIRENE)
    assert np.max(np.abs(tel["r"])) <= 1.02 * w_max             # measured 0.51 of 0.825
    assert np.max(np.abs(tel["r_cmd"])) <= w_max + 1e-9
    assert np.max(np.hypot(tel["u"], tel["v"])) <= speed_max    # measured 1.6 m/s
    assert np.max(np.abs(tel["tau_r"])) < 2.0e3                 # the thesis law: 4.2 MN m


def test_case1_robust_at_10_hz_without_thrusters():
    """The robust law does not need a fast loop (the thesis law needs 200 Hz)."""
    ctl = AUVPathFollowing(SIRENE, AUVPFGains(yaw_rate_law=YawRateLaw.CASCADE))
    path = PolynomialPath(*S_PATH_TABLE_5_2, tau_range=(0.0, 150.0))
    x = np.array(CASE1_X0)
    ref = Reference(u_d=1.5)
    mem = ctl.init_memory(VehicleState(*x), path, ref, tau0=0.0)
    ye, r = [], []
    for k in range(1300):
        out, mem = ctl.step(VehicleState(*map(float, x)), path, ref, mem, 0.1)
        ye.append(out.ye)
        r.append(x[5])
        tau = (out.tau_u, out.tau_v, out.tau_r)
        for _ in range(10):
            x = rk4_step(lambda s: derivatives(SIRENE, s, tau), x, 0.01)
    assert np.max(np.abs(ye[-100:])) < 0.05                     # measured 0.017 m
    assert np.max(np.abs(r)) < design_limits(SIRENE)[1]


# --- the validator ----------------------------------------------------------------------------
def test_validator_refuses_infante_on_the_s_path_at_1_5_m_s():
    """INFANTE's yaw-rate limit (0.3 rad/s) cannot take the S-path's 0.35 1/m at 1.5 m/s."""
    with pytest.raises(MissionError) as err:
        parse_mission(_case1_50hz_thrusters("infante"), file="case1-infante.toml")
    msg = str(err.value)
    assert "vehicle[0].controller" in msg
    assert "infeasible turn: INFANTE at 1.5 m/s" in msg
    assert "curvature 0.351 1/m" in msg and "0.526 rad/s" in msg
    assert "yaw-rate limit is 0.3 rad/s" in msg and "a speed <= 0.856 m/s" in msg


def test_validator_refuses_what_the_thrusters_cannot_turn():
    """With the limit raised, the thrusters still cannot hold INFANTE's 1.05 rad/s turn."""
    d = _case1_50hz_thrusters("infante", yaw_rate_max_rad_s=2.0)
    d["defaults"]["reference"]["speed_m_s"] = 3.0
    with pytest.raises(MissionError, match=r"needs a steady yaw rate of 1.05 rad/s, i\.e\. a "
                                           r"surge force of .* N and a yaw moment of .* N m.*"
                                           r"give at most .* N m of yaw moment"):
        parse_mission(d, file="x.toml")
    d["world"]["thrusters"]["enabled"] = False     # ideal actuators: only the law's limit
    parse_mission(d, file="x.toml")


def test_validator_leaves_the_thesis_law_and_feasible_cases_alone():
    parse_mission(_case1_50hz_thrusters("sirene"), file="ok.toml")
    d = _case1_50hz_thrusters("infante", variant="thesis")
    del d["world"]
    parse_mission(d, file="thesis.toml")           # no limit in the literal law


# --- the transition ---------------------------------------------------------------------------
def _ramp_steps(blend: Blend, variant: LawVariant):
    from test_transition import run_ramp
    g = AUVPFGains(variant=variant, actuation=Actuation.TRANSITION,
                   yaw_rate_law=YawRateLaw.CASCADE, blend=blend)
    ctl = AUVPathFollowing(SIRENE, g)
    run = run_ramp(lambda vt: ctl)
    inside = (run["vt"][:-1] > g.vt1_m_s) & (run["vt"][:-1] < g.vt2_m_s)
    res = {}
    for k in ("tau_u", "tau_v", "tau_r"):
        d = np.abs(np.diff(run[k]))
        res[k] = (float(d[inside].max()), float(d[~inside].max()))
    return res


@pytest.mark.slow
def test_smooth_blend_has_no_step_in_the_band():
    """Item 6: the largest tau_v step inside the band against the largest outside it, on
    the ramp 0.2 -> 2 m/s of tests/test_transition.py (thesis law): arcsine 10.6 times
    (measured), smoothstep 1.6 times (<= 2). With the robust law (the default), the
    largest step of any command inside the band stays below twice the largest outside."""
    arc = _ramp_steps(Blend.ARCSINE, LawVariant.THESIS)
    smooth = _ramp_steps(Blend.SMOOTHSTEP, LawVariant.THESIS)
    assert arc["tau_v"][0] > 5.0 * arc["tau_v"][1]                # measured 10.6
    assert smooth["tau_v"][0] <= 2.0 * smooth["tau_v"][1]         # measured 1.58
    rob = _ramp_steps(Blend.SMOOTHSTEP, LawVariant.ROBUST)
    assert max(v[0] for v in rob.values()) <= 2.0 * max(v[1] for v in rob.values())


# --- path tracking, robust: bounded, but not yet convergent (partial) --------------------------
@pytest.mark.parametrize("model", [SIRENE, INFANTE], ids=["SIRENE", "INFANTE"])
def test_robust_pt_case2_stays_within_the_limits(model):
    """Underactuated, from the thesis's start, 50 Hz: no NaN, the motion within the
    limits (the thesis law is NaN within 0.05 s on SIRENE, 0.2 s on INFANTE)."""
    ctl = AUVPathTracking(model, AUVPTGains(lam=0.5, variant=LawVariant.ROBUST), Actuation.UNDER)
    path = Sinusoid()
    x = np.array(CASE2_X0)
    ref = Reference(t=0.0, tau_d=0.0, tau_d_dot=1.0)
    mem = ctl.init_memory(VehicleState(*x), path, ref)
    speed_max, w_max = design_limits(model)
    r_peak = vt_peak = 0.0
    for k in range(3000):
        t = k * 0.02
        out, mem = ctl.step(VehicleState(*map(float, x)), path,
                            Reference(t=t, tau_d=t, tau_d_dot=1.0), mem, 0.02)
        tau = (out.tau_u, out.tau_v, out.tau_r)
        x = rk4_step(lambda s: derivatives(model, s, tau), x, 0.02)
        assert np.all(np.isfinite(x)), t
        r_peak = max(r_peak, abs(x[5]))
        vt_peak = max(vt_peak, math.hypot(x[3], x[4]))
    assert r_peak <= 1.05 * w_max
    assert vt_peak <= speed_max


# --- path tracking, case 2, underactuated, robust, 50 Hz with thrusters -------------------------
def _case2(model: str):
    from test_auv_pt import distance_to_path, settle_time
    d = _example("auv_pt_case2.toml")
    d["defaults"]["model"] = model
    tel = run_mission(parse_mission(d, file="<case2>")).telemetry
    out = {}
    for vid, lam in ((1, 0.1), (2, 0.5), (3, 0.99)):
        m = tel["id"] == vid
        t = tel["t"][m]
        dp = distance_to_path(Sinusoid(), tel["x"][m], tel["y"][m], tau0=-10.0)
        dtg = tel["dist_target"][m]
        out[lam] = dict(t_path=settle_time(t, dp, 1.0), t_target=settle_time(t, dtg, 1.0),
                        late_path=float(dp[t > 130.0].max()),
                        late_target=float(dtg[t > 130.0].max()),
                        r=float(np.abs(tel["r"][m]).max()),
                        vt=float(np.hypot(tel["u"][m], tel["v"][m]).max()),
                        sat=float(tel["saturated"][m].mean()))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("model, params", [("sirene", SIRENE), ("infante", INFANTE)])
def test_case2_underactuated_converges_and_the_lambda_trend_holds(model, params):
    """Thesis case 2 from its start, underactuated, 50 Hz, thrusters on (about 23 s each).

    Measured (time to stay within 1 m of the path / of the TT target, s):
    SIRENE 23.3 / 40.3 / 48.7 and inf / 67.9 / 49.1; INFANTE 29.5 / 41.4 / 44.5 and
    145.2 / 56.8 / 46.7 for lambda 0.1 / 0.5 / 0.99. Final distance to the path about
    0.3 m for every lambda (the yaw channel's lag on the sinusoid's turns).
    """
    runs = _case2(model)
    t_path = [runs[lam]["t_path"] for lam in (0.1, 0.5, 0.99)]
    t_target = [runs[lam]["t_target"] for lam in (0.1, 0.5, 0.99)]
    assert all(math.isfinite(t) for t in t_path), t_path
    assert t_path[0] < t_path[1] < t_path[2], t_path          # spatial: slower as lambda grows
    assert t_target[0] > t_target[1] > t_target[2], t_target  # temporal: faster
    assert math.isfinite(t_target[1]) and math.isfinite(t_target[2])
    speed_max, w_max = design_limits(params)
    for lam, run in runs.items():
        assert run["late_path"] < 0.4, (lam, run)
        assert run["r"] <= 1.02 * w_max and run["vt"] <= speed_max, (lam, run)
        assert run["sat"] <= 0.05, (lam, run)
    assert runs[0.5]["late_target"] < 0.4 and runs[0.99]["late_target"] < 0.4
