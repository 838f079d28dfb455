"""Smooth under/fully-actuated transition of the AUV path-following law (5.28)-(5.40).

A speed ramp 0.2 -> 2 m/s on the S-path with TRANSITION actuation on the SIRENE plant:
no command jumps (largest change of each force per control period, against the jump of
a hard FULL -> UNDER switch on the same run), tau_v exactly 0 above vt2 and small just
below, bounded path error. Full actuation at low speed keeps beta at beta_d while the
vehicle follows the S-path's tight turns. Unit checks: TRANSITION equals FULL below vt1
and UNDER above vt2, and the commands are continuous in speed across vt2.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.auv_pf import AUVPathFollowing, AUVPFGains, AUVPFMemory, YawRateLaw
from autopilot.law_variant import LawVariant
from autopilot.models import SIRENE
from autopilot.paths import PolynomialPath, S_PATH_TABLE_5_2
from autopilot.transition import Actuation, Blend
from autopilot.types import Reference, VehicleState
from vehicle_sim.plant import derivatives, rk4_step

DT_CTRL = 0.02      # s, 50 Hz autopilot (zero-order hold)
DT_PHYS = 0.01      # s, RK4 plant
T_RUN = 120.0       # s
X0 = (0.0, 1.0, 0.5, 0.2, 0.0, 0.0)     # 1 m off the S-path's start, 0.2 m/s


def s_path() -> PolynomialPath:
    return PolynomialPath(*S_PATH_TABLE_5_2, tau_range=(0.0, 200.0))


def ramp(t: float, t0: float = 10.0, t1: float = 90.0, a: float = 0.2, b: float = 2.0):
    """u_d rising from a to b m/s between t0 and t1 (half cosine): (u_d, u_d_dot, u_d_ddot)."""
    if t <= t0:
        return a, 0.0, 0.0
    if t >= t1:
        return b, 0.0, 0.0
    w = math.pi / (t1 - t0)
    ph = w * (t - t0)
    return (a + (b - a) * 0.5 * (1.0 - math.cos(ph)), (b - a) * 0.5 * w * math.sin(ph),
            (b - a) * 0.5 * w * w * math.cos(ph))


def run_ramp(pick_controller, T=T_RUN, x0=X0, speed=ramp):
    """Sampled loop; ``pick_controller(vt)`` returns the controller for this period."""
    path = s_path()
    x = np.array(x0, dtype=float)
    n_sub = int(round(DT_CTRL / DT_PHYS))
    mem = AUVPFMemory(0.0)
    rows = []
    for k in range(int(round(T / DT_CTRL))):
        t = k * DT_CTRL
        ud, ud1, ud2 = speed(t)
        vt = math.hypot(x[3], x[4])
        ctl = pick_controller(vt)
        out, mem = ctl.step(VehicleState(*map(float, x)), path,
                            Reference(t=t, u_d=ud, u_d_dot=ud1, u_d_ddot=ud2), mem, DT_CTRL)
        rows.append((t, vt, out.tau_u, out.tau_v, out.tau_r, out.ye, out.psie,
                     out.extras["beta"], out.extras["f"]))
        tau = (out.tau_u, out.tau_v, out.tau_r)
        for _ in range(n_sub):
            x = rk4_step(lambda s: derivatives(SIRENE, s, tau), x, DT_PHYS)
        assert np.all(np.isfinite(x)), f"diverged at t = {t}"
    cols = np.array(rows)
    return {name: cols[:, i] for i, name in enumerate(
        ("t", "vt", "tau_u", "tau_v", "tau_r", "ye", "psie", "beta", "f"))}


def max_steps(run):
    """Largest change of (tau_u, tau_v, tau_r) over one control period."""
    return tuple(float(np.max(np.abs(np.diff(run[k])))) for k in ("tau_u", "tau_v", "tau_r"))


@pytest.fixture(scope="module")
def hard_switch():
    """FULL below (vt1 + vt2)/2 = 0.75 m/s, UNDER above: the switch the blend replaces."""
    full = AUVPathFollowing(SIRENE, AUVPFGains(variant=THESIS, blend=Blend.ARCSINE, actuation=Actuation.FULL, yaw_rate_law=YawRateLaw.CASCADE))
    under = AUVPathFollowing(SIRENE, AUVPFGains(variant=THESIS, blend=Blend.ARCSINE, actuation=Actuation.UNDER, yaw_rate_law=YawRateLaw.CASCADE))
    return run_ramp(lambda vt: full if vt < 0.75 else under)


THESIS = LawVariant.THESIS   # the literal law and its arcsine blend (5.38): the thesis

# Stated bounds per law (N, N, N m per 0.02 s period). Measured on this run: CASCADE
# (5.21): 84 N, 16 N, 88 N m; LYAPUNOV (5.12): 85 N, 13 N, 874 N m, the tau_r figure being
# a fast yaw transient at 1.2 m/s, underactuated (f = 1), not at the transition.
# Hard switch at 0.75 m/s: tau_v jumps 372 N and tau_r 17.5 kN m.
STEP_BOUNDS = {YawRateLaw.CASCADE: (120.0, 25.0, 150.0),
               YawRateLaw.LYAPUNOV: (120.0, 25.0, 1200.0)}


@pytest.fixture(scope="module", params=[YawRateLaw.CASCADE, YawRateLaw.LYAPUNOV],
                ids=["cascade", "lyapunov"])
def blended(request):
    ctl = AUVPathFollowing(SIRENE, AUVPFGains(variant=THESIS, blend=Blend.ARCSINE, actuation=Actuation.TRANSITION,
                                              yaw_rate_law=request.param))
    return request.param, run_ramp(lambda vt: ctl)


def test_ramp_crosses_the_band(blended):
    law, run = blended
    g = AUVPFGains(variant=THESIS, blend=Blend.ARCSINE)
    assert run["vt"][0] < g.vt1_m_s and run["vt"][-1] > 1.9
    assert run["f"][0] == 0.0 and run["f"][-1] == 1.0
    inside = (run["vt"] > g.vt1_m_s) & (run["vt"] < g.vt2_m_s)
    assert inside.sum() * DT_CTRL > 10.0           # > 10 s spent blending
    assert np.all(np.diff(run["f"][run["t"] > 10.0]) > -0.02)   # f follows the rising speed


def test_no_command_jumps(blended, hard_switch):
    law, run = blended
    du, dv, dr = max_steps(run)
    bu, bv, br = STEP_BOUNDS[law]
    assert du <= bu and dv <= bv and dr <= br, (law, du, dv, dr)
    hu, hv, hr = max_steps(hard_switch)
    assert hv > 300.0 and hr > 1.0e4                # the hard switch does jump
    assert dv <= 0.1 * hv and dr <= 0.1 * hr


def test_tau_v_fades_to_zero_at_vt2(blended):
    law, run = blended
    vt2 = AUVPFGains(variant=THESIS, blend=Blend.ARCSINE).vt2_m_s
    above = run["vt"] >= vt2
    assert above.sum() > 1000
    assert np.all(run["tau_v"][above] == 0.0)
    peak = np.max(np.abs(run["tau_v"]))
    assert peak > 200.0                              # the sway thruster did work (~320 N)
    # tau_v = (1 - f) tau_v2 with tau_v2 bounded, and 1 - f ~ sqrt(vt2 - vt) (5.38)
    assert np.all(np.abs(run["tau_v"]) <= (1.0 - run["f"]) * 1000.0)
    near = (run["vt"] >= vt2 - 0.002) & (run["vt"] < vt2)
    assert near.any()
    assert np.max(np.abs(run["tau_v"][near])) <= 0.1 * peak   # measured 20-23 N of 320 N
    last = np.flatnonzero(run["vt"] < vt2)[-1]
    assert abs(run["tau_v"][last]) <= 20.0                     # measured 16 N / 13 N


def test_path_error_stays_bounded(blended):
    law, run = blended
    assert np.max(np.abs(run["ye"])) <= 1.1          # starts 1 m off
    assert np.max(np.abs(run["ye"][run["t"] > 30.0])) <= 0.5     # measured 0.32 / 0.26 m
    assert abs(run["ye"][-1]) < 0.01 and abs(run["psie"][-1]) < 0.01


# ---------------------------------------------------------------------------------------
# Full actuation at low speed
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("beta_d", [0.0, 0.1])
def test_full_actuation_low_speed_holds_beta(beta_d):
    """FULL at 0.3 m/s along the whole S-path, tight turns included: beta -> beta_d and
    the path is followed (measured late |ye| 2e-3 m). Underactuated, the same run at 50 Hz
    diverges at t = 49.5 s on SIRENE (1 - m_u/m_v = 0.0046)."""
    ctl = AUVPathFollowing(SIRENE, AUVPFGains(variant=THESIS, blend=Blend.ARCSINE, actuation=Actuation.FULL, beta_d=beta_d))
    run = run_ramp(lambda vt: ctl, T=220.0, x0=(0.0, 3.0, 0.5, 0.3, 0.0, 0.0),
                   speed=lambda t: (0.3, 0.0, 0.0))
    settled = run["t"] > 40.0
    assert np.max(np.abs(run["beta"][settled] - beta_d)) < 0.01   # measured 1.7e-4 rad
    late = run["t"] > 160.0
    assert np.max(np.abs(run["ye"][late])) < 0.05
    assert np.max(np.abs(run["psie"][late])) < 0.01
    assert np.all(run["f"] == 0.0)


# ---------------------------------------------------------------------------------------
# Unit checks of the blend
# ---------------------------------------------------------------------------------------
def _outputs(actuation, vt, beta=0.2):
    ctl = AUVPathFollowing(SIRENE, AUVPFGains(variant=THESIS, blend=Blend.ARCSINE, actuation=actuation))
    st = VehicleState(3.0, 8.0, 0.9, vt * math.cos(beta), vt * math.sin(beta), 0.05)
    out, _ = ctl.step(st, s_path(), Reference(u_d=1.0, u_d_dot=0.01), AUVPFMemory(12.0), DT_CTRL)
    return out


@pytest.mark.parametrize("vt, same_as", [(0.3, Actuation.FULL), (0.5, Actuation.FULL),
                                          (1.0, Actuation.UNDER), (1.7, Actuation.UNDER)])
def test_transition_equals_full_and_under_outside_the_band(vt, same_as):
    blend = _outputs(Actuation.TRANSITION, vt)
    pure = _outputs(same_as, vt)
    for name in ("tau_u", "tau_v", "tau_r", "r_cmd", "beta_dot", "lyapunov"):
        assert getattr(blend, name) == pytest.approx(getattr(pure, name), rel=1e-12, abs=1e-12), name
    assert blend.extras["beta_ddot"] == pytest.approx(pure.extras["beta_ddot"], rel=1e-12, abs=1e-12)


def test_commands_continuous_in_speed_across_the_band_ends():
    """At a fixed pose, the commands on either side of vt1 and vt2 differ by O(sqrt(eps)).

    The arcsine factor (5.38) has an infinite slope at the band's ends, so continuity is
    of the square-root kind: shrinking the gap from 1e-4 to 1e-8 of the speed shrinks the
    difference about 100 times (a jump would not shrink).
    """
    g = AUVPFGains(variant=THESIS, blend=Blend.ARCSINE)
    for edge in (g.vt1_m_s, g.vt2_m_s):
        gaps = {}
        for eps in (1e-4, 1e-8):
            lo = _outputs(Actuation.TRANSITION, edge * (1.0 - eps))
            hi = _outputs(Actuation.TRANSITION, edge * (1.0 + eps))
            gaps[eps] = [abs(getattr(hi, k) - getattr(lo, k)) for k in ("tau_u", "tau_v", "tau_r")]
            sizes = [max(abs(getattr(hi, k)), abs(getattr(lo, k)), 100.0)
                     for k in ("tau_u", "tau_v", "tau_r")]
        for big, small, size in zip(gaps[1e-4], gaps[1e-8], sizes):
            assert small <= 0.02 * big + 1e-9 * size, (edge, gaps)
            assert small <= 2e-3 * size, (edge, gaps, sizes)
