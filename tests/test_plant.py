"""The truth world: RK4 order, closed-form decay, current, thruster lag and saturation."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.allocation import Thruster, ThrusterTable, allocate, default_table
from autopilot.models import SIRENE, INFANTE, UNICYCLE_CH4
from autopilot.types import ControlOutput, VehicleState
from vehicle_sim.plant import derivatives, eta_dot, rk4_step
from vehicle_sim.thrusters import DEFAULT_TIME_CONSTANT_S, ThrusterBank
from vehicle_sim.world import (
    DEFAULT_PHYSICS_DT_S,
    ForceCommand,
    KinematicCommand,
    ParamMismatch,
    PlantMode,
    SimVehicle,
    ThrustCommand,
    VelocityFrame,
    mismatched,
)

ZERO = ForceCommand(0.0, 0.0, 0.0)


def surge_decay(model, u0, t):
    """Closed form of m_u udot = -(a + b |u|) u for u0 > 0: returns (u(t), x(t)).

    With k = a/m_u and beta = b/a: 1/u obeys a linear ODE, so
    u = 1 / ((1/u0 + beta) e^{kt} - beta) and x = (m_u/b) ln(1 + u0 beta (1 - e^{-kt})).
    """
    m, a, b = model.m_u, -model.X_u, -model.X_uu
    k, beta = a / m, b / a
    u = 1.0 / ((1.0 / u0 + beta) * math.exp(k * t) - beta)
    x = (m / b) * math.log1p(u0 * beta * (1.0 - math.exp(-k * t)))
    return u, x


def run(world, command, duration_s, dt_s=None):
    dt = dt_s if dt_s is not None else world.physics_dt_s
    steps = int(round(duration_s / dt))
    for _ in range(steps):
        world.step(command, dt)
    return world


# --- integration accuracy --------------------------------------------------------------

def test_unforced_surge_decay_matches_the_closed_form():
    w = run(SimVehicle(SIRENE, (0.0, 0.0, 0.0, 2.0, 0.0, 0.0)), ZERO, 30.0)
    u_ref, x_ref = surge_decay(SIRENE, 2.0, 30.0)
    x, y, psi, u, v, r = w.state
    assert w.t_s == pytest.approx(30.0, abs=1e-9)
    assert u == pytest.approx(u_ref, rel=1e-9)
    assert x == pytest.approx(x_ref, rel=1e-10)
    assert (y, psi, v, r) == (0.0, 0.0, 0.0, 0.0)
    assert u_ref < 0.035  # it really decayed (a 60-fold drop)


def test_rk4_is_fourth_order_on_the_surge_decay():
    errors = []
    for h in (0.4, 0.2, 0.1, 0.05):
        w = run(SimVehicle(SIRENE, (0.0, 0.0, 0.0, 2.0, 0.0, 0.0), physics_dt_s=h), ZERO, 8.0)
        u_ref, x_ref = surge_decay(SIRENE, 2.0, 8.0)
        errors.append(abs(w.state[3] - u_ref))
    ratios = [a / b for a, b in zip(errors, errors[1:])]
    orders = [math.log2(q) for q in ratios]
    assert all(3.8 < p < 4.2 for p in orders), (errors, orders)
    assert abs(orders[-1] - 4.0) < 0.05, (errors, orders)


def test_kinematic_circle_matches_the_closed_form():
    w = SimVehicle(SIRENE, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), mode=PlantMode.KINEMATIC)
    run(w, KinematicCommand(u_m_s=1.0, r_rad_s=0.1), 30.0, dt_s=0.05)
    x, y, psi, u, v, r = w.state
    R = 1.0 / 0.1
    assert x == pytest.approx(R * math.sin(3.0), abs=1e-9)
    assert y == pytest.approx(R * (1.0 - math.cos(3.0)), abs=1e-9)
    assert psi == pytest.approx(3.0, abs=1e-12)
    assert (u, v, r) == (1.0, 0.0, 0.1)
    # a ControlOutput drives it through u_cmd, r_cmd
    w2 = SimVehicle(SIRENE, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), mode=PlantMode.KINEMATIC)
    run(w2, ControlOutput(tau_u=1e6, tau_v=0.0, tau_r=-1e6, u_cmd=1.0, r_cmd=0.1), 30.0, 0.05)
    assert w2.state == pytest.approx(w.state, abs=1e-12)


def test_world_derivative_matches_plant_derivatives():
    """Two implementations of the same equations: scalar world, numpy plant."""
    rng = np.random.default_rng(11)
    table = default_table(INFANTE)
    w = SimVehicle(INFANTE, thrusters=table, current_m_s=(0.3, -0.4))
    for _ in range(100):
        s = rng.normal(0.0, 1.0, 6)
        T = rng.uniform(-1000.0, 1000.0, 3)
        tau = table.generalized_force(T, s[3])
        ours = w.derivative(list(s) + list(T))[:6]
        theirs = derivatives(INFANTE, s, tau, (0.3, -0.4))
        np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-12,
                                   err_msg=f"state {s.tolist()} thrust {T.tolist()}")
        ours_tau = w.derivative(list(s) + list(T), tau)[:6]
        np.testing.assert_allclose(ours_tau, theirs, rtol=1e-12, atol=1e-12)


def test_one_long_step_equals_several_physics_steps():
    a = SimVehicle(SIRENE, (1.0, 2.0, 0.3, 1.0, 0.1, 0.05), thrusters=default_table(SIRENE))
    b = SimVehicle(SIRENE, (1.0, 2.0, 0.3, 1.0, 0.1, 0.05), thrusters=default_table(SIRENE))
    cmd = ThrustCommand((800.0, 600.0, 50.0))
    a.step(cmd, 0.05)
    for _ in range(5):
        b.step(cmd)
    np.testing.assert_allclose(a.state_array(), b.state_array(), rtol=1e-12, atol=1e-12)
    assert a.t_s == pytest.approx(0.05) and b.t_s == pytest.approx(0.05)
    c = SimVehicle(SIRENE, (0.0,) * 6)
    c.step(ZERO, 0.025)  # not a multiple: 3 equal sub-steps
    assert c.t_s == pytest.approx(0.025, abs=1e-15)


# --- ocean current ---------------------------------------------------------------------

def test_current_drifts_an_unpowered_vehicle_at_the_current_speed():
    cur = (0.3, -0.2)
    w = run(SimVehicle(SIRENE, (5.0, -3.0, 0.7, 0.0, 0.0, 0.0), current_m_s=cur), ZERO, 50.0)
    x, y, psi, u, v, r = w.state
    assert (x - 5.0, y + 3.0) == pytest.approx((0.3 * 50.0, -0.2 * 50.0), abs=1e-9)
    assert w.ground_velocity_ned() == pytest.approx(cur, abs=1e-12)
    m = w.measure(VelocityFrame.GROUND)
    # the current resolved in the body frame
    c, s = math.cos(0.7), math.sin(0.7)
    assert (m.u, m.v) == pytest.approx((0.3 * c - 0.2 * s, -0.3 * s - 0.2 * c), abs=1e-12)
    assert w.measure().u == 0.0  # through the water it is at rest


def test_a_moving_vehicle_ends_up_drifting_with_the_current():
    cur = (-0.25, 0.4)
    w = SimVehicle(SIRENE, (0.0, 0.0, 0.5, 1.5, 0.2, 0.05), current_m_s=cur)
    still = SimVehicle(SIRENE, (0.0, 0.0, 0.5, 1.5, 0.2, 0.05))
    for _ in range(12000):  # 120 s
        w.step(ZERO)
        still.step(ZERO)
    gx, gy = w.ground_velocity_ned()
    assert math.hypot(gx - cur[0], gy - cur[1]) < 1e-3
    # constant current: the motion through the water is unchanged (superposition)
    x, y = w.state[:2]
    xs, ys = still.state[:2]
    assert (x - xs, y - ys) == pytest.approx((cur[0] * 120.0, cur[1] * 120.0), abs=1e-8)


# --- thrusters: lag, saturation, fade --------------------------------------------------

def test_thruster_lag_reaches_63_percent_at_one_time_constant():
    table = default_table(SIRENE)
    bank = ThrusterBank(table, (0.1, 0.2, 0.5))
    w = SimVehicle(SIRENE, (0.0,) * 6, thrusters=bank)
    cmd = ThrustCommand((1000.0, 1000.0, 200.0))
    got = {}
    for k in range(1, 101):
        w.step(cmd)
        for name, tc, target in zip(table.names, bank.time_constant_s, cmd.thrust_n):
            if abs(k * 0.01 - tc) < 1e-9:
                got[name] = w.thrust_n[table.index(name)] / target
    assert set(got) == set(table.names)
    for name, frac in got.items():
        # RK4 at h = 0.01 s: 3e-7 off for the fastest lag (h / t_c = 0.1)
        assert frac == pytest.approx(1.0 - math.exp(-1.0), abs=1e-6), name
    assert DEFAULT_TIME_CONSTANT_S == 0.2
    assert ThrusterBank(table).time_constant_s == (0.2, 0.2, 0.2)


def test_saturation_bounds_the_delivered_thrust():
    t = ThrusterTable((
        Thruster("stern_port", -1.8, -0.5, 0.0, 1000.0, 400.0),
        Thruster("stern_stbd", -1.8, 0.5, 0.0, 1000.0, 400.0, reversed=True),
    ))
    w = SimVehicle(SIRENE, (0.0,) * 6, thrusters=t)
    cmd = ThrustCommand((5000.0, 5000.0))  # far beyond both
    peak = [0.0, 0.0]
    for _ in range(300):
        w.step(cmd)
        peak = [max(p, f) for p, f in zip(peak, w.thrust_n)]
    assert w.thrust_command_n == (1000.0, 400.0)  # the reversed one is weak this way
    assert peak[0] <= 1000.0 and peak[1] <= 400.0
    assert w.thrust_n == pytest.approx((1000.0, 400.0), rel=1e-6)
    w2 = SimVehicle(SIRENE, (0.0,) * 6, thrusters=ThrusterBank(t, 0.0))  # ideal thrusters
    w2.step(ThrustCommand((-5000.0, -5000.0)))
    assert w2.thrust_n == (-400.0, -1000.0)
    assert w2.tau_applied[0] == pytest.approx(-1400.0)


def test_steady_speed_under_constant_stern_thrust():
    T = 1000.0
    w = run(SimVehicle(SIRENE, (0.0,) * 6, thrusters=default_table(SIRENE)),
            ThrustCommand((T, T, 0.0)), 60.0, dt_s=0.05)
    a, b = -SIRENE.X_u, -SIRENE.X_uu
    u_inf = (-a + math.sqrt(a * a + 4 * b * 2 * T)) / (2 * b)  # (a + b u) u = 2T
    assert w.state[3] == pytest.approx(u_inf, rel=1e-6)
    assert w.state[5] == 0.0 and w.state[4] == 0.0


def test_tunnel_fade_acts_in_the_plant():
    table = default_table(SIRENE)
    w = SimVehicle(SIRENE, (0.0, 0.0, 0.0, 1.5, 0.0, 0.0), thrusters=table,
                   thrust0_n=(0.0, 0.0, 300.0))
    assert w.tau_applied[1] == pytest.approx(0.1 * 300.0, rel=1e-12)
    assert w.tau_applied[2] == pytest.approx(0.1 * 300.0 * 0.35 * SIRENE.length_m, rel=1e-12)


def test_allocation_drives_the_plant_to_the_demanded_force():
    table = default_table(SIRENE)
    w = SimVehicle(SIRENE, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0), thrusters=ThrusterBank(table, 0.0))
    a = allocate(table, 1500.0, 20.0, 100.0, 1.0)
    assert a.ok
    w.step(a, 0.01)
    # ideal thrusters: the force at the end of the step is B(u_end) T; u moved a little
    u_end = w.state[3]
    assert w.tau_applied == pytest.approx(table.generalized_force(a.thrust_n, u_end), rel=1e-12)
    assert w.tau_applied[0] == pytest.approx(1500.0, rel=1e-12)
    assert w.tau_applied[2] == pytest.approx(100.0, rel=2e-3)


# --- other behaviour -------------------------------------------------------------------

def test_unicycle_force_and_heading_wrap():
    w = SimVehicle(UNICYCLE_CH4, (0.0, 0.0, 3.0, 0.0, 0.0, 0.0))
    run(w, ForceCommand(2.0, 5.0, 1.0), 1.0)
    x, y, psi, u, v, r = w.state
    assert u == pytest.approx(2.0 * 1.0 / UNICYCLE_CH4.mass_kg, rel=1e-12)
    assert r == pytest.approx(1.0 / UNICYCLE_CH4.inertia_kg_m2, rel=1e-12)
    assert v == 0.0  # the tau_v is ignored: a unicycle cannot slip
    assert psi == pytest.approx(3.5, rel=1e-12)
    assert w.measure().psi == pytest.approx(3.5 - 2 * math.pi, rel=1e-12)
    co = ControlOutput(tau_u=2.0, tau_v=0.0, tau_r=1.0)
    w2 = run(SimVehicle(UNICYCLE_CH4, (0.0, 0.0, 3.0, 0.0, 0.0, 0.0)), co, 1.0)
    assert w2.state == pytest.approx(w.state, abs=1e-12)


def test_parameter_mismatch_scales_fields_and_the_plant_follows():
    truth = mismatched(SIRENE, X_uu=1.2, Y_vdot=0.9)
    assert truth.X_uu == pytest.approx(1.2 * SIRENE.X_uu)
    assert truth.Y_vdot == pytest.approx(0.9 * SIRENE.Y_vdot)
    assert truth.X_u == SIRENE.X_u and truth.name == SIRENE.name
    assert "X_uu x1.2" in truth.notes and "Y_vdot x0.9" in truth.notes
    assert ParamMismatch({"Y_vdot": 0.9, "X_uu": 1.2}).factors == (("X_uu", 1.2), ("Y_vdot", 0.9))
    w = run(SimVehicle(truth, (0.0, 0.0, 0.0, 2.0, 0.0, 0.0)), ZERO, 10.0)
    assert w.state[3] == pytest.approx(surge_decay(truth, 2.0, 10.0)[0], rel=1e-9)
    assert w.state[3] != pytest.approx(surge_decay(SIRENE, 2.0, 10.0)[0], rel=1e-3)
    assert mismatched(UNICYCLE_CH4, mass_kg=2.0).mass_kg == 2.0


def test_measure_is_a_vehicle_state():
    w = SimVehicle(SIRENE, VehicleState(1.0, 2.0, -4.0, 1.0, 0.1, 0.02))
    m = w.measure()
    assert isinstance(m, VehicleState)
    assert (m.x, m.y, m.u, m.v, m.r) == (1.0, 2.0, 1.0, 0.1, 0.02)
    assert m.psi == pytest.approx(-4.0 + 2 * math.pi)
    assert w.measure(VelocityFrame.GROUND) == m  # no current: the same
    assert DEFAULT_PHYSICS_DT_S == 0.01


# --- validation ------------------------------------------------------------------------

def test_bad_inputs_name_the_field():
    table = default_table(SIRENE)
    with pytest.raises(ValueError, match="physics_dt_s"):
        SimVehicle(SIRENE, physics_dt_s=0.0)
    with pytest.raises(ValueError, match=r"initial: expected 6 values"):
        SimVehicle(SIRENE, (0.0, 0.0))
    with pytest.raises(ValueError, match=r"initial\.u"):
        SimVehicle(SIRENE, (0.0, 0.0, 0.0, float("nan"), 0.0, 0.0))
    with pytest.raises(ValueError, match="current_m_s"):
        SimVehicle(SIRENE, current_m_s=(0.1, 0.2, 0.3))
    with pytest.raises(ValueError, match="thrusters"):
        SimVehicle(SIRENE, thrusters="three")
    w = SimVehicle(SIRENE, thrusters=table)
    with pytest.raises(ValueError, match="dt_s"):
        w.step(ZERO, -0.01)
    with pytest.raises(ValueError, match=r"thrust_n: expected 3 values"):
        w.step(ThrustCommand((1.0, 2.0)))
    with pytest.raises(ValueError, match=r"command\.tau_r"):
        w.step(ForceCommand(0.0, 0.0, float("inf")))
    with pytest.raises(ValueError, match="command: expected ThrustCommand"):
        w.step(KinematicCommand(1.0, 0.0))
    with pytest.raises(ValueError, match="needs thrusters"):
        SimVehicle(SIRENE).step(ThrustCommand((1.0, 2.0, 3.0)))
    with pytest.raises(ValueError, match="KINEMATIC plant takes"):
        SimVehicle(SIRENE, mode=PlantMode.KINEMATIC).step(ZERO)
    with pytest.raises(ValueError, match="time_constant_s: expected one value or 3"):
        ThrusterBank(table, (0.1, 0.2))
    with pytest.raises(ValueError, match="time_constant_s: expected finite values >= 0"):
        ThrusterBank(table, -0.1)
    with pytest.raises(ValueError, match=r"factors\['X_uuu'\]: AUVParams has no numeric field"):
        mismatched(SIRENE, X_uuu=1.1)
    with pytest.raises(ValueError, match=r"factors\['name'\]"):
        mismatched(SIRENE, name=2.0)
    with pytest.raises(ValueError, match=r"factors\['X_uu'\]: expected a finite factor > 0"):
        mismatched(SIRENE, X_uu=-1.0)


def test_kinematics_and_rk4_have_one_home_3_17():
    """``eta_dot`` is the kinematics of both plants, ``rk4_step`` the one integrator: on a
    list (the world's hot path) and on an array it gives the same bits."""
    assert eta_dot(0.0, 1.5, 0.2, 0.1, -0.3) == (1.6, -0.09999999999999998)
    assert eta_dot(math.pi / 2, 1.0, 0.0) == pytest.approx((0.0, 1.0), abs=1e-16)

    def f(x):
        return [x[1], -x[0]]
    lst = rk4_step(f, [1.0, 0.0], 0.1)
    arr = rk4_step(f, np.array([1.0, 0.0]), 0.1)
    assert type(lst) is list and isinstance(arr, np.ndarray)
    assert lst == arr.tolist() == [0.9950041666666667, -0.09983333333333333]
    w = SimVehicle(SIRENE, (0.0, 0.0, 0.3, 1.5, 0.1, 0.0), current_m_s=(0.2, -0.1))
    assert w.ground_velocity_ned() == eta_dot(0.3, 1.5, 0.1, 0.2, -0.1)
