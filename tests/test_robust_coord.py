"""Issue 10, the unicycle and coordination findings: each reproduced with the law as the
thesis prints it, then the project's default law (docs/coordination-laws.md, "Where the
project departs from the thesis, and why").

1. Unicycle dynamic path tracking (4.40), examples/unicycle_pt_dynamic.toml: as printed the
   surge reaches 8.56 m/s against the 1.2 m/s limit (the limit clips the command only, the
   cross term xe of 4.40 pushes 15 N on the 1 kg robot); Variant.BOUNDED keeps u in
   [0, 1.2] m/s and |r| <= 1.5 pi rad/s in the closed loop.
2. Decentralized path tracking (6.48), ten unicycles at 5 Hz on the dynamic plant: as
   printed the yaw backstepping loop (I = 0.1 kg m^2, k4 = 1) diverges (sampled spectral
   radius 1.24); the rate-aware gains converge; the validator refuses what cannot converge.
3. FRP with global formation feedback (6.33), k_f = 1, W = I: as printed it deadlocks; the
   rate floor converges; the validator refuses the literal law with k_f >= 1.

Runs use the in-process runner (fleet.sim) on the ideal channel.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from autopilot.coordination import FRPFormationPT, FRPGains, OwnState
from autopilot.models import UNICYCLE_CH4, UNICYCLE_CH6
from autopilot.paths import Sinusoid
from autopilot.types import ControlOutput, Reference, VehicleState
from autopilot.unicycle import (TauLaw, UnicyclePF, UnicyclePFGains, UnicyclePT,
                                UnicyclePTGains, UnicyclePTMemory, UnicycleTT,
                                UnicycleTTGains, Variant, sampled_stability)
from fleet.sim import run_mission
from vehicle_sim.mission import MissionError, parse_mission
from vehicle_sim.plant import derivatives, rk4_step

EX = Path(__file__).resolve().parent.parent / "examples"
U_MAX, R_MAX = 1.2, 1.5 * math.pi


def _load(name: str) -> dict:
    data = tomllib.loads((EX / name).read_text())
    data.pop("channel", None)          # the ideal channel
    return data


def _run(data: dict, name: str = "m.toml"):
    return run_mission(parse_mission(data, name))


def _series(res) -> dict:
    return {k: np.asarray(v) for k, v in
            res.summary_extra["fleet"]["coordination"]["series"].items()}


# --------------------------------------------------------------------------------------
# 1. Unicycle dynamic path tracking: the limits hold in the closed loop
# --------------------------------------------------------------------------------------
def test_unicycle_pt_dynamic_example_stays_within_the_limits():
    """Fig. 4.7-4.10's start (10, -15), Table 4.2, 20 Hz. Default (BOUNDED): surge in
    [0.106, 1.2] m/s (measured), |r| 0.53 rad/s, |F| 1.18 N; the error to the PT target
    below 0.08 m after 20 s (0.071: the TT target asks 1.252 m/s on the sinusoid's
    slopes, the PT target waits at u_max/ubar). The literal (4.40) reaches 8.56 m/s and
    -2.36 m/s with 15.2 N."""
    data = _load("unicycle_pt_dynamic.toml")
    tel = _run(data).telemetry
    t = tel["t"]
    assert np.max(tel["u"]) <= U_MAX + 1e-9
    assert np.min(tel["u"]) >= -1e-9
    assert np.max(np.abs(tel["r"])) <= R_MAX
    assert np.max(np.abs(tel["tau_u"])) < 1.25
    e = np.hypot(tel["xe"], tel["ye"])
    assert np.max(e[t >= 20.0]) < 0.08
    assert np.max(np.abs(tel["psie"][t >= 40.0])) < 0.005
    assert tel["dist_target"][-1] < 0.05

    lit = copy.deepcopy(data)
    lit["defaults"]["gains"]["variant"] = "thesis"
    tl = _run(lit).telemetry
    assert 8.5 < np.max(tl["u"]) < 8.6 and np.min(tl["u"]) < -2.0
    assert np.max(np.abs(tl["tau_u"])) == pytest.approx(15.2, abs=1e-6)


def test_unicycle_pt_bounded_tracks_a_feasible_reference():
    """With u_max = 1.3 m/s the TT target's 1.252 m/s is feasible: the bounded law keeps
    u <= 1.3 m/s and the distance to the TT target falls below 0.01 m after 40 s."""
    data = _load("unicycle_pt_dynamic.toml")
    data["defaults"]["gains"]["u_max_m_s"] = 1.3
    tel = _run(data).telemetry
    assert np.max(tel["u"]) <= 1.3 + 1e-9
    assert np.max(tel["dist_target"][tel["t"] >= 40.0]) < 0.01


def _sampled(ctrl, path, z0, tdd, duration, dt, model):
    """Forces held over dt, plant RK4 at dt/2; returns states and outputs."""
    z = np.array(z0, dtype=float)
    ref0 = Reference(t=0.0, u_d=0.8, tau_d=0.0, tau_d_dot=tdd)
    mem = ctrl.init_memory(VehicleState(*z), path, ref0)
    zs = []
    for k in range(int(round(duration / dt))):
        ref = Reference(t=k * dt, u_d=0.8, tau_d=tdd * k * dt, tau_d_dot=tdd)
        out, mem = ctrl.step(VehicleState(*z), path, ref, mem, dt)
        tau = (out.tau_u, 0.0, out.tau_r)
        for _ in range(2):
            z = rk4_step(lambda s: derivatives(model, s, tau), z, 0.5 * dt)
        zs.append(z.copy())
    return np.array(zs)


LAWS = [("TT", lambda v: UnicycleTT(UNICYCLE_CH4, UnicycleTTGains(variant=v))),
        ("PF", lambda v: UnicyclePF(UNICYCLE_CH4, UnicyclePFGains(variant=v))),
        ("PT", lambda v: UnicyclePT(UNICYCLE_CH4, UnicyclePTGains(variant=v))),
        ("PT filtered", lambda v: UnicyclePT(UNICYCLE_CH4, UnicyclePTGains(
            variant=v, tau_law=TauLaw.FILTERED)))]


@pytest.mark.parametrize("name,make", LAWS, ids=[n for n, _ in LAWS])
@pytest.mark.parametrize("seed", range(3))
def test_bounded_laws_hold_speed_and_yaw_rate_limits(seed, name, make):
    """Seeded starts up to 12 m from the sinusoid, u(0) in [0, 1.2], 20 Hz: the actual u
    stays in [0, 1.2] m/s and |r| <= 1.5 pi rad/s at every sample (the force barrier,
    module doc of autopilot.unicycle), and the robot ends within 0.3 m of its target
    (PT/TT) or of the path (PF)."""
    rng = np.random.default_rng(seed)
    path = Sinusoid()
    x, y = float(rng.uniform(-5, 15)), float(rng.uniform(-18, 6))
    z0 = [x, y, float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(0.0, 1.2)), 0.0,
          float(rng.uniform(-1.0, 1.0))]
    zs = _sampled(make(Variant.BOUNDED), path, z0, 0.8, 60.0, 0.05, UNICYCLE_CH4)
    msg = f"{name} seed {seed}: start {z0}"
    assert np.max(zs[:, 3]) <= U_MAX + 1e-9 and np.min(zs[:, 3]) >= -1e-9, msg
    assert np.max(np.abs(zs[:, 5])) <= R_MAX + 1e-9, msg
    if name == "PF":
        P = path.position(np.linspace(0.0, 120.0, 24001))
        err = float(np.min(np.hypot(P[0] - zs[-1, 0], P[1] - zs[-1, 1])))
    else:
        p = path.point(0.8 * 60.0)
        err = math.hypot(zs[-1, 0] - float(p.x), zs[-1, 1] - float(p.y))
    assert err < 0.3, msg


# --------------------------------------------------------------------------------------
# 2. Decentralized path tracking at 5 Hz
# --------------------------------------------------------------------------------------
def test_sampled_stability_known_answers():
    """The ch. 6 robot (I = 0.1 kg m^2) with Table 4.2 gains: the yaw loop of (4.40) held
    over 0.2 s has spectral radius 1.24 (diverges); rate-aware k4 = min(1, I/dt) = 0.5
    gives 0.32; at 1 Hz even that diverges (radius 4.5). The 1 kg robot at 2 Hz is fine."""
    thesis = UnicyclePTGains(variant=Variant.THESIS)
    msg = sampled_stability(UNICYCLE_CH6, thesis, 0.2)
    assert msg.startswith("the yaw backstepping loop (k4 = 1, I = 0.1) held over 0.2 s (5 Hz) "
                          "has spectral radius 1.24 >= 1 and diverges; expected a control "
                          "rate above 5.5 Hz")
    assert sampled_stability(UNICYCLE_CH6, thesis, 0.1) is None
    assert sampled_stability(UNICYCLE_CH6, UnicyclePTGains(), 0.2) is None
    assert sampled_stability(UNICYCLE_CH6, UnicyclePTGains(), 0.5) is None
    assert "rate-aware k4 = 0.1" in sampled_stability(UNICYCLE_CH6, UnicyclePTGains(), 1.0)
    assert sampled_stability(UNICYCLE_CH4, thesis, 0.5) is None


def _ten_at_5hz(variant: str | None, duration_s: float, rate_hz: float = 5.0):
    data = _load("ch6_circle_10_unicycles.toml")
    data["sim"]["plant"] = "dynamic"
    data["mission"]["duration_s"] = duration_s
    data["formation"].pop("scale")
    if variant:
        data["defaults"]["gains"]["variant"] = variant
    mission = parse_mission(data, "ten.toml")     # 10 Hz: accepted
    sim = dataclasses.replace(mission.sim, control_rate_hz=rate_hz)
    return run_mission(dataclasses.replace(mission, sim=sim))


def test_ten_unicycles_at_5_hz_literal_diverges():
    """The reproduction: (4.40) as printed at 5 Hz on the dynamic plant; within 40 s the
    targets' parameters blow up (measured |tau| 9e4 by 100 s, 1e33 later)."""
    res = _ten_at_5hz("thesis", 40.0)
    tel = res.telemetry
    assert np.nanmax(np.abs(tel["r"])) > 100.0
    assert np.nanmax(_series(res)["disagreement"]) > 10.0


@pytest.mark.slow
def test_ten_unicycles_at_5_hz_bounded_converges():
    """The default law at 5 Hz: disagreement < 0.005 and formation error < 0.02 at
    300 s (measured 0.0009, 0.0098), u in [0, 1.2] m/s, |r| <= 1.5 pi rad/s throughout."""
    res = _ten_at_5hz(None, 300.0)
    s = _series(res)
    assert s["disagreement"][-1] < 0.005
    assert s["formation_error_max"][-1] < 0.02
    tel = res.telemetry
    assert np.max(tel["u"]) <= U_MAX + 1e-9 and np.min(tel["u"]) >= -1e-9
    assert np.max(np.abs(tel["r"])) <= R_MAX + 1e-9


def test_validator_refuses_rates_that_cannot_converge():
    data = _load("ch6_circle_10_unicycles.toml")
    lit = copy.deepcopy(data)
    lit["sim"].update(control_rate_hz=5, plant="dynamic")
    lit["defaults"]["gains"]["variant"] = "thesis"
    with pytest.raises(MissionError) as exc:
        parse_mission(lit, "ten.toml")
    assert str(exc.value) == (
        "ten.toml: sim.control_rate_hz = 5.0: vehicle id 1: the yaw backstepping loop "
        "(k4 = 1, I = 0.1) held over 0.2 s (5 Hz) has spectral radius 1.24 >= 1 and "
        "diverges; expected a control rate above 5.5 Hz, k4 < 1 at least, or "
        'variant = "bounded"')
    ok = copy.deepcopy(data)
    ok["sim"].update(control_rate_hz=5, plant="dynamic")
    assert parse_mission(ok, "ten.toml").sim.control_rate_hz == 5.0
    slow = copy.deepcopy(data)
    slow["sim"]["control_rate_hz"] = 2.5
    with pytest.raises(MissionError) as exc:
        parse_mission(slow, "ten.toml")
    assert str(exc.value) == (
        "ten.toml: sim.control_rate_hz = 2.5: decentralized path tracking (6.48) cannot "
        "converge at this rate: vehicle id 1's filtered target update has dt mu k_c "
        "lambda_max = 0.4 * 0.6 * 1 * 4.852 = 1.16 >= 1 (lambda_max: the graph Laplacian's "
        "largest eigenvalue), so the consensus mode of lambda_max diverges; expected "
        "control_rate_hz > 2.91 Hz, or mu k_c < 0.515")


# --------------------------------------------------------------------------------------
# 3. FRP with global formation feedback, k_f = 1, W = I
# --------------------------------------------------------------------------------------
def _triangle_frp(**gains) -> dict:
    data = _load("ch6_triangle_3_unicycles.toml")
    data["formation"]["law"] = "frp-pt"
    data["formation"]["gains"] = {"omega0": 1.0, "k_f": 1.0, "W": [1.0, 1.0, 1.0], **gains}
    data["defaults"]["gains"]["tau_law"] = "static"
    data["graph"] = {"topology": "all"}
    return data


def test_frp_k_f_1_literal_deadlocks():
    """(6.33) as printed (rate_floor = 0), the triangle of sec. 6.3.2.1: every vehicle
    stops (u < 1e-5 m/s at 60 s), the FRP's parameter stops at 0.05 and the largest
    formation error stays above 5 m (measured 5.17)."""
    mission = parse_mission(_triangle_frp(), "tri.toml")
    coord = dataclasses.replace(mission.coordination,
                                gains={**mission.coordination.gains, "rate_floor": 0.0})
    res = run_mission(dataclasses.replace(mission, coordination=coord))
    tel = res.telemetry
    end = tel["t"] == tel["t"].max()
    assert np.max(np.abs(tel["u"][end])) < 1e-5
    assert np.all(tel["path_param_ref"][end] < 0.06)
    s = _series(res)
    assert np.min(s["formation_error_max"][s["t"] >= 30.0]) > 5.0


def test_frp_k_f_1_with_rate_floor_converges():
    """The default rate_floor = 0.5: formation error < 0.012 m at 40 s (measured 0.0108)
    and < 0.01 from 60 s on; the copies of tau_0 agree to 0.005."""
    res = _run(_triangle_frp(), "tri.toml")
    s = _series(res)
    t = s["t"]
    assert s["formation_error_max"][np.searchsorted(t, 40.0)] < 0.012
    assert np.max(s["formation_error_max"][t >= 60.0]) < 0.01
    assert s["disagreement"][-1] < 0.005


def test_frp_rate_floor_is_6_33_above_it():
    """tau0_dot = omega_0 max(1 - k_f tanh(E), rate_floor): with E = 0.1 and k_f = 0.5 it is
    (6.33) exactly; with E = 20 and k_f = 1 it is 0.5 omega_0 (0 with rate_floor = 0)."""
    law = FRPFormationPT(FRPGains(omega0=2.0, k_f=0.5, k_sync=0.0))
    own = OwnState(tau=0.0, last=ControlOutput(0.0, 0.0, 0.0, xe=math.sqrt(0.1)))
    out, _ = law.step(0.0, 0.1, own, {}, None, law.init_memory(0.0))
    assert out.ref.tau_d_dot == pytest.approx(2.0 * (1.0 - 0.5 * math.tanh(0.1)), rel=1e-12)
    big = OwnState(tau=0.0, last=ControlOutput(0.0, 0.0, 0.0, xe=math.sqrt(20.0)))
    out, _ = FRPFormationPT(FRPGains(omega0=2.0, k_f=1.0)).step(
        0.0, 0.1, big, {}, None, law.init_memory(0.0))
    assert out.ref.tau_d_dot == 1.0
    out, _ = FRPFormationPT(FRPGains(omega0=2.0, k_f=1.0, rate_floor=0.0)).step(
        0.0, 0.1, big, {}, None, law.init_memory(0.0))
    assert out.ref.tau_d_dot < 1e-15
    with pytest.raises(ValueError, match=r"^rate_floor: expected a fraction of omega0 in "
                                         r"\[0, 1\), got 1.0"):
        FRPGains(rate_floor=1.0)


def test_validator_refuses_the_literal_frp_with_k_f_1():
    with pytest.raises(MissionError) as exc:
        parse_mission(_triangle_frp(rate_floor=0.0), "tri.toml")
    assert str(exc.value) == (
        "tri.toml: formation.gains.rate_floor = 0.0: with rate_floor = 0 the FRP's rate "
        "omega0 (1 - k_f tanh(sum_i Pe_i^T W Pe_i)) (6.33) falls to about 2 omega0 "
        "exp(-2 E) while the formation error E is large, so every path-tracking target "
        "stops (tau_i_dot = tau0_dot - k_v tanh(Phi_Ei), 6.34) and a unicycle beside or "
        "ahead of its target cannot close its error: the formation deadlocks "
        "(Proposition 6.2.3's proof needs tau0_dot to stay away from 0); expected k_f < 1 "
        "(the thesis: 0 < k_f < 1) or rate_floor > 0 (default 0.5)")
    # k_f < 1 with the literal law is the thesis's own condition: accepted
    assert parse_mission(_triangle_frp(k_f=0.9, rate_floor=0.0), "tri.toml").coordination


@pytest.mark.parametrize("tau_law", [TauLaw.STATIC, TauLaw.FILTERED])
def test_capped_reference_rate_keeps_alpha_dot_exact(tau_law):
    """Where taud_dot_r = u_max/ubar(tau) < taud_dot (u_max 1 m/s on the sinusoid's slopes)
    the dual-number alphadot still equals a central difference along the vector field."""
    ctrl = UnicyclePT(UNICYCLE_CH4, UnicyclePTGains(u_min_m_s=-math.inf, u_max_m_s=1.0,
                                                    r_max_rad_s=math.inf, tau_law=tau_law))
    path = Sinusoid()

    def field(z, t, tau_d0):
        st = VehicleState(*z[:6])
        ref = Reference(t=t, tau_d=tau_d0 + t, tau_d_dot=1.0)
        out, _ = ctrl.step(st, path, ref, UnicyclePTMemory(z[6], z[7]), 0.0)
        zd = np.empty(8)
        zd[:6] = derivatives(UNICYCLE_CH4, np.asarray(z[:6]), (out.tau_u, 0.0, out.tau_r))
        zd[6], zd[7] = out.extras["tau_dot"], out.extras["w_tau_dot"]
        return zd, out

    for tau in (10.0, 12.0, 30.0):
        z = np.array([tau + 0.5, -5.0, 0.3, 0.6, 0.0, 0.1, tau, 0.2])
        zd, out = field(z, 0.0, tau - 0.3)
        assert out.extras["tau_d_dot_r"] < 0.95
        h = 1e-5
        _, plus = field(z + h * zd, h, tau - 0.3)
        _, minus = field(z - h * zd, -h, tau - 0.3)
        for key, cmd in (("alpha_u_dot", "u_cmd"), ("alpha_r_dot", "r_cmd")):
            fd = (getattr(plus, cmd) - getattr(minus, cmd)) / (2 * h)
            assert abs(out.extras[key] - fd) < 1e-6 * (1 + abs(fd)), (tau_law, tau, key)
