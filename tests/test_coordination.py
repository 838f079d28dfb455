"""The on-board coordination laws (autopilot.coordination): known answers, the validation
of their gains, silence, and how they drive the vehicles' own laws exactly."""
import math

import numpy as np
import pytest

from autopilot.auv_pt import AUVPathTracking, AUVPTGains
from autopilot.coordination import (CoordMemory, DecentralizedPF, DecentralizedPFGains,
                                    DecentralizedPT, DecentralizedPTGains, FRPFormationPT,
                                    FRPGains, IndividualFormationPT, IndividualPTGains,
                                    LeaderFollowerPF, LeaderFollowerPFGains, Neighbour,
                                    OwnState, SpeedReference, tau_weight)
from autopilot.models import INFANTE, UNICYCLE_CH6
from autopilot.paths import Circle, StraightLine
from autopilot.types import ControlOutput, VehicleState
from autopilot.unicycle import TauLaw, UnicyclePT, UnicyclePTGains
from autopilot.formation import FormationPath, Offset

BASE = Circle(center_m=(-5.0, 0.0), radius_m=5.0, phase_rad=-math.pi / 2, direction=1)
R20 = FormationPath(BASE, Offset(0.0, -15.0))     # the 20 m circle of sec. 6.3.1.1


def test_decentralized_pf_known_answer_with_path_scale_normalization():
    law = DecentralizedPF(BASE, DecentralizedPFGains(speed_m_s=1.0, u_min_m_s=0.75,
                                                     u_max_m_s=1.25, k_c=1.0,
                                                     speed_reference=SpeedReference.SURGE))
    nb = {1: Neighbour(0.30, 0.2), 3: Neighbour(0.10, 0.21)}
    own = OwnState(tau=0.25, tau_dot=0.19)
    out, mem = law.step(0.0, 0.05, own, nb, R20, CoordMemory())
    x = (0.25 - 0.30) + (0.25 - 0.10)                     # L_i T
    want = 4.0 * (1.0 - (0.5 / (2 * math.pi)) * math.atan(x))     # kappa = 20/5
    assert out.ref.u_d == pytest.approx(want)
    xd = (0.19 - 0.2) + (0.19 - 0.21)
    assert out.ref.u_d_dot == pytest.approx(-4.0 * 0.5 / (2 * math.pi) * xd / (1 + x * x))
    assert out.term == pytest.approx(x) and not out.nominal
    # at consensus every vehicle runs at kappa u_d0: 1, 2, 3, 4 m/s
    for dy, u in ((0.0, 1.0), (-5.0, 2.0), (-10.0, 3.0), (-15.0, 4.0)):
        o, _ = law.step(0.0, 0.05, OwnState(0.5), {2: Neighbour(0.5)},
                        FormationPath(BASE, Offset(0.0, dy)), CoordMemory())
        assert o.ref.u_d == pytest.approx(u)
    # silence: nominal speed, flagged
    o, _ = law.step(0.0, 0.05, OwnState(0.5), {}, R20, CoordMemory())
    assert o.nominal and o.ref.u_d == pytest.approx(4.0)
    # speed along the path: the surge reference is v cos(beta)
    tot = DecentralizedPF(BASE, DecentralizedPFGains(1.0, 0.75, 1.25))
    o, _ = tot.step(0.0, 0.05, OwnState(0.5, beta=-0.36), {}, R20, CoordMemory())
    assert o.ref.u_d == pytest.approx(4.0 * math.cos(0.36))


def test_decentralized_pf_band_must_be_centred_6_14():
    with pytest.raises(ValueError, match=r"u_max_m_s: .*must equal the nominal speed 1 m/s"):
        DecentralizedPFGains(speed_m_s=1.0, u_min_m_s=0.5, u_max_m_s=2.0)
    with pytest.raises(ValueError, match="k_c: expected a value > 0"):
        DecentralizedPFGains(k_c=0.0)


def test_leader_follower_pf_6_8_6_9():
    line = StraightLine()
    g = LeaderFollowerPFGains(speed_m_s=1.0, k_u=0.45, k_s=1.0,
                              speed_reference=SpeedReference.SURGE)
    fol = LeaderFollowerPF(leader=1, vehicle=2, baseline=line, gains=g)
    own = OwnState(tau=10.0, tau_dot=0.9)
    out, _ = fol.step(0.0, 0.05, own, {1: Neighbour(12.0, 1.0)},
                      FormationPath(line, Offset(-5.0, 7.0)), CoordMemory())
    ds = 2.0                                              # 2 m of baseline ahead
    assert out.term == pytest.approx(ds)
    assert out.ref.u_d == pytest.approx(1.0 + 2 / math.pi * 0.45 * math.atan(ds))
    assert out.ref.u_d_dot == pytest.approx(2 / math.pi * 0.45 * (1.0 - 0.9) / (1 + ds * ds))
    # the leader and a follower that lost the leader run nominally
    lead = LeaderFollowerPF(leader=1, vehicle=1, baseline=line, gains=g)
    o, _ = lead.step(0.0, 0.05, own, {2: Neighbour(3.0)}, line, CoordMemory())
    assert o.ref.u_d == 1.0 and not o.nominal
    o, _ = fol.step(0.0, 0.05, own, {}, line, CoordMemory())
    assert o.ref.u_d == 1.0 and o.nominal
    # speeds are clamped to [u_min, u_max]
    clamp = LeaderFollowerPF(1, 2, line, LeaderFollowerPFGains(k_u=5.0, u_max_m_s=2.0))
    o, _ = clamp.step(0.0, 0.05, own, {1: Neighbour(1000.0)}, line, CoordMemory())
    assert o.ref.u_d == 2.0 and o.ref.u_d_dot == 0.0


def out_with(xe=0.0, ye=0.0, psie=0.0, phi=0.0):
    return ControlOutput(0.0, 0.0, 0.0, xe=xe, ye=ye, psie=psie, extras={"phi_e": phi})


def test_frp_formation_feedback_6_33():
    # (6.33) as printed (rate_floor = 0; the default floor: tests/test_robust_coord.py)
    law = FRPFormationPT(FRPGains(omega0=0.1, k_f=1.0, W=(1.0, 2.0, 0.5), k_sync=0.5,
                                  rate_floor=0.0))
    mem = law.init_memory(0.0, tau0=-3.0)
    own = OwnState(tau=-2.9, last=out_with(0.3, -0.2, 0.1))
    e_own = 0.09 + 2 * 0.04 + 0.5 * 0.01
    # neighbours' values are their FRP copies: equal copies, no synchronization term
    nb = {2: Neighbour(-3.0, 0.4), 3: Neighbour(-3.0, 0.1)}
    out, mem2 = law.step(1.0, 0.1, own, nb, StraightLine(), mem)
    rate = 0.1 * (1 - math.tanh(e_own + 0.5))
    assert out.ref.tau_d == -3.0 and out.ref.tau_d_dot == pytest.approx(rate)
    assert mem2.tau0 == pytest.approx(-3.0 + rate * 0.1)
    assert law.aux(out_with(0.3, -0.2, 0.1), 0.0) == pytest.approx(e_own)
    assert law.value(-2.9, mem) == -3.0                   # the record carries the copy
    # copies that disagree move toward their mean
    nb = {2: Neighbour(-2.8, 0.4), 3: Neighbour(-3.0, 0.1)}
    out, _ = law.step(1.0, 0.1, own, nb, StraightLine(), mem)
    assert out.ref.tau_d_dot == pytest.approx(rate + 0.5 * 0.1)
    with pytest.raises(ValueError, match=r"W\[1\]: expected a value >= 0"):
        FRPGains(W=(1.0, -1.0, 1.0))


def unicycle_pt(tau_law=TauLaw.STATIC):
    return UnicyclePT(UNICYCLE_CH6, UnicyclePTGains(tau_law=tau_law, lambda_f=2.0, mu=0.6,
                                                    u_max_m_s=math.inf))


def test_tau_weight():
    assert tau_weight(unicycle_pt()) == 0.5
    assert tau_weight(AUVPathTracking(INFANTE, AUVPTGains(lam=0.4, k_tau=0.5))) == \
        pytest.approx(0.2)


def test_decentralized_pt_drives_the_filtered_law_as_6_48_exactly():
    """With tau_d = tau - k_c L_i T / k_tau, UnicyclePT's filtered update is
    tau~_ddot = -k1 [tau~_dot + k2 (sum_j (tau_i - tau_j) + phi_i)]."""
    ctrl = unicycle_pt(TauLaw.FILTERED)
    law = DecentralizedPT(tau_weight(ctrl), DecentralizedPTGains(omega0=1.0, k_c=1.0))
    path = FormationPath(StraightLine(), Offset(3.0, 8.0))
    st = VehicleState(-1.0, 6.0, 0.2, 0.8)
    nb = {1: Neighbour(0.7), 3: Neighbour(1.6)}
    for tau, w in ((1.2, 0.0), (0.4, -0.3)):
        cout, _ = law.step(0.0, 0.05, OwnState(tau), nb, path, CoordMemory())
        mem = ctrl.init_memory(st, path, cout.ref, tau0=tau)
        mem = type(mem)(tau=tau, w_tau=w)
        out, new = ctrl.step(st, path, cout.ref, mem, 0.05)
        lt = (tau - 0.7) + (tau - 1.6)
        phi_i = out.extras["phi_e"] - cout.injected           # the spatial part
        assert cout.injected == pytest.approx(lt)
        assert out.extras["tau_dot"] == pytest.approx(1.0 + w)            # tau_dot = v_tau0 + w
        k1, k2 = 2.0, 0.6
        target = -k2 * (lt + phi_i)
        assert new.w_tau == pytest.approx((w - target) * math.exp(-k1 * 0.05) + target)
    # no neighbour: tau_d = tau, Phi_e = phi_i (the nominal law)
    cout, _ = law.step(0.0, 0.05, OwnState(1.2), {}, path, CoordMemory())
    assert cout.nominal and cout.ref.tau_d == 1.2 and cout.injected == 0.0


def test_individual_feedback_injects_own_plus_global_sum():
    ctrl = unicycle_pt()
    k = tau_weight(ctrl)
    law = IndividualFormationPT(k, IndividualPTGains(omega0=1.0))
    path = StraightLine()
    st = VehicleState(-1.0, 0.5, 0.0, 0.8)
    own = OwnState(tau=0.3, aux=0.25)                    # own Phi_Ei of the last period
    cout, mem = law.step(0.0, 0.05, own, {2: Neighbour(0.0, 0.5), 3: Neighbour(0.0, -0.1)},
                         path, CoordMemory(tau0=0.1))
    out, _ = ctrl.step(st, path, cout.ref, ctrl.init_memory(st, path, cout.ref, 0.3), 0.05)
    phi_own = law.aux(out, 0.0, cout.injected)
    # the law's Phi = Phi_Ei + S with S = own (last) + the neighbours'
    assert out.extras["phi_e"] == pytest.approx(phi_own + 0.25 + 0.5 - 0.1)
    assert out.extras["tau_dot"] == pytest.approx(1.0 - 0.6 * math.tanh(out.extras["phi_e"]))
    assert mem.tau0 == pytest.approx(0.1 + 0.05)
    # (6.39) alone: no own term
    lit = IndividualFormationPT(k, IndividualPTGains(omega0=1.0, own_feedback=False))
    c2, _ = lit.step(0.0, 0.05, own, {2: Neighbour(0.0, 0.5)}, path, CoordMemory(tau0=0.1))
    assert c2.injected == pytest.approx(0.5)


def test_lyapunov_sum_of_6_39_with_own_feedback_is_non_negative():
    """sum_i Phi_i tanh(Phi_i + S) >= 0 for any Phi (the argument in the module doc)."""
    rng = np.random.default_rng(11)
    for _ in range(2000):
        phi = rng.normal(scale=rng.uniform(0.1, 5.0), size=rng.integers(2, 8))
        s = phi.sum()
        assert float(np.sum(phi * np.tanh(phi + s))) >= -1e-12, phi.tolist()


def test_fleet_sim_on_a_coordinated_mission_writes_the_outputs(tmp_path):
    import json
    from pathlib import Path

    from fleet.cli import main
    from fleet.report import TELEMETRY_COLUMNS

    ex = Path(__file__).resolve().parent.parent / "examples" / "ch6_triangle_3_unicycles.toml"
    out = tmp_path / "run"
    assert main(["sim", str(ex), "--out", str(out), "--quiet", "--duration", "20"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    c = summary["fleet"]["coordination"]
    assert c["law"] == "decentralized-pt" and c["graph_edges"] == [[1, 2], [2, 3]]
    assert c["bytes_per_message"] == 16 and c["mean_bytes_per_s_per_vehicle"] == 8.0
    assert len(c["series"]["t"]) == len(c["series"]["disagreement"]) > 100
    assert c["series"]["disagreement_norm"][0] == pytest.approx(math.sqrt(8.0))
    for vid in ("1", "2", "3"):
        v = summary["vehicles"][vid]
        assert v["messages_sent"] == 10 and v["bytes_sent"] == 160 and v["bytes_per_s"] == 8.0
        assert v["received_accepted"] == v["messages_received"] > 0
    header = (out / "telemetry.csv").read_text().splitlines()[0].split(",")
    assert header[:len(TELEMETRY_COLUMNS)] == list(TELEMETRY_COLUMNS)
    for col in ("formation_error", "coord_error", "coord_nominal", "neighbours"):
        assert col in header
    assert (out / "plots" / "coordination.png").stat().st_size > 10_000
