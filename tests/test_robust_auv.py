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
from autopilot.law_variant import LawVariant, motion_limits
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
    lim = motion_limits(SIRENE)
    w_max = np.array([lim.yaw_rate_max(u) for u in tel["u"]])
    assert np.all(np.abs(tel["r"]) <= 1.02 * w_max + 0.01)      # measured peak 0.51 rad/s
    assert np.all(np.abs(tel["r_cmd"]) <= w_max + 0.01)
    assert np.max(tel["u"]) <= lim.speed_max_m_s                # surge; measured 1.55 m/s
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
    assert np.max(np.abs(r)) < 0.6                              # measured 0.52 rad/s


# --- the validator ----------------------------------------------------------------------------
def _case1_with(model, speed, variant, thrusters=True):
    d = _case1_50hz_thrusters(model, variant=variant)
    d["defaults"]["reference"]["speed_m_s"] = speed
    d["world"]["thrusters"]["enabled"] = thrusters
    return d


def test_validator_refuses_a_turn_the_thrusters_cannot_hold():
    """INFANTE at 3 m/s through the S-path's 0.351 1/m: 1.05 rad/s; its stern pair (13.1 kN
    each) gives at most 7.3 kN m of yaw moment while making the 13.2 kN of surge force."""
    with pytest.raises(MissionError) as err:
        parse_mission(_case1_with("infante", 3.0, "thesis"), file="x.toml")
    msg = str(err.value)
    assert msg.startswith('x.toml: vehicle[0].controller = "auv-pf": infeasible turn: '
                          "INFANTE at 3 m/s on the path's curvature 0.351 1/m")
    assert "needs a steady yaw rate of 1.05 rad/s, i.e. a surge force of 1.321e+04 N and a " \
           "yaw moment of 1.314e+04 N m" in msg
    assert "push -5080 N (stern_port) and 1.829e+04 N (stern_stbd) within " \
           "-1.306e+04..1.306e+04 N each" in msg
    assert "at most 7260 N m of yaw moment" in msg
    # ideal actuators (the thesis's setting) and the literal law: nothing to refuse
    parse_mission(_case1_with("infante", 3.0, "thesis", thrusters=False), file="x.toml")


def test_validator_refuses_the_robust_law_beyond_its_limits():
    with pytest.raises(MissionError, match=r"INFANTE at 3 m/s .* needs a steady yaw rate of "
                                           r"1.05 rad/s, but the law's yaw-rate limit at that "
                                           r"speed is 0.694 rad/s; expected a lower speed, a "
                                           r"gentler path \(curvature <= 0.231 1/m"):
        parse_mission(_case1_with("infante", 3.0, "robust", thrusters=False), file="x.toml")
    with pytest.raises(MissionError, match=r"speed out of the envelope: SIRENE is asked for "
                                           r"2.5 m/s along the path, but its design speed .* is "
                                           r"2 m/s"):
        parse_mission(_case1_with("sirene", 2.5, "robust"), file="x.toml")


def test_validator_accepts_the_thesis_cases():
    for model in ("sirene", "infante"):
        parse_mission(_case1_50hz_thrusters(model), file="case1.toml")
    parse_mission(_example("auv_pt_case2.toml"), file="case2.toml")
    d = _example("auv_pt_case2.toml")
    d["defaults"]["model"] = "infante"
    parse_mission(d, file="case2.toml")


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
    lim = motion_limits(model)
    r_over = vt_peak = 0.0
    for k in range(3000):
        t = k * 0.02
        out, mem = ctl.step(VehicleState(*map(float, x)), path,
                            Reference(t=t, tau_d=t, tau_d_dot=1.0), mem, 0.02)
        tau = (out.tau_u, out.tau_v, out.tau_r)
        x = rk4_step(lambda s: derivatives(model, s, tau), x, 0.02)
        assert np.all(np.isfinite(x)), t
        r_over = max(r_over, abs(x[5]) / lim.yaw_rate_max(x[3]))
        vt_peak = max(vt_peak, x[3])
    assert r_over <= 1.1                       # measured 1.02 (SIRENE), 1.09 (INFANTE)
    assert vt_peak <= lim.speed_max_m_s        # the surge speed the envelope bounds


# --- path tracking, case 2, underactuated, robust, 50 Hz with thrusters -------------------------
def _case2(model: str):
    from test_auv_pt import distance_to_path, settle_time
    d = _example("auv_pt_case2.toml")
    d["defaults"]["model"] = model
    d["mission"]["duration_s"] = 150.0
    tel = run_mission(parse_mission(d, file="<case2>")).telemetry
    out = {}
    lim = motion_limits({"sirene": SIRENE, "infante": INFANTE}[model])
    for vid, lam in ((1, 0.1), (2, 0.5), (3, 0.99)):
        m = tel["id"] == vid
        t = tel["t"][m]
        dp = distance_to_path(Sinusoid(), tel["x"][m], tel["y"][m], tau0=-10.0)
        dtg = tel["dist_target"][m]
        late = t > t[-1] - 10.0
        out[lam] = dict(t_path=settle_time(t, dp, 0.5), t_target=settle_time(t, dtg, 1.0),
                        late_path=float(dp[late].max()),
                        late_target=float(dtg[late].max()),
                        r_over=float(np.max(np.abs(tel["r"][m]) / np.array(
                            [lim.yaw_rate_max(u) for u in tel["u"][m]]))),
                        u=float(tel["u"][m].max()),
                        sat=float(tel["saturated"][m].mean()))
    return out


@pytest.mark.parametrize("model, params", [("sirene", SIRENE), ("infante", INFANTE)])
def test_case2_underactuated_converges_and_the_lambda_trend_holds(model, params):
    """Thesis case 2 from its start, underactuated, 50 Hz, thrusters on (about 4 s each),
    with the robust PT (the default; docs/robust-laws.md section 5.1).

    Measured (time to stay within 0.5 m of the path / within 1 m of the TT target, s):
    SIRENE 23.5 / 36.6 / 36.9 and inf / 64.1 / 33.2; INFANTE 18.3 / 33.3 / 38.1 and
    inf / 51.3 / 32.6 for lambda 0.1 / 0.5 / 0.99. Largest distance to the path over the
    last 10 s: SIRENE 0.041 / 0.040 / 0.039 m, INFANTE 0.009 / 0.010 / 0.010 m (before the
    sway reference model: 0.35 and 0.27 m). The 1 m band is entered on the vehicles'
    common first approach (17.7 s for lambda 0.1 and 0.5 on INFANTE, both), before the
    targets' laws have separated them: the spatial trend is read at 0.5 m.
    """
    # the lag is met by the law, not by the on-board lead (with the lead, SIRENE's spatial
    # settle times are 19.6 / 19.6 / 38.7 s: lambda 0.1 and 0.5 tie)
    assert _example("auv_pt_case2.toml")["world"]["thrusters"]["onboard_time_constant_s"] == 0.0
    runs = _case2(model)
    t_path = [runs[lam]["t_path"] for lam in (0.1, 0.5, 0.99)]
    t_target = [runs[lam]["t_target"] for lam in (0.1, 0.5, 0.99)]
    assert all(math.isfinite(t) for t in t_path), t_path
    assert t_path[0] < t_path[1] < t_path[2], t_path          # spatial: slower as lambda grows
    assert t_target[0] > t_target[1] > t_target[2], t_target  # temporal: faster
    assert math.isfinite(t_target[1]) and math.isfinite(t_target[2])
    lim = motion_limits(params)
    for lam, run in runs.items():
        assert run["late_path"] < 0.05, (lam, run)
        assert run["r_over"] <= 1.1 and run["u"] <= lim.speed_max_m_s, (lam, run)
        assert run["sat"] <= 0.05, (lam, run)
    assert runs[0.5]["late_target"] < 0.1 and runs[0.99]["late_target"] < 0.1
