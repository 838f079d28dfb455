"""AUV path tracking with the weighting factor lambda (thesis sec. 5.2, 5.42-5.64).

Figures asserted: the lambda trade-off of case 2 (Fig. 5.11-5.16), Lyapunov functions
that do not increase (kinematic V of 5.48 and dynamic V_dyn of 5.55), k_v = 0 giving
trajectory tracking, the full/transition actuation behaviour, the forces reproducing the
accelerations the law asks for, and the validation messages.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.auv_pt import (
    AUVPathTracking,
    AUVPTGains,
    AUVPTMemory,
    SpeedLaw,
    TargetStart,
    _geometry,
    lyapunov_kinematic,
)
from autopilot.law_variant import LawVariant
from autopilot.models import INFANTE, SIRENE, NotSternDominantError
from autopilot.paths import Circle, PolynomialPath, S_PATH_TABLE_5_2, Sinusoid
from autopilot.transition import Actuation
from autopilot.types import Reference, VehicleState
from vehicle_sim.plant import derivatives, rk4_step

#: the thesis's literal law (the default is the robust one, docs/robust-laws.md)
THESIS = LawVariant.THESIS

SINUSOID = Sinusoid()          # x = tau, y = -6 + 6 cos(0.04 pi tau)
CASE2_START = (-10.0, 10.0, math.pi / 2, 1.0, 0.0, 0.0)   # x, y, psi, u, v, r (sec. 5.3)
TAU_D_DOT = 1.0                # "gamma_dot(t) = 1.0 m/s" (sec. 5.3, case 2)


# --- helpers -----------------------------------------------------------------------------
def simulate(ctrl, path, x0, t_end, dt_c, dt_p, tau_d_dot=TAU_D_DOT, plant_model=None):
    """Closed loop on the truth plant (RK4, zero-order hold); returns a dict of arrays."""
    plant_model = plant_model or ctrl.model
    X = np.array(x0, dtype=float)
    n_sub = max(1, int(round(dt_c / dt_p)))
    h = dt_c / n_sub
    ref = Reference(t=0.0, tau_d=0.0, tau_d_dot=tau_d_dot)
    mem = ctrl.init_memory(VehicleState(*X.tolist()), path, ref)
    n = int(round(t_end / dt_c))
    keys = ("t", "x", "y", "psi", "u", "v", "r", "tau", "tau_after", "tau_d", "V", "V_dyn",
            "tau_u", "tau_v", "tau_r", "xe", "ye", "psie")
    out = {k: np.empty(n) for k in keys}
    for k in range(n):
        t = k * dt_c
        ref = Reference(t=t, tau_d=tau_d_dot * t, tau_d_dot=tau_d_dot)
        st = VehicleState(*X.tolist())
        tau_before = mem.tau
        o, mem = ctrl.step(st, path, ref, mem, dt_c)
        row = (t, *X.tolist(), tau_before, o.path_param, o.path_param_ref, o.lyapunov,
               o.extras["V_dyn"], o.tau_u, o.tau_v, o.tau_r, o.xe, o.ye, o.psie)
        for key, val in zip(keys, row):
            out[key][k] = val
        forces = (o.tau_u, o.tau_v, o.tau_r)
        for _ in range(n_sub):
            X = rk4_step(lambda s: derivatives(plant_model, s, forces), X, h)
        assert np.all(np.isfinite(X)), f"plant state not finite at t = {t:.2f} s"
    out["vt"] = np.hypot(out["u"], out["v"])
    return out


def distance_to_path(path, xs, ys, tau0, span=15.0, step=0.01):
    """Distance of each point to the path, by a dense search that follows the vehicle."""
    d = np.empty(len(xs))
    offsets = np.arange(-span, span + step, step)
    tau = tau0
    for i, (px, py) in enumerate(zip(xs, ys)):
        taus = tau + offsets
        pos = path.position(taus)
        dist2 = (pos[0] - px) ** 2 + (pos[1] - py) ** 2
        j = int(np.argmin(dist2))
        d[i] = math.sqrt(dist2[j])
        tau = float(taus[j])
    return d


def settle_time(t, d, threshold):
    """First time after which ``d`` stays below ``threshold`` (inf if it never does)."""
    bad = np.nonzero(d >= threshold)[0]
    if bad.size == 0:
        return float(t[0])
    if bad[-1] == len(d) - 1:
        return math.inf
    return float(t[bad[-1] + 1])


# --- case 2: the lambda trade-off ---------------------------------------------------------
# Thresholds for "converged": to the path 0.2 m, to the TT target 0.5 m (SIRENE is 4 m long).
PATH_TOL_M, TARGET_TOL_M = 0.2, 0.5
CASE2_T_END = 100.0


@pytest.fixture(scope="module")
def case2_runs():
    """Case 2 (Fig. 5.11-5.16) for lambda in {0.1, 0.5, 0.99}.

    SIRENE, the sinusoid, tau_d_dot = 1, start (-10, 10, pi/2, 1, 0, 0), Table 5.4 gains.
    Two deviations from the thesis, both forced (see the report and the module doc of
    autopilot.auv_pt): (1) full actuation (beta regulated to 0 by the sway force): the
    underactuated side-slip inversion is ill-posed for SIRENE (1 - m_u/m_v = 0.0046) and
    diverges from this start (test_sirene_underactuated_case2_start_is_ill_posed);
    (2) bounded kinematic commands: k_x tanh(xe) (4.32), a 0.3 m/s speed floor and a
    0.3 rad/s course-rate bound; the unbounded law asks for vt = -10 m/s and a course
    rate of -8 rad/s at t = 0.
    """
    runs = {}
    for lam in (0.1, 0.5, 0.99):
        gains = AUVPTGains(variant=THESIS, lam=lam, speed_law=SpeedLaw.TANH, vt_floor=0.3,
                           course_rate_max=0.3)
        ctrl = AUVPathTracking(SIRENE, gains, Actuation.FULL)
        # control at 0.02 s: at 0.05 s the zero-order hold already shows (a yaw-rate spike
        # to 0.72 rad/s at t = 3.7 s, against 0.38 at 0.02 s and 0.33 at 0.01 s)
        res = simulate(ctrl, SINUSOID, CASE2_START, CASE2_T_END, dt_c=0.02, dt_p=0.01)
        d_path = distance_to_path(SINUSOID, res["x"], res["y"], tau0=-10.0)
        td = res["tau_d"]
        ref_pos = SINUSOID.position(td)
        d_target = np.hypot(res["x"] - ref_pos[0], res["y"] - ref_pos[1])
        runs[lam] = dict(res=res, d_path=d_path, d_target=d_target,
                         t_path=settle_time(res["t"], d_path, PATH_TOL_M),
                         t_target=settle_time(res["t"], d_target, TARGET_TOL_M))
    return runs


def test_case2_spatial_convergence_slows_as_lambda_grows(case2_runs):
    t_path = [case2_runs[lam]["t_path"] for lam in (0.1, 0.5, 0.99)]
    t_target = [case2_runs[lam]["t_target"] for lam in (0.1, 0.5, 0.99)]
    print(f"case 2: time to path (< {PATH_TOL_M} m) {t_path} s; "
          f"time to TT target (< {TARGET_TOL_M} m) {t_target} s")
    # measured (0.02 s control): 18.64, 18.76, 25.24 s. The step from 0.1 to 0.5 is small
    # (0.12 s; it vanishes at a 1 m threshold), the one to 0.99 is not.
    assert all(math.isfinite(t) for t in t_path), t_path
    assert t_path[0] < t_path[1] < t_path[2], t_path
    assert t_path[2] - t_path[0] > 3.0, t_path
    for lam in (0.1, 0.5, 0.99):
        assert case2_runs[lam]["d_path"][-1] < 0.01


def test_case2_temporal_convergence_speeds_up_as_lambda_grows(case2_runs):
    t_target = [case2_runs[lam]["t_target"] for lam in (0.1, 0.5, 0.99)]
    # measured (0.02 s control): lambda = 0.1 not within 100 s (near the path
    # Phi_e -> lam k_tau (tau - tau_d), so tau - tau_d decays at k_v lam k_tau = 0.015/s),
    # 63.78 s, 25.74 s
    assert t_target[0] > t_target[1] > t_target[2], t_target
    assert math.isfinite(t_target[1]) and math.isfinite(t_target[2])
    # the PT target lags the schedule most for small lambda
    lag = [abs(case2_runs[lam]["res"]["tau"][-1] - case2_runs[lam]["res"]["tau_d"][-1])
           for lam in (0.1, 0.5, 0.99)]
    assert lag[0] > lag[1] > lag[2], lag
    assert lag[2] < 0.01


def test_sirene_underactuated_case2_start_is_ill_posed():
    """The thesis's underactuated law on SIRENE from the case-2 start blows up at once.

    With the course rate and the total speed imposed, beta obeys
    (1 - m_u/m_v) beta_dot = -(m_u/m_v) omega_W - (d_v/m_v + vt_dot/vt) tan(beta),
    and 1 - m_u/m_v = 0.0046 for SIRENE: at t = 0 the law asks for a yaw acceleration
    of the order of 10^3 rad/s^2. The same law on INFANTE (m_u/m_v = 0.60) from a start
    near the path converges (test_dynamic_lyapunov_does_not_increase).
    """
    assert 1.0 - SIRENE.mass_ratio == pytest.approx(0.00464, abs=1e-5)
    ctrl = AUVPathTracking(SIRENE, AUVPTGains(variant=THESIS, lam=0.5), Actuation.UNDER)
    ref = Reference(t=0.0, tau_d=0.0, tau_d_dot=TAU_D_DOT)
    st = VehicleState(*CASE2_START)
    out, _ = ctrl.step(st, SINUSOID, ref, ctrl.init_memory(st, SINUSOID, ref), 0.05)
    assert out.u_cmd == pytest.approx(-10.0, abs=1e-9)        # k_x xe with xe = -10 m
    assert out.extras["A1"] == pytest.approx(-8.03, abs=0.01)  # commanded course rate
    assert abs(out.extras["r_dot"]) > 1000.0                   # rad/s^2
    assert abs(out.tau_r) > 1e6                                # N m


def test_sirene_underactuated_tracks_from_near_the_path():
    """Locally the underactuated law works on SIRENE with a fast loop (0.01 s)."""
    ctrl = AUVPathTracking(SIRENE, AUVPTGains(variant=THESIS, lam=0.5), Actuation.UNDER)
    res = simulate(ctrl, SINUSOID, (0.0, 0.2, 0.0, 1.0, 0.0, 0.0), 30.0, dt_c=0.01, dt_p=0.01)
    d_path = distance_to_path(SINUSOID, res["x"][-100:], res["y"][-100:], tau0=res["x"][-100])
    beta = np.arctan2(res["v"], res["u"])
    assert d_path.max() < 0.01
    assert 0.3 < np.abs(beta).max() < 0.6      # side-slip builds up in the turns (cf. 5.10)
    assert np.all(np.isfinite(res["tau_r"]))


# --- Lyapunov functions --------------------------------------------------------------------
def kinematic_rhs(ctrl, path, z, t):
    """Kinematic closed loop: vt := vt_c, course rate := r_c + beta_dot, tau from the law."""
    x, y, psi_w, tau = z
    ref = Reference(t=t, tau_d=TAU_D_DOT * t, tau_d_dot=TAU_D_DOT)
    out, _ = ctrl.step(VehicleState(x, y, psi_w, 1.0, 0.0, 0.0), path, ref, AUVPTMemory(tau), 0.0)
    course_rate = out.r_cmd + out.beta_dot
    rhs = np.array([out.u_cmd * math.cos(psi_w), out.u_cmd * math.sin(psi_w), course_rate,
                    out.extras["tau_dot"]])
    return rhs, out


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5])
def test_kinematic_lyapunov_does_not_increase(seed):
    """V of (5.48) along the kinematic loop (RK4, 0.02 s): every step V_{k+1} <= V_k + 1e-9 V_0.

    Also a known answer: at the start dV/dt equals (5.53)
    -(1-lam)(k_x xe^2 + k_psi psi_e^2/gamma) - k_v Phi tanh Phi (to 1e-6 relative).
    """
    rng = np.random.default_rng(seed)
    lam = float(rng.uniform(0.05, 0.95))
    ctrl = AUVPathTracking(SIRENE, AUVPTGains(variant=THESIS, lam=lam))
    path = (SINUSOID, Circle(radius_m=20.0), PolynomialPath(*S_PATH_TABLE_5_2))[seed % 3]
    z = np.array([rng.uniform(-15, 15), rng.uniform(-15, 15), rng.uniform(-math.pi, math.pi),
                  rng.uniform(-5, 5)])
    dt, n = 0.02, 1000
    g = ctrl.gains
    rhs, out = kinematic_rhs(ctrl, path, z, 0.0)
    v_dot_formula = (-(1 - lam) * (g.k_x * out.xe**2 + g.k_psi * out.psie**2 / g.gamma)
                     - g.k_v * out.extras["Phi_e"] * math.tanh(out.extras["Phi_e"]))
    h = 1e-6
    _, out_h = kinematic_rhs(ctrl, path, z + h * rhs, h)
    v_dot_numeric = (out_h.lyapunov - out.lyapunov) / h
    assert v_dot_numeric == pytest.approx(v_dot_formula, rel=1e-4, abs=1e-6), (seed, z)
    values = [out.lyapunov]
    for k in range(n):
        t = k * dt
        k1, _ = kinematic_rhs(ctrl, path, z, t)
        k2, _ = kinematic_rhs(ctrl, path, z + 0.5 * dt * k1, t + 0.5 * dt)
        k3, _ = kinematic_rhs(ctrl, path, z + 0.5 * dt * k2, t + 0.5 * dt)
        k4, _ = kinematic_rhs(ctrl, path, z + dt * k3, t + dt)
        z = z + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        values.append(kinematic_rhs(ctrl, path, z, t + dt)[1].lyapunov)
    dv = np.diff(values)
    assert dv.max() <= 1e-9 * values[0], (seed, lam, z, dv.max())
    assert values[-1] < 0.5 * values[0]


@pytest.mark.parametrize("model,actuation", [(INFANTE, Actuation.UNDER), (SIRENE, Actuation.FULL),
                                             (INFANTE, Actuation.TRANSITION)])
def test_dynamic_lyapunov_does_not_increase(model, actuation):
    """V_dyn of (5.55) on the truth plant, control at the physics rate (0.002 s)."""
    ctrl = AUVPathTracking(model, AUVPTGains(variant=THESIS, lam=0.5, vt1=0.6, vt2=1.6), actuation)
    res = simulate(ctrl, SINUSOID, (1.0, -0.5, 0.2, 1.0, 0.0, 0.0), 10.0, dt_c=0.002, dt_p=0.002)
    v_dyn = res["V_dyn"]
    # measured: V_dyn decreases every step (largest step change about -1e-7)
    assert np.diff(v_dyn).max() <= 1e-9 * v_dyn[0]
    assert v_dyn[-1] < 0.01 * v_dyn[0]


# --- trajectory tracking limit -------------------------------------------------------------
def test_kv_zero_is_trajectory_tracking():
    gains = AUVPTGains(variant=THESIS, lam=0.5, k_v=0.0, speed_law=SpeedLaw.TANH, vt_floor=0.3,
                       course_rate_max=0.3)
    ctrl = AUVPathTracking(SIRENE, gains, Actuation.FULL)
    res = simulate(ctrl, SINUSOID, CASE2_START, 30.0, dt_c=0.05, dt_p=0.01)
    assert np.abs(res["tau"] - res["tau_d"]).max() < 1e-9
    assert np.abs(res["tau_after"] - (res["tau_d"] + 0.05 * TAU_D_DOT)).max() < 1e-9


# --- full actuation and the transition ------------------------------------------------------
def test_full_actuation_uses_sway_force_and_converges():
    ctrl = AUVPathTracking(SIRENE, AUVPTGains(variant=THESIS, lam=0.5), Actuation.FULL)
    res = simulate(ctrl, SINUSOID, (0.0, 1.0, 0.0, 0.2, 0.1, 0.0), 30.0, dt_c=0.05, dt_p=0.01)
    slow = res["vt"] < ctrl.gains.vt1
    assert slow[0] and abs(res["tau_v"][0]) > 500.0          # measured 5.0e3 N
    beta = np.arctan2(res["v"], res["u"])
    assert abs(beta[-1]) < 1e-3                              # beta regulated to beta_d = 0
    assert np.abs(res["tau_v"][res["t"] > 10.0]).max() > 100.0   # still working at speed
    d_path = distance_to_path(SINUSOID, res["x"][-20:], res["y"][-20:], tau0=res["x"][-20])
    assert d_path.max() < 0.01
    assert abs(res["tau"][-1] - res["tau_d"][-1]) < 0.01


def test_transition_blends_sway_force_off_above_vt2():
    gains = AUVPTGains(variant=THESIS, lam=0.5, vt1=0.3, vt2=0.8)
    ctrl = AUVPathTracking(INFANTE, gains, Actuation.TRANSITION)
    res = simulate(ctrl, SINUSOID, (0.0, 1.0, 0.0, 0.2, 0.1, 0.0), 30.0, dt_c=0.05, dt_p=0.01)
    slow = res["vt"] < gains.vt1
    fast = res["vt"] >= gains.vt2
    assert slow[0] and abs(res["tau_v"][0]) > 500.0          # measured 4.9e3 N
    assert fast.sum() > 0.9 * len(fast)
    assert np.all(res["tau_v"][fast] == 0.0)                 # f(vt) = 1 exactly above vt2
    d_path = distance_to_path(SINUSOID, res["x"][-20:], res["y"][-20:], tau0=res["x"][-20])
    assert d_path.max() < 0.01
    assert abs(res["tau"][-1] - res["tau_d"][-1]) < 0.01


# --- the forces realise the accelerations the law asks for ---------------------------------
@pytest.mark.parametrize("actuation", list(Actuation))
@pytest.mark.parametrize("model", [SIRENE, INFANTE])
def test_forces_reproduce_commanded_accelerations(model, actuation):
    rng = np.random.default_rng(7)
    ctrl = AUVPathTracking(model, AUVPTGains(variant=THESIS, lam=0.3, vt1=0.8, vt2=1.4), actuation)
    for _ in range(20):
        st = VehicleState(x=rng.uniform(-5, 5), y=rng.uniform(-5, 5), psi=rng.uniform(-1, 1),
                          u=rng.uniform(0.5, 1.8), v=rng.uniform(-0.3, 0.3), r=rng.uniform(-0.2, 0.2))
        ref = Reference(t=0.0, tau_d=rng.uniform(-2, 2), tau_d_dot=1.0, tau_d_ddot=0.01)
        out, _ = ctrl.step(st, SINUSOID, ref, AUVPTMemory(tau=rng.uniform(-3, 3)), 0.05)
        udot, vdot, rdot = model.nu_dot(st.u, st.v, st.r, out.tau_u, out.tau_v, out.tau_r)
        vt = st.vt
        assert (st.u * udot + st.v * vdot) / vt == pytest.approx(out.extras["vt_dot"], abs=1e-9)
        assert (st.u * vdot - st.v * udot) / vt**2 == pytest.approx(out.beta_dot, abs=1e-9)
        assert rdot == pytest.approx(out.extras["r_dot"], rel=1e-9, abs=1e-9)
        if actuation is Actuation.UNDER:
            assert out.tau_v == 0.0
        # z_w is the course-rate error: r + beta_dot - A1
        assert st.r + out.beta_dot - out.extras["A1"] == pytest.approx(out.extras["z_w"], abs=1e-12)


def test_geometry_matches_path_point_and_differences():
    for path in (SINUSOID, PolynomialPath(*S_PATH_TABLE_5_2), Circle(radius_m=7.0)):
        for tau in (0.3, 4.0, 17.5):
            x, y, psi, ub, wb, ubp, wbp, ubpp = _geometry(path, tau)
            p = path.point(tau)
            assert (x, y, psi, ub, wb) == pytest.approx(
                (float(p.x), float(p.y), float(p.psi), float(p.ubar), float(p.wbar)), rel=1e-12)
            assert (ubp, wbp) == pytest.approx((float(p.ubar_p), float(p.wbar_p)), rel=1e-9, abs=1e-12)
            h = 1e-4
            ubpp_num = (float(path.point(tau + h).ubar_p) - float(path.point(tau - h).ubar_p)) / (2 * h)
            assert ubpp == pytest.approx(ubpp_num, rel=1e-5, abs=1e-8)


def test_target_start_options():
    st = VehicleState(*CASE2_START)
    ref = Reference(t=0.0, tau_d=3.0, tau_d_dot=1.0)
    assert AUVPathTracking(SIRENE).init_memory(st, SINUSOID, ref).tau == 3.0
    near = AUVPathTracking(SIRENE, target_start=TargetStart.NEAREST).init_memory(st, SINUSOID, ref)
    d = distance_to_path(SINUSOID, [st.x], [st.y], tau0=-10.0)[0]
    p = SINUSOID.position(near.tau)
    assert math.hypot(p[0] - st.x, p[1] - st.y) == pytest.approx(d, abs=1e-3)


def test_lyapunov_value_known_answer():
    g = AUVPTGains(variant=THESIS, lam=0.25, gamma=2.0, k_tau=0.5)
    # (1-0.25)(9 + 16 + 1/2)/2 + 0.25 * 0.5 * 4 / 2
    assert lyapunov_kinematic(3.0, 4.0, 1.0, 2.0, 0.0, g) == pytest.approx(0.75 * 25.5 / 2 + 0.25)


# --- validation ---------------------------------------------------------------------------
@pytest.mark.parametrize("lam", [0.0, 1.0, -0.1, 1.5, float("nan")])
def test_lambda_outside_open_interval_is_refused(lam):
    with pytest.raises(ValueError, match=r"lam \(lambda\).*\(0, 1\)"):
        AUVPTGains(variant=THESIS, lam=lam)


@pytest.mark.parametrize("name", ["k_x", "k_psi", "gamma", "k_tau", "k_v", "k_vt", "k_w",
                                  "k_beta", "k_transition", "vt1", "vt_floor", "vt_floor_width",
                                  "course_rate_max"])
def test_negative_gain_is_refused_by_name(name):
    with pytest.raises(ValueError, match=rf"^{name}: expected .*got -0\.5"):
        AUVPTGains(variant=THESIS, **{name: -0.5})


def test_zero_kv_allowed_zero_kx_refused_and_speed_order():
    assert AUVPTGains(variant=THESIS, k_v=0.0).k_v == 0.0
    with pytest.raises(ValueError, match=r"^k_x: expected a finite value > 0, got 0"):
        AUVPTGains(variant=THESIS, k_x=0.0)
    with pytest.raises(ValueError, match=r"^vt2: expected a value > vt1"):
        AUVPTGains(variant=THESIS, vt1=1.0, vt2=0.5)


def test_non_stern_dominant_model_is_refused():
    bow = SIRENE.with_changes(Y_vdot=-200.0, name="bow-dominant")   # m_v 4200 < m_u 4290
    with pytest.raises(NotSternDominantError, match="bow-dominant.*not stern-dominant"):
        AUVPathTracking(bow, AUVPTGains(variant=THESIS))
