"""Thruster allocation: known answers, seeded invariants, saturation priority, fade."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.allocation import (
    DEFAULT_PRIORITY,
    DEFAULT_TUNNEL_U_HALF_M_S,
    DOF,
    GENERIC_ENVELOPE,
    THESIS_ENVELOPES,
    DesignEnvelope,
    Thruster,
    ThrusterTable,
    allocate,
    default_table,
    steady_turn_force,
    tunnel_effectiveness,
    unicycle_table,
)
from autopilot.models import INFANTE, SIRENE, UNICYCLE_CH4, UNICYCLE_CH6

SPEEDS = (0.0, 0.2, 0.5, 1.0, 1.5, 3.0)


def _feasible_box(table, u):
    """Largest |tau| per DOF such that any demand inside the box is within limits.

    From the exact inverse: |T_i| <= sum_k |P_ik| |tau_k| must stay below min(|lo|, hi).
    """
    P = np.linalg.pinv(table.matrix(u))
    cap = np.array([min(-lo, hi) for lo, hi in table.bounds_n])
    return P, cap


# --- known answers ---------------------------------------------------------------------

def test_default_table_geometry_is_the_documented_one():
    t = default_table(SIRENE)
    assert t.names == ("stern_port", "stern_stbd", "tunnel")
    B0 = t.matrix(0.0)
    L = SIRENE.length_m
    expected = np.array([[1.0, 1.0, 0.0],
                         [0.0, 0.0, 1.0],
                         [L / 8, -L / 8, 0.35 * L]])
    np.testing.assert_allclose(B0, expected, atol=1e-15)
    # Port stern thruster pushing forward turns the bow to starboard (positive yaw).
    assert B0[2, 0] > 0.0
    # At 1.5 m/s the tunnel column is scaled by 1/(1 + 3^2) = 0.1.
    np.testing.assert_allclose(t.matrix(1.5)[:, 2], 0.1 * expected[:, 2], rtol=1e-12)
    assert t.priority == DEFAULT_PRIORITY == (DOF.YAW, DOF.SURGE, DOF.SWAY)


def test_known_answer_exact_solve():
    t = default_table(SIRENE)
    a = allocate(t, 1000.0, 100.0, 200.0, 0.0)
    ys, xt = SIRENE.length_m / 8, 0.35 * SIRENE.length_m
    tunnel = 100.0
    diff = (200.0 - xt * tunnel) / ys  # T_port - T_stbd
    assert a.thrust_n == pytest.approx(((1000 + diff) / 2, (1000 - diff) / 2, tunnel), rel=1e-12)
    assert a.saturated == frozenset()
    assert a.ok
    assert a.scale == (1.0, 1.0, 1.0)


# --- seeded invariants: demand reproduced when nothing saturates ----------------------

@pytest.mark.parametrize("model", [SIRENE, INFANTE])
@pytest.mark.parametrize("with_tunnel", [True, False])
def test_unsaturated_demand_is_reproduced(model, with_tunnel):
    rng = np.random.default_rng(20240611)
    t = default_table(model, with_tunnel=with_tunnel)
    checked = 0
    for u in SPEEDS:
        P, cap = _feasible_box(t, u)
        # scale the demand so its worst-case thrust is 90 % of the tightest limit
        for _ in range(50):
            tau = rng.uniform(-1.0, 1.0, 3)
            if not with_tunnel:
                tau[1] = 0.0
            worst = np.abs(P) @ np.abs(tau)
            tau = tau * 0.9 * np.min(cap / np.maximum(worst, 1e-300))
            a = allocate(t, *tau, u)
            assert a.saturated == frozenset(), (u, tau.tolist(), a)
            np.testing.assert_allclose(a.tau_achieved, tau, rtol=1e-9, atol=1e-9 * np.abs(tau).max(),
                                       err_msg=f"u={u} tau={tau.tolist()}")
            # the same as the SVD pseudo-inverse (a second implementation)
            np.testing.assert_allclose(a.thrust_n, P @ tau, rtol=1e-9, atol=1e-6)
            np.testing.assert_allclose(t.matrix(u) @ np.array(a.thrust_n), a.tau_achieved,
                                       rtol=1e-12, atol=1e-9)
            for (lo, hi), th in zip(t.bounds_n, a.thrust_n):
                assert lo <= th <= hi
            checked += 1
    assert checked == 50 * len(SPEEDS)


# --- saturation: priority kept, every cut DOF reported --------------------------------

def test_yaw_met_exactly_while_surge_is_cut():
    t = default_table(SIRENE)
    hi = t.thrusters[0].max_forward_n
    ys = SIRENE.length_m / 8
    tau_r = 1.6 * hi * ys          # needs +-0.8 hi of differential on the stern pair
    tau_u = 1.5 * hi               # needs 0.75 hi common mode: 1.55 hi > hi on port
    a = allocate(t, tau_u, 0.0, tau_r, 1.0)
    assert a.saturated == frozenset({DOF.SURGE})
    assert a.tau_achieved[2] == pytest.approx(tau_r, rel=1e-12)
    # Surge gets what is left: port at its limit, T_port = 0.8 hi + s * 0.75 hi = hi.
    assert a.scale[0] == pytest.approx(0.2 / 0.75, rel=1e-12)
    assert a.tau_achieved[0] == pytest.approx(a.scale[0] * tau_u, rel=1e-12)
    assert a.at_limit[0] and not a.at_limit[1]
    assert a.thrust_n[0] == pytest.approx(hi, rel=1e-12)


def test_yaw_beyond_authority_is_scaled_and_reported_and_surge_gets_nothing():
    t = default_table(SIRENE)
    hi = t.thrusters[0].max_forward_n
    lo = -t.thrusters[0].max_reverse_n
    ys = SIRENE.length_m / 8
    assert hi == -lo  # SIRENE's stern limits come out symmetric
    yaw_max = 2.0 * ys * hi  # port at +hi, starboard at -hi
    tau_r = 1.5 * yaw_max
    a = allocate(t, 500.0, 0.0, tau_r, 1.0)
    assert a.saturated == frozenset({DOF.YAW, DOF.SURGE})
    assert a.tau_achieved[2] == pytest.approx(yaw_max, rel=1e-12)
    assert a.scale[2] == pytest.approx(1 / 1.5, rel=1e-12)
    assert a.tau_achieved[0] == pytest.approx(0.0, abs=1e-9)
    assert a.scale[0] == 0.0


def test_sway_is_cut_first_and_its_yaw_moment_never_leaks():
    t = default_table(SIRENE)
    tmax = t.thrusters[2].max_forward_n
    a = allocate(t, 1000.0, 3.0 * tmax, 100.0, 0.0)
    assert a.saturated == frozenset({DOF.SWAY})
    assert a.tau_achieved[0] == pytest.approx(1000.0, rel=1e-12)
    assert a.tau_achieved[2] == pytest.approx(100.0, rel=1e-12)
    assert a.tau_achieved[1] == pytest.approx(tmax, rel=1e-12)
    assert a.scale[1] == pytest.approx(1 / 3, rel=1e-12)


def test_other_priority_orders_are_honoured():
    base = default_table(SIRENE)
    t = ThrusterTable(base.thrusters, priority=(DOF.SURGE, DOF.YAW, DOF.SWAY))
    hi = t.thrusters[0].max_forward_n
    ys = SIRENE.length_m / 8
    a = allocate(t, 1.5 * hi, 0.0, 1.6 * hi * ys, 1.0)
    assert a.saturated == frozenset({DOF.YAW})
    assert a.tau_achieved[0] == pytest.approx(1.5 * hi, rel=1e-12)
    # port: 0.75 hi (surge share) + s * 0.8 hi (yaw share) = hi
    assert a.scale[2] == pytest.approx(0.25 / 0.8, rel=1e-12)


def test_seeded_random_saturation_invariants():
    """Whatever the demand: within bounds, achieved = scale * demand, reports match."""
    rng = np.random.default_rng(7)
    t = default_table(INFANTE)
    hi = t.thrusters[0].max_forward_n
    for trial in range(400):
        u = float(rng.uniform(-1.0, 4.0))
        tau = rng.normal(0.0, 1.0, 3) * np.array([2 * hi, 600.0, hi]) * rng.uniform(0, 3)
        a = allocate(t, *tau, u)
        msg = f"trial {trial}: allocate(t, {tau.tolist()}, u={u})"
        for (lo_i, hi_i), th in zip(t.bounds_n, a.thrust_n):
            assert lo_i - 1e-9 <= th <= hi_i + 1e-9, msg
        for k in range(3):
            assert a.tau_achieved[k] == pytest.approx(a.scale[k] * tau[k], rel=1e-9,
                                                      abs=1e-6), msg
            assert (DOF(k) in a.saturated) == (a.scale[k] < 1.0 - 1e-12), msg
        # priority: a lower DOF is cut only if every higher one that was asked is met or
        # itself at its limit (some thruster at a limit whenever something is cut)
        if a.saturated:
            assert any(a.at_limit), msg
        order = [k.value for k in t.priority]
        first_cut = next((i for i, k in enumerate(order) if a.scale[k] < 1.0 - 1e-12), None)
        if first_cut is not None:
            for k in order[:first_cut]:
                assert a.scale[k] == 1.0, msg


def test_unactuated_sway_is_reported_not_dropped_silently():
    t = default_table(SIRENE, with_tunnel=False)
    a = allocate(t, 1000.0, 50.0, 100.0, 1.0)
    assert a.saturated == frozenset({DOF.SWAY})
    assert a.scale == (1.0, 0.0, 1.0)
    assert a.tau_achieved == pytest.approx((1000.0, 0.0, 100.0), rel=1e-12)
    # zero sway demand: nothing to report
    assert allocate(t, 1000.0, 0.0, 100.0, 1.0).saturated == frozenset()


# --- the tunnel fade -------------------------------------------------------------------

def test_tunnel_effectiveness_law():
    h = DEFAULT_TUNNEL_U_HALF_M_S
    assert h == 0.5
    assert tunnel_effectiveness(0.0, h) == 1.0
    assert tunnel_effectiveness(h, h) == pytest.approx(0.5)
    assert tunnel_effectiveness(-2 * h, h) == pytest.approx(0.2)
    assert tunnel_effectiveness(3 * h, h) == pytest.approx(0.1)


@pytest.mark.parametrize("u", [0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 4.0])
def test_sway_authority_falls_with_speed_as_documented(u):
    t = default_table(SIRENE)
    tmax = t.thrusters[2].max_forward_n
    a = allocate(t, 0.0, 1e6, 0.0, u)  # ask far more than possible
    assert DOF.SWAY in a.saturated
    expected = tmax / (1.0 + (u / 0.5) ** 2)
    assert a.tau_achieved[1] == pytest.approx(expected, rel=1e-12)
    assert a.effectiveness[2] == pytest.approx(expected / tmax, rel=1e-12)
    assert a.tau_achieved[2] == pytest.approx(0.0, abs=1e-9)  # moment cancelled by the stern


def test_under_to_fully_actuated_transition_is_continuous():
    t = default_table(SIRENE)
    speeds = np.linspace(0.0, 3.0, 301)
    auth = [allocate(t, 0.0, 1e6, 0.0, float(u)).tau_achieved[1] for u in speeds]
    assert all(b < a for a, b in zip(auth, auth[1:]))          # strictly falling
    assert max(abs(b - a) for a, b in zip(auth, auth[1:])) < 0.02 * auth[0]  # no jump
    assert auth[-1] / auth[0] == pytest.approx(1 / 37, rel=1e-9)  # 1/(1 + 6^2)


def test_extreme_speed_drops_the_tunnel_cleanly():
    t = default_table(SIRENE)
    a = allocate(t, 100.0, 10.0, 5.0, 1e4)  # e = 2.5e-9 < floor
    assert a.effectiveness[2] == 0.0
    assert a.saturated == frozenset({DOF.SWAY})
    assert a.tau_achieved == pytest.approx((100.0, 0.0, 5.0), rel=1e-12)


# --- sizing ----------------------------------------------------------------------------

@pytest.mark.parametrize("model, cases", [
    # SIRENE case 1 at u_d on the S-path's tightest bend (cc 0.35 1/m) and straight;
    # case 2's sinusoid (about 1.25 m/s, 0.095 rad/s at the crests)
    (SIRENE, [(1.5, 0.0), (1.5, 0.35 * 1.5), (1.5, -0.35 * 1.5), (1.25, 0.095), (0.1, 0.0)]),
    # INFANTE circles R = 5..20 m at 1..4 m/s, pipeline at 1 m/s (cc <= 0.12)
    (INFANTE, [(1.0, 0.2), (2.0, 0.2), (3.0, 0.2), (4.0, 0.2), (4.0, -0.2), (1.0, 0.12)]),
])
def test_default_table_holds_the_thesis_steady_cases(model, cases):
    t = default_table(model)
    for u, r in cases:
        tau_u, tau_v, tau_r, v = steady_turn_force(model, u, r)
        # the force really holds the turn: (5.10) gives zero accelerations
        acc = model.nu_dot(u, v, r, tau_u, 0.0, tau_r)
        assert np.allclose(acc, 0.0, atol=1e-12), (u, r, acc)
        a = allocate(t, tau_u, 0.0, tau_r, u)
        assert a.saturated == frozenset(), (model.name, u, r, a)
        # with the documented margin to spare
        margin = THESIS_ENVELOPES[model.name].margin
        for (lo, hi), th in zip(t.bounds_n, a.thrust_n):
            assert lo / margin - 1e-9 <= th <= hi / margin + 1e-9, (model.name, u, r, a)


def test_default_table_holds_low_speed_sway():
    t = default_table(SIRENE)
    v = THESIS_ENVELOPES["SIRENE"].sway_speed_m_s
    tau_v = float(SIRENE.d_v(v)) * v
    a = allocate(t, 0.0, tau_v, 0.0, 0.0)
    assert a.saturated == frozenset()
    assert a.thrust_n[2] == pytest.approx(tau_v, rel=1e-12)
    assert t.thrusters[2].max_forward_n == pytest.approx(1.5 * tau_v, rel=1e-12)


def test_envelope_choice_and_overrides():
    small = default_table(SIRENE, DesignEnvelope(speed_m_s=1.0, yaw_rate_rad_s=0.1))
    big = default_table(SIRENE)
    assert small.thrusters[0].max_forward_n < big.thrusters[0].max_forward_n
    renamed = default_table(SIRENE.with_changes(name="other"))
    assert renamed == default_table(SIRENE.with_changes(name="other"), GENERIC_ENVELOPE)
    t = default_table(SIRENE, stern_y_m=0.4, tunnel_x_m=1.0)
    assert t.thrusters[0].y_m == -0.4 and t.thrusters[2].x_m == 1.0
    for th in t.thrusters[:2]:
        assert th.max_reverse_n >= 0.5 * th.max_forward_n


# --- the unicycle ----------------------------------------------------------------------

@pytest.mark.parametrize("model", [UNICYCLE_CH4, UNICYCLE_CH6])
def test_unicycle_table_passes_f_and_n_through(model):
    t = default_table(model)
    assert t == unicycle_table(model)
    rng = np.random.default_rng(3)
    for _ in range(50):
        F = float(rng.uniform(-5, 5) * model.mass_kg)
        N = float(rng.uniform(-5, 5) * max(model.inertia_kg_m2, 1.0)) * 0.1
        a = allocate(t, F, 0.0, N, float(rng.uniform(0, 2)))
        if not a.saturated:
            assert a.tau_achieved == pytest.approx((F, 0.0, N), rel=1e-12, abs=1e-12)
    L = model.axle_half_length_m
    w = t.thrusters[0].max_forward_n
    assert w == pytest.approx(max(5 * model.mass_kg, 10 * max(model.inertia_kg_m2, 1) / (2 * L)))
    a = allocate(t, 1e3, 0.0, 0.0, 0.0)
    assert a.saturated == frozenset({DOF.SURGE}) and a.tau_achieved[0] == pytest.approx(2 * w)


# --- reversed thrusters ----------------------------------------------------------------

def test_reversed_thruster_keeps_geometry_and_swaps_limits():
    normal = Thruster("a", 0.0, 0.0, 0.0, max_forward_n=100.0, max_reverse_n=40.0)
    flipped = Thruster("a", 0.0, 0.0, 0.0, max_forward_n=100.0, max_reverse_n=40.0,
                       reversed=True)
    assert normal.bounds_n == (-40.0, 100.0)
    assert flipped.bounds_n == (-100.0, 40.0)
    assert flipped.geometry == normal.geometry
    t = ThrusterTable((flipped,))
    a = allocate(t, 30.0, 0.0, 0.0, 0.0)
    assert a.thrust_n == (30.0,) and a.command_n == (-30.0,)
    a = allocate(t, 70.0, 0.0, 0.0, 0.0)   # beyond the reverse (weak) side
    assert a.tau_achieved[0] == pytest.approx(40.0) and a.saturated == frozenset({DOF.SURGE})
    a = allocate(t, -70.0, 0.0, 0.0, 0.0)
    assert a.tau_achieved[0] == pytest.approx(-70.0) and a.ok


# --- validation ------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, field", [
    (dict(max_forward_n=0.0), "max_forward_n"),
    (dict(max_forward_n=float("inf")), "max_forward_n"),
    (dict(max_reverse_n=-1.0), "max_reverse_n"),
    (dict(x_m=float("nan")), "x_m"),
    (dict(angle_rad="0"), "angle_rad"),
    (dict(fade_u_half_m_s=0.0), "fade_u_half_m_s"),
    (dict(reversed=1), "reversed"),
    (dict(name=""), "name"),
])
def test_bad_thruster_names_the_field(kwargs, field):
    base = dict(name="t", x_m=0.0, y_m=0.0, angle_rad=0.0, max_forward_n=10.0,
                max_reverse_n=5.0)
    base.update(kwargs)
    with pytest.raises(ValueError, match=field):
        Thruster(**base)


def test_bad_tables_name_the_field():
    a = Thruster("a", 0.0, 0.5, 0.0, 10.0, 10.0)
    with pytest.raises(ValueError, match="thrusters: expected a non-empty"):
        ThrusterTable(())
    with pytest.raises(ValueError, match=r"thrusters: names must be unique, repeated \['a'\]"):
        ThrusterTable((a, a))
    with pytest.raises(ValueError, match="thrusters\\[1\\]"):
        ThrusterTable((a, "b"))
    with pytest.raises(ValueError, match="priority"):
        ThrusterTable((a,), priority=(DOF.YAW, DOF.YAW, DOF.SURGE))
    # two parallel thrusters on the same line: surge and yaw not independent
    b = Thruster("b", -1.0, 0.5, 0.0, 10.0, 10.0)
    with pytest.raises(ValueError, match="thrusters: the actuated DOFs .*SURGE.*YAW.* at rest"):
        ThrusterTable((a, b))
    # one tunnel thruster as the only source of sway and yaw
    s = Thruster("s", -1.0, 0.0, 0.0, 10.0, 10.0)
    tun = Thruster("tun", 1.0, 0.0, math.pi / 2, 10.0, 10.0, fade_u_half_m_s=0.5)
    with pytest.raises(ValueError, match="SWAY.*YAW"):
        ThrusterTable((s, tun))
    # fine at rest, degenerate once the fading thruster is gone: a stern thruster and an
    # aft lateral one cannot make three independent DOFs
    p = Thruster("p", -1.0, -0.5, 0.0, 10.0, 10.0)
    tun1 = Thruster("t1", 1.0, 0.0, math.pi / 2, 10.0, 10.0, fade_u_half_m_s=0.5)
    tun2 = Thruster("t2", -1.0, 0.0, math.pi / 2, 10.0, 10.0)
    assert np.linalg.matrix_rank(np.array([th.geometry for th in (p, tun1, tun2)])) == 3
    with pytest.raises(ValueError, match="once 't1' faded out"):
        ThrusterTable((p, tun1, tun2))


def test_bad_demands_name_the_argument():
    t = default_table(SIRENE)
    with pytest.raises(ValueError, match="tau_r: expected a finite number, got nan"):
        allocate(t, 0.0, 0.0, float("nan"), 1.0)
    with pytest.raises(ValueError, match="u_m_s"):
        allocate(t, 0.0, 0.0, 0.0, float("inf"))


def test_bad_envelope_and_sizing_arguments():
    with pytest.raises(ValueError, match="margin"):
        DesignEnvelope(1.0, 0.1, margin=0.5)
    with pytest.raises(ValueError, match="speed_m_s"):
        DesignEnvelope(0.0, 0.1)
    with pytest.raises(ValueError, match="stern_y_m"):
        default_table(SIRENE, stern_y_m=0.0)
    with pytest.raises(ValueError, match="sway_speed_m_s"):
        default_table(SIRENE, DesignEnvelope(1.0, 0.1, sway_speed_m_s=0.0))
    with pytest.raises(ValueError, match="max_force_n"):
        unicycle_table(UNICYCLE_CH4, max_force_n=-1.0)
