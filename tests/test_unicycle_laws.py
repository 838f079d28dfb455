"""Unicycle control laws of thesis ch. 4 (autopilot.unicycle): Lyapunov invariants on
seeded random starts, exact alpha-dot, and the thesis's simulation cases (Fig. 1.12,
4.6, 4.7-4.10) as quantitative checks.

Two closed loops are used:

- continuous time: the controller is evaluated as a vector field (``step`` with
  ``dt = 0`` gives ``u_cmd, r_cmd``, ``F, N`` and ``extras['tau_dot']``,
  ``extras['w_tau_dot']``) and the augmented state (pose, [u, r,] tau, w_tau) is
  integrated with RK4, so a Lyapunov function must not increase up to RK4 error;
- sampled (the onboard loop): control every ``dt`` with zero-order hold, ``step``
  integrating the virtual target; the kinematic plant moves on exact arcs with
  ``u := u_cmd``, ``r := r_cmd``, the dynamic plant is ``vehicle_sim.plant`` with
  ``UNICYCLE_CH4`` (m = 1 kg, I = 1 kg m^2) and RK4.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.models import UNICYCLE_CH4
from autopilot.paths import Sinusoid, StraightLine
from autopilot.types import Reference, VehicleState
from autopilot.unicycle import (
    SurgeLaw,
    TauLaw,
    UnicyclePF,
    UnicyclePFGains,
    UnicyclePFMemory,
    UnicyclePT,
    UnicyclePTGains,
    UnicyclePTMemory,
    UnicycleTT,
    UnicycleTTGains,
    UnicycleTTMemory,
    Variant,
)
from vehicle_sim.plant import derivatives, rk4_step

INF = math.inf
NO_LIMITS = dict(u_min_m_s=-INF, u_max_m_s=INF, r_max_rad_s=INF)
THESIS = Variant.THESIS    # the laws as printed (the default BOUNDED: tests/test_robust_coord.py)
SEEDS = range(10)
SINUSOID = Sinusoid()      # Fig. 1.12 / 4.7: x = tau, y = -6 + 6 cos(0.04 pi tau)
LINE = StraightLine()      # Fig. 4.6: x = tau, y = 0


# --------------------------------------------------------------------------------------
# Closed-loop helpers
# --------------------------------------------------------------------------------------
def _memory(ctrl, tau: float, w: float):
    if isinstance(ctrl, UnicycleTT):
        return UnicycleTTMemory()
    if isinstance(ctrl, UnicyclePF):
        return UnicyclePFMemory(tau)
    return UnicyclePTMemory(tau, w)


def _ref(t, tau_d0, tdd, ud):
    return Reference(t=t, u_d=ud, tau_d=tau_d0 + tdd * t, tau_d_dot=tdd)


def _kin_field(ctrl, path, tau_d0, tdd, ud):
    """Kinematic closed loop, state [x, y, psi, tau, w_tau]; u := u_cmd, r := r_cmd.

    The measured u passed to the law is u_d (PF's s_dot uses the measured u, and in the
    kinematic loop u = u_cmd = u_d); TT and PT commands do not depend on measured u, r.
    """
    def f(z, t):
        x, y, psi, tau, w = z
        out, _ = ctrl.step(VehicleState(x, y, psi, ud, 0.0, 0.0), path,
                           _ref(t, tau_d0, tdd, ud), _memory(ctrl, tau, w), 0.0)
        zd = np.array([out.u_cmd * math.cos(psi), out.u_cmd * math.sin(psi), out.r_cmd,
                       out.extras.get("tau_dot", 0.0), out.extras.get("w_tau_dot", 0.0)])
        return zd, out
    return f


def _dyn_field(ctrl, path, tau_d0, tdd, ud):
    """Dynamic closed loop, state [x, y, psi, u, v, r, tau, w_tau], plant = UNICYCLE_CH4."""
    def f(z, t):
        st = VehicleState(*z[:6])
        out, _ = ctrl.step(st, path, _ref(t, tau_d0, tdd, ud), _memory(ctrl, z[6], z[7]), 0.0)
        zd = np.empty(8)
        zd[:6] = derivatives(UNICYCLE_CH4, np.asarray(z[:6]), (out.tau_u, 0.0, out.tau_r))
        zd[6] = out.extras.get("tau_dot", 0.0)
        zd[7] = out.extras.get("w_tau_dot", 0.0)
        return zd, out
    return f


def _rk4_run(field, z0, duration, dt):
    """RK4 on the continuous closed loop; returns the ControlOutput at every step."""
    z = np.array(z0, dtype=float)
    outs = []
    for k in range(int(round(duration / dt)) + 1):
        t = k * dt
        k1, out = field(z, t)
        outs.append(out)
        k2, _ = field(z + 0.5 * dt * k1, t + 0.5 * dt)
        k3, _ = field(z + 0.5 * dt * k2, t + 0.5 * dt)
        k4, _ = field(z + dt * k3, t + dt)
        z = z + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return outs


def _kin_sim(ctrl, path, pose0, tdd, duration, dt, ud=0.0, u0=1.0, r0=0.0):
    """Sampled kinematic loop (thesis's kinematics-stage cases): u := u_cmd, r := r_cmd
    held over dt, exact unicycle arcs. Rows: t, x, y, psi, u, r, dist to TT target,
    tau_dot."""
    x, y, psi = pose0
    u, r = u0, r0
    mem = ctrl.init_memory(VehicleState(x, y, psi, u, 0.0, r), path, _ref(0.0, 0.0, tdd, ud))
    rows = []
    for k in range(int(round(duration / dt)) + 1):
        t = k * dt
        ref = _ref(t, 0.0, tdd, ud)
        out, mem = ctrl.step(VehicleState(x, y, psi, u, 0.0, r), path, ref, mem, dt)
        p = path.point(ref.tau_d)
        rows.append((t, x, y, psi, u, r, math.hypot(x - float(p.x), y - float(p.y)),
                     out.extras.get("tau_dot", tdd)))
        u, r = out.u_cmd, out.r_cmd
        if abs(r) > 1e-12:
            x += u / r * (math.sin(psi + r * dt) - math.sin(psi))
            y -= u / r * (math.cos(psi + r * dt) - math.cos(psi))
        else:
            x += u * dt * math.cos(psi)
            y += u * dt * math.sin(psi)
        psi += r * dt
    return np.array(rows)


def _dyn_sim(ctrl, path, state0, tdd, duration, dt, ud=0.0, substeps=2):
    """Sampled dynamic loop: F, N held over dt; plant RK4 with dt/substeps.
    Rows: t, x, y, psi, u, v, r, dist to TT target, tau_dot, F, N."""
    z = np.array(state0, dtype=float)
    mem = ctrl.init_memory(VehicleState(*z), path, _ref(0.0, 0.0, tdd, ud))
    rows = []
    h = dt / substeps
    for k in range(int(round(duration / dt)) + 1):
        t = k * dt
        ref = _ref(t, 0.0, tdd, ud)
        out, mem = ctrl.step(VehicleState(*z), path, ref, mem, dt)
        p = path.point(ref.tau_d)
        rows.append((t, *z, math.hypot(z[0] - float(p.x), z[1] - float(p.y)),
                     out.extras.get("tau_dot", tdd), out.tau_u, out.tau_r))
        tau = (out.tau_u, 0.0, out.tau_r)
        for _ in range(substeps):
            z = rk4_step(lambda s: derivatives(UNICYCLE_CH4, s, tau), z, h)
    return np.array(rows)


def _distance_to_path(path, xs, ys, tau_lo, tau_hi, spacing=0.05):
    """Distance of each (x, y) to a densely sampled polyline of the path."""
    taus = np.arange(tau_lo, tau_hi + spacing, spacing)
    P = path.position(taus).T                      # (n, 2)
    A, B = P[:-1], P[1:]
    AB = B - A
    L2 = np.einsum("ij,ij->i", AB, AB)
    out = np.empty(len(xs))
    for i, (x, y) in enumerate(zip(xs, ys)):
        q = np.array([x, y])
        s = np.clip(np.einsum("ij,ij->i", q - A, AB) / L2, 0.0, 1.0)
        proj = A + s[:, None] * AB
        out[i] = np.sqrt(np.min(np.sum((proj - q) ** 2, axis=1)))
    return out


def _first_time_below_for_good(t, err, bound):
    """Earliest time after which err stays below bound (inf if never)."""
    bad = np.nonzero(err >= bound)[0]
    if len(bad) == 0:
        return float(t[0])
    if bad[-1] + 1 >= len(t):
        return INF
    return float(t[bad[-1] + 1])


# --------------------------------------------------------------------------------------
# Kinematic laws: Lyapunov functions on seeded random starts (no limits)
# --------------------------------------------------------------------------------------
def _random_start(seed, radius):
    rng = np.random.default_rng(seed)
    tau_d0 = float(rng.uniform(0.0, 50.0))
    p = SINUSOID.point(tau_d0)
    ang = rng.uniform(-math.pi, math.pi)
    rad = rng.uniform(0.3, radius)
    x, y = float(p.x) + rad * math.cos(ang), float(p.y) + rad * math.sin(ang)
    psi = float(rng.uniform(-math.pi, math.pi))
    return tau_d0, x, y, psi


@pytest.mark.parametrize("seed", SEEDS)
def test_tt_4_4_lyapunov_nonincreasing(seed):
    """(4.4): V = (xe^2+ye^2+th_e^2)/2 never increases (RK4 tolerance 1e-9 V0) and
    falls below 1e-4 V0 within 20 s, on the sinusoid with taud_dot = 1."""
    tau_d0, x, y, psi = _random_start(seed, 4.0)
    ctrl = UnicycleTT(UNICYCLE_CH4, UnicycleTTGains(**NO_LIMITS))
    outs = _rk4_run(_kin_field(ctrl, SINUSOID, tau_d0, 1.0, 0.0), [x, y, psi, 0.0, 0.0], 20.0, 0.05)
    V = np.array([o.lyapunov for o in outs])
    start = f"seed {seed}: tau_d0={tau_d0:.3f} x={x:.3f} y={y:.3f} psi={psi:.3f}"
    assert np.max(np.diff(V)) <= 1e-9 * V[0], start
    assert V[-1] < 1e-4 * V[0], start


@pytest.mark.parametrize("tau_law", [TauLaw.STATIC, TauLaw.FILTERED])
@pytest.mark.parametrize("seed", SEEDS)
def test_pt_lyapunov_nonincreasing(seed, tau_law):
    """(4.28) static: V (4.23) never increases; (4.38) filtered: the thesis proves
    (4.37) for the augmented V_F = V + w_tau^2/(2 lambda mu) (4.34), which is what is
    asserted (``lyapunov`` carries V_F for that law). Tolerance 1e-9 V0 (RK4), and V
    falls below 1e-2 V0 within 30 s. Starts have V0 < 12.5 so |xe| < 5 m and
    c = 1 - xe d delta/d ye >= 0.2: the c_min floor never acts (asserted)."""
    tau_d0, x, y, psi = _random_start(seed, 3.5)
    gains = UnicyclePTGains(tau_law=tau_law, **NO_LIMITS)
    ctrl = UnicyclePT(UNICYCLE_CH4, gains)
    outs = _rk4_run(_kin_field(ctrl, SINUSOID, tau_d0, 1.0, 0.0), [x, y, psi, tau_d0, 0.0],
                    30.0, 0.05)
    V = np.array([o.lyapunov for o in outs])
    start = f"seed {seed} {tau_law}: tau_d0={tau_d0:.3f} x={x:.3f} y={y:.3f} psi={psi:.3f}"
    assert V[0] < 12.5, start
    assert min(o.extras["c"] for o in outs) > 0.2, start
    assert np.max(np.diff(V)) <= 1e-9 * V[0], start
    assert V[-1] < 1e-2 * V[0], start


@pytest.mark.parametrize("seed", SEEDS)
def test_pf_4_11_lyapunov_cascade(seed):
    """(4.11) is a cascade (the thesis proves it by LaSalle, not by one strict V):

    - V1 = (psi_e - delta)^2/2 decays exactly as V1(0) exp(-2 k_theta t) (rel. 1e-6);
    - V2 = (xe^2+ye^2)/2 rises by no more than the coupling
      integral of |u ye (sin psi_e - sin delta)| (trapezoid, + 1e-9);
    - started on the invariant set psi_e = delta, V = V1 + V2 never increases and
      falls below 1e-2 V0 within 60 s.
    u_d = 1 m/s on the sinusoid."""
    tau_d0, x, y, psi = _random_start(seed, 4.0)
    gains = UnicyclePFGains(**NO_LIMITS)
    ctrl = UnicyclePF(UNICYCLE_CH4, gains)
    start = f"seed {seed}: tau_d0={tau_d0:.3f} x={x:.3f} y={y:.3f} psi={psi:.3f}"
    tau0 = ctrl.init_memory(VehicleState(x, y, psi, 1.0), SINUSOID, _ref(0, tau_d0, 1.0, 1.0)).tau
    dt = 0.05
    outs = _rk4_run(_kin_field(ctrl, SINUSOID, tau_d0, 1.0, 1.0), [x, y, psi, tau0, 0.0], 20.0, dt)
    t = dt * np.arange(len(outs))
    V1 = np.array([o.extras["V1"] for o in outs])
    V2 = np.array([o.extras["V2"] for o in outs])
    assert np.max(np.abs(V1 - V1[0] * np.exp(-2.0 * gains.k_theta * t))) <= 1e-6 * max(V1[0], 1e-3), start
    coupling = np.array([abs(o.ye * (math.sin(o.psie) - math.sin(o.extras["delta"]))) for o in outs])
    allowed = 0.5 * dt * (coupling[1:] + coupling[:-1]) + 1e-9
    assert np.all(np.diff(V2) <= allowed), start

    # On the invariant set: heading = path heading + delta at the initial target.
    out0, _ = ctrl.step(VehicleState(x, y, psi, 1.0), SINUSOID, _ref(0, tau_d0, 1.0, 1.0),
                        UnicyclePFMemory(tau0), 0.0)
    psi_g = psi - out0.psie + out0.extras["delta"]
    outs = _rk4_run(_kin_field(ctrl, SINUSOID, tau_d0, 1.0, 1.0), [x, y, psi_g, tau0, 0.0], 60.0, dt)
    V = np.array([o.lyapunov for o in outs])
    assert abs(outs[0].extras["V1"]) < 1e-20, start
    assert np.max(np.diff(V)) <= 1e-9 * V[0], start
    assert V[-1] < 1e-2 * V[0], start


# --------------------------------------------------------------------------------------
# Dynamic stage: backstepping Lyapunov functions and exact alpha-dot
# --------------------------------------------------------------------------------------
DYN_CASES = [
    ("TT 4.4", lambda: UnicycleTT(UNICYCLE_CH4, UnicycleTTGains(variant=THESIS, **NO_LIMITS))),
    ("PT 4.40 static", lambda: UnicyclePT(UNICYCLE_CH4, UnicyclePTGains(variant=THESIS,
                                                                          **NO_LIMITS))),
    ("PT 4.40 filtered", lambda: UnicyclePT(
        UNICYCLE_CH4, UnicyclePTGains(tau_law=TauLaw.FILTERED, variant=THESIS, **NO_LIMITS))),
    ("PT 4.40 tanh 4.32", lambda: UnicyclePT(
        UNICYCLE_CH4, UnicyclePTGains(surge_law=SurgeLaw.TANH, variant=THESIS, **NO_LIMITS))),
]


@pytest.mark.parametrize("name,make", DYN_CASES, ids=[c[0] for c in DYN_CASES])
@pytest.mark.parametrize("seed", range(4))
def test_dynamic_stage_lyapunov_nonincreasing(seed, name, make):
    """Backstepping with m udot = F, I rdot = N (plant UNICYCLE_CH4): V_dyn = V +
    (m z_u^2 + I z_w^2)/2 never increases (tol 1e-9 V0) and falls below 1e-3 V0 in 30 s."""
    tau_d0, x, y, psi = _random_start(seed, 3.0)
    rng = np.random.default_rng(100 + seed)
    u0, r0 = float(rng.uniform(0.3, 1.5)), float(rng.uniform(-0.5, 0.5))
    ctrl = make()
    outs = _rk4_run(_dyn_field(ctrl, SINUSOID, tau_d0, 1.0, 0.0),
                    [x, y, psi, u0, 0.0, r0, tau_d0, 0.0], 30.0, 0.05)
    V = np.array([o.extras["V_dyn"] for o in outs])
    start = f"{name} seed {seed}: tau_d0={tau_d0:.3f} x={x:.3f} y={y:.3f} psi={psi:.3f} u={u0:.3f} r={r0:.3f}"
    assert np.max(np.diff(V)) <= 1e-9 * V[0], start
    assert V[-1] < 1e-3 * V[0], start


@pytest.mark.parametrize("seed", range(4))
def test_pf_dynamic_stage_4_13(seed):
    """(4.13): z_u = u - u_d decays as exp(-k3 t/m) (rel. 1e-6) and the heading part
    V1 + I z_r^2/2 never increases (its rate is -k_theta (psi_e-delta)^2 - k4 z_r^2);
    the vehicle reaches the path (V_kin < 1e-3 V_kin(0)) within 60 s."""
    tau_d0, x, y, psi = _random_start(seed, 3.0)
    rng = np.random.default_rng(200 + seed)
    u0, r0 = float(rng.uniform(0.3, 1.5)), float(rng.uniform(-0.5, 0.5))
    ctrl = UnicyclePF(UNICYCLE_CH4, UnicyclePFGains(**NO_LIMITS))
    tau0 = ctrl.init_memory(VehicleState(x, y, psi, u0), SINUSOID, _ref(0, tau_d0, 1.0, 1.0)).tau
    dt = 0.05
    outs = _rk4_run(_dyn_field(ctrl, SINUSOID, tau_d0, 1.0, 1.0),
                    [x, y, psi, u0, 0.0, r0, tau0, 0.0], 60.0, dt)
    t = dt * np.arange(len(outs))
    start = f"seed {seed}: tau_d0={tau_d0:.3f} x={x:.3f} y={y:.3f} psi={psi:.3f} u={u0:.3f} r={r0:.3f}"
    k3, m, inertia = ctrl.gains.k3, UNICYCLE_CH4.m_u, UNICYCLE_CH4.m_r
    zu = np.array([o.extras["z_u"] for o in outs])
    assert np.max(np.abs(zu - zu[0] * np.exp(-k3 * t / m))) < 1e-6 * max(abs(zu[0]), 1e-3), start
    W = np.array([o.extras["V1"] + 0.5 * inertia * o.extras["z_r"] ** 2 for o in outs])
    assert np.max(np.diff(W)) <= 1e-9 * max(W[0], 1e-6), start
    Vk = np.array([o.lyapunov for o in outs])
    assert Vk[-1] < 1e-3 * Vk[0], start


def _finite_difference_check(ctrl, path, z, t, tau_d0, tdd, ud, h=1e-5):
    """alphadot of the law vs a central difference of its commands along the closed-loop
    vector field (x, y, psi, u, r, tau, w_tau and time advanced together)."""
    field = _dyn_field(ctrl, path, tau_d0, tdd, ud)
    zd, out = field(z, t)
    _, plus = field(z + h * zd, t + h)
    _, minus = field(z - h * zd, t - h)
    fd_u = (plus.u_cmd - minus.u_cmd) / (2 * h)
    fd_r = (plus.r_cmd - minus.r_cmd) / (2 * h)
    return out, fd_u, fd_r


@pytest.mark.parametrize("seed", range(5))
def test_alpha_dot_is_exact(seed):
    """extras['alpha_*_dot'] (dual numbers) equals a central difference along the
    vector field to 1e-5 (relative to 1 + |value|), for TT, PF and both PT laws."""
    tau_d0, x, y, psi = _random_start(seed, 3.0)
    rng = np.random.default_rng(300 + seed)
    u0, r0 = float(rng.uniform(0.3, 1.5)), float(rng.uniform(-0.5, 0.5))
    for ctrl, ud in [
        (UnicycleTT(UNICYCLE_CH4, UnicycleTTGains(**NO_LIMITS)), 0.0),
        (UnicyclePF(UNICYCLE_CH4, UnicyclePFGains(**NO_LIMITS)), 1.0),
        (UnicyclePT(UNICYCLE_CH4, UnicyclePTGains(**NO_LIMITS)), 0.0),
        (UnicyclePT(UNICYCLE_CH4, UnicyclePTGains(tau_law=TauLaw.FILTERED, **NO_LIMITS)), 0.0),
    ]:
        z = np.array([x, y, psi, u0, 0.0, r0, tau_d0 + 0.7, 0.2])
        out, fd_u, fd_r = _finite_difference_check(ctrl, SINUSOID, z, 0.0, tau_d0, 1.0, ud)
        msg = f"{type(ctrl).__name__} seed {seed}: z={z.tolist()}"
        assert abs(out.extras["alpha_r_dot"] - fd_r) < 1e-5 * (1 + abs(fd_r)), msg
        if "alpha_u_dot" in out.extras:
            assert abs(out.extras["alpha_u_dot"] - fd_u) < 1e-5 * (1 + abs(fd_u)), msg


# --------------------------------------------------------------------------------------
# Fig. 4.6: straight line, kinematic stage, TT (4.44) vs PF (4.11) vs PT (4.28)
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fig_4_6():
    """Line x = tau, y = 0, taud_dot = 0.8; start x 20, y -3, psi pi/2, u 1, r 0; limits
    0 <= u <= 1.2 m/s, |r| <= 1.5 pi rad/s (the gains' defaults); Table 4.1 gains.
    TT = PT with k_v = 0 (4.44). PF: u_d = 0.8 m/s, the speed of the scheduled target
    (ubar taud_dot), so that the along-track error "holds" as Fig. 4.6(d) describes
    (with u_d = 1 it would grow without bound)."""
    pose, dt, T = (20.0, -3.0, math.pi / 2), 0.05, 60.0
    return {
        "TT": _kin_sim(UnicyclePT(UNICYCLE_CH4, UnicyclePTGains(k_v=0.0)), LINE, pose, 0.8, T, dt),
        "PF": _kin_sim(UnicyclePF(UNICYCLE_CH4, UnicyclePFGains()), LINE, pose, 0.8, T, dt, ud=0.8),
        "PT": _kin_sim(UnicyclePT(UNICYCLE_CH4, UnicyclePTGains()), LINE, pose, 0.8, T, dt),
        "TT4.4": _kin_sim(UnicycleTT(UNICYCLE_CH4, UnicycleTTGains()), LINE, pose, 0.8, T, dt),
    }


def test_fig_4_6_temporal_convergence(fig_4_6):
    """PF stays > 1 m from the scheduled target (measured 19.3 m, constant); TT (4.44)
    and PT reach < 0.1 m for good (measured: TT from 28.9 s, PT from 39.2 s) and are
    below 0.01 m at 60 s (TT 4e-9 m, PT 1.4e-3 m). PF converges to the line instead:
    |y| < 0.1 m from 25 s, < 0.01 m from 43 s."""
    pf, tt, pt = fig_4_6["PF"], fig_4_6["TT"], fig_4_6["PT"]
    t = pf[:, 0]
    assert np.all(pf[t >= 20.0, 6] > 1.0)
    assert 19.0 < pf[-1, 6] < 19.6
    assert tt[-1, 6] < 1e-6
    assert pt[-1, 6] < 0.01
    t_tt = _first_time_below_for_good(t, tt[:, 6], 0.1)
    t_pt = _first_time_below_for_good(t, pt[:, 6], 0.1)
    assert 27.0 < t_tt < 31.0
    assert 37.0 < t_pt < 41.0
    assert 23.0 < _first_time_below_for_good(t, np.abs(pf[:, 2]), 0.1) < 27.0
    assert np.max(np.abs(pf[t >= 45.0, 2])) < 0.01


def test_fig_4_6_aggressiveness(fig_4_6):
    """TT (4.44)'s peak |r| and overshoot beyond the line exceed PT's, but only by a few
    per cent (measured 2.45 vs 2.39 rad/s, 1.96 vs 1.85 m): with tau(0) = tau_d(0) and
    k_v = 0.6 the PT target runs at most 0.6 m/s faster than the TT target, so it needs
    ~33 s to reach a vehicle 20 m ahead, and both laws stop the vehicle (u = 0) to wait.
    The reference-frame TT (4.4) is the aggressive one: it hits the 1.5 pi rad/s limit
    and overshoots 4.2 m. PF never crosses the line."""
    tt, pt, pf, tt44 = fig_4_6["TT"], fig_4_6["PT"], fig_4_6["PF"], fig_4_6["TT4.4"]
    r_tt, r_pt = np.max(np.abs(tt[:, 5])), np.max(np.abs(pt[:, 5]))
    o_tt, o_pt = np.max(tt[:, 2]), np.max(pt[:, 2])
    assert r_tt > 1.01 * r_pt and 2.3 < r_pt < 2.5
    assert o_tt > 1.04 * o_pt and 1.7 < o_pt < 1.95
    assert np.max(pf[:, 2]) < 1e-3
    assert np.max(np.abs(tt44[:, 5])) == pytest.approx(1.5 * math.pi)
    assert np.max(tt44[:, 2]) > 2.0 * o_tt
    # Both TT and PT are held at the speed limits while they wait and catch up.
    assert np.min(tt[:, 4]) == 0.0 and np.max(tt[:, 4]) == pytest.approx(1.2)
    # The PT target first runs ahead at taud_dot + k_v = 1.4 toward the vehicle.
    assert np.max(pt[:, 7]) == pytest.approx(1.4, abs=1e-6)


# --------------------------------------------------------------------------------------
# Fig. 4.7-4.10: sinusoid, dynamic stage (4.40), Table 4.2
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fig_4_7():
    """(4.40) as printed (Variant.THESIS): the limits clip the kinematic commands only."""
    state0 = [10.0, -15.0, math.pi / 2, 1.0, 0.0, 0.0]
    L = _dyn_sim(UnicyclePT(UNICYCLE_CH4, UnicyclePTGains(variant=THESIS)), SINUSOID, state0,
                 1.0, 100.0, 0.05)
    Lf = _dyn_sim(UnicyclePT(UNICYCLE_CH4, UnicyclePTGains(u_max_m_s=1.3, variant=THESIS)),
                  SINUSOID, state0, 1.0, 100.0, 0.05)
    return L, Lf


def test_fig_4_7_convergence(fig_4_7):
    """Path error (distance to the path) < 0.06 m after 10 s and < 1e-3 m after 20 s
    (measured 0.056, 0.0006). Tracking error (distance to the TT target) < 0.16 m
    after 20 s (measured 0.145) but only < 0.12 m after 40 s (0.115): on this sinusoid
    the TT target moves at ubar taud_dot up to sqrt(1 + (0.24 pi)^2) = 1.252 m/s, above
    the 1.2 m/s limit, so the vehicle falls back twice per wavelength. With u_max
    1.3 m/s the tracking error is < 0.005 m after 40 s (measured 0.002)."""
    L, Lf = fig_4_7
    t = L[:, 0]
    dpath = _distance_to_path(SINUSOID, L[:, 1], L[:, 2], -5.0, 120.0)
    assert np.max(dpath[t >= 10.0]) < 0.06
    assert np.max(dpath[t >= 20.0]) < 1e-3
    track = L[:, 7]
    assert np.max(track[t >= 20.0]) < 0.16
    assert 0.1 < np.max(track[t >= 40.0]) < 0.12
    assert np.max(Lf[t >= 40.0, 7]) < 0.005
    # The speed a TT target needs here.
    ub = SINUSOID.point(np.linspace(0.0, 50.0, 2001)).ubar
    assert np.max(ub) == pytest.approx(math.hypot(1.0, 6.0 * 0.04 * math.pi), rel=1e-6)


def test_fig_4_8_pt_target_speeds_up_then_slows(fig_4_7):
    """Fig. 4.8: the PT target first speeds up (taudot = taud_dot + k_v = 1.6 while the
    vehicle, 10 m ahead, is far), then slows well below taud_dot (min 0.44 near 6 s)
    and settles on taud_dot (|taudot - 1| < 0.03 after 20 s)."""
    L, _ = fig_4_7
    t, td = L[:, 0], L[:, 8]
    early = t <= 2.0
    assert np.min(td[early]) > 1.5 and np.max(td[early]) == pytest.approx(1.6, abs=1e-3)
    i_min = int(np.argmin(td))
    assert 4.0 < t[i_min] < 9.0 and td[i_min] < 0.5
    assert np.max(np.abs(td[t >= 20.0] - 1.0)) < 0.03


def test_fig_4_10_control_effort(fig_4_7):
    """The forces settle: |F|, |N| < 0.1 after 20 s; the largest force is the initial
    F = m alphadot_u + xe - k3 z_u ~ xe(0) = 15 N, which drives the actual surge far
    above the kinematic limit (measured peak u 8.7 m/s): the limits act on the
    kinematic commands only, and (4.40)'s cross term xe is not limited."""
    L, _ = fig_4_7
    t = L[:, 0]
    assert np.max(np.abs(L[t >= 20.0, 9])) < 0.1
    assert np.max(np.abs(L[t >= 20.0, 10])) < 0.1
    assert L[0, 9] == pytest.approx(15.0 + 0.2, abs=1e-6)   # xe(0) - k3 (u(0) - 1.2)
    assert 8.0 < np.max(L[:, 4]) < 9.5


# --------------------------------------------------------------------------------------
# Fig. 1.12: sinusoid, TT (4.4) vs PF, kinematic stage
# --------------------------------------------------------------------------------------
def test_fig_1_12_tt_vs_pf():
    """Start x 4, y -8, psi pi/2, u 1, r 0, taud_dot = 1; PF keeps u_d = 1 m/s (4.11).
    The figure states no speed limits, so none are applied.

    TT (4.4): temporal error < 0.01 m from 20 s on (measured 7e-4 m at 20 s).
    PF: reaches the path (< 0.02 m after 40 s, < 0.002 m after 60 s; measured
    0.011, 0.0012) but its temporal error does not
    converge. The vehicle starts 4 m ahead of the TT target, which moves along the path
    at ubar >= 1 m/s (mean 1.13 m/s over a wavelength) while PF keeps 1 m/s: the target
    passes the vehicle near t = 40 s (measured minimum 0.018 m) and then draws away at
    ~0.13 m/s (measured 2.0 m at 60 s, 10.6 m at 120 s). So the thesis's "always stays
    behind" holds from 40 s on, not from the start, with this initial target."""
    pose = (4.0, -8.0, math.pi / 2)
    tt = _kin_sim(UnicycleTT(UNICYCLE_CH4, UnicycleTTGains(**NO_LIMITS)), SINUSOID, pose, 1.0, 60.0, 0.05)
    pf = _kin_sim(UnicyclePF(UNICYCLE_CH4, UnicyclePFGains(**NO_LIMITS)), SINUSOID, pose, 1.0,
                  120.0, 0.05, ud=1.0)
    t = pf[:, 0]
    assert np.max(tt[tt[:, 0] >= 20.0, 6]) < 0.01
    dpath = _distance_to_path(SINUSOID, pf[:, 1], pf[:, 2], -5.0, 130.0)
    assert np.max(dpath[t >= 40.0]) < 0.02 and np.max(dpath[t >= 60.0]) < 0.002
    i_min = int(np.argmin(pf[:, 6]))
    assert 35.0 < t[i_min] < 45.0
    assert 1.5 < pf[t == 60.0, 6][0] < 2.5
    assert 9.0 < pf[-1, 6] < 12.0
    assert np.all(pf[t >= 80.0, 6] > 4.0)


# --------------------------------------------------------------------------------------
# Small known answers and bad input
# --------------------------------------------------------------------------------------
def test_kv_zero_keeps_pt_target_on_tt_target():
    """k_v = 0 (4.43): taudot = taud_dot, so the PT target stays on the TT target."""
    ctrl = UnicyclePT(UNICYCLE_CH4, UnicyclePTGains(k_v=0.0))
    st = VehicleState(3.0, -2.0, 0.4, 1.0, 0.0, 0.1)
    ref = Reference(t=0.0, tau_d=5.0, tau_d_dot=0.8)
    out, mem = ctrl.step(st, LINE, ref, ctrl.init_memory(st, LINE, ref), 0.05)
    assert mem.tau == pytest.approx(5.0 + 0.8 * 0.05, abs=1e-15)
    assert out.extras["tau_dot"] == 0.8


def test_pt_lyapunov_known_value():
    """V (4.23) by hand: line x = tau, vehicle at (1, 2) heading 0, tau = tau_d = 3:
    xe = 2, ye = -2, th_e = 0, delta = -(pi/2) tanh(-0.2)."""
    ctrl = UnicyclePT(UNICYCLE_CH4, UnicyclePTGains())
    out, _ = ctrl.step(VehicleState(1.0, 2.0, 0.0, 1.0), LINE, Reference(tau_d=3.0, tau_d_dot=1.0),
                       UnicyclePTMemory(3.0), 0.0)
    delta = -(math.pi / 2) * math.tanh(0.1 * -2.0)
    assert (out.xe, out.ye) == pytest.approx((2.0, -2.0))
    assert out.lyapunov == pytest.approx(0.5 * (4.0 + 4.0 + delta**2))
    assert out.extras["delta"] == pytest.approx(delta)


def test_pt_c_factor_and_floor():
    """c = 1 - xe d delta/d ye (module doc): on the line with the PT target 3 m behind
    (xe = -3, ye = 0), d delta/d ye = -theta_a k_delta, so c = 1 - 0.3 pi/2 = 0.529;
    10 m behind it would be negative and is floored at c_min = 0.05."""
    ctrl = UnicyclePT(UNICYCLE_CH4, UnicyclePTGains())
    ref = Reference(tau_d=0.0, tau_d_dot=1.0)
    out, _ = ctrl.step(VehicleState(3.0, 0.0, 0.0, 1.0), LINE, ref, UnicyclePTMemory(0.0), 0.0)
    assert out.xe == pytest.approx(-3.0) and out.extras["c"] == pytest.approx(1.0 - 0.3 * math.pi / 2)
    out, _ = ctrl.step(VehicleState(10.0, 0.0, 0.0, 1.0), LINE, ref, UnicyclePTMemory(0.0), 0.0)
    assert out.extras["c"] == 0.05
    assert math.isfinite(out.r_cmd) and abs(out.r_cmd) <= 1.5 * math.pi


def test_pf_target_starts_at_projection_and_reports_its_tau():
    """PF: the virtual target starts at the nearest path point (xe = 0) and
    path_param = path_param_ref = its tau after the step (tau + s_dot/ubar dt)."""
    ctrl = UnicyclePF(UNICYCLE_CH4, UnicyclePFGains())
    st = VehicleState(5.0, 2.0, 0.0, 1.0)
    ref = Reference(u_d=1.0, tau_d=0.0, tau_d_dot=1.0)
    mem = ctrl.init_memory(st, LINE, ref)
    assert mem.tau == pytest.approx(5.0)
    out, mem2 = ctrl.step(st, LINE, ref, mem, 0.1)
    assert out.xe == pytest.approx(0.0, abs=1e-12) and out.ye == pytest.approx(2.0)
    assert out.path_param == out.path_param_ref == mem2.tau == pytest.approx(5.0 + 0.1)


BAD_GAINS = [
    (UnicycleTTGains, "k1", -1.0), (UnicycleTTGains, "k2", -0.5), (UnicycleTTGains, "k3", -1.0),
    (UnicycleTTGains, "k4", 0.0),
    (UnicyclePFGains, "k_x", -1.5), (UnicyclePFGains, "k_theta", -1.0),
    (UnicyclePFGains, "k_delta", -0.1), (UnicyclePFGains, "theta_a", -0.3),
    (UnicyclePFGains, "theta_a", 2.0), (UnicyclePFGains, "k3", -1.0),
    (UnicyclePTGains, "k_x", -1.5), (UnicyclePTGains, "k_theta", -1.0),
    (UnicyclePTGains, "gamma", -1.0), (UnicyclePTGains, "k_tau", -0.5),
    (UnicyclePTGains, "k_v", -0.6), (UnicyclePTGains, "k3", -1.0), (UnicyclePTGains, "k4", -1.0),
    (UnicyclePTGains, "lambda_f", -2.0), (UnicyclePTGains, "mu", -0.6),
    (UnicyclePTGains, "k_delta", -0.1), (UnicyclePTGains, "c_min", 0.0),
    (UnicyclePTGains, "r_max_rad_s", -1.0), (UnicyclePTGains, "u_max_m_s", -0.5),
    (UnicyclePTGains, "k_x", math.nan),
]


@pytest.mark.parametrize("cls,field,value", BAD_GAINS,
                         ids=[f"{c.__name__}.{f}={v}" for c, f, v in BAD_GAINS])
def test_bad_gains_raise_naming_the_field(cls, field, value):
    with pytest.raises(ValueError, match=rf"^{field}: expected .*got {value!r}"):
        cls(**{field: value})


def test_bad_options_and_dt():
    with pytest.raises(ValueError, match="^tau_law: expected a TauLaw"):
        UnicyclePTGains(tau_law="static")
    with pytest.raises(ValueError, match="^surge_law: expected a SurgeLaw"):
        UnicyclePTGains(surge_law="tanh")
    with pytest.raises(ValueError, match="^variant: expected a Variant"):
        UnicyclePTGains(variant="thesis")
    with pytest.raises(ValueError, match="^u_max_m_s: expected a value > u_min_m_s = 1.0"):
        UnicyclePFGains(u_min_m_s=1.0, u_max_m_s=0.5)
    with pytest.raises(TypeError, match="^k_v: expected a number"):
        UnicyclePTGains(k_v="0.6")
    ctrl = UnicycleTT(UNICYCLE_CH4)
    with pytest.raises(ValueError, match="^dt: expected a finite step >= 0 s, got -0.1"):
        ctrl.step(VehicleState(0, 0, 0, 1), LINE, Reference(), UnicycleTTMemory(), -0.1)
    assert UnicyclePTGains(k_v=0.0).k_v == 0.0     # k_v = 0 is allowed: TT (4.44)


def test_defaults_are_the_thesis_tables():
    """Table 4.1 / 4.2 values and the sec. 4.4 limits."""
    g = UnicyclePTGains()
    assert (g.k_x, g.k_theta, g.gamma, g.k_tau, g.k_v, g.k3, g.k4, g.theta_a, g.k_delta) == (
        1.5, 1.0, 1.0, 0.5, 0.6, 1.0, 1.0, math.pi / 2, 0.1)
    f = UnicyclePFGains()
    assert (f.k_x, f.k_theta, f.theta_a, f.k_delta, f.k3, f.k4) == (1.5, 1.0, math.pi / 2, 0.1, 1.0, 1.0)
    assert (g.u_min_m_s, g.u_max_m_s, g.r_max_rad_s) == (0.0, 1.2, 1.5 * math.pi)
