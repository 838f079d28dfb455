"""AUV path following with LOS guidance and model-based side-slip (thesis sec. 5.1).

Kinds of test: the thesis's case 1 (Fig. 5.5-5.10) on the dynamic SIRENE plant; the
Lyapunov derivative (5.15) checked pointwise against a finite difference along the
closed-loop vector field (this checks every derivative the law computes: beta_dot,
beta_ddot, the implicit rdot of (5.25), the helmsman's Delta_ddot); V2 along the
kinematic closed loop from seeded random starts; well-posedness for SIRENE's
m_u/m_v = 4290/4310; bad models and gains.

Two figures of case 1 are *not* reproduced, and the tests say so (strict xfail, with the
measured numbers): see ``test_case1_peak_side_slip``.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from autopilot.auv_pf import (AUVPathFollowing, AUVPFGains, AUVPFMemory, SideSlip,
                              YawRateLaw)
from autopilot.law_variant import LawVariant
from autopilot.models import SIRENE, AUVParams, NotSternDominantError
from autopilot.paths import PolynomialPath, S_PATH_TABLE_5_2, StraightLine
from autopilot.transition import Actuation, transition_factor
from autopilot.types import Reference, VehicleState
from vehicle_sim.plant import derivatives, rk4_step

THESIS = LawVariant.THESIS   # the literal law: these tests reproduce the thesis

# Case 1 (sec. 5.3): start x 60, y -20, psi pi/2, u 0.1, v 0, r 0, s(0) = 0, u_d = 1.5.
CASE1_X0 = (60.0, -20.0, math.pi / 2, 0.1, 0.0, 0.0)
CASE1_UD = 1.5
CASE1_T = 130.0            # s; the target reaches tau ~ 117 (the path is regular there)
CASE1_SETTLED = 100.0      # s; "after the transient"


def s_path() -> PolynomialPath:
    """The S-path (5.65), Table 5.2; tau in [0, 150] covers a 130 s run at 1.5 m/s."""
    return PolynomialPath(*S_PATH_TABLE_5_2, tau_range=(0.0, 150.0))


def run_sampled(gains, path, x0, T, dt, model=SIRENE, ud=CASE1_UD, tau0=0.0):
    """Sampled-data loop: the controller's step every ``dt`` (zero-order hold) and one
    RK4 step of the plant over the same ``dt``. Returns a dict of arrays."""
    ctl = AUVPathFollowing(model, gains)
    ref = Reference(u_d=ud)
    x = np.array(x0, dtype=float)
    mem = ctl.init_memory(VehicleState(*x), path, ref, tau0=tau0)
    cols = {k: [] for k in ("t", "xe", "ye", "psie", "beta", "V2", "tau_r", "r", "s_dot")}
    for k in range(int(round(T / dt))):
        out, mem = ctl.step(VehicleState(*map(float, x)), path, ref, mem, dt)
        for name, val in (("t", k * dt), ("xe", out.xe), ("ye", out.ye), ("psie", out.psie),
                          ("beta", out.extras["beta"]), ("V2", out.lyapunov),
                          ("tau_r", out.tau_r), ("r", x[5]), ("s_dot", out.extras["s_dot"])):
            cols[name].append(val)
        tau = (out.tau_u, out.tau_v, out.tau_r)
        x = rk4_step(lambda s: derivatives(model, s, tau), x, dt)
        if not np.all(np.isfinite(x)):
            break
    return {k: np.asarray(v) for k, v in cols.items()}


def closed_loop_rhs(ctl, path, ref):
    """Continuous-time closed loop [x, y, psi, u, v, r, tau]: the law evaluated at every
    instant (as in the thesis's simulations), the target's tau a seventh state."""
    def rhs(t, x):
        out, _ = ctl.step(VehicleState(*map(float, x[:6])), path, ref, AUVPFMemory(float(x[6])), 0.0)
        d = derivatives(ctl.model, x[:6], (out.tau_u, out.tau_v, out.tau_r))
        return np.append(d, out.extras["tau_dot"])
    return rhs


# ---------------------------------------------------------------------------------------
# Case 1 on the dynamic plant
# ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def case1_cascade():
    """Case 1 with the thesis's own yaw-rate computation (5.21)-(5.27), sampled at 200 Hz.

    (At 50 or 100 Hz this loop diverges on SIRENE: see the module doc of auv_pf and the
    report; 1 - m_u/m_v = 0.0046 makes the law ask ~0.5-4 MN m of yaw torque.)
    """
    return run_sampled(AUVPFGains(variant=THESIS, yaw_rate_law=YawRateLaw.CASCADE), s_path(), CASE1_X0,
                       CASE1_T, 0.005)


@pytest.fixture(scope="module")
def case1_cascade_zero_bddot():
    return run_sampled(AUVPFGains(variant=THESIS, yaw_rate_law=YawRateLaw.CASCADE,
                                  side_slip=SideSlip.ZERO_BETA_DDOT),
                       s_path(), CASE1_X0, CASE1_T, 0.005)


@pytest.fixture(scope="module")
def case1_lyapunov_ct():
    """Case 1 with (5.12) (the default law), continuous-time closed loop (LSODA).

    No fixed-step sampled loop down to 1 kHz survives this run (the yaw rate reaches
    ~100 rad/s near t = 49 s); the stiff solver resolves it.
    """
    ctl = AUVPathFollowing(SIRENE, AUVPFGains(variant=THESIS))
    path = s_path()
    ref = Reference(u_d=CASE1_UD)
    sol = solve_ivp(closed_loop_rhs(ctl, path, ref), (0.0, CASE1_T), np.append(CASE1_X0, 0.0),
                    method="LSODA", rtol=1e-8, atol=1e-10, dense_output=True, max_step=0.2)
    assert sol.status == 0, sol.message
    t = np.linspace(0.0, CASE1_T, 13001)
    outs = [ctl.step(VehicleState(*map(float, x[:6])), path, ref, AUVPFMemory(float(x[6])), 0.0)[0]
            for x in sol.sol(t).T]
    return {"t": t, "ye": np.array([o.ye for o in outs]), "psie": np.array([o.psie for o in outs]),
            "beta": np.array([o.extras["beta"] for o in outs]),
            "V2": np.array([o.lyapunov for o in outs]),
            "r": sol.sol(t)[5]}


def test_case1_converges_cascade(case1_cascade):
    """Fig. 5.6: the errors converge; Fig. 5.9: the target ends at the vehicle's speed."""
    run = case1_cascade
    late = run["t"] >= CASE1_SETTLED
    assert np.max(np.abs(run["ye"][late])) < 0.05       # measured 5.6e-5 m
    assert np.max(np.abs(run["psie"][late])) < 0.01     # measured 3.8e-5 rad
    assert abs(run["s_dot"][-1] - CASE1_UD) < 0.01      # target speed -> u_d = 1.5 m/s
    # The target first waits for the vehicle ("slow down - wait - speed up", Fig. 5.9).
    assert np.min(run["s_dot"][(run["t"] > 5) & (run["t"] < 40)]) < 0.5


def test_case1_converges_lyapunov_continuous_time(case1_lyapunov_ct):
    """(5.12)-(5.16) on the dynamic plant: converges and V2 (5.13) never increases."""
    run = case1_lyapunov_ct
    late = run["t"] >= CASE1_SETTLED
    assert np.max(np.abs(run["ye"][late])) < 0.05       # measured 3.0e-3 m
    assert np.max(np.abs(run["psie"][late])) < 0.01     # measured 1.3e-3 rad
    dV = np.diff(run["V2"])
    assert np.max(dV) <= 1e-7 * run["V2"][0]            # measured max increment < 0
    assert run["V2"][-1] < 1e-6 * run["V2"][0]


@pytest.mark.xfail(strict=True, reason=(
    "Not reproduced. Thesis: peak side-slip ~0.5 rad. Measured: 0.77 rad (law 5.21, "
    "sampled 200 Hz) and 1.02 rad (law 5.12, continuous time). The S-path's tightest turn "
    "(|cc| = 0.35 1/m at tau = 68.7) takes a steady side-slip of 0.67 rad for SIRENE at "
    "1.5 m/s (m_u u r = d_v(v) v with r = u cc), so a vehicle that follows the path there "
    "exceeds 0.5 rad whatever the law."))
@pytest.mark.parametrize("which", ["case1_cascade", "case1_lyapunov_ct"])
def test_case1_peak_side_slip(which, request):
    run = request.getfixturevalue(which)
    peak = np.max(np.abs(run["beta"]))
    assert 0.3 <= peak <= 0.7


def test_case1_steady_turn_side_slip_explains_the_peak(case1_cascade):
    """The side-slip of a steady turn at the S-path's largest curvature (model only)."""
    path = s_path()
    taus = np.linspace(0.0, 100.0, 10001)
    cc_max = float(np.max(np.abs(path.point(taus).cc)))
    u = CASE1_UD
    r = u * cc_max
    # m_u u r + d_v(v) v = 0 for v < 0: quadratic -Y_vv v^2 ... solved in |v|.
    a, b, c = -SIRENE.Y_vv, -SIRENE.Y_v, -SIRENE.m_u * u * r
    v = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)
    beta_turn = math.atan2(v, u)
    assert 0.34 < cc_max < 0.36
    assert 0.62 < beta_turn < 0.72                       # measured 0.67 rad
    assert np.max(np.abs(case1_cascade["beta"])) > beta_turn


def test_case1_zero_beta_ddot_degrades(case1_cascade, case1_cascade_zero_bddot):
    """Sec. 5.1.3: with beta_ddot = 0 the precision is lost (here: no convergence)."""
    late_m = case1_cascade["t"] >= CASE1_SETTLED
    late_z = case1_cascade_zero_bddot["t"] >= CASE1_SETTLED
    assert late_z.sum() == late_m.sum(), "the beta_ddot = 0 run stopped early (diverged)"
    err_model = np.sqrt(np.mean(case1_cascade["ye"][late_m] ** 2))
    err_zero = np.sqrt(np.mean(case1_cascade_zero_bddot["ye"][late_z] ** 2))
    assert err_zero > 1.0                                # measured: 47 m RMS (it circles)
    assert err_zero / err_model > 1e4                    # measured: 2.4e6


# ---------------------------------------------------------------------------------------
# The Lyapunov function
# ---------------------------------------------------------------------------------------
def _predicted_v2dot(ctl, out, x, path):
    """Right-hand side of (5.15) at the state ``x`` (7 entries, last = tau)."""
    g, L = ctl.gains, ctl.model.length_m
    cc = float(path.point(float(x[6])).cc)
    delta = 2 * L - L * math.tanh(g.k0 * abs(cc))
    vt = math.hypot(x[3], x[4])
    e = out.psie - out.extras["psi_los"]
    z = x[5] - out.extras["r_d"]
    return (-g.k1 * out.xe ** 2 - g.k2 * e ** 2 - g.k3 * z ** 2
            - vt * out.ye ** 2 / math.sqrt(out.ye ** 2 + delta ** 2))


def _fdot_term(ctl, out, x, xdot):
    """z f_dot (beta_dot_under - beta_dot_c): what the transition blend leaves out."""
    g, m = ctl.gains, ctl.model
    u, v, r = x[3], x[4], x[5]
    udot, vdot = xdot[3], xdot[4]
    vt = math.hypot(u, v)
    _, dfdvt = transition_factor(vt, g.vt1_m_s, g.vt2_m_s, g.k_vt)
    vdot_u = -(m.m_u * u * r + m.d_v(v) * v) / m.m_v
    bdot_u = (u * vdot_u - v * udot) / vt ** 2
    bdot_c = -g.k5 * (math.atan2(v, u) - g.beta_d)
    z = r - out.extras["r_d"]
    return z * dfdvt * (u * udot + v * vdot) / vt * (bdot_u - bdot_c)


@pytest.mark.parametrize("actuation", list(Actuation))
def test_v2_derivative_is_5_15(actuation):
    """d/dt V2 along the closed-loop vector field equals (5.15) at seeded random states.

    A central difference of V2 along (plant + law + target) against the formula
    ``-k1 xe^2 - k2 e^2 - vt ye^2/sqrt(ye^2 + Delta^2) - k3 (r - r_d)^2``; tolerance
    1e-5 relative. This checks the model-based beta_dot and beta_ddot, the implicit
    rdot (5.25), the helmsman Delta_ddot, the u_d derivatives and, for TRANSITION,
    the blend (with the f_dot term the blend omits, computed here independently).
    """
    rng = np.random.default_rng(20240515)
    path = PolynomialPath(*S_PATH_TABLE_5_2, tau_range=(-50.0, 200.0))
    ctl = AUVPathFollowing(SIRENE, AUVPFGains(variant=THESIS, actuation=actuation, beta_d=0.05))
    ud0, ud1, ud2 = 1.2, 0.05, -0.01

    def ref_at(t):
        return Reference(t=t, u_d=ud0 + ud1 * t + 0.5 * ud2 * t * t, u_d_dot=ud1 + ud2 * t,
                         u_d_ddot=ud2)

    def evaluate(x, t):
        return ctl.step(VehicleState(*map(float, x[:6])), path, ref_at(t), AUVPFMemory(float(x[6])), 0.0)[0]

    for _ in range(60):
        x = np.array([rng.uniform(-20, 20), rng.uniform(-20, 20), rng.uniform(-3, 3),
                      rng.uniform(0.2, 2.0), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3),
                      rng.uniform(0.0, 80.0)])
        out = evaluate(x, 0.0)
        xdot = np.append(derivatives(SIRENE, x[:6], (out.tau_u, out.tau_v, out.tau_r)),
                         out.extras["tau_dot"])
        h = 1e-6
        numeric = (evaluate(x + h * xdot, h).lyapunov - evaluate(x - h * xdot, -h).lyapunov) / (2 * h)
        predicted = _predicted_v2dot(ctl, out, x, path)
        if actuation is Actuation.TRANSITION:
            predicted += _fdot_term(ctl, out, x, xdot)
        err = abs(numeric - predicted) / (1.0 + abs(predicted))
        assert err < 1e-5, f"state {x.tolist()}: dV2/dt {numeric} vs (5.15) {predicted}"


def test_v2_non_increasing_kinematic_loop():
    """Kinematic closed loop (u := u_cmd, r := r_cmd, sway from (5.10)) from seeded
    random starts: V2 (= V1 here, since r = r_d) never increases.

    Integrated with LSODA (rtol 1e-8); tolerance: no increment between 0.02 s samples
    above 1e-7 V2(0). Note the yaw rates involved: r_cmd reaches ~10^3 rad/s on SIRENE
    while the side-slip is small (1 - m_u/m_v = 0.0046), see the report.
    """
    path = PolynomialPath(*S_PATH_TABLE_5_2, tau_range=(-50.0, 250.0))
    ctl = AUVPathFollowing(SIRENE, AUVPFGains(variant=THESIS))
    ud = 1.5
    ref = Reference(u_d=ud)
    m = SIRENE

    def kin_out(x):
        st = VehicleState(x[0], x[1], x[2], ud, x[3], 0.0)
        mem = AUVPFMemory(x[4])
        first = ctl.step(st, path, ref, mem, 0.0)[0]
        # the measured yaw rate of a kinematic plant is the command itself
        return ctl.step(VehicleState(x[0], x[1], x[2], ud, x[3], first.r_cmd), path, ref, mem, 0.0)[0]

    def rhs(t, x):
        x = [float(a) for a in x]
        out = kin_out(x)
        r, v, psi = out.r_cmd, x[3], x[2]
        vdot = -(m.m_u * ud * r + m.d_v(v) * v) / m.m_v
        return [ud * math.cos(psi) - v * math.sin(psi), ud * math.sin(psi) + v * math.cos(psi),
                r, vdot, out.extras["tau_dot"]]

    rng = np.random.default_rng(7)
    for i in range(3):
        x0 = [rng.uniform(-25, 25), rng.uniform(-25, 25), rng.uniform(-math.pi, math.pi),
              rng.uniform(-0.2, 0.2), 0.0]
        sol = solve_ivp(rhs, (0.0, 40.0), x0, method="LSODA", rtol=1e-8, atol=1e-10,
                        dense_output=True)
        assert sol.status == 0, f"start {x0}: {sol.message}"
        t = np.linspace(0.0, 40.0, 2001)
        V = np.array([kin_out([float(a) for a in sol.sol(tk)]).lyapunov for tk in t])
        assert np.max(np.diff(V)) <= 1e-7 * V[0], f"start {x0}: V2 increased"
        assert V[-1] < 1e-3 * V[0], f"start {x0}: V2 {V[0]} -> {V[-1]}"


# ---------------------------------------------------------------------------------------
# Well-posedness, contract, known answers
# ---------------------------------------------------------------------------------------
def test_well_posed_for_sirene_at_zero_side_slip():
    """beta = 0 is the worst case of (5.25): c = 1 - m_u/m_v = 0.0046 exactly, finite."""
    ctl = AUVPathFollowing(SIRENE, AUVPFGains(variant=THESIS))
    path = s_path()
    ref = Reference(u_d=1.5)
    st = VehicleState(60.0, -20.0, math.pi / 2, 0.1, 0.0, 0.0)
    out, mem = ctl.step(st, path, ref, AUVPFMemory(0.0), 0.01)
    c_min = 1.0 - SIRENE.m_u / SIRENE.m_v
    assert out.extras["c"] == pytest.approx(c_min, rel=1e-12)
    assert c_min == pytest.approx(20.0 / 4310.0)
    for value in (out.tau_u, out.tau_v, out.tau_r, out.r_cmd, out.beta_dot,
                  out.extras["beta_ddot"], out.lyapunov, mem.tau):
        assert math.isfinite(value)
    # c grows with the side-slip and never falls below c_min
    rng = np.random.default_rng(3)
    for _ in range(50):
        u, v = rng.uniform(0.05, 2.0), rng.uniform(-1.5, 1.5)
        o, _ = ctl.step(VehicleState(1.0, 2.0, 0.3, u, v, 0.1), path, ref, AUVPFMemory(5.0), 0.01)
        beta = math.atan2(v, u)
        assert o.extras["c"] == pytest.approx(1.0 - SIRENE.mass_ratio * math.cos(beta) ** 2, rel=1e-12)
        assert o.extras["c"] >= c_min * (1.0 - 1e-12)


def test_well_posed_at_rest_and_barely_stern_dominant():
    """vt = 0 (floored at vt_min) and m_u/m_v = 1 - 1e-6: finite commands, no division blow-up."""
    path = StraightLine()
    ref = Reference(u_d=1.0)
    barely = SIRENE.with_changes(X_udot=SIRENE.Y_vdot + 1e-6 * SIRENE.m_v - 0.0, name="barely")
    assert 0.0 < 1.0 - barely.mass_ratio < 2e-6
    for model in (SIRENE, barely):
        ctl = AUVPathFollowing(model, AUVPFGains(variant=THESIS))
        for st in (VehicleState(0.0, 2.0, 0.2, 0.0, 0.0, 0.0),
                   VehicleState(0.0, -1.0, 0.0, 1.0, 0.0, 0.0),
                   VehicleState(0.0, 0.0, 0.0, 1.0, 0.0, 0.0)):
            out, _ = ctl.step(st, path, ref, AUVPFMemory(0.0), 0.02)
            for value in (out.tau_u, out.tau_v, out.tau_r, out.r_cmd, out.beta_dot, out.lyapunov):
                assert math.isfinite(value), (model.name, st, out)
        # on the path, aligned, at speed: nothing to do
        out, _ = ctl.step(VehicleState(0.0, 0.0, 0.0, 1.0, 0.0, 0.0), path, ref, AUVPFMemory(0.0), 0.02)
        assert out.tau_r == pytest.approx(0.0, abs=1e-9)
        assert out.r_cmd == pytest.approx(0.0, abs=1e-12)


def test_errors_and_outputs_known_answer():
    """Straight line along x: (5.1) and (5.3)-(5.5) by hand; the output contract."""
    L = 5.0
    ctl = AUVPathFollowing(SIRENE, AUVPFGains(variant=THESIS, lookahead_m=L))
    path = StraightLine(start_m=(0.0, 0.0), heading_rad=0.0)
    ref = Reference(u_d=1.5, u_d_dot=0.0)
    st = VehicleState(x=4.0, y=3.0, psi=0.1, u=1.0, v=0.1, r=0.02)
    out, mem = ctl.step(st, path, ref, AUVPFMemory(1.0), 0.01)
    beta = math.atan2(0.1, 1.0)
    assert out.xe == pytest.approx(3.0)
    assert out.ye == pytest.approx(3.0)
    assert out.psie == pytest.approx(0.1 + beta)
    assert out.extras["beta"] == pytest.approx(beta)
    assert out.extras["psi_los"] == pytest.approx(math.atan(-3.0 / (2 * L)))   # cc = 0
    s_dot = 0.5 * 3.0 + math.hypot(1.0, 0.1) * math.cos(0.1 + beta)          # (5.16)
    assert out.extras["s_dot"] == pytest.approx(s_dot)
    assert mem.tau == pytest.approx(1.0 + s_dot * 0.01, abs=1e-4)   # + O(dt^2)
    assert out.path_param == mem.tau == out.path_param_ref
    assert out.u_cmd == 1.5
    assert out.tau_v == 0.0 and out.extras["f"] == 1.0
    # surge law (5.16)
    m = SIRENE
    assert out.tau_u == pytest.approx(m.m_u * (-0.1 * (1.0 - 1.5)) - m.m_v * 0.1 * 0.02 + m.d_u(1.0) * 1.0)
    # r_cmd is the yaw rate at which r = r_d of (5.12): evaluated there, r_d = r
    out2, _ = ctl.step(VehicleState(4.0, 3.0, 0.1, 1.0, 0.1, out.r_cmd), path, ref, AUVPFMemory(1.0), 0.1)
    assert out2.extras["r_d"] == pytest.approx(out.r_cmd, rel=1e-9)
    assert out2.r_cmd == pytest.approx(out.r_cmd, rel=1e-12)
    # the Lyapunov function (5.13)
    e = out.psie - out.extras["psi_los"]
    z = 0.02 - out.extras["r_d"]
    assert out.lyapunov == pytest.approx(0.5 * (9.0 + 9.0 + e * e + z * z))


def test_zero_beta_ddot_option():
    ctl = AUVPathFollowing(SIRENE, AUVPFGains(variant=THESIS, side_slip=SideSlip.ZERO_BETA_DDOT))
    out, _ = ctl.step(VehicleState(2.0, 1.0, 0.4, 1.2, 0.3, 0.1), s_path(), Reference(u_d=1.5),
                      AUVPFMemory(3.0), 0.02)
    assert out.extras["beta_ddot"] == 0.0
    ctl_m = AUVPathFollowing(SIRENE, AUVPFGains(variant=THESIS))
    out_m, _ = ctl_m.step(VehicleState(2.0, 1.0, 0.4, 1.2, 0.3, 0.1), s_path(), Reference(u_d=1.5),
                          AUVPFMemory(3.0), 0.02)
    assert out_m.extras["beta_ddot"] != 0.0
    assert out_m.beta_dot == out.beta_dot        # beta_dot is model-based in both


def test_init_memory():
    ctl = AUVPathFollowing(SIRENE, AUVPFGains(variant=THESIS))
    path = s_path()
    ref = Reference(u_d=1.5)
    assert ctl.init_memory(VehicleState(*CASE1_X0), path, ref, tau0=0.0).tau == 0.0
    assert ctl.init_memory(VehicleState(*CASE1_X0), path, ref, tau0=-5.0).tau == 0.0   # clipped
    p = path.point(20.0)
    mem = ctl.init_memory(VehicleState(float(p.x), float(p.y), 0.0, 1.0), path, ref)
    assert mem.tau == pytest.approx(20.0, abs=1e-6)


# ---------------------------------------------------------------------------------------
# Bad models and gains
# ---------------------------------------------------------------------------------------
def test_not_stern_dominant_refused():
    bow = SIRENE.with_changes(X_udot=-400.0, name="bow")        # m_u 4400 > m_v 4310
    with pytest.raises(NotSternDominantError, match=r"bow.*4400/4310.*m_u/m_v < 1"):
        AUVPathFollowing(bow, AUVPFGains(variant=THESIS))
    equal = SIRENE.with_changes(X_udot=SIRENE.Y_vdot, name="equal")
    with pytest.raises(NotSternDominantError, match="1.0000"):
        AUVPathFollowing(equal)
    with pytest.raises(TypeError, match="model: expected AUVParams"):
        AUVPathFollowing("SIRENE", AUVPFGains(variant=THESIS))
    with pytest.raises(TypeError, match="gains: expected AUVPFGains"):
        AUVPathFollowing(SIRENE, {"k1": 0.5})


@pytest.mark.parametrize("kwargs, exc, pattern", [
    ({"k1": 0.0}, ValueError, r"k1: expected a finite value > 0, got 0.0"),
    ({"k3": -0.1}, ValueError, r"k3: expected a finite value > 0, got -0.1"),
    ({"k0": float("nan")}, ValueError, r"k0: expected a finite value > 0"),
    ({"k2": True}, TypeError, r"k2: expected a number, got bool"),
    ({"k5": "1"}, TypeError, r"k5: expected a number, got str"),
    ({"vt1_m_s": 1.0, "vt2_m_s": 1.0}, ValueError, r"vt2_m_s: expected a value > vt1_m_s = 1.0"),
    ({"k_vt": 0.0}, ValueError, r"k_vt: expected a finite value > 0"),
    ({"beta_d": 1.6}, ValueError, r"beta_d: expected a finite angle with \|beta_d\| < pi/2"),
    ({"lookahead_m": -4.0}, ValueError, r"lookahead_m: expected a finite value > 0, got -4.0"),
    ({"vt_min_m_s": 0.0}, ValueError, r"vt_min_m_s: expected a finite value > 0"),
    ({"side_slip": "model"}, TypeError, r"side_slip: expected a SideSlip member, got 'model'"),
    ({"actuation": "under"}, TypeError, r"actuation: expected an Actuation member"),
    ({"yaw_rate_law": "cascade"}, TypeError, r"yaw_rate_law: expected a YawRateLaw member"),
])
def test_gains_validation(kwargs, exc, pattern):
    with pytest.raises(exc, match=pattern):
        AUVPFGains(**kwargs)


def test_gain_defaults_are_table_5_3():
    g = AUVPFGains(variant=THESIS)
    assert (g.k0, g.k1, g.k2, g.k3, g.k4) == (0.1, 0.5, 0.1, 0.1, 0.1)
    assert g.side_slip is SideSlip.MODEL and g.actuation is Actuation.UNDER
    assert g.yaw_rate_law is YawRateLaw.LYAPUNOV and g.lookahead_m is None
